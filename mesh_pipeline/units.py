"""Lengths with units on the command line: `3.27683um`, `1.5mm,0.957mm,0.957mm` (z, y, x)."""

from __future__ import annotations

import re

from scan2sim.errors import UserError

_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "micron": 1e-6, "microns": 1e-6, "nm": 1e-9, "cm": 1e-2}
_LENGTH = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-zA-Zµ]+)\s*$")


def parse_length(text: str, where: str = "--voxel-size") -> float:
    """One length in metres; the unit is required (a bare number is ambiguous)."""
    m = _LENGTH.match(text)
    if not m or m.group(2).lower() not in _UNITS:
        raise UserError(f"{where}: cannot read {text!r} as a length; write a number and a unit "
                        f"({', '.join(k for k in _UNITS if k != 'µm')}), e.g. 3.27683um")
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not value > 0:
        raise UserError(f"{where}: {text!r} must be a positive length")
    return value


def parse_voxel_size(text: str) -> tuple[float, float, float]:
    """Voxel size (z, y, x) in metres from one length (isotropic) or three."""
    parts = [p for p in text.split(",") if p.strip()]
    if len(parts) == 1:
        v = parse_length(parts[0])
        return (v, v, v)
    if len(parts) == 3:
        return tuple(parse_length(p) for p in parts)  # type: ignore[return-value]
    raise UserError(f"--voxel-size: {text!r} needs one length or three (z,y,x), e.g. 1.5mm,0.957mm,0.957mm")


def unit_factor(name: str) -> float:
    """Metres per unit for a unit name found in file metadata (ImageJ 'micron', NRRD 'mm')."""
    key = name.strip().lower().replace("\\u00b5", "µ")
    if key in ("\u00b5m", "micrometer", "micrometre"):
        key = "um"
    if key in ("millimeter", "millimetre"):
        key = "mm"
    if key not in _UNITS:
        raise UserError(f"unknown length unit {name!r} in the file's metadata; pass --voxel-size with a unit")
    return _UNITS[key]
