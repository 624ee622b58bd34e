"""What a reader finds but the Model cannot hold: equality constraints, sensors,
cameras, lights, plugins, textures, other actuators and tendons, a format's own
settings. Each such element is kept as XML text in `model.meta["kept"]`, with the
format and the element it sat in, so that it is listed in one warning, travels in
every metadata block, and is written back by the writer of its own format.

An entry is a dict: `format` (a format name), `parent` (where it sat: "" for the
document's model element, "asset", "worldbody", "link:NAME", "joint:NAME", ...),
`units` (the unit system its numbers are in) and `xml`."""

from __future__ import annotations

import copy
import warnings
from collections import Counter
from collections.abc import Callable, Iterable

from lxml import etree

from .model import ModelError
from .xmlsafe import local, parse_xml_bytes

KEY = "kept"


def unread(el, read: Iterable[str]) -> list:
    """`el`'s child elements whose tag (namespace included) is not in `read`; comments
    and processing instructions are not content."""
    read = set(read)
    return [c for c in el if isinstance(c.tag, str) and c.tag not in read]


def flat_places(model_el) -> Callable[[str], object | None]:
    """Where an SDF or URDF entry goes: "" the model element, "link:NAME" and
    "joint:NAME" its children of that name."""
    named = {f"{c.tag}:{c.get('name')}": c for c in model_el if c.tag in ("link", "joint")}
    named[""] = model_el
    return named.get


def entry(fmt: str, parent: str, el, units: str) -> dict:
    """The kept form of `el` (a copy without layout whitespace, so that a written and
    re-read element compares equal)."""
    el = copy.deepcopy(el)
    for e in el.iter():
        if e.text is not None and not e.text.strip():
            e.text = None
        if e.tail is not None and not e.tail.strip():
            e.tail = None
    inner = el[0] if local(el.tag) == "frame" and len(el) == 1 else el  # placed by the enclosing frames
    return {"format": fmt, "parent": parent, "units": units, "tag": local(inner.tag),
            "xml": etree.tostring(el, with_tail=False, encoding="unicode")}


def entries(previous, fmt: str, fresh: list[dict]) -> list[dict]:
    """The kept list of a model read from a `fmt` file: what that file holds (`fresh`)
    and, from its metadata block (`previous`), what other formats kept."""
    return [e for e in checked(previous) if e["format"] != fmt] + fresh


def checked(kept) -> list[dict]:
    """`kept` (None: empty) if it is a list of entries; else one sentence."""
    if kept is None:
        return []
    if not isinstance(kept, list) or not all(
            isinstance(e, dict) and all(isinstance(e.get(k), str) for k in ("xml", "format", "parent"))
            and isinstance(e.get("units", ""), str) for e in kept):
        raise ModelError("the scan2sim metadata block's list of kept elements is damaged; re-export the model")
    return kept


def record(info: dict, previous, fmt: str, unread, units: str, source: str) -> None:
    """Put the kept list of a model read from a `fmt` file into its meta dict `info`:
    `unread` (parent, element) pairs of the file, `previous` its metadata block's list."""
    try:
        found = entries(previous, fmt, [entry(fmt, parent, el, units) for parent, el in unread])
    except ModelError as e:
        raise ModelError(e.problems, source=source) from None
    if found:
        info[KEY] = found
    else:
        info.pop(KEY, None)


def tag_of(e: dict) -> str:
    if isinstance(e.get("tag"), str):
        return e["tag"]
    text = e["xml"].lstrip()
    end = next((i for i, ch in enumerate(text[1:], 1) if ch in " \t\r\n/>"), len(text))
    return local(text[1:end])


def summary(kept: list[dict] | None) -> str | None:
    """One clause listing what is kept, by format and tag, or None when nothing is."""
    kept = checked(kept)
    if not kept:
        return None
    by_format: dict[str, Counter] = {}
    for e in kept:
        by_format.setdefault(e["format"], Counter())[tag_of(e)] += 1
    parts = []
    for fmt, tags in by_format.items():
        shown = ", ".join(f"<{t}>" + (f" x{n}" if n > 1 else "") for t, n in sorted(tags.items()))
        parts.append(f"{shown} (written back to {fmt.upper()} output only)")
    n = len(kept)
    return (f"{n} element{'s' if n > 1 else ''} the Model cannot hold {'are' if n > 1 else 'is'} kept in its "
            f"metadata block: " + "; ".join(parts))


def restore(kept: list[dict] | None, fmt: str, units: str, place: Callable[[str], object | None],
            fits: Callable[[object], str | None] = lambda el: None) -> list[str]:
    """Append each `fmt` entry to the element `place(parent)` gives. An entry is left
    out, with a reason in the returned list, when its parent is not in the output, its
    numbers are in other units, or `fits(element)` says why it would not load."""
    left_out = []
    for e in checked(kept):
        if e["format"] != fmt:
            continue
        what = f"<{tag_of(e)}>" + (f" in {e['parent']}" if e["parent"] else "")
        if e.get("units", units) != units:
            left_out.append(f"{what}: its numbers are in {e['units']}, the output in {units}")
            continue
        target = place(e["parent"])
        if target is None:
            left_out.append(f"{what}: that element is not in the output")
            continue
        el = parse_xml_bytes(e["xml"].encode(), "the scan2sim metadata block", fmt.upper())
        why = fits(el)
        if why:
            left_out.append(f"{what}: {why}")
            continue
        target.append(el)
    return left_out


class LeftOut(UserWarning):
    """A writer could not put kept elements back; the message lists them and why."""

    def __init__(self, reasons: list[str]):
        n = len(reasons)
        super().__init__(f"{n} kept element{'s' if n > 1 else ''} not written: " + "; ".join(reasons))


def write_back(kept: list[dict] | None, fmt: str, units: str, place: Callable[[str], object | None],
               fits: Callable[[object], str | None] = lambda el: None) -> None:
    """`restore`, with a LeftOut warning for what could not be put back."""
    left_out = restore(kept, fmt, units, place, fits)
    if left_out:
        warnings.warn(LeftOut(left_out), stacklevel=3)
