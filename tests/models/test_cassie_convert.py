"""The SDF -> URDF/YAML converter: reproducible output and the stated facts."""

import pytest
import yaml

from cfmpfc.models import cassie_convert as cc

COMMITTED = cc.REPO_OUT_DIR
FILES = ("cassie_fixed_springs.urdf", "cassie_springs.urdf", "cassie.yaml",
         "NOTICE-cassie_description.txt")


def test_regenerate_matches_committed_files_byte_for_byte(tmp_path):
    assert cc.main([str(tmp_path)]) == 0
    for name in FILES:
        assert (tmp_path / name).read_bytes() == (COMMITTED / name).read_bytes(), name


def test_yaml_states_masses_and_rod_lengths():
    desc = yaml.safe_load((COMMITTED / "cassie.yaml").read_text())
    mass = desc["mass"]
    assert mass["dropped"] == pytest.approx(2 * (0.1567 + 0.1261 + 0.1186))
    assert mass["model"] + mass["dropped"] == pytest.approx(mass["sdf_total"])
    assert mass["model"] == pytest.approx(32.1372)
    assert sum(d["mass"] for d in desc["dropped_bodies"]) == pytest.approx(mass["dropped"])
    lengths = {lc["name"]: lc["length"] for lc in desc["loop_closures"]}
    for side in ("left", "right"):
        assert lengths[f"{side}_achilles_rod"] == pytest.approx(0.5012, abs=1e-4)
        assert lengths[f"{side}_plantar_rod"] == pytest.approx(0.35012, abs=1e-4)
    assert len(desc["motors"]) == 10
    assert desc["joints"]["left_knee"]["effort"] == pytest.approx(16 * 12.2)
    assert desc["joints"]["left_knee_spring"]["stiffness"] == 1500


def test_urdf_header_states_dropped_mass_and_meshes_resolve():
    text = (COMMITTED / "cassie_fixed_springs.urdf").read_text()
    assert "dropped 0.8028 kg" in text and "NOTICE-cassie_description.txt" in text
    meshes = cc.cassie_description_dir() / "meshes"
    names = [part.split('"')[0] for part in text.split(f"package://{cc.PACKAGE}/meshes/")[1:]]
    assert names and all((meshes / n).is_file() for n in names)


def test_notice_keeps_the_licence():
    notice = (COMMITTED / "NOTICE-cassie_description.txt").read_text()
    assert "Copyright (c) 2018 Agility Robotics" in notice and "ISC" in notice


def test_bad_sdf_raises_value_error(tmp_path):
    with pytest.raises(ValueError, match="cannot read SDF"):
        cc.read_sdf(tmp_path / "missing.sdf")
    bad = tmp_path / "bad.sdf"
    bad.write_text("<sdf><model name='x'><link")
    with pytest.raises(ValueError, match="cannot read SDF"):
        cc.read_sdf(bad)
    empty = tmp_path / "empty.sdf"
    empty.write_text("<sdf></sdf>")
    with pytest.raises(ValueError, match="no <model>"):
        cc.read_sdf(empty)


def test_rpy_round_trip_near_gimbal_lock():
    import numpy as np
    for rpy in [(0.0, 1.5708, 0.0), (0.3, -0.2, 2.9), (1.5708, 1.3439, 0.0)]:
        R = cc.rpy_to_rot(*rpy)
        assert np.allclose(cc.rpy_to_rot(*cc.rot_to_rpy(R)), R, atol=1e-12)
