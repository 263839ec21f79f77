"""The README's search animation: A* and Dijkstra on the same generated house map (64x64, seed 3),
written with pbjax.viz.animate as GIFs, plus one search frame of the A* run as a PNG.

    .venv/bin/python experiments/search_animation.py [--out docs/images]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
from PIL import Image

from pbjax import maps, planners, viz


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/images", help="output folder (default docs/images)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    problems = maps.generate("house", jax.random.key(3), 1, shape=(64, 64))
    for name in ("astar", "dijkstra"):
        result = planners.make(name, trace=True).plan(None, problems)
        gif = viz.animate(problems, 0, result, out / f"search_{name}.gif", planner=name, search_frames=40, path_frames=15,
                          hold_frames=20, fps=12, size=256)
        print(f"{gif}: {gif.stat().st_size / 1e3:.0f} kB, {int(result.expansions[0])} expansions")
        if name == "astar":
            im = Image.open(gif)
            im.seek(im.n_frames // 3)  # a frame in the middle of the search
            png = out / "search_astar_frame.png"
            im.convert("RGB").save(png)
            print(f"{png}: frame {im.n_frames // 3} of {im.n_frames}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
