"""Hostile and careless input across every verb (docs/safety.md): each case is one
command a user might type, judged by tests/hostile.py on its exit code, one
sentence on stderr without a traceback, nothing outside its output created or
changed (inputs checksummed), no worker left behind, and a time limit."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from hostile import CWD, Case, judge, make_world, preload, run, snapshot, write_json

GiB = 1 << 30
ESCAPE = Path("/tmp") / f"scan2sim-escape-{os.getpid()}"


# -- the world every case starts from ------------------------------------------------------------------

@pytest.fixture(scope="session")
def template(tmp_path_factory):
    """home/user/ holds a model in every format, a tiny scan with labels, names and a rig,
    the parts and model built from it, a run log, a replay table and a sweep; home/ and
    home/user/ also hold the user's own notes, which no case may touch."""
    preload()
    from scan2sim.cli import main
    from scan2sim.exporters.formats import write_model
    from scan2sim.exporters.sample import sample_model
    from scan2sim.exporters.units import MM_G
    root = tmp_path_factory.mktemp("world")
    user = root / CWD
    user.mkdir(parents=True)
    (root / "home" / "notes.txt").write_text("the user's notes, one folder up\n")
    (user / "notes.txt").write_text("the user's notes\n")
    (user / "data").mkdir()
    (user / "data" / "keep.txt").write_text("a folder of the user's\n")
    tmp_meshes = root / "build-meshes"
    model = sample_model(tmp_meshes)
    write_model(model, user / "model")
    for name in ("fly.sdf", "fly.xml", "fly.urdf"):
        write_model(model, user / name, units=MM_G)
    import shutil
    shutil.rmtree(tmp_meshes)
    # A tiny scan: two touching blobs, labelled 1 and 2.
    z, y, x = np.mgrid[:24, :24, :24]
    body = ((z - 12) ** 2 + (y - 12) ** 2 + (x - 8) ** 2) < 36
    leg = ((z - 12) ** 2 + (y - 12) ** 2) < 9
    leg &= (x > 10) & (x < 21)
    grey = np.where(body | leg, 200, 10).astype(np.uint8)
    np.save(user / "scan.npy", grey)
    labels = np.zeros_like(grey)
    labels[body] = 1
    labels[leg & ~body] = 2
    np.save(user / "labels.npy", labels)
    write_json(user / "names.json", {"1": "Body", "2": "Leg"})
    (user / "rig.yaml").write_text("name: tiny\nroot: Body\ndensity: 1000\ncollision: capsule\n"
                                   "defaults: {limit: [-1, 1], effort: 1.0e-5, velocity: 20, damping: 1.0e-9}\n"
                                   "parts:\n  Leg: {parent: Body, joint: Hip, dofs: [pitch]}\n")
    assert main(["mesh", str(user / "labels.npy"), "--label-volume", "--names", str(user / "names.json"),
                 "--voxel-size", "20um", "--out", str(user / "parts"), "--workers", "1"]) == 0
    assert main(["build", str(user / "parts"), "--rig", str(user / "rig.yaml"), "--out", str(user / "tiny")]) == 0
    dofs = [d.name for d in model.dofs]
    t = np.arange(0, 0.02, 0.001)
    rows = ["time_s," + ",".join(dofs)] + [f"{ti:.4f}," + ",".join("0.05" for _ in dofs) for ti in t]
    (user / "table.csv").write_text("\n".join(rows) + "\n")
    cwd = os.getcwd()
    os.chdir(user)
    try:
        assert main(["simulate", "fly.xml", "--out", "run.h5", "--duration", "0.01", "--no-progress"]) == 0
    finally:
        os.chdir(cwd)
    (user / "sweep.yaml").write_text("base:\n  model: fly.xml\n  duration: 0.005\n"
                                     "grid:\n  scene.friction: [0.5, 1.0]\n")
    return root


@pytest.fixture
def world(template, tmp_path):
    return make_world(template, tmp_path / "w")


# -- helpers that make bad inputs ----------------------------------------------------------------------

def fifo(name):
    def setup(cwd: Path):
        os.mkfifo(cwd / name)
    return setup


def sparse(name, size=GiB + 1):
    """A file of `size` bytes that takes no disk (a size bomb)."""
    def setup(cwd: Path):
        with open(cwd / name, "wb") as f:
            f.truncate(size)
    return setup


def text(name, content, mode="w"):
    def setup(cwd: Path):
        p = cwd / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
    return setup


def steps(*fns):
    def setup(cwd: Path):
        for f in fns:
            f(cwd)
    return setup


def edit_xml(src, dst, old, new):
    def setup(cwd: Path):
        s = (cwd / src).read_text()
        assert old in s, (src, old)
        (cwd / dst).write_text(s.replace(old, new, 1))
    return setup


def edit_json(src, dst, change):
    def setup(cwd: Path):
        d = json.loads((cwd / src).read_text())
        change(d)
        (cwd / dst).parent.mkdir(parents=True, exist_ok=True)
        (cwd / dst).write_text(json.dumps(d))
    return setup


def copy_tree(src, dst):
    def setup(cwd: Path):
        import shutil
        shutil.copytree(cwd / src, cwd / dst)
    return setup


def h5_edit(src, dst, change):
    def setup(cwd: Path):
        import shutil

        import h5py
        shutil.copyfile(cwd / src, cwd / dst)
        with h5py.File(cwd / dst, "r+") as f:
            change(f)
    return setup


BAD_NUMBERS = ("nan", "inf", "-inf", "abc", "1e999")

SDF_HEAD = '<?xml version="1.0"?>\n'
SDF_MIN = ('<sdf version="1.7"><model name="m"><link name="a"><inertial><mass>1</mass><inertia><ixx>1</ixx>'
           '<iyy>1</iyy><izz>1</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>{extra}</link>'
           '</model></sdf>')


# -- the families ----------------------------------------------------------------------------------------

def volume_cases():
    c = []
    base = ["mesh", "scan.npy", "--voxel-size", "20um", "--out", "out", "--workers", "1"]

    def mesh(name, argv, match="", setup=None, rc=2, limit=60.0):
        c.append(Case("volumes", name, argv, rc, match, setup, limit=limit))

    mesh("missing", ["mesh", "nope.tif", "--out", "out"], "does not exist")
    mesh("fifo", ["mesh", "scan.tif", "--out", "out"], "FIFO", fifo("scan.tif"), limit=5)
    mesh("dev-zero", ["mesh", "/dev/zero", "--out", "out"], "device|unknown volume format", limit=5)
    mesh("dev-zero-npy", ["mesh", "zero.npy", "--out", "out"], "device", lambda cwd: os.symlink("/dev/zero", cwd / "zero.npy"), limit=5)
    mesh("empty-folder", ["mesh", "data", "--out", "out"], "no TIFF slices or DICOM")
    mesh("empty-npy", ["mesh", "e.npy", "--voxel-size", "1um", "--out", "out"], "", text("e.npy", b""))
    mesh("truncated-npy", ["mesh", "t.npy", "--voxel-size", "1um", "--out", "out"], "",
         lambda cwd: (cwd / "t.npy").write_bytes((cwd / "scan.npy").read_bytes()[:200]))
    mesh("text-as-npy", ["mesh", "t.npy", "--voxel-size", "1um", "--out", "out"], "", text("t.npy", "hello"))
    mesh("object-npy", ["mesh", "o.npy", "--voxel-size", "1um", "--out", "out"], "",
         lambda cwd: np.save(cwd / "o.npy", np.array([{"a": 1}], dtype=object)))
    mesh("2d-array", ["mesh", "a.npy", "--voxel-size", "1um", "--out", "out"], "",
         lambda cwd: np.save(cwd / "a.npy", np.zeros((10, 10), np.uint8)))
    mesh("4d-array", ["mesh", "a.npy", "--voxel-size", "1um", "--out", "out"], "",
         lambda cwd: np.save(cwd / "a.npy", np.zeros((3, 4, 5, 6), np.uint8)))
    mesh("one-slice", ["mesh", "a.npy", "--voxel-size", "1um", "--out", "out"], "1 voxel along z",
         lambda cwd: np.save(cwd / "a.npy", np.pad(np.full((1, 10, 10), 200, np.uint8), ((0, 0), (5, 5), (5, 5)))))
    mesh("all-background", ["mesh", "a.npy", "--voxel-size", "1um", "--threshold", "100", "--out", "out"],
         "nothing|no voxel|empty|above", lambda cwd: np.save(cwd / "a.npy", np.zeros((20, 20, 20), np.uint8)))
    mesh("complex-dtype", ["mesh", "a.npy", "--voxel-size", "1um", "--out", "out"], "",
         lambda cwd: np.save(cwd / "a.npy", np.zeros((8, 8, 8), np.complex64)))
    mesh("unknown-format", ["mesh", "notes.txt", "--out", "out"], "unknown volume format")
    mesh("no-voxel-size", ["mesh", "scan.npy", "--out", "out"], "voxel")
    for v in ("0", "-1um", "1e30m", "abc", "nan", "inf", "1,2", "1um,2um", "5parsec", "0um,1um,1um"):
        mesh(f"voxel-size-{v}", ["mesh", "scan.npy", "--voxel-size", v, "--out", "out"], "voxel")
    for v in ("nan", "inf", "abc", "-inf"):
        mesh(f"threshold-{v}", [*base, "--threshold", v], "threshold")
    for opt in ("--closing", "--min-component", "--keep-largest", "--smooth", "--keep-components", "--faces",
                "--bin", "--workers"):
        for v in ("-1", "1.5", "nan", "abc"):
            mesh(f"{opt[2:]}-{v}", [*base, opt, v], opt)
    for v in ("0", "-0.5", "1.5", "nan", "abc"):
        mesh(f"decimate-{v}", [*base, "--decimate", v], "--decimate")
    for v in ("0", "-1000", "nan", "inf", "1e9"):
        mesh(f"density-{v}", [*base, "--density", v], "--density")
    mesh("bin-7", [*base, "--bin", "7"], "--bin")
    for v in ("5:2", "a:b", "0:1000", "-3:2", "1:2:3"):
        mesh(f"slices-{v}", [*base, "--slices", v], "slice")
    for v in ("bad", "0:5", "5:2,0:5", "0:100000,0:5"):
        mesh(f"crop-{v}", [*base, "--crop", v], "crop")
    mesh("second-threshold-alone", [*base, "--second-threshold", "50"], "go together")
    for v in ("bad", "0:5,0:5", "5:2,0:5,0:5"):
        mesh(f"second-box-{v}", [*base, "--second-threshold", "50", "--second-box", v], "box")
    mesh("second-threshold-nan", [*base, "--second-threshold", "nan", "--second-box", "0:5,0:5,0:5"],
         "second-threshold")
    mesh("labels-missing", [*base, "--labels", "nope.npy"], "does not exist")
    mesh("labels-shape", [*base, "--labels", "l2.npy"], "same voxels|shape|cover",
         lambda cwd: np.save(cwd / "l2.npy", np.zeros((5, 5, 5), np.uint8)))
    mesh("labels-fifo", [*base, "--labels", "l.npy"], "FIFO", fifo("l.npy"), limit=5)
    mesh("labels-float", [*base, "--labels", "l.npy"], "label",
         lambda cwd: np.save(cwd / "l.npy", np.full((24, 24, 24), 0.5)))
    names = [*base, "--labels", "labels.npy", "--names", "n.json"]
    mesh("names-missing", [*base, "--labels", "labels.npy", "--names", "nope.json"], "does not exist")
    mesh("names-not-json", names, "names table", text("n.json", "{not json"))
    mesh("names-fifo", names, "FIFO", fifo("n.json"), limit=5)
    mesh("names-dev-zero", [*base, "--labels", "labels.npy", "--names", "/dev/zero"], "device", limit=5)
    mesh("names-size-bomb", names, "limit", sparse("n.json"), limit=5)
    mesh("names-duplicate", names, "share a name", text("n.json", '{"1": "Body", "2": "Body"}'))
    mesh("names-list-shape", names, "names table", text("n.json", '[1, 2, 3]'))
    mesh("names-not-utf8", names, "UTF-8", text("n.json", b'{"1": "\xff\xfe"}'))
    mesh("out-is-input", [*base[:-4], "--out", "scan.npy", "--force"], "input")
    mesh("out-holds-input", ["mesh", "data/s.npy", "--voxel-size", "20um", "--out", "data", "--force"], "input",
         lambda cwd: np.save(cwd / "data" / "s.npy", np.zeros((4, 4, 4), np.uint8)))
    mesh("out-is-cwd", [*base[:-4], "--out", ".", "--force"], "current folder")
    mesh("out-is-parent", [*base[:-4], "--out", "..", "--force"], "current folder|above")
    mesh("out-is-root", [*base[:-4], "--out", "/", "--force"], "root|current folder|above")
    mesh("out-user-folder-force", [*base[:-4], "--out", "data", "--force"], "not a scan2sim")
    mesh("out-exists", [*base[:-4], "--out", "parts"], "already exists")
    mesh("out-other-kind-force", [*base[:-4], "--out", "model", "--force"], "not a scan2sim parts")
    c.append(Case("volumes", "rig-part-path", [*base, "--labels", "labels.npy", "--names", "names.json", "--rig",
                                               "r.yaml"], 0, "", text("r.yaml", "root: Body\nparts:\n"
                                                                             "  ../../../x: {parent: Body, dofs: [pitch]}\n"),
                  changes=("out", "out/*"), check=_no_escape))
    # Names that are paths: safe file names, recorded in summary.json.
    for label, bad in (("dotdot", "../../x"), ("absolute", str(ESCAPE / "x")), ("slash", "a/b"), ("nul", "a\u0000b"),
                       ("dot", ".."), ("empty", "")):
        c.append(Case("volumes", f"names-path-{label}",
                      ["mesh", "labels.npy", "--label-volume", "--voxel-size", "20um", "--names", "n.json",
                       "--out", "out", "--workers", "1"],
                      0 if label != "empty" else 2, "" if label != "empty" else "name",
                      text("n.json", json.dumps({"1": bad, "2": "Leg"})), changes=("out", "out/*"),
                      check=_no_escape))
    return c


def _no_escape(cwd: Path, result) -> None:
    assert not ESCAPE.exists(), f"a name wrote {ESCAPE}"
    if result.rc == 0:
        stls = sorted(p.name for p in (cwd / "out").glob("*.stl"))
        assert stls and all("/" not in s and not s.startswith(".") for s in stls)
        summary = json.loads((cwd / "out" / "summary.json").read_text())
        assert all((cwd / "out" / p["file"]).resolve().parent == (cwd / "out").resolve() for p in summary["parts"])


def rig_cases():
    c = []

    def build(name, argv, match="", setup=None, rc=2, **kw):
        c.append(Case("rig specs", name, argv, rc, match, setup, **kw))

    b = ["build", "parts", "--rig", "r.yaml", "--out", "out"]
    build("rig-missing", ["build", "parts", "--rig", "nope.yaml", "--out", "out"], "does not exist")
    build("rig-fifo", b, "FIFO", fifo("r.yaml"), limit=5)
    build("rig-dev-zero", ["build", "parts", "--rig", "/dev/zero", "--out", "out"], "device", limit=5)
    build("rig-size-bomb", b, "limit", sparse("r.yaml"), limit=5)
    build("rig-not-yaml", b, "YAML", text("r.yaml", "root: [unclosed\n"))
    build("rig-not-mapping", b, "mapping", text("r.yaml", "- a\n- b\n"))
    build("rig-no-root", b, "root", text("r.yaml", "parts: {}\n"))
    build("rig-root-unknown", b, "", text("r.yaml", "root: Nope\nparts:\n  Leg: {parent: Body, dofs: [pitch]}\n"))
    build("rig-parent-unknown", b, "", text("r.yaml", "root: Body\nparts:\n  Leg: {parent: Nope, dofs: [pitch]}\n"))
    build("rig-cycle", b, "", text("r.yaml", "root: Body\nparts:\n  Leg: {parent: Leg, dofs: [pitch]}\n"))
    build("rig-bad-dof", b, "", text("r.yaml", "root: Body\nparts:\n  Leg: {parent: Body, dofs: [wobble]}\n"))
    for v in (".nan", ".inf", "-.inf", "abc"):
        build(f"rig-limit-{v}", b, "", text("r.yaml", f"root: Body\nparts:\n  Leg: {{parent: Body, dofs: [pitch], "
                                                      f"limits: {{pitch: [{v}, 1]}}}}\n"))
        build(f"rig-density-{v}", b, "", text("r.yaml", f"root: Body\ndensity: {v}\nparts:\n"
                                                        "  Leg: {parent: Body, dofs: [pitch]}\n"))
    build("rig-density-negative", b, "", text("r.yaml", "root: Body\ndensity: -1000\nparts:\n"
                                                        "  Leg: {parent: Body, dofs: [pitch]}\n"))
    build("rig-part-path", b, "", text("r.yaml", "root: Body\nparts:\n  ../../../x: {parent: Body, dofs: [pitch]}\n"))
    build("rig-part-absolute", b, "", text("r.yaml", f"root: Body\nparts:\n  {ESCAPE}/x: {{parent: Body, dofs: [pitch]}}\n"))
    build("parts-missing", ["build", "nope", "--rig", "rig.yaml", "--out", "out"], "summary|does not exist")
    build("parts-no-summary", ["build", "data", "--rig", "rig.yaml", "--out", "out"], "summary")
    pb = ["build", "p2", "--rig", "rig.yaml", "--out", "out"]
    build("summary-not-json", pb, "summary", steps(copy_tree("parts", "p2"), text("p2/summary.json", "{")))
    build("summary-fifo", pb, "FIFO|summary", steps(copy_tree("parts", "p2"),
                                                     lambda cwd: ((cwd / "p2/summary.json").unlink(),
                                                                  os.mkfifo(cwd / "p2/summary.json"))), limit=5)
    build("summary-size-bomb", pb, "limit|summary", steps(copy_tree("parts", "p2"), sparse("p2/summary.json")),
          limit=5)

    def set_file(value):
        def change(d):
            d["parts"][0]["file"] = value
        return change
    build("summary-absolute-mesh", pb, "leaves", steps(copy_tree("parts", "p2"),
                                                        edit_json("parts/summary.json", "p2/summary.json",
                                                                  set_file("/etc/hostname"))))
    build("summary-dotdot-mesh", pb, "leaves", steps(copy_tree("parts", "p2"),
                                                      edit_json("parts/summary.json", "p2/summary.json",
                                                                set_file("../notes.txt"))))
    build("summary-mesh-missing", pb, "does not exist", steps(copy_tree("parts", "p2"),
                                                               edit_json("parts/summary.json", "p2/summary.json",
                                                                         set_file("gone.stl"))))
    build("summary-mesh-fifo", pb, "FIFO", steps(copy_tree("parts", "p2"), fifo("p2/f.stl"),
                                                  edit_json("parts/summary.json", "p2/summary.json",
                                                            set_file("f.stl"))), limit=5)

    def truncate(cwd: Path):
        p = cwd / "p2" / "Body.stl"
        data = p.read_bytes()
        p.unlink()
        p.write_bytes(data[: len(data) // 2])
    build("truncated-stl", pb, "truncated", steps(copy_tree("parts", "p2"), truncate))
    build("stl-garbage", pb, "cannot be read|too short|truncated", steps(copy_tree("parts", "p2"),
                                                                         lambda cwd: ((cwd / "p2/Body.stl").unlink(),
                                                                                      (cwd / "p2/Body.stl").write_bytes(b"x" * 90))))
    build("out-is-parts", ["build", "parts", "--rig", "rig.yaml", "--out", "parts", "--force"], "input")
    build("out-holds-parts", ["build", "data/p", "--rig", "rig.yaml", "--out", "data", "--force"], "input",
          copy_tree("parts", "data/p"))
    build("out-is-rig", ["build", "parts", "--rig", "rig.yaml", "--out", "rig.yaml", "--force"], "input")
    build("out-is-cwd", ["build", "parts", "--rig", "rig.yaml", "--out", ".", "--force"], "current folder")
    build("out-user-folder", ["build", "parts", "--rig", "rig.yaml", "--out", "data", "--force"], "not a scan2sim")
    build("out-exists", ["build", "parts", "--rig", "rig.yaml", "--out", "tiny"], "already exists")
    build("units-bad", ["build", "parts", "--rig", "rig.yaml", "--out", "out", "--units", "furlongs"], "units")
    build("collision-bad", ["build", "parts", "--rig", "rig.yaml", "--out", "out", "--collision", "blob"],
          "collision")
    c.append(Case("rig specs", "rebuild-force", ["build", "parts", "--rig", "rig.yaml", "--out", "tiny", "--force"],
                  0, changes=("tiny", "tiny/*")))
    return c


def xml_family(fmt: str, verb_src: str):
    """Cases every XML model format shares; `verb_src` is the file in the world to start from."""
    c = []
    ext = Path(verb_src).suffix

    def case(name, setup, match="", argv=None, rc=2, limit=30.0):
        c.append(Case(f"{fmt} files", name, argv or ["validate", f"bad{ext}"], rc, match, setup, limit=limit))

    case("missing", None, "does not exist", ["validate", f"nope{ext}"])
    case("fifo", fifo(f"bad{ext}"), "FIFO", limit=5)
    case("dev-zero", lambda cwd: os.symlink("/dev/zero", cwd / f"bad{ext}"), "device", limit=5)
    case("size-bomb", sparse(f"bad{ext}"), "limit", limit=5)
    case("directory", lambda cwd: (cwd / f"bad{ext}").mkdir(), "folder")
    case("empty", text(f"bad{ext}", ""), "well-formed|empty")
    case("not-xml", text(f"bad{ext}", "hello"), "well-formed")
    case("truncated", lambda cwd: (cwd / f"bad{ext}").write_text((cwd / verb_src).read_text()[:300]),
         "well-formed")
    case("binary", text(f"bad{ext}", bytes(range(256)) * 4), "well-formed|UTF|encoding")
    case("doctype", text(f"bad{ext}", '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "b">]><x a="&a;"/>'),
         "DOCTYPE")
    case("doctype-utf16", text(f"bad{ext}", '<?xml version="1.0" encoding="UTF-16"?><!DOCTYPE x [<!ENTITY a "b">]>'
                                            '<x a="&a;"/>'.encode("utf-16")), "DOCTYPE")
    case("doctype-utf16-nobom", text(f"bad{ext}", '<?xml version="1.0" encoding="UTF-16LE"?><!DOCTYPE x>'
                                                  '<x/>'.encode("utf-16-le")), "DOCTYPE")
    case("doctype-after-comment", text(f"bad{ext}", '<?xml version="1.0"?><!--' + "x" * 10000 +
                                       '--><!DOCTYPE x [<!ENTITY a "b">]><x a="&a;"/>'), "DOCTYPE")
    case("external-entity", text(f"bad{ext}", '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM '
                                              '"file:///etc/passwd">]><x>&e;</x>'), "DOCTYPE")
    case("billion-laughs", text(f"bad{ext}", '<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
                                             + "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">'
                                                       for i in range(8)) + ']><l>&i;</l>'), "DOCTYPE", limit=5)
    case("deep-nesting", text(f"bad{ext}", "<a>" * 100000 + "</a>" * 100000), "well-formed|deep|depth", limit=10)
    case("wrong-root", text(f"bad{ext}", '<?xml version="1.0"?><nothing/>'), "")
    case("declared-latin1", text(f"bad{ext}", '<?xml version="1.0" encoding="ISO-8859-1"?><!DOCTYPE x><x/>'),
         "DOCTYPE")
    return c


def sdf_cases():
    c = xml_family("sdf", "fly.sdf")

    def case(name, setup, match="", rc=2, argv=None):
        c.append(Case("sdf files", name, argv or ["validate", "bad.sdf"], rc, match, setup))

    def sdf(extra="", link_extra=""):
        return text("bad.sdf", SDF_HEAD + SDF_MIN.format(extra=link_extra).replace("</model>", extra + "</model>"))

    def mesh_uri(uri):
        return sdf(link_extra=f'<visual name="v"><geometry><mesh><uri>{uri}</uri></mesh></geometry></visual>')

    case("mesh-absolute", mesh_uri("/etc/hostname"), "leaves")
    case("mesh-dotdot", mesh_uri("../notes.txt"), "leaves")
    case("mesh-file-uri", mesh_uri("file:///etc/hostname"), "leaves")
    case("mesh-model-uri-escape", mesh_uri("model://../../notes.txt"), "leaves|not found")
    case("mesh-package-escape", mesh_uri("package://x/../../../notes.txt"), "leaves|not found")
    case("mesh-http", mesh_uri("http://example.com/x.stl"), "scheme")
    case("mesh-missing", mesh_uri("meshes/none.stl"), "does not exist|not found")
    case("mesh-fifo", steps(fifo("f.stl"), mesh_uri("f.stl")), "FIFO")
    case("mass-negative", text("bad.sdf", SDF_HEAD + SDF_MIN.format(extra="").replace("<mass>1", "<mass>-1")),
         "mass")
    case("mass-nan", text("bad.sdf", SDF_HEAD + SDF_MIN.format(extra="").replace("<mass>1", "<mass>nan")), "")
    case("inertia-inf", text("bad.sdf", SDF_HEAD + SDF_MIN.format(extra="").replace("<ixx>1", "<ixx>inf")), "")
    case("pose-nan", sdf(link_extra="<pose>nan 0 0 0 0 0</pose>"), "")
    case("pose-short", sdf(link_extra="<pose>1 2</pose>"), "")
    case("pose-words", sdf(link_extra="<pose>a b c d e f</pose>"), "")
    case("joint-unknown-parent", sdf('<joint name="j" type="revolute"><parent>zz</parent><child>a</child>'
                                     '<axis><xyz>0 0 1</xyz></axis></joint>'), "")
    case("joint-self", sdf('<joint name="j" type="revolute"><parent>a</parent><child>a</child>'
                           '<axis><xyz>0 0 1</xyz></axis></joint>'), "")
    case("joint-axis-zero", steps(edit_xml("fly.sdf", "bad.sdf", "<xyz>", "<xyz>0 0 0</xyz><!--"),
                                  edit_xml("bad.sdf", "bad.sdf", "</xyz>", "--></xyz>")), "")
    case("joint-type-unknown", sdf('<joint name="j" type="warp"><parent>world</parent><child>a</child></joint>'), "")
    case("limit-nan", edit_xml("fly.sdf", "bad.sdf", "<lower>", "<lower>nan</lower><!--"), "")
    case("no-model", text("bad.sdf", '<?xml version="1.0"?><sdf version="1.7"/>'), "model")
    case("duplicate-links", text("bad.sdf", SDF_HEAD + SDF_MIN.format(extra="").replace(
        "</link>", "</link>" + SDF_MIN.format(extra="").split("<model name=\"m\">")[1].split("</model>")[0])), "twice")
    case("cycle", text("bad.sdf", SDF_HEAD + '<sdf version="1.7"><model name="m">' + "".join(
        f'<link name="{n}"><inertial><mass>1</mass><inertia><ixx>1</ixx><iyy>1</iyy><izz>1</izz><ixy>0</ixy>'
        f'<ixz>0</ixz><iyz>0</iyz></inertia></inertial></link>' for n in "abc") +
        '<joint name="j1" type="revolute"><parent>a</parent><child>b</child><axis><xyz>0 0 1</xyz></axis></joint>'
        '<joint name="j2" type="revolute"><parent>b</parent><child>c</child><axis><xyz>0 0 1</xyz></axis></joint>'
        '<joint name="j3" type="revolute"><parent>c</parent><child>b</child><axis><xyz>0 0 1</xyz></axis></joint>'
        '</model></sdf>'), "")
    def surface(inner):
        return sdf(link_extra=f'<collision name="c"><geometry><sphere><radius>1</radius></sphere></geometry>'
                              f'<surface>{inner}</surface></collision>')

    case("contact-bitmask-huge", surface("<contact><collide_bitmask>70000</collide_bitmask></contact>"), "65535")
    case("contact-bitmask-fraction", surface("<contact><collide_bitmask>1.5</collide_bitmask></contact>"), "whole")
    case("restitution-negative", surface("<bounce><restitution_coefficient>-1</restitution_coefficient></bounce>"),
         ">= 0")
    case("contact-kp-nan", surface("<contact><ode><kp>nan</kp></ode></contact>"), "")
    case("pose-quat-zero", sdf(link_extra='<pose rotation_format="quat_xyzw">0 0 0 0 0 0 0</pose>'), "zero")
    case("meta-kept-damaged", edit_xml("fly.sdf", "bad.sdf", '"format_version"', '"kept":[{"xml":3},1],"format_version"'),
         "kept elements is damaged")
    case("meta-contacts-damaged", edit_xml("fly.sdf", "bad.sdf", '"format_version"',
                                           '"contacts":{"Thorax#0":{"condim":"six"}},"format_version"'), "damaged")
    case("convert-no-ext", None, "format", argv=["convert", "fly.sdf", "out.weird"])
    case("convert-from-bad", None, "--from", argv=["convert", "fly.sdf", "o.xml", "--from", "obj"])
    case("units-bad", None, "--units", argv=["convert", "fly.sdf", "o.xml", "--units", "furlongs"])
    return c


def mjcf_cases():
    c = xml_family("mjcf", "fly.xml")

    def case(name, setup, match="", rc=2, argv=None):
        c.append(Case("mjcf files", name, argv or ["validate", "bad.xml"], rc, match, setup))

    def asset(extra):
        return edit_xml("fly.xml", "bad.xml", "<asset>", "<asset>" + extra)

    case("texture-outside", asset('<texture name="t" type="2d" file="/etc/hostname"/>'), "leaves")
    case("texture-dotdot", asset('<texture name="t" type="2d" file="../notes.txt"/>'), "leaves")
    case("hfield-outside", asset('<hfield name="h" file="/etc/hostname"/>'), "leaves")
    case("hfield-dotdot", asset('<hfield name="h" file="../../notes.txt"/>'), "leaves")
    case("mesh-outside", asset('<mesh name="evil" file="/etc/hostname"/>'), "leaves")
    case("mesh-dotdot", asset('<mesh name="evil" file="../notes.txt"/>'), "leaves")
    case("meshdir-escape", edit_xml("fly.xml", "bad.xml", "<compiler", '<compiler meshdir="../../" '), "leaves|mesh")
    case("include-outside", edit_xml("fly.xml", "bad.xml", "<asset>", '<include file="/etc/hostname"/><asset>'),
         "leaves|include")
    case("include-self", edit_xml("fly.xml", "bad.xml", "<asset>", '<include file="bad.xml"/><asset>'),
         "second time")
    case("include-dotdot", edit_xml("fly.xml", "bad.xml", "<asset>", '<include file="../notes.txt"/><asset>'),
         "leaves")
    case("include-not-mujoco", steps(text("inc.xml", "<robot/>"),
                                     edit_xml("fly.xml", "bad.xml", "<asset>", '<include file="inc.xml"/><asset>')),
         "not <mujoco>")
    case("pos-nan", edit_xml("fly.xml", "bad.xml", 'pos="', 'pos="nan nan nan" x="'), "")
    case("mass-negative", edit_xml("fly.xml", "bad.xml", 'mass="', 'mass="-1" y="'), "")
    case("condim-five", edit_xml("fly.xml", "bad.xml", 'group="3"', 'group="3" condim="5"'), "condim")
    case("margin-negative", edit_xml("fly.xml", "bad.xml", 'group="3"', 'group="3" margin="-1"'), ">= 0")
    case("solref-words", edit_xml("fly.xml", "bad.xml", 'group="3"', 'group="3" solref="a b"'), "")
    case("not-mujoco-root", text("bad.xml", '<?xml version="1.0"?><robot name="x"/>'), "")
    case("no-worldbody", text("bad.xml", '<mujoco model="m"/>'), "")
    return c


def urdf_cases():
    c = xml_family("urdf", "fly.urdf")

    def case(name, setup, match="", rc=2, argv=None):
        c.append(Case("urdf files", name, argv or ["validate", "bad.urdf"], rc, match, setup))

    def mesh(name):
        return text("bad.urdf", '<?xml version="1.0"?><robot name="r"><link name="a"><inertial><mass value="1"/>'
                                '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial><visual>'
                                f'<geometry><mesh filename="{name}"/></geometry></visual></link></robot>')

    case("mesh-absolute", mesh("/etc/hostname"), "leaves")
    case("mesh-dotdot", mesh("../notes.txt"), "leaves")
    case("mesh-file-uri", mesh("file:///etc/hostname"), "leaves")
    case("mesh-package-escape", mesh("package://r/../../../notes.txt"), "leaves|not found")
    case("mass-negative", edit_xml("fly.urdf", "bad.urdf", 'mass value="', 'mass value="-1" x="'), "")
    case("origin-nan", edit_xml("fly.urdf", "bad.urdf", 'xyz="', 'xyz="nan 0 0" q="'), "")
    case("axis-words", edit_xml("fly.urdf", "bad.urdf", '<axis xyz="', '<axis xyz="a b c" q="'), "")
    case("contact-negative", edit_xml("fly.urdf", "bad.urdf", "</inertial>",
                                      '</inertial><contact><rolling_friction value="-1"/></contact>'), ">= 0")
    case("contact-no-value", edit_xml("fly.urdf", "bad.urdf", "</inertial>",
                                      '</inertial><contact><restitution/></contact>'), "value")
    case("not-robot", text("bad.urdf", '<?xml version="1.0"?><sdf/>'), "")
    case("joint-no-child", text("bad.urdf", '<?xml version="1.0"?><robot name="r"><link name="a"/>'
                                            '<joint name="j" type="revolute"><parent link="a"/></joint></robot>'), "")
    return c


def json_cases():
    c = []

    def case(name, setup, match="", rc=2, argv=None, limit=30.0):
        c.append(Case("model.json", name, argv or ["validate", "bad"], rc, match, setup, limit=limit))

    def bad(change):
        return steps(copy_tree("model", "bad"), edit_json("model/model.json", "bad/model.json", change))

    case("missing", None, "does not exist", argv=["validate", "nowhere"])
    case("not-json", steps(copy_tree("model", "bad"), text("bad/model.json", "{")), "JSON")
    case("nan-constant", steps(copy_tree("model", "bad"), text("bad/model.json", '{"a": NaN}')), "JSON|number")
    case("not-utf8", steps(copy_tree("model", "bad"), text("bad/model.json", b"\xff\xfe\x00")), "JSON|UTF")
    case("fifo", steps(copy_tree("model", "bad"), lambda cwd: ((cwd / "bad/model.json").unlink(),
                                                                os.mkfifo(cwd / "bad/model.json"))), "FIFO", limit=5)
    case("size-bomb", steps(copy_tree("model", "bad"), sparse("bad/model.json")), "limit", limit=5)
    case("dev-zero", steps(copy_tree("model", "bad"), lambda cwd: ((cwd / "bad/model.json").unlink(),
                                                                    os.symlink("/dev/zero", cwd / "bad/model.json"))),
         "device", limit=5)
    case("format-version-999", bad(lambda d: d.update(version=999)), "version")
    case("format-wrong", bad(lambda d: d.update(format="other")), "format")
    case("links-missing", bad(lambda d: d.pop("links")), "links")
    case("links-not-list", bad(lambda d: d.update(links={"a": 1})), "")
    case("link-name-path", bad(lambda d: d["links"][0].update(name="../../x")), "")
    case("mass-negative", bad(lambda d: d["links"][0]["inertial"].update(mass=-1.0)), "mass")
    case("mass-string", bad(lambda d: d["links"][0]["inertial"].update(mass="heavy")), "")

    def mesh_path(p):
        def change(d):
            for lk in d["links"]:
                for v in lk.get("visuals", []):
                    if v["geometry"]["type"] == "mesh":
                        v["geometry"]["path"] = p
                        return
            raise AssertionError("no mesh in model.json")
        return change
    case("mesh-absolute", bad(mesh_path("/etc/hostname")), "leaves")
    case("mesh-dotdot", bad(mesh_path("../notes.txt")), "leaves")
    case("joint-parent-unknown", bad(lambda d: d["joints"][0].update(parent="Nope")), "")
    case("extra-key", bad(lambda d: d.update(evil=1)), "")
    return c


def bomb_cases():
    """Size bombs and endless inputs: refused before reading, each in under a second."""
    c = []
    for name, argv in (("replay", ["simulate", "fly.xml", "--out", "o.h5", "--replay", "t.csv"]),
                       ("sweep", ["sweep", "t.yaml", "--out", "o"]),
                       ("log", ["analyze", "t.h5", "--out", "o"]),
                       ("oscillators", ["simulate", "fly.xml", "--out", "o.h5", "--oscillators", "t.yaml"])):
        target = argv[argv.index("--replay") + 1] if "--replay" in argv else \
            argv[argv.index("--oscillators") + 1] if "--oscillators" in argv else argv[1]
        c.append(Case("size bombs", f"{name}-sparse", argv, 2, "limit", sparse(target, 70 * GiB), limit=1))
        c.append(Case("size bombs", f"{name}-fifo", argv, 2, "FIFO", fifo(target), limit=1))
        c.append(Case("size bombs", f"{name}-dev-zero", argv, 2, "device",
                      lambda cwd, t=target: os.symlink("/dev/zero", cwd / t), limit=1))
        c.append(Case("size bombs", f"{name}-dev-urandom", argv, 2, "device",
                      lambda cwd, t=target: os.symlink("/dev/urandom", cwd / t), limit=1))
    for fmt in ("sdf", "xml", "urdf"):
        c.append(Case("size bombs", f"convert-{fmt}-1gb", ["convert", f"big.{fmt}", "o.sdf"], 2, "limit",
                      sparse(f"big.{fmt}"), limit=1))
    return c


def output_cases():
    c = []

    def case(name, argv, match="", setup=None, rc=2, changes=(), **kw):
        c.append(Case("output paths", name, argv, rc, match, setup, changes=changes, **kw))

    case("sample-cwd-force", ["sample", "--out", ".", "--force"], "current folder")
    case("sample-parent-force", ["sample", "--out", "..", "--force"], "current folder|above")
    case("sample-home-force", ["sample", "--out", "~", "--force"], "home|current|above")
    case("sample-user-folder-force", ["sample", "--out", "data", "--force"], "not a scan2sim")
    case("sample-over-parts-force", ["sample", "--out", "parts", "--force"], "not a scan2sim sample")
    case("sample-over-file-force", ["sample", "--out", "notes.txt", "--force"], "not a scan2sim")
    case("sample-exists", ["sample", "--out", "data"], "already exists")
    case("mesh-cwd-force", ["mesh", "scan.npy", "--voxel-size", "20um", "--out", ".", "--force"], "current folder")
    case("convert-meshes-clash", ["convert", "fly.xml", "o/n.sdf", "--units", "mm-g"], "other content",
         steps(lambda cwd: (cwd / "o" / "meshes").mkdir(parents=True),
               lambda cwd: [(cwd / "o" / "meshes" / p.name).write_bytes(b"another model's mesh")
                            for p in (cwd / "meshes").glob("*.stl")]))
    case("convert-meshes-clash-force", ["convert", "fly.xml", "o/n.sdf", "--units", "mm-g", "--force"],
         "did not write", steps(lambda cwd: (cwd / "o" / "meshes").mkdir(parents=True),
                                lambda cwd: [(cwd / "o" / "meshes" / p.name).write_bytes(b"another model's mesh")
                                             for p in (cwd / "meshes").glob("*.stl")]))
    case("convert-into-user-meshes", ["convert", "fly.xml", "data/n.sdf", "--force"], "other content|did not write",
         steps(lambda cwd: (cwd / "data" / "meshes").mkdir(),
               lambda cwd: [(cwd / "data" / "meshes" / p.name).write_bytes(b"mine") for p in (cwd / "meshes").glob("*")]))
    case("convert-dir-named-like-file", ["convert", "fly.sdf", "out.sdf"], "folder",
         lambda cwd: (cwd / "out.sdf").mkdir())
    case("convert-out-is-input", ["convert", "fly.sdf", "fly.sdf", "--force"], "input")
    case("convert-out-exists", ["convert", "fly.sdf", "fly.xml", "--units", "mm-g"], "already exists")
    case("convert-over-user-file-force", ["convert", "fly.sdf", "user.xml", "--units", "mm-g", "--force"],
         "not a scan2sim",
         text("user.xml", "<mine/>"))
    case("convert-json-over-user-folder", ["convert", "fly.sdf", "data", "--force"], "not a scan2sim")
    case("convert-json-cwd", ["convert", "fly.sdf", ".", "--force"], "current folder")
    case("convert-out-is-mesh", ["convert", "fly.xml", "meshes/x.sdf", "--force"], "input|not a scan2sim",
         lambda cwd: (cwd / "meshes" / "x.sdf").write_text("<x/>"))
    case("simulate-out-model", ["simulate", "fly.xml", "--out", "fly.xml", "--force", "--duration", "0.001"], "input")
    case("simulate-out-table", ["simulate", "fly.xml", "--out", "table.csv", "--force", "--replay", "table.csv"],
         "input")
    case("simulate-out-exists", ["simulate", "fly.xml", "--out", "run.h5", "--duration", "0.001"], "already exists")
    case("simulate-out-user-file", ["simulate", "fly.xml", "--out", "notes.txt", "--force", "--duration", "0.001"],
         "not a scan2sim")
    case("simulate-out-folder", ["simulate", "fly.xml", "--out", "data", "--force", "--duration", "0.001"],
         "not a scan2sim|folder")
    case("simulate-out-cwd", ["simulate", "fly.xml", "--out", ".", "--duration", "0.001"], "current folder")
    case("simulate-force-own-log", ["simulate", "fly.xml", "--out", "run.h5", "--force", "--duration", "0.002",
                                    "--no-progress"], "", rc=0, changes=("run.h5",))
    case("render-video-is-log", ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--video", "run.h5"],
         "input")
    case("render-blend-is-log", ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--save-blend", "run.h5"],
         "input")
    case("render-video-is-model", ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--video", "fly.xml",
                                   "--force"], "input")
    case("render-out-is-cwd", ["render", "run.h5", "--model", "fly.xml", "--out", "."], "current folder")
    case("render-out-user-folder", ["render", "run.h5", "--model", "fly.xml", "--out", "data", "--force"],
         "not a scan2sim")
    case("render-video-user-file", ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--video", "notes.txt",
                                    "--force"], "not a scan2sim")
    case("render-same-video-blend", ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--video", "x.mp4",
                                     "--save-blend", "x.mp4"], "same file")
    case("analyze-out-is-log", ["analyze", "run.h5", "--out", "run.h5", "--force"], "input")
    case("analyze-out-cwd", ["analyze", "run.h5", "--out", ".", "--force"], "current folder")
    case("analyze-out-user-folder", ["analyze", "run.h5", "--out", "data", "--force"], "not a scan2sim")
    case("sweep-out-user-folder", ["sweep", "sweep.yaml", "--out", "data"], "not a scan2sim sweep")
    case("sweep-out-cwd", ["sweep", "sweep.yaml", "--out", "."], "current folder|not a scan2sim")
    case("sweep-out-is-spec", ["sweep", "sweep.yaml", "--out", "sweep.yaml"], "input|not a scan2sim")
    case("addon-out-is-file", ["addon", "build", "--out", "notes.txt", "--offline"], "file")
    case("demo-cwd-force", ["demo", "--out", ".", "--force"], "current folder")
    case("demo-user-folder-force", ["demo", "--out", "data", "--force"], "not a scan2sim")
    case("convert-ok", ["convert", "fly.sdf", "new/fly.xml", "--units", "mm-g"], rc=0, changes=("new", "new/*"))
    case("convert-twice-same-meshes", ["convert", "fly.sdf", "again.xml", "--units", "mm-g"], rc=0,
         changes=("again.xml", "meshes/*"))
    case("convert-force-own-file", ["convert", "fly.sdf", "fly.xml", "--units", "mm-g", "--force"], rc=0,
         changes=("fly.xml", "meshes/*"))
    return c


def table_cases():
    c = []
    argv = ["simulate", "fly.xml", "--out", "o.h5", "--replay", "t.csv", "--no-progress"]

    def case(name, content, match="", rc=2, argv=argv):
        c.append(Case("replay tables", name, argv, rc, match, text("t.csv", content) if content is not None else None))

    case("missing", None, "does not exist")
    case("empty", "", "no data rows")
    case("header-only", "time_s,joint_Head\n", "no data rows")
    case("nan-time", "time_s,joint_Head\n0,0.1\nnan,0.2\n0.002,0.1\n", "time")
    case("inf-time", "time_s,joint_Head\n0,0.1\ninf,0.2\n", "time")
    case("time-backwards", "time_s,joint_Head\n0,0.1\n0.002,0.2\n0.001,0.1\n", "does not increase")
    case("time-repeated", "time_s,joint_Head\n0,0.1\n0,0.2\n", "does not increase")
    case("nan-value", "time_s,joint_Head\n0,0.1\n0.001,nan\n", "NaN")
    case("inf-value", "time_s,joint_Head\n0,0.1\n0.001,inf\n", "NaN|finite|inf")
    case("words", "time_s,joint_Head\n0,zero\n", "not a number")
    case("ragged", "time_s,joint_Head\n0,0.1,0.3\n0.001,0.2\n", "cells")
    case("duplicate-column", "time_s,joint_Head,joint_Head\n0,0.1,0.1\n0.001,0.1,0.1\n", "twice")
    case("unknown-column", "time_s,joint_Nope\n0,0.1\n0.001,0.2\n", "names no DoF")
    case("not-utf8", b"time_s,joint_Head\n0,\xff\n", "UTF-8")
    case("binary", bytes(range(256)), "UTF-8|no data|not a number")
    case("one-row", "time_s,joint_Head\n0,0.1\n", "")
    c.append(Case("replay tables", "h5-not-hdf5", ["simulate", "fly.xml", "--out", "o.h5", "--replay", "t.h5"], 2,
                  "HDF5", text("t.h5", "not hdf5")))
    c.append(Case("replay tables", "h5-n-complete-negative", ["simulate", "fly.xml", "--out", "o.h5", "--replay",
                                                             "t.h5"], 2, "n_complete",
                  h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__("n_complete", -5))))
    c.append(Case("replay tables", "h5-empty", ["simulate", "fly.xml", "--out", "o.h5", "--replay", "t.h5"], 2, "",
                  lambda cwd: __import__("h5py").File(cwd / "t.h5", "w").close()))
    return c


def log_cases():
    c = []

    def case(name, setup, match="", verb="analyze", rc=2):
        argv = ["analyze", "t.h5", "--out", "o"] if verb == "analyze" else \
            ["render", "t.h5", "--out", "o", "--no-video"]
        c.append(Case("logs", f"{verb}-{name}", argv, rc, match, setup))

    for verb in ("analyze", "render"):
        case("missing", None, "does not exist", verb)
        case("not-hdf5", text("t.h5", "hello"), "HDF5|not a", verb)
        case("empty-hdf5", lambda cwd: __import__("h5py").File(cwd / "t.h5", "w").close(), "not a scan2sim", verb)
        case("format-version-999", h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__("format_version", 999)),
             "version", verb)
        case("n-complete-negative", h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__("n_complete", -5)),
             "n_complete", verb)
        case("n-complete-huge", h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__("n_complete", 10 ** 9)),
             "n_complete", verb)
        case("nan-positions", h5_edit("run.h5", "t.h5", lambda f: f["links/position"].__setitem__(
            (0, 0, 0), float("nan"))), "not finite", verb)
        case("bad-json-attr", h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__("scene", "{oops")),
             "damaged|not a scan2sim", verb)
        case("fifo", fifo("t.h5"), "FIFO", verb)
        case("dev-zero", lambda cwd: os.symlink("/dev/zero", cwd / "t.h5"), "device", verb)
    c.append(Case("logs", "render-model-outside", ["render", "t.h5", "--out", "o", "--no-video"], 2,
                  "outside the log's folder", h5_edit("run.h5", "t.h5", lambda f: f.attrs.__setitem__(
                      "model_file", "/etc/hostname"))))
    c.append(Case("logs", "render-model-outside-dotdot", ["render", "sub/t.h5", "--out", "o", "--no-video"], 2,
                  "outside the log's folder", steps(lambda cwd: (cwd / "sub").mkdir(),
                                                    h5_edit("run.h5", "sub/t.h5", lambda f: f.attrs.__setitem__(
                                                        "model_file", "../../notes.txt")))))
    c.append(Case("logs", "analyze-ok", ["analyze", "run.h5", "--out", "an", "--no-plots"], 0, changes=("an", "an/*")))
    return c


def _mesh_workers_gone(cwd: Path, result) -> None:
    assert not list(cwd.glob("out*")) or result.rc == 0


def signal_cases():
    c = []
    slow_mesh = ["mesh", "big.npy", "--voxel-size", "20um", "--out", "out", "--workers", "2", "--decimate", "0.5"]

    def big_scan(cwd: Path):
        # Big enough that meshing it outlasts the last signal (1.5 s) with room to spare.
        z, y, x = np.ogrid[:320, :320, :320]
        np.save(cwd / "big.npy", (((z - 160) ** 2 + (y - 160) ** 2 + (x - 160) ** 2 < 150 ** 2) * 200).astype(np.uint8))
    for when in (0.05, 0.5, 1.5):
        c.append(Case("signals", f"mesh-sigint-{when}s", slow_mesh, 130, "interrupted", big_scan,
                      signal_after=(when, signal.SIGINT), limit=30, check=_mesh_workers_gone))
        c.append(Case("signals", f"mesh-sigterm-{when}s", slow_mesh, 143, "terminated", big_scan,
                      signal_after=(when, signal.SIGTERM), limit=30, check=_mesh_workers_gone))
    c.append(Case("signals", "mesh-sigkill", slow_mesh, -9, "", big_scan, signal_after=(1.5, signal.SIGKILL),
                  limit=30, changes=(".out.part-*", ".out.lock", "out.lock")))
    long_sim = ["simulate", "fly.xml", "--out", "o.h5", "--duration", "5", "--no-progress"]
    for when in (0.05, 1.0):
        c.append(Case("signals", f"simulate-sigint-{when}s", long_sim, 130, "interrupted", None,
                      signal_after=(when, signal.SIGINT), limit=30, changes=("o.h5",)))
        c.append(Case("signals", f"simulate-sigterm-{when}s", long_sim, 143, "terminated", None,
                      signal_after=(when, signal.SIGTERM), limit=30, changes=("o.h5",)))
    c.append(Case("signals", "simulate-sigkill", long_sim, -9, "", None, signal_after=(1.0, signal.SIGKILL),
                  limit=30, changes=("o.h5.partial-*", ".o.h5.lock")))
    long_sweep = text("long.yaml", "base:\n  model: fly.xml\n  duration: 5\ngrid:\n  scene.friction: [0.5, 1.0]\n")
    for when in (0.3, 1.5):
        c.append(Case("signals", f"sweep-sigint-{when}s", ["sweep", "long.yaml", "--out", "sw", "--workers", "2",
                                                          "--no-progress"], 130, "interrupted", long_sweep,
                      signal_after=(when, signal.SIGINT), limit=60, changes=("sw", "sw/*", "sw/*/*", "sw/*/*/*")))
    c.append(Case("signals", "convert-sigint", ["convert", "fly.sdf", "o.xml", "--units", "mm-g"], 130,
                  "interrupted", None, signal_after=(0.02, signal.SIGINT), limit=30, changes=()))
    return c


def sweep_cases():
    c = []

    def case(name, content, match="", rc=2, argv=None, setup=None):
        c.append(Case("sweep specs", name, argv or ["sweep", "s.yaml", "--out", "o", "--workers", "1"], rc, match,
                      setup or (text("s.yaml", content) if content is not None else None)))

    case("missing", None, "does not exist")
    case("not-yaml", "base: [\n", "YAML")
    case("not-mapping", "- 1\n", "needs 'base'")
    case("no-base", "grid: {scene.friction: [1]}\n", "needs 'base'")
    case("no-grid", "base: {model: fly.xml}\n", "needs 'base'")
    case("grid-not-mapping", "base: {model: fly.xml}\ngrid: [1, 2]\n", "grid")
    case("grid-empty-values", "base: {model: fly.xml}\ngrid: {scene.friction: []}\n", "grid")
    case("grid-scalar", "base: {model: fly.xml}\ngrid: {scene.friction: 1}\n", "grid")
    case("runs-not-list", "base: {model: fly.xml}\nruns: {a: 1}\n", "runs")
    case("unknown-key", "base: {model: fly.xml}\ngrid: {scene.friction: [1]}\nevil: 1\n", "unknown sweep keys")
    case("too-many-runs", "base: {model: fly.xml}\ngrid:\n" + "".join(
        f"  physics.p{i}: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n" for i in range(6)), "limit")
    case("model-outside", "base: {model: /etc/hostname}\ngrid: {scene.friction: [1]}\n", "leaves")
    case("model-dotdot", "base: {model: ../notes.txt}\ngrid: {scene.friction: [1]}\n", "leaves")
    case("table-outside", "base: {model: fly.xml, controller: {kind: replay, table: /etc/hostname}}\n"
                          "grid: {scene.friction: [1]}\n", "leaves")
    for key, v in (("scene.friction", ".nan"), ("scene.friction", "-1"), ("physics.timestep", "0"),
                   ("physics.timestep", ".inf"), ("duration", "-1"), ("flush_interval", "-1"),
                   ("physics.solver_iterations", "0"), ("physics.erp", "2"), ("scene.friction", "abc")):
        case(f"bad-{key}-{v}", f"base: {{model: fly.xml, duration: 0.01}}\ngrid: {{{key}: [{v}]}}\n", "")
    case("unknown-setting", "base: {model: fly.xml}\ngrid: {nonsense: [1]}\n", "unknown run settings")
    case("unknown-scene-setting", "base: {model: fly.xml}\ngrid: {scene.wobble: [1]}\n", "scene")
    case("dotted-into-number", "base: {model: fly.xml, duration: 0.01}\ngrid: {duration.x: [1]}\n", "")
    case("fifo", None, "FIFO", setup=fifo("s.yaml"))
    case("size-bomb", None, "limit", setup=sparse("s.yaml"))
    case("run-fails-says-why", "base: {model: fly.xml, duration: 0.001, controller: {kind: user, ref: 'nope.py'}}\n"
                               "grid: {scene.friction: [1]}\n", "")
    return c


def simulate_cases():
    c = []
    base = ["simulate", "fly.xml", "--out", "o.h5", "--duration", "0.001", "--no-progress"]

    def case(name, argv, match="", rc=2, setup=None, changes=()):
        c.append(Case("simulate options", name, argv, rc, match, setup, changes=changes))

    for opt in ("--kp", "--kd", "--max-torque", "--duration", "--timestep", "--erp", "--cfm", "--contact-erp",
                "--contact-softness", "--armature", "--friction", "--ball-radius", "--ball-mass", "--ball-friction",
                "--flush-interval"):
        for v in ("nan", "inf", "-1", "abc"):
            if opt in ("--erp", "--contact-erp", "--friction", "--ball-friction") and v == "inf":
                continue
            case(f"{opt[2:]}-{v}", [*base, f"{opt}={v}"], opt)
    case("timestep-huge", [*base, "--timestep", "10"], "--timestep")
    case("erp-2", [*base, "--erp", "2"], "--erp")
    case("solver-iterations-0", [*base, "--solver-iterations", "0"], "--solver-iterations")
    case("solver-iterations-1.5", [*base, "--solver-iterations", "1.5"], "--solver-iterations")
    case("ball-position-nan", [*base, "--ball-position", "0", "nan", "0"], "--ball-position")
    case("ball-position-two", [*base, "--ball-position", "0", "1"], "--ball-position|expected")
    case("ball-position-negative-e", [*base, "--scene", "treadmill", "--ball-position", "-7.1e-05", "-1e-3",
                                      "-4e-3"], "", rc=0, changes=("o.h5",))
    case("contact-links-unknown", [*base, "--contact-links", "NoSuchLink"], "no link named")
    case("contact-links-one-unknown", [*base, "--contact-links", "Thorax,Nope"], "no link named 'Nope'")
    case("self-collision-one", [*base, "--self-collision", "Thorax"], "two link names")
    case("self-collision-unknown", [*base, "--self-collision", "Thorax,Nope"], "no link named")
    for v in ("abc", "nan", "-1", "0.1,nan", "0.1,0,1,1", "1,2,3,4,5"):
        case(f"projectile-{v}", [*base, "--projectile", v], "--projectile")
    case("engine-bad", [*base, "--engine", "havok"], "--engine")
    case("scene-bad", [*base, "--scene", "moon"], "--scene")
    case("units-bad", [*base, "--units", "imperial"], "--units")
    case("replay-and-oscillators", [*base, "--replay", "table.csv", "--oscillators", "tripod"], "not allowed")
    case("controller-missing-file", [*base, "--controller", "nope.py"], "")
    case("controller-outside", [*base, "--controller", "/etc/hostname"], "")
    case("oscillators-missing", [*base, "--oscillators", "nope.yaml"], "")
    case("oscillators-not-yaml", [*base, "--oscillators", "n.yaml"], "", setup=text("n.yaml", "a: [\n"))
    case("oscillators-not-mapping", [*base, "--oscillators", "n.yaml"], "", setup=text("n.yaml", "- 1\n"))
    case("muscles-network-missing", [*base, "--muscles", "nope.yaml"], "")
    case("muscles-network-not-yaml", [*base, "--muscles", "n.yaml"], "", setup=text("n.yaml", "a: [\n"))
    case("muscles-network-excitations-only", [*base, "--oscillators", "n.yaml"], "--muscles",
         setup=text("n.yaml", "oscillators: {a: {}}\nexcitations: [{muscle: m, oscillator: a}]\n"))
    case("model-missing", ["simulate", "nope.xml", "--out", "o.h5"], "does not exist")
    case("model-fifo", ["simulate", "f.xml", "--out", "o.h5"], "FIFO", setup=fifo("f.xml"))
    case("model-dir-empty", ["simulate", "data", "--out", "o.h5"], "")
    case("model-unknown-ext", ["simulate", "notes.txt", "--out", "o.h5"], "")
    case("duration-none-passive", ["simulate", "fly.xml", "--out", "o.h5", "--no-progress"], "duration")
    case("unknown-option", [*base, "--bogus"], "unrecognized")
    case("out-missing", ["simulate", "fly.xml"], "required")
    return c


def render_cases():
    c = []
    base = ["render", "run.h5", "--model", "fly.xml", "--out", "fr", "--no-video"]

    def case(name, argv, match="", rc=2, setup=None):
        c.append(Case("render options", name, argv, rc, match, setup))

    for opt in ("--fps", "--speed", "--zoom", "--body-alpha", "--arrow-scale", "--force-threshold", "--arrow-width",
                "--trail-seconds", "--com-size", "--max-torque"):
        for v in ("nan", "-1", "abc"):
            case(f"{opt[2:]}-{v}", [*base, f"{opt}={v}"], opt)
    for opt in ("--stride", "--workers", "--samples"):
        for v in ("0", "1.5", "abc"):
            case(f"{opt[2:]}-{v}", [*base, opt, v], opt)
    case("body-alpha-2", [*base, "--body-alpha", "2"], "--body-alpha")
    for v in ("0x0", "100000x100000", "axb", "12"):
        case(f"resolution-{v}", [*base, "--resolution", v], "resolution")
    for v in ("#zz0000", "2,0,0", "red", "#fff"):
        case(f"color-{v}", [*base, "--arrow-color", v], "colour")
    case("frames-bad", [*base, "--frames", "a:b"], "frame range")
    case("executor-bad", [*base, "--executor", "ssh://x"], "executor")
    case("no-video-no-png", [*base, "--no-png"], "render nothing")
    case("no-log", ["render", "--out", "fr"], "run log")
    case("no-out", ["render", "run.h5"], "--out")
    case("engine-bad", [*base, "--engine", "povray"], "--engine")
    case("model-missing", ["render", "run.h5", "--model", "nope.xml", "--out", "fr", "--no-video"], "does not exist")
    return c


ALL = [*volume_cases(), *rig_cases(), *sdf_cases(), *mjcf_cases(), *urdf_cases(), *json_cases(), *bomb_cases(),
       *output_cases(), *table_cases(), *log_cases(), *signal_cases(), *sweep_cases(), *simulate_cases(),
       *render_cases()]


def test_the_suite_is_large_and_grouped():
    families = {c.family for c in ALL}
    assert len(ALL) >= 300, len(ALL)
    assert len({c.id for c in ALL}) == len(ALL), "case ids repeat"
    assert {"volumes", "rig specs", "sdf files", "mjcf files", "urdf files", "model.json", "size bombs",
            "output paths", "replay tables", "logs", "signals", "sweep specs", "simulate options",
            "render options"} <= families


@pytest.mark.parametrize("case", ALL, ids=[c.id for c in ALL])
def test_hostile(case, world):
    if case.setup:
        case.setup(world)
    root = world.parent.parent
    before = snapshot(root)
    result = run(case, world)
    judge(case, root, before, result)


def test_ctrl_c_seen_inside_exec_still_exits_130(tmp_path):
    """A Ctrl-C that passed through an exec() of a string (as library code builds
    classes) must not turn the command line's exit 130 into death by SIGINT."""
    import subprocess
    import sys
    script = tmp_path / "stop.py"
    script.write_text("import sys\nfrom scan2sim.processes import acknowledge\n"
                      "try:\n    exec('raise KeyboardInterrupt')\nexcept KeyboardInterrupt:\n    acknowledge()\n"
                      "sys.exit(130)\n")
    assert subprocess.run([sys.executable, "-m", script.stem], cwd=tmp_path).returncode == 130


@pytest.mark.parametrize("when", [0.3, 0.8, 1.5])
def test_ctrl_c_early_in_a_fresh_process(world, when):
    """Ctrl-C while `scan2sim mesh` is still starting (importing, reading) stops it: exit
    130, one sentence, no output and no traceback, in a real process (not a fork)."""
    import subprocess
    import sys
    import time
    z, y, x = np.mgrid[:96, :96, :96]
    np.save(world / "big.npy", (((z - 48) ** 2 + (y - 48) ** 2 + (x - 48) ** 2 < 40 ** 2) * 200).astype(np.uint8))
    proc = subprocess.Popen([sys.executable, "-m", "scan2sim.cli", "mesh", "big.npy", "--voxel-size", "20um",
                             "--out", "out", "--workers", "2"], cwd=world, stderr=subprocess.PIPE, text=True)
    time.sleep(when)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not (world / "out").exists() and not list(world.glob(".out*"))


def test_workers_die_with_a_killed_mesh(world):
    """SIGKILL of `scan2sim mesh` takes its worker processes with it."""
    case = next(c for c in ALL if c.id == "signals-mesh-sigkill")
    case.setup(world)
    result = run(case, world)
    assert result.rc == -9
    assert not result.children_left


def test_peak_memory_of_a_refused_gigabyte(world):
    """A 1 GB input is refused by its size before a byte is read: a fresh process's peak
    memory stays under 300 MB, and the refusal takes well under a second."""
    import subprocess
    import sys
    with open(world / "big.csv", "wb") as f:
        f.write(b"time_s,joint_Head\n")
        f.truncate(GiB + 1)
    # VmHWM is this process's own peak; getrusage's would include the forked test process's.
    code = ("import re, sys, time\n"
            "from scan2sim.cli import main\n"
            "import scan2sim.headless.cli, scan2sim.headless.runner, scan2sim.headless.config\n"
            "import scan2sim.headless.controllers.replay\n"
            "t = time.perf_counter()\n"
            "rc = main(['simulate', 'fly.xml', '--out', 'o.h5', '--replay', 'big.csv'])\n"
            "hwm = re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)\n"
            "print(rc, time.perf_counter() - t, hwm)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=world, capture_output=True, text=True, timeout=120)
    rc, seconds, peak_kib = r.stdout.split()
    assert int(rc) == 2 and "limit" in r.stderr, r.stderr
    assert float(seconds) < 1.0
    assert int(peak_kib) < 300 * 1024, f"peak {int(peak_kib) / 1024:.0f} MB"
    assert not (world / "o.h5").exists()



POOL_KILLED_MID_RESULT = """
import sys, time
import numpy as np
from scan2sim.processes import worker_pool

def big():
    return np.ones(60_000_000)  # a 480 MB result, written through the pool's result pipe

try:
    with worker_pool(1) as pool:
        pool.submit(big)
        time.sleep(float(sys.argv[1]))
        raise KeyboardInterrupt
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_a_pool_stopped_while_a_worker_writes_its_result_lets_the_process_exit():
    """A worker killed half way through writing a big result left half a message in the
    result pipe, and the pool's manager thread (and so the process's exit) waited for the
    rest for ever: `scan2sim mesh` printed "interrupted" and hung (a fresh-clone CI run).
    The stop comes at times that sweep the result's write on this machine."""
    import subprocess
    import sys
    hung, bad = [], []
    for after in np.arange(0.5, 0.9, 0.02):
        try:
            proc = subprocess.run([sys.executable, "-c", POOL_KILLED_MID_RESULT, f"{after:.2f}"],
                                  capture_output=True, text=True, timeout=10)
        except subprocess.TimeoutExpired:
            hung.append(round(float(after), 2))
            continue
        if proc.returncode != 0 or proc.stdout.strip() != "interrupted" or proc.stderr:
            bad.append((round(float(after), 2), proc.returncode, proc.stderr[-300:]))
    assert hung == [] and bad == [], (hung, bad)
