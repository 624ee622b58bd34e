"""Overlay objects keyframed from a run log: contact force arrows, the centre of
mass (marker, ground projection, trail), the support polygon of the stance feet
coloured by static stability, joint torque colouring and a time caption.

Everything is plain keyframes on plain objects (plus hook modifiers for the
support polygon and one frame-change handler for the caption text), so a saved
.blend replays in any Blender and frames can be rendered in separate processes."""

from __future__ import annotations

import atexit
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .keys import set_keys, set_vector_keys

RGBA = tuple[float, float, float, float]
GRAVITY = 9.81
LIFT = 0.004
"""Height of ground overlays above the ground, in body lengths (the CoM disc sits twice as high)."""


@dataclass
class ArrowStyle:
    show: bool = True
    color: RGBA = (0.95, 0.30, 0.02, 1.0)
    """Total (or normal, when split) force."""
    friction_color: RGBA = (0.05, 0.45, 1.0, 1.0)
    split: bool = False
    """Draw the normal and friction parts as two arrows."""
    scale: float | None = None
    """Arrow length per newton (m/N); None: the log's typical large force (95th percentile of the
    arrows over the threshold) is 0.4 body lengths."""
    threshold: float | None = None
    """Forces below this (N) draw nothing; None: 1 % of the body weight."""
    width: float | None = None
    """Shaft radius (m); None: 1.2 % of the body length."""


@dataclass
class ComStyle:
    show: bool = True
    color: RGBA = (0.85, 0.05, 0.85, 1.0)
    size: float | None = None
    """Marker radius (m); None: 3 % of the body length."""
    projection: bool = True
    trail: bool = True
    trail_seconds: float | None = None
    """Sim seconds of trail behind the marker; None: from the start."""


@dataclass
class SupportStyle:
    show: bool = True
    inside: RGBA = (0.20, 0.78, 0.35, 1.0)
    """Colour while the CoM's ground projection lies inside the polygon (statically stable).
    Opaque by default: a transparent one costs Workbench a second pass per frame."""
    outside: RGBA = (0.95, 0.20, 0.15, 1.0)


@dataclass
class TorqueStyle:
    show: bool = False
    max_torque: float | None = None
    """Torque (N m) that gets the full hot colour; None: the 95th percentile of |torque| in the log."""
    cold: RGBA = (0.80, 0.80, 0.80, 1.0)
    hot: RGBA = (0.95, 0.10, 0.05, 1.0)


@dataclass
class MuscleStyle:
    show: bool = True
    """Draw the rig's muscles, coloured by the log's activations where it has them."""
    rest: RGBA = (0.55, 0.58, 0.72, 1.0)
    active: RGBA = (0.92, 0.10, 0.05, 1.0)
    """Colours at activation 0 and 1."""


@dataclass
class CaptionStyle:
    show: bool = True
    color: RGBA = (0.02, 0.02, 0.02, 1.0)
    size: float = 0.045
    """Text height as a fraction of the picture height."""


@dataclass
class OverlayOptions:
    arrows: ArrowStyle = field(default_factory=ArrowStyle)
    com: ComStyle = field(default_factory=ComStyle)
    support: SupportStyle = field(default_factory=SupportStyle)
    torque: TorqueStyle = field(default_factory=TorqueStyle)
    caption: CaptionStyle = field(default_factory=CaptionStyle)
    muscles: MuscleStyle = field(default_factory=MuscleStyle)
    weight: float | None = None
    """Body weight (N) the automatic scales use; None: from the log's total mass."""

    def none(self) -> "OverlayOptions":
        """The same styles with every overlay off."""
        for part in (self.arrows, self.com, self.support, self.torque, self.caption, self.muscles):
            part.show = False
        return self


# -- materials and meshes --------------------------------------------------------------------------------


def set_color(material, rgba) -> None:
    """Colour for Workbench (diffuse colour) and for Cycles/EEVEE (the Principled BSDF, when there is one)."""
    rgba = tuple(float(c) for c in rgba)
    material.diffuse_color = rgba
    if rgba[3] < 1.0:
        if hasattr(material, "surface_render_method"):
            material.surface_render_method = "BLENDED"
        else:
            material.blend_method = "BLEND"
    bsdf = _bsdf(material)
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = rgba
        bsdf.inputs["Alpha"].default_value = rgba[3]


def _bsdf(material):
    # Blender 5 gives every material a node tree; older ones only when use_nodes is on.
    tree = material.node_tree
    if tree is None:
        return None
    return next((n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


def new_material(name: str, rgba) -> bpy.types.Material:
    m = bpy.data.materials.new(name)
    set_color(m, rgba)
    return m


def key_color(material, frames, colors: np.ndarray) -> None:
    """Keyframe a material's colour per frame (constant between frames)."""
    set_vector_keys(material, "diffuse_color", frames, colors, interpolation="CONSTANT")
    bsdf = _bsdf(material)
    if bsdf is not None:
        path = f'nodes["{bsdf.name}"].inputs["Base Color"].default_value'
        set_vector_keys(material.node_tree, path, frames, colors, interpolation="CONSTANT")


def _mesh_object(name: str, verts, faces, material, collection, smooth: bool = False):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in np.asarray(verts, dtype=float)], [], [tuple(f) for f in faces])
    me.materials.append(material)
    if smooth:
        for p in me.polygons:
            p.use_smooth = True
    me.update()
    ob = bpy.data.objects.new(name, me)
    collection.objects.link(ob)
    return ob


def _cylinder(sections: int = 16):
    """Unit radius, from z = 0 to z = 1, capped."""
    a = 2 * np.pi * np.arange(sections) / sections
    ring = np.column_stack([np.cos(a), np.sin(a)])
    verts = np.vstack([np.column_stack([ring, np.zeros(sections)]), np.column_stack([ring, np.ones(sections)])])
    faces = [(i, (i + 1) % sections, sections + (i + 1) % sections, sections + i) for i in range(sections)]
    faces += [tuple(reversed(range(sections))), tuple(range(sections, 2 * sections))]
    return verts, faces


def _cone(sections: int = 16):
    """Base of unit radius at z = 0, tip at z = 1."""
    a = 2 * np.pi * np.arange(sections) / sections
    verts = np.vstack([np.column_stack([np.cos(a), np.sin(a), np.zeros(sections)]), [[0, 0, 1]]])
    faces = [(i, (i + 1) % sections, sections) for i in range(sections)] + [tuple(reversed(range(sections)))]
    return verts, faces


def _sphere(radius: float, rings: int = 10, segments: int = 20):
    th = np.linspace(0, np.pi, rings + 1)[1:-1]
    ph = 2 * np.pi * np.arange(segments) / segments
    verts = [[0, 0, radius]]
    verts += [[radius * np.sin(t) * np.cos(p), radius * np.sin(t) * np.sin(p), radius * np.cos(t)] for t in th for p in ph]
    verts.append([0, 0, -radius])
    faces = [(0, 1 + (j + 1) % segments, 1 + j) for j in range(segments)]
    for i in range(rings - 2):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        faces += [(a + j, a + (j + 1) % segments, b + (j + 1) % segments, b + j) for j in range(segments)]
    last = len(verts) - 1
    a = 1 + (rings - 2) * segments
    faces += [(a + j, a + (j + 1) % segments, last) for j in range(segments)]
    return np.asarray(verts), faces


def _disc(radius: float, sections: int = 32):
    a = 2 * np.pi * np.arange(sections) / sections
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(sections)]), [tuple(range(sections))]


def z_to(direction: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions w, x, y, z turning +z onto unit directions (n, 3)."""
    d = np.asarray(direction, dtype=float)
    q = np.column_stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))])
    flip = q[:, 0] < 1e-9
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# -- context ---------------------------------------------------------------------------------------------


@dataclass
class _Ctx:
    scene: object
    log: object
    tl: object
    collection: object
    options: OverlayOptions
    length: float
    ground: float
    weight: float

    arrow_scale: float = 1.0
    """Automatic arrow length per newton (set by force_arrows)."""

    @property
    def threshold(self) -> float:
        t = self.options.arrows.threshold
        return 0.01 * self.weight if t is None else float(t)


def body_weight(log, options: OverlayOptions) -> float:
    if options.weight is not None:
        return float(options.weight)
    g = float((log.attrs.get("physics") or {}).get("gravity", GRAVITY) or GRAVITY)
    mass = float(log.attrs.get("total_mass") or 0.0)
    if mass > 0:
        return mass * g
    fn = np.linalg.norm(log.normal, axis=-1).sum(-1)
    return float(np.median(fn)) if len(fn) and np.median(fn) > 0 else 1.0


def build(scene, log, tl, collection, options: OverlayOptions, length: float, ground: float,
          link_groups: dict[str, list[str]] | None = None, link_meshes: dict[str, list] | None = None,
          dof_links: dict[str, str] | None = None) -> dict[str, list]:
    """Create the switched-on overlays in `collection`; returns name -> objects."""
    ctx = _Ctx(scene, log, tl, collection, options, float(length), float(ground), body_weight(log, options))
    out: dict[str, list] = {}
    if options.arrows.show:
        out["arrows"] = force_arrows(ctx, link_groups)
    if options.com.show:
        out["com"] = centre_of_mass(ctx)
    if options.support.show:
        out["support"] = support_polygon(ctx, link_groups)
    if options.torque.show and link_meshes:
        out["torque"] = torque_colours(ctx, link_meshes, dof_links or {})
    if options.caption.show:
        out["caption"] = [caption(ctx)]
    return out


# -- force arrows ----------------------------------------------------------------------------------------


def _key_hidden(ob, frames, hidden: np.ndarray):
    set_keys(ob, "hide_render", frames, hidden.astype(float), interpolation="CONSTANT")
    set_keys(ob, "hide_viewport", frames, hidden.astype(float), interpolation="CONSTANT")


def _arrow(ctx: _Ctx, name: str, rgba, points: np.ndarray, forces: np.ndarray) -> list:
    """One arrow (shaft + head) from `points` along `forces` (per frame); hidden below the threshold."""
    st = ctx.options.arrows
    scale = st.scale if st.scale is not None else ctx.arrow_scale
    width = st.width if st.width is not None else 0.012 * ctx.length
    mag = np.linalg.norm(forces, axis=1)
    hidden = ~(np.isfinite(points).all(1) & np.isfinite(mag) & (mag >= ctx.threshold) & (mag > 0))
    n = len(mag)
    direction = np.where(hidden[:, None], (0.0, 0.0, 1.0), forces / np.where(mag > 0, mag, 1.0)[:, None])
    length = np.where(hidden, 0.0, mag * scale)
    head = np.minimum(6.0 * width, 0.35 * length)
    shaft = length - head
    base = np.where(hidden[:, None], 0.0, points)
    rot = z_to(direction)
    mat = new_material(f"{name} colour", rgba)
    sv, sf = _cylinder()
    hv, hf = _cone()
    shaft_ob = _mesh_object(f"{name} shaft", sv, sf, mat, ctx.collection)
    head_ob = _mesh_object(f"{name} head", hv, hf, mat, ctx.collection)
    fr = ctx.tl.frames
    for ob in (shaft_ob, head_ob):
        ob.rotation_mode = "QUATERNION"
        set_vector_keys(ob, "rotation_quaternion", fr, rot, interpolation="CONSTANT")
        _key_hidden(ob, fr, hidden)
    set_vector_keys(shaft_ob, "location", fr, base, interpolation="CONSTANT")
    set_vector_keys(shaft_ob, "scale", fr, np.column_stack([np.full(n, width), np.full(n, width),
                                                            np.maximum(shaft, 1e-9)]), interpolation="CONSTANT")
    set_vector_keys(head_ob, "location", fr, base + direction * shaft[:, None], interpolation="CONSTANT")
    hw = 2.2 * width * np.clip(head / (6.0 * width), 0.0, 1.0)
    set_vector_keys(head_ob, "scale", fr, np.column_stack([hw, hw, np.maximum(head, 1e-9)]), interpolation="CONSTANT")
    for ob in (shaft_ob, head_ob):
        ob["scan2sim_overlay"] = "force"
    return [shaft_ob, head_ob]


def contact_slots(ctx: _Ctx, groups: dict[str, list[str]] | None) -> dict[str, list[int]]:
    """Arrow slots: one per group (a leg's tarsal links) and one per other link, as log columns."""
    index = {n: i for i, n in enumerate(ctx.log.link_names)}
    slots, used = {}, set()
    for name, links in (groups or {}).items():
        cols = [index[n] for n in links if n in index]
        if cols:
            slots[name] = cols
            used.update(cols)
    for n, k in index.items():
        if k not in used:
            slots[n] = [k]
    return slots


def _slot_contact(force: np.ndarray, normal: np.ndarray, points: np.ndarray, cols: list[int]):
    """Summed force of a slot's links and its point: the mean of their contact points weighted
    by normal force (as the log's per-link points are), per frame."""
    total = force[:, cols].sum(1)
    w = np.linalg.norm(normal[:, cols], axis=-1) * np.isfinite(points[:, cols]).all(-1)
    p = np.nan_to_num(points[:, cols])
    ws = w.sum(1)
    point = np.where(ws[:, None] > 0, (p * w[..., None]).sum(1) / np.where(ws > 0, ws, 1)[:, None], np.nan)
    return point, total


def force_arrows(ctx: _Ctx, groups: dict[str, list[str]] | None = None) -> list:
    """One arrow per contact slot (a leg, or a link outside the legs) that ever pushes over the
    threshold; two per slot when normal and friction are split."""
    log, tl = ctx.log, ctx.tl
    normal, friction, points = tl.at(log.normal), tl.at(log.friction), tl.at(log.point)
    out = []
    parts = [("", normal + friction, ctx.options.arrows.color)] if not ctx.options.arrows.split else [
        (" normal", normal, ctx.options.arrows.color), (" friction", friction, ctx.options.arrows.friction_color)]
    arrows, drawn = [], []
    for slot, cols in contact_slots(ctx, groups).items():
        for suffix, force, rgba in parts:
            point, total = _slot_contact(force, normal, points, cols)
            mag = np.linalg.norm(total, axis=1)
            shown = np.isfinite(point).all(1) & (mag >= ctx.threshold) & (mag > 0)
            if shown.any():
                arrows.append((f"force {slot}{suffix}", rgba, point, total))
                drawn.append(mag[shown])
    big = float(np.percentile(np.concatenate(drawn), 95)) if drawn else ctx.weight
    ctx.arrow_scale = 0.4 * ctx.length / (big or ctx.weight)
    for name, rgba, point, total in arrows:
        out += _arrow(ctx, name, rgba, point, total)
    return out


# -- centre of mass --------------------------------------------------------------------------------------


def centre_of_mass(ctx: _Ctx) -> list:
    st = ctx.options.com
    size = st.size if st.size is not None else 0.03 * ctx.length
    fr, com = ctx.tl.frames, ctx.tl.com
    mat = new_material("CoM colour", st.color)
    v, f = _sphere(size)
    marker = _mesh_object("CoM", v, f, mat, ctx.collection, smooth=True)
    set_vector_keys(marker, "location", fr, com)
    out = [marker]
    if st.projection:
        v, f = _disc(1.3 * size)
        ring = _mesh_object("CoM projection", v, f, new_material("CoM projection colour", st.color), ctx.collection)
        below = com.copy()
        below[:, 2] = ctx.ground + 2 * LIFT * ctx.length
        set_vector_keys(ring, "location", fr, below)
        ring["scan2sim_overlay"] = "com_projection"
        out.append(ring)
    if st.trail and len(fr) > 1:
        cu = bpy.data.curves.new("CoM trail", "CURVE")
        cu.dimensions = "3D"
        cu.bevel_depth = 0.25 * size
        cu.bevel_resolution = 2
        cu.bevel_factor_mapping_start = cu.bevel_factor_mapping_end = "SPLINE"
        sp = cu.splines.new("POLY")
        sp.points.add(len(com) - 1)
        sp.points.foreach_set("co", np.column_stack([com, np.ones(len(com))]).ravel().astype(np.float32))
        cu.materials.append(new_material("CoM trail colour", st.color))
        trail = bpy.data.objects.new("CoM trail", cu)
        ctx.collection.objects.link(trail)
        progress = (np.arange(len(fr)) / (len(fr) - 1)).astype(float)
        set_keys(cu, "bevel_factor_end", fr, progress)
        if st.trail_seconds is not None:
            lag = st.trail_seconds * ctx.tl.fps / ctx.tl.speed / (len(fr) - 1)
            set_keys(cu, "bevel_factor_start", fr, np.clip(progress - lag, 0.0, 1.0))
        trail["scan2sim_overlay"] = "com_trail"
        out.append(trail)
    marker["scan2sim_overlay"] = "com"
    return out


# -- support polygon -------------------------------------------------------------------------------------


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Indices of the 2D convex hull, counter-clockwise (monotone chain)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    if len(order) <= 2:
        return np.asarray(order, dtype=int)

    def cross(o, a, b):
        return (points[a][0] - points[o][0]) * (points[b][1] - points[o][1]) - \
               (points[a][1] - points[o][1]) * (points[b][0] - points[o][0])

    def half(seq):
        out = []
        for i in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], i) <= 0:
                out.pop()
            out.append(i)
        return out

    lower, upper = half(order), half(reversed(order))
    return np.asarray(lower[:-1] + upper[:-1], dtype=int)


def inside_polygon(p, polygon: np.ndarray) -> bool:
    """Whether a 2D point lies in a counter-clockwise convex polygon (with at least 3 corners)."""
    if len(polygon) < 3:
        return False
    edges = zip(polygon, np.roll(polygon, -1, axis=0))
    return all((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0 for a, b in edges)


def stance_feet(ctx: _Ctx, groups: dict[str, list[str]]) -> list[np.ndarray]:
    """Per frame: (k, 3) contact points of the feet (groups) whose summed normal force passes the threshold."""
    log, tl = ctx.log, ctx.tl
    index = {n: i for i, n in enumerate(log.link_names)}
    normal, points = tl.at(log.normal), tl.at(log.point)
    feet = []
    for links in groups.values():
        cols = [index[n] for n in links if n in index]
        if cols:
            point, total = _slot_contact(normal, normal, points, cols)
            on = (np.linalg.norm(total, axis=1) >= ctx.threshold) & np.isfinite(point).all(1)
            feet.append(np.where(on[:, None], point, np.nan))
    if not feet:
        return [np.zeros((0, 3))] * len(tl.frames)
    stacked = np.stack(feet, axis=1)
    return [f[np.isfinite(f).all(1)] for f in stacked]


def support_polygon(ctx: _Ctx, groups: dict[str, list[str]] | None) -> list:
    """The convex hull of the stance feet on the ground, green while the CoM projects inside it."""
    st = ctx.options.support
    if groups is None:
        groups = {n: [n] for n in ctx.log.link_names}
    feet = stance_feet(ctx, groups)
    corners = max(3, max((len(f) for f in feet), default=0))
    fr, n = ctx.tl.frames, len(ctx.tl.frames)
    lift = LIFT * ctx.length
    loc = np.zeros((n, corners, 3))
    hidden = np.zeros(n, dtype=bool)
    stable = np.zeros(n, dtype=bool)
    for i, f in enumerate(feet):
        hull = convex_hull(f[:, :2]) if len(f) else np.zeros(0, dtype=int)
        if len(hull) < 3:
            hidden[i] = True
            continue
        ring = f[hull]
        loc[i, :len(ring)] = ring
        loc[i, len(ring):] = ring[-1]
        loc[i, :, 2] = ctx.ground + lift
        stable[i] = inside_polygon(ctx.tl.com[i, :2], ring[:, :2])
    mat = new_material("support polygon colour", st.inside)
    poly = _mesh_object("support polygon", np.zeros((corners, 3)), [tuple(range(corners))], mat, ctx.collection)
    out = [poly]
    for c in range(corners):
        e = bpy.data.objects.new(f"support corner {c}", None)
        e.empty_display_size = 0.02 * ctx.length
        ctx.collection.objects.link(e)
        e.hide_render = True
        set_vector_keys(e, "location", fr, loc[:, c], interpolation="CONSTANT")
        hook = poly.modifiers.new(f"corner {c}", "HOOK")
        hook.object = e
        hook.vertex_indices_set([c])
        out.append(e)
    _key_hidden(poly, fr, hidden)
    colors = np.where(stable[:, None], np.asarray(st.inside), np.asarray(st.outside))
    key_color(mat, fr, colors)
    poly["scan2sim_overlay"] = "support"
    proj = bpy.data.objects.get("CoM projection")
    if proj is not None and proj.name in ctx.collection.objects and ctx.options.com.show:
        # The CoM's ground mark takes the stability colour too (opaque), where there is a polygon.
        ring_mat = proj.active_material
        ring_colors = np.where(hidden[:, None], np.asarray(ctx.options.com.color), colors)
        ring_colors[:, 3] = 1.0
        key_color(ring_mat, fr, ring_colors)
    poly["scan2sim_stable"] = stable.astype(int).tolist()
    return out


# -- torque colouring ------------------------------------------------------------------------------------


def torque_colours(ctx: _Ctx, link_meshes: dict[str, list], dof_links: dict[str, str]) -> list:
    """Colour each link's meshes from cold to hot by the largest |torque| of its parent joint's DoFs."""
    st = ctx.options.torque
    log, tl = ctx.log, ctx.tl
    tau = np.abs(tl.at(log.torque))
    finite = tau[np.isfinite(tau)]
    top = st.max_torque if st.max_torque is not None else (float(np.percentile(finite, 95)) if finite.size else 1.0)
    top = top or 1.0
    out = []
    for link, obs in link_meshes.items():
        cols = [k for k, d in enumerate(log.dof_names) if dof_links.get(d) == link]
        if not cols:
            continue
        # fmax skips NaN: a DoF MuJoCo welded has no torque.
        level = np.clip(np.nan_to_num(np.fmax.reduce(tau[:, cols], axis=1)) / top, 0.0, 1.0)[:, None]
        colors = (1 - level) * np.asarray(st.cold) + level * np.asarray(st.hot)
        mat = new_material(f"torque {link}", st.cold)
        key_color(mat, tl.frames, colors)
        for ob in obs:
            if not ob.material_slots:
                ob.data.materials.append(None)
            ob.material_slots[0].link = "OBJECT"
            ob.material_slots[0].material = mat
        out.append(mat)
    return out


# -- caption ---------------------------------------------------------------------------------------------


def caption(ctx: _Ctx):
    st = ctx.options.caption
    cu = bpy.data.curves.new("scan2sim caption", "FONT")
    cu.body = ""
    cu.align_x = "LEFT"
    cu.align_y = "TOP"
    cu.materials.append(new_material("caption colour", st.color))
    ob = bpy.data.objects.new("scan2sim caption", cu)
    ctx.collection.objects.link(ob)
    tl = ctx.tl
    ob["scan2sim_caption"] = {"frame_start": tl.frame_start, "t0": float(tl.times[0]), "t1": float(tl.times[-1]),
                              "fps": tl.fps, "speed": tl.speed, "size": st.size}
    register_handlers()
    update_caption(ob, tl.frame_start)
    return ob


def caption_text(frame: float, c) -> str:
    t = min(c["t0"] + (frame - c["frame_start"]) * c["speed"] / c["fps"], c["t1"])
    speed = float(c["speed"])
    rate = "real time" if abs(speed - 1) < 1e-9 else f"{speed:g}x speed"
    return f"t = {t * 1e3:7.1f} ms   ({rate})"


def update_caption(ob, frame) -> None:
    ob.data.body = caption_text(frame, ob["scan2sim_caption"])


def place_caption(scene, camera=None) -> None:
    """Pin the captions to the top-left corner of the camera's picture."""
    camera = camera or scene.camera
    for ob in scene.objects:
        if "scan2sim_caption" not in ob or camera is None:
            continue
        cam = camera.data
        # Just past the near clipping plane: in front of everything, never clipped.
        d = cam.clip_start + 0.02 * (cam.clip_end - cam.clip_start)
        aspect = scene.render.resolution_x * scene.render.pixel_aspect_x / max(
            scene.render.resolution_y * scene.render.pixel_aspect_y, 1e-9)
        if cam.type == "ORTHO":
            width = cam.ortho_scale
        else:
            width = d * cam.sensor_width / cam.lens
        if aspect < 1:
            width *= aspect
        height = width / aspect
        ob.parent = camera
        ob.matrix_parent_inverse.identity()
        ob.location = (-0.47 * width, 0.46 * height, -d)
        ob.rotation_euler = (0.0, 0.0, 0.0)
        ob.data.size = ob["scan2sim_caption"]["size"] * height


@persistent
def _on_frame(scene, *args):
    for ob in scene.objects:
        if "scan2sim_caption" in ob:
            update_caption(ob, scene.frame_current)


def _ours(h) -> bool:
    return getattr(h, "__name__", "") == _on_frame.__name__ and getattr(h, "__module__", "") == __name__


def register_handlers() -> None:
    """Keep captions in step with the frame (the handler is not saved in .blend files: call after loading)."""
    handlers = bpy.app.handlers.frame_change_pre
    if not any(_ours(h) for h in handlers):
        handlers.append(_on_frame)
        if getattr(bpy.app, "module", not bpy.app.binary_path):
            # The bpy module (4.2) crashes at interpreter exit while a Python handler is still registered.
            atexit.register(unregister_handlers)


def unregister_handlers() -> None:
    handlers = bpy.app.handlers.frame_change_pre
    for h in [h for h in handlers if _ours(h)]:
        handlers.remove(h)
