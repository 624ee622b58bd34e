"""`scan2sim addon build` writes an extension zip that installs through
Blender's own extension install (and the legacy add-on install) in a fresh
bpy, enables, registers its panels and operators, and disables cleanly."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from scan2sim.cli import main

pytestmark = pytest.mark.slow
CACHE = Path(os.environ.get("SCAN2SIM_WHEEL_CACHE", Path.home() / ".cache" / "scan2sim" / "wheels" / "addon"))


@pytest.fixture(scope="module")
def addon_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("addon")
    os.environ.setdefault("SCAN2SIM_WHEEL_CACHE", str(CACHE))
    assert main(["addon", "build", "--out", str(out)]) == 0
    return out / "scan2sim-0.1.0.zip"


def test_zip_holds_manifest_entry_point_and_wheels_for_every_platform(addon_zip):
    from scan2sim.blender_addon.packaging.package import manifest_text
    names = zipfile.ZipFile(addon_zip).namelist()
    assert "scan2sim_addon/blender_manifest.toml" in names and "scan2sim_addon/__init__.py" in names
    wheels = [n.rsplit("/", 1)[1] for n in names if n.endswith(".whl")]
    assert not any(w.startswith("numpy") for w in wheels), "Blender ships numpy"
    for dist in ("scan2sim", "lxml", "trimesh", "jsonschema", "pyyaml", "rpds_py", "h5py"):
        assert any(w.lower().startswith(dist + "-") for w in wheels), dist
    from scan2sim.blender_addon.packaging.package import PLATFORMS, _blender_platforms, _wheel_platform
    for platform in PLATFORMS:
        for cp in ("cp311", "cp313"):  # Blender 4.2 to 5.0, and 5.1 on (5.2 LTS)
            for dist in ("lxml", "h5py", "pyyaml", "rpds_py"):
                assert any(platform in _blender_platforms(_wheel_platform(w)) and f"-{cp}-{cp}-" in w
                           for w in wheels if w.startswith(dist + "-")), (dist, cp, platform)
    text = manifest_text(addon_zip)
    assert 'blender_version_min = "4.2.0"' in text and 'schema_version = "1.0.0"' in text
    for w in wheels:
        assert f'"./wheels/{w}"' in text
    init = zipfile.ZipFile(addon_zip).read("scan2sim_addon/__init__.py").decode()
    assert "bl_info" in init and "def register" in init


def test_bad_platform_is_one_clear_error(tmp_path, capsys):
    assert main(["addon", "build", "--out", str(tmp_path), "--platform", "amiga"]) == 2
    assert "invalid choice: 'amiga'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_missing_wheels_offline_is_one_clear_error(tmp_path, capsys):
    assert main(["addon", "build", "--out", str(tmp_path / "out"), "--wheels", str(tmp_path / "none"),
                 "--offline"]) == 2
    assert "no wheel of lxml==" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


INSTALL = """
import sys
sys.path.append(sys.argv[1])
import bpy
try:
    import scan2sim
    raise SystemExit("scan2sim importable before the install: the test would prove nothing")
except ImportError:
    pass
mode, zip_path = sys.argv[2], sys.argv[3]
if mode == "extension":
    assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                    enable_on_install=True) == {"FINISHED"}
    module = "bl_ext.user_default.scan2sim"
else:
    assert bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True) == {"FINISHED"}
    bpy.ops.preferences.addon_enable(module="scan2sim_addon")
    module = "scan2sim_addon"
import scan2sim
assert scan2sim.__file__.startswith(sys.argv[4]), scan2sim.__file__
import os  # h5py is bundled for "Load log" (this venv has its own too, which may come first on sys.path)
assert any(d.endswith(os.path.join("h5py", "_hl")) and "files.py" in f for d, _, f in os.walk(sys.argv[4])), \
    "the h5py wheel was not installed"
assert module in bpy.context.preferences.addons, [a.module for a in bpy.context.preferences.addons]
for name in ("SCAN2SIM_PT_import", "SCAN2SIM_PT_rig", "SCAN2SIM_PT_physics", "SCAN2SIM_PT_check", "SCAN2SIM_PT_export",
             "SCAN2SIM_PT_simulate"):
    cls = getattr(bpy.types, name)
    assert cls.bl_category == "scan2sim" and cls.bl_region_type == "UI", name
for op in ("import_model", "export_model", "check", "add_dof", "mirror", "set_masses", "show_inertia", "auto_rig",
           "import_scan", "load_log", "simulate"):
    assert hasattr(bpy.ops.scan2sim, op) and getattr(bpy.ops.scan2sim, op).get_rna_type(), op
for ob in list(bpy.data.objects):
    bpy.data.objects.remove(ob)
import tempfile
from scan2sim.exporters.sample import sample_model
from scan2sim.exporters.model_json import write_model_json
d = tempfile.mkdtemp()
write_model_json(sample_model(d + "/m"), d + "/dir")
assert bpy.ops.scan2sim.import_model(filepath=d + "/dir/model.json") == {"FINISHED"}
assert bpy.ops.scan2sim.export_model(filepath=d + "/out.sdf", units="mm-g") == {"FINISHED"}
bpy.ops.preferences.addon_disable(module=module)
assert module not in bpy.context.preferences.addons
assert not hasattr(bpy.types, "SCAN2SIM_PT_rig")
try:
    bpy.ops.scan2sim.check()
    raise SystemExit("operator still registered after disable")
except AttributeError:
    pass
print("INSTALL-OK", bpy.app.version_string)
"""


@pytest.mark.parametrize("mode", ["extension", "legacy"])
def test_zip_installs_enables_registers_and_disables_in_a_fresh_blender(addon_zip, tmp_path, mode):
    if importlib.util.find_spec("bpy") is None:
        pytest.skip("needs the bpy module")
    site = sysconfig.get_paths()["purelib"]
    resources = tmp_path / "blender_user"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(resources), "PYTHONPATH": ""}
    # -S: no .pth files, so the editable scan2sim of this venv is invisible; bpy comes from site-packages.
    r = subprocess.run([sys.executable, "-S", "-c", INSTALL, site, mode, str(addon_zip), str(resources)],
                       capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert r.returncode == 0 and "INSTALL-OK" in r.stdout, f"{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
