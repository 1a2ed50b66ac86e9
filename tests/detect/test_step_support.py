"""The tread-in-front test (assistant/detect/step_support.py) on analytic bookcases and stairs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from assistant.detect.edges import detect_edges
from assistant.detect.step_support import (
    TreadSupport,
    _bin_medians,
    _plane_rays,
    _rect_rays,
    _support_kernel,
    edge_frame,
    front_tread_support,
    trim_to_support,
)
from assistant.settings import EdgeThresholds
from assistant.types import LineSegment3D
from tests.detect.stair_scene import (
    CAMERA,
    Rect,
    bookcase,
    camera_pose,
    gravity_cam,
    match_edge,
    render,
    stairs,
    step_chains,
    to_camera,
)

TH = EdgeThresholds()
OFF = replace(TH, tread_support=False)


def _world(seg: LineSegment3D, T: np.ndarray) -> np.ndarray:
    return np.stack([seg.p0, seg.p1]) @ T[:3, :3].T + T[:3, 3]


def _on_shelf_front(segments, T: np.ndarray, y0: float) -> list[LineSegment3D]:  # noqa: ANN001
    """Convex / concave segments along the bookcase's front (boards at y0, books at y0 + 0.05)
    above the floor."""
    out = []
    for s in segments:
        if s.kind == "drop":
            continue
        p = _world(s, T)
        if np.all(np.abs(p[:, 1] - (y0 + 0.025)) < 0.08) and p[:, 2].mean() > 0.1:
            out.append(s)
    return out


@pytest.mark.parametrize("y0", [2.5, 3.0, 3.5])
def test_bookcase_fronts_are_not_step_edges(y0: float) -> None:
    """Book tops (convex) and boards meeting the books above them (concave) have a step's
    local profile, and the matched filter finds them (tread_support off). In front of them
    the rays see no tread, only the open shelf below: the tread test drops every one."""
    T = camera_pose(1.7, 30.0)
    z = render(bookcase(y0=y0), T, noise_rel=0.002, seed=1)
    g = gravity_cam(T)
    old = detect_edges(z, g, CAMERA, OFF, floor_height_m=1.7)
    new = detect_edges(z, g, CAMERA, TH, floor_height_m=1.7)
    old_front = _on_shelf_front(old.segments, T, y0)
    assert len(old_front) >= 4
    assert {s.kind for s in old_front} == {"convex", "concave"}
    assert _on_shelf_front(new.segments, T, y0) == []
    # the foot of the bookcase has the floor in front, but its "riser" is the bookcase front,
    # which goes on above any riser height: dropped too
    def foot(segs) -> bool:  # noqa: ANN001
        return any(s.kind == "concave" and abs(float(s.height_m)) < 0.05 for s in segs)

    assert foot(old.segments) and not foot(new.segments)
    assert not step_chains(new.segments, g)[1]


@pytest.mark.parametrize(("pose", "n"), [((1.6, 30.0), 5), ((1.7, 20.0), 10)])
def test_every_stair_edge_keeps_its_tread(pose: tuple[float, float], n: int) -> None:
    """Each nosing and riser foot of a flight (floor or tread in front) passes: the edges
    found with the test are those found without it."""
    rects, edges = stairs("up", n=n, y0=1.0 if n == 10 else 2.0)
    T = camera_pose(*pose)
    z = render(rects, T, noise_rel=0.002, seed=4)
    g = gravity_cam(T)

    def found(th: EdgeThresholds) -> list[bool]:
        res = detect_edges(z, g, CAMERA, th, floor_height_m=pose[0])
        return [any(s.kind == kind and match_edge(s.p0, s.p1, to_camera(e, T))[0] < 0.05
                    for s in res.segments) for e, kind in edges]

    with_test, without = found(TH), found(OFF)
    assert sum(without) >= (len(edges) - 2 if n == 5 else 14)  # n = 10: the first steps are
    # below the image
    assert with_test == without


def test_tread_planes_of_a_step_and_of_a_shelf() -> None:
    """The excess is ~0 on the tread plane of a real step, clearly positive where the plane
    is empty, and a plane seen from below (hidden) is not evidence either way."""
    rects, edges = stairs("up", n=3)
    T = camera_pose(1.6, 30.0)
    z = render(rects, T)
    g = gravity_cam(T)
    concave = to_camera(edges[2][0], T)  # foot of the second riser: the first tread in front
    sup = front_tread_support(concave[0], concave[1], "concave", z, CAMERA, g, TH)
    assert sup.n_rays.min() >= TH.support_min_rays
    assert np.all(np.abs(sup.median_excess_m) < 0.01)
    assert not sup.contradicted_bins(TH).any()
    # above the riser (0.17 m) the riser's plane is open: the rays go on to the tread behind
    assert sup.riser_n_rays.min() >= TH.support_min_rays
    assert np.all(sup.riser_median_excess_m > 0.1) and not sup.riser_continues(TH).any()
    nosing = to_camera(edges[1][0], T)  # first nosing: the floor one riser (0.17 m) below
    sup = front_tread_support(nosing[0], nosing[1], "convex", z, CAMERA, g, TH)
    k = int(np.argmin(np.abs(sup.heights_m + 0.17)))
    assert np.all(np.abs(sup.median_excess_m[k]) < 0.02)
    assert not sup.contradicted(TH)
    # the same nosing lifted 0.5 m (a shelf edge over open space): every plane in front is
    # empty, the rays reach the riser and the floor far behind
    up = -g * 0.5
    sup = front_tread_support(nosing[0] + up, nosing[1] + up, "convex", z, CAMERA, g, TH)
    assert sup.contradicted(TH)
    assert trim_to_support(LineSegment3D(p0=nosing[0] + up, p1=nosing[1] + up, kind="convex"),
                           sup, TH, CAMERA, g) is None
    # an edge above the camera: its tread planes are seen from below, through the floor's
    # rays nothing is predicted there (no rays), so nothing contradicts it
    high = nosing + (-g) * 2.5
    sup = front_tread_support(high[0], high[1], "convex", z, CAMERA, g, TH)
    assert not sup.contradicted(TH)


def test_the_foot_of_a_wall_is_not_a_riser_foot() -> None:
    """A wall's foot on the floor has the floor in front, like the foot of a riser; but the
    wall goes on above any riser height (its plane is occupied 0.30-0.45 m up): dropped. The
    foot of a real riser keeps (its plane is open above the step)."""
    T = camera_pose(1.6, 30.0)
    wall = [(2, 0.0, (-30.0, 30.0), (-30.0, 30.0)), (1, 3.0, (-2.0, 2.0), (0.0, 2.5))]
    g = gravity_cam(T)
    z = render(wall, T, noise_rel=0.002, seed=6)
    foot = to_camera(np.array([[-1.0, 3.0, 0.0], [1.0, 3.0, 0.0]]), T)
    sup = front_tread_support(foot[0], foot[1], "concave", z, CAMERA, g, TH)
    assert not sup.front_empty(TH).any()  # the floor is in front ...
    assert sup.riser_continues(TH).all()  # ... but the "riser" is a wall
    assert sup.contradicted(TH)
    res = detect_edges(z, g, CAMERA, TH, floor_height_m=1.6)
    old = detect_edges(z, g, CAMERA, OFF, floor_height_m=1.6)
    assert any(s.kind == "concave" for s in old.segments)
    assert not any(s.kind == "concave" for s in res.segments)


def _hedge(T: np.ndarray, y0: float, yaw_slope: float, relief_m: float, seed: int,
           clump: Rect | None = None) -> np.ndarray:
    """Depth of a floor and a hedge-like vertical surface facing the walker near y = y0.

    The surface is a height field over the plane y = y0: in cells of 0.1 x 0.1 m (x, z) it
    lies at ``y0 + yaw_slope * x + U(-relief_m, relief_m)`` (a yawed, leafy face, a clump per
    cell). Each wall pixel's ray is cut with its cell's offset plane. ``clump``: one more
    rectangle (a twig or leaf cluster sticking out of the face).
    """
    rects: list[Rect] = [(2, 0.0, (-30.0, 30.0), (-30.0, 30.0)), (1, y0, (-3.0, 3.0), (0.0, 2.4))]
    z = render(rects + ([clump] if clump else []), T)
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy,
                     np.ones_like(u)], axis=-1) @ T[:3, :3].T
    o = T[:3, 3]
    hit = o + rays * z[..., None]
    wall = np.isfinite(z) & (np.abs(hit[..., 1] - y0) < 1e-6) & (hit[..., 2] > 1e-3)
    rng = np.random.default_rng(seed)
    bumps = rng.uniform(-relief_m, relief_m, size=(60, 24))
    ix = np.clip(((hit[..., 0] + 3.0) / 0.1).astype(int), 0, 59)
    iz = np.clip((hit[..., 2] / 0.1).astype(int), 0, 23)
    off = yaw_slope * hit[..., 0] + bumps[ix, iz]
    t = (y0 + off - o[1]) / rays[..., 1]
    out = np.where(wall, t, z)
    return out.astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_hedge_is_a_wall_that_goes_on(seed: int) -> None:
    """A hedge (kit-negatives): a vertical face with a leafy relief, here yawed 27 deg
    against a 0.3 m convex edge on it (the edge found along a clump). Below the edge the
    riser's plane lies on the hedge over each bin, but its parts scatter about the plane by
    more than the stereo allowance, one in front, one behind, so a rule that wants every part
    on the plane (``support_continue_parts`` 3 of session 4) keeps the edge, and the edges of
    such clumps chained into staircases on kit-negatives. The relief is less than
    ``support_off_plane_m``: the riser goes on, the edge is dropped."""
    T = camera_pose(1.6, 20.0)
    y0 = 3.0
    # a leaf cluster sticking out 0.25 m, 0.2 m below the edge: a "tread" seen in front
    clump = (2, 1.0, (-0.3, 0.3), (y0 - 0.25, y0))
    z = _hedge(T, y0, yaw_slope=0.5, relief_m=0.04, seed=seed, clump=clump)
    g = gravity_cam(T)
    e = to_camera(np.array([[-0.15, y0, 1.2], [0.15, y0, 1.2]]), T)
    sup = front_tread_support(e[0], e[1], "convex", z, CAMERA, g, TH)
    assert not sup.front_empty(TH).any()
    allow = TH.support_excess_m + TH.support_excess_rel * sup.riser_median_depth_m ** 2
    assert sup.riser_median_excess_m.shape == (1, 3)
    assert sup.riser_n_rays.min() >= TH.support_min_rays
    # the parts are off the plane by more than stereo noise: not "on it" part by part ...
    assert np.any(np.abs(sup.riser_median_excess_m) > allow)
    assert (sup.riser_median_excess_m.min() < -allow.max()
            and sup.riser_median_excess_m.max() > allow.max())
    # ... but within a hedge's relief, and the bins as a whole lie on it
    assert np.all(np.abs(sup.riser_median_excess_m) < TH.support_off_plane_m)
    assert sup.riser_continues(TH).all()
    assert sup.contradicted(TH)
    assert trim_to_support(LineSegment3D(p0=e[0], p1=e[1], kind="convex"), sup, TH, CAMERA,
                           g) is None


def test_a_riser_foot_beside_a_side_walls_end_face_is_kept() -> None:
    """The first riser's foot runs on along the foot of a side wall's end face, flush with the
    riser (climb-up seed 2). A 0.3 m segment two thirds along the end face: the bin as a whole
    has a surface on the riser's plane above 0.30 m (the end face), which alone (session 4,
    ``support_continue_parts`` 1) dropped the segment. The third beside the end face is open
    to the steps behind, 0.2-0.5 m beyond the plane: the riser does not go on, it is kept."""
    rects, _ = stairs("up", n=4, width=1.6)
    y0 = 2.0
    # a side wall on the right of the flight, 0.3 m thick, its end face in the first riser's
    # plane
    rects += [(1, y0, (0.8, 1.1), (0.0, 2.0)), (0, 0.8, (y0, y0 + 3.0), (0.0, 2.0)),
              (0, 1.1, (y0, y0 + 3.0), (0.0, 2.0))]
    T = camera_pose(1.6, 30.0)
    z = render(rects, T, noise_rel=0.002, seed=3)
    g = gravity_cam(T)
    e = to_camera(np.array([[0.7, y0, 0.0], [1.0, y0, 0.0]]), T)
    sup = front_tread_support(e[0], e[1], "concave", z, CAMERA, g, TH)
    assert sup.riser_median_excess_m.shape == (1, 3)
    assert not sup.front_empty(TH).any()  # the floor is in front
    # the bin's median lies on the end face (what the median rule alone went by) ...
    assert abs(float(sup.riser_bin_median_excess_m[0])) < 0.03
    # ... the part over the flight is open beyond the plane
    assert sup.riser_median_excess_m[0, 0] > TH.support_off_plane_m
    assert not sup.riser_continues(TH).any()
    assert not sup.contradicted(TH)
    seg = LineSegment3D(p0=e[0], p1=e[1], kind="concave")
    assert trim_to_support(seg, sup, TH, CAMERA, g) is seg
    # the foot of the end face alone (all three parts on the face) is a wall's foot: dropped
    e2 = to_camera(np.array([[0.8, y0, 0.0], [1.1, y0, 0.0]]), T)
    sup2 = front_tread_support(e2[0], e2[1], "concave", z, CAMERA, g, TH)
    assert sup2.riser_continues(TH).all() and sup2.contradicted(TH)


def test_a_segment_along_a_terrace_front_is_cut_to_the_flight() -> None:
    """The top nosing of a flight that ends on a wider terrace is one convex edge with the
    terrace's front. Beside the flight the front is a wall down to the floor with nothing in
    front: the segment keeps the stretch in front of which the top tread lies."""
    rects, edges = stairs("up", n=3, width=1.2)
    top = 3 * 0.17
    y_top = 2.0 + 2 * 0.29
    # the terrace: its front wall beside the flight, its top at the top tread's height
    rects += [(1, y_top, (-3.0, -0.6), (0.0, top)), (1, y_top, (0.6, 3.0), (0.0, top)),
              (2, top, (-3.0, 3.0), (y_top, y_top + 3.0))]
    T = camera_pose(1.6, 30.0)
    z = render(rects, T, noise_rel=0.001, seed=2)
    g = gravity_cam(T)
    # a convex segment along the terrace front, 4 m long (what the detector may return)
    seg_w = np.array([[-2.0, y_top, top], [2.0, y_top, top]])
    # the flight's top nosing is at y_top - ... : the previous nosing in front
    p = to_camera(seg_w, T)
    seg = LineSegment3D(p0=p[0], p1=p[1], kind="convex", height_m=top)
    sup = front_tread_support(seg.p0, seg.p1, "convex", z, CAMERA, g, TH)
    empty = sup.contradicted_bins(TH)
    assert empty.any() and not empty.all()
    cut = trim_to_support(seg, sup, TH, CAMERA, g)
    assert cut is not None
    xw = _world(cut, T)[:, 0]
    # the kept stretch covers the flight (|x| <= 0.6) and not much of the wall beside it
    assert xw.min() < -0.4 and xw.max() > 0.4
    assert xw.min() > -1.2 and xw.max() < 1.2
    assert cut.height_m == pytest.approx(top, abs=1e-6)
    assert cut.uv0 is not None and cut.uv1 is not None


def test_plane_rays_equal_numpy() -> None:
    """The compiled ray-rectangle kernel against the same geometry in array expressions."""
    rng = np.random.default_rng(3)
    T = camera_pose(1.6, 30.0)
    z = render(stairs("up", n=3)[0], T, noise_rel=0.002, seed=5)
    z[rng.random(z.shape) < 0.1] = np.nan
    g = gravity_cam(T)
    e = to_camera(stairs("up", n=3)[1][2][0], T)
    centre, axes, s_half = edge_frame(e[0], e[1], g)
    for height, stride in ((0.0, 1), (-0.12, 2)):
        got = _plane_rays(z, stride, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy, centre, axes,
                          s_half, 2, height, -0.2, -0.08, 0, CAMERA.width, 0, CAMERA.height)
        u, v = np.meshgrid(np.arange(0, CAMERA.width, stride), np.arange(CAMERA.height),
                           indexing="ij")
        r = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy,
                      np.ones(u.shape)], -1)
        rd = r @ axes.T
        c0 = axes @ centre
        t = (height + c0[2]) / rd[..., 2]
        cs = t * rd[..., 0] - c0[0]
        co = t * rd[..., 1] - c0[1]
        zz = z[v, u]
        ok = (t > 0) & (np.abs(cs) <= s_half) & (co >= -0.2) & (co <= -0.08) & np.isfinite(zz)
        np.testing.assert_allclose(got[0], (zz - t)[ok], rtol=0, atol=1e-6)
        np.testing.assert_allclose(got[1], zz[ok], rtol=0, atol=1e-6)
        np.testing.assert_allclose(got[2], cs[ok], rtol=0, atol=1e-9)
        assert len(got[0]) > 50


def test_outline_scan_equals_box_scan() -> None:
    """The row-run scan of one rectangle (:func:`_rect_rays`) casts the same rays as the scan
    of its corners' bounding box (:func:`_plane_rays`), and the one-call kernel gives the same
    bins and medians, for tread and riser planes near and far, strides 1 and 2."""
    rng = np.random.default_rng(4)
    T = camera_pose(1.6, 30.0)
    z = render(stairs("up", n=3)[0], T, noise_rel=0.002, seed=5)
    z[rng.random(z.shape) < 0.1] = np.nan
    g = gravity_cam(T)
    n_checked = 0
    for e_w in [e[0] for e in stairs("up", n=3)[1]]:
        e = to_camera(e_w, T)
        for yaw in (0.0, 0.4):  # the edge turned about gravity: an oblique rectangle
            mid = 0.5 * (e[0] + e[1])
            c, s = np.cos(yaw), np.sin(yaw)
            up = -g / np.linalg.norm(g)
            k = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
            rot = np.eye(3) + s * k + (1 - c) * k @ k
            p0, p1 = mid + rot @ (e[0] - mid), mid + rot @ (e[1] - mid)
            centre, axes, s_half = edge_frame(p0, p1, g)
            edges = np.linspace(-s_half, s_half, 4)
            fine = np.linspace(-s_half, s_half, 10)
            heights = -np.arange(0.06, 0.3001, 0.02)
            for stride in (1, 2):
                rects = [(2, h, -0.2, -0.08) for h in heights] + [(1, 0.0, -0.45, -0.3)]
                ref = []
                for axis, value, lo, hi in rects:
                    got = _rect_rays(z, stride, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy,
                                     centre, axes, s_half, axis, value, lo, hi)
                    box = _plane_rays(z, stride, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy,
                                      centre, axes, s_half, axis, value, lo, hi, 0,
                                      CAMERA.width, 0, CAMERA.height)
                    for a, b in zip(got, box, strict=True):
                        np.testing.assert_array_equal(np.sort(a), np.sort(b))
                    n_checked += len(got[0])
                    ref.append(box)
                out = _support_kernel(z, stride, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy,
                                      centre, axes, s_half, heights, -0.2, -0.08, edges,
                                      -0.45, -0.3, fine)
                for i in range(len(heights)):
                    want = _bin_medians(ref[i][2], ref[i][0], ref[i][1], edges)
                    for a, b in zip(out[:3], want, strict=True):
                        np.testing.assert_array_equal(a[i], b)
                for part, bins in ((out[3:6], fine), (out[6:9], edges)):
                    want = _bin_medians(ref[-1][2], ref[-1][0], ref[-1][1], bins)
                    for a, b in zip(part, want, strict=True):
                        np.testing.assert_array_equal(a, b)
    assert n_checked > 1000


@pytest.mark.parametrize("seed", range(6))
def test_kept_span_equals_the_bin_rules(seed: int) -> None:
    """The compiled kept span is the longest run of :meth:`contradicted_bins`' other bins."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        nb, p, k = int(rng.integers(1, 9)), int(rng.integers(1, 14)), int(rng.integers(1, 4))

        def arr(*shape: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            n = rng.integers(0, 60, shape).astype(np.int64)
            e = rng.normal(0.0, 0.2, shape)
            z = rng.uniform(0.5, 5.0, shape)
            e[n == 0] = np.nan
            z[n == 0] = np.nan
            return n, e, z

        sup = TreadSupport(np.linspace(-1.0, 1.0, nb + 1), np.zeros(p), *arr(p, nb),
                           *arr(nb, k), *(arr(nb) if k > 1 else (None, None, None)))
        bad = sup.contradicted_bins(TH)
        runs = [(i, j) for i in range(nb) for j in range(i, nb) if not bad[i:j + 1].any()]
        want = None
        if runs:
            i, j = max(runs, key=lambda r: (r[1] - r[0], -r[0]))
            want = (sup.bin_edges_m[i], sup.bin_edges_m[j + 1])
        assert sup.kept_span(TH) == want


def test_vertical_segment_and_bad_kind() -> None:
    g = np.array([0.0, 1.0, 0.0])
    sup = front_tread_support(np.array([0.0, 0.0, 3.0]), np.array([0.0, 0.5, 3.0]), "concave",
                              np.full((400, 640), 3.0, np.float32), CAMERA, g, TH)
    assert not sup.contradicted(TH) and sup.kept_span(TH) is None
    with pytest.raises(ValueError, match="convex or concave"):
        front_tread_support(np.array([0.0, 0.0, 3.0]), np.array([1.0, 0.0, 3.0]), "drop",
                            np.full((400, 640), 3.0, np.float32), CAMERA, g, TH)
