"""`scan2sim convert` and `validate` from the command line, on good and hostile input."""

import json
import subprocess
import sys

import pytest

from scan2sim.exporters.model_json import write_model_json


def scan2sim(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "scan2sim.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def test_help_lists_the_verbs():
    r = scan2sim("--help")
    assert r.returncode == 0
    for verb in ("convert", "validate", "mesh", "build", "simulate", "render"):
        assert verb in r.stdout


@pytest.fixture()
def model_dir(sample, tmp_path):
    return write_model_json(sample, tmp_path / "model").parent


@pytest.mark.parametrize("ext", ["sdf", "xml", "urdf"])
def test_convert_json_to_each_format_and_back(model_dir, tmp_path, ext):
    out = tmp_path / "out" / f"sample.{ext}"
    r = scan2sim("convert", model_dir, out, "--units", "mm-g")
    assert r.returncode == 0, r.stderr
    assert out.is_file() and (out.parent / "meshes" / "Thorax.stl").is_file()
    back = tmp_path / "back"
    r = scan2sim("convert", out, back)
    assert r.returncode == 0, r.stderr
    r = scan2sim("validate", back)
    assert r.returncode == 0 and "ok" in r.stdout, r.stdout + r.stderr


XXE = """<?xml version="1.0"?>
<!DOCTYPE sdf [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<sdf version="1.7"><model name="&xxe;"><link name="a"/></model></sdf>"""

LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<sdf version="1.7"><model name="&lol3;"><link name="a"/></model></sdf>"""

INERTIAL = "<inertial><mass>{m}</mass><inertia><ixx>1</ixx><iyy>1</iyy><izz>1</izz></inertia></inertial>"


def _two_links(joint: str, mass: float = 1.0, mesh: str = "") -> str:
    geo = f"<visual name='v'><geometry><mesh><uri>{mesh}</uri></mesh></geometry></visual>" if mesh else ""
    return (f"<sdf version='1.7'><model name='m'><link name='a'>{INERTIAL.format(m=mass)}{geo}</link>"
            f"<link name='b'>{INERTIAL.format(m=1)}</link>{joint}</model></sdf>")


HINGE = "<joint name='j' type='revolute'><parent>{p}</parent><child>{c}</child><axis><xyz>0 0 1</xyz>{lim}</axis></joint>"

HOSTILE = {
    "xxe": (XXE, "DOCTYPE"),
    "billion_laughs": (LAUGHS, "DOCTYPE"),
    "escaping_mesh": (_two_links(HINGE.format(p="a", c="b", lim=""), mesh="../../etc/passwd.stl"),
                      "leaves the model directory"),
    "missing_link": (_two_links(HINGE.format(p="a", c="nowhere", lim="")), "'nowhere', which does not exist"),
    "cycle": (_two_links(HINGE.format(p="a", c="b", lim="") +
                         HINGE.replace("'j'", "'k'").format(p="b", c="a", lim="")), "cycle"),
    "zero_mass": (_two_links(HINGE.format(p="a", c="b", lim=""), mass=0.0), "mass: must be > 0"),
    "lower_above_upper": (_two_links(HINGE.format(p="a", c="b",
                                                  lim="<limit><lower>2</lower><upper>1</upper></limit>")),
                          "lower limit 2.0 is above upper limit 1.0"),
    "not_xml": ("<sdf><model name='m'>", "not well-formed"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_input_gets_one_clear_error_and_no_output(tmp_path, case):
    text, expected = HOSTILE[case]
    src = tmp_path / "in" / "bad.sdf"
    src.parent.mkdir()
    src.write_text(text)
    out = tmp_path / "out"
    for target in (out / "bad.xml", out / "bad.urdf", out / "bad.sdf", out / "model"):
        r = scan2sim("convert", src, target)
        assert r.returncode == 2, (case, target, r.stdout, r.stderr)
        assert expected in r.stderr, (case, r.stderr)
        assert r.stderr.startswith("scan2sim convert: error:"), r.stderr
        assert "Traceback" not in r.stderr
    assert not out.exists() or not any(out.rglob("*")), f"{case}: output was written"
    r = scan2sim("validate", src)
    assert r.returncode != 0 and expected in r.stderr


def test_model_json_reports_every_problem_with_its_path(model_dir, tmp_path):
    data = json.loads((model_dir / "model.json").read_text())
    data["links"][3]["inertial"]["mass"] = 0
    data["joints"][0]["dofs"][0]["axis"] = "up"
    (model_dir / "model.json").write_text(json.dumps(data))
    r = scan2sim("validate", model_dir)
    assert r.returncode == 2
    assert "links[3].inertial.mass: must be > 0" in r.stderr
    assert "joints[0].dofs[0].axis" in r.stderr


def test_existing_output_survives_a_failed_convert(model_dir, tmp_path):
    out = tmp_path / "out" / "model.xml"
    assert scan2sim("convert", model_dir, out, "--units", "mm-g").returncode == 0
    before = out.read_bytes()
    bad = tmp_path / "bad.sdf"
    bad.write_text(HOSTILE["cycle"][0])
    assert scan2sim("convert", bad, out).returncode == 2
    assert out.read_bytes() == before


def test_mjcf_units_follow_what_mujoco_takes(model_dir, tmp_path):
    """The sample insect (0.5 mg): in SI MuJoCo refuses its links, so the default units
    write MJCF in mm-g and say so; MuJoCo's compiler takes the file. --units si still gets
    the refusal. A body of human scale stays SI."""
    import mujoco

    from scan2sim.exporters.formats import read_model, write_model
    from scan2sim.exporters.units import MM_G, to_units
    out = tmp_path / "auto" / "insect.xml"
    r = scan2sim("convert", model_dir, out)
    assert r.returncode == 0, r.stderr
    assert "mm-g" in r.stdout and "note: writing mm-g units" in r.stderr
    assert mujoco.MjModel.from_xml_path(str(out)).nbody > 1
    assert read_model(out).total_mass() == pytest.approx(read_model(model_dir).total_mass(), rel=1e-9)
    r = scan2sim("convert", model_dir, tmp_path / "si" / "insect.xml", "--units", "si")
    assert r.returncode == 2 and "MuJoCo refuses" in r.stderr and not (tmp_path / "si" / "insect.xml").exists()
    # Its numbers in mm-g read as SI: 3.6 m long, every link far above MuJoCo's floors.
    big = write_model(to_units(read_model(model_dir), MM_G), tmp_path / "big", "json")
    r = scan2sim("convert", big, tmp_path / "big.xml")
    assert r.returncode == 0 and "si)" in r.stdout and "note:" not in r.stderr, r.stdout + r.stderr


def test_units_that_make_no_animal_are_named(sample):
    """The sample insect is plausible in SI; its own numbers in mm-g, read as SI, give a
    body 10^6 times too thin, and the hint names --input-units mm-g (and the other way)."""
    from scan2sim.exporters.checks import body_density, units_hint
    from scan2sim.exporters.units import MM_G, from_units, to_units
    assert 300 < body_density(sample) < 3000
    assert units_hint(sample, "si") is None
    misread = to_units(sample, MM_G)  # mm-g numbers taken for SI
    assert body_density(misread) == pytest.approx(body_density(sample) * 1e-6, rel=1e-6)
    assert "pass --input-units mm-g" in units_hint(misread, "si")
    assert "pass --input-units si" in units_hint(from_units(sample, MM_G), "mm-g")


NMF_SDF = "../shared/data/neuromechfly/sdf/neuromechfly_noLimits.sdf"


def test_neuromechfly_read_in_the_wrong_units_gets_one_warning():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    sdf = root / NMF_SDF
    if not sdf.is_file():
        pytest.skip("needs ../shared/data/neuromechfly")
    r = scan2sim("validate", sdf, "--model-dir", sdf.parents[1])
    assert r.returncode == 0 and r.stderr.count("warning:") == 1 and "--input-units mm-g" in r.stderr, r.stderr
    r = scan2sim("validate", sdf, "--model-dir", sdf.parents[1], "--input-units", "mm-g")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr


def test_readme_neuromechfly_convert_works_as_written(tmp_path):
    """The README's NeuroMechFly convert and validate lines, run word for word from a
    folder beside ../shared as a clone sits."""
    import shlex
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    shared = root.parent / "shared"
    if not (root / NMF_SDF).is_file():
        pytest.skip("needs ../shared/data/neuromechfly")
    text = (root / "README.md").read_text().replace("\\\n", " ")
    lines = [ln.split("#")[0].strip() for ln in text.splitlines()]
    start = next(k for k, ln in enumerate(lines) if ln.startswith("scan2sim convert ../shared/data/neuromechfly"))
    commands = [lines[start], lines[start + 1]]
    assert commands[1] == "scan2sim validate out/nmf.xml", commands
    (tmp_path / "shared").symlink_to(shared)
    work = tmp_path / "clone"
    work.mkdir()
    for command in commands:
        words = shlex.split(command)
        assert words[0] == "scan2sim"
        r = scan2sim(*words[1:], cwd=work)
        assert r.returncode == 0 and "warning" not in r.stderr, command + "\n" + r.stderr
    assert (work / "out" / "nmf.xml").is_file()
