"""The compiled mask kernels against their references: run-length hole filling and
component removal (mesh_pipeline/runs.py) against scipy and cc3d; the mask
surface (mesh_pipeline/mask_surface.py) against scikit-image's Lewiner marching
cubes: the same vertices, watertight and edge-manifold, wound alike; the mesh
components (union_find) against scipy's graph components; decimation in pieces
against one piece; area samples; `scan2sim mesh --surface mask` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from scan2sim.cli import main
from scan2sim.mesh_pipeline import runs
from scan2sim.mesh_pipeline.mask_surface import mask_surface
from scan2sim.mesh_pipeline.repair import closed, signed_volume


def random_masks(count: int, seed: int, pad: bool = False):
    """Noise, and noise turned into thin shells (cavities, touching diagonals)."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        shape = tuple(int(n) for n in rng.integers(2, 24, 3))
        m = rng.random(shape) < rng.uniform(0.15, 0.85)
        if i % 3 == 0:
            m = ndimage.binary_dilation(m) & ~ndimage.binary_erosion(m)
        yield np.pad(m, 1) if pad else m


def test_hole_filling_equals_scipy():
    for m in random_masks(60, 1):
        ours = m.copy()
        runs.fill_enclosed(ours)
        assert np.array_equal(ours, ndimage.binary_fill_holes(m))
        planar = m.copy()
        runs.fill_enclosed(planar, planar=True)
        assert np.array_equal(planar, np.stack([ndimage.binary_fill_holes(s) for s in m]))


def test_hole_filling_up_to_a_size_fills_only_small_cavities():
    m = np.zeros((20, 20, 20), bool)
    m[1:19, 1:19, 1:19] = True
    m[3:9, 3:9, 3:9] = False       # 216 voxels
    m[12:14, 12:14, 12:14] = False  # 8 voxels
    ours = m.copy()
    assert runs.fill_enclosed(ours, max_voxels=100) == 1
    assert not ours[5, 5, 5] and ours[12, 12, 12]
    for max_voxels in (0, 7, 8, 215, 216):
        ours = m.copy()
        runs.fill_enclosed(ours, max_voxels=max_voxels)
        holes, n = ndimage.label(ndimage.binary_fill_holes(m) & ~m)
        sizes = np.bincount(holes.ravel())
        expected = m | ((holes > 0) & (sizes[holes] <= max_voxels))
        assert np.array_equal(ours, expected), max_voxels


def test_component_removal_equals_cc3d():
    cc3d = pytest.importorskip("cc3d")
    rng = np.random.default_rng(2)
    for m in random_masks(40, 3):
        for connectivity in (6, 26):
            labels, n = runs.label_runs(runs.find_runs(m, True), connectivity)
            assert n == cc3d.connected_components(m, connectivity=connectivity, return_N=True)[1]
            t = int(rng.integers(1, 30))
            ours = m.copy()
            runs.remove_small(ours, t, connectivity)
            assert np.array_equal(ours, cc3d.dust(m.copy(), threshold=t, connectivity=connectivity))


def test_keep_largest_equals_scipy():
    for m in random_masks(30, 4):
        lab, n = ndimage.label(m, np.ones((3, 3, 3)))
        if n < 2:
            continue
        sizes = np.bincount(lab.ravel())[1:]
        if sizes.max() == np.sort(sizes)[-2]:
            continue  # a tie: either is right
        ours = m.copy()
        runs.keep_largest(ours, 1)
        assert np.array_equal(ours, lab == 1 + int(np.argmax(sizes)))


def edge_midpoints(m: np.ndarray) -> set:
    """Midpoints of the voxel edges whose two voxels differ (where marching cubes at 0.5 puts vertices)."""
    out = set()
    for axis in range(3):
        a = np.moveaxis(m, axis, 0)
        idx = np.argwhere(a[1:] != a[:-1]).astype(float)
        idx[:, 0] += 0.5
        out |= set(map(tuple, np.moveaxis(idx.reshape(-1, 3), 1, 1)[:, np.argsort([axis] + [d for d in range(3)
                                                                                           if d != axis])]))
    return out


def check_closed_surface(v, f):
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all(), "an edge without exactly two faces"
    assert closed(v, f[:, ::-1]), "not consistently wound (or wound unlike scikit-image)"


def test_mask_surface_is_lewiners_vertices_watertight_and_wound_alike():
    from skimage.measure import marching_cubes
    for i, m in enumerate(random_masks(40, 5, pad=True)):
        if not m.any():
            continue
        v, f = mask_surface(m, slabs=1 + i % 4, workers=2, progress=False)
        assert set(map(tuple, v)) == edge_midpoints(m)
        assert len(v) == len(set(map(tuple, v)))
        ref_v, ref_f, _, _ = marching_cubes(np.where(m, 0.5, -0.5).astype(np.float32), 0.0, method="lewiner")
        assert set(map(tuple, v)) <= set(map(tuple, ref_v.astype(float)))
        check_closed_surface(v, f)
        # The same sense as scikit-image's, and nearly its enclosed volume (they differ in ambiguous cubes).
        assert signed_volume(v, f) == pytest.approx(signed_volume(ref_v, ref_f), rel=0.05)


def test_mask_surface_open_at_the_border_and_closed_on_request():
    from skimage.measure import marching_cubes
    for i, m in enumerate(random_masks(30, 6)):
        if m.all() or not m.any():
            continue
        v, f = mask_surface(m, slabs=1 + i % 3, progress=False)
        ref_v = marching_cubes(np.where(m, 0.5, -0.5).astype(np.float32), 0.0, method="lewiner")[0]
        assert set(map(tuple, v)) <= set(map(tuple, ref_v.astype(float)))
        vc, fc = mask_surface(m, slabs=1 + i % 4, progress=False, closed=True)
        vp, fp = mask_surface(np.pad(m, 1), slabs=2, progress=False)
        assert len(fc) == len(fp) and set(map(tuple, vc + 1)) == set(map(tuple, vp))
        check_closed_surface(vc, fc)


def test_closed_mask_surface_stays_inside_its_arrays():
    """The kernel's own Python (numba does not check bounds) on a closed volume whose
    mask touches every border: a cube at the far border reads edge ids one past the
    near-border ones, which once read past the arrays and crashed a run."""
    from scan2sim.mesh_pipeline import mask_surface as ms
    m = np.zeros((3, 4, 5), bool)
    m[:, 1:, 2:] = True
    m[1, 0, 0] = True
    r = runs.find_runs(m, True)
    table, count = ms.TABLES[True]
    grey, levels = np.zeros((0, 0, 0), np.uint8), ms.grey_levels(0.0)
    v, f = ms._slab.py_func(r.offsets, r.x0, r.x1, r.shape, True, -1, m.shape[0], table, count, ms._EDGES,
                            ms._SPREAD, grey, levels)
    vc, fc = mask_surface(m, slabs=1, progress=False, closed=True)
    assert len(f) == len(fc) and len(v) == len(vc)


def test_mask_surface_does_not_depend_on_slabs():
    m = next(random_masks(1, 7, pad=True))
    one = mask_surface(m, slabs=1, progress=False)
    for slabs in (2, 5, 40):
        v, f = mask_surface(m, slabs=slabs, workers=2, progress=False)
        assert sorted(map(tuple, v)) == sorted(map(tuple, one[0]))
        key = lambda vv, ff: sorted(tuple(sorted(map(tuple, vv[t]))) for t in ff)  # noqa: E731
        assert key(v, f) == key(*one)


def test_mesh_components_equal_scipys_graph_components():
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from scan2sim.mesh_pipeline.clean import components
    rng = np.random.default_rng(8)
    faces = rng.integers(0, 3000, (2000, 3))
    mesh = trimesh.Trimesh(rng.random((3000, 3)), faces, process=False)
    rows = np.repeat(np.arange(len(faces)), 3)
    incidence = coo_matrix((np.ones(len(rows)), (rows, faces.ravel())), shape=(len(faces), 3000)).tocsr()
    _, expected = connected_components(incidence @ incidence.T, directed=False)
    ours = components(mesh)
    # The same partition of the faces.
    pairs = np.unique(np.stack([ours, expected], 1), axis=0)
    assert len(pairs) == len(np.unique(ours)) == len(np.unique(expected))


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    root = tmp_path_factory.mktemp("mask_surface") / "sample"
    assert main(["sample", "--out", str(root)]) == 0
    return root


def test_mesh_with_the_mask_surface(scan, tmp_path, capsys):
    """`--surface mask` end to end: watertight parts near the grey route's volumes, one
    body or labelled parts; refused with --bin and --symmetrize."""
    truth = json.loads((scan / "truth.json").read_text())
    box = ",".join(f"{a}:{b}" for a, b in truth["wing_box_zyx"])
    common = [str(scan / "scan"), "--threshold", str(truth["threshold"]), "--second-threshold", str(truth["wing_threshold"]),
              "--second-box", box]
    volumes = {}
    for surface in ("grey", "mask"):
        out = tmp_path / surface
        assert main(["mesh", *common, "--surface", surface, "--decimate", "1", "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["surface"] == surface
        (part,) = summary["parts"]
        assert part["watertight"]
        volumes[surface] = part["volume_m3"]
    assert volumes["mask"] == pytest.approx(volumes["grey"], rel=0.03)
    out = tmp_path / "parts"
    assert main(["mesh", *common, "--surface", "mask", "--labels", str(scan / "labels.npz"),
                 "--names", str(scan / "names.json"), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert {p["name"] for p in summary["parts"]} == set(truth["parts"])
    assert all(p["watertight"] for p in summary["parts"])
    capsys.readouterr()
    for flags, what in ((["--bin", "2"], "--surface mask"), (["--symmetrize", "R"], "--symmetrize")):
        assert main(["mesh", *common, "--surface", "mask", *flags, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "x").exists()


def test_decimation_in_pieces_joins_the_cuts_and_matches_one_piece(monkeypatch):
    import trimesh

    from scan2sim.mesh_pipeline import decimate as dec
    from scan2sim.mesh_pipeline.distance import sampled_distance
    from scan2sim.mesh_pipeline.repair import is_closed, repair
    sphere = trimesh.creation.icosphere(6)  # 81 920 faces
    sphere.vertices *= [1.0, 0.6, 2.0]
    monkeypatch.setattr(dec, "PIECES_FROM", 10_000)
    # Joined at the held cuts, before the last pass: closed, each cut vertex once.
    v, f = dec._in_pieces(np.asarray(sphere.vertices), np.asarray(sphere.faces), 2000, 3)
    joined = trimesh.Trimesh(v, f, process=False)
    assert is_closed(joined) and len(np.unique(v, axis=0)) == len(v)
    pieces = dec.decimate(sphere, faces=2000, workers=3)
    one = dec.decimate(sphere, faces=2000)
    assert abs(len(pieces.faces) - 2000) <= 4
    radius = 0.6
    for mesh in (pieces, one):
        assert is_closed(repair(mesh, "ellipsoid"))
    err_pieces, err_one = sampled_distance(sphere, pieces, 20_000), sampled_distance(sphere, one, 20_000)
    assert err_pieces.hausdorff < 0.02 * radius and err_pieces.mean < 2 * err_one.mean + 1e-4


def test_area_samples_lie_on_the_surface_uniformly():
    import trimesh

    from scan2sim.mesh_pipeline.distance import area_samples
    box = trimesh.creation.box((1.0, 2.0, 4.0))
    pts = area_samples(box, 40_000, seed=3)
    on_face = np.isclose(np.abs(pts), [0.5, 1.0, 2.0]).any(axis=1)
    assert on_face.all()
    # The two 2 x 4 faces hold 16 of the 28 units of area.
    share = np.isclose(np.abs(pts[:, 0]), 0.5).mean()
    assert share == pytest.approx(16 / 28, abs=0.01)


def test_max_error_bounds_every_parts_hausdorff(scan, tmp_path):
    """`--max-error`: each part keeps the faces its bound needs; without it the same
    decimation moves some part further."""
    truth = json.loads((scan / "truth.json").read_text())
    box = ",".join(f"{a}:{b}" for a, b in truth["wing_box_zyx"])
    common = [str(scan / "scan"), "--threshold", str(truth["threshold"]), "--second-threshold",
              str(truth["wing_threshold"]), "--second-box", box, "--labels", str(scan / "labels.npz"),
              "--names", str(scan / "names.json"), "--decimate", "0.03"]
    runs_ = {}
    for name, extra in (("free", []), ("bound", ["--max-error", "0.5"])):
        assert main(["mesh", *common, *extra, "--out", str(tmp_path / name)]) == 0
        runs_[name] = {p["name"]: p for p in json.loads((tmp_path / name / "summary.json").read_text())["parts"]}
    voxel = truth["voxel_size_m"]
    assert json.loads((tmp_path / "bound" / "summary.json").read_text())["max_error_voxels"] == 0.5
    assert any(p["hausdorff_m"] > 0.5 * voxel for p in runs_["free"].values())
    for name, p in runs_["bound"].items():
        assert p["watertight"] and p["hausdorff_m"] <= 0.5 * voxel * (1 + 1e-9), name
        assert p["faces"] >= runs_["free"][name]["faces"] - 4, name


def test_tissue_classes_make_their_own_parts(tmp_path, capsys):
    """`--classes`: a bone block inside a soft-tissue block, each its own closed part,
    meeting at shared faces; bad class lists give one sentence."""
    import trimesh
    vol = np.zeros((40, 40, 40), np.int16) - 1000
    vol[5:35, 5:35, 5:35] = 40      # soft tissue
    vol[12:28, 12:28, 12:28] = 700  # bone inside it
    np.save(tmp_path / "ct.npy", vol)
    out = tmp_path / "parts"
    assert main(["mesh", str(tmp_path / "ct.npy"), "--voxel-size", "0.5mm", "--classes", "soft:-100,bone:226",
                 "--decimate", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["classes"] == {"bone": 226.0, "soft": -100.0}
    parts = {p["name"]: p for p in summary["parts"]}
    assert set(parts) == {"bone", "soft"} and all(p["watertight"] for p in parts.values())
    voxel = 0.5e-3 ** 3
    # Each face lies where the grey value crosses its threshold between the two levels:
    # the bone's at 226 between 700 and 40, the body's at -100 between 40 and -1000.
    bone_edge = 15 + 2 * (700 - 226) / (700 - 40)
    body_edge = 29 + 2 * (40 + 100) / (40 + 1000)
    assert parts["bone"]["volume_m3"] == pytest.approx(bone_edge ** 3 * voxel, rel=0.02)
    assert parts["soft"]["volume_m3"] == pytest.approx((body_edge ** 3 - bone_edge ** 3) * voxel, rel=0.02)
    bone, soft = (trimesh.load(out / parts[n]["file"]) for n in ("bone", "soft"))
    # The soft part is a shell whose inner face is the bone's surface: together, the body.
    assert soft.volume + bone.volume == pytest.approx(body_edge ** 3 * voxel, rel=0.02)
    inner = soft.vertices[np.linalg.norm(soft.vertices - soft.vertices.mean(0), axis=1) < 0.5e-3 * 12]
    assert len(inner) and np.isin(np.round(inner, 12).view(np.dtype((np.void, 24))),
                                  np.round(bone.vertices, 12).view(np.dtype((np.void, 24)))).all()
    capsys.readouterr()
    for classes, words in (("bone", "NAME:VALUE"), ("bone:1,bone:2", "twice"), ("a:1,b:1", "same threshold"),
                           ("bone:x", "not a finite number")):
        assert main(["mesh", str(tmp_path / "ct.npy"), "--voxel-size", "0.5mm", "--classes", classes,
                     "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err
    assert main(["mesh", str(tmp_path / "ct.npy"), "--voxel-size", "0.5mm", "--classes", "bone:226",
                 "--threshold", "100", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_keep_components_keeps_a_hollow_bodys_cavity():
    import trimesh

    from scan2sim.mesh_pipeline.clean import keep_components
    outer = trimesh.creation.box((4, 4, 4))
    cavity = trimesh.creation.box((2, 2, 2))
    cavity.invert()
    speck = trimesh.creation.box((0.5, 0.5, 0.5))
    speck.apply_translation((5, 0, 0))
    inner_speck = trimesh.creation.box((0.2, 0.2, 0.2))  # a solid fleck inside the cavity: a body of its own
    both = trimesh.util.concatenate([outer, cavity, speck, inner_speck])
    kept = keep_components(both, keep=1)
    assert kept.volume == pytest.approx(64 - 8)
    assert len(kept.faces) == len(outer.faces) + len(cavity.faces)


def test_a_cavity_goes_with_the_body_around_it():
    """A hollow speck inside a hollow body's cavity is a body of its own: with keep=1 its
    cavity goes with it, not with the big body; keep=2 keeps both, four shells."""
    import trimesh

    from scan2sim.mesh_pipeline.clean import keep_components

    def hollow(outer, inner, at=(0, 0, 0)):
        a, b = trimesh.creation.box((outer,) * 3), trimesh.creation.box((inner,) * 3)
        b.invert()
        m = trimesh.util.concatenate([a, b])
        m.apply_translation(at)
        return m
    both = trimesh.util.concatenate([hollow(6, 5), hollow(1, 0.5, (1, 1, 1))])
    one = keep_components(both, keep=1)
    assert one.volume == pytest.approx(6 ** 3 - 5 ** 3) and len(one.faces) == 24
    two = keep_components(both, keep=2)
    assert two.volume == pytest.approx(6 ** 3 - 5 ** 3 + 1 - 0.125) and len(two.faces) == 48


def class_surfaces(g, classes):
    """Each class's mask_surface as the pipeline makes it, and the body's."""
    from scan2sim.mesh_pipeline.mask_surface import grey_levels, mask_surface
    out = {}
    for k, (name, t) in enumerate(classes):
        above = [c[1] for c in classes[:k]]
        inside = (g >= t) & np.all([g < a for a in above], axis=0) if above else g >= t
        if not inside.any():
            continue
        out[name] = mask_surface(inside, progress=False, closed=True, grey=g, levels=grey_levels(t, above=above),
                                 join=k == 0)
        check_closed_surface(*out[name])
    out["body"] = mask_surface(g >= classes[-1][1], progress=False, closed=True, grey=g,
                               levels=grey_levels(classes[-1][1]))
    return out


def test_neighbouring_classes_share_every_face_and_vertex():
    """Tissue classes in mask_surface: two bone voxels touching along an edge inside
    soft tissue (ambiguous faces: the top class joins them, the other splits), and
    enamel touching soft tissue directly (a class skipped between them): the classes'
    volumes add up to the body's, and every vertex a class shares with its neighbour
    is the same point in both."""
    g = np.full((12, 12, 14), -1000.0)
    g[2:10, 2:10, 2:12] = 40.0                       # soft
    edge = g.copy()
    edge[5, 5, 4], edge[6, 6, 4] = 700.0, 700.0      # bone, touching along an edge
    skipped = g.copy()
    skipped[4:8, 4:8, 8:10] = 1500.0                 # enamel, in soft tissue
    for grey, classes in ((edge, [("bone", 226.0), ("soft", -100.0)]),
                          (skipped, [("enamel", 1000.0), ("bone", 226.0), ("soft", -100.0)])):
        out = class_surfaces(grey, classes)
        total = sum(signed_volume(v, f[:, ::-1]) for name, (v, f) in out.items() if name != "body")
        assert total == pytest.approx(signed_volume(out["body"][0], out["body"][1][:, ::-1]), rel=1e-9)
        soft = set(map(tuple, np.round(out["soft"][0], 9)))
        top = classes[0][0]
        assert set(map(tuple, np.round(out[top][0], 9))) <= soft, top


def test_big_endian_grey_values_and_non_bool_masks():
    from scan2sim.mesh_pipeline.mask_surface import grey_levels, mask_surface
    g = np.zeros((10, 10, 10), np.uint16)
    g[2:8, 3:7, 2:9] = 3000
    g[4, 4, 4] = 1500
    m = g >= 1000
    native = mask_surface(m, progress=False, closed=True, grey=g, levels=grey_levels(1000.0))
    swapped = mask_surface(m, progress=False, closed=True, grey=g.astype(">u2"), levels=grey_levels(1000.0))
    assert np.array_equal(native[0], swapped[0]) and np.array_equal(native[1], swapped[1])
    assert len(runs.find_runs(m.astype(np.uint8) * 255, True)) == len(runs.find_runs(m, True)) > 0
    with pytest.raises(ValueError, match="C-contiguous bool"):
        runs.fill_enclosed(m.astype(np.uint8))
