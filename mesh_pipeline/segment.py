"""Segmentation and symmetry at the voxel level, before meshing, so every part is
closed by construction and neighbours share their boundary: cutting planes split
a labelled part in two; symmetrize mirrors one half of the body across the
sagittal plane with left/right names mapped (RF... -> LF...)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scan2sim.errors import UserError
from scan2sim.names import is_left, other_side

from .labels import SEP, members


@dataclass(frozen=True)
class Cut:
    """Split part `part` by the plane through `point` (m, model x, y, z) with
    `normal`: voxels on the normal's side become `above`, the others `below`.
    `radius` (m) limits the cut to a ball around `point` (0 = everywhere)."""

    part: str
    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    above: str
    below: str
    radius: float = 0.0

    @classmethod
    def from_spec(cls, d: dict, i: int) -> "Cut":
        try:
            return cls(str(d["part"]), tuple(float(v) for v in d["point"]), tuple(float(v) for v in d["normal"]),
                       str(d["above"]), str(d["below"]), float(d.get("radius", 0.0)))
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"rig spec: cuts[{i}] needs part, point [x,y,z] (m), normal [x,y,z], above, below "
                            f"({type(e).__name__}: {e})") from None


def apply_cuts(labels: np.ndarray, names: dict[int, str], cuts: list[Cut], spacing) -> tuple[np.ndarray, dict[int, str]]:
    """New labels and names after each cut in order."""
    labels = labels.copy()
    names = dict(names)
    ids = {v: k for k, v in names.items()}
    for cut in cuts:
        if cut.part not in ids:
            raise UserError(f"rig spec: cut of part {cut.part!r}, which does not exist; parts are "
                            f"{', '.join(sorted(ids))}")
        k = ids.pop(cut.part)
        del names[k]
        where = np.nonzero(labels == k)
        pts = np.stack(where[::-1], axis=1) * np.asarray(spacing, float)[::-1]
        n = np.asarray(cut.normal, float)
        side = (pts - np.asarray(cut.point)) @ n >= 0
        inside = np.ones(len(pts), bool) if cut.radius <= 0 else \
            np.linalg.norm(pts - np.asarray(cut.point), axis=1) <= cut.radius
        for name in (cut.above, cut.below):
            if name in ids:
                raise UserError(f"rig spec: cut of {cut.part!r} makes part {name!r}, which already exists")
        a, b = k, max(names, default=0) + 1
        if b == a:
            b += 1
        names[a], names[b] = cut.above, cut.below
        ids[cut.above], ids[cut.below] = a, b
        sel = tuple(w[inside & ~side] for w in where)
        labels[sel] = b
        if not (inside & side).any() or not (inside & ~side).any():
            raise UserError(f"rig spec: the cut of {cut.part!r} leaves one side empty; move its point or flip its normal")
    return labels, names


def _mirrored(name: str, keep: str) -> str:
    """The other side's name of a part on the kept side ('L' or 'R'); other names as they are."""
    other = other_side(name)
    return other if other is not None and is_left(name) == (keep == "L") else name


def sagittal_centre(mask: np.ndarray) -> float:
    """The body's midline y index: the mask's centroid along y."""
    counts = mask.sum(axis=(0, 2), dtype=np.int64)
    return float((np.arange(len(counts)) * counts).sum() / counts.sum())


def symmetrize(field: np.ndarray, labels: np.ndarray | None, names: dict[int, str], centre: float | None = None,
               keep: str = "R") -> tuple[np.ndarray, np.ndarray | None, dict[int, str]]:
    """Mirror the `keep` side ('R' = lower y index, -y is the animal's right) onto the
    other across y = centre (voxel index; default the body's midline). Labels of
    the kept side map to the other side's names (RF -> LF); midline parts stay."""
    if keep not in ("R", "L"):
        raise UserError(f"--symmetrize: keep {keep!r} must be R or L")
    c2 = int(round(2 * (sagittal_centre(field > 0) if centre is None else centre)))
    ny = field.shape[1]
    y = np.arange(ny)
    src = c2 - y
    target_side = (y * 2 > c2) if keep == "R" else (y * 2 < c2)
    valid = target_side & (src >= 0) & (src < ny)
    field = field.copy()
    field[:, target_side] = -1.0
    field[:, valid] = field[:, src[valid]]
    if labels is not None:
        # Entries are matched as sets of parts, so that an overlap id (RFTarsus4+RFTarsus5)
        # maps to the one listing the mirrored parts, whatever their order.
        ids = {frozenset(members(v)): k for k, v in names.items()}
        lookup = np.arange(max(names, default=0) + 1, dtype=labels.dtype)
        for k, name in names.items():
            parts = members(name)
            mapped = frozenset(_mirrored(p, keep) for p in parts)
            if mapped != frozenset(parts):
                if mapped not in ids:
                    raise UserError(f"--symmetrize: part {name!r} has no mirror part {SEP.join(sorted(mapped))!r} "
                                    "in the names table; add it, or symmetrize without labels")
                lookup[k] = ids[mapped]
        labels = labels.copy()
        labels[:, target_side] = 0
        labels[:, valid] = lookup[labels[:, src[valid]]]
    return field, labels, names
