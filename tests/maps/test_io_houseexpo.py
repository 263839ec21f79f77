"""HouseExpo rasterisation: hand-computed rectangle, matplotlib point-in-polygon oracle, bad files."""

import json

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from pbjax.maps.io import MapFormatError, load_houseexpo_problems, read_houseexpo


@pytest.mark.parametrize("res,shape,free", [
    (0.1, (38, 55), 51 * 34),    # centres on both edges (walls): 5.2/r - 1 by 3.5/r - 1 free, + 1 margin
    (0.05, (73, 107), 103 * 69),
    # r = 0.5: x centres -0.5, 0 (wall), 0.5 .. 5.0, 5.5; the edge x = 5.2 crosses the 5.0 cell -> 9 free
    # columns; y is aligned (3.5 / 0.5 = 7) -> 6 free rows
    (0.5, (10, 14), 9 * 6),
])
def test_empty_rectangle_by_hand(data, res, shape, free):
    """5.2 m x 3.5 m rectangle, grid shifted half a cell so the bounding box runs through centres."""
    occ, meta = read_houseexpo(data / "houseexpo" / "empty.json", res)
    assert occ.shape == shape
    assert int((~occ).sum()) == free
    assert occ[:2].all() and occ[-2:].all() and occ[:, :2].all() and occ[:, -2:].all()
    assert meta["id"] == "empty" and meta["family"] == "houseexpo"


@pytest.mark.parametrize("name", ["house_expo_room_0000.json", "0a1b29dba355df2ab02630133187bfab.json"])
@pytest.mark.parametrize("res", [0.1, 0.05])
def test_real_plans_against_matplotlib(data, name, res):
    path = data / "houseexpo" / name
    occ, meta = read_houseexpo(path, res)
    verts = np.asarray(json.loads(path.read_text())["verts"], float)
    h, w = occ.shape
    x0, y0 = meta["origin"]
    rr, cc = np.mgrid[0:h, 0:w]
    centres = np.stack([x0 + (cc + 0.5) * res, y0 + (h - rr - 0.5) * res], -1).reshape(-1, 2)
    inside = MplPath(verts).contains_points(centres).reshape(h, w)
    free = ~occ
    assert not (free & ~inside).any()  # every free cell centre is inside the plan
    # the rest of the interior is the one-cell wall along the boundary: bounded by the perimeter
    perim = np.sum(np.linalg.norm(np.diff(np.vstack([verts, verts[:1]]), axis=0), axis=1))
    wall = inside & occ
    assert wall.sum() <= 2 * perim / res + 4 * len(verts)
    # free area is the polygon area minus about half a wall cell per boundary cell
    area = 0.5 * abs(np.dot(verts[:, 0], np.roll(verts[:, 1], -1)) - np.dot(verts[:, 1], np.roll(verts[:, 0], -1)))
    assert abs(free.sum() * res**2 - area) <= (perim / res + 4 * len(verts)) * res**2
    # no free cell touches the outside (walls close the plan), 8-neighbourhood
    pad = np.pad(~inside, 1, constant_values=True)
    outside_near = np.zeros_like(inside)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            outside_near |= pad[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
    assert not (free & outside_near & ~inside).any()


def test_problems(data):
    p = load_houseexpo_problems(data / "houseexpo" / "empty.json", [[2, 2]], [[35, 52]], resolution=0.1)
    assert p.shape == (64, 64) and np.asarray(p.extent).tolist() == [[38, 55]]
    assert float(p.resolution[0]) == pytest.approx(0.1) and p.map_names == ("empty",)
    with pytest.raises(ValueError, match="blocked"):
        load_houseexpo_problems(data / "houseexpo" / "empty.json", [[1, 1]], [[2, 2]])


@pytest.mark.parametrize("text,msg", [
    ('{"verts": [[0, 0], [1, 0]', "invalid JSON"),
    ('{"id": "x"}', "no 'verts'"),
    ('{"verts": [[0, 0], [1, 0]]}', "at least 3"),
    ('{"verts": [[0, 0], [1, "a"], [1, 1]]}', "verts"),
    ('{"verts": [[0, 0], [1, 0], [1, Infinity]]}', "non-finite"),
])
def test_malformed(tmp_path, text, msg):
    (tmp_path / "h.json").write_text(text)
    with pytest.raises(MapFormatError, match=msg) as e:
        read_houseexpo(tmp_path / "h.json")
    assert e.value.path == str(tmp_path / "h.json")


def test_plan_too_large_is_refused_before_rasterising(tmp_path, data):
    (tmp_path / "huge.json").write_text('{"verts": [[0, 0], [100000, 0], [100000, 100000], [0, 100000]]}')
    with pytest.raises(MapFormatError, match=r"huge\.json: the plan \(100000 m x 100000 m at 0.1 m per cell\) is "
                                             r"1000003 x 1000003 = 1,000,006,000,009 cells .*more than max_cells=1,073,741,824"):
        read_houseexpo(tmp_path / "huge.json")
    # the cap is a keyword: empty.json at 0.1 m is 38 x 55 = 2090 cells (test_empty_rectangle_by_hand)
    empty = data / "houseexpo" / "empty.json"
    with pytest.raises(MapFormatError, match="= 2,090 cells .*more than max_cells=2,089"):
        read_houseexpo(empty, 0.1, max_cells=2089)
    assert read_houseexpo(empty, 0.1, max_cells=2090)[0].shape == (38, 55)
    with pytest.raises(MapFormatError, match="max_cells=2,089"):
        load_houseexpo_problems(empty, [[2, 2]], [[35, 52]], max_cells=2089)
