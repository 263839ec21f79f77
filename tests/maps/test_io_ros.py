"""ROS map_server maps: every shared map, hand-computed conversions, malformed files."""

import numpy as np
import pytest
from PIL import Image

from pbjax.maps.io import (
    MapFormatError,
    load_ros,
    load_ros_problems,
    parse_map_yaml,
    read_pgm,
    ros_cell_to_world,
    ros_world_to_cell,
)

YAML = "image: {img}\nresolution: 0.5\norigin: [1.0, -2.0, 0.0]\nnegate: {neg}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"


def _image_size(path):
    """(H, W) from the image header: PGM text header or PIL (independent of read_pgm)."""
    if str(path).endswith(".pgm"):
        toks = []
        with open(path, "rb") as f:
            for ln in f:
                toks += ln.split(b"#")[0].split()
                if len(toks) >= 4:
                    return int(toks[2]), int(toks[1])
    with Image.open(path) as im:
        return im.size[1], im.size[0]


def test_every_ros_map(data):
    yamls = sorted((data / "ros_maps").rglob("*.yaml"))
    assert len(yamls) == 10
    for y in yamls:
        occ, meta = load_ros(y)
        assert occ.dtype == bool and occ.shape == _image_size(meta["image"])
        raw = parse_map_yaml(y)
        assert meta["resolution"] == raw["resolution"] and meta["origin"] == tuple(raw["origin"])
        v = meta["values"]
        assert set(np.unique(v)) <= {-1, 0, 100}
        np.testing.assert_array_equal(occ, v != 0)  # unknown = blocked by default
        occ_free, _ = load_ros(y, unknown="free")
        np.testing.assert_array_equal(occ_free, v == 100)
    assert parse_map_yaml(data / "ros_maps" / "navigation2" / "testmap.yaml")["mode"] == "trinary"


def test_testmap_values_by_hand(data):
    """testmap.png: RGB, pure black (occupied) / white (free); yaw 1.0, quoted strings."""
    occ, meta = load_ros(data / "ros_maps" / "navigation2" / "testmap.yaml")
    px = np.asarray(Image.open(data / "ros_maps" / "navigation2" / "testmap.png")).astype(float).mean(axis=2)
    np.testing.assert_array_equal(occ, px < 128)
    assert occ[0, 0] and not occ[0, 1] and occ[1, 6] and not occ[9, 0]
    assert meta["origin"] == (2.0, 3.0, 1.0)
    cells = np.array([[0, 0], [9, 9], [3, 7]])
    np.testing.assert_array_equal(ros_world_to_cell(meta, ros_cell_to_world(meta, cells)), cells)


def test_stata_world_cell_roundtrip(data):
    _, meta = load_ros(data / "ros_maps" / "f1tenth_simulator" / "stata_basement.yaml")
    cells = np.array([[0, 0], [1299, 1729], [650, 17]])
    np.testing.assert_array_equal(ros_world_to_cell(meta, ros_cell_to_world(meta, cells)), cells)


def _pgm_p5(path, px, maxval=255):
    px = np.asarray(px)
    body = px.astype(">u2").tobytes() if maxval > 255 else px.astype(np.uint8).tobytes()
    path.write_bytes(b"P5\n# a comment\n%d %d\n%d\n" % (px.shape[1], px.shape[0], maxval) + body)
    return path


PIX = np.array([[0, 100, 205], [230, 254, 255]])
# occ = (255 - p) / 255 = 1, .608, .196, .098, .0039, 0 -> trinary: 100, -1, -1(0.196 is not < 0.196), 0, 0, 0
TRINARY = [[100, -1, -1], [0, 0, 0]]


def test_trinary_by_hand(tmp_path):
    _pgm_p5(tmp_path / "m.pgm", PIX)
    (tmp_path / "m.yaml").write_text(YAML.format(img="m.pgm", neg=0, extra=""))
    occ, meta = load_ros(tmp_path / "m.yaml")
    np.testing.assert_array_equal(meta["values"], TRINARY)
    np.testing.assert_array_equal(occ, [[1, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(load_ros(tmp_path / "m.yaml", unknown="free")[0], [[1, 0, 0], [0, 0, 0]])
    # negate: occ = p / 255 = 0, .39, .80, .90, .996, 1
    (tmp_path / "n.yaml").write_text(YAML.format(img="m.pgm", neg=1, extra=""))
    np.testing.assert_array_equal(load_ros(tmp_path / "n.yaml")[1]["values"], [[0, -1, 100], [100, 100, 100]])


def test_scale_raw_and_p2_16bit(tmp_path):
    _pgm_p5(tmp_path / "m.pgm", PIX)
    (tmp_path / "s.yaml").write_text(YAML.format(img="m.pgm", neg=0, extra="mode: scale\n"))
    # occ .608 -> rint(99 * (.608 - .196) / (.65 - .196)) = 90; occ .196 -> rint(99*(0.19608-0.196)/0.454) = 0
    np.testing.assert_array_equal(load_ros(tmp_path / "s.yaml")[1]["values"], [[100, 90, 0], [0, 0, 0]])
    (tmp_path / "r.yaml").write_text(YAML.format(img="m.pgm", neg=0, extra="mode: 'raw'  # comment\n"))
    np.testing.assert_array_equal(load_ros(tmp_path / "r.yaml")[1]["values"], [[0, 100, 205], [230, 254, -1]])
    # the same image as 16-bit P5 and as P2 text
    _pgm_p5(tmp_path / "m16.pgm", PIX * 257, maxval=65535)
    (tmp_path / "m2.pgm").write_text("P2\n3 2\n255\n" + " ".join(map(str, PIX.ravel())) + "\n")
    for img in ("m16.pgm", "m2.pgm"):
        (tmp_path / "t.yaml").write_text(YAML.format(img=img, neg=0, extra=""))
        np.testing.assert_array_equal(load_ros(tmp_path / "t.yaml")[1]["values"], TRINARY)
    px, maxval = read_pgm(tmp_path / "m16.pgm")
    assert px.dtype == np.uint16 and maxval == 65535 and px[1, 2] == 65535


def test_rgb_png_channels_averaged(tmp_path):
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 0] = (0, 255, 255)    # mean 170 -> occ .333 -> unknown
    rgb[0, 1] = (255, 255, 255)  # free
    rgb[1, 0] = (0, 0, 30)       # mean 10 -> occ .96 -> occupied
    rgb[1, 1] = (250, 255, 254)  # free
    Image.fromarray(rgb).save(tmp_path / "c.png")
    (tmp_path / "c.yaml").write_text(YAML.format(img='"c.png"', neg=0, extra=""))
    occ, meta = load_ros(tmp_path / "c.yaml")
    np.testing.assert_array_equal(meta["values"], [[-1, 0], [100, 0]])
    p = load_ros_problems(tmp_path / "c.yaml", [[0, 1]], [[1, 1]], pad=4)
    assert p.shape == (4, 4) and float(p.resolution[0]) == 0.5 and p.families == ("ros",)
    # world: lower-left pixel corner at origin (1, -2); cell (1, 1) centre = (1 + 0.75, -2 + 0.25)
    p2 = load_ros_problems(tmp_path / "c.yaml", [[1.25, -1.25]], [[1.75, -1.75]], world=True, pad=None,
                           unknown="free")
    assert np.asarray(p2.start).tolist() == [[0, 0]] and np.asarray(p2.goal).tolist() == [[1, 1]]
    with pytest.raises(ValueError, match="blocked"):  # (0, 0) is unknown, blocked by default
        load_ros_problems(tmp_path / "c.yaml", [[0, 0]], [[1, 1]])


BAD_YAML = {
    "missing": ("image: m.pgm\nresolution: 0.5\n", None, "missing key"),
    "noline": (YAML.format(img="m.pgm", neg=0, extra="just text\n"), 7, "key: value"),
    "dup": (YAML.format(img="m.pgm", neg=0, extra="negate: 1\n"), 7, "duplicate"),
    "list": (YAML.format(img="m.pgm", neg=0, extra="").replace("[1.0, -2.0, 0.0]", "[1.0, -2.0"), 3, "unterminated"),
    "quote": (YAML.format(img='"m.pgm', neg=0, extra=""), 1, "unterminated"),
    "nested": (YAML.format(img="m.pgm", neg=0, extra="extra:\n  a: 1\n"), 7, "empty value"),
    "indented": (YAML.format(img="m.pgm", neg=0, extra="  a: 1\n"), 7, "indented"),
    "mode": (YAML.format(img="m.pgm", neg=0, extra="mode: fancy\n"), None, "mode"),
    "thresh": (YAML.format(img="m.pgm", neg=0, extra="").replace("free_thresh: 0.196", "free_thresh: 0.7"), None,
               "below occupied"),
    "origin": (YAML.format(img="m.pgm", neg=0, extra="").replace("[1.0, -2.0, 0.0]", "[1.0, -2.0]"), None, "origin"),
    "resolution": (YAML.format(img="m.pgm", neg=0, extra="").replace("0.5", "-1"), None, "resolution"),
    "negate": (YAML.format(img="m.pgm", neg=2, extra=""), None, "negate"),
}


@pytest.mark.parametrize("case", sorted(BAD_YAML))
def test_malformed_yaml(tmp_path, case):
    text, line, msg = BAD_YAML[case]
    _pgm_p5(tmp_path / "m.pgm", PIX)
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapFormatError, match=msg) as e:
        load_ros(tmp_path / "m.yaml")
    assert e.value.line == line and e.value.path == str(tmp_path / "m.yaml")


@pytest.mark.parametrize("content,msg", [
    (b"P6\n3 2\n255\n" + bytes(18), "not a PGM"),
    (b"P5\n3 2\n255\n" + bytes(5), "truncated PGM"),
    (b"P5\n3 \n", "truncated PGM header"),
    (b"P5\n3 x\n255\n", "bad PGM header"),
    (b"P2\n3 2\n255\n1 2 3\n", "truncated PGM"),
    (b"P2\n3 2\n9\n1 2 3 4 5 10\n", "exceeds maxval"),
])
def test_malformed_pgm(tmp_path, content, msg):
    (tmp_path / "m.pgm").write_bytes(content)
    (tmp_path / "m.yaml").write_text(YAML.format(img="m.pgm", neg=0, extra=""))
    with pytest.raises(MapFormatError, match=msg) as e:
        load_ros(tmp_path / "m.yaml")
    assert e.value.path == str(tmp_path / "m.pgm")


def test_bad_png_and_missing_image(tmp_path):
    (tmp_path / "m.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(10))
    (tmp_path / "m.yaml").write_text(YAML.format(img="m.png", neg=0, extra=""))
    with pytest.raises(MapFormatError, match="cannot read the image"):
        load_ros(tmp_path / "m.yaml")
    (tmp_path / "m.yaml").write_text(YAML.format(img="gone.png", neg=0, extra=""))
    with pytest.raises(FileNotFoundError, match="gone.png"):
        load_ros(tmp_path / "m.yaml")
