"""The versioned .npz dataset file: round trips, bit packing, clear errors, atomic writes."""

import io
import json
import os
import zipfile

import numpy as np
import pytest

from pbjax.maps.io import (
    DATASET_FORMAT,
    MapFormatError,
    load_movingai,
    load_problems,
    problems_on_map,
    save_problems,
    stack_problems,
)

FIELDS = ("occupancy", "start", "goal", "extent", "optimal", "resolution", "map_id", "family_id")


def _assert_same(p, q):
    for k in FIELDS:
        a, b = np.asarray(getattr(p, k)), np.asarray(getattr(q, k))
        assert a.dtype == b.dtype and a.shape == b.shape, k
        np.testing.assert_array_equal(a, b, err_msg=k)
    assert p.families == q.families and p.map_names == q.map_names


def test_roundtrip_movingai_subset(data, tmp_path):
    p = load_movingai([data / "movingai" / "games" / "dao" / "arena2.map",
                       data / "movingai" / "street" / "Boston_0_512.map"], max_problems=20, pad=64)
    meta = {"source": "movingai", "max_problems": 20, "nested": {"seed": [1, 2]}, "nan": None}
    path = tmp_path / "d.npz"
    save_problems(path, p, meta)
    q, m = load_problems(path)
    _assert_same(p, q)
    assert m == meta
    # two distinct maps stored once each, bit-packed: far below 1 byte per cell per problem
    with np.load(path, allow_pickle=False) as z:
        assert z["occupancy_bits"].shape == (2, 512 * 512 // 8)
        header = json.loads(z["header"].tobytes())
    assert header["format"] == DATASET_FORMAT and header["version"] == 1 and header["batch"] == 40
    assert os.path.getsize(path) < 40 * 512 * 512 / 50
    assert [f for f in os.listdir(tmp_path)] == ["d.npz"]  # no temporary left behind


def test_roundtrip_3d_and_odd_sizes(tmp_path):
    occ = np.zeros((3, 5, 7), bool)  # 105 cells: not a multiple of 8
    occ[1, 2, 3] = occ[2, 4, 6] = True
    a = problems_on_map(occ, [[0, 0, 0], [2, 4, 5]], [[2, 4, 5], [0, 0, 1]], optimal=[4.2, np.nan],
                        resolution=0.25, family="warframe", map_name="x.3dmap")
    occ2 = occ.copy()
    occ2[0, 0, 6] = True
    b = problems_on_map(occ2, [[0, 0, 0]], [[1, 1, 1]], family="gen", map_name="")
    p = stack_problems([a, b])
    save_problems(tmp_path / "d3", p)  # name used as given
    q, m = load_problems(tmp_path / "d3")
    _assert_same(p, q)
    assert m == {} and np.isnan(np.asarray(q.optimal)[1])


def _rewrite(src, dst, change):
    """Copies an npz with the header dict or arrays changed by ``change(arrays, header)``."""
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header"].tobytes())
    change(arrays, header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(dst, **arrays)


@pytest.fixture
def saved(tmp_path):
    p = problems_on_map(np.zeros((4, 4), bool), [[0, 0], [1, 1]], [[3, 3], [2, 2]])
    save_problems(tmp_path / "ok.npz", p, {"a": 1})
    return tmp_path / "ok.npz"


@pytest.mark.parametrize("change,msg", [
    (lambda a, h: h.update(version=99), "unsupported pbjax.problems version 99"),
    (lambda a, h: h.update(format="other"), "format is 'other'"),
    (lambda a, h: h.pop("families"), "header misses"),
    (lambda a, h: a.pop("goal"), "missing array 'goal'"),
    (lambda a, h: a.update(start=a["start"].astype(np.int64)), "array 'start' is int64"),
    (lambda a, h: a.update(occupancy_bits=a["occupancy_bits"][:, :1]), "occupancy_bits"),
    (lambda a, h: a.update(occupancy_index=a["occupancy_index"] + 5), "outside occupancy_bits"),
    (lambda a, h: a.update(goal=a["goal"] + 9), "inconsistent problems"),
])
def test_bad_files_give_clear_errors(saved, tmp_path, change, msg):
    bad = tmp_path / "bad.npz"
    _rewrite(saved, bad, change)
    with pytest.raises(MapFormatError, match=msg) as e:
        load_problems(bad)
    assert e.value.path == str(bad)


def test_not_a_dataset(tmp_path):
    (tmp_path / "t.npz").write_bytes(b"hello")
    with pytest.raises(MapFormatError, match="not a readable"):
        load_problems(tmp_path / "t.npz")
    np.savez(tmp_path / "n.npz", x=np.zeros(3))
    with pytest.raises(MapFormatError, match="no 'header'"):
        load_problems(tmp_path / "n.npz")
    np.savez(tmp_path / "o.npz", header=np.array([b"x"], dtype=object))
    with pytest.raises(MapFormatError):  # object arrays are refused (allow_pickle=False)
        load_problems(tmp_path / "o.npz")
    with zipfile.ZipFile(tmp_path / "h.npz", "w") as z:
        buf = io.BytesIO()
        np.save(buf, np.frombuffer(b"{not json", np.uint8))
        z.writestr("header.npy", buf.getvalue())
    with pytest.raises(MapFormatError, match="bad JSON header"):
        load_problems(tmp_path / "h.npz")
    with pytest.raises(FileNotFoundError):
        load_problems(tmp_path / "missing.npz")


def test_failed_write_keeps_old_file(saved, monkeypatch):
    before = saved.read_bytes()
    p, _ = load_problems(saved)
    with pytest.raises(TypeError, match="metadata"):
        save_problems(saved, p, {"bad": object()})

    def boom(f, **kw):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        save_problems(saved, p)
    assert saved.read_bytes() == before
    assert sorted(os.listdir(saved.parent)) == ["ok.npz"]


def test_roundtrip_shared_map_table(tmp_path):
    """A batch on a map table saves each used map once and loads back sharing them."""
    import jax.numpy as jnp

    from pbjax import make_problems

    maps = np.zeros((4, 5, 6), bool)
    maps[1, 2, 1:] = True
    maps[2, :4, 3] = True
    maps[3] = maps[1]  # a duplicate row: stored once
    index = np.array([3, 1, 2, 2, 1, 3], np.int32)
    start = np.zeros((6, 2), np.int32)
    goal = np.array([[4, 5], [4, 0], [4, 5], [0, 5], [1, 5], [4, 4]], np.int32)
    p = make_problems(jnp.asarray(maps), start, goal, map_index=index, optimal=np.arange(6.0))
    save_problems(tmp_path / "s.npz", p)  # map 0 is unused
    q, _ = load_problems(tmp_path / "s.npz")
    _assert_same(p, q)
    assert q.num_maps == 2 and q.map_index is not None
    with np.load(tmp_path / "s.npz", allow_pickle=False) as z:
        assert z["occupancy_bits"].shape == (2, 4)
    np.testing.assert_array_equal(np.asarray(q.map_id), index)
    # one map per problem round-trips to one map per problem (no index)
    own = make_problems(maps[:3], start[:3], goal[:3])
    save_problems(tmp_path / "o.npz", own)
    r, _ = load_problems(tmp_path / "o.npz")
    _assert_same(own, r)
    assert r.map_index is None and r.num_maps == 3


def test_file_written_before_the_map_table_loads(tmp_path):
    """A v1 file as the writer before the map table made it (distinct maps of the per-problem
    occupancy in first-seen order), built here by hand: loads with each problem on its map."""
    maps = np.zeros((2, 4, 4), bool)
    maps[0, 1, :3] = True
    maps[1, :3, 2] = True
    occ = maps[[1, 0, 1]]  # the per-problem maps the old writer was given
    start = np.zeros((3, 2), np.int32)
    goal = np.array([[3, 3], [2, 0], [0, 3]], np.int32)
    arrays = {
        "start": start, "goal": goal, "extent": np.full((3, 2), 4, np.int32),
        "optimal": np.full(3, np.nan, np.float32), "resolution": np.ones(3, np.float32),
        "map_id": np.array([0, 1, 0], np.int32), "family_id": np.zeros(3, np.int32),
        "occupancy_index": np.array([0, 1, 0], np.int32),
        "occupancy_bits": np.packbits(occ[[0, 1]].reshape(2, -1), axis=1),
    }
    header = {"format": "pbjax.problems", "version": 1, "batch": 3, "shape": [4, 4],
              "fields": {k: {"dtype": str(v.dtype), "shape": list(v.shape)} for k, v in arrays.items()
                         if k != "occupancy_bits"},
              "families": ["gen"], "map_names": [], "metadata": {"seed": 1}, "pbjax_version": "0.1.0"}
    np.savez_compressed(tmp_path / "old.npz", header=np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays)
    q, meta = load_problems(tmp_path / "old.npz")
    assert meta == {"seed": 1} and q.batch_size == 3 and q.num_maps == 2
    np.testing.assert_array_equal(np.asarray(q.occupancy), occ)
    np.testing.assert_array_equal(np.asarray(q.goal), goal)
    assert q.families == ("gen",) and np.asarray(q.map_id).tolist() == [0, 1, 0]
