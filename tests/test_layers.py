"""The layer rules of docs/architecture.md, read from that page's table and checked
against every import (absolute and relative) of every module; no import loops
between modules, counting the imports inside functions; and the page's data-flow
picture, each arrow checked against the code."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
PACKAGE = {"exporters": "scan2sim.exporters", "mesh_pipeline": "scan2sim.mesh_pipeline",
           "headless": "scan2sim.headless", "blender_addon": "scan2sim.blender_addon"}


def layer_rules(text: str) -> dict[str, set[str]]:
    """folder -> what its modules must not import, from the table between the layers markers."""
    table = text.split("<!-- layers -->", 1)[1].split("<!-- /layers -->", 1)[0]
    rules = {}
    for row in table.strip().splitlines()[2:]:
        folder, _owns, forbidden = (c.strip() for c in row.strip().strip("|").split("|"))
        rules[folder.strip("`")] = {n.strip() for n in forbidden.split(",") if n.strip()}
    return rules


RULES = layer_rules(DOC.read_text())


def package_of(path: Path) -> str:
    """The dotted package a module file belongs to (`headless/render/job.py` -> scan2sim.headless.render)."""
    rel = path.relative_to(ROOT).parent.parts
    return ".".join([PACKAGE[rel[0]], *rel[1:]])


def imports_of(path: Path) -> set[str]:
    """Every module name a file imports, relative imports resolved against its package."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = package_of(path)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)  # `from . import job`
    return names


def layer_of(path: Path) -> str:
    """The deepest folder of the rules that holds `path`."""
    rel = path.relative_to(ROOT).as_posix()
    return max((f for f in RULES if rel.startswith(f + "/")), key=len)


def violations(folder: str) -> list[str]:
    out = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if layer_of(path) != folder:
            continue
        for name in sorted(imports_of(path)):
            for bad in RULES[folder]:
                if name == bad or name.startswith(bad + "."):
                    out.append(f"{path.relative_to(ROOT)} imports {name}")
    return out


def test_the_rules_cover_every_layer():
    assert set(RULES) == {"exporters", "mesh_pipeline", "headless", "headless/render", "blender_addon"}
    assert all(RULES.values())


@pytest.mark.parametrize("folder", sorted(RULES))
def test_layer_rules(folder):
    assert (ROOT / folder / "__init__.py").is_file(), f"{folder}/ is not a package"
    assert violations(folder) == []


def test_the_checker_sees_a_violation(tmp_path, monkeypatch):
    bad = tmp_path / "headless" / "engines"
    bad.mkdir(parents=True)
    (bad / "x.py").write_text("def f():\n    import bpy\n")
    (bad / "y.py").write_text("from ..render import job\n")
    (bad / "z.py").write_text("from .. import render\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert violations("headless") == ["headless/engines/x.py imports bpy",
                                      "headless/engines/y.py imports scan2sim.headless.render",
                                      "headless/engines/y.py imports scan2sim.headless.render.job",
                                      "headless/engines/z.py imports scan2sim.headless.render"]


def module_of(path: Path) -> str:
    package = package_of(path)
    return package if path.name == "__init__.py" else f"{package}.{path.stem}"


def import_graph() -> dict[str, set[str]]:
    """module -> the modules of this repository it imports, anywhere in its code (its own
    packages aside: Python imports them before it, whatever it says)."""
    paths = [p for folder in PACKAGE for p in (ROOT / folder).rglob("*.py")]
    modules = {module_of(p): p for p in paths}
    return {m: {n for n in imports_of(p) if n in modules and n != m and not m.startswith(n + ".")}
            for m, p in modules.items()}


def loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan, without recursion)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            node, edges = work[-1]
            for nxt in edges:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]
                    counter[0] += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    group = []
                    while True:
                        m = stack.pop()
                        on.discard(m)
                        group.append(m)
                        if m == node:
                            break
                    if len(group) > 1:
                        out.append(sorted(group))
    return out


def test_no_import_loops():
    assert loops(import_graph()) == []


def test_the_loop_finder_sees_a_loop_through_a_lazy_import():
    graph = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p.a"}, "p.e": set()}
    assert loops(graph) == [["p.a", "p.b", "p.c"]]
    assert loops({"p.a": {"p.b"}, "p.b": set()}) == []


_NODE = r'(\w+)(?:\[/"([^"]*)"/\]|\["([^"]*)"\])?'
_EDGE = re.compile(rf'^\s*{_NODE}\s*-->\|"(\w+) \(([\w.]+)\)"\|\s*{_NODE}\s*$')


def flow_arrows(text: str) -> list[tuple[str, str, str, str]]:
    """(tail, type, module, head) of every arrow of the picture between the flow markers;
    a code box's name is its module (the label's first word), a file's is ''."""
    picture = text.split("<!-- flow -->", 1)[1].split("<!-- /flow -->", 1)[0]
    names, edges = {}, []
    for line in picture.splitlines():
        m = _EDGE.match(line)
        if not m:
            assert not line.strip().startswith(tuple("abcdefghijklmnopqrstuvwxyz")) or "-->" not in line, \
                f"an arrow the checker cannot read: {line.strip()}"
            continue
        tail, tail_file, tail_code, kind, module, head, head_file, head_code = m.groups()
        for node, file_label, code_label in ((tail, tail_file, tail_code), (head, head_file, head_code)):
            if file_label is not None:
                names[node] = ""
            elif code_label is not None:
                names[node] = "scan2sim." + re.split(r"[\s:]", code_label, maxsplit=1)[0]
        edges.append((tail, kind, module, head))
    return [(names[t], kind, "scan2sim." + module, names[h]) for t, kind, module, h in edges]


def module_file(module: str) -> Path:
    parts = module.split(".")[1:]
    base = ROOT.joinpath(*parts)
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def _defines(module: str, name: str) -> bool:
    tree = ast.parse(module_file(module).read_text())
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)) and node.name == name:
            return True
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                return True
    return False


def flow_problems(arrows) -> list[str]:
    out = []
    for tail, kind, module, head in arrows:
        arrow = f"{tail or 'a file'} -> {kind} ({module}) -> {head or 'a file'}"
        if not module_file(module).is_file() or not _defines(module, kind):
            out.append(f"{arrow}: {module} defines no {kind}")
            continue
        for end, role in ((tail, "tail"), (head, "head")):
            if not end:
                continue
            if not module_file(end).is_file():
                out.append(f"{arrow}: no module {end}")
            elif end != module and not ({module, f"{module}.{kind}"} & imports_of(module_file(end))):
                out.append(f"{arrow}: its {role} {end} does not import {module}")
    return out


def test_the_data_flow_picture_matches_the_code():
    arrows = flow_arrows(DOC.read_text())
    assert len(arrows) >= 10
    assert flow_problems(arrows) == []


def test_the_picture_checker_sees_a_wrong_arrow():
    text = ("<!-- flow -->\n"
            'a["mesh_pipeline.build"] -->|"Model (exporters.model)"| b["headless.runner"]\n'
            'b -->|"Volume (exporters.model)"| f[/"file"/]\n'
            "<!-- /flow -->")
    assert flow_problems(flow_arrows(text)) == [
        "scan2sim.mesh_pipeline.build -> Model (scan2sim.exporters.model) -> scan2sim.headless.runner: its head "
        "scan2sim.headless.runner does not import scan2sim.exporters.model",
        "scan2sim.headless.runner -> Volume (scan2sim.exporters.model) -> a file: scan2sim.exporters.model defines "
        "no Volume"]


def test_one_namespace_in_site_packages():
    import scan2sim.exporters, scan2sim.headless, scan2sim.mesh_pipeline, scan2sim.blender_addon  # noqa: E401
    import importlib.util
    for generic in ("exporters", "headless", "mesh_pipeline", "blender_addon"):
        spec = importlib.util.find_spec(generic)
        assert spec is None or Path(spec.origin).parent.parent == ROOT, f"a top-level module {generic!r} is installed"
