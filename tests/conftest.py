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
