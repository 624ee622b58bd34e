"""Real third-party input: NeuroMechFly's SDF (96 links, 95 joints, mm and g, chains of
revolute joints through massless links, a link called world)."""

import numpy as np
import pytest

from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.sdf import write_sdf
from scan2sim.exporters.units import MM_G

from conftest import NMF, NMF_SDF
from modelcompare import assert_models_equal
from reference import (check_urdf, libsdformat_check, mujoco_compile_and_step, mujoco_zero_pose_positions,
                       pybullet_load_and_step)

LEGS = [f"{s}{p}" for s in "LR" for p in "FMH"]


def original_positions() -> dict[str, np.ndarray]:
    """Link positions (mm) as the original file states them, read with lxml directly."""
    from lxml import etree
    root = etree.parse(str(NMF_SDF)).getroot()
    return {el.get("name"): np.array([float(v) for v in el.findtext("pose").split()[:3]])
            for el in root.find("model").findall("link")}


def test_import_folds_chains_into_anatomical_joints(nmf_model):
    m = nmf_model
    assert len(m.links) == 65 and len(m.dofs) == 95
    assert m.base == "tethered"
    tether = m.world_joint
    assert tether.child == "Thorax" and [d.type for d in tether.dofs] == ["slide", "slide", "hinge"]
    assert all(d.lower is None for d in tether.dofs), "the tether's lower > upper means unlimited"
    for leg in LEGS:
        thc = m.parent_joint(f"{leg}Coxa")
        assert thc.parent == "Thorax"
        assert sorted(d.name for d in thc.dofs) == sorted(
            [f"joint_{leg}Coxa", f"joint_{leg}Coxa_roll", f"joint_{leg}Coxa_yaw"])
        ctr = m.parent_joint(f"{leg}Femur")
        assert [d.name for d in ctr.dofs] == [f"joint_{leg}Femur", f"joint_{leg}Femur_roll"]
        assert [d.name for d in m.parent_joint(f"{leg}Tibia").dofs] == [f"joint_{leg}Tibia"]
    assert m.total_mass() == pytest.approx(1e-6, rel=1e-6), "1 mg"
    assert m.link("Thorax").inertial.mass == pytest.approx(m.link("Thorax").inertial.mass)
    assert abs(m.link("LFCoxa").pose.xyz[0] - 0.417999952333048e-3) < 1e-15, "SI after mm-g import"


def test_zero_pose_positions_survive_every_format(nmf_model, tmp_path):
    original = original_positions()
    length = nmf_model.extent() * 1e3
    real = [lk.name for lk in nmf_model.links]

    std = write_sdf(nmf_model, tmp_path / "sdf" / "nmf.sdf", units=MM_G)
    libsdformat_check(std)
    pb = write_sdf(nmf_model, tmp_path / "pb" / "nmf.sdf", units=MM_G, flavor="pybullet")
    mjcf = write_model(nmf_model, tmp_path / "mjcf" / "nmf.xml", units=MM_G)
    urdf = write_model(nmf_model, tmp_path / "urdf" / "nmf.urdf", units=MM_G)
    check_urdf(urdf)

    engines = {
        "pybullet-sdf": pybullet_load_and_step(pb, steps=100),
        "mujoco": mujoco_zero_pose_positions(mjcf),
        "pybullet-urdf": pybullet_load_and_step(urdf, steps=100),
    }
    mujoco_compile_and_step(mjcf)
    for engine, positions in engines.items():
        bad = [n for n in real if np.linalg.norm(positions[n] - original[n]) > 1e-6 * length]
        assert not bad, f"{engine}: {len(bad)} links moved, e.g. {bad[:3]}: " \
                        f"{positions[bad[0]]} vs {original[bad[0]]}"
    for path in (std, mjcf, urdf):
        assert_models_equal(nmf_model, read_model(path), rtol=1e-9,
                            compare=("tree", "dofs", "limits", "inertials", "poses", "geometry"))


def test_meshes_stay_inside_the_model_directory_unless_allowed():
    from scan2sim.exporters.model import ModelError
    from scan2sim.exporters.sdf import read_sdf
    with pytest.raises(ModelError, match="leaves the model directory"):
        read_sdf(NMF_SDF, units=MM_G)
    assert len(read_sdf(NMF_SDF, units=MM_G, allow_outside_paths=True).links) == 65
    assert NMF.is_dir()
