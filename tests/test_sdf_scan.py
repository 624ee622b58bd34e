"""The SDF scanner (exporters/sdf_scan.c) against the element reader it stands in
for: on every document, either it declines or the Model is the same, field for
field; a bad document gets the element reader's sentence either way."""

from __future__ import annotations

from unittest import mock

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bigmodels import KINDS, big_sdf_text
from conftest import NMF, NMF_SDF
from scan2sim.exporters import sdf, sdf_native
from scan2sim.exporters.meta import NAMESPACE
from scan2sim.exporters.model import ModelError
from scan2sim.exporters.units import MM_G


def _read(path, scanner: bool):
    """The Model, or the error's sentence, with the scanner on or off."""
    try:
        if scanner:
            return sdf.read_sdf(path)
        with mock.patch.object(sdf, "scan", lambda data: None):
            return sdf.read_sdf(path)
    except ModelError as e:
        return f"ModelError: {e}"


def _same_both_ways(path) -> bool:
    """Both readers agree on `path`; whether the scanner read it."""
    assert _read(path, True) == _read(path, False)
    return sdf_native.scan(path.read_bytes()) is not None


def test_the_scanner_is_built():
    # tools/setup.sh builds it (libxml2's headers and a C compiler); without it every
    # SDF is read by the element reader alone, correct but slower.
    assert sdf_native.scanner() is not None


@pytest.mark.parametrize("kind", KINDS)
def test_big_models_are_scanned_and_read_the_same(tmp_path, kind):
    path = tmp_path / "big.sdf"
    path.write_text(big_sdf_text(3_000, kind))
    assert _same_both_ways(path)


def test_our_own_sdf_is_scanned_and_reads_the_same(tmp_path, sample, nmf_model):
    """What the writer writes (dummy links, DoF groups and extras in the metadata block,
    materials, meshes) takes the scanner and reads as the element reader reads it."""
    from scan2sim.exporters.sdf import write_sdf

    for name, model in (("sample", sample), ("nmf", nmf_model)):
        path = write_sdf(model, tmp_path / name / "model.sdf")
        assert _same_both_ways(path)
        assert any(len(j.dofs) > 1 for j in sdf.read_sdf(path).joints)  # the metadata's DoF groups were read


def test_neuromechfly_is_scanned_and_reads_the_same():
    if not NMF_SDF.exists():
        pytest.skip(f"NeuroMechFly data not found at {NMF}")
    fast = sdf.read_sdf(NMF_SDF, units=MM_G, model_dir=NMF)
    with mock.patch.object(sdf, "scan", lambda data: None):
        assert fast == sdf.read_sdf(NMF_SDF, units=MM_G, model_dir=NMF)
    assert sdf_native.scan(NMF_SDF.read_bytes()) is not None


# --- generated documents ------------------------------------------------------------------------------------

_GOOD_NUMBERS = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.floats(-10, 10, allow_nan=False).map(lambda v: f"{v:.6g}"),
    st.integers(-10**20, 10**20).map(str),
    st.sampled_from(["0", "-0", "+1", ".5", "5.", "1e-3", "1E+3", "-2.5e-7", " 0.25 ", "\n1\t", "007",
                     "123456789012345678901234", "0.1000000000000000055511151231257827", "1e308", "4.9e-324"]))
_ODD_NUMBERS = st.one_of(_GOOD_NUMBERS, st.sampled_from(["1_0", "inf", "nan", "0x1p3", "", "1e", "--1", "1.2.3",
                                                          "\u0661", "1e400", "\u00a01"]))
_SPACE = st.sampled_from([" ", "  ", "\n", "\t", " \n "])


def _numbers(odd: bool):
    return _ODD_NUMBERS if odd else _GOOD_NUMBERS


@st.composite
def _vector(draw, n: int, odd: bool) -> str:
    count = draw(st.sampled_from([n, n, n, n - 1, n + 1])) if odd else n
    return draw(_SPACE).join(draw(st.lists(_numbers(odd), min_size=count, max_size=count)))


@st.composite
def _pose(draw, names: list[str], odd: bool) -> str:
    attrs = ""
    if names and draw(st.booleans()):
        attrs += f" relative_to='{draw(st.sampled_from([*names, '__model__', 'nowhere']))}'"
    if odd and draw(st.integers(0, 3)) == 0:
        attrs += draw(st.sampled_from([" degrees='true'", " rotation_format='quat_xyzw'", " foo='1'"]))
    return f"<pose{attrs}>{draw(_vector(6, odd))}</pose>"


def _maybe(draw, text: str, p: int = 2) -> str:
    return text if draw(st.integers(0, p - 1)) == 0 else ""


def _filler(odd: bool):
    """What may sit between elements; elements the Model cannot hold (kept.py) only in odd
    documents, since the scanner leaves them to the element reader."""
    return st.sampled_from(["", "", "<!-- a comment -->", "<?pi data?>"] + (
        ["<self_collide>false</self_collide>", "<x:extra xmlns:x='urn:x'>1</x:extra>", "<pose/>"] if odd else []))


@st.composite
def _value(draw, tag: str, odd: bool) -> str:
    kind = draw(st.integers(0, 9 if odd else 6))
    if kind == 0:
        return ""
    if kind == 1:
        return f"<{tag}/>"
    if kind == 2:
        return f"<{tag}>{draw(_numbers(odd))}</{tag}><{tag}>2</{tag}>"  # only the first counts
    if kind == 3:
        return f"<{tag}> </{tag}>"
    if kind == 7:
        return f"<{tag}>1<!-- split -->2</{tag}>"
    if kind == 8:
        return f"<{tag}>1<x/></{tag}>"
    return f"<{tag}>{draw(_numbers(odd))}</{tag}>"


@st.composite
def _geometry(draw, odd: bool) -> str:
    kinds = ["mesh", "box", "sphere", "cylinder", "capsule"] + (["plane", "none", "empty"] if odd else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "none":
        return ""
    if kind == "empty":
        return "<geometry/>"
    uris = ["part.stl", " part.stl "] + (["", "gone.stl", "../out.stl"] if odd else [])
    body = {"mesh": lambda: (f"<uri>{draw(st.sampled_from(uris))}</uri>"
                             + _maybe(draw, f"<scale>{draw(_vector(3, odd))}</scale>")),
            "box": lambda: _maybe(draw, f"<size>{draw(_vector(3, odd))}</size>", 10 if odd else 1),
            "sphere": lambda: draw(_value("radius", odd)),
            "cylinder": lambda: draw(_value("radius", odd)) + draw(_value("length", odd)),
            "capsule": lambda: draw(_value("radius", odd)) + draw(_value("length", odd)),
            "plane": lambda: "<normal>0 0 1</normal>"}[kind]()
    # The first element in <geometry> is its shape: only comments and instructions may precede it.
    before = draw(_filler(odd) if odd else st.sampled_from(["", "<!-- a comment -->", "<?pi data?>"]))
    return f"<geometry>{before}<{kind}>{body}</{kind}></geometry>"


@st.composite
def _shape(draw, tag: str, names: list[str], odd: bool) -> str:
    name = draw(st.sampled_from(["", " name='s'", " name=''", " name='s&amp;t'"]))
    extra = ""
    if draw(st.integers(0, 2)) == 0:
        colours = (f"<diffuse>{draw(_vector(draw(st.sampled_from([2, 3, 4])), odd))}</diffuse>"
                   if draw(st.booleans()) else "") + f"<ambient>{draw(_vector(4, odd))}</ambient>"
        extra = f"<material>{colours}</material>"
    if tag == "collision" and draw(st.integers(0, 2)) == 0:
        mu, other = draw(_numbers(odd)), draw(_numbers(odd))
        extra += draw(st.sampled_from([
            f"<surface><friction><ode><mu>{mu}</mu><mu2>{other}</mu2></ode>"
            f"<bullet><friction>{other}</friction></bullet></friction></surface>",
            f"<surface><friction><bullet><friction>{mu}</friction></bullet></friction></surface>",
            f"<surface><friction><ode/><ode><mu>{mu}</mu></ode></friction><friction><ode><mu>{other}</mu></ode>"
            "</friction></surface>",
            *([f"<surface/><surface><contact/><friction><ode><mu> </mu></ode><bullet><friction>{mu}</friction>"
               "</bullet></friction></surface>",
               "<surface><bounce/></surface>",  # contact properties: the element reader's
               f"<surface><bounce><restitution_coefficient>{other}</restitution_coefficient></bounce>"
               f"<friction><torsional><coefficient>{mu}</coefficient></torsional></friction>"
               f"<contact><collide_bitmask>{draw(st.sampled_from(['3', '0', '70000', '1.5']))}</collide_bitmask>"
               f"<ode><kp>{mu}</kp></ode></contact></surface>"] if odd else [])]))
    return (f"<{tag}{name}>{draw(_filler(odd))}{_maybe(draw, draw(_pose(names, odd)))}{draw(_geometry(odd))}"
            f"{extra}</{tag}>")


@st.composite
def _link(draw, i: int, names: list[str], odd: bool) -> str:
    name = draw(st.sampled_from([f"l{i}"] * 8 + [f"l{i}\u00e9", "world"] + ([""] if odd else [])))
    inertial = ""
    if draw(st.integers(0, 3)) > 0:
        inertia = "".join(draw(_value(t, odd)) for t in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
        inertial = (f"<inertial>{_maybe(draw, draw(_pose([], odd)))}{draw(_value('mass', odd))}"
                    f"{_maybe(draw, f'<inertia>{inertia}</inertia>', 1)}</inertial>")
    shapes = "".join(draw(_shape(draw(st.sampled_from(["visual", "collision"])), names, odd))
                     for _ in range(draw(st.integers(0, 2))))
    pose = _maybe(draw, draw(_pose(names[:i], odd)), 1) + _maybe(draw, "<pose>9 9 9 0 0 0</pose>", 4)
    return f"<link name='{name}'>{draw(_filler(odd))}{pose}{inertial}{shapes}</link>"


@st.composite
def _joint(draw, i: int, names: list[str], odd: bool) -> str:
    kinds = ["revolute", "revolute", "continuous", "prismatic", "fixed"] + (["ball", ""] if odd else [])
    kind = draw(st.sampled_from(kinds))
    parent = draw(st.sampled_from([*names[:i], "world", "nowhere"])) if i else "world"
    axis = ""
    if draw(st.integers(0, 9)) > 0:
        expressed = draw(st.sampled_from(["", "", " expressed_in='__model__'", f" expressed_in='{parent}'",
                                          " expressed_in='nowhere'"]))
        limit = "".join(draw(_value(t, odd)) for t in ("lower", "upper", "effort", "velocity"))
        dynamics = "".join(draw(_value(t, odd)) for t in ("damping", "spring_stiffness", "spring_reference",
                                                          "friction"))
        axis = (f"<axis>{_maybe(draw, f'<xyz{expressed}>{draw(_vector(3, odd))}</xyz>', 10)}"
                f"{_maybe(draw, '<use_parent_model_frame> true </use_parent_model_frame>', 4)}"
                f"{_maybe(draw, f'<limit>{limit}</limit>')}{_maybe(draw, f'<dynamics>{dynamics}</dynamics>')}"
                "</axis>")
    child = names[i] if draw(st.integers(0, 19)) else "nowhere"
    type_attr = f" type='{kind}'" if kind else ""
    return (f"<joint name='j{i}'{type_attr}>{draw(_filler(odd))}<parent> {parent} </parent><child>{child}</child>"
            f"{_maybe(draw, draw(_pose([*names, parent], odd)))}{axis}</joint>")


@st.composite
def sdf_documents(draw) -> str:
    """SDF models of 1 to 5 links: half of them plain (what the scanner should read),
    half odd (numbers and features it leaves to the element reader, and errors)."""
    odd = draw(st.booleans())
    n = draw(st.integers(1, 5))
    names = [f"l{i}" for i in range(n)]
    links = "".join(draw(_link(i, names, odd)) for i in range(n))
    joints = "".join(draw(_joint(i, names, odd)) for i in range(1, n))
    meta = _maybe(draw, f"<scan2sim:meta xmlns:scan2sim='{NAMESPACE}'>{{}}</scan2sim:meta>", 6)
    model = f"<model name='{draw(st.sampled_from(['m', '']))}'>{meta}{links}{joints}</model>"
    return f"<?xml version='1.0'?>\n<sdf version='1.8'>{draw(_filler(odd))}{model}</sdf>\n"


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(text=sdf_documents())
def test_generated_documents_read_the_same(tmp_path, text):
    (tmp_path / "part.stl").write_bytes(b"solid p\nendsolid p\n")
    path = tmp_path / "model.sdf"
    path.write_text(text)
    _same_both_ways(path)


def test_generated_documents_often_take_the_scanner(tmp_path):
    """The comparison above means something only where the scanner reads the document."""
    (tmp_path / "part.stl").write_bytes(b"solid p\nendsolid p\n")
    outcomes = []

    @settings(max_examples=150, derandomize=True, database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(text=sdf_documents())
    def read(text):
        path = tmp_path / "model.sdf"
        path.write_text(text)
        outcomes.append(_same_both_ways(path))

    read()
    print(f"scanned {sum(outcomes)} of {len(outcomes)}")
    assert sum(outcomes) >= 0.4 * len(outcomes)


@pytest.mark.parametrize("text", [
    b"", b"not xml", b"<sdf><model name='m'><link name='a'></link>",  # truncated
    "<?xml version='1.0' encoding='UTF-16'?><sdf version='1.8'><model name='m'><link name='a'/></model></sdf>"
    .encode("utf-16"),
    b"<sdf><model name='m'><link name='a'/></model><model name='n'/></sdf>",
    b"<sdf><world name='w'><model name='m'><link name='a'/></model></world></sdf>",
    b"<sdf xmlns='urn:x'><model name='m'><link name='a'/></model></sdf>",
    b"<sdf><model name='m'><link name='a'><pose>&bad;</pose></link></model></sdf>",
    b"<sdf><model name='m'><link name='a'><pose><![CDATA[1 2 3 0 0 0]]></pose></link></model></sdf>",
    b"<sdf><model name='m'><link name='a'><pose>1 2 3 0 0 0<x/></pose></link></model></sdf>",
    b"<sdf><model name='m'><model name='inner'/></model></sdf>",
    b"<sdf><model name='m'><link name='a'><inertial><mass>\xc2\xa01</mass></inertial></link></model></sdf>",
])
def test_odd_documents_read_the_same(tmp_path, text):
    path = tmp_path / "model.sdf"
    path.write_bytes(text)
    _same_both_ways(path)
