"""Warframe voxel maps: header sizes, README blocked counts, scenario checks, malformed files."""

import numpy as np
import pytest

from pbjax.maps.io import MapFormatError, check_scenario, load_voxel, read_voxel_header, read_voxel_map, read_voxel_scen

# README table: X x Y x Z and blocked voxels
VOXEL = {
    "Simple": ((105, 132, 105), 512), "Complex": ((246, 154, 205), 46298),
    "A1": ((896, 390, 255), 123236), "BC1": ((853, 245, 321), 222663), "DA1": ((389, 313, 511), 140501),
    "DB1": ((409, 261, 462), 166123), "EB1": ((445, 306, 617), 163948), "EC2": ((468, 314, 565), 126570),
    "ED1": ((485, 294, 616), 107379), "Full1": ((659, 549, 624), 310049),
}


def _naive_voxels(path):
    """Plain Python reading of the voxel lines (an independent oracle for the axis order)."""
    with open(path) as f:
        next(f)
        return [tuple(int(t) for t in ln.split()) for ln in f if ln.strip()]


def _octile3(d):
    d = np.sort(np.abs(d), axis=1)
    return d[:, 0] * np.sqrt(3) + (d[:, 1] - d[:, 0]) * np.sqrt(2) + (d[:, 2] - d[:, 1])


def _check_map(data, name):
    path = data / "voxel3d" / f"{name}.3dmap"
    (sx, sy, sz), blocked = VOXEL[name]
    assert read_voxel_header(path) == (sx, sy, sz)
    occ, vox = read_voxel_map(path, return_voxels=True)
    assert occ.shape == (sz, sy, sx) and int(occ.sum()) == blocked == len(vox)
    sc = read_voxel_scen(str(path) + ".3dscen", map_size=(sx, sy, sz))
    assert len(sc) == 10000 and sc.map_field[0] == f"{name}.3dmap"
    kept, skipped = check_scenario(sc, occ)
    assert skipped == 0
    # the stated ratio is cost / 3D octile distance: checks the parsed coordinates and costs
    np.testing.assert_allclose(sc.optimal / _octile3(sc.start - sc.goal), sc.ratio, atol=1.5e-3)
    return occ, sc


@pytest.mark.parametrize("name", ["Simple", "Complex"])
def test_small_voxel_maps(data, name):
    occ, sc = _check_map(data, name)
    naive = _naive_voxels(data / "voxel3d" / f"{name}.3dmap")
    ref = np.zeros_like(occ)
    for x, y, z in naive:
        ref[z, y, x] = True
    np.testing.assert_array_equal(occ, ref)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(VOXEL))
def test_all_voxel_maps(data, name):
    _check_map(data, name)


def test_load_voxel_problems(data):
    p, info = load_voxel(data / "voxel3d" / "Simple.3dmap", max_problems=4, pad=64, return_info=True)
    assert p.batch_size == 4 and p.shape == (128, 192, 128) and p.ndim == 3
    assert np.asarray(p.extent).tolist() == [[105, 132, 105]] * 4
    assert p.families == ("warframe",) and p.map_names == ("Simple.3dmap",)
    sc = read_voxel_scen(data / "voxel3d" / "Simple.3dmap.3dscen")
    # first line of the file: 56 76 52 48 85 45 15.31710829 -> (z, y, x)
    assert np.asarray(p.start)[0].tolist() == [52, 76, 56] and np.asarray(p.goal)[0].tolist() == [45, 85, 48]
    np.testing.assert_allclose(np.asarray(p.optimal), sc.optimal[[0, 3333, 6666, 9999]], rtol=1e-6)
    assert np.asarray(p.occupancy)[:, 105:].all() and info["problems"] == {"Simple.3dmap": 4}


def _w(path, text):
    path.write_text(text)
    return path


BAD_MAPS = {
    "header": ("voxels 2 2 2\n0 0 0\n", 1, "voxel X Y Z"),
    "header_int": ("voxel 2 x 2\n", 1, "not integers"),
    "fields": ("voxel 2 2 2\n0 0 0\n1 1\n", 3, "3 whitespace"),
    "nonint": ("voxel 2 2 2\n0 0 0\n1 1 0.5\n", 3, "not a number"),
    "outside": ("voxel 2 2 2\n0 0 0\n\n1 2 1\n", 4, "outside the grid"),
}


@pytest.mark.parametrize("case", sorted(BAD_MAPS))
def test_malformed_voxel_map(tmp_path, case):
    text, line, msg = BAD_MAPS[case]
    path = _w(tmp_path / "m.3dmap", text)
    with pytest.raises(MapFormatError, match=msg) as e:
        read_voxel_map(path)
    assert e.value.line == line and e.value.path == str(path)


BAD_SCENS = {
    "version": ("version 2\nm.3dmap\n0 0 0 1 1 1 1.7 1\n", 1, "version 1"),
    "name": ("version 1\n\n0 0 0 1 1 1 1.7 1\n", 2, "map file name"),
    "fields": ("version 1\nm.3dmap\n0 0 0 1 1 1 1.7\n", 3, "8 whitespace"),
    "float_coord": ("version 1\nm.3dmap\n0 0 0 1 1 1 1.7 1\n0 0.5 0 1 1 1 1.7 1\n", 4, "integers"),
    "text": ("version 1\nm.3dmap\n0 0 0 1 1 one 1.7 1\n", 3, "not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENS))
def test_malformed_voxel_scen(tmp_path, case):
    text, line, msg = BAD_SCENS[case]
    path = _w(tmp_path / "m.3dmap.3dscen", text)
    with pytest.raises(MapFormatError, match=msg) as e:
        read_voxel_scen(path)
    assert e.value.line == line


def test_voxel_scen_against_map(tmp_path):
    _w(tmp_path / "m.3dmap", "voxel 3 2 2\n2 1 1\n")  # x=2 y=1 z=1 blocked
    _w(tmp_path / "m.3dmap.3dscen", "version 1\nm.3dmap\n0 0 0 1 1 1 1.7320508 1\n0 0 0 2 1 1 2.4 1\n")
    with pytest.raises(MapFormatError, match="blocked") as e:
        load_voxel(tmp_path / "m.3dmap")
    assert e.value.line == 4
    with pytest.warns(UserWarning, match="skipped 1"):
        p = load_voxel(tmp_path / "m.3dmap", skip_blocked=True)
    assert p.shape == (2, 2, 3) and np.asarray(p.goal).tolist() == [[1, 1, 1]]
    _w(tmp_path / "m.3dmap.3dscen", "version 1\nm.3dmap\n0 0 0 3 1 1 2.4 1\n")
    with pytest.raises(MapFormatError, match="outside"):
        load_voxel(tmp_path / "m.3dmap")


def test_crlf_voxel_files(tmp_path):
    (tmp_path / "c.3dmap").write_bytes(b"voxel 3 2 2\r\n2 1 1\r\n0 0 0\r\n")
    (tmp_path / "c.3dmap.3dscen").write_bytes(b"version 1\r\nc.3dmap\r\n1 0 0 1 1 1 1.4142 1\r\n")
    occ = read_voxel_map(tmp_path / "c.3dmap")
    assert np.argwhere(occ).tolist() == [[0, 0, 0], [1, 1, 2]]  # x y z -> [z, y, x]
    p = load_voxel(tmp_path / "c.3dmap")
    assert np.asarray(p.start).tolist() == [[0, 0, 1]] and p.map_names == ("c.3dmap",)


def test_all_problems_of_a_voxel_map_share_it(data):
    """All 10,000 problems of Simple (1.46 M voxels) index one copy of the map: a table of one
    row, where a copy per problem would take 14.6 GB."""
    p = load_voxel(data / "voxel3d" / "Simple.3dmap")
    assert p.batch_size == 10000 and p.num_maps == 1 and p.maps.shape == (1, 105, 132, 105)
    assert (np.asarray(p.map_index) == 0).all()
    np.testing.assert_array_equal(np.asarray(p.maps[0]), read_voxel_map(data / "voxel3d" / "Simple.3dmap"))
    chunk = p[4000:4010]
    assert chunk.num_maps == 1 and chunk.occupancy.shape == (10, 105, 132, 105)


def test_voxel_header_too_large_is_refused_before_allocating(tmp_path):
    path = _w(tmp_path / "huge.3dmap", "voxel 100000 100000 100000\n0 0 0\n")
    with pytest.raises(MapFormatError, match=r"huge\.3dmap:1: the voxel grid is 100000 x 100000 x 100000 = "
                                             r"1,000,000,000,000,000 cells .*more than max_cells=1,073,741,824") as e:
        read_voxel_map(path)
    assert e.value.line == 1
    # the cap is a keyword: a 3 x 2 x 2 grid has 12 cells
    small = _w(tmp_path / "s.3dmap", "voxel 3 2 2\n2 1 1\n")
    with pytest.raises(MapFormatError, match="= 12 cells .*more than max_cells=11"):
        read_voxel_map(small, max_cells=11)
    assert read_voxel_map(small, max_cells=12).shape == (2, 2, 3)
    _w(tmp_path / "s.3dmap.3dscen", "version 1\ns.3dmap\n0 0 0 1 1 1 1.7320508 1\n")
    with pytest.raises(MapFormatError, match="max_cells=11"):
        load_voxel(small, max_cells=11)
    assert load_voxel(small, max_cells=12).shape == (2, 2, 3)
