"""Drop edges of descending stairs (assistant/detect/drops.py) on analytic scenes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assistant.detect.drops import drop_mask, segment_drop_height
from assistant.detect.edges import detect_edges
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


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_descending_flight_nosings(noise: float) -> None:
    rects, edges = stairs("down", n=5)
    T = camera_pose(1.6, 30.0)
    z = render(rects, T, noise_rel=noise, seed=5)
    res = detect_edges(z, gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    drops = [s for s in res.segments if s.kind == "drop"]
    found = 0
    for e, _ in edges:
        tc = to_camera(e, T)
        if tc[:, 2].mean() > 3.5:
            continue
        errs = [match_edge(s.p0, s.p1, tc) for s in drops]
        best = min(errs) if errs else (1.0, 90.0)
        assert best[0] < 0.03 and best[1] < 3.0
        found += 1
    assert found >= 3
    # no convex / concave edges on a descending flight seen from above (risers hidden)
    assert not [s for s in res.segments if s.kind != "drop" and abs(s.midpoint[0]) < 0.7]
    first = min(drops, key=lambda s: s.midpoint[2])
    assert first.height_m == pytest.approx(0.0, abs=0.02)


def test_kerb_is_a_drop_and_box_before_wall_is_not() -> None:
    T = camera_pose(1.6, 25.0)
    kerb = [(2, 0.0, (-20.0, 20.0), (-20.0, 3.0)), (1, 3.0, (-20.0, 20.0), (-0.15, 0.0)),
            (2, -0.15, (-20.0, 20.0), (3.0, 40.0))]
    res = detect_edges(render(kerb, T), gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    d = [s for s in res.segments if s.kind == "drop"]
    assert len(d) >= 1
    tc = to_camera(np.array([[-1.0, 3.0, 0.0], [1.0, 3.0, 0.0]]), T)
    assert min(match_edge(s.p0, s.p1, tc)[0] for s in d) < 0.02
    # a 0.5 m high box standing in front of a wall: its top edge has a wall behind, not a floor
    box = [(2, 0.0, (-20.0, 20.0), (-20.0, 40.0)), (2, 0.5, (-0.6, 0.6), (2.5, 3.0)),
           (1, 2.5, (-0.6, 0.6), (0.0, 0.5)), (1, 3.0, (-20.0, 20.0), (0.0, 5.0))]
    res = detect_edges(render(box, T), gravity_cam(T), CAMERA, TH, floor_height_m=1.6)
    assert [s for s in res.segments if s.kind == "drop"] == []


def test_drop_mask_one_pixel_per_column_and_far_side_lower() -> None:
    rects, _ = stairs("down", n=3)
    T = camera_pose(1.6, 30.0)
    z = render(rects, T)
    g = gravity_cam(T)
    from assistant.detect.matched_filter import window_px
    from assistant.detect.normals import backproject, normals_from_depth
    from assistant.detect.orientation import orientation_image
    i = orientation_image(normals_from_depth(z, CAMERA), g)
    hgt = -(backproject(z, CAMERA) @ g.astype(np.float32))
    s = window_px(CAMERA, 0.2, depth_m=z)
    mask, drop = drop_mask(z, hgt, i, s)
    col = mask[:, 320]
    assert 1 <= col.sum() <= 3
    assert np.all(np.diff(np.flatnonzero(col)) > 1)  # never two adjacent rows
    np.testing.assert_allclose(drop[mask & np.isfinite(drop)], 0.17, atol=0.03)
    # with heights negated (every far side higher) the flight gives no drops
    mask_up, _ = drop_mask(z, -hgt, i, s)
    assert (mask_up & (z < 8.0))[:, 250:390].sum() == 0


@pytest.fixture(scope="module")
def surdis_parallax(surdis_detections: list[dict]) -> list[tuple[int, list, list]]:
    """surdis-21, every second frame: (frame number, down_steps boxes, the frame's drops).

    The detections are the session's shared run of the ground-parallax detector
    (``tests.conftest.surdis_detections``: :func:`detect_parallax_drops` on each raw pair).
    Assumed calibration (SurDis publishes none): the surdis-assumed rig, f = 350 px, principal
    point at the image centre, baseline 0.03 m (the DUO MLX's published baseline); the nominal
    mount (1.0 m, pitch 19 deg) only seeds the per-frame ground-plane fit. The vertical
    misalignment of the pair is measured on the sequence itself."""
    return [(r["frame"], r["boxes"], r["drops"]) for r in surdis_detections[::2]]


def _in_box(q: object, b: object) -> bool:
    mu = 0.5 * (q.uv0[0] + q.uv1[0])  # type: ignore[attr-defined]
    mv = 0.5 * (q.uv0[1] + q.uv1[1])  # type: ignore[attr-defined]
    return b.u_min <= mu <= b.u_max and b.v_min <= mv <= b.v_max  # type: ignore[attr-defined]


@pytest.mark.realdata
@pytest.mark.slow
def test_surdis_down_step_in_box(surdis_parallax: list) -> None:
    """surdis-21 (issue 4): a drop edge inside the annotated down_steps box in >= 80 % of the
    frames (every second frame; l_img_52 has no box and is not counted), found by ground-plane
    parallax (assistant/detect/ground_parallax.py) on the raw stereo pair. The kerb's first
    step must measure as a real step (5-20 cm) on the assumed baseline."""
    n = hits = 0
    heights = []
    for _i, boxes, drops in surdis_parallax:
        if not boxes:
            continue
        n += 1
        inside = [q for q in drops if _in_box(q, boxes[0])]
        hits += bool(inside)
        if inside:
            heights.append(inside[0].drop_height_m)
    assert n >= 20
    assert hits / n >= 0.8, f"{hits}/{n} frames with a drop in the down_steps box"
    assert 0.05 <= float(np.median(heights)) <= 0.2


@pytest.mark.realdata
@pytest.mark.slow
def follow_nearest(per_frame: list[tuple[int, list[float]]], gate_m: float = 0.3,
                   max_misses: int = 3) -> list[list[tuple[int, float]]]:
    """Tracks of edge distances over frames (gated nearest-neighbour association): each live
    track, oldest first, takes the frame's unused detection closest to its last distance if
    within ``gate_m``; a track without one for more than ``max_misses`` frames ends; every
    detection left over starts a new track. Returns all tracks, each a list of (frame,
    distance)."""
    tracks: list[list[tuple[int, float]]] = []
    live: list[list] = []  # [track, misses]
    for i, dist in per_frame:
        used: set[int] = set()
        for lt in live:
            last = lt[0][-1][1]
            near = [(abs(x - last), j) for j, x in enumerate(dist)
                    if j not in used and abs(x - last) <= gate_m]
            if near:
                j = min(near)[1]
                used.add(j)
                lt[0].append((i, dist[j]))
                lt[1] = 0
            else:
                lt[1] += 1
        live = [lt for lt in live if lt[1] <= max_misses]
        for j, x in enumerate(dist):
            if j not in used:
                tracks.append([(i, x)])
                live.append([tracks[-1], 0])
    return tracks


@pytest.mark.realdata
@pytest.mark.slow
def test_surdis_down_step_distance_decreases(surdis_parallax: list) -> None:
    """surdis-21 (issue 6): the in-box drop edge is tracked over the sequence
    (:func:`follow_nearest`: frame to frame within 0.3 m) and its distance (along the ground, to
    the edge's line; assumed f = 350 px, b = 0.03 m) decreases as the walker approaches: the
    longest track holds >= 70 % of the frames (every second one) and spans the sequence (starts
    in its first 3 and ends in its last 3), its distance falls by >= 0.4 m, and the rank
    correlation of distance with time is <= -0.8."""
    from scipy.stats import spearmanr

    per_frame = [(i, [q.distance_m for q in drops if not boxes or _in_box(q, boxes[0])])
                 for i, boxes, drops in surdis_parallax]
    track = max(follow_nearest(per_frame), key=len)
    frames = np.array([t[0] for t in track])
    dist = np.array([t[1] for t in track])
    nums = [i for i, _b, _r in surdis_parallax]
    assert len(track) >= 0.7 * len(nums), f"{len(track)}/{len(nums)} frames tracked"
    assert frames[0] <= nums[2] and frames[-1] >= nums[-3]
    assert dist[:3].mean() - dist[-3:].mean() >= 0.4
    rho = spearmanr(frames, dist)[0]
    assert rho <= -0.8, f"rank correlation {rho:.2f}"


def test_follow_nearest_keeps_each_edge_and_ends_after_misses() -> None:
    per_frame = [(0, [2.0, 2.4]), (1, [1.95]), (2, []), (3, [1.9, 1.2]), (4, []), (5, []),
                 (6, []), (7, []), (8, [1.85])]
    tracks = follow_nearest(per_frame)
    assert tracks == [[(0, 2.0), (1, 1.95), (3, 1.9)], [(0, 2.4)], [(3, 1.2)], [(8, 1.85)]]


def test_steep_flight_from_its_top_gives_the_first_drop() -> None:
    """A 42 degree flight (riser 0.20 m, tread 0.22 m) seen from 1.8 m before its top nosing: the
    camera is close to the pitch line, the nosings below project a row or so apart and every row
    of that stack is a drop. The nearest one, the landing's edge, must be found."""
    rects, edges = stairs("down", n=10, riser=0.2, tread=0.22, y0=1.8)
    for pitch in (35.0, 45.0):
        T = camera_pose(1.74, pitch)
        res = detect_edges(render(rects, T, noise_rel=0.003, seed=3), gravity_cam(T), CAMERA, TH,
                           floor_height_m=1.74)
        tc = to_camera(edges[0][0], T)
        errs = [match_edge(s.p0, s.p1, tc) for s in res.segments if s.kind == "drop"]
        assert errs, f"pitch {pitch}: no drop edge"
        pos, ang = min(errs)
        assert pos < 0.03 and ang < 3.0


def _column(n: int = 120) -> tuple[np.ndarray, ...]:
    """One synthetic image column (n rows, 3 columns wide): a floor 1.6 m below the camera in
    rows >= 60, a far side above it whose heights and depths are set by the caller."""
    z = np.full((n, 3), np.nan, np.float32)
    hgt = np.full((n, 3), np.nan, np.float32)
    idl = np.full((n, 3), np.nan, np.float32)
    z[60:] = np.linspace(2.5, 2.0, n - 60)[:, None]
    hgt[60:] = -1.6
    idl[60:] = 0.05
    s = np.full((n, 3), 20, np.int32)
    return z, hgt, idl, s


def test_far_side_without_orientation_accepted_only_if_falling_away() -> None:
    """Test 4': above the floor's end the far side has depth but no I_δ (NaN). Falling heights
    (a stack of lower treads) make a drop; rising heights (a wall behind a box) do not."""
    z, hgt, idl, s = _column()
    z[:58] = np.linspace(4.0, 3.0, 58)[:, None]
    hgt[:58] = np.linspace(-2.4, -1.9, 58)[:, None]  # lower still further up the image
    mask, drop = drop_mask(z, hgt, idl, s)
    assert mask[60, 1] and np.isfinite(drop[60, 1]) and drop[60, 1] > 0.2
    assert not drop_mask(z, hgt, idl, s, far_unmeasured=False)[0][60, 1]
    hgt[:58] = np.linspace(-1.0, -1.7, 58)[:, None]  # a wall: heights rise up the image
    assert not drop_mask(z, hgt, idl, s)[0].any()


def test_drop_at_the_bottom_of_the_image_is_found() -> None:
    """The top nosing 10 rows above the image's bottom border (the walker's next step): fewer
    rows below it than the near-side window; it must still be found, to within 2 cm."""
    rects, edges = stairs("down", n=3, y0=1.1)
    T = camera_pose(1.6, 30.0)
    tc = to_camera(edges[0][0], T)
    assert 385 < CAMERA.fy * tc[0, 1] / tc[0, 2] + CAMERA.cy < 395
    res = detect_edges(render(rects, T, noise_rel=0.002, seed=1), gravity_cam(T), CAMERA, TH,
                       floor_height_m=1.6)
    errs = [match_edge(s.p0, s.p1, tc) for s in res.segments if s.kind == "drop"]
    assert errs and min(errs)[0] < 0.02 and min(errs)[1] < 3.0


@pytest.mark.parametrize("riser", [0.10, 0.15])
def test_kerb_down_drop_height(riser: float) -> None:
    """A kerb down 3 m ahead, seen with 0.3 % depth noise: the drop segment carries the kerb's
    height to within 2 cm."""
    T = camera_pose(1.6, 25.0)
    kerb = [(2, 0.0, (-20.0, 20.0), (-20.0, 3.0)), (1, 3.0, (-20.0, 20.0), (-riser, 0.0)),
            (2, -riser, (-20.0, 20.0), (3.0, 40.0))]
    res = detect_edges(render(kerb, T, noise_rel=0.003, seed=11), gravity_cam(T), CAMERA, TH,
                       floor_height_m=1.6)
    tc = to_camera(np.array([[-1.0, 3.0, 0.0], [1.0, 3.0, 0.0]]), T)
    d = [s for s in res.segments if s.kind == "drop" and match_edge(s.p0, s.p1, tc)[0] < 0.03]
    assert d
    for s in d:
        assert s.drop_height_m is not None and s.drop_height_m == pytest.approx(riser, abs=0.02)
    # the other kinds carry no drop height
    assert all(s.drop_height_m is None for s in res.segments if s.kind != "drop")


def test_oblique_flight_from_its_top_nosings_are_separate_lines() -> None:
    """A down flight (riser 0.18 m, tread 0.26 m) seen 1.2 m before its top, yawed 45 degrees:
    the nosings are parallel diagonal lines about 5 rows apart, which one connected region
    would merge. Every nosing within 4 m must be its own drop segment (within 3 cm and
    3 degrees), with a drop height of one riser (± 3 cm)."""
    rects, edges = stairs("down", n=10, riser=0.18, tread=0.26, y0=1.2, width=2.0)
    T = camera_pose(1.75, 40.0, yaw_deg=45.0)
    res = detect_edges(render(rects, T, noise_rel=0.004, seed=3), gravity_cam(T), CAMERA, TH,
                       floor_height_m=1.75)
    drops = [s for s in res.segments if s.kind == "drop"]
    heights = []
    for e, _ in edges:
        tc = to_camera(e, T)
        if tc[:, 2].mean() > 4.0:
            continue
        (pos, ang), best = min((match_edge(s.p0, s.p1, tc), i) for i, s in enumerate(drops))
        assert pos < 0.03 and ang < 3.0
        heights.append(drops[best].drop_height_m)
    assert len(heights) >= 6
    assert None not in heights
    assert np.median(heights) == pytest.approx(0.18, abs=0.02)
    assert np.all(np.abs(np.array(heights) - 0.18) < 0.03)


def test_segment_drop_height_is_the_mode() -> None:
    """Most chain points measure one riser (0.17 m); a third measure two (a stack of slivers
    beyond): the estimate is the riser, not the median of all points. No finite height: None."""
    rng = np.random.default_rng(0)
    drop = np.full((50, 40), np.nan, np.float32)
    drop[20, :] = 0.17 + rng.normal(0.0, 0.01, 40)
    drop[20, ::3] = 0.34 + rng.normal(0.0, 0.01, 14)
    pts = np.stack([np.arange(40) * 2.0, np.full(40, 20.0)], axis=1)
    assert segment_drop_height(pts, drop, 2) == pytest.approx(0.17, abs=0.01)
    drop[20, :] = 0.34
    drop[20, :30] = 0.17
    assert segment_drop_height(pts, drop, 2) == pytest.approx(0.17, abs=1e-6)
    assert segment_drop_height(pts + [[0.0, 5.0]], drop, 2) is None


# --------------------------------------------------------------------------------------------
# The compiled drop_mask must equal the vectorised numpy implementation it replaced.

def _reference_drop_mask(depth_m: np.ndarray, height_m: np.ndarray, i_delta: np.ndarray,
              s_px: np.ndarray, *, min_step_m: float = 0.08, min_jump_m: float = 0.05,
              rel_jump: float = 0.03, flat_max: float = 0.25, far_flat_max: float = 0.6,
              jump_z2: float = 0.0, span_px: int = 2,
              max_gap_px: int = 40, unseen_max_depth_m: float = 0.0,
              smooth_step: bool = False,
              far_unmeasured: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The vectorised numpy implementation that the compiled kernels replaced (same
    arithmetic, float32)."""
    z = np.asarray(depth_m, dtype=np.float32)
    hgt = np.asarray(height_m, dtype=np.float32)
    h, w = z.shape
    valid = np.isfinite(z) & np.isfinite(hgt)
    dvalid = np.isfinite(i_delta)
    rows = np.arange(h, dtype=np.int32)[:, None]
    cols = np.arange(w, dtype=np.int32)[None, :]
    # last valid row at or above each row (-1 if none), then q for every row v >= span_px
    last_valid = np.where(valid, rows, np.int32(-1)).astype(np.int32)
    np.maximum.accumulate(last_valid, axis=0, out=last_valid)
    mask = np.zeros((h, w), dtype=bool)
    drop_out = np.full((h, w), np.nan, dtype=np.float32)
    if h <= span_px:
        return mask, drop_out
    # one stacked column cumulative sum (leading zero row) serves every window mean below:
    # channels I_δ sum, I_δ count, height sum, depth count
    cs = _reference_stacked_cumsum(i_delta, dvalid, hgt, valid)
    q = last_valid[:-span_px]  # q for rows span_px .. h-1
    zp = z[span_px:]
    hp = hgt[span_px:]
    qi = (np.maximum(q, 0) * w + cols).ravel()
    zq = np.take(z.ravel(), qi).reshape(q.shape)
    hq = np.take(hgt.ravel(), qi).reshape(q.shape)
    rr = rows[span_px:]
    with np.errstate(invalid="ignore"):
        jump_lim = np.maximum(np.maximum(np.float32(rel_jump) * zp, np.float32(min_jump_m)),
                              np.float32(jump_z2) * zp * zp)
        cand = ((q >= 0) & ((rr - q) <= max_gap_px + span_px)
                & (zq - zp > jump_lim) & (hp - hq >= min_step_m))
        if unseen_max_depth_m > 0:
            # the floor ends and nothing is seen beyond although the floor's continuation would
            # be well inside the sensor range: a drop whose far side is unseen
            # (up to 10 % of the max_gap_px rows above may hold stray stereo speckles)
            cnv = cs[3]
            lo = np.maximum(rr - max_gap_px, 0)
            n_above = cnv[rr, cols] - cnv[lo, cols]
            unseen = (np.isfinite(zp) & (n_above <= 0.1 * max_gap_px)
                      & (rr > max_gap_px + span_px) & (zp <= unseen_max_depth_m))
            cand |= unseen
        else:
            unseen = np.zeros_like(cand)
    cv, cu = np.nonzero(cand)
    # flatness tests only at the (few) candidates
    cunseen = unseen[cv, cu]
    cq = np.where(cunseen, 0, q[cv, cu])
    pv = cv + span_px
    s = np.maximum(np.asarray(s_px, dtype=np.int32), 2) // 2
    sp = s[pv, cu]
    b1 = np.minimum(pv + 1 + sp, h)
    below = cs[:, b1, cu] - cs[:, pv + 1, cu]  # (4, n) sums over rows pv+1 .. pv+sp
    sq = s[cq, cu]
    a0 = np.maximum(cq - sq, 0)
    above = cs[:, cq, cu] - cs[:, a0, cu]  # (4, n) sums over rows cq-sq .. cq-1
    nb, na = below[1], above[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_below = below[0] / nb
        mean_above_q = above[0] / na
        far_ok = (na >= 0.5 * sq) & (mean_above_q < far_flat_max)
        if far_unmeasured:
            # test 4': the far side has depth but no usable orientation (a stack of tread
            # slivers, each a depth discontinuity); accept it if it keeps falling away
            nh = above[3]
            mean_h_above = above[2] / nh
            far_ok |= ((na < 0.5 * sq) & (nh >= 0.5 * sq)
                       & (mean_h_above <= hgt[cq, cu] - 0.5 * min_step_m))
        # near side measured over half its window; at the bottom of the image (the walker's
        # next step) over half of the rows that are left, and at least 3
        avail = b1 - pv - 1
        near_ok = (nb >= 0.5 * avail) & (nb >= np.minimum(sp, 3))
        ok = near_ok & (mean_below < flat_max) & (cunseen | far_ok)
    cond = np.zeros((h, w), dtype=bool)
    cond[pv[ok], cu[ok]] = True
    jump = cond.copy()
    unseen_ok = np.zeros((h, w), dtype=bool)
    unseen_ok[pv[ok], cu[ok]] = cunseen[ok]
    diff = np.full((h, w), -np.inf, dtype=np.float32)
    if smooth_step:
        sm, diff = _reference_height_steps(cs, hgt, valid, s, min_step_m, flat_max,
                                           far_flat_max)
        cond |= sm
    mask[0] = cond[0]
    mask[1:] = cond[1:] & ~cond[:-1]
    # the bottom of a run longer than one discontinuity's (span_px + 1 rows): seen from the top
    # of a steep flight the nosings below project a few rows apart, every row of the stack is
    # "behind and lower" than the one below it, and the top of the run is the far-most nosing;
    # the nearest one -- the first drop the walker meets -- is the bottom of the run
    long_run = cond.copy()
    for k in range(1, span_px + 2):
        long_run[k:] &= cond[:-k]
        long_run[:k] = False
    mask[:-1] |= long_run[:-1] & ~cond[1:]
    mask[-1] |= long_run[-1]
    dq = np.full((h, w), np.nan, dtype=np.float32)
    dq[span_px:] = np.where(q >= 0, hp - hq, np.nan)
    mv, mu = np.nonzero(mask)
    j = jump[mv, mu]
    known = j & ~unseen_ok[mv, mu]
    drop_out[mv[known], mu[known]] = dq[mv[known], mu[known]]
    drop_out[mv[~j], mu[~j]] = diff[mv[~j], mu[~j]]
    return mask, drop_out


def _reference_stacked_cumsum(i_delta: np.ndarray, dvalid: np.ndarray, hgt: np.ndarray,
                    valid: np.ndarray) -> np.ndarray:
    """(4, H + 1, W) float32 column cumulative sums with a leading zero row of I_δ, its valid
    count, the height and the depth-valid count (invalid values count as 0)."""
    h, w = hgt.shape
    cs = np.zeros((4, h + 1, w), dtype=np.float32)
    x = np.where(dvalid, i_delta, np.float32(0.0))
    np.cumsum(x, axis=0, out=cs[0, 1:])
    np.cumsum(dvalid, axis=0, out=cs[1, 1:], dtype=np.float32)
    np.copyto(x, hgt, casting="unsafe")
    x[~valid] = 0.0
    np.cumsum(x, axis=0, out=cs[2, 1:])
    np.cumsum(valid, axis=0, out=cs[3, 1:], dtype=np.float32)
    return cs


def _reference_height_steps(cs: np.ndarray, hgt: np.ndarray, valid: np.ndarray, half: np.ndarray,
                            min_step_m: float, flat_max: float,
                            far_flat_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Steps down in the column height profile (mean below - mean above >= min_step_m).

    ``cs`` is the stacked cumulative sum of :func:`_stacked_cumsum`. The window means are
    evaluated only where the height range over the largest window (±max k rows) reaches
    ``min_step_m``, a necessary condition (a mean difference never exceeds the range), which
    leaves out the floor and every other flat surface."""
    h, w = hgt.shape
    k_img = np.maximum(half, 2)
    kmax = int(k_img.max()) if k_img.size else 2
    hi = np.where(valid, hgt, np.float32(-np.inf)).astype(np.float32)
    lo = np.where(valid, hgt, np.float32(np.inf)).astype(np.float32)
    ker = np.ones((2 * kmax + 1, 1), np.uint8)
    rng = cv2.dilate(hi, ker, borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
    rng -= cv2.erode(lo, ker, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    with np.errstate(invalid="ignore"):
        pv, pu = np.nonzero(valid & (rng >= min_step_m))
    out = np.zeros((h, w), dtype=bool)
    if pv.size == 0:
        return out, np.full((h, w), -np.inf, dtype=np.float32)
    k = k_img[pv, pu]
    a0 = np.maximum(pv - k, 0)
    b1 = np.minimum(pv + 1 + k, h)
    above = cs[:, pv, pu] - cs[:, a0, pu]
    below = cs[:, b1, pu] - cs[:, pv + 1, pu]
    ia_, ina, ha, na = above
    ib_, inb, hb, nb = below
    with np.errstate(divide="ignore", invalid="ignore"):
        mb, ma = hb / nb, ha / na
        diff = mb - ma
        # p itself must lie on the ramp (half-way in height): at a sharp discontinuity no pixel
        # does, and the discontinuity tests above locate that edge exactly
        ok = ((na >= 0.5 * k) & (nb >= 0.5 * k) & (inb >= 0.5 * k) & (ina >= 0.5 * k)
              & (ib_ / inb < flat_max) & (ia_ / ina < far_flat_max) & (diff >= min_step_m)
              & (np.abs(hgt[pv, pu] - 0.5 * (ma + mb)) <= 0.25 * diff))
    d = np.full((h, w), -np.inf, dtype=np.float32)
    if not ok.any():
        return out, d
    d[pv[ok], pu[ok]] = diff[ok]
    out[pv[ok], pu[ok]] = True
    from scipy.ndimage import maximum_filter1d

    kk = int(max(3, 2 * int(np.median(k[ok])) + 1))
    return out & (d >= maximum_filter1d(d, size=kk, axis=0, mode="nearest")), d



def _inputs(z: np.ndarray, pitch: float = 30.0) -> tuple[np.ndarray, ...]:
    from assistant.detect.matched_filter import window_px
    from assistant.detect.normals import backproject, normals_from_depth
    from assistant.detect.orientation import orientation_image

    g = gravity_cam(camera_pose(1.6, pitch))
    i = orientation_image(normals_from_depth(z, CAMERA), g)
    hgt = -(backproject(z, CAMERA) @ g.astype(np.float32))
    return z, hgt, i, window_px(CAMERA, 0.2, depth_m=z)


def _equal_cases() -> list[tuple[np.ndarray, ...]]:
    T = camera_pose(1.6, 30.0)
    rects, _ = stairs("down", n=6)
    flight = render(rects, T, noise_rel=0.004, seed=2)
    kerb = [(2, 0.0, (-20.0, 20.0), (-20.0, 3.0)), (1, 3.0, (-20.0, 20.0), (-0.15, 0.0)),
            (2, -0.15, (-20.0, 20.0), (3.0, 40.0))]
    zk = render(kerb, T, noise_rel=0.002, seed=4)
    smooth = cv2.GaussianBlur(np.nan_to_num(zk, nan=0.0), (1, 31), 0, sigmaY=6.0)
    smooth[~np.isfinite(zk)] = np.nan
    holes = flight.copy()
    rng = np.random.default_rng(7)
    holes[rng.random(holes.shape) < 0.2] = np.nan
    holes[120:170, 100:200] = np.nan
    return [_inputs(flight), _inputs(zk), _inputs(smooth), _inputs(holes)]


def test_compiled_drop_mask_equals_numpy_reference() -> None:
    kw = dict(min_step_m=TH.drop_min_step_m, min_jump_m=TH.drop_min_jump_m,
              rel_jump=TH.drop_rel_jump, flat_max=TH.drop_near_flat_max,
              far_flat_max=TH.drop_far_flat_max, jump_z2=TH.drop_jump_z2,
              span_px=TH.drop_span_px, max_gap_px=TH.drop_max_gap_px,
              unseen_max_depth_m=TH.drop_unseen_max_depth_m, smooth_step=True)
    n_smooth = 0
    for args in _equal_cases():
        for far_unmeasured in (True, False):
            m0, d0 = _reference_drop_mask(*args, **kw, far_unmeasured=far_unmeasured)
            m1, d1 = drop_mask(*args, **kw, far_unmeasured=far_unmeasured)
            assert m0.sum() > 20
            np.testing.assert_array_equal(m1, m0)
            np.testing.assert_array_equal(d1, d0)  # NaN where NaN, bit-equal elsewhere
        n_smooth += int(_reference_height_steps(
            _reference_stacked_cumsum(args[2], np.isfinite(args[2]), args[1],
                                      np.isfinite(args[0])),
            args[1], np.isfinite(args[0]), np.maximum(args[3], 2) // 2, TH.drop_min_step_m,
            TH.drop_near_flat_max, TH.drop_far_flat_max)[0].sum())
    assert n_smooth > 0  # the smoothed-step kind was exercised


def test_segment_drop_height_of_a_mostly_unseen_edge_is_deep_or_unknown() -> None:
    """A floor edge whose far side is unseen on most of its chain (NaN: a gallery's end over a
    lower level out of range) is at least unseen_min_m deep: the few shallow values along it
    (the near floor's noise; 5 of 496 chain points at 0.09 m on the simulated 3.3 m gallery
    end) are not its height. Deeper values are kept (the top of a flight, where a few columns
    see down to a lower tread), and a kerb measured along most of its chain keeps its
    height."""
    drop = np.full((50, 100), np.nan, np.float32)
    pts = np.stack([np.arange(100) * 2.0, np.full(100, 20.0)], axis=1)
    drop[20, [7, 31, 55, 80, 93]] = 0.09
    assert segment_drop_height(pts, drop, 2) == pytest.approx(0.09, abs=1e-6)
    assert segment_drop_height(pts, drop, 2, unseen_min_m=0.3) is None
    drop[20, [10, 12, 14]] = 1.2
    assert segment_drop_height(pts, drop, 2, unseen_min_m=0.3) == pytest.approx(1.2)
    drop[20, :60] = 0.12
    assert segment_drop_height(pts, drop, 2, unseen_min_m=0.3) == pytest.approx(0.12)
