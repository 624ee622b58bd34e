"""Round trip on real data: NeuroMechFly's SDF into Blender and out again as SDF
and MJCF, with the same links, DoFs, limits, masses and zero-pose positions."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from conftest import NMF, NMF_SDF  # noqa: E402

from scan2sim.exporters.formats import read_model  # noqa: E402
from scan2sim.exporters.units import MM_G  # noqa: E402

pytestmark = [pytest.mark.blender, pytest.mark.slow]


def test_neuromechfly_sdf_round_trips_through_blender(addon, tmp_path):
    if not NMF_SDF.exists():
        pytest.skip(f"NeuroMechFly data not found at {NMF}")
    from scan2sim.blender_addon.adapters.export import export_rig
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ref = read_model(NMF_SDF, units=MM_G, model_dir=NMF)
    assert bpy.ops.scan2sim.import_model(filepath=str(NMF_SDF), units="mm-g", model_dir=str(NMF)) == {"FINISHED"}
    arm = bpy.context.object
    length = ref.extent()
    for fmt, name in (("sdf", "nmf.sdf"), ("mjcf", "nmf.xml")):
        out, _ = export_rig(arm, tmp_path / fmt / name, fmt, "mm-g")
        back = read_model(out)
        assert sorted(lk.name for lk in back.links) == sorted(lk.name for lk in ref.links), fmt
        assert {j.child: j.parent for j in back.joints} == {j.child: j.parent for j in ref.joints}, fmt
        assert back.base == ref.base
        for j in ref.joints:
            k = back.parent_joint(j.child)
            assert [(d.name, d.type) for d in k.dofs] == [(d.name, d.type) for d in j.dofs], (fmt, j.name)
            fj, fk = ref.link(j.child).pose @ j.pose, back.link(k.child).pose @ k.pose
            assert np.linalg.norm(np.subtract(fj.xyz, fk.xyz)) <= 1e-6 * length, (fmt, j.name)
            for d, e in zip(j.dofs, k.dofs):
                assert np.allclose(fj.rotation @ d.axis, fk.rotation @ e.axis, atol=1e-6), (fmt, d.name)
                for attr in ("lower", "upper"):
                    a, b = getattr(d, attr), getattr(e, attr)
                    assert (a is None and b is None) or abs(a - b) <= 1e-6 * max(1.0, abs(a)), (fmt, d.name, attr)
        for lk in ref.links:
            other = back.link(lk.name)
            assert np.linalg.norm(np.subtract(lk.pose.xyz, other.pose.xyz)) <= 1e-6 * length, (fmt, lk.name)
            if lk.inertial is not None:
                assert other.inertial.mass == pytest.approx(lk.inertial.mass, rel=1e-6), (fmt, lk.name)
