"""Legs found from link names: insect legs are L/R x F/M/H (LF LM LH RF RM RH);
the tarsal links of a leg are its links whose name has 'tars' after the prefix."""

from __future__ import annotations

import re

LEGS = ("LF", "LM", "LH", "RF", "RM", "RH")
_TARSUS = re.compile(r"^(?:[A-Za-z]*_)?([LR][FMH])[A-Za-z_]*?tars\w*?(\d*)$", re.IGNORECASE)


def tarsal_links(link_names: list[str]) -> dict[str, list[str]]:
    """Leg -> its tarsal link names, proximal first (numbered segments in order)."""
    out: dict[str, list[tuple[int, str]]] = {}
    for name in link_names:
        m = _TARSUS.match(name)
        if m:
            out.setdefault(m.group(1).upper(), []).append((int(m.group(2) or 0), name))
    return {leg: [n for _, n in sorted(out[leg])] for leg in LEGS if leg in out}


def leg_tips(link_names: list[str]) -> dict[str, str]:
    """Leg -> its most distal tarsal link."""
    return {leg: names[-1] for leg, names in tarsal_links(link_names).items()}
