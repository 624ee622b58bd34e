"""The Model's muscles and wrap surfaces on a rig and back: typed properties for what a
user edits (the law, its numbers, the points and the bones they sit on) and JSON, as
model.json writes it, for what the rig only carries (conditions of conditional and
moving points, wraps, the law's own constants). Bones are named by uid, so renaming a
bone moves its muscle points with it."""

from __future__ import annotations

import json

from scan2sim.errors import UserError
from scan2sim.exporters.model import WORLD, Model, Muscle, WrapSurface
from scan2sim.exporters.model_json import muscle_from_dict, muscle_to_dict, wrap_from_dict, wrap_to_dict

NUMBERS = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle",
           "max_contraction_velocity", "activation_time_constant", "deactivation_time_constant")
POINT_KEYS = ("link", "position")


def fill_rig_muscles(rig, model: Model, uids: dict[str, str]) -> None:
    """The Model's muscles and wrap surfaces onto the rig (`uids`: link name -> bone uid)."""
    rig.muscles.clear()
    for mu in model.muscles:
        d = muscle_to_dict(mu)
        m = rig.muscles.add()
        m.name, m.kind, m.tendon = mu.name, mu.kind, mu.tendon
        for attr in NUMBERS:
            setattr(m, attr, getattr(mu, attr))
        m.parameters_json = json.dumps(d["parameters"], sort_keys=True) if d["parameters"] else ""
        m.wraps_json = json.dumps(d["wraps"]) if d["wraps"] else ""
        for pt, pd in zip(mu.points, d["points"]):
            mp = m.points.add()
            mp.link_uid = uids.get(pt.link, pt.link)
            mp.position = pt.position
            extra = {k: v for k, v in pd.items() if k not in POINT_KEYS}
            mp.motion_json = json.dumps(extra, sort_keys=True) if extra else ""
    wraps = []
    for w in model.wrap_surfaces:
        d = wrap_to_dict(w)
        d["link"] = uids.get(w.link, w.link)
        wraps.append(d)
    rig.wrap_surfaces_json = json.dumps(wraps) if wraps else ""


def _json(text: str, what: str, default):
    if not text.strip():
        return default
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise UserError(f"{what} is not valid JSON ({e.msg} at character {e.pos}); fix it in the Muscles panel") \
            from None


def rig_muscles(rig, uid_to_link: dict[str, str]) -> tuple[list[Muscle], list[WrapSurface]]:
    """The rig's muscles and wrap surfaces as the Model holds them (`uid_to_link`: bone
    uid -> link name; a point on a bone the rig lacks keeps a name the checks report)."""
    muscles = []
    for m in rig.muscles:
        points = []
        for k, mp in enumerate(m.points):
            extra = _json(mp.motion_json, f"muscle {m.name!r} point {k + 1}'s conditions", {})
            link = WORLD if mp.link_uid == WORLD else uid_to_link.get(mp.link_uid, f"<missing link {mp.link_uid}>")
            points.append({**extra, "link": link,
                           "position": [float(v) for v in mp.position]})
        d = {"name": m.name, "points": points, "kind": m.kind, "tendon": m.tendon,
             "parameters": _json(m.parameters_json, f"muscle {m.name!r}'s law constants", {}),
             "wraps": _json(m.wraps_json, f"muscle {m.name!r}'s wraps", []),
             **{attr: float(getattr(m, attr)) for attr in NUMBERS}}
        try:
            muscles.append(muscle_from_dict(d))
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"muscle {m.name!r}: its conditions, wraps or constants do not read ({e}); "
                            "fix them in the Muscles panel") from None
    wraps = []
    for d in _json(rig.wrap_surfaces_json, "the rig's wrap surfaces", []):
        try:
            wraps.append(wrap_from_dict({**d, "link": uid_to_link.get(d["link"], d["link"])}))
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"a wrap surface of the rig does not read ({e}); re-import the model") from None
    return muscles, wraps
