"""Names tables whose entries may list several parts: a label id named
"A3+A4" marks voxels inside both A3 and A4 (segments that overlap, as published
meshes do where they meet), so one label volume holds overlapping parts exactly.
Each listed part has its own plain id too; its voxels are its own id's plus
those of every overlap id that lists it."""

from __future__ import annotations

import numpy as np

from scan2sim.errors import UserError

SEP = "+"
"""Joins the parts of an overlap entry; part names cannot contain it."""


def members(name: str) -> tuple[str, ...]:
    """The parts a names-table entry stands for (one for a plain entry)."""
    return tuple(p.strip() for p in name.split(SEP))


def overlap_name(parts) -> str:
    return SEP.join(sorted(parts))


def check_names(names: dict[int, str], where: str) -> None:
    """Raise a UserError with one sentence for a malformed table: an empty name or
    part, an overlap entry of fewer than two distinct parts or naming a part with
    no plain id of its own, or two entries for the same part or set of parts."""
    plain = {n for n in names.values() if SEP not in n}
    seen: dict[frozenset, int] = {}
    for k, name in names.items():
        parts = members(name)
        if any(not p for p in parts):
            raise UserError(f"{where}: label {k} has an empty part name ({name!r}); write a name, "
                            f"or for voxels shared by several parts their names joined by {SEP!r} (A3{SEP}A4)")
        if len(parts) > 1:
            if len(set(parts)) != len(parts):
                raise UserError(f"{where}: overlap label {k} ({name!r}) lists a part twice; list each part once")
            missing = [p for p in parts if p not in plain]
            if missing:
                raise UserError(f"{where}: overlap label {k} ({name!r}) lists {missing[0]!r}, which has no "
                                "label of its own; give every listed part its own id in the table")
        key = frozenset(parts)
        if key in seen:
            raise UserError(f"{where}: labels {seen[key]} and {k} both stand for {name!r}; "
                            "part names (and overlap entries) must be unique")
        seen[key] = k


def part_ids(names: dict[int, str]) -> dict[str, list[int]]:
    """Each part's label ids: its own, then the overlap ids listing it (table order of parts)."""
    out: dict[str, list[int]] = {}
    for k, name in sorted(names.items()):
        if SEP not in name:
            out.setdefault(name, []).insert(0, k)
    for k, name in sorted(names.items()):
        if SEP in name:
            for p in members(name):
                out.setdefault(p, []).append(k)
    return out


def member_mask(labels: np.ndarray, ids: list[int]) -> np.ndarray:
    """labels in `ids`: one table look-up for 8- and 16-bit unsigned labels."""
    if labels.dtype.kind == "u" and labels.itemsize <= 2:
        lut = np.zeros(int(np.iinfo(labels.dtype).max) + 1, bool)
        lut[[k for k in ids if k < len(lut)]] = True
        return lut[labels]
    return np.isin(labels, ids)
