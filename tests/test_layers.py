"""The layer rules of DESIGN.md, read from the import statements of every module."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMULATORS = {"pybullet", "mujoco", "pybullet_data", "dm_control"}
FORBIDDEN = {
    "exporters": {"bpy", "bmesh", "mathutils", *SIMULATORS, "scan2sim.mesh_pipeline", "scan2sim.headless",
                  "scan2sim.blender_addon"},
    "mesh_pipeline": {"bpy", "bmesh", "mathutils", *SIMULATORS, "scan2sim.headless", "scan2sim.blender_addon"},
    "blender_addon": {*SIMULATORS, "scan2sim.headless"},
    "headless": {"bpy", "bmesh", "mathutils", "scan2sim.blender_addon"},
}
# The render job alone may drive Blender (DESIGN.md, "Layers").
RENDER_JOB = {"bpy", "bmesh", "mathutils", "scan2sim.blender_addon"}


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def violations(folder: str) -> list[str]:
    out = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        allowed_extra = RENDER_JOB if folder == "headless" and path.stem.startswith("render") else set()
        for name in imports_of(path):
            for bad in FORBIDDEN[folder] - allowed_extra:
                if name == bad or name.startswith(bad + "."):
                    out.append(f"{path.relative_to(ROOT)} imports {name}")
    return out


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_layer_rules(folder):
    assert (ROOT / folder / "__init__.py").is_file(), f"{folder}/ is not a package"
    assert violations(folder) == []


def test_the_checker_sees_a_violation(tmp_path, monkeypatch):
    bad = tmp_path / "exporters"
    bad.mkdir()
    (bad / "x.py").write_text("def f():\n    import mujoco\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert violations("exporters") == ["exporters/x.py imports mujoco"]


def test_one_namespace_in_site_packages():
    import scan2sim.exporters, scan2sim.headless, scan2sim.mesh_pipeline, scan2sim.blender_addon  # noqa: E401
    import importlib.util
    for generic in ("exporters", "headless", "mesh_pipeline", "blender_addon"):
        spec = importlib.util.find_spec(generic)
        assert spec is None or Path(spec.origin).parent.parent == ROOT, f"a top-level module {generic!r} is installed"
