"""Step-by-step animations of a planner's search, then its path, written as GIF (or MP4).

:func:`animate` plays the search trace a planner returns with ``trace=True``
(:mod:`pbjax.planners.trace`): for a grid search (``extras["trace"]``, the settle step of every
cell) the settled cells appear in settle order, coloured from early (dark blue) to late (light
blue), the latest ones highlighted; for a point sequence (``extras["trace_points"]``, e.g. a
rollout or a tree) the points appear one by one, joined to their parent where the trace gives
one. Then the path is drawn waypoint by waypoint, and the last frame is held. Each frame shows
the planner's name and the step counter.

Frame counts are bounded whatever the map size: a search of ``n`` steps is shown in at most
``search_frames`` frames (``n`` split into even chunks, :func:`search_thresholds`), the path in
at most ``path_frames``. A result without a trace shows its ``visited`` cells in one frame.

2D maps are drawn straight into Pillow images (a cell is a block of pixels, the picture about
``size`` pixels across), so a 512x512 map animates in seconds; 3D maps are drawn by matplotlib
as a rotating view of the blocked voxels (subsampled), the settled cells and the path.
GIFs are written with Pillow; MP4 needs ``ffmpeg`` on the PATH.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path
from typing import Optional

import numpy as np

from pbjax.types import PlanResult, Problems

__all__ = ["animate", "search_thresholds", "search_trace", "frame_image"]

_FREE = np.array([1.0, 1.0, 1.0])
_BLOCKED = np.array([0.15, 0.15, 0.2])
_EARLY = np.array([0.16, 0.35, 0.70])  # first settled cells
_LATE = np.array([0.70, 0.85, 0.98])  # last settled cells
_FRONT = np.array([1.0, 0.80, 0.20])  # cells settled in the current frame
_PATH = "#d62728"
_POINT_LIMIT_3D = 6000  # at most this many settled cells are drawn per 3D frame


def search_thresholds(n_steps: int, max_frames: int) -> np.ndarray:
    """The last step shown in each search frame: ``min(n_steps, max_frames)`` even chunks of
    ``0 .. n_steps - 1``, the final one ``n_steps - 1``; empty for ``n_steps = 0``."""
    if max_frames < 1:
        raise ValueError(f"search_frames: must be >= 1, got {max_frames}")
    n_steps = int(n_steps)
    if n_steps <= 0:
        return np.zeros((0,), np.int64)
    f = min(n_steps, int(max_frames))
    return np.ceil(np.arange(1, f + 1) * n_steps / f).astype(np.int64) - 1


def search_trace(problems: Problems, i: int, result: PlanResult):
    """The search of problem ``i`` as the animation plays it: ``("cells", step)`` with ``step:
    int[*S]`` (-1 = never settled; the trace, or 0 on the visited cells of a result without
    one), ``("points", points, parent)`` with ``points: float[T, nd]`` and ``parent: int[T]`` (or
    None), or ``("none",)`` when the result has neither a trace nor visited cells."""
    from pbjax.viz import _index

    i = _index(problems, i)
    ex = result.extras or {}
    if "trace" in ex:
        return ("cells", np.asarray(ex["trace"][i]).astype(np.int64))
    if "trace_points" in ex:
        n = int(np.asarray(ex["trace_len"][i])) if "trace_len" in ex else int(np.asarray(ex["trace_points"]).shape[1])
        pts = np.asarray(ex["trace_points"][i, :n], np.float64)
        par = np.asarray(ex["trace_parent"][i, :n]).astype(np.int64) if "trace_parent" in ex else None
        return ("points", pts, par)
    if result.visited is not None:
        return ("cells", np.where(np.asarray(result.visited[i]), 0, -1).astype(np.int64))
    return ("none",)


def frame_image(occ: np.ndarray, step: np.ndarray, upto: int, since: int = -1, total: Optional[int] = None) -> np.ndarray:
    """RGB image ``float[H, W, 3]`` of a 2D map with the cells settled at steps ``<= upto``
    coloured by step (step 0 dark, step ``total - 1`` light; ``total`` defaults to ``upto + 1``),
    those settled after ``since`` highlighted."""
    occ = np.asarray(occ, bool)
    img = np.where(occ[..., None], _BLOCKED, _FREE)
    shown = (step >= 0) & (step <= upto) & ~occ
    if upto >= 0 and shown.any():
        last = max((upto + 1 if total is None else int(total)) - 1, 1)
        t = np.clip(step / last, 0.0, 1.0)[..., None]
        img = np.where(shown[..., None], _EARLY * (1 - t) + _LATE * t, img)
        img = np.where((shown & (step > since))[..., None], _FRONT, img)
    return img


def _check_out(out) -> Path:
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"out: {str(out)!r}: unknown animation format {suffix or '(none)'!r} (use .gif or .mp4)")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise RuntimeError(f"out: {str(out)!r}: writing MP4 needs ffmpeg on the PATH (apt-get install ffmpeg); "
                           "write a .gif instead")
    if out.is_dir():
        raise ValueError(f"out: {str(out)!r} is a folder, not a file")
    return out


def animate(
    problems: Problems,
    i: int,
    result: PlanResult,
    out="animation.gif",
    *,
    planner: Optional[str] = None,
    search_frames: int = 60,
    path_frames: int = 20,
    hold_frames: int = 10,
    fps: int = 15,
    size: int = 400,
    crop: bool = True,
) -> Path:
    """Writes an animation of problem ``i``'s search and path to ``out`` (.gif, or .mp4 when
    ffmpeg is installed). Returns the path written.

    Args:
      problems: the batch.
      i: which problem.
      result: the planner's result for the batch; made with ``trace=True`` for a step-by-step
        search (else its visited cells appear at once).
      out: the file to write (folders created).
      planner: the name shown in the title.
      search_frames, path_frames: the most frames for the search and for drawing the path.
      hold_frames: how many frames' time the final picture is held.
      fps: frames per second.
      size: about how many pixels across the picture is (2D: rounded to whole pixels per cell,
        at least one; 3D: the figure's size).
      crop: draw only the original extent of padded maps.

    Raises:
      ValueError: an unknown file suffix, or bad frame counts (naming the argument).
      RuntimeError: MP4 asked for without ffmpeg.
    """
    from pbjax.viz import _index, _path_of

    i = _index(problems, i)
    if not isinstance(result, PlanResult):
        raise TypeError(f"result: expected pbjax.PlanResult, got {type(result).__name__}")
    for name, v, lo in (("search_frames", search_frames, 1), ("path_frames", path_frames, 1), ("hold_frames", hold_frames, 0),
                        ("fps", fps, 1), ("size", size, 16)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name}: must be an integer >= {lo}, got {v!r}")
    out = _check_out(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    occ = np.asarray(problems.map_of(i))
    trace = search_trace(problems, i, result)
    path = _path_of(result, i)
    if crop:
        sl = tuple(slice(0, int(e)) for e in np.asarray(problems.extent[i]))
        occ = occ[sl]
        if trace[0] == "cells":
            trace = ("cells", trace[1][sl])
    start, goal = np.asarray(problems.start[i]), np.asarray(problems.goal[i])
    name = planner or "planner"

    if trace[0] == "cells":
        n_steps = int(trace[1].max()) + 1 if trace[1].size else 0
    elif trace[0] == "points":
        n_steps = len(trace[1])
    else:
        n_steps = 0
    thr = search_thresholds(n_steps, search_frames)
    n_path = 0 if path is None else len(path)
    pk = np.ceil(np.arange(1, min(n_path, path_frames) + 1) * n_path / max(min(n_path, path_frames), 1)).astype(int)
    # frame plan: ("search", k) for each threshold, ("path", m) waypoints shown, then holds
    plan = [("search", k) for k in range(len(thr))] + [("path", int(m)) for m in pk]
    if not plan:
        plan = [("path", 0)]

    if occ.ndim == 2:
        frames = _frames_2d(occ, start, goal, path, trace, thr, name, n_steps, plan, int(size))
    else:
        frames = _frames_3d(occ, start, goal, path, trace, thr, name, n_steps, plan, int(size))
    _write(frames, out, int(fps), _palette_2d() if occ.ndim == 2 else None, int(hold_frames))
    return out


def _write(frames, out: Path, fps: int, palette=None, hold: int = 0) -> None:
    """Writes RGB Pillow images as a GIF (with ``palette``, a "P" image, mapped to it without
    dithering; else an adaptive palette per frame) or an MP4 (ffmpeg); the last frame is shown
    ``hold`` frames longer (in a GIF: one frame with a longer duration)."""
    from PIL import Image

    if out.suffix.lower() == ".gif":
        if palette is not None:
            frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
        base = max(1, round(1000 / fps))
        durations = [base] * (len(frames) - 1) + [base * (1 + hold)]
        frames[0].save(out, save_all=True, append_images=frames[1:], duration=durations, loop=0)
        return
    frames = list(frames) + [frames[-1]] * hold
    w, h = frames[0].size
    w2, h2 = w + (w % 2), h + (h % 2)  # yuv420p needs even sizes
    cmd = ["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w2}x{h2}", "-r", str(fps),
           "-i", "-", "-pix_fmt", "yuv420p", str(out)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    for f in frames:
        if (w2, h2) != (w, h):
            g = Image.new("RGB", (w2, h2), (255, 255, 255))
            g.paste(f)
            f = g
        proc.stdin.write(f.tobytes())
    _, err = proc.communicate()
    if proc.returncode:
        raise RuntimeError(f"out: {str(out)!r}: ffmpeg failed: {err.decode(errors='replace')[-500:]}")


_MARKS = {"trace": (31, 119, 180), "path": (214, 39, 40), "start": (44, 160, 44), "goal": (255, 127, 14)}


def _palette_2d():
    """The 2D frames' colours: free, blocked, highlight, the marks, black, and 240 steps of the
    early-to-late gradient (frames are drawn without antialiasing, so these are all of them)."""
    from PIL import Image

    fixed = [_rgb(_FREE), _rgb(_BLOCKED), _rgb(_FRONT), (0, 0, 0), *_MARKS.values()]
    t = np.linspace(0.0, 1.0, 256 - len(fixed))[:, None]
    grad = [tuple(int(v) for v in row) for row in np.round(255 * (_EARLY * (1 - t) + _LATE * t)).astype(int)]
    pal = Image.new("P", (1, 1))
    pal.putpalette([c for rgb in fixed + grad for c in rgb])
    return pal


def _rgb(c) -> tuple:
    return tuple(int(round(255 * x)) for x in c)


def _frames_2d(occ, start, goal, path, trace, thr, name, n_steps, plan, size):
    from PIL import Image, ImageDraw

    h, w = occ.shape
    s = max(1, int(round(size / max(h, w))))
    bar = 16
    W, H = w * s, h * s + bar
    cells = trace[1] if trace[0] == "cells" else None

    def xy(p):  # cell coordinates (row, col) -> pixel centre
        return ((float(p[1]) + 0.5) * s, (float(p[0]) + 0.5) * s + bar)

    r = max(3, int(round(0.6 * s)))  # marker radius: the neighbouring cells stay visible
    # the cell image is updated in place: each frame paints only the cells settled since the
    # frame before (highlighted) and gives the previous frame's highlight its step colour, so a
    # frame costs its new cells, not the map (the result equals frame_image's)
    step = cells if cells is not None else np.full(occ.shape, -1)
    flat = step.reshape(-1)
    order = np.argsort(np.where(flat >= 0, flat, np.iinfo(np.int64).max), kind="stable")
    order = order[: int(np.sum(flat >= 0))]
    order = order[~occ.reshape(-1)[order]]
    ranks = flat[order]
    cell_img = (frame_image(occ, step, -1) * 255).round().astype(np.uint8).reshape(-1, 3)
    last = max(n_steps - 1, 1)

    def span(lo, hi):  # the cells settled at steps lo < step <= hi
        return order[np.searchsorted(ranks, lo, side="right") : np.searchsorted(ranks, hi, side="right")]

    frames, shown, front = [], -1, -1
    big = None
    for item in plan:
        kind, k = item
        upto = int(thr[k]) if kind == "search" else (int(thr[-1]) if len(thr) else -1)
        prev = (int(thr[k - 1]) if k > 0 else -1) if kind == "search" else upto
        if big is None or upto != shown or prev != front:
            if cells is not None:
                old = span(front, shown)  # last frame's highlight -> step colours
                t = (flat[old] / last)[:, None]
                cell_img[old] = np.round(255 * (_EARLY * (1 - t) + _LATE * t)).astype(np.uint8)
                new = span(shown, upto)
                t = (flat[new] / last)[:, None]
                cell_img[new] = np.round(255 * (_EARLY * (1 - t) + _LATE * t)).astype(np.uint8)
                cell_img[span(prev, upto)] = np.round(255 * _FRONT).astype(np.uint8)
            shown, front = upto, prev
            img = cell_img.reshape(h, w, 3)
            big = np.repeat(np.repeat(img, s, 0), s, 1) if s > 1 else img.copy()
        im = Image.new("RGB", (W, H), (255, 255, 255))
        im.paste(Image.fromarray(big), (0, bar))
        d = ImageDraw.Draw(im)
        if trace[0] == "points" and upto >= 0:
            pts, par = trace[1], trace[2]
            if par is None:
                if upto >= 1:
                    d.line([xy(p) for p in pts[: upto + 1]], fill=_MARKS["trace"], width=max(1, s // 3))
            else:
                for j in range(1, upto + 1):
                    if par[j] >= 0:
                        d.line([xy(pts[par[j]]), xy(pts[j])], fill=_MARKS["trace"], width=1)
            for p in pts[: upto + 1]:
                cx, cy = xy(p)
                d.ellipse([cx - 1, cy - 1, cx + 1, cy + 1], fill=_MARKS["trace"])
        if kind == "path" and path is not None and k >= 2:
            d.line([xy(p) for p in path[:k]], fill=_MARKS["path"], width=max(2, s // 2), joint="curve")
        for p, col in ((start, _MARKS["start"]), (goal, _MARKS["goal"])):
            cx, cy = xy(p)
            d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=col, outline=(0, 0, 0))
        d.text((3, 2), _status(name, item, thr, n_steps, path), fill=(0, 0, 0))
        frames.append(im)
    return frames


def _status(name, item, thr, n_steps, path):
    kind, k = item
    if kind == "search":
        return f"{name}: search step {int(thr[k]) + 1} / {n_steps}"
    if path is None or not len(path):
        return f"{name}: {n_steps} steps, no path"
    seg = np.diff(path[:k], axis=0) if k > 1 else np.zeros((0, path.shape[1]))
    return f"{name}: {n_steps} steps, path {k} / {len(path)} (length {np.linalg.norm(seg, axis=1).sum():.1f})"


def _frames_3d(occ, start, goal, path, trace, thr, name, n_steps, plan, size):
    from PIL import Image

    from pbjax.viz import _plt

    plt = _plt()
    dpi = 80
    fig = plt.figure(figsize=(size / dpi, size / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    z, y, x = np.nonzero(occ)
    step = max(1, int(math.ceil(len(z) / 4000)))
    ax.scatter(x[::step], y[::step], z[::step], s=2, c="#333344", alpha=0.08, depthshade=False)
    ax.scatter([start[2]], [start[1]], [start[0]], c="#2ca02c", s=40, edgecolors="k")
    ax.scatter([goal[2]], [goal[1]], [goal[0]], c="#ff7f0e", s=70, marker="*", edgecolors="k")
    d, h, w = occ.shape
    ax.set_xlim(0, w - 1)
    ax.set_ylim(0, h - 1)
    ax.set_zlim(0, d - 1)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    if trace[0] == "cells":
        st = trace[1]
        cz, cy, cx = np.nonzero(st >= 0)
        cs = st[cz, cy, cx]
        o = np.argsort(cs, kind="stable")
        cz, cy, cx, cs = cz[o], cy[o], cx[o], cs[o]
    elif trace[0] == "points":
        p = trace[1]
        cz, cy, cx, cs = p[:, 0], p[:, 1], p[:, 2], np.arange(len(p))
    else:
        cz = cy = cx = cs = np.zeros((0,))
    sc = ax.scatter([], [], [], s=4, c=[], cmap="Blues_r", vmin=0, vmax=max(n_steps, 1), depthshade=False)
    (pline,) = ax.plot([], [], [], "-", color=_PATH, lw=2)
    title = fig.suptitle("", fontsize=9, y=0.97)

    def update(f, item):
        kind, k = item
        upto = int(thr[k]) if kind == "search" else (int(thr[-1]) if len(thr) else -1)
        m = int(np.searchsorted(cs, upto, side="right"))
        sub = max(1, int(math.ceil(m / _POINT_LIMIT_3D)))
        sel = slice(0, m, sub)
        sc._offsets3d = (cx[sel], cy[sel], cz[sel])
        sc.set_array(np.asarray(cs[sel], float))
        if kind == "path" and path is not None:
            pline.set_data_3d(path[:k, 2], path[:k, 1], path[:k, 0])
        ax.view_init(elev=25, azim=-60 + 360.0 * f / max(len(plan), 1))
        title.set_text(_status(name, item, thr, n_steps, path))

    frames = []
    try:
        for f, item in enumerate(plan):
            update(f, item)
            fig.canvas.draw()
            frames.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    finally:
        plt.close(fig)
    return frames
