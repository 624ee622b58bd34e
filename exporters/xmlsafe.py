"""Parsing untrusted XML: no DTDs, no external entities, no network, no entity
expansion (so no billion laughs), bounded size and depth."""

from __future__ import annotations

import math
import re
from pathlib import Path

from lxml import etree

from scan2sim.inputs import LIMITS, read_input_bytes

from .model import ModelError

MAX_BYTES = LIMITS["model"]
_DECL = re.compile(rb"""^<\?xml[^>]*encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")


def parse_xml(path: str | Path, what: str = "XML") -> etree._Element:
    path = Path(path)
    data = read_input_bytes(path, f"{what} file", "model", error=ModelError)
    return parse_xml_bytes(data, str(path), what)


def _decoded(data: bytes) -> str:
    """The document as text, whatever its declared or byte-order-marked encoding,
    so that the checks below see what the parser will see."""
    for bom, codec in ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe\x00\x00", "utf-32-le"),
                       (b"\x00\x00\xfe\xff", "utf-32-be"), (b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be")):
        if data.startswith(bom):
            return data[len(bom):].decode(codec, errors="replace")
    if data[:4] in (b"<\x00?\x00", b"<\x00\x00\x00"):
        return data.decode("utf-32-le" if data[1:4] == b"\x00\x00\x00" else "utf-16-le", errors="replace")
    if data[:4] in (b"\x00<\x00?", b"\x00\x00\x00<"):
        return data.decode("utf-32-be" if data[:3] == b"\x00\x00\x00" else "utf-16-be", errors="replace")
    m = _DECL.match(data[:200])
    codec = m.group(1).decode() if m else "utf-8"
    try:
        return data.decode(codec, errors="replace")
    except LookupError:
        return data.decode("latin-1")


_ASCII_COMPATIBLE = {"utf-8", "utf8", "us-ascii", "ascii", "iso-8859-1", "latin-1", "latin1", "windows-1252",
                     "cp1252"}


def _ascii_compatible(data: bytes) -> bool:
    """No byte-order mark or UTF-16/32 pattern, and a declared encoding (if any) that
    writes ASCII as ASCII."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff") or data[:4] in (b"\x00\x00\xfe\xff", b"<\x00?\x00", b"<\x00\x00\x00",
                                                             b"\x00<\x00?", b"\x00\x00\x00<"):
        return False
    m = _DECL.match(data[3:200] if data.startswith(b"\xef\xbb\xbf") else data[:200])
    return m is None or m.group(1).decode().lower() in _ASCII_COMPATIBLE


def check_xml_bytes(data: bytes, source: str, what: str = "XML") -> None:
    """Refuse what no parser may see: too many bytes, a DOCTYPE or ENTITY declaration
    in whatever encoding the document declares."""
    if len(data) > MAX_BYTES:
        raise ModelError(f"{source}: {what} file is {len(data)} bytes, over the {MAX_BYTES} byte limit")
    # In an ASCII-compatible encoding the declaration's bytes are its ASCII letters: no
    # need to decode a big file to look for them.
    if _ascii_compatible(data):
        low = data.lower()
        declared = b"<!doctype" in low or b"<!entity" in low
    else:
        text = _decoded(data).lower()
        declared = "<!doctype" in text or "<!entity" in text
    if declared:
        raise ModelError(f"{source}: {what} files with a DOCTYPE or ENTITY declaration are refused "
                         "(they can read local files or expand without bound); remove the declaration")


_VERSION = re.compile(rb"""(<\?xml\s+version\s*=\s*["'])([^"']*)(["'])""")


def _as_tinyxml_reads(data: bytes) -> bytes:
    """The document as TinyXML, the parser of PyBullet and urdfdom, takes it: whitespace
    before the XML declaration and a declared version other than 1.0 or 1.1 (many
    published URDFs say "0.0") do not stop it, and they stop libxml2."""
    if not _ascii_compatible(data) or data.startswith(b"\xef\xbb\xbf"):
        return data
    stripped = data.lstrip()
    if len(stripped) != len(data) and stripped.startswith(b"<?xml"):
        data = stripped
    m = _VERSION.match(data)
    if m and m.group(2) not in (b"1.0", b"1.1"):
        data = m.group(1) + b"1.0" + m.group(3) + data[m.end():]
    return data


def parse_xml_bytes(data: bytes, source: str, what: str = "XML") -> etree._Element:
    check_xml_bytes(data, source, what)
    data = _as_tinyxml_reads(data)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                             huge_tree=False, remove_comments=True, remove_pis=True)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise ModelError(f"{source}: not well-formed {what} ({e.msg}, line {e.lineno}); "
                         "fix the file or re-export it") from None
    if root is None:
        raise ModelError(f"{source}: empty {what} document")
    info = root.getroottree().docinfo
    if info.doctype or info.internalDTD is not None or info.externalDTD is not None:
        raise ModelError(f"{source}: {what} files with a DOCTYPE are refused; remove the declaration")
    for _ in root.iter(etree.Entity):  # filtered in C: a big tree is not walked in Python
        raise ModelError(f"{source}: entity references are refused in {what} files")
    return root


def local(tag) -> str:
    """Tag name without a namespace."""
    return tag.split("}", 1)[1] if isinstance(tag, str) and tag.startswith("{") else tag


def parse_numbers(text: str | None, counts: int | tuple[int, ...] | None, label: str = "") -> list[float]:
    """The finite numbers in a whitespace-separated `text`; ValueError with a sentence
    (prefixed by `label`, e.g. "pos=") when they are not what is expected."""
    shown = f"{label}{(text or '').strip()!r}"
    try:
        vals = [float(t) for t in (text or "").split()]
    except ValueError:
        raise ValueError(f"{shown} is not a list of numbers; fix the number") from None
    allowed = (counts,) if isinstance(counts, int) else counts
    if allowed is not None and len(vals) not in allowed:
        want = " or ".join(str(c) for c in allowed)
        raise ValueError(f"expects {want} number{'s' if allowed != (1,) else ''}, found {len(vals)} ({shown})")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{shown} holds a non-finite number")
    return vals


class FileReader:
    """What every model-file reader keeps: where the file is, the folder its mesh
    paths must stay in, and one way to fail with the file's name in front."""

    def __init__(self, path: Path, model_dir: Path, allow_outside: bool):
        self.path = path
        self.source = str(path)
        self.file_dir = path.parent
        self.model_dir = model_dir
        self.allow_outside = allow_outside

    def fail(self, where: str, message: str):
        raise ModelError([(where, message)], source=self.source)

    def shape(self, geometry, where: str, missing: str):
        """The shape element inside a <geometry> element, its kind and where it is; fails
        with `missing` when there is none."""
        if geometry is None or len(geometry) == 0:
            self.fail(where, missing)
        g = geometry[0]
        kind = local(g.tag)
        return g, kind, f"{where}/geometry/{kind}"
