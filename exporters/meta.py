"""The scan2sim block each written SDF/MJCF/URDF carries: unit system, joint
names the format cannot hold, dummy links of DoF chains, and DoF properties the
format has no field for. Readers use it when present; foreign files work without."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from .model import Model, ModelError
from .units import SI, Units, units_named

NAMESPACE = "urn:scan2sim:model:1"
FORMAT_VERSION = 1


@dataclass
class Meta:
    units: Units = SI
    joint_dofs: dict[str, list[str]] = field(default_factory=dict)
    """Joint name -> DoF names, for every joint whose name differs from its last DoF's."""
    dummy_links: list[str] = field(default_factory=list)
    dof_extras: dict[str, dict[str, float]] = field(default_factory=dict)
    """DoF name -> {property: value in the file's units} for properties without a field."""
    model_name: str | None = None
    kept: list[dict] = field(default_factory=list)
    """What readers kept of foreign files (kept.py)."""

    def to_json(self) -> str:
        d = {"format_version": FORMAT_VERSION, "units": self.units.name, "model": self.model_name,
             "joints": self.joint_dofs, "dummy_links": self.dummy_links, "dof_extras": self.dof_extras}
        if self.kept:
            d["kept"] = self.kept
        return json.dumps(d, sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str, source: str) -> "Meta":
        try:
            d = json.loads(text)
            if not isinstance(d, dict):
                raise ValueError("not an object")
            if d.get("format_version", 1) > FORMAT_VERSION:
                raise ModelError(f"{source}: written by a newer scan2sim (format {d['format_version']}); upgrade scan2sim")
            return cls(units=units_named(d.get("units", "si")), joint_dofs=dict(d.get("joints", {})),
                       dummy_links=list(d.get("dummy_links", [])), dof_extras=dict(d.get("dof_extras", {})),
                       model_name=d.get("model"), kept=d.get("kept", []))
        except ModelError:
            raise
        except (ValueError, TypeError, AttributeError) as e:
            raise ModelError(f"{source}: the scan2sim metadata block is damaged ({e}); re-export the model") from None


def joint_groups(model: Model) -> dict[str, list[str]]:
    """Joint names a reader could not infer (it names a joint after its last DoF)."""
    out = {}
    for j in model.joints:
        dofs = [d.name for d in j.dofs]
        if dofs and j.name != dofs[-1]:
            out[j.name] = dofs
    return out


def extras_for(model: Model, properties: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """The non-default values of DoF `properties` a format cannot write."""
    out: dict[str, dict[str, float]] = {}
    for d in model.dofs:
        vals = {p: getattr(d, p) for p in properties if getattr(d, p) not in (None, 0.0)}
        if vals:
            out[d.name] = vals
    return out
