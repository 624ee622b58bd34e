"""Multi-DoF joints as chains of single-DoF joints (SDF, URDF) and back.

A Model joint with n DoFs becomes n single-DoF joints through n-1 small dummy
links that sit at the joint frame; readers fold such chains back. A chain can be
folded when every hinge axis passes through the final joint's origin (slides may
sit anywhere): then the chain moves the child exactly like the DoFs applied in
order in the child's joint frame (product of exponentials, re-expressed there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .model import WORLD, Collision, Dof, Inertial, Joint, Link, ModelError, Visual
from .transforms import Pose, compose, rotate

DUMMY_MASS_FRACTION = 1e-6
"""Dummy link mass as a fraction of the child's: small enough not to change the
dynamics, non-zero so that no engine meets a singular link."""


@dataclass
class FlatLink:
    name: str
    pose: Pose
    inertial: Inertial | None
    visuals: list[Visual] = field(default_factory=list)
    collisions: list[Collision] = field(default_factory=list)
    dummy: bool = False


@dataclass
class FlatJoint:
    """A single-DoF (or fixed, `dof` None) joint; `pose` relative to the child link."""

    name: str
    parent: str
    child: str
    pose: Pose
    dof: Dof | None

    @property
    def kind(self) -> str:
        """The joint's type as SDF and URDF name it."""
        d = self.dof
        if d is None:
            return "fixed"
        if d.type == "slide":
            return "prismatic"
        return "revolute" if d.limited else "continuous"


DOF_TYPES = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slide", "fixed": None}
"""SDF and URDF joint types: the Dof type each reads into (None: fixed)."""


def _dummy_inertial(child: Link) -> Inertial:
    if child.inertial is None or child.inertial.mass <= 0:
        return Inertial(1e-12, (0.0, 0.0, 0.0), (1e-18, 1e-18, 1e-18, 0.0, 0.0, 0.0))
    m = child.inertial.mass * DUMMY_MASS_FRACTION
    i = max(float(np.linalg.eigvalsh(child.inertial.tensor).min()), 1e-30) * DUMMY_MASS_FRACTION
    return Inertial(m, (0.0, 0.0, 0.0), (i, i, i, 0.0, 0.0, 0.0))


def _with_axis(d: Dof, axis) -> Dof:
    """A copy of `d` about `axis` (what dataclasses.replace gives, without its
    per-field work: a big model folds a hundred thousand of these)."""
    out = object.__new__(Dof)
    out.__dict__.update(d.__dict__)
    out.axis = axis
    return out


def expand(links: list[Link], joints: list[Joint]) -> tuple[list[FlatLink], list[FlatJoint]]:
    """Flatten multi-DoF joints into chains; names of dummies avoid every link name."""
    by_name = {lk.name: lk for lk in links}
    taken = set(by_name) | {WORLD}
    flat_links = [FlatLink(lk.name, lk.pose, lk.inertial, list(lk.visuals), list(lk.collisions)) for lk in links]
    flat_joints: list[FlatJoint] = []
    for j in joints:
        if len(j.dofs) <= 1:
            name = j.dofs[0].name if j.dofs else j.name
            flat_joints.append(FlatJoint(name, j.parent, j.child, j.pose, j.dofs[0] if j.dofs else None))
            continue
        child = by_name[j.child]
        frame = child.pose @ j.pose
        parent = j.parent
        for dof in j.dofs[:-1]:
            dname = f"{j.child}__{dof.name}"
            while dname in taken:
                dname += "_"
            taken.add(dname)
            flat_links.append(FlatLink(dname, frame, _dummy_inertial(child), dummy=True))
            flat_joints.append(FlatJoint(dof.name, parent, dname, Pose(), dof))
            parent = dname
        flat_joints.append(FlatJoint(j.dofs[-1].name, parent, j.child, j.pose, j.dofs[-1]))
    return flat_links, flat_joints


def looks_like_dummy(link: FlatLink, incoming: list[FlatJoint], outgoing: list[FlatJoint]) -> bool:
    """For files that scan2sim did not write: a massless, shapeless link between
    exactly two single-DoF joints (NeuroMechFly's chains are built like this)."""
    massless = link.inertial is None or link.inertial.mass <= 0
    return (massless and not link.visuals and not link.collisions
            and len(incoming) == 1 and len(outgoing) == 1
            and incoming[0].dof is not None and outgoing[0].dof is not None)


def fold(flat_links: list[FlatLink], flat_joints: list[FlatJoint], groups: dict[str, list[str]] | None = None,
         tolerance: float = 1e-9, source: str | None = None,
         scale: float | None = None) -> tuple[list[Link], list[Joint]]:
    """Fold chains through dummy links (`FlatLink.dummy`) back into multi-DoF joints.

    A chain parent -> dummies -> child whose hinges meet at the child's joint origin
    becomes one joint of the child (what scan2sim writes). A chain whose dummies sit
    at the parent's own joint centre instead (NeuroMechFly's hind coxae: Thorax -pitch->
    Coxa -yaw-> d -roll-> d -pitch-> Femur) folds upstream: its DoFs join the parent's
    joint, which they share a centre with, and the last joint attaches the child to the
    parent. Every world-frame screw axis stays in the same order, so the motion of
    every link downstream is unchanged; the parent link now turns with all DoFs of its
    anatomical joint. `groups` maps joint names to DoF names where a joint is not
    named after its last DoF. `scale` (default: the model's, see length_scale) sets the
    tolerance of "passes through"."""
    links = {lk.name: lk for lk in flat_links}
    by_child = {j.child: j for j in flat_joints}
    dof_to_group = {tuple(v): k for k, v in (groups or {}).items()}
    if scale is None:
        scale = length_scale(flat_links)

    def frame(j) -> Pose:
        return _frame(j, links)

    def through(chain: list[FlatJoint], centre: Pose) -> tuple[bool, list[Dof], str]:
        return _through(chain, centre, links, tolerance * scale, source)

    def name_for(dofs: list[Dof], default: str) -> str:
        if not dof_to_group:  # foreign files: every joint keeps its name
            return default
        return dof_to_group.get(tuple(d.name for d in dofs), default)

    out: dict[str, Joint] = {}
    upstream: list[list[FlatJoint]] = []
    for j in flat_joints:
        if j.child in links and links[j.child].dummy:
            continue
        chain = [j]  # bottom first while collecting, then turned round
        while chain[-1].parent in links and links[chain[-1].parent].dummy:
            up = by_child.get(chain[-1].parent)
            if up is None:
                raise ModelError([("", f"dummy link {chain[-1].parent!r} has no parent joint")], source)
            if len(chain) > len(by_child):
                raise ModelError([("", f"the dummy links above {j.child!r} form a cycle")], source)
            chain.append(up)
        chain.reverse()
        if len(chain) == 1:
            dofs = [j.dof] if j.dof is not None else []
            out[j.child] = Joint(name_for(dofs, j.name), j.parent, j.child, dofs, j.pose)
            continue
        ok, dofs, _ = through(chain, frame(chain[-1]))
        if ok and not _at_parents_centre(chain, links, by_child, frame):
            out[j.child] = Joint(name_for(dofs, chain[-1].name), chain[0].parent, j.child, dofs, chain[-1].pose)
        else:
            upstream.append(chain)
    for chain in upstream:
        bottom, top = chain[-1], chain[0]
        host = out.get(top.parent)
        ok, dofs, why = (False, [], f"{top.parent!r} has no joint to join")
        if host is not None:
            ok, dofs, why = through(chain[:-1], links[host.child].pose @ host.pose)
        if not ok or host.is_fixed:
            raise ModelError([("", f"the chain of joints {', '.join(c.name for c in chain)} passes through dummy "
                                   f"links but meets neither the child's nor the parent's joint centre ({why}); "
                                   "it cannot be folded into one joint")], source)
        host.dofs = host.dofs + dofs
        host.name = name_for(host.dofs, host.name)
        out[bottom.child] = Joint(name_for([bottom.dof], bottom.name), top.parent, bottom.child, [bottom.dof],
                                  bottom.pose)
    order = [j.child for j in flat_joints if j.child in out]
    out_links = [Link(lk.name, lk.pose, lk.inertial, lk.visuals, lk.collisions)
                 for lk in flat_links if not lk.dummy]
    return out_links, [out[c] for c in order]


def _frame(j: FlatJoint, links: dict[str, FlatLink]) -> Pose:
    """A joint's frame in the model frame."""
    return links[j.child].pose @ j.pose


def _through(chain: list[FlatJoint], centre: Pose, links: dict[str, FlatLink], tolerance: float,
             source: str | None, want_dofs: bool = True) -> tuple[bool, list[Dof], str]:
    """Whether every hinge of `chain` passes within `tolerance` of `centre`; its DoFs
    in that frame (where wanted), or why not."""
    w, x, y, z = centre.quat
    back = (w, -x, -y, -z)
    cx, cy, cz = centre.xyz
    dofs = []
    for cj in chain:
        d = cj.dof
        if d is None:
            raise ModelError([("", f"fixed joint {cj.name!r} inside a chain of DoFs")], source)
        xyz, q = compose(links[cj.child].pose, cj.pose)  # the joint's frame
        a = d.axis
        u = rotate(q, (float(a[0]), float(a[1]), float(a[2])))
        if d.type == "hinge":
            o0, o1, o2 = xyz[0] - cx, xyz[1] - cy, xyz[2] - cz
            n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            miss = math.sqrt((o1 * u[2] - o2 * u[1]) ** 2 + (o2 * u[0] - o0 * u[2]) ** 2
                             + (o0 * u[1] - o1 * u[0]) ** 2) / n if n > 0 else math.nan
            if miss > tolerance:
                return False, [], f"joint {cj.name!r} misses it by {miss:.3g}"
        if want_dofs:
            dofs.append(_with_axis(d, rotate(back, u)))
    return True, dofs, ""


def _folds_alone(chain: list[FlatJoint], host: FlatJoint | None, links: dict[str, FlatLink], scale: float) -> bool:
    """What fold says of `chain` (its dummies marked, nothing else) folded with only the
    parent's joint `host` it may join: whether it becomes one joint."""
    try:
        ok, _, _ = _through(chain, _frame(chain[-1], links), links, 1e-9 * scale, None, want_dofs=False)
        if ok and not _at_parents_centre(chain, links, {chain[0].parent: host} if host else {},
                                         lambda j: _frame(j, links)):
            return True
        if host is None or host.dof is None:  # no joint to join, or a fixed one
            return False
        return _through(chain[:-1], _frame(host, links), links, 1e-9 * scale, None, want_dofs=False)[0]
    except ModelError:  # a fixed joint inside the chain
        return False


def _at_parents_centre(chain, links, by_child, frame) -> bool:
    """Whether the dummies of `chain` sit at the parent's joint centre rather than the
    child's: then they belong to the parent's joint (see fold)."""
    parent_joint = by_child.get(chain[0].parent)
    if parent_joint is None:
        return False
    centre = frame(parent_joint).xyz
    scale = max(math.dist(centre, frame(chain[-1]).xyz), 1e-300)
    if scale < 1e-12 * max(math.hypot(*centre), 1e-300):
        return False
    return all(math.dist(links[c.child].pose.xyz, centre) < 1e-9 * scale for c in chain[:-1])


def length_scale(flat_links: list[FlatLink]) -> float:
    """The largest distance of a link origin from the model origin (never zero)."""
    squares = [x * x + y * y + z * z for x, y, z in [lk.pose.xyz for lk in flat_links]]
    return max(math.sqrt(max(squares, default=0.0)), 1e-300)


def merge_massless_fixed(flat_links: list[FlatLink], flat_joints: list[FlatJoint]) -> dict[str, str]:
    """A massless link held by a fixed joint is a frame, not a body (a URDF's camera or
    base_footprint): it merges into the link across that joint, as URDF-to-MJCF compilers
    do; its parent, or for a massless root its only child. Its shapes move along (link
    poses are in the model frame, so nothing moves in the world) and its other joints
    hang from the link it merged into. Changes the lists in place; {merged: into}."""
    def massless(lk: FlatLink) -> bool:
        return lk.inertial is None or not lk.inertial.mass > 0

    if not any(massless(lk) for lk in flat_links):
        return {}
    links = {lk.name: lk for lk in flat_links}
    by_child = {j.child: j for j in flat_joints}
    children: dict[str, list[FlatJoint]] = {}
    for j in flat_joints:
        children.setdefault(j.parent, []).append(j)

    merged: dict[str, str] = {}
    removed_joints: set[int] = set()
    for lk in flat_links:
        if not massless(lk):
            continue
        up = by_child.get(lk.name)
        if up is not None and up.dof is None and up.parent in links:
            into, gone = links[up.parent], up
        elif up is None and len(children.get(lk.name, [])) == 1 and children[lk.name][0].dof is None:
            gone = children[lk.name][0]
            into = links[gone.child]
        else:
            continue
        to_into = into.pose.inverse() @ lk.pose
        into.visuals += [replace(v, pose=to_into @ v.pose) for v in lk.visuals]
        into.collisions += [replace(c, pose=to_into @ c.pose) for c in lk.collisions]
        removed_joints.add(id(gone))
        by_child.pop(gone.child, None)
        children[gone.parent].remove(gone)
        for j in children.pop(lk.name, []):
            j.parent = into.name
            children.setdefault(into.name, []).append(j)
        if into.name == gone.child:  # a root merged into its child: the child is the root now
            by_child.pop(into.name, None)
        del links[lk.name]
        merged[lk.name] = into.name
    flat_links[:] = [lk for lk in flat_links if lk.name not in merged]
    flat_joints[:] = [j for j in flat_joints if id(j) not in removed_joints]
    return merged


NOMINAL_KEY = "nominal_mass_links"
"""The model meta entry naming the links weld_massless_base gave a nominal mass."""
NOMINAL_MASS_SHARE = 1e-6
"""A welded massless link's nominal mass, as a share of the model's other mass."""


def weld_massless_base(flat_links: list[FlatLink], flat_joints: list[FlatJoint], stated: bool = False) -> list[str]:
    """PyBullet's rule for a massless base: it is fixed to the world. A massless root
    link (what merging left) gets a fixed joint to the world, and it and any massless
    link already welded to the world get a nominal mass (NOMINAL_MASS_SHARE of the
    rest, a tiny round inertia): a welded body's mass moves nothing, and a Model link
    has one. `stated`: only links whose file gives them a mass of 0 (PyBullet gives a
    link with no inertial at all a mass of 1). Changes the lists in place; the names of
    the links given a mass."""
    def massless(lk: FlatLink) -> bool:  # a negative or unreadable mass stays the checks' to refuse
        return (lk.inertial is None and not stated) or (lk.inertial is not None and lk.inertial.mass == 0)

    by_child = {j.child: j for j in flat_joints}
    welded = [lk for lk in flat_links if massless(lk) and (
        lk.name not in by_child or (by_child[lk.name].parent == WORLD and by_child[lk.name].dof is None))]
    if not welded:
        return []
    rest = sum(lk.inertial.mass for lk in flat_links if not massless(lk) and lk.inertial.mass > 0)
    size = max((float(np.linalg.norm(lk.pose.xyz)) for lk in flat_links), default=0.0) or 1.0
    mass = NOMINAL_MASS_SHARE * rest if rest > 0 else NOMINAL_MASS_SHARE
    moment = mass * (1e-3 * size) ** 2
    for lk in welded:
        if lk.name not in by_child:
            flat_joints.append(FlatJoint(f"{lk.name}_to_world", WORLD, lk.name, Pose(), None))
        com = lk.inertial.com if lk.inertial is not None else (0.0, 0.0, 0.0)  # PyBullet's base frame
        lk.inertial = Inertial(mass, com, (moment, moment, moment, 0.0, 0.0, 0.0))
    return [lk.name for lk in welded]


def merged_note(merged: dict[str, str]) -> dict:
    """The model meta entry that says which massless links were merged (and into what)."""
    return {"merged_massless_links": dict(merged)} if merged else {}


def mark_dummies(flat_links: list[FlatLink], flat_joints: list[FlatJoint], names: set[str] | None) -> None:
    """Mark dummy links: the ones a scan2sim writer listed, or else by their look."""
    if names is not None:
        for lk in flat_links:
            lk.dummy = lk.name in names
        return
    # Only massless, shapeless links can be dummies; their joints are gathered alone.
    candidates = {lk.name for lk in flat_links if (lk.inertial is None or lk.inertial.mass <= 0)
                  and not lk.visuals and not lk.collisions}
    if not candidates:
        for lk in flat_links:
            lk.dummy = False
        return
    incoming: dict[str, list[FlatJoint]] = {}
    outgoing: dict[str, list[FlatJoint]] = {}
    if candidates:
        for j in flat_joints:
            if j.child in candidates:
                incoming.setdefault(j.child, []).append(j)
            if j.parent in candidates:
                outgoing.setdefault(j.parent, []).append(j)
    for lk in flat_links:
        lk.dummy = lk.name in candidates and looks_like_dummy(lk, incoming.get(lk.name, []),
                                                              outgoing.get(lk.name, []))
    _unmark_unfoldable(flat_links, flat_joints)


def _unmark_unfoldable(flat_links: list[FlatLink], flat_joints: list[FlatJoint]) -> None:
    """Links that merely look like dummies (foreign files) stay links when their chain
    cannot be one joint, instead of failing the read."""
    links = {lk.name: lk for lk in flat_links}
    by_child = {j.child: j for j in flat_joints}
    scale = length_scale(flat_links)
    chains = []
    for j in flat_joints:
        if (j.child in links and links[j.child].dummy) or not (j.parent in links and links[j.parent].dummy):
            continue
        chain = [j]  # a dummy has one joint in and one out, so each dummy is in one chain
        while chain[-1].parent in links and links[chain[-1].parent].dummy and len(chain) <= len(by_child):
            chain.append(by_child[chain[-1].parent])
        chain.reverse()
        chains.append(chain)
    for chain in chains:
        if not _folds_alone(chain, by_child.get(chain[0].parent), links, scale):
            for c in chain[:-1]:
                links[c.child].dummy = False
