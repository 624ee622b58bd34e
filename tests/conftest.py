import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", max_examples=200, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("dev", max_examples=40, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
NMF = SHARED / "data" / "neuromechfly"
NMF_SDF = NMF / "sdf" / "neuromechfly_noLimits.sdf"


@pytest.fixture(scope="session")
def sample(tmp_path_factory):
    from scan2sim.exporters.sample import sample_model
    return sample_model(tmp_path_factory.mktemp("sample_meshes"))


@pytest.fixture(scope="session")
def insect(tmp_path_factory):
    """The README demo's synthetic insect, through the command line: sample -> mesh -> build."""
    from scan2sim.cli import main
    root = tmp_path_factory.mktemp("demo")
    s, parts, model = root / "s", root / "parts", root / "model"
    mesh = ["--threshold", "115", "--second-threshold", "85", "--second-box", "92:99,34:167,10:128"]
    assert main(["sample", "--out", str(s)]) == 0
    assert main(["mesh", str(s / "scan"), *mesh, "--labels", str(s / "labels.npz"), "--out", str(parts)]) == 0
    assert main(["build", str(parts), "--rig", str(s / "rig.yaml"), "--out", str(model)]) == 0
    return model


@pytest.fixture(scope="session")
def nmf_model():
    if not NMF_SDF.exists():
        pytest.skip(f"NeuroMechFly data not found at {NMF}")
    from scan2sim.exporters.sdf import read_sdf
    from scan2sim.exporters.units import MM_G
    return read_sdf(NMF_SDF, units=MM_G, model_dir=NMF)


@pytest.fixture(scope="module")
def addon():
    """The add-on registered in the running bpy (tests that use it importorskip bpy)."""
    pytest.importorskip("bpy")
    from scan2sim.blender_addon import addon as mod
    mod.register("scan2sim_test")
    yield mod
    mod.unregister()


@pytest.fixture
def empty(addon):
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context
