"""Edge extraction (Harms et al. 2015, Sec. III C) on analytic staircases and negatives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.detect.edges import (
    detect_edges,
    fit_line_2d,
    label_regions,
    otsu_threshold,
    rdp_indices,
)
from assistant.settings import EdgeThresholds
from tests.detect.stair_scene import (
    CAMERA,
    camera_pose,
    gravity_cam,
    match_edge,
    render,
    stairs,
    to_camera,
)

TH = EdgeThresholds()


def _best(segments, true_cam: np.ndarray, kind: str) -> tuple[float, float] | None:
    errs = [match_edge(s.p0, s.p1, true_cam) for s in segments if s.kind == kind]
    errs = [e for e in errs if e[0] < 0.1 and e[1] < 10]
    return min(errs) if errs else None


def test_first_steps_seen_from_above_match_the_template() -> None:
    """Standing at the foot of a flight, looking down 60 deg: the first riser projects onto
    fewer rows than eq. 4's window, which then reaches over it onto the tread above, and the
    cost of the first riser's foot and nosing rises several times above that of an edge seen
    face on (the close-range misses on the simulated approach walks). With the vertical side
    foreshortened like the riser (``foreshortened_riser``) both are as good as the others."""
    rects, edges = stairs("up", n=5, y0=0.8)
    T = camera_pose(1.6, 60.0)
    z = render(rects, T, noise_rel=0.002, seed=4)
    g = gravity_cam(T)

    def costs(th: EdgeThresholds) -> list[float]:
        d = detect_edges(z, g, CAMERA, th, floor_height_m=1.6, want_debug=True).debug
        assert d is not None
        out = []
        for e, kind in edges[:4]:
            m = to_camera(e, T).mean(axis=0)
            u = int(CAMERA.fx * m[0] / m[2] + CAMERA.cx)
            v = int(round(CAMERA.fy * m[1] / m[2] + CAMERA.cy))
            c = d["c1" if kind == "concave" else "c2"]
            out.append(float(np.nanmin(c[max(v - 3, 0):v + 4, u])))
        return out

    old = costs(replace(TH, foreshortened_riser=False))
    new = costs(TH)
    face_on = max(old[2:])  # the second step, seen less steeply
    assert min(old[:2]) > 2.5 * face_on
    assert max(new) < 1.5 * face_on
    assert max(new[:2]) < 0.5 * min(old[:2])


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_all_steps_of_an_ascending_flight(noise: float) -> None:
    rects, edges = stairs("up", n=5)
    T = camera_pose(1.6, 30.0)
    z = render(rects, T, noise_rel=noise, seed=3)
    res = detect_edges(z, gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    for k, (e, kind) in enumerate(edges):
        got = _best(res.segments, to_camera(e, T), kind)
        assert got is not None, f"edge {k} ({kind}) not found"
        pos, ang = got
        assert pos < (0.015 if noise == 0 else 0.03)
        assert ang < (1.0 if noise == 0 else 3.0)
    # heights above the floor: step k's concave edge at (k-1) * riser, convex at k * riser
    conv = sorted(s.height_m for s in res.segments if s.kind == "convex" and abs(s.p0[0]) < 1)
    assert conv[:5] == pytest.approx([0.17, 0.34, 0.51, 0.68, 0.85], abs=0.02)
    for s in res.segments:
        assert s.length_m >= TH.min_segment_length_m
        assert s.uv0 is not None and s.frame == "camera"


def test_floor_estimate_and_disparity_input() -> None:
    rects, edges = stairs("up", n=4)
    T = camera_pose(1.7, 25.0)
    z = render(rects, T)
    d = CAMERA.fx * CAMERA.baseline_m / z
    res = detect_edges(z, gravity_cam(T), CAMERA, TH, disparity_px=d, want_debug=True)
    assert res.floor_height_m == pytest.approx(1.7, abs=0.01)
    found = sum(_best(res.segments, to_camera(e, T), k) is not None for e, k in edges)
    assert found == len(edges)
    for key in ("i_delta", "c1", "c2", "mask1", "mask2", "mask_drop"):
        assert res.debug is not None and res.debug[key].shape == z.shape
    assert set(res.timings_ms) >= {"normals", "orientation", "costs", "extract", "total"}


def test_oblique_view_of_the_stairs() -> None:
    rects, edges = stairs("up", n=4)
    T = camera_pose(1.6, 30.0, yaw_deg=25.0, x_m=0.8)
    z = render(rects, T)
    res = detect_edges(z, gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    found = [_best(res.segments, to_camera(e, T), k) for e, k in edges]
    assert sum(f is not None for f in found) >= len(edges) - 1
    assert all(f[1] < 2.0 for f in found if f is not None)


@pytest.mark.parametrize("scene", ["floor", "ramp"])
def test_no_edges_on_flat_floor_or_ramp(scene: str) -> None:
    T = camera_pose(1.6, 30.0)
    if scene == "floor":
        z = render([(2, 0.0, (-50.0, 50.0), (-50.0, 50.0))], T, noise_rel=0.002)
    else:  # a 6 degree ramp starting 2 m ahead, rendered as a depth image of a tilted plane
        h, w = CAMERA.height, CAMERA.width
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        ray = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy,
                        np.ones((h, w))], -1) @ T[:3, :3].T
        o = T[:3, 3]
        t_floor = -o[2] / ray[..., 2]
        slope = np.tan(np.radians(6.0))
        # plane z = slope * (y - 2): o_z + t r_z = slope (o_y + t r_y - 2)
        t_ramp = (slope * (o[1] - 2.0) - o[2]) / (ray[..., 2] - slope * ray[..., 1])
        y_floor = o[1] + t_floor * ray[..., 1]
        t = np.where((y_floor < 2.0) & (t_floor > 0), t_floor, t_ramp)
        z = np.where(t > 0, t, np.nan).astype(np.float32)
    res = detect_edges(z, gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    assert [s.kind for s in res.segments if s.kind != "drop"] == []


def test_invalid_inputs() -> None:
    T = camera_pose(1.6, 30.0)
    z = render(stairs("up")[0], T)
    with pytest.raises(ValueError, match="camera model"):
        detect_edges(z[:100], gravity_cam(T), CAMERA, TH)
    # an all-invalid frame gives no segments and no crash
    res = detect_edges(np.full_like(z, np.nan), gravity_cam(T), CAMERA, TH)
    assert res.segments == ()


def test_otsu_rdp_regions_fit() -> None:
    rng = np.random.default_rng(0)
    vals = np.concatenate([rng.normal(0.1, 0.02, 500), rng.normal(0.6, 0.05, 5000)])
    t = otsu_threshold(vals)
    assert 0.14 < t < 0.5
    assert otsu_threshold(np.array([np.nan])) == 0.0
    pts = np.array([[0, 0], [1, 0.1], [2, -0.1], [3, 0], [4, 2], [5, 4], [6, 6]], float)
    assert rdp_indices(pts, 0.5) == [0, 3, 6]
    assert rdp_indices(pts, 10.0) == [0, 6]
    mask = np.zeros((20, 40), bool)
    mask[2:4, 2:30] = True  # 56 px
    mask[10:12, 5:8] = True  # 6 px: below S_e
    labels, n = label_regions(mask, 20)
    assert n == 1 and (labels > 0).sum() == 56
    c, d, r = fit_line_2d(np.array([[0, 1], [1, 2], [2, 3.0]]))
    assert abs(abs(d[0]) - abs(d[1])) < 1e-9 and r < 1e-9


def test_thresholds_change_the_result() -> None:
    rects, _ = stairs("up", n=5)
    T = camera_pose(1.6, 30.0)
    z = render(rects, T)
    g = gravity_cam(T)
    n_default = len(detect_edges(z, g, CAMERA, TH, floor_height_m=1.6).segments)
    strict = replace(TH, min_segment_length_m=5.0)
    assert len(detect_edges(z, g, CAMERA, strict, floor_height_m=1.6).segments) == 0
    assert n_default >= 10


# ------------------------------------------------------------------------------------------
# Real data (skipped when ../shared/data is absent)
# ------------------------------------------------------------------------------------------


def _ground_gravity(depth: np.ndarray, cam, th, pitch_deg: float | None) -> np.ndarray:  # noqa: ANN001
    from assistant.sensing.gravity import GroundPlaneGravity

    prior = None
    if pitch_deg is not None:
        p = np.radians(pitch_deg)
        prior = np.array([0.0, np.cos(p), np.sin(p)])
    gp = GroundPlaneGravity(cam, th, prior_gravity_cam=prior)
    for _ in range(3):
        est = gp.update(depth)
    assert est.source == "ground_plane"
    return est.gravity_cam


@pytest.mark.realdata
def test_cityu_steps_riser_and_tread() -> None:
    """cityu-pcd: the visible edges are found and their spacing gives riser 0.170 m and tread
    0.297 m (README, plane fit) within 1 cm."""
    from assistant.sensing.importers.pcd import read_pcd
    from assistant.settings import load_settings
    from tests.conftest import real_data

    pcd = sorted(real_data("cityu-pcd").glob("*.pcd"))[0]
    s = load_settings("cityu-pcd", user=None)
    cam = s.rig.camera
    z = read_pcd(pcd).depth_m
    g = _ground_gravity(z, cam, s.thresholds.gravity, None)
    res = detect_edges(z, g, cam, s.thresholds.edges)
    convex = [q for q in res.segments if q.kind == "convex"]
    concave = [q for q in res.segments if q.kind == "concave"]
    assert len(convex) >= 1 and len(concave) >= 2

    def height(q) -> float:  # noqa: ANN001
        return -float(q.midpoint @ g)

    def across(a, b) -> float:  # noqa: ANN001
        d = a.direction - (a.direction @ g) * g
        n = np.cross(g, d / np.linalg.norm(d))
        return abs(float((b.midpoint - a.midpoint) @ n))

    nose = max(convex, key=lambda q: q.support)
    below = [q for q in concave if height(q) < height(nose) - 0.05]  # foot of its riser
    above = [q for q in concave if abs(height(q) - height(nose)) < 0.05]  # back of its tread
    assert below and above
    riser = height(nose) - height(min(below, key=lambda q: across(nose, q)))
    tread = across(nose, min(above, key=lambda q: abs(across(nose, q) - 0.3)))
    assert riser == pytest.approx(0.170, abs=0.01)
    assert tread == pytest.approx(0.297, abs=0.01)


@pytest.mark.realdata
def test_kit_negatives_no_staircase() -> None:
    """kit-negatives (stated calibration): no frame has a staircase-like set of edges (three
    edges a stair model could chain, see tests.detect.stair_scene.step_chains), from the
    floor or not."""
    import cv2

    from assistant.sensing.stereo import depth_from_disparity
    from assistant.settings import load_settings
    from tests.conftest import real_data
    from tests.detect.stair_scene import step_chains

    s = load_settings("kit-negatives", user=None)
    cam = s.rig.camera
    files = sorted(real_data("kit-negatives").glob("*.rect.disp.png"))
    assert files
    floor_chains, chains = [], []
    for f in files:
        png = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        d = png.astype(np.float32) / 256.0
        d[png == 0] = np.nan
        z = depth_from_disparity(d, cam)
        g = _ground_gravity(z, cam, s.thresholds.gravity, s.rig.mount.pitch_deg)
        res = detect_edges(z, g, cam, s.thresholds.edges, disparity_px=d)
        _, chain, floor_chain = step_chains(res.segments, g)
        if floor_chain:
            floor_chains.append(f.name)
        if chain:
            chains.append(f.name)
    assert floor_chains == []
    assert chains == []


def _rdp_python(points: np.ndarray, epsilon: float) -> list[int]:
    """Recursive textbook RDP (reference of the compiled iterative one)."""
    def rec(i0: int, i1: int) -> list[int]:
        if i1 - i0 < 2:
            return [i0, i1]
        a, b = points[i0], points[i1]
        d = b - a
        nrm = float(np.hypot(*d))
        seg = points[i0 + 1:i1] - a
        dist = (np.hypot(seg[:, 0], seg[:, 1]) if nrm < 1e-12
                else np.abs(d[0] * seg[:, 1] - d[1] * seg[:, 0]) / nrm)
        k = int(np.argmax(dist))
        if dist[k] <= epsilon:
            return [i0, i1]
        j = i0 + 1 + k
        return rec(i0, j)[:-1] + rec(j, i1)
    return rec(0, len(points) - 1) if len(points) > 2 else list(range(len(points)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 80), eps=st.floats(0.05, 5.0))
def test_compiled_rdp_equals_recursive_reference(seed: int, n: int, eps: float) -> None:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.standard_normal((n, 2)), axis=0)
    if n > 4:
        pts[3] = pts[2]  # a repeated point (zero-length chord somewhere)
    assert rdp_indices(pts, eps) == _rdp_python(pts, eps)


def test_compiled_helpers_equal_numpy() -> None:
    from assistant.detect.extract import (
        _group_by_label,
        _group_in_box,
        _histogram,
        _mask_and_relabel,
        _median,
        _running_median5,
    )
    rng = np.random.default_rng(5)
    # Otsu's histogram: the bincount of the clipped bin indices of the finite values
    v = rng.random(5000).astype(np.float32) * 1.2 - 0.1
    v[::17] = np.nan
    v[::29] = np.inf
    f = v[np.isfinite(v)]
    ref = np.bincount(np.clip((f * 256).astype(np.int64), 0, 255), minlength=256)
    t = np.float32
    np.testing.assert_array_equal(_histogram(v, t(0.0), t(1.0), t(256), 256), ref)
    # relabelling: outside the mask 0, small regions dropped, the rest renumbered in order
    labels = rng.integers(0, 7, size=(30, 40)).astype(np.int32)
    mask = rng.random(labels.shape) < 0.7
    want = labels.copy()
    want[~mask] = 0
    counts = np.bincount(want.ravel(), minlength=7)
    keep = counts >= 120
    keep[0] = False
    remap = np.zeros(7, np.int32)
    remap[keep] = np.arange(1, keep.sum() + 1)
    got = labels.copy()
    assert _mask_and_relabel(got, mask, 6, 120, 0, 30, 0, 40) == int(keep.sum())
    np.testing.assert_array_equal(got, remap[want])
    # ... visiting only the box that holds the labels
    boxed = np.zeros((50, 70), np.int32)
    boxed[10:40, 20:60] = labels
    bmask = np.zeros(boxed.shape, bool)
    bmask[10:40, 20:60] = mask
    assert _mask_and_relabel(boxed, bmask, 6, 120, 10, 40, 20, 60) == int(keep.sum())
    np.testing.assert_array_equal(boxed[10:40, 20:60], remap[want])
    assert not boxed[:10].any() and not boxed[40:].any()
    # grouping: as nonzero + stable argsort by label
    cost = rng.random(labels.shape).astype(np.float32)
    cost[::3, ::4] = np.nan
    vv, uu, cst, bounds = _group_by_label(labels, 6, cost)
    rv, ru = np.nonzero(labels)
    order = np.argsort(labels[rv, ru], kind="stable")
    np.testing.assert_array_equal(vv, rv[order])
    np.testing.assert_array_equal(uu, ru[order])
    np.testing.assert_array_equal(cst, np.nan_to_num(cost[rv, ru], nan=np.inf)[order])
    np.testing.assert_array_equal(bounds, np.searchsorted(labels[rv, ru][order],
                                                          np.arange(1, 8)))
    # ... in the box that holds every label only: the same groups
    big = np.zeros((50, 70), np.int32)
    big[10:40, 20:60] = labels
    bcost = np.zeros(big.shape, np.float32)
    bcost[10:40, 20:60] = cost
    for a, b in zip(_group_in_box(big, 6, bcost, 10, 40, 20, 60),
                    (vv + 10, uu + 20, cst, bounds), strict=True):
        np.testing.assert_array_equal(a, b)
    # running median of 5 (ends repeated) and the partition median
    x = rng.standard_normal(23)
    ref5 = np.median(np.lib.stride_tricks.sliding_window_view(np.pad(x, 2, mode="edge"), 5),
                     axis=1)
    np.testing.assert_array_equal(_running_median5(x), ref5)
    for m in (1, 2, 7, 10):
        assert _median(x[:m]) == float(np.median(x[:m]))


def test_band_points_equal_numpy_gather() -> None:
    from assistant.detect.extract import _band_points
    rng = np.random.default_rng(9)
    h, w = 30, 40
    pts3d = rng.random((h, w, 3)).astype(np.float32) + 1.0
    pts3d[rng.random((h, w)) < 0.2] = np.nan
    uv = np.stack([rng.uniform(-3, w + 3, 25), rng.uniform(-3, h + 3, 25)], axis=1)
    nrm = np.array([0.6, -0.8])
    ref_z = rng.random(25) + 1.0
    ref_z[3] = np.nan
    for rz in (None, ref_z):
        offs = np.arange(1.0, 6.0 + 1e-9, 1.0)
        q = uv[None] + offs[:, None, None] * nrm[None, None]
        qu = np.rint(q[..., 0]).astype(np.int64).ravel()
        qv = np.rint(q[..., 1]).astype(np.int64).ravel()
        ok = (qu >= 0) & (qu < w) & (qv >= 0) & (qv < h)
        want = np.full((len(qu), 3), np.nan)
        want[ok] = pts3d[qv[ok], qu[ok]]
        good = np.all(np.isfinite(want), axis=1)
        if rz is not None:
            r = np.tile(rz, len(offs))
            with np.errstate(invalid="ignore"):
                good &= np.abs(want[:, 2] - r) <= 0.05 * r
        got = _band_points(pts3d, uv, nrm, 1.0, 6.0, rz, 0.05)
        np.testing.assert_array_equal(got, want[good])
        assert len(got) > 0


def test_far_steps_seen_at_a_grazing_angle() -> None:
    """Eye height 1.7 m, ten steps from 1 m: the upper treads, about 3 m ahead and less than
    0.7 m below the eye, project onto a few rows (the top landing, at eye height, is seen
    edge-on and not tested). With eq. 4's flat half the template reaches
    over such a tread into the next riser and the far edges are lost; the flat half
    foreshortened like a tread (``foreshortened_window``) finds all of them."""
    rects, edges = stairs("up", n=10, y0=1.0)
    T = camera_pose(1.7, 20.0)
    z = render(rects, T)
    g = gravity_cam(T)
    far = [(to_camera(e, T), kind) for e, kind in edges
           if 2.9 < float(to_camera(e, T)[:, 2].mean()) < 3.35]
    assert len(far) == 4
    found = {}
    for flag in (False, True):
        res = detect_edges(z, g, CAMERA, replace(TH, foreshortened_window=flag))
        found[flag] = sum(_best(res.segments, e, kind) is not None for e, kind in far)
    assert found[True] == len(far)
    assert found[False] < len(far)


def _region_pieces_reference(labels, n_regions, cost, eps, min_piece_px):  # noqa: ANN001, ANN202
    """The per-region loop of Sec. III C in array expressions (the code the compiled
    :func:`_pieces_kernel` replaced, session 5)."""
    from assistant.detect.extract import (
        Piece2D,
        _axis_minima,
        _group_by_label,
        _neighbour_costs,
        _on_chain,
    )
    vv, uu, cst, bounds = _group_by_label(labels, n_regions, cost)
    pieces = []
    for r in range(n_regions):
        a, b = bounds[r], bounds[r + 1]
        pu, pv = uu[a:b], vv[a:b]
        if b - a < min_piece_px or max(int(pu.max() - pu.min()),
                                       int(pv.max() - pv.min())) + 1 < min_piece_px:
            continue
        pts = np.stack([pu, pv], axis=1).astype(np.float64)
        c, d, _ = fit_line_2d(pts)
        sel = _axis_minima(pts, cst[a:b], c, d)
        if len(sel) < min_piece_px:
            continue
        chain = pts[sel].copy()
        axis = 1 if abs(d[0]) >= abs(d[1]) else 0
        cm, c0, cp = _neighbour_costs(cost, pv[sel], pu[sel], axis)
        den = cm - 2.0 * c0 + cp
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(den > 1e-9, 0.5 * (cm - cp) / den, 0.0)
        chain[:, axis] += np.clip(off, -0.5, 0.5)
        if len(chain) >= 5:
            chain = chain[_on_chain(chain, c, d, 1.5)]
        if len(chain) < min_piece_px:
            continue
        verts = rdp_indices(chain, eps)
        spans: list[list[int]] = []
        for i0, i1 in zip(verts[:-1], verts[1:], strict=True):
            if spans and fit_line_2d(chain[spans[-1][0]:i1 + 1])[2] <= 0.5 * eps:
                spans[-1][1] = i1
            else:
                spans.append([i0, i1])
        for i0, i1 in spans:
            seg = chain[i0:i1 + 1]
            if len(seg) < min_piece_px:
                continue
            lc, ld, res = fit_line_2d(seg)
            tt = (seg - lc) @ ld
            e0, e1 = lc + ld * tt.min(), lc + ld * tt.max()
            pieces.append(Piece2D(seg, (float(e0[0]), float(e0[1])),
                                  (float(e1[0]), float(e1[1])), res))
    return pieces


def _segment_reference(pc, kind, points3d, g, th, camera, s_px, stride):  # noqa: ANN001, ANN202
    """One piece of ``pieces_to_segments`` in array expressions (the code the compiled
    :func:`_piece_segment_nb` replaced, session 5): (p0, p1, support) or None."""
    from assistant.detect.extract import fit_line_3d, refine_with_planes, sample_points
    ends = sample_points(points3d, np.concatenate([pc.points_uv[:3], pc.points_uv[-3:]]),
                         interpolate=False)
    e0 = ends[:3][np.all(np.isfinite(ends[:3]), axis=1)]
    e1 = ends[3:][np.all(np.isfinite(ends[3:]), axis=1)]
    if len(e0) and len(e1) and np.linalg.norm(e1.mean(0) - e0.mean(0)) < \
            0.6 * th.min_segment_length_m:
        return None
    p_all = sample_points(points3d, pc.points_uv, interpolate=kind != "drop")
    p = p_all[np.all(np.isfinite(p_all), axis=1)]
    if len(p) < th.min_piece_px:
        return None
    fit = fit_line_3d(p)
    if fit is None:
        return None
    p0, p1, keep = fit
    if int(keep.sum()) < max(th.min_piece_px, 0.6 * len(p)):
        return None
    d_in = np.linalg.norm(np.cross(p[keep] - p0, p1 - p0), axis=1) / max(
        float(np.linalg.norm(p1 - p0)), 1e-9)
    zmid = float(np.median(p[keep][:, 2]))
    if np.median(d_in) > th.max_line_residual_m + th.max_line_residual_rel * zmid ** 2:
        return None
    length = float(np.linalg.norm(p1 - p0))
    if length < th.min_segment_length_m or abs(float((p1 - p0) / length @ g)) > np.sin(
            np.radians(th.max_tilt_deg)):
        return None
    vi = int(np.clip(np.rint(np.median(pc.points_uv[:, 1])), 0, s_px.shape[0] - 1))
    ui = int(np.clip(np.rint(np.median(pc.points_uv[:, 0]) / stride), 0, s_px.shape[1] - 1))
    b1 = float(np.clip(s_px[vi, ui] / 4.0, 3.0, 10.0))
    ref = refine_with_planes(p0, p1, kind, pc, points3d, g, camera, (2.0, 2.0 + b1),
                             piece_points3d=p_all)
    if ref is not None:
        p0, p1 = ref
    if 0.5 * (p0[2] + p1[2]) > th.max_depth_m:
        return None
    return p0, p1, int(keep.sum())


def test_compiled_chain_equals_array_code() -> None:
    """Regions to pieces (:func:`_pieces_kernel`) and pieces to 3D segments
    (:func:`_piece_segment_nb`) give what the array code gave, on a noisy rendered flight
    (convex, concave and drop-labelled pieces)."""
    from assistant.detect.extract import pieces_to_segments, region_pieces
    from assistant.detect.matched_filter import matched_filter_costs, window_px
    from assistant.detect.normals import normal_components, points_and_height
    from assistant.detect.orientation import orientation_from_components

    T = camera_pose(1.6, 30.0)
    z = render(stairs("up", n=5)[0], T, noise_rel=0.003, seed=11)
    z[np.random.default_rng(2).random(z.shape) < 0.03] = np.nan
    g = gravity_cam(T)
    nx, ny, nz = normal_components(z, CAMERA, (TH.normal_window_u_px, TH.normal_window_px),
                                   TH.max_rel_jump)
    i_delta = orientation_from_components(nx, ny, nz, g)
    s_px = window_px(CAMERA, TH.h_m, depth_m=z)
    costs = matched_filter_costs(i_delta, s_px, TH.min_valid_fraction)
    pts3d, _ = points_and_height(z, CAMERA, g)
    n_segs = 0
    for cost in (costs.c1, costs.c2):
        labels, n = label_regions(cost < min(otsu_threshold(cost), TH.max_cost),
                                  TH.min_region_px)
        got = region_pieces(labels, n, cost, TH.rdp_epsilon_px, TH.min_piece_px)
        want = _region_pieces_reference(labels, n, cost, TH.rdp_epsilon_px, TH.min_piece_px)
        assert len(got) == len(want) > 0
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a.points_uv, b.points_uv, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.uv0 + a.uv1, b.uv0 + b.uv1, rtol=0, atol=1e-9)
            assert a.residual_px == pytest.approx(b.residual_px, abs=1e-9)
        for kind in ("convex", "concave", "drop"):
            segs = pieces_to_segments(got, kind, pts3d, g, None, TH, CAMERA, s_px)
            ref = [r for r in (_segment_reference(pc, kind, pts3d, g, TH, CAMERA, s_px, 1)
                               for pc in got) if r is not None]
            assert len(segs) == len(ref)
            for s, (p0, p1, support) in zip(segs, ref, strict=True):
                np.testing.assert_allclose(np.r_[s.p0, s.p1], np.r_[p0, p1], rtol=0, atol=1e-9)
                assert s.support == support
            n_segs += len(segs)
    assert n_segs > 5


def test_pieces_of_a_thin_zigzag_region_share_their_vertices() -> None:
    """A one-pixel-thick zigzag region (every pixel on its chain) splits at each corner into
    pieces that share the corner point, so the pieces hold more points than the region has
    pixels. The compiled kernel once sized its output by the pixel count and raised
    ``ValueError: cannot assign slice`` on such a region (a simulated approach-down walk,
    frame 107, crashed the edge detector that way)."""
    from assistant.detect.extract import region_pieces

    n_px, period = 81, 20  # odd: the principal axis's centre falls on a whole column
    u = np.arange(n_px)
    phase = u % period
    v = 30 + np.where(phase < period // 2, phase, period - phase)  # slope 1, 8 corners
    labels = np.zeros((60, 100), dtype=np.int32)
    labels[v, u + 5] = 1
    cost = np.full(labels.shape, np.nan, dtype=np.float32)
    cost[v, u + 5] = 0.1
    pieces = region_pieces(labels, 1, cost, rdp_epsilon_px=2.0, min_piece_px=5)
    assert len(pieces) == 8  # one per straight run between corners
    assert sum(len(p.points_uv) for p in pieces) == n_px + len(pieces) - 1
    for a, b in zip(pieces, pieces[1:], strict=False):  # consecutive runs meet at a corner
        np.testing.assert_array_equal(a.points_uv[-1], b.points_uv[0])
    for p in pieces:
        assert p.residual_px < 0.1
        assert abs(abs(p.uv1[1] - p.uv0[1]) - abs(p.uv1[0] - p.uv0[0])) < 0.5  # slope +-1
