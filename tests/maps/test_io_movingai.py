"""MovingAI 2D readers: every map/scenario in the shared data, scipy oracle, malformed files."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from pbjax.maps.io import (
    MapFormatError,
    check_scenario,
    load_movingai,
    read_movingai_map,
    read_movingai_scen,
)

# (set, name): (W, H, #problems) from the data README's table
GAMES = {
    ("dao", "arena2"): (281, 209, 929), ("dao", "brc202d"): (530, 481, 2519), ("dao", "den520d"): (256, 257, 888),
    ("dao", "lak400d"): (1057, 1057, 1333), ("dao", "lak405d"): (833, 1006, 4190),
    ("dao", "orz700d"): (1104, 1260, 3838), ("dao", "orz701d"): (839, 722, 3106),
    ("dao", "orz800d"): (868, 844, 3663), ("dao", "ost003d"): (194, 194, 846), ("dao", "ost100d"): (1024, 1025, 2802),
    ("sc1", "AcrosstheCape"): (768, 768, 2940), ("sc1", "Aftershock"): (512, 512, 1810),
    ("sc1", "Aurora"): (1024, 768, 2990), ("sc1", "Cauldron"): (1024, 1024, 4000),
    ("sc1", "Expedition"): (1024, 1024, 3190), ("sc1", "Nightshade"): (1024, 768, 3440),
    ("sc1", "Octopus"): (1024, 1024, 3010), ("sc1", "SpringThaw"): (1024, 512, 3020),
    ("sc1", "TheFrozenSea"): (1024, 1024, 3700), ("sc1", "WarpGates"): (512, 512, 1970),
    ("bg512", "AR0011SR"): (512, 512, 1280), ("bg512", "AR0205SR"): (512, 512, 1280),
    ("bg512", "AR0307SR"): (512, 512, 1280), ("bg512", "AR0500SR"): (512, 512, 1280),
    ("bg512", "AR0700SR"): (512, 512, 1280),
    ("wc3maps512", "battleground"): (512, 512, 1237), ("wc3maps512", "blastedlands"): (512, 512, 1280),
    ("wc3maps512", "darkforest"): (512, 512, 1262), ("wc3maps512", "divideandconquer"): (512, 512, 1280),
    ("wc3maps512", "thecrucible"): (512, 512, 1142),
}
WC3_BLOCKED = {"battleground": 15, "blastedlands": 54, "darkforest": 15, "divideandconquer": 24, "thecrucible": 34}


def _header_size(path):
    with open(path, "rb") as f:
        lines = [f.readline().split() for _ in range(3)]
    return int(lines[1][1]), int(lines[2][1])  # height, width


def test_street_maps_all_problems(data):
    maps = sorted((data / "movingai" / "street").glob("*.map"))
    assert len(maps) == 30
    total = 0
    for mp in maps:
        occ = read_movingai_map(mp)
        assert occ.shape == _header_size(mp) == (512, 512)
        sc, skipped = check_scenario(read_movingai_scen(str(mp) + ".scen"), occ)
        assert skipped == 0 and 1730 <= len(sc) <= 2190
        # README: street buckets are exactly floor(optimal / 4), 10 problems each
        np.testing.assert_array_equal(sc.bucket, np.floor(sc.optimal / 4).astype(int))
        assert np.all(np.bincount(sc.bucket)[np.unique(sc.bucket)] == 10)
        total += len(sc)
    assert total == 56270


@pytest.mark.parametrize("folder", ["games", "mazes_rooms_random"])
def test_games_and_mazes_every_file(data, folder):
    maps = sorted((data / "movingai" / folder).rglob("*.map"))
    assert len(maps) == (30 if folder == "games" else 9)
    for mp in maps:
        occ = read_movingai_map(mp)
        assert occ.shape == _header_size(mp)
        sc = read_movingai_scen(str(mp) + ".scen")
        key = (mp.parent.name, mp.stem)
        if folder == "games":
            w, h, n = GAMES[key]
            assert occ.shape == (h, w) and len(sc) == n
        if mp.parent.name == "wc3maps512":
            with pytest.raises(MapFormatError, match="blocked") as e:
                check_scenario(sc, occ)
            assert e.value.path == str(mp) + ".scen" and e.value.line >= 2
            kept, skipped = check_scenario(sc, occ, skip_blocked=True)
            assert skipped == WC3_BLOCKED[mp.stem] and len(kept) == len(sc) - skipped
            assert not occ[tuple(kept.start.T)].any() and not occ[tuple(kept.goal.T)].any()
        else:
            kept, skipped = check_scenario(sc, occ)
            assert skipped == 0


def _octile_graph(occ):
    """8-connected, no corner cutting, costs 1 / sqrt(2): a scipy sparse graph (independent oracle)."""
    h, w = occ.shape
    idx = np.arange(h * w).reshape(h, w)
    free = ~occ
    rows, cols, costs = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        ok = free[a] & free[b]
        if dr and dc:  # both orthogonal neighbours free
            ok &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        rows.append(idx[a][ok]); cols.append(idx[b][ok])
        costs.append(np.full(ok.sum(), math.sqrt(2) if dr and dc else 1.0))
    r, c, v = (np.concatenate(x) for x in (rows, cols, costs))
    return sp.coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


@pytest.mark.parametrize("rel", ["games/dao/ost003d.map", "street/London_1_512.map", "games/bg512/AR0011SR.map"])
def test_optimal_lengths_match_scipy_dijkstra(data, rel):
    """(x, y) -> (row, col) and the terrain rule, checked against the scenario's optimal lengths."""
    mp = data / "movingai" / rel
    p = load_movingai(mp, max_problems=12, pad=64)
    occ = read_movingai_map(mp)
    g = _octile_graph(occ)
    w = occ.shape[1]
    start, goal = np.asarray(p.start), np.asarray(p.goal)
    dist = dijkstra(g, directed=False, indices=start[:, 0] * w + start[:, 1])
    got = dist[np.arange(len(start)), goal[:, 0] * w + goal[:, 1]]
    tol = 0.011 if "bg512" in rel else 1e-3  # bg512 lengths have 2 decimals
    np.testing.assert_allclose(got, np.asarray(p.optimal), atol=tol)


def test_load_movingai_every_file_padded(data):
    p, info = load_movingai(data / "movingai", max_problems=2, skip_blocked=True, pad=64, return_info=True)
    assert len(info["files"]) == 69 and p.batch_size == 2 * 69
    assert p.shape == (1280, 1152)  # orz700d 1260 x 1104 rounded up to multiples of 64
    assert set(p.families) == {"street", "dao", "sc1", "bg512", "wc3maps512", "mazes", "rooms", "random"}
    assert info["skipped_blocked"] and sum(info["skipped_blocked"].values()) == sum(WC3_BLOCKED.values())
    occ = np.asarray(p.occupancy)
    ext = np.asarray(p.extent)
    for i in range(0, p.batch_size, 7):
        h, w = ext[i]
        ref = read_movingai_map(next(f for f in info["files"] if f.endswith("/" + p.map_name_of(i))))
        assert (h, w) == ref.shape
        np.testing.assert_array_equal(occ[i, :h, :w], ref)
        assert occ[i, h:, :].all() and occ[i, :, w:].all()
        assert p.family_of(i) in info["files"][[f.endswith("/" + p.map_name_of(i)) for f in info["files"]].index(True)]
    assert np.isfinite(np.asarray(p.optimal)).all() and (np.asarray(p.resolution) == 1).all()


def test_bucket_filter_and_max_problems(data):
    mp = data / "movingai" / "street" / "Milan_2_512.map"
    sc = read_movingai_scen(str(mp) + ".scen")
    p = load_movingai(mp, bucket=[0, 3])
    assert p.batch_size == int(np.isin(sc.bucket, [0, 3]).sum()) == 20
    assert np.asarray(p.optimal).min() == 0.0  # the start == goal problem of the README
    p = load_movingai(mp, max_problems=5, pad=None)
    assert p.batch_size == 5 and p.shape == (512, 512)
    np.testing.assert_allclose(np.asarray(p.optimal), sc.optimal[[0, 487, 974, 1462, 1949]], rtol=1e-6)  # evenly spaced


def test_load_movingai_warns_on_skipped(data):
    with pytest.warns(UserWarning, match="skipped 15"):
        load_movingai(data / "movingai" / "games" / "wc3maps512" / "darkforest.map", max_problems=1, skip_blocked=True)
    with pytest.raises(MapFormatError, match="darkforest.map.scen"):
        load_movingai(data / "movingai" / "games" / "wc3maps512" / "darkforest.map", max_problems=1)


# ---- synthetic files ----------------------------------------------------------------------------

MAP = ["type octile", "height 3", "width 4", "map", ".G@T", "SOW.", "...."]


def _write(path, lines, eol="\n"):
    path.write_bytes((eol.join(lines) + eol).encode())
    return path


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_terrain_and_line_endings(tmp_path, eol):
    occ = read_movingai_map(_write(tmp_path / "a.map", MAP, eol))
    expect = np.array([[0, 0, 1, 1], [0, 1, 1, 0], [0, 0, 0, 0]], bool)
    np.testing.assert_array_equal(occ, expect)
    occ2 = read_movingai_map(tmp_path / "a.map", passable=".GSTW")
    np.testing.assert_array_equal(occ2, np.array([[0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 0]], bool))


@pytest.mark.parametrize("version,sep", [("1", "\t"), ("1.0", " ")])
def test_scenario_versions(tmp_path, version, sep):
    _write(tmp_path / "a.map", MAP)
    rows = [["0", "maps/x/a.map", "4", "3", "0", "0", "3", "2", "3.41421"],
            ["1", "a.map", "4", "3", "3", "1", "0", "2", "3.0"]]
    _write(tmp_path / "a.map.scen", [f"version {version}"] + [sep.join(r) for r in rows])
    p = load_movingai(tmp_path / "a.map", pad=8)
    np.testing.assert_array_equal(np.asarray(p.start), [[0, 0], [1, 3]])  # (row=y, col=x)
    np.testing.assert_array_equal(np.asarray(p.goal), [[2, 3], [2, 0]])
    np.testing.assert_allclose(np.asarray(p.optimal), [3.41421, 3.0], rtol=1e-6)
    assert p.shape == (8, 8) and np.asarray(p.extent).tolist() == [[3, 4], [3, 4]]
    assert p.families == ("a.map".replace("a.map", tmp_path.name),) and p.map_names == ("a.map",)


BAD_MAPS = {
    "type": (["type tile"] + MAP[1:], 1, "type octile"),
    "height": (["type octile", "height x"] + MAP[2:], 2, "height"),
    "width": (MAP[:2] + ["width 0"] + MAP[3:], 3, "width"),
    "map_line": (MAP[:3] + ["grid"] + MAP[4:], 4, "map"),
    "truncated": (MAP[:-1], 7, "expected 3 map rows"),
    "extra": (MAP + ["...."], 8, "expected 3 map rows"),
    "short_row": (MAP[:5] + ["SOW"] + MAP[6:], 6, "width 4"),
    "unknown_char": (MAP[:6] + ["..x."], 7, "'x'"),
    "empty": ([""], 1, "type octile"),
}


@pytest.mark.parametrize("case", sorted(BAD_MAPS))
def test_malformed_map(tmp_path, case):
    lines, line, msg = BAD_MAPS[case]
    path = _write(tmp_path / "bad.map", lines)
    with pytest.raises(MapFormatError, match=msg) as e:
        read_movingai_map(path)
    assert e.value.path == str(path) and e.value.line == line
    assert f"bad.map:{line}:" in str(e.value) and isinstance(e.value, ValueError)


GOOD = "0\ta.map\t4\t3\t0\t0\t3\t2\t3.4"
BAD_SCENS = {
    "version": (["version 2", GOOD], 1, "version"),
    "fields": (["version 1", GOOD, "0\ta.map\t4\t3\t0\t0\t3\t2"], 3, "9 whitespace"),
    "nonnumeric": (["version 1", "0\ta.map\t4\t3\tzero\t0\t3\t2\t1"], 2, "non-numeric"),
    "negative_len": (["version 1", "0\ta.map\t4\t3\t0\t0\t3\t2\t-1"], 2, ">= 0"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENS))
def test_malformed_scen(tmp_path, case):
    lines, line, msg = BAD_SCENS[case]
    path = _write(tmp_path / "a.map.scen", lines)
    with pytest.raises(MapFormatError, match=msg) as e:
        read_movingai_scen(path)
    assert e.value.line == line and e.value.path == str(path)


@pytest.mark.parametrize("row,msg", [
    ("0\ta.map\t4\t3\t4\t0\t3\t2\t1", "outside the map"),   # x = 4 >= width
    ("0\ta.map\t4\t3\t0\t3\t3\t2\t1", "outside the map"),   # y = 3 >= height
    ("0\ta.map\t4\t3\t2\t0\t3\t2\t1", "blocked"),           # (x=2, y=0) is '@'
    ("0\ta.map\t5\t3\t0\t0\t3\t2\t1", "size"),               # stated width 5
])
def test_scenario_problems_checked_against_map(tmp_path, row, msg):
    _write(tmp_path / "a.map", MAP)
    _write(tmp_path / "a.map.scen", ["version 1", GOOD, row])
    with pytest.raises(MapFormatError, match=msg) as e:
        load_movingai(tmp_path / "a.map")
    assert e.value.line == 3 and e.value.path.endswith("a.map.scen")


def test_skip_blocked_counts_and_nothing_half_loaded(tmp_path):
    good = tmp_path / "good"
    good.mkdir()
    _write(good / "a.map", MAP)
    _write(good / "a.map.scen", ["version 1", GOOD, "0\ta.map\t4\t3\t2\t0\t3\t2\t1"])
    with pytest.warns(UserWarning, match="skipped 1"):
        p, info = load_movingai(good, skip_blocked=True, return_info=True)
    assert p.batch_size == 1 and list(info["skipped_blocked"].values()) == [1]
    _write(good / "b.map", MAP[:-1])  # truncated map next to a good one
    _write(good / "b.map.scen", ["version 1", GOOD])
    with pytest.raises(MapFormatError, match="b.map"):
        load_movingai(good, skip_blocked=True)
    (good / "b.map.scen").unlink()
    _write(good / "b.map", MAP)
    with pytest.raises(FileNotFoundError, match="b.map.scen"):
        load_movingai(good, skip_blocked=True)


def test_iter_movingai_all_street_problems(data):
    """All 56,270 street problems in fixed-size chunks with consistent id tables."""
    from pbjax.maps.io import iter_movingai

    street = data / "movingai" / "street"
    chunks = iter_movingai(street, 1024)
    assert chunks.num_problems == 56270 and len(chunks) == 55 and chunks.shape == (512, 512)
    assert len(chunks.map_names) == 30 and chunks.families == ("street",)
    last = chunks[-1]
    assert last.batch_size == 56270 - 54 * 1024 and last.map_names == chunks.map_names
    # the last problem of the last chunk is the last line of the last scenario file
    sc = read_movingai_scen(street / "Sydney_2_512.map.scen")
    assert last.map_name_of(last.batch_size - 1) == "Sydney_2_512.map"
    assert np.asarray(last.start)[-1].tolist() == sc.start[-1].tolist()
    np.testing.assert_allclose(float(last.optimal[-1]), sc.optimal[-1], rtol=1e-6)
    # a chunk spanning two maps: each problem's occupancy is its own map
    small = iter_movingai([street / "Berlin_0_512.map", data / "movingai" / "games" / "dao" / "arena2.map"],
                          700, max_problems=400)
    assert small.shape == (512, 512) and len(small) == 2 and small.num_problems == 800
    c0 = small[0]
    occ = np.asarray(c0.occupancy)
    ids = np.asarray(c0.map_id)
    assert small.map_names == ("Berlin_0_512.map", "arena2.map")  # explicit files keep their order
    assert (ids[:400] == 0).all() and (ids[400:] == 1).all()
    np.testing.assert_array_equal(occ[0], read_movingai_map(street / "Berlin_0_512.map"))
    np.testing.assert_array_equal(occ[699, :209, :281], read_movingai_map(data / "movingai/games/dao/arena2.map"))
    assert occ[699, 209:].all() and occ[699, :, 281:].all()
    assert [c.batch_size for c in small] == [700, 100]
    assert np.asarray(c0.extent)[699].tolist() == [209, 281] and c0.family_of(699) == "dao"
    assert c0.family_of(0) == "street"


def test_scenario_problems_share_their_map(data):
    """Every scenario problem of a street map indexes one copy of it (the map table has one row);
    two maps give two rows, and each problem reads its own map."""
    street = data / "movingai" / "street"
    p = load_movingai(street / "Boston_0_512.map")
    sc = read_movingai_scen(street / "Boston_0_512.map.scen")
    assert p.batch_size == len(sc) > 1800 and p.num_maps == 1 and p.maps.shape == (1, 512, 512)
    assert (np.asarray(p.map_index) == 0).all()
    np.testing.assert_array_equal(np.asarray(p.maps[0]), read_movingai_map(street / "Boston_0_512.map"))
    per_problem = sum(np.asarray(getattr(p, f)).nbytes for f in ("start", "goal", "extent", "optimal", "resolution",
                                                                  "map_id", "family_id", "map_index"))
    assert p.maps.nbytes + per_problem < 2 * 512 * 512  # not 1,890 x 256 KiB
    two = load_movingai([street / "Boston_0_512.map", data / "movingai" / "games" / "dao" / "arena2.map"],
                        max_problems=5)
    assert two.num_maps == 2 and np.asarray(two.map_index).tolist() == [0] * 5 + [1] * 5
    np.testing.assert_array_equal(np.asarray(two.map_of(7))[:209, :281],
                                  read_movingai_map(data / "movingai/games/dao/arena2.map"))
    assert two[5:].num_maps == 1 and two[3:7].num_maps == 2
