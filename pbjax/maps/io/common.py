"""Shared pieces of the map readers: the error type, padding to bucketed shapes, and stacking.

Every reader turns a map into ``occupancy: bool[*S]`` (True = blocked) plus problems on it;
:func:`problems_on_map` pads that map with blocked cells to a bucketed shape and builds a
:class:`~pbjax.types.Problems` whose ``extent`` keeps the original size, and
:func:`stack_problems` concatenates batches of different maps into one batch of a common shape
(so one compiled kernel serves all of them).

Memory: the problems of a map share its row of the map table (``Problems.maps`` with
``map_index``), so the 1,900 scenario problems of a 512 x 512 map hold that map once (256 KiB),
not once per problem. Reading ``Problems.occupancy`` gathers a copy per problem; slice the batch
first (``problems[lo:hi]`` keeps only the maps the slice uses).
"""

from __future__ import annotations

import os
import warnings
from typing import Optional, Sequence, Union

import jax.numpy as jnp
import numpy as np

from pbjax.moves import MovementModel
from pbjax.types import Problems, make_problems, validate_problems

__all__ = [
    "MAX_CELLS",
    "MapFormatError",
    "check_map_size",
    "bucket_shape",
    "pad_occupancy",
    "pad_problems",
    "problems_on_map",
    "sample_problems_on_map",
    "stack_problems",
]

PadSpec = Union[None, int, str, Sequence[int]]


class MapFormatError(ValueError):
    """A map, scenario, image or dataset file that cannot be read as its format says.

    Attributes:
      path: the file (``str``).
      line: 1-based line number of the offending line, or None when the problem is not tied
        to a line (a truncated binary image, a missing key, ...).
    """

    def __init__(self, path, line: Optional[int], msg: str):
        self.path = str(path)
        self.line = line
        self.msg = msg
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {msg}")


#: The most cells a reader allocates for one map unless told otherwise (``max_cells=``): 2**30,
#: 1 GiB as ``bool``. The largest MovingAI voxel map (``Full1``) has 226 M cells.
MAX_CELLS = 1 << 30


def check_map_size(path, line: Optional[int], shape: Sequence[int], max_cells: int, what: str = "map") -> None:
    """Raises :class:`MapFormatError` naming ``path`` (and ``line``) when a map of ``shape``
    (from a header or a plan's extent, before anything is allocated) has more than ``max_cells``
    cells; ``max_cells`` is the reader's keyword of that name (default :data:`MAX_CELLS`)."""
    if not (isinstance(max_cells, (int, np.integer)) and max_cells >= 1):
        raise ValueError(f"max_cells: expected an int >= 1, got {max_cells!r}")
    n = 1
    for s in shape:
        n *= int(s)
    if n > max_cells:
        dims = " x ".join(str(int(s)) for s in shape)
        raise MapFormatError(path, line, f"the {what} is {dims} = {n:,} cells ({n / 2**30:,.1f} GiB as bool), more than "
                                         f"max_cells={int(max_cells):,}; pass a larger max_cells= to read it")


def read_bytes(path) -> bytes:
    """The whole file, with a clear error for a missing file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path!r}: no such file")
    with open(path, "rb") as f:
        return f.read()


def bucket_shape(shape: Sequence[int], pad: PadSpec = 64) -> tuple:
    """The padded shape a map of ``shape`` is stored in.

    Args:
      shape: original spatial shape ``(H, W)`` or ``(D, H, W)``.
      pad: ``None`` keeps ``shape``; an int ``m`` rounds every axis up to a multiple of ``m``;
        ``"pow2"`` rounds every axis up to a power of two; a sequence is the exact target shape
        (it must be at least ``shape`` on every axis).

    Returns:
      The padded shape, a tuple of ints.
    """
    shape = tuple(int(s) for s in shape)
    if pad is None:
        return shape
    if isinstance(pad, str):
        if pad != "pow2":
            raise ValueError(f"pad: expected None, an int, 'pow2' or a shape, got {pad!r}")
        return tuple(1 << max(0, int(s - 1).bit_length()) for s in shape)
    if isinstance(pad, (int, np.integer)):
        m = int(pad)
        if m < 1:
            raise ValueError(f"pad: multiple must be >= 1, got {m}")
        return tuple(-(-s // m) * m for s in shape)
    target = tuple(int(s) for s in pad)
    if len(target) != len(shape):
        raise ValueError(f"pad: target shape {target} has {len(target)} axes, the map has {len(shape)}")
    if any(t < s for t, s in zip(target, shape)):
        raise ValueError(f"pad: target shape {target} is smaller than the map shape {shape}")
    return target


def pad_occupancy(occupancy: np.ndarray, shape: Sequence[int]) -> np.ndarray:
    """Pads ``bool[..., *S]`` with blocked cells (True) at the high end of every spatial axis.

    Args:
      occupancy: ``bool[*lead, *S]``; the last ``len(shape)`` axes are spatial.
      shape: target spatial shape, at least ``S`` on every axis.
    """
    occupancy = np.asarray(occupancy)
    nd = len(shape)
    cur = occupancy.shape[-nd:]
    widths = [(0, 0)] * (occupancy.ndim - nd) + [(0, int(t) - int(c)) for t, c in zip(shape, cur)]
    if any(w[1] < 0 for w in widths):
        raise ValueError(f"pad_occupancy: target shape {tuple(shape)} is smaller than {tuple(cur)}")
    if all(w[1] == 0 for w in widths):
        return occupancy
    return np.pad(occupancy, widths, mode="constant", constant_values=True)


def problems_on_map(
    occupancy,
    start,
    goal,
    *,
    optimal=None,
    resolution: float = 1.0,
    family: str = "",
    map_name: str = "",
    pad: PadSpec = None,
) -> Problems:
    """A batch of problems sharing one map (a map table of one row), padded to a bucketed shape.

    Args:
      occupancy: ``bool[*S]`` one map; True = blocked.
      start, goal: ``int[B, nd]`` cells in the axis order of ``occupancy``.
      optimal: ``float[B]`` reference optimal lengths (cells); NaN when unknown (default).
      resolution: metres per cell.
      family: family name (``families = (family,)``, ``family_id = 0``).
      map_name: map name (``map_names = (map_name,)``, ``map_id = 0``).
      pad: see :func:`bucket_shape`; padded cells are blocked, ``extent`` keeps ``S``.

    Returns:
      A validated :class:`Problems` of ``B`` problems (starts and goals checked free).
    """
    occ = np.asarray(occupancy)
    if occ.dtype != np.bool_ or occ.ndim not in (2, 3):
        raise ValueError(f"occupancy: expected bool[H, W] or bool[D, H, W], got {occ.dtype}{list(occ.shape)}")
    start = np.asarray(start, dtype=np.int32).reshape(-1, occ.ndim)
    goal = np.asarray(goal, dtype=np.int32).reshape(-1, occ.ndim)
    b = start.shape[0]
    if goal.shape[0] != b:
        raise ValueError(f"goal: expected {b} goals to match the starts, got {goal.shape[0]}")
    check_cells_free(occ, np.zeros(b, np.int64), start, goal)
    padded = pad_occupancy(occ, bucket_shape(occ.shape, pad))
    # a table of one map that every problem indexes; the free-cell check above ran on it
    out = make_problems(
        jnp.asarray(padded)[None],
        start,
        goal,
        map_index=np.zeros(b, np.int32),
        extent=np.broadcast_to(np.asarray(occ.shape, np.int32), (b, occ.ndim)),
        optimal=None if optimal is None else np.asarray(optimal, np.float32).reshape(b),
        resolution=float(resolution),
        map_id=np.zeros(b, np.int32),
        family_id=np.zeros(b, np.int32),
        families=(family,),
        map_names=(map_name,),
        check_free=False,
    )
    return out


def check_cells_free(maps: np.ndarray, map_index: np.ndarray, start: np.ndarray, goal: np.ndarray) -> None:
    """Checks that every start/goal lies inside its map and on a free cell (host side).

    Args:
      maps: ``bool[U, *S]`` or one ``bool[*S]`` map; True = blocked.
      map_index: ``int[B]`` which map each problem uses.
      start, goal: ``int[B, nd]``.

    Raises:
      ValueError naming ``start``/``goal`` and the problem index.
    """
    maps = np.asarray(maps)
    if maps.ndim == start.shape[1]:
        maps = maps[None]
    shape = np.asarray(maps.shape[1:])
    for name, pts in (("start", start), ("goal", goal)):
        inside = np.all((pts >= 0) & (pts < shape), axis=1)
        if not inside.all():
            i = int(np.argmin(inside))
            raise ValueError(f"{name}: problem {i}: cell {pts[i].tolist()} is outside the map of shape {tuple(int(n) for n in shape)}")
        blocked = maps[(np.asarray(map_index),) + tuple(pts.T)]
        if blocked.any():
            i = int(np.argmax(blocked))
            raise ValueError(f"{name}: problem {i}: cell {pts[i].tolist()} is blocked")


def _pad_device(occupancy, shape):
    """``pad_occupancy`` on the device (no host round trip of ``bool[M, *S]``)."""
    occ = jnp.asarray(occupancy)
    cur = occ.shape[1:]
    if tuple(cur) == tuple(shape):
        return occ
    return jnp.pad(occ, [(0, 0)] + [(0, int(t) - int(c)) for t, c in zip(shape, cur)], constant_values=True)


def pad_problems(problems: Problems, pad: PadSpec) -> Problems:
    """Pads a batch's map table with blocked cells to ``bucket_shape(problems.shape, pad)``."""
    shape = bucket_shape(problems.shape, pad)
    if shape == problems.shape:
        return problems
    return problems.replace_arrays(maps=_pad_device(problems.maps, shape))


def _merge_table(tables: Sequence[tuple], ids: Sequence[np.ndarray], what: str):
    """Union of name tables (first-seen order) and the ids remapped into it."""
    merged: list = []
    index: dict = {}
    out = []
    for k, (table, idx) in enumerate(zip(tables, ids)):
        idx = np.asarray(idx, np.int64)
        if not table:
            # no names: give each batch's ids their own anonymous names
            table = tuple(f"{what}{k}:{i}" for i in range(int(idx.max()) + 1 if idx.size else 0))
        remap = np.empty(len(table), np.int32)
        for i, name in enumerate(table):
            if name not in index:
                index[name] = len(merged)
                merged.append(name)
            remap[i] = index[name]
        out.append(remap[idx] if idx.size else idx.astype(np.int32))
    return tuple(merged), out


def stack_problems(batches: Sequence[Problems], *, pad: PadSpec = None) -> Problems:
    """Concatenates batches (possibly of different map shapes) along the batch axis.

    Maps are padded with blocked cells to the elementwise maximum of the batches' shapes,
    rounded up by ``pad`` (see :func:`bucket_shape`). Family and map-name tables are merged
    (a name that appears in several batches gets one id); batches without map names get
    generated ones (``"map<k>:<i>"``) so their problems stay distinguishable. The map tables
    are concatenated: when any batch shares its maps (``map_index``), the result indexes the
    joint table; batches of one map per problem stay so.

    Args:
      batches: one or more :class:`Problems` with the same number of spatial dimensions.
      pad: rounding of the common shape.

    Returns:
      One validated :class:`Problems`.
    """
    batches = list(batches)
    if not batches:
        raise ValueError("stack_problems: expected at least one batch")
    nds = {p.ndim for p in batches}
    if len(nds) != 1:
        raise ValueError(f"stack_problems: batches mix 2D and 3D maps (ndim {sorted(nds)})")
    shape = tuple(np.max([p.shape for p in batches], axis=0).tolist())
    shape = bucket_shape(shape, pad)
    if len(batches) == 1:
        return pad_problems(batches[0], shape)
    occ = jnp.concatenate([_pad_device(p.maps, shape) for p in batches], axis=0)
    map_index = None
    if any(p.map_index is not None for p in batches):
        offsets = np.cumsum([0] + [p.num_maps for p in batches[:-1]])
        map_index = jnp.asarray(np.concatenate([
            o + (np.arange(p.batch_size) if p.map_index is None else np.asarray(p.map_index)) for o, p in zip(offsets, batches)
        ]), jnp.int32)
    families, fam_ids = _merge_table([p.families for p in batches], [np.asarray(p.family_id) for p in batches], "family")
    if all(not p.families for p in batches):
        families, fam_ids = (), [np.asarray(p.family_id, np.int32) for p in batches]
    map_names, map_ids = _merge_table([p.map_names for p in batches], [np.asarray(p.map_id) for p in batches], "map")
    cat = lambda name: np.concatenate([np.asarray(getattr(p, name)) for p in batches], axis=0)  # noqa: E731
    out = Problems(
        maps=occ,
        map_index=map_index,
        start=jnp.asarray(cat("start"), jnp.int32),
        goal=jnp.asarray(cat("goal"), jnp.int32),
        extent=jnp.asarray(cat("extent"), jnp.int32),
        optimal=jnp.asarray(cat("optimal"), jnp.float32),
        resolution=jnp.asarray(cat("resolution"), jnp.float32),
        map_id=jnp.asarray(np.concatenate(map_ids), jnp.int32),
        family_id=jnp.asarray(np.concatenate(fam_ids), jnp.int32),
        families=families,
        map_names=map_names,
    )
    validate_problems(out)
    return out


def parse_numeric_table(path, body: bytes, first_line: int, nfields: int, dtype) -> tuple:
    """Vectorised parse of whitespace-separated numeric lines with ``nfields`` fields each.

    Blank lines are skipped. The fast path is ``np.fromstring``; on any failure a per-line
    scan finds the offending line for the error message.

    Args:
      path: the file, for error messages.
      body: the text after the header lines.
      first_line: 1-based line number of the first line of ``body``.
      nfields: fields per line.
      dtype: ``np.int64`` or ``np.float64``.

    Returns:
      ``(values[N, nfields], line[N])``: the numbers and each row's 1-based line number.

    Raises:
      MapFormatError: a line with another number of fields or a field that is not a number.
    """
    buf = np.frombuffer(body, dtype=np.uint8)
    if buf.size == 0:
        return np.zeros((0, nfields), dtype), np.zeros(0, np.int32)
    nl = buf == 10
    ws = nl | (buf == 32) | (buf == 9) | (buf == 13)
    tok_start = ~ws & np.concatenate([[True], ws[:-1]])
    line_of = np.concatenate([[0], np.cumsum(nl)[:-1]])  # line index of every byte
    n_lines = int(line_of[-1]) + 1
    counts = np.bincount(line_of[tok_start], minlength=n_lines)
    bad = np.flatnonzero((counts != nfields) & (counts != 0))
    if bad.size:
        i = int(bad[0])
        raise MapFormatError(path, first_line + i, f"expected {nfields} whitespace-separated fields, got {counts[i]}")
    rows = np.flatnonzero(counts == nfields)
    values = None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(body, dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            values = None
    if values is None or values.size != rows.size * nfields:
        conv = int if np.dtype(dtype).kind in "iu" else float
        for i, raw in enumerate(body.split(b"\n")):
            for tok in raw.split():
                try:
                    conv(tok)
                except ValueError:
                    raise MapFormatError(path, first_line + i, f"not a number: {tok[:40]!r}") from None
        raise MapFormatError(path, first_line, "could not parse the numeric table")  # pragma: no cover
    return values.reshape(rows.size, nfields), (rows + first_line).astype(np.int32)


def sample_problems_on_map(
    key,
    occupancy,
    n: int,
    *,
    min_distance: float = 0.0,
    max_tries: int = 8,
    movement: Optional[MovementModel] = None,
    resolution: float = 1.0,
    family: str = "",
    map_name: str = "",
    pad: PadSpec = None,
) -> Problems:
    """``n`` random, solvable start/goal pairs on one map (ROS and HouseExpo maps have none).

    Draws with :func:`pbjax.maps.sampling.sample_start_goal` (start uniform over free cells,
    goal uniform over the cells reachable from it under the movement model, at least
    ``min_distance`` cells away) and redraws, with fresh subkeys, the pairs that failed.

    Args:
      key: PRNG key.
      occupancy: ``bool[*S]``; True = blocked.
      n: number of problems.
      min_distance: minimum Euclidean start-goal distance in cells.
      max_tries: rounds of redrawing before giving up.
      movement: a :class:`pbjax.moves.MovementModel` (DESIGN.md section 3; None = MovingAI).
      resolution, family, map_name, pad: as in :func:`problems_on_map`.

    Returns:
      A validated :class:`Problems` of ``n`` problems (``optimal`` NaN).

    Raises:
      ValueError: some pairs could not be drawn in ``max_tries`` rounds (e.g. no free component
        spans ``min_distance``).
    """
    import jax

    from pbjax.maps.sampling import sample_start_goal

    occ = jnp.asarray(np.asarray(occupancy, dtype=bool))
    batch = jnp.broadcast_to(occ, (n,) + occ.shape)
    start = np.zeros((n, occ.ndim), np.int32)
    goal = np.zeros((n, occ.ndim), np.int32)
    done = np.zeros(n, bool)
    for _ in range(max_tries):
        key, k_draw = jax.random.split(key)
        s, g, ok = sample_start_goal(k_draw, batch, movement=movement, min_distance=min_distance,
                                     active=jnp.asarray(~done))
        new = np.asarray(ok) & ~done
        start[new], goal[new] = np.asarray(s)[new], np.asarray(g)[new]
        done |= new
        if done.all():
            break
    if not done.all():
        raise ValueError(f"sample_problems_on_map: {int((~done).sum())} of {n} start/goal pairs could not be drawn "
                         f"in {max_tries} tries (min_distance={min_distance}) on map {map_name!r}")
    return problems_on_map(np.asarray(occ), start, goal, resolution=resolution, family=family, map_name=map_name,
                           pad=pad)
