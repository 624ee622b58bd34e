"""The scan2sim block each written SDF/MJCF/URDF carries: unit system, joint
names the format cannot hold, dummy links of DoF chains, and DoF properties the
format has no field for. Readers use it when present; foreign files work without."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from .model import CONTACT_FIELDS, Model, ModelError, contact_from_dict, contact_to_dict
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
    couplings: dict[str, dict] = field(default_factory=dict)
    """DoF name -> its coupling (model.json's form) where the format cannot write it."""
    contacts: dict[str, dict] = field(default_factory=dict)
    """"LINK#k" (the link's k-th collision) -> contact properties the format has no field for."""

    def to_json(self) -> str:
        d = {"format_version": FORMAT_VERSION, "units": self.units.name, "model": self.model_name,
             "joints": self.joint_dofs, "dummy_links": self.dummy_links, "dof_extras": self.dof_extras}
        if self.kept:
            d["kept"] = self.kept
        if self.contacts:
            d["contacts"] = self.contacts
        if self.couplings:
            d["couplings"] = self.couplings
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
                       model_name=d.get("model"), kept=d.get("kept", []), contacts=dict(d.get("contacts", {})),
                       couplings=dict(d.get("couplings", {})))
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


def contact_extras(model: Model, written) -> dict[str, dict]:
    """The non-default contact properties outside `written` (what the format holds: a
    tuple of fields, or a function of the link and the Contact giving one), by
    collision, in the model's units."""
    out = {}
    for lk in model.links:
        for k, c in enumerate(lk.collisions):
            held = written(lk, c.contact) if callable(written) else written
            d = contact_to_dict(c.contact, tuple(f for f in CONTACT_FIELDS if f not in held))
            if d:
                out[f"{lk.name}#{k}"] = d
    return out


def apply_contact_extras(links, contacts: dict, source: str) -> None:
    """Set what `contact_extras` recorded on the links' collisions."""
    by_name = {lk.name: lk for lk in links}
    for key, d in contacts.items():
        name, _, k = str(key).rpartition("#")
        lk = by_name.get(name)
        if lk is None or not k.isdigit() or int(k) >= len(lk.collisions):
            continue  # the shape was edited away since
        try:
            lk.collisions[int(k)].contact = contact_from_dict(d, lk.collisions[int(k)].contact)
        except ValueError as e:
            raise ModelError(f"{source}: the scan2sim metadata block's contact of {key!r} is damaged ({e}); "
                             "re-export the model") from None


def coupling_extras(model: Model, written=lambda d: False) -> dict[str, dict]:
    """The couplings of DoFs for which `written(dof)` is false, in model.json's form."""
    from .model_json import _coupling
    return {d.name: _coupling(d.coupling) for d in model.dofs if d.coupling is not None and not written(d)}


def apply_coupling_extras(joints, couplings: dict, source: str) -> None:
    from .model_json import _coupling_from
    dofs = {d.name: d for j in joints for d in j.dofs}
    for name, c in couplings.items():
        if name in dofs:
            try:
                dofs[name].coupling = _coupling_from(c)
            except (KeyError, TypeError, ValueError, AttributeError) as e:
                raise ModelError(f"{source}: the scan2sim metadata block's coupling of {name!r} is damaged ({e}); "
                                 "re-export the model") from None
