"""Tissue classes by threshold (`scan2sim mesh --classes bone:226,soft:-100`): each
voxel of the body belongs to the class with the highest threshold it reaches, and
each class is meshed as its own part. Neighbouring classes then share their
boundary faces (the label route's mirrored field), so soft tissue around a bone
is a shell whose inner face is the bone's surface."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from scan2sim.errors import UserError
from scan2sim.numbers import check_number

NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class TissueClass:
    name: str
    threshold: float
    """Grey value from which a voxel belongs to this class (up to the next class's threshold)."""


def parse_classes(text: str) -> tuple[TissueClass, ...]:
    """`NAME:VALUE,NAME:VALUE,...`, returned from the highest threshold down."""
    out = []
    for item in (p.strip() for p in text.split(",")):
        name, sep, value = item.partition(":")
        name = name.strip()
        if not sep or not NAME.match(name):
            raise UserError(f"--classes: cannot read {item!r}; write NAME:VALUE pairs separated by commas, "
                            "e.g. bone:226,soft:-100 (names: letters, digits, _ . -)")
        try:
            threshold = check_number(value.strip(), f"--classes {name}")
        except UserError:
            raise UserError(f"--classes: {name!r} has threshold {value.strip()!r}, which is not a finite number; "
                            "write NAME:VALUE, e.g. bone:226") from None
        out.append(TissueClass(name, float(threshold)))
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise UserError(f"--classes names a class twice ({', '.join(sorted({n for n in names if names.count(n) > 1}))}); "
                        "give each class its own name")
    values = [c.threshold for c in out]
    if len(set(values)) != len(values):
        raise UserError("--classes gives two classes the same threshold; each class needs its own grey value")
    return tuple(sorted(out, key=lambda c: -c.threshold))


def class_labels(data: np.ndarray, classes: tuple[TissueClass, ...], mask: np.ndarray) -> np.ndarray:
    """Label volume (uint8, 0 outside `mask`): k + 1 for the voxels of classes[k], the
    class of highest threshold each voxel reaches; body voxels that reach none (hole
    filling put them in the body) take the lowest class."""
    if len(classes) > 254:
        raise UserError(f"--classes gives {len(classes)} classes; at most 254 fit a label volume")
    out = np.zeros(data.shape, np.uint8)
    for z0 in range(0, data.shape[0], 64):
        g = np.asarray(data[z0:z0 + 64])
        lab = np.full(g.shape, len(classes), np.uint8)
        for k in range(len(classes) - 1, -1, -1):
            lab[g >= classes[k].threshold] = k + 1
        lab[~mask[z0:z0 + 64]] = 0
        out[z0:z0 + 64] = lab
    return out
