"""Names: those that become file names (parts, links, meshes, frames; a name is a
name, never a path: safe names are kept, others are mapped to a safe stem and the map
is recorded by the caller, summary.json, model.json), and the left/right rules every
layer mirrors by (LFCoxa <-> RFCoxa, arm.L <-> arm.R, Left <-> Right)."""

from __future__ import annotations

import hashlib
import re

_SAFE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}$")
_RESERVED = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}


def is_safe_name(name: str) -> bool:
    return bool(_SAFE.match(name)) and ".." not in name and name.split(".")[0].lower() not in _RESERVED


def file_stem(name: str) -> str:
    """A file-name stem for `name`: the name itself when it is safe, else its safe
    characters and a short digest (so two unsafe names never share a file)."""
    if is_safe_name(name):
        return name
    kept = re.sub(r"[^A-Za-z0-9_+-]+", "_", name).strip("_.")[:64] or "part"
    return f"{kept}_{hashlib.sha1(name.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"


def unique_stems(names) -> dict[str, str]:
    """name -> file stem for every name, distinct even where names differ only in case."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        stem = file_stem(name)
        if stem.lower() in used:
            stem = f"{stem}_{hashlib.sha1(name.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
        used.add(stem.lower())
        out[name] = stem
    return out


_SIDES = [(r"^L(?=[A-Z])", "R"), (r"^R(?=[A-Z])", "L"), (r"([._-])L$", r"\1R"), (r"([._-])R$", r"\1L"),
          (r"([._-])L([._-])", r"\1R\2"), (r"([._-])R([._-])", r"\1L\2"), ("Left", "Right"), ("Right", "Left"),
          ("left", "right"), ("right", "left")]
_LEFT = re.compile(r"^L(?=[A-Z])|[._-]L$|[._-]L[._-]|Left|left")


def other_side(name: str) -> str | None:
    """The other side's name (LFCoxa <-> RFCoxa, arm.L <-> arm.R, Left <-> Right), or None
    for a name with no side."""
    for pat, rep in _SIDES:
        if re.search(pat, name):
            return re.sub(pat, rep, name, count=1)
    return None


def is_left(name: str) -> bool:
    return _LEFT.search(name) is not None
