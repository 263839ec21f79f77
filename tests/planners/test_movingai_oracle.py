"""``dijkstra`` and ``astar`` against the MovingAI benchmark's own optimal lengths (an oracle pbjax did not
compute): 2D street and game maps (``.map.scen``) and the Warframe voxel maps (``.3dscen``).

The parsers here are deliberately minimal and independent of ``pbjax.maps.io``. Costs are the
returned paths' step lengths summed in float64 (``pbjax.moves.path_cost``); the relative error
allowed is 1e-5 (the game files print 6 significant digits, the street files 8 decimals).

The default run checks a few problems per map; ``-m slow`` checks every problem of 10 street
maps and 5 game maps with both planners, and a sample of voxel problems on both small Warframe
maps.

Voxel problems run on a crop of the map around the problem (window of fixed size, so one
compile serves them all). A crop can only lengthen the shortest path, and it is exact when no
path that leaves the window can be shorter: every such path passes through a cell ``b`` just
outside the window, so it costs at least ``h(s, b) + h(b, g)`` with ``h`` the 3D octile distance
(a lower bound of the true distance). The test asserts ``crop cost <= min_b h(s,b) + h(b,g)``
for every problem, which proves the crop's answer is the full map's optimum.
"""

import math
from pathlib import Path

import jax
import numpy as np
import pytest

import pbjax.planners as planners
from pbjax import make_problems
from pbjax.moves import path_cost, path_is_legal

STREET = ["Berlin_0_512", "Boston_0_512", "Denver_1_512", "London_2_512", "Milan_0_512",
          "Moscow_1_512", "NewYork_2_512", "Paris_0_512", "Shanghai_1_512", "Sydney_2_512"]
GAMES = ["dao/arena2", "dao/den520d", "dao/ost003d", "dao/brc202d", "sc1/Aftershock"]
REL = 1e-5


def read_map(path: Path) -> np.ndarray:
    """``bool[H, W]`` (True = blocked) from a MovingAI ``.map``; ``. G S`` are passable."""
    lines = path.read_text().replace("\r", "").split("\n")
    assert lines[0].startswith("type"), f"{path}: line 1 is not 'type ...'"
    h, w = int(lines[1].split()[1]), int(lines[2].split()[1])
    rows = lines[4 : 4 + h]
    assert all(len(r) == w for r in rows), f"{path}: a row is not {w} wide"
    return np.array([[c not in ".GS" for c in r] for r in rows], bool)


def read_scen(path: Path) -> np.ndarray:
    """``float64[N, 5]``: start row, start col, goal row, goal col, optimal length."""
    out = []
    for line in path.read_text().splitlines()[1:]:
        f = line.split()
        if len(f) == 9:  # bucket map w h sx sy gx gy length; x = column, y = row
            out.append((int(f[5]), int(f[4]), int(f[7]), int(f[6]), float(f[8])))
    return np.asarray(out, np.float64)


def check_2d(root: Path, name: str, pick=None, batch: int = 8, planner: str = "dijkstra") -> tuple:
    """Runs ``planner`` on the problems of one map; returns (count, max relative error)."""
    occ = read_map(root / f"{name}.map")
    scen = read_scen(root / f"{name}.map.scen")
    if pick is not None:
        scen = scen[pick(len(scen))]
    label, planner = planner, planners.make(planner)
    worst = 0.0
    for i0 in range(0, len(scen), batch):
        sc = scen[i0 : i0 + batch]
        b = len(sc)
        if b < batch:  # keep one compiled shape: repeat the last problem
            sc = np.concatenate([sc, np.repeat(sc[-1:], batch - b, 0)])
        st, gl = sc[:, 0:2].astype(np.int32), sc[:, 2:4].astype(np.int32)
        p = make_problems(np.broadcast_to(occ, (batch,) + occ.shape), st, gl)
        r = planner.plan(jax.random.key(0), p)
        path, n = np.asarray(r.path), np.asarray(r.path_len)
        for j in range(b):
            assert n[j] > 0, f"{label} on {name}: no path for problem {i0 + j}"
            cost = path_cost(path[j], n[j])
            err = abs(cost - sc[j, 4]) / max(sc[j, 4], 1.0)
            assert err <= REL, f"{label} on {name} problem {i0 + j}: cost {cost!r} vs optimal {sc[j, 4]!r}"
            worst = max(worst, err)
        if i0 == 0:
            assert path_is_legal(occ, path[0], n[0], start=st[0], goal=gl[0])
    return len(scen), worst


def _few(n):  # the 4 longest problems and 4 spread over the file
    return np.unique(np.concatenate([np.arange(n - 4, n), np.linspace(0, n - 1, 4).astype(int)]))


def test_street_and_game_maps_sample(data):
    root = data / "movingai"
    n1, e1 = check_2d(root / "street", "Boston_0_512", _few)
    n2, e2 = check_2d(root / "games", "dao/ost003d", _few)
    assert n1 >= 7 and n2 >= 7 and max(e1, e2) <= REL


@pytest.mark.slow
@pytest.mark.parametrize("planner,batch", [("dijkstra", 8), ("astar", 64)])
def test_every_problem_of_15_maps(data, planner, batch):
    root = data / "movingai"
    total, worst = 0, 0.0
    for sub, name in [("street", m) for m in STREET] + [("games", m) for m in GAMES]:
        n, e = check_2d(root / sub, name, batch=batch, planner=planner)
        total, worst = total + n, max(worst, e)
        print(f"  {planner} {name}: {n} problems, max relative error {e:.3g}", flush=True)
    print(f"MovingAI {planner}: {total} problems on 15 maps, max relative error {worst:.3g}")
    assert total > 20000


# ---------------------------------------------------------------------------------------- 3D


def read_voxels(path: Path) -> np.ndarray:
    lines = path.read_text().split("\n")
    x, y, z = map(int, lines[0].split()[1:4])
    occ = np.zeros((x, y, z), bool)
    v = np.loadtxt(lines[1:], dtype=np.int64, ndmin=2)
    occ[v[:, 0], v[:, 1], v[:, 2]] = True
    return occ


def read_3dscen(path: Path) -> np.ndarray:
    """``float64[N, 7]``: sx sy sz gx gy gz optimal (indices in the map's x, y, z order)."""
    rows = [l.split() for l in path.read_text().splitlines()[2:]]
    return np.asarray([[float(v) for v in r[:7]] for r in rows if len(r) >= 7])


def octile3(a, b):
    d = np.sort(np.abs(np.asarray(a, np.float64) - b), axis=-1)
    return d[..., 0] * math.sqrt(3) + (d[..., 1] - d[..., 0]) * math.sqrt(2) + (d[..., 2] - d[..., 1])


def _window(s, g, shape, size):
    lo = np.minimum(s, g)
    hi = np.maximum(s, g)
    start = np.clip((lo + hi) // 2 - np.asarray(size) // 2, 0, np.asarray(shape) - size)
    return start


def _leave_bound(s, g, start, size, shape):
    """min over cells just outside the window (and inside the map) of h(s, b) + h(b, g)."""
    lo, hi = start - 1, start + np.asarray(size)  # the shell's faces
    best = np.inf
    for ax in range(3):
        for face in (lo[ax], hi[ax]):
            if face < 0 or face >= shape[ax]:
                continue
            rng = [np.arange(max(lo[k], 0), min(hi[k], shape[k] - 1) + 1) for k in range(3)]
            rng[ax] = np.array([face])
            cells = np.stack(np.meshgrid(*rng, indexing="ij"), -1).reshape(-1, 3)
            best = min(best, float((octile3(cells, s) + octile3(cells, g)).min()))
    return best


def check_voxel(data, name, pick, size=64, batch=4, planner="dijkstra"):
    occ = read_voxels(data / "voxel3d" / f"{name}.3dmap")
    scen = read_3dscen(data / "voxel3d" / f"{name}.3dmap.3dscen")
    size = tuple(min(size, n) for n in occ.shape)
    ext = np.abs(scen[:, 0:3] - scen[:, 3:6]).max(1)
    cand = np.nonzero(ext <= min(size) - 16)[0]
    scen = scen[cand[pick(len(cand))]]
    label, planner = planner, planners.make(planner)
    worst = 0.0
    for i0 in range(0, len(scen), batch):
        sc = scen[i0 : i0 + batch]
        b = len(sc)
        if b < batch:
            sc = np.concatenate([sc, np.repeat(sc[-1:], batch - b, 0)])
        s, g = sc[:, 0:3].astype(np.int64), sc[:, 3:6].astype(np.int64)
        starts = [_window(s[j], g[j], occ.shape, size) for j in range(batch)]
        crops = np.stack([occ[tuple(slice(a, a + n) for a, n in zip(w, size))] for w in starts])
        p = make_problems(crops, (s - starts).astype(np.int32), (g - starts).astype(np.int32))
        r = planner.plan(jax.random.key(0), p)
        path, n = np.asarray(r.path), np.asarray(r.path_len)
        for j in range(b):
            assert n[j] > 0
            cost = path_cost(path[j], n[j])
            assert cost <= _leave_bound(s[j], g[j], starts[j], size, occ.shape) + 1e-9, "crop not proven exact"
            err = abs(cost - sc[j, 6]) / sc[j, 6]
            assert err <= REL, f"{label} on {name}: cost {cost!r} vs optimal {sc[j, 6]!r}"
            worst = max(worst, err)
        assert path_is_legal(crops[0], path[0], n[0], start=p.start[0], goal=p.goal[0])
    return len(scen), worst


@pytest.mark.parametrize("planner", ["dijkstra", "astar"])
def test_voxel_sample(data, planner):
    pick = lambda n: np.linspace(0, n - 1, 4).astype(int)  # noqa: E731
    n1, e1 = check_voxel(data, "Simple", pick, size=48, planner=planner)
    n2, e2 = check_voxel(data, "Complex", pick, size=48, planner=planner)
    assert n1 + n2 == 8 and max(e1, e2) <= REL


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["dijkstra", "astar"])
def test_voxel_many(data, planner):
    pick = lambda n: np.linspace(0, n - 1, 400).astype(int)  # noqa: E731
    total, worst = 0, 0.0
    for name in ("Simple", "Complex"):
        n, e = check_voxel(data, name, pick, size=64, batch=4, planner=planner)
        total, worst = total + n, max(worst, e)
    print(f"voxel {planner}: {total} problems on Simple and Complex, max relative error {worst:.3g}")
