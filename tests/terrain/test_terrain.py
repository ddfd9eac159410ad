"""Terrain builders and YAML I/O."""
import numpy as np
import pytest

from cfmpfc.terrain import BUILDERS, Terrain, beam, blocks, stairs, stepping_stones


def test_stepping_stones_follow_table_5_1():
    d_min = 0.4
    t = stepping_stones(np.random.default_rng(0), d_min=d_min)
    stones = t.boxes[1:-1]
    assert len(stones) == 15
    for b in stones:
        assert d_min - 1e-12 <= b.size[0] <= d_min + 0.05 + 1e-12
        assert d_min - 1e-12 <= b.size[1] <= d_min + 0.05 + 1e-12
        assert abs(b.top) <= 0.075 + 1e-12
    # same seed, same terrain; other seed, other terrain
    again = stepping_stones(np.random.default_rng(0), d_min=d_min)
    np.testing.assert_array_equal(again.boxes[3].center, t.boxes[3].center)
    other = stepping_stones(np.random.default_rng(1), d_min=d_min)
    assert not np.allclose(other.boxes[3].center, t.boxes[3].center)
    # footholds are the top faces shrunk by the margin
    face, hold = t.surfaces[2], t.footholds[2]
    assert hold.area == pytest.approx((stones[1].size[0] - 2 * t.margin) * (stones[1].size[1] - 2 * t.margin))
    assert face.contains(hold.centroid)


def test_other_builders_have_expected_geometry():
    b = beam()
    assert b.boxes[1].size[0] == pytest.approx(8.0) and b.boxes[1].size[1] == pytest.approx(0.23)
    s = stairs(depth=0.27, rise=0.15, steps=4, up=True)
    tops = [box.top for box in s.boxes]
    np.testing.assert_allclose(tops, [0, 0.15, 0.30, 0.45, 0.60, 0.60])
    down = stairs(up=False, steps=2)
    assert down.boxes[-1].top == pytest.approx(-0.30)
    k = blocks(height=0.25)
    assert max(box.top for box in k.boxes) == pytest.approx(0.25)
    for name, build in BUILDERS.items():
        t = build(np.random.default_rng(0)) if name == "stones" else build()
        assert len(t.footholds) >= 1 and t.footholds.height_at(t.start[:2]) == pytest.approx(t.start[2])


def test_yaml_roundtrip(tmp_path):
    t = stepping_stones(np.random.default_rng(5), d_min=0.5)
    path = tmp_path / "t.yaml"
    t.save(path)
    u = Terrain.load(path)
    assert u.name == t.name and len(u.boxes) == len(t.boxes)
    np.testing.assert_allclose(u.footholds[4].vertices, t.footholds[4].vertices)


@pytest.mark.parametrize("text,match", [
    ("- 1\n- 2\n", "mapping at the top level"),
    ("name: x\nboxes: []\n", "goal_x"),
    ("name: x\ngoal_x: 1\nboxes: [{center: [0, 0], size: [1, 1, 1]}]\n", r"boxes\[0\]\.center"),
    ("name: x\ngoal_x: 1\nboxes: [{center: [0, 0, 0], size: [1, -1, 1]}]\n", r"boxes\[0\]\.size"),
    ("name: x\ngoal_x: 1\nboxes: [{center: [0, 0, 0]}]\n", r"boxes\[0\]"),
    ("name: x\ngoal_x: abc\nboxes: [{center: [0, 0, 0], size: [1, 1, 1]}]\n", "numeric"),
    ("name: [x\n", "not valid YAML"),
])
def test_malformed_file_names_the_field(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        Terrain.load(path)
