"""Escalator motion test (Munoz et al. 2016, Sec. 3.2): eq. 4 with the walker's motion removed.

Synthetic frames: a static textured scene with a band of step stripes that scrolls vertically
(a running escalator) or not (fixed stairs), optionally the whole image shifted / rotated per
frame (the walker's head).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from assistant.detect.escalator import (
    apply_motion,
    background_boxes,
    gyro_homography,
    mean_vertical_displacement,
    midline_flow,
    region_motion,
    steps_region,
    travel_direction,
)
from assistant.settings import EscalatorThresholds
from assistant.track.escalator_tracker import EscalatorTracker
from assistant.types import CameraModel, StairCandidate

W, H = 640, 400
CAM = CameraModel(441.25, 441.25, 320.0, 200.0, W, H)
TH = EscalatorThresholds()
STEPS = (250, 140, 390, 260)  # u0, v0, u1, v1 of the moving band


def _texture(seed: int, h: int, w: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 255, (h, w)).astype(np.float32)
    return cv2.GaussianBlur(t, (0, 0), 2.0)


BG = _texture(1, H + 200, W + 200)
STEP_TEX = _texture(2, 2000, STEPS[2] - STEPS[0])
STRIPES = (np.arange(2000)[:, None] % 24 < 5) * 90.0


def frame(offset_px: float, ego: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Scene with the step band scrolled by ``offset_px`` (+ = down), then the whole image shifted
    by ``ego`` (du, dv) pixels (sub-pixel, bilinear)."""
    img = BG[100:100 + H, 100:100 + W].copy()
    u0, v0, u1, v1 = STEPS
    band = (STEP_TEX * 0.6 + STRIPES[:, :1]).astype(np.float32)
    start = 1000.0 - offset_px
    m = np.float32([[1, 0, 0], [0, 1, start]])
    img[v0:v1, u0:u1] = cv2.warpAffine(band, m, (u1 - u0, v1 - v0),
                                       flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    shift = np.float32([[1, 0, ego[0]], [0, 1, ego[1]]])
    out = cv2.warpAffine(img, shift, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return np.clip(out, 0, 255).astype(np.uint8)


def candidate(label: str | None = "up") -> StairCandidate:
    u0, v0, u1, v1 = STEPS
    vs = np.arange(v0 + 10, v1 - 10, 24.0)
    lines = np.array([[u0 + 5, v, u1 - 5, v] for v in vs], dtype=np.float64)
    return StairCandidate(lines_px=lines, midline_px=((u0 + u1) / 2, 0.0, (u0 + u1) / 2, H - 1.0),
                          bbox_px=STEPS, profile_m=np.zeros(0), label=label, score=0.9)


def test_region_is_the_papers_box_scaled_and_clipped_to_the_steps() -> None:
    r = steps_region(candidate(), TH, W, H)
    s = math.hypot(W, H) / math.hypot(640, 480)
    assert r[3] - r[1] == pytest.approx(TH.region_h_px * s, abs=2)
    assert r[0] >= STEPS[0] and r[2] <= STEPS[2]  # narrower steps than 150 px: clipped
    boxes = background_boxes(r, W, H)
    assert boxes and all(b[2] <= r[0] or b[0] >= r[2] or b[1] >= r[3] for b in boxes)


@pytest.mark.parametrize("speed", [-2.0, -0.8, 1.5])
def test_eq4_static_camera_measures_the_step_speed(speed: float) -> None:
    a, b = frame(0.0), frame(speed)
    r = steps_region(candidate(), TH, W, H)
    fm = region_motion(a, b, r, TH)
    assert fm.n_features >= TH.min_step_points
    assert fm.displacement_px == pytest.approx(speed, abs=0.25)


def test_walker_motion_is_removed_by_the_background_affine() -> None:
    # The head moves the whole image by (3, 4) px while the steps scroll up by 1 px.
    a, b = frame(0.0), frame(-1.0, ego=(3.0, 4.0))
    r = steps_region(candidate(), TH, W, H)
    fm = region_motion(a, b, r, TH)
    assert fm.ego == "affine"
    assert fm.displacement_px == pytest.approx(-1.0, abs=0.3)
    # Fixed steps with the same head motion: no residual.
    fm0 = region_motion(a, frame(0.0, ego=(3.0, 4.0)), r, TH)
    assert abs(fm0.displacement_px) < 0.3


def test_mean_vertical_displacement_uses_gravity_vertical_and_drops_outliers() -> None:
    p0 = np.zeros((20, 2))
    p1 = p0 + np.array([0.0, 2.0])
    p1[0] = (0.0, 80.0)  # one KLT slip
    d, n = mean_vertical_displacement(p0, p1, None, 0.0)
    assert d == pytest.approx(2.0) and n == 19
    # Rolled by 90 deg: gravity points along +u, so a +v displacement is not vertical.
    d90, _ = mean_vertical_displacement(p0, p1, None, math.pi / 2)
    assert abs(d90) < 1e-9


def test_gyro_homography_is_identity_at_rest_and_shifts_for_a_pitch_rate() -> None:
    K = CAM.K
    assert np.allclose(gyro_homography(K, np.zeros(3), 0.1), np.eye(3))
    H_ = gyro_homography(K, np.array([0.1, 0.0, 0.0]), 0.1)  # 0.01 rad about x (camera)
    c = apply_motion(np.array([[CAM.cx, CAM.cy]]), H_)[0]
    # A positive rate about +x (x right, y down, z forward) turns the optical axis up
    # (z -> z cos - y sin), so static points move down the image.
    assert c[1] - CAM.cy == pytest.approx(CAM.fy * math.tan(0.01), rel=1e-3)


def test_farneback_second_opinion_agrees_in_sign() -> None:
    a, b = frame(0.0, ego=(1.0, 2.0)), frame(-2.0, ego=(1.0, 2.0))
    r = steps_region(candidate(), TH, W, H)
    f = midline_flow(frame(0.0), b, r)
    assert f < -0.5
    assert abs(midline_flow(a, frame(0.0, ego=(1.0, 2.0)), r)) < 0.5


def test_travel_direction_table() -> None:
    assert travel_direction(-5.0, "up") == ("away", "up")
    assert travel_direction(-5.0, "down") == ("away", "down")
    assert travel_direction(5.0, "up") == ("towards", "down")
    assert travel_direction(5.0, "down") == ("towards", "up")
    assert travel_direction(5.0, None) == ("towards", None)


def _run(speed_px_s: float, label: str, sway_px: float, seconds: float = 2.0, fps: float = 15.0,
         th: EscalatorThresholds = TH) -> list:
    tr = EscalatorTracker(th, CAM, fps)
    rng = np.random.default_rng(3)
    out = []
    for k in range(int(seconds * fps)):
        t = k / fps
        ego = (sway_px * math.sin(2 * math.pi * 1.8 * t) + rng.normal(0, 0.3),
               sway_px * math.sin(2 * math.pi * 0.9 * t + 1.0))
        img = frame(speed_px_s * t, ego=ego)
        states = tr.update(img, [candidate(label)], int(t * 1e9))
        out.append((t, states))
    return out


@pytest.mark.parametrize("speed,label,direction", [(-30.0, "up", "up"), (-25.0, "down", "down"),
                                                   (20.0, "up", "down")])
def test_tracker_calls_a_running_escalator_within_1_5_s(speed: float, label: str,
                                                        direction: str) -> None:
    hits = [t for t, st in _run(speed, label, sway_px=3.0)
            if st and st[0].moving and st[0].direction == direction]
    assert hits and hits[0] <= 1.5
    last = _run(speed, label, sway_px=3.0)[-1][1][0]
    assert last.candidate is not None and last.candidate.moving
    assert last.candidate.motion == direction


def test_tracker_fixed_stairs_with_head_sway_are_not_escalators() -> None:
    run = _run(0.0, "up", sway_px=4.0)
    assert not any(st and st[0].moving for _, st in run)
    assert run[-1][1][0].n_pairs >= TH.min_window_frames


def test_tracker_unlabelled_regions_are_never_escalators_and_reset_forgets() -> None:
    tr = EscalatorTracker(TH, CAM)
    for k in range(20):
        st = tr.update(frame(-2.0 * k), [candidate(None)], int(k / 15 * 1e9))
    # Not recognised as a flight: not even measured (saves the KLT time), never an escalator.
    assert st and not st[0].moving and st[0].n_pairs == 0
    tr.reset()
    assert tr.tracks == [] and tr.prev_gray is None


def test_walker_motion_from_depth_is_removed_by_rigid_pnp() -> None:
    # A fronto-parallel scene 5 m away: a sideways / vertical camera translation shifts it by
    # (3, 4) px; the steps scroll up by 1.5 px on top of that.
    depth = np.full((H, W), 5.0, np.float32)
    a, b = frame(0.0), frame(-1.5, ego=(3.0, 4.0))
    r = steps_region(candidate(), TH, W, H)
    fm = region_motion(a, b, r, TH, K=CAM.K, depth_prev=depth)
    assert fm.ego == "pnp"
    assert fm.displacement_px == pytest.approx(-1.5, abs=0.3)
    fixed = region_motion(a, frame(0.0, ego=(3.0, 4.0)), r, TH, K=CAM.K, depth_prev=depth)
    assert abs(fixed.displacement_px) < 0.3


def test_update_accepts_the_pipelines_call_and_annotate_marks_candidates() -> None:
    from assistant.track.escalator_tracker import annotate

    tr = EscalatorTracker(TH, CAM)
    cand = candidate("up")
    for k in range(20):
        ts = int(k / 15 * 1e9)
        # The pipeline passes the timestamp positionally and again as a keyword.
        states = tr.update(frame(-2.0 * k), [cand], ts, timestamp_ns=ts, depth_m=None)
    out = annotate([cand], states)
    assert out[0].moving is True and out[0].motion == "up"
    with pytest.raises(TypeError, match="unexpected"):
        tr.update(frame(0.0), [cand], 10**10, speed=1)


# ---------------------------------------------------------------------------------------------
# Depth-aware parts: incline of the region, walker's motion from gyro + depth, sequential test
# ---------------------------------------------------------------------------------------------

def _plane_depth(slope: float, cam_h: float = 1.6, pitch_deg: float = 20.0) -> tuple:
    """Depth map of a surface h = slope * d (height over horizontal distance from the camera's
    foot, metres, ground at -cam_h) seen by CAM pitched down by ``pitch_deg``; and gravity."""
    p = math.radians(pitch_deg)
    g = np.array([0.0, math.cos(p), math.sin(p)])  # down, camera frame
    fh = np.array([0.0, -math.sin(p), math.cos(p)])  # horizontal forward, camera frame
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    ray = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], axis=-1)
    # a point z * ray has height -(z ray . g) and distance z ray . fh above the camera; the
    # surface is at height slope * d - cam_h
    rg, rf = ray @ g, ray @ fh
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -cam_h / (-rg - slope * rf)
    z[(z <= 0) | ~np.isfinite(z) | (z > 20)] = np.nan
    return z.astype(np.float32), g


@pytest.mark.parametrize("slope,cls,pitch", [(0.6, "up", 20.0), (-0.6, "down", 45.0),
                                             (0.0, None, 20.0)])
def test_flight_slope_measures_the_incline_in_the_gravity_frame(slope: float, cls: str | None,
                                                                pitch: float) -> None:
    from assistant.detect.escalator import flight_slope, slope_class

    # (a flight going down is seen from above: the camera looks down more steeply)
    depth, g = _plane_depth(slope, pitch_deg=pitch)
    region = (270, 250, 370, 300)  # below the horizon: the surface is seen there
    b, n = flight_slope(depth, region, CAM.K, g)
    assert n > 20
    assert b == pytest.approx(slope, abs=0.03)
    assert slope_class(b, TH) == cls
    # no gravity, no incline
    assert math.isnan(flight_slope(depth, region, CAM.K, np.zeros(3))[0])


def test_gyro_translation_recovers_the_walkers_step_and_falls_back_to_the_prior() -> None:
    from assistant.detect.escalator import backproject, ego_gyro_translation

    rng = np.random.default_rng(5)
    pts = np.stack([rng.uniform(20, W - 20, 40), rng.uniform(20, H - 20, 40)], axis=1)
    depth = np.full((H, W), 4.0, np.float32)
    depth[: H // 2] = 7.0  # two depths: translation and rotation are separable
    X = backproject(pts, depth, CAM.K)
    w, dt = np.array([0.05, -0.2, 0.02]), 1 / 15
    R, _ = cv2.Rodrigues(w * dt)
    t = np.array([0.01, -0.005, -0.08])  # walking forward 8 cm (static points come nearer)
    Xc = X @ R + t  # R^T X + t for every row
    cur = Xc[:, :2] / Xc[:, 2:3] * [CAM.fx, CAM.fy] + [CAM.cx, CAM.cy]
    cur[:5] += 25.0  # five points on moving steps
    _, tv, n = ego_gyro_translation(pts, cur, depth, CAM.K, w, dt, 1.0)
    assert n >= 30
    assert np.allclose(tv.ravel(), t, atol=0.005)
    # too few static points: the prior is returned unchanged
    prior = np.array([0.0, 0.0, -0.05])
    _, tp, n2 = ego_gyro_translation(pts[:3], cur[:3], depth, CAM.K, w, dt, 1.0, t_prior=prior)
    assert n2 < 6 and np.allclose(tp.ravel(), prior)


def _walked_corners(seed: int, n: int = 60, bias: np.ndarray | None = None) -> tuple:
    """Static corners at 3-9 m (random depths) seen before and after a walker's step with a
    turn; the gyro reading carries ``bias`` (rad/s). Returns (pts, cur, depth, gyro, dt,
    R_true (previous -> current camera), t_true)."""
    rng = np.random.default_rng(seed)
    pts = np.stack([rng.uniform(20, W - 20, n), rng.uniform(20, H - 20, n)], axis=1)
    depth = rng.uniform(3.0, 9.0, (H, W)).astype(np.float32)
    X = backproject_(pts, depth)
    w, dt = np.array([0.05, -0.3, 0.02]), 1 / 15
    R, _ = cv2.Rodrigues(w * dt)
    t = np.array([0.012, -0.006, -0.08])
    Xc = X @ R + t  # R^T X + t for every row
    cur = Xc[:, :2] / Xc[:, 2:3] * [CAM.fx, CAM.fy] + [CAM.cx, CAM.cy]
    cur += rng.normal(0.0, 0.15, cur.shape)  # KLT noise
    cur[:8] += [4.0, -18.0]  # eight corners on moving steps
    gyro = w + (np.zeros(3) if bias is None else bias)
    return pts, cur, depth, gyro, dt, R.T, t


def backproject_(pts: np.ndarray, depth: np.ndarray) -> np.ndarray:
    from assistant.detect.escalator import backproject

    return backproject(pts, depth, CAM.K)


@pytest.mark.parametrize("guess", [True, False])
def test_gyro_guided_fit_recovers_the_motion_and_corrects_a_gyro_bias(guess: bool) -> None:
    from assistant.detect.escalator import ego_gyro_guided

    # a gyro bias of 1 deg/s about the vertical axis: 0.067 deg per frame, about 0.5 px at
    # the image edge, which the 6-DoF Gauss-Newton steps must fit away
    bias = np.array([0.0, math.radians(1.0), 0.0])
    pts, cur, depth, gyro, dt, R_true, t_true = _walked_corners(11, bias=bias)
    t_guess = t_true + np.array([0.004, 0.0, 0.01]) if guess else None
    r = ego_gyro_guided(pts, cur, depth, CAM.K, gyro, dt, 1.0, 16, t_guess=t_guess)
    assert r is not None
    rv, tv, n = r
    assert 45 <= n <= 52  # the 52 static corners, not the 8 moving ones
    R, _ = cv2.Rodrigues(rv)
    err = math.degrees(math.acos(min(1.0, (np.trace(R.T @ R_true) - 1) / 2)))
    Rg, _ = cv2.Rodrigues(gyro * dt)
    err_gyro = math.degrees(math.acos(min(1.0, (np.trace(Rg @ R_true) - 1) / 2)))
    assert err_gyro > 0.06 and err < 0.02
    assert np.allclose(tv.ravel(), t_true, atol=0.003)


def test_gyro_guided_fit_needs_enough_static_corners() -> None:
    from assistant.detect.escalator import ego_gyro_guided

    pts, cur, depth, gyro, dt, _, _ = _walked_corners(12)
    assert ego_gyro_guided(pts[:12], cur[:12], depth, CAM.K, gyro, dt, 1.0, 16) is None
    # the corners mostly on moving steps: no 16 agree
    cur2 = cur.copy()
    cur2[:48] += np.random.default_rng(3).normal(0.0, 15.0, (48, 2))
    assert ego_gyro_guided(pts, cur2, depth, CAM.K, gyro, dt, 1.0, 16) is None


def test_shared_back_projection_gives_the_same_fits() -> None:
    from assistant.detect.escalator import ego_gyro_guided, ego_gyro_translation, ego_pnp

    pts, cur, depth, gyro, dt, _, _ = _walked_corners(13)
    X = backproject_(pts, depth)
    for a, b in ((ego_pnp(pts, cur, depth, CAM.K, 1.0, 16),
                  ego_pnp(pts, cur, depth, CAM.K, 1.0, 16, X_prev=X)),
                 (ego_gyro_translation(pts, cur, depth, CAM.K, gyro, dt, 1.0),
                  ego_gyro_translation(pts, cur, depth, CAM.K, gyro, dt, 1.0, X_prev=X)),
                 (ego_gyro_guided(pts, cur, depth, CAM.K, gyro, dt, 1.0, 16),
                  ego_gyro_guided(pts, cur, depth, CAM.K, gyro, dt, 1.0, 16, X_prev=X))):
        assert a is not None and b is not None
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_step_motion_removes_a_rigid_walker_motion_point_by_point() -> None:
    from assistant.detect.escalator import WalkerMotion, step_motion

    # A fronto-parallel scene 5 m away; the walker moves so the image shifts by (3, 4) px;
    # the steps also scroll up by 1.5 px.
    depth = np.full((H, W), 5.0, np.float32)
    tvec = np.array([[3.0 * 5.0 / CAM.fx], [4.0 * 5.0 / CAM.fy], [0.0]])
    motion = WalkerMotion("pnp", np.zeros((3, 1)), tvec)
    a = frame(0.0)
    r = steps_region(candidate(), TH, W, H)
    fm = step_motion(a, frame(-1.5, ego=(3.0, 4.0)), r, motion, TH, K=CAM.K, depth_prev=depth)
    assert fm.displacement_px == pytest.approx(-1.5, abs=0.3)
    fixed = step_motion(a, frame(0.0, ego=(3.0, 4.0)), r, motion, TH, K=CAM.K,
                        depth_prev=depth)
    assert abs(fixed.displacement_px) < 0.3


def test_motion_test_grows_with_consistent_evidence_only() -> None:
    from assistant.detect.escalator import motion_test

    rng = np.random.default_rng(0)
    moving = motion_test(-20.0 + rng.normal(0, 5, 6))
    assert moving.rate_px_s == pytest.approx(-20.0, abs=5) and moving.t < -5
    assert moving.agree == 1.0
    still = motion_test(rng.normal(0, 5, 6))
    assert abs(still.t) < 3
    slip = motion_test(np.r_[np.zeros(5) + 0.5, 300.0])  # one KLT slip by a step period
    assert slip.n == 5 and slip.rate_px_s == pytest.approx(0.5)


def test_motion_test_cuts_slips_not_rates_a_few_px_s_off_a_steady_belt() -> None:
    """A belt's steady rates agree to a fraction of a px/s (MAD near 0): with the old floor of
    1 px/s a rate 4 px/s off was cut as a KLT slip; with a floor of 4 px/s
    (th.slip_floor_px_s's session-13 candidate) it is kept, and a slip by a step period (hundreds
    of px/s) is still cut."""
    from assistant.detect.escalator import motion_test

    steady = np.array([-35.8, -35.8, -35.6, -31.7])
    assert motion_test(steady, 1.0).n == 3
    kept = motion_test(steady, 4.0)
    assert kept.n == 4 and kept.rate_px_s == pytest.approx(steady.mean())
    slip = motion_test(np.r_[steady, 250.0], 4.0)
    assert slip.n == 4 and slip.rate_px_s < 0


def test_tracker_eq4_window_keeps_a_steady_belts_rates() -> None:
    """The tracker's eq. 4 test uses th.slip_floor_px_s: an up flight (inclined frames) with
    four pairs of a steady belt's rates, one 4 px/s off the others, has its
    min_window_frames pairs and is called moving up; with a floor of 1 px/s it is not yet."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    def state(floor: float):
        tr = EscalatorTracker(dataclasses.replace(TH, slip_floor_px_s=floor), CAM)
        t = RegionTrack(0, (250, 150, 400, 200), 0)
        t.slopes = deque((k, 0.6, "up") for k in range(4))
        t.rates = deque((k, r, float("nan"), 0.2, 0.3, 0.2, 0.0)
                        for k, r in enumerate((-35.8, -35.8, -35.6, -31.7)))
        return tr._state(t, None)

    s = state(4.0)
    assert s.flight == "up" and s.moving and s.direction == "up"
    assert not state(1.0).moving


def test_tracker_with_depth_and_gravity_tests_inclined_regions_only() -> None:
    # The steps scroll up (an escalator); the label is "none" (the SVM missed it): with depth
    # and gravity the region's incline makes it a flight all the same, and gives the class.
    up_depth, g = _plane_depth(0.6, pitch_deg=10.0)
    flat_depth, _ = _plane_depth(0.0, pitch_deg=10.0)
    for depth, expect in ((up_depth, "up"), (flat_depth, None)):
        tr = EscalatorTracker(TH, CAM)
        st = []
        for k in range(20):
            t = k / 15
            st = tr.update(frame(-30.0 * t), [candidate("none")], int(t * 1e9),
                           np.zeros(3), depth_m=depth, gravity_cam=g)
        assert st[0].flight == expect
        assert st[0].moving is (expect is not None)
        if expect:
            assert st[0].direction == "up" and st[0].motion == "away"


def test_incline_fit_is_not_attenuated_by_depth_noise() -> None:
    from assistant.detect.escalator import flight_slope, incline_fit

    # A 31 deg flight 4-7 m away with stereo-like depth noise (along the ray, growing with z^2):
    # the least-squares slope of h on d is diluted by it, the fit of d on h is not.
    depth, g = _plane_depth(0.6, pitch_deg=5.0)
    rng = np.random.default_rng(1)
    noisy = (depth * (1.0 + rng.normal(0.0, 0.012, depth.shape) * depth)).astype(np.float32)
    region = (290, 10, 350, 60)
    z = depth[10:60, 290:350]
    assert np.nanmin(z) > 3.5 and np.nanmax(z) < 8.0  # far: where the escalators were missed
    b, n = flight_slope(noisy, region, CAM.K, g)
    assert n > 50 and b == pytest.approx(0.6, abs=0.08)
    # the attenuated least-squares slope, for comparison, is well below a flight's incline
    assert incline_fit(1.0, 0.5, 0.25 / 0.81) == pytest.approx(0.25 / 0.81 / 0.5)
    assert incline_fit(1.0, 0.01, 0.1) == pytest.approx(0.01)  # uncorrelated: least squares
    assert math.isnan(incline_fit(0.0, 0.0, 1.0))


def test_propagate_region_follows_a_static_point_with_the_walkers_motion() -> None:
    from assistant.detect.escalator import WalkerMotion, propagate_region

    depth = np.full((H, W), 4.0, np.float32)
    region = (300, 100, 360, 150)
    # the walker steps 0.5 m forward: a static point at (330, 125), 4 m away, moves outwards
    motion = WalkerMotion("pnp", np.zeros((3, 1)), np.array([[0.0], [0.0], [-0.5]]))
    r = propagate_region(region, motion, W, H, CAM.K, depth)
    cu, cv = 330.0, 125.0
    exp_u = CAM.cx + (cu - CAM.cx) * 4.0 / 3.5
    exp_v = CAM.cy + (cv - CAM.cy) * 4.0 / 3.5
    assert (r[0] + r[2]) / 2 == pytest.approx(exp_u, abs=1.0)
    assert (r[1] + r[3]) / 2 == pytest.approx(exp_v, abs=1.0)
    assert r[2] - r[0] == pytest.approx(60, abs=2) and r[3] - r[1] == pytest.approx(50, abs=2)
    # an image motion shifts it; no motion (or no depth for a rigid one) leaves it
    shift = WalkerMotion("affine", M=np.array([[1.0, 0, 5.0], [0, 1.0, -3.0]]))
    assert propagate_region(region, shift, W, H) == (305, 97, 365, 147)
    assert propagate_region(region, WalkerMotion("none"), W, H) == region
    nan_depth = np.full((H, W), np.nan, np.float32)
    assert propagate_region(region, motion, W, H, CAM.K, nan_depth) == region


def _level_then_drop(drop: bool) -> tuple[np.ndarray, np.ndarray]:
    """A level floor 1.6 m below a camera pitched 20 deg down; with ``drop`` it ends (no valid
    depth) above row 170 (the top of a down flight seen from before it)."""
    depth, g = _plane_depth(0.0, pitch_deg=20.0)
    if drop:
        depth[:170] = np.nan
    return depth, g


def _band_images(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two gray images for the band above :func:`_level_then_drop`'s region: ``textured``
    everywhere (a lower floor out of the depth range still shows its texture) and ``plain``,
    the same with rows above 176 uniform (a balustrade panel fills the band and the 7 x 7
    windows at its edge)."""
    rng = np.random.default_rng(seed)
    textured = rng.integers(60, 200, (H, W)).astype(np.uint8)
    plain = textured.copy()
    plain[:176] = 120
    return textured, plain


def test_drop_beyond_tells_the_top_of_a_down_flight_from_a_floor() -> None:
    from assistant.detect.escalator import drop_beyond

    region = (280, 170, 360, 220)
    d, g = _level_then_drop(False)
    got, dh = drop_beyond(d, region, CAM.K, g, 50, 0.4)
    assert got is False and abs(dh) < 0.05
    d, g = _level_then_drop(True)
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4)[0] is True
    # a landing 2 m lower beyond the level part is a drop too
    d, g = _level_then_drop(False)
    low, _ = _plane_depth(0.0, cam_h=3.6, pitch_deg=20.0)
    d[:170] = low[:170]
    got, dh = drop_beyond(d, region, CAM.K, g, 50, 0.4)
    assert got is True and dh == pytest.approx(-2.0, abs=0.1)
    # no depth in the region: undetermined
    assert drop_beyond(np.full((H, W), np.nan, np.float32), region, CAM.K, g, 50, 0.4)[0] is None


def test_drop_beyond_does_not_read_a_textureless_panel_as_a_fall() -> None:
    # Missing depth above the level region: where the image there has texture (a lower floor
    # out of the depth range) it is a drop; where it is textureless (a balustrade panel, a plain
    # wall: stereo cannot match it at any distance) it says nothing (session 13).
    from assistant.detect.escalator import drop_beyond

    region = (280, 170, 360, 220)
    d, g = _level_then_drop(True)
    textured, plain = _band_images(3)
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, gray=textured, texture_std=3.0)[0] is True
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, gray=plain, texture_std=3.0)[0] is None
    # off (texture_std 0) or without an image: as before, the missing depth is a drop
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, gray=plain, texture_std=0.0)[0] is True
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, texture_std=3.0)[0] is True
    # the panel only over the band's left half: the textured right half still shows the fall
    half = textured.copy()
    half[:176, :320] = 120
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, gray=half, texture_std=3.0)[0] is True
    # a floor that goes on with valid depth is no drop whatever the texture
    d2, _ = _level_then_drop(False)
    got, dh = drop_beyond(d2, region, CAM.K, g, 50, 0.4, gray=plain, texture_std=3.0)
    assert got is False and abs(dh) < 0.05


def test_drop_beyond_rise_veto_reads_a_rising_band_as_undetermined() -> None:
    # Too little valid depth beyond the level region, and what little there is lies 0.5 m
    # higher (the edge of a balustrade panel): with rise_veto_m it is not a drop; lower or
    # level valid points keep the drop (session 13).
    from assistant.detect.escalator import drop_beyond

    region = (280, 170, 360, 220)
    d, g = _level_then_drop(True)
    higher, _ = _plane_depth(0.0, cam_h=1.1, pitch_deg=20.0)  # 0.5 m above the floor
    d[120:170, 300:305] = higher[120:170, 300:305]  # 2 of the band's 11 sampled columns
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4)[0] is True  # off: a drop
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, rise_veto_m=0.1)[0] is None
    assert drop_beyond(d, region, CAM.K, g, 50, 0.4, rise_veto_m=0.6)[0] is True
    lower, _ = _plane_depth(0.0, cam_h=2.6, pitch_deg=20.0)  # 1 m below: still a drop
    d2, _ = _level_then_drop(True)
    d2[120:170, 300:305] = lower[120:170, 300:305]
    assert drop_beyond(d2, region, CAM.K, g, 50, 0.4, rise_veto_m=0.1)[0] is True


def test_flight_slope_needs_the_share_of_valid_depth() -> None:
    # A box that has slid onto a textureless balustrade keeps a few valid points: with
    # min_valid its incline is undetermined instead of a line through those points.
    from assistant.detect.escalator import flight_slope

    depth, g = _plane_depth(0.6, pitch_deg=20.0)
    region = (270, 250, 370, 300)
    sparse = depth.copy()
    keep = np.zeros_like(sparse, bool)
    keep[250:300:4, 295:345:12] = True  # 5 of the 13 sampled columns
    sparse[~keep] = np.nan
    b, n = flight_slope(sparse, region, CAM.K, g)
    assert n >= 8 and b == pytest.approx(0.6, abs=0.05)  # off: measured from the few points
    b, n = flight_slope(sparse, region, CAM.K, g, min_valid=0.5)
    assert math.isnan(b) and n >= 8
    b, _ = flight_slope(depth, region, CAM.K, g, min_valid=0.5)  # fully valid: measured
    assert b == pytest.approx(0.6, abs=0.03)


def test_tracker_level_steps_ending_in_a_drop_are_a_down_flight() -> None:
    # The level steps at the top of a down escalator scroll up the image (moving away): no
    # incline, but the surface ends in a drop beyond them, so they are a down flight, moving.
    for drop, expect in ((True, "down"), (False, None)):
        depth, g = _level_then_drop(drop)
        tr = EscalatorTracker(TH, CAM)
        st = []
        for k in range(20):
            t = k / 15
            st = tr.update(frame(-30.0 * t), [candidate("none")], int(t * 1e9),
                           np.zeros(3), depth_m=depth, gravity_cam=g)
        assert st[0].flight == expect
        assert st[0].moving is (expect is not None)
        if expect:
            assert st[0].direction == "down" and st[0].motion == "away"
    # the drop test can be switched off
    depth, g = _level_then_drop(True)
    tr = EscalatorTracker(dataclasses.replace(TH, drop_flights=False), CAM)
    for k in range(20):
        st = tr.update(frame(-2.0 * k), [candidate("none")], int(k / 15 * 1e9), np.zeros(3),
                       depth_m=depth, gravity_cam=g)
    assert st[0].flight is None and not st[0].moving


def test_tracker_keeps_a_tested_region_without_candidates_while_it_is_a_flight() -> None:
    # The candidate is found on the first two frames only (Hough misses the far steps after):
    # the region is kept (moved with the walker's motion) and the steps are called moving.
    up_depth, g = _plane_depth(0.6, pitch_deg=10.0)
    # (the inclined plane would also start regions of its own, and the moving band motion
    # proposals: not the point here)
    th = dataclasses.replace(TH, keep_s=0.2, incline_candidates=False, motion_proposals=False)
    for propagate in (True, False):
        tr = EscalatorTracker(dataclasses.replace(th, propagate_regions=propagate), CAM)
        st = []
        for k in range(20):
            t = k / 15
            st = tr.update(frame(-30.0 * t), [candidate("none")] if k < 2 else [], int(t * 1e9),
                           np.zeros(3), depth_m=up_depth, gravity_cam=g)
        if propagate:
            assert st and st[0].moving and st[0].direction == "up"
        else:
            assert not st  # forgotten keep_s after the last candidate


# ---- session 4: motion proposals, static prediction, the steps' rise


def test_static_prediction_matches_the_residual_and_the_image_motion() -> None:
    from assistant.detect.escalator import WalkerMotion, static_prediction, static_residual_px

    pts = np.array([[100.0, 120.0], [300.0, 250.0]])
    M = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, -2.0]])
    pred = static_prediction(pts, WalkerMotion("affine", M=M))
    np.testing.assert_allclose(pred, pts + [3.0, -2.0])
    np.testing.assert_allclose(static_residual_px(pts, pred + [0.0, 1.5],
                                                  WalkerMotion("affine", M=M)), [1.5, 1.5])
    # rigid: a point at depth 4 m, the walker steps 0.1 m forward -> it moves away from the
    # principal point; no depth -> NaN
    depth = np.full((H, W), 4.0, np.float32)
    depth[:, :50] = np.nan
    rig = WalkerMotion("pnp", rvec=np.zeros((3, 1)), tvec=np.array([[0.0], [0.0], [-0.1]]))
    p = static_prediction(np.array([[420.0, 200.0], [10.0, 10.0]]), rig, CAM.K, depth)
    assert p[0, 0] == pytest.approx(320.0 + 100.0 * 4.0 / 3.9, abs=1e-6)
    assert np.isnan(p[1]).all()


def test_moving_regions_finds_a_cluster_of_corners_moving_against_the_static_scene() -> None:
    from assistant.detect.escalator import moving_regions

    rng = np.random.default_rng(3)
    static = np.column_stack([rng.uniform(0, W, 80), rng.uniform(0, H, 80)])
    steps = np.column_stack([rng.uniform(300, 340, 6), rng.uniform(150, 170, 6)])
    p0 = np.vstack([static, steps])
    pred = p0 + rng.normal(0, 0.05, p0.shape)  # the walker's motion removed
    p1 = pred.copy()
    p1[80:, 1] -= 1.5  # the steps rise 1.5 px in the image: moving away
    depth = np.full((H, W), 4.0, np.float32)
    got = moving_regions(p0, p1, pred, TH, W, H, depth_prev=depth)
    assert len(got) == 1
    u0, v0, u1, v1 = got[0]
    assert u0 <= 300 and u1 >= 340 and v0 <= 160 <= v1
    # too few moving corners, or corners on a depth edge, are no proposal
    few = p1.copy()
    few[82:, 1] = pred[82:, 1]
    assert moving_regions(p0, few, pred, TH, W, H, depth_prev=depth) == []
    edge = depth.copy()
    edge[140:180, 290:350] = rng.uniform(3.0, 6.0, (40, 60))
    assert moving_regions(p0, p1, pred, TH, W, H, depth_prev=edge) == []
    # one cluster each way when half the steps move the other way (two regions at most)
    mixed = p1.copy()
    mixed[83:, 1] += 3.0
    assert len(moving_regions(p0, mixed, pred, TH, W, H, depth_prev=depth)) == 2
    # a residual that is small next to the parallax it corrects (a near point) does not move
    far = pred.copy()
    far[80:] = p0[80:] + [0.0, 20.0]
    assert moving_regions(p0, far + [0.0, -1.5] * (np.arange(len(p0)) >= 80)[:, None], far,
                          TH, W, H, depth_prev=depth) == []


def test_step_rise_measures_the_steps_rise_in_the_gravity_frame() -> None:
    from assistant.detect.escalator import WalkerMotion, step_rise

    # camera looking horizontally (gravity = +y), static walker; the steps rise 5 cm
    pts = np.array([[300.0 + 10 * i, 250.0 + 3 * i] for i in range(8)])
    d0 = np.full((H, W), 4.0, np.float32)
    rest = WalkerMotion("pnp", rvec=np.zeros((3, 1)), tvec=np.zeros((3, 1)))
    X = np.column_stack([(pts[:, 0] - CAM.cx) / CAM.fx * 4.0, (pts[:, 1] - CAM.cy) / CAM.fy * 4.0,
                         np.full(8, 4.0)])
    X1 = X - [0.0, 0.05, 0.0]  # 5 cm up (camera y points down)
    p1 = np.column_stack([CAM.fx * X1[:, 0] / X1[:, 2] + CAM.cx,
                          CAM.fy * X1[:, 1] / X1[:, 2] + CAM.cy])
    rise, n = step_rise(pts, p1, rest, CAM.K, d0, d0, np.array([0.0, 9.81, 0.0]))
    assert n == 8 and rise == pytest.approx(0.05, abs=0.01)
    # fixed steps: no rise; without a rigid motion: undetermined
    assert abs(step_rise(pts, pts, rest, CAM.K, d0, d0, np.array([0.0, 1.0, 0.0]))[0]) < 1e-9
    assert math.isnan(step_rise(pts, pts, WalkerMotion("none"), CAM.K, d0, d0,
                                np.array([0.0, 1.0, 0.0]))[0])


def test_tracker_withdraws_a_direction_the_steps_rise_contradicts() -> None:
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    def state(rise_mps: float, check: bool):
        th = dataclasses.replace(TH, rise_check=check)
        tr = EscalatorTracker(th, CAM)
        t = RegionTrack(0, (250, 150, 400, 200), 0)
        rng = np.random.default_rng(0)
        # steps rising in the image (moving away) on a region inclined like a down flight
        t.rates = deque((k, -12.0 + rng.normal(0, 1.0), float("nan"),
                         rise_mps + rng.normal(0, 0.05), float("nan"), float("nan"), 0.0)
                        for k in range(10))
        t.slopes = deque((k, -0.6, "down") for k in range(10))
        return tr._state(t, None)

    assert state(-0.3, True).moving and state(-0.3, True).direction == "down"  # sinking: agrees
    assert not state(0.3, True).moving  # rising steps are no down escalator
    assert state(0.3, False).moving  # the check off: the flight class alone decides
    assert state(0.0, True).moving  # level steps: no evidence either way


def test_tracker_motion_proposals_start_a_region_on_moving_steps() -> None:
    # a static textured scene at 4 m with a band of stripes scrolling up the image, no candidate
    th = dataclasses.replace(TH, motion_proposals=True, proposal_every=1)
    tr = EscalatorTracker(th, CAM)
    base = (_texture(1, H, W) * 0.8).astype(np.uint8)
    band = _texture(2, 400, 80)
    depth = np.full((H, W), 4.0, np.float32)
    grav = np.array([0.0, 1.0, 0.0])
    seen = []
    for k in range(6):
        img = base.copy()
        img[150:230, 280:360] = np.roll(band, -2 * k, axis=0)[:80].astype(np.uint8)
        tr.update(img, [], 1_000_000_000 + k * 66_666_667, np.zeros(3), depth_m=depth,
                  gravity_cam=grav)
        seen += tr.proposals
    assert seen, "no region proposed on the moving band"
    assert all(r[0] < 360 and r[2] > 280 and r[1] < 230 and r[3] > 150 for r in seen)


def test_step_displacement_measures_the_steps_own_3d_motion() -> None:
    """Steps of a down escalator seen from its top move away and down along a 30 deg incline,
    almost along the line of sight; the walker steps 3 cm forward meanwhile. The static
    prediction removes the walker's step; what is left is the steps' own motion."""
    from assistant.detect.escalator import WalkerMotion, incline_velocity, step_displacement

    grav = np.array([0.0, 9.81, 0.0])  # camera level: up is -y, horizontal forward is +z
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-0.5, 0.5, 12), rng.uniform(0.8, 1.4, 12),
                         rng.uniform(3.0, 5.0, 12)])
    a = math.radians(30.0)
    own = 0.04 * np.array([0.0, math.sin(a), math.cos(a)])  # 4 cm away and down the incline
    walker = np.array([0.0, 0.0, 0.03])  # the walker 3 cm forward: points come 3 cm nearer
    X1 = X + own - walker

    def project(P: np.ndarray) -> np.ndarray:
        return np.column_stack([CAM.fx * P[:, 0] / P[:, 2] + CAM.cx,
                                CAM.fy * P[:, 1] / P[:, 2] + CAM.cy])

    def depth_of(P: np.ndarray) -> np.ndarray:
        d = np.full((H, W), np.nan, np.float32)
        uv = np.rint(project(P)).astype(int)
        for (u, v), z in zip(uv, P[:, 2], strict=True):
            d[v - 1:v + 2, u - 1:u + 2] = z
        return d

    p0 = np.rint(project(X)).astype(float)  # on the depth pixels' centres
    X = np.column_stack([(p0[:, 0] - CAM.cx) / CAM.fx * X[:, 2],
                         (p0[:, 1] - CAM.cy) / CAM.fy * X[:, 2], X[:, 2]])
    X1 = X + own - walker
    p1 = project(X1)
    d0, d1 = depth_of(X), depth_of(X1)
    motion = WalkerMotion("pnp", rvec=np.zeros((3, 1)), tvec=-walker.reshape(3, 1))
    d = step_displacement(p0, p1, motion, CAM.K, d0, d1, grav)
    assert d.n == 12
    assert d.away_m == pytest.approx(0.04 * math.cos(a), abs=0.006)
    assert d.rise_m == pytest.approx(-0.04 * math.sin(a), abs=0.006)
    # along the down flight's incline (slope -tan 30): the full 4 cm, away (+)
    v = incline_velocity(np.array([d.away_m]), np.array([d.rise_m]), -math.tan(a))
    assert v[0] == pytest.approx(0.04, abs=0.006)
    # fixed steps: the walker's own step is all the image motion, nothing is left
    fixed = step_displacement(p0, project(X - walker), motion, CAM.K, d0, depth_of(X - walker),
                              grav)
    assert abs(fixed.away_m) < 0.006 and abs(fixed.rise_m) < 0.006
    # without a rigid walker motion there is nothing to compare with
    assert math.isnan(step_displacement(p0, p1, WalkerMotion("none"), CAM.K, d0, d1, grav).away_m)


def test_incline_velocity_projects_on_the_flight() -> None:
    from assistant.detect.escalator import incline_velocity

    b = math.tan(math.radians(30.0))
    # an up escalator moving away: away cos 30, rise sin 30 -> +1 along the up flight
    assert incline_velocity(np.array([math.cos(math.radians(30.0))]),
                            np.array([0.5]), b)[0] == pytest.approx(1.0)
    # level steps: only the away part counts; NaN slope is level
    assert incline_velocity(np.array([0.4]), np.array([0.3]), float("nan"))[0] == \
        pytest.approx(0.4)


def test_tracker_3d_evidence_calls_steps_moving_along_the_line_of_sight() -> None:
    """A down flight whose steps move away along the line of sight: eq. 4 sees no vertical
    image motion, the 3D test sees them moving down the incline (and nothing on fixed steps)."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    def state(speed_mps: float, on: bool, walker_mps: float = 0.0):
        th = dataclasses.replace(TH, motion3d=on)
        tr = EscalatorTracker(th, CAM)
        t = RegionTrack(0, (250, 150, 400, 200), 0)
        rng = np.random.default_rng(1)
        a = math.radians(30.0)
        rise = [-speed_mps * math.sin(a) + rng.normal(0, 0.08) for _ in range(10)]
        t.rates = deque((k, rng.normal(0, 2.0), float("nan"), rise[k],
                         speed_mps * math.cos(a) + rng.normal(0, 0.15), rise[k], walker_mps)
                        for k in range(10))
        t.slopes = deque((k, -math.tan(a), "down") for k in range(10))
        return tr._state(t, None)

    assert not state(0.5, False).moving  # eq. 4 alone: the image-vertical rate is ~0
    s = state(0.5, True)
    assert s.moving and s.direction == "down" and s.motion == "away"
    assert not state(0.0, True).moving  # fixed steps: noise only
    assert state(-0.4, True).direction == "up"  # coming towards the walker up the incline
    # walking at 1.2 m/s the 3D residual is too uncertain for 0.4 m/s: eq. 4 must decide
    assert not state(0.4, True, walker_mps=1.2).moving


def test_tracker_measures_unknown_regions_but_never_calls_them_moving() -> None:
    """A level region (no flight) whose texture scrolls: with ``measure_unknown`` its rates are
    gathered (ready for when it turns out a flight), but without a class it is no escalator."""
    flat_depth, g = _plane_depth(0.0, pitch_deg=10.0)
    for measure in (True, False):
        tr = EscalatorTracker(dataclasses.replace(TH, measure_unknown=measure), CAM)
        st = []
        for k in range(20):
            t = k / 15
            st = tr.update(frame(-30.0 * t), [candidate("none")], int(t * 1e9),
                           np.zeros(3), depth_m=flat_depth, gravity_cam=g)
        assert st[0].flight is None and not st[0].moving
        assert (st[0].n_pairs > 0) is measure


def _kerb_walked_towards(monkeypatch: pytest.MonkeyPatch, th: EscalatorThresholds,
                         n_measured: int, measured_tz_m: float, prior_inliers: int):
    """The last state of a static kerb (a level surface ending in a drop: a "down flight")
    drifting down the image for 20 frames, as when walked towards, with the walker's motion
    faked: the first ``n_measured`` fits measured (PnP, ``measured_tz_m`` per frame along the
    optical axis), every later one the prior alone (``gyro_t`` on ``prior_inliers`` corners,
    zero translation). No history pairs: the fake counts one fit per live pair."""
    import assistant.track.escalator_tracker as et
    from assistant.detect.escalator import WalkerMotion

    depth, g = _level_then_drop(True)
    calls = {"n": 0}

    def fake(bg_prev: np.ndarray, bg_cur: np.ndarray, th: EscalatorThresholds,
             **kw: object) -> WalkerMotion:
        calls["n"] += 1
        if calls["n"] <= n_measured:
            return WalkerMotion("pnp", np.zeros((3, 1)),
                                np.array([[0.0], [0.0], [measured_tz_m]]), n_inliers=40)
        return WalkerMotion("gyro_t", np.zeros((3, 1)), np.zeros((3, 1)),
                            n_inliers=prior_inliers)

    monkeypatch.setattr(et, "walker_motion", fake)
    # (the synthetic band's 3D motion is not a floor's: the rise check is off here)
    tr = EscalatorTracker(dataclasses.replace(th, incline_candidates=False, rise_check=False,
                                              measure_history_pairs=0), CAM)
    st = []
    for k in range(20):
        t = k / 15
        st = tr.update(frame(20.0 * t), [candidate("none")], int(t * 1e9), np.zeros(3),
                       depth_m=depth, gravity_cam=g)
    return st[0]


def test_tracker_prior_only_translation_of_a_walking_walker_is_no_evidence(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Session 7 (mixed walk, 107.3 s): walking towards a kerb (a level surface ending in a
    # drop: a "down flight"), the static corners were too few for a measured translation, so
    # the walker's translation was the decaying prior; the static kerb then seemed to move
    # towards the walker, and the tracker called it an up escalator. Those frame pairs are no
    # evidence for a walker last measured walking; for one last measured standing they are.
    for walking, prior_max in ((True, TH.prior_evidence_max_m), (True, 10.0), (False, None)):
        th = TH if prior_max is None else dataclasses.replace(TH, prior_evidence_max_m=prior_max)
        # measured: walking 7 cm per frame, or standing
        st = _kerb_walked_towards(monkeypatch, th, 2, -0.07 if walking else 0.0, 2)
        assert st.flight == "down"
        if walking and prior_max == TH.prior_evidence_max_m:
            assert not st.moving
        else:  # the old behaviour (prior always evidence), or a walker standing: moving
            assert st.moving and st.direction == "up"


def test_tracker_prior_only_translation_of_a_never_measured_walker_is_no_evidence(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Session 16 (blind25 approach-down 450 walking): a fixed down flight's candidate lines
    # spanned the image, no static corner was left outside the flights' corridors, and from
    # the first frame pair on the walker's translation was the prior alone (zero): the fixed
    # flight was called an escalator going up. A walker never measured, or measured standing
    # too long ago, is not known to stand.
    # (measured standing pairs before the prior-alone ones, unmeasured evidence, max age s)
    # (one measured pair and one prior-alone pair within 0.1 s are two pairs, fewer than
    # eq. 4's min_window_frames)
    cases = ((0, False, 1.0, False), (0, True, 1.0, True), (1, False, 1e9, True),
             (1, False, 0.1, False), (1, True, 0.1, True))
    for n_measured, unmeasured, max_age, moves in cases:
        th = dataclasses.replace(TH, prior_evidence_unmeasured=unmeasured,
                                 prior_evidence_max_age_s=max_age)
        st = _kerb_walked_towards(monkeypatch, th, n_measured, 0.0, 0)
        assert st.flight == "down"
        assert st.moving is moves, (n_measured, unmeasured, max_age)
        if moves:
            assert st.direction == "up"


def test_beyond_heights_tells_a_down_top_from_an_up_foot() -> None:
    from assistant.detect.escalator import beyond_heights

    region = (280, 300, 360, 350)
    # the level floor ends; beyond it a landing 2 m lower (the incline falls away): points
    # lower than a drop, nothing higher than the floor
    d, g = _level_then_drop(False)
    low, _ = _plane_depth(0.0, cam_h=3.6, pitch_deg=20.0)
    d[:290] = low[:290]
    hi, n_low = beyond_heights(d, region, CAM.K, g, 0.4)
    assert hi < 0.1 and n_low > 50
    # beyond it a surface rising like an up flight (the foot of an up escalator): higher than a
    # handrail, nothing lower
    up, _ = _plane_depth(0.6, cam_h=1.6, pitch_deg=20.0)
    d2, _ = _level_then_drop(False)
    d2[:290] = up[:290]
    hi, n_low = beyond_heights(d2, region, CAM.K, g, 0.4)
    assert hi > 1.15 and n_low == 0
    # nothing valid beyond: undetermined height, no low point
    d3, _ = _level_then_drop(False)
    d3[:300] = np.nan
    hi, n_low = beyond_heights(d3, region, CAM.K, g, 0.4)
    assert math.isnan(hi) and n_low == 0


def test_probe_corners_follow_the_static_scene_and_see_the_moving_band() -> None:
    from assistant.detect.escalator import WalkerMotion, probe_corners

    th = dataclasses.replace(TH, probe_corners=200)
    depth = np.full((H, W), 4.0, np.float32)
    still = WalkerMotion("pnp", np.zeros((3, 1)), np.zeros((3, 1)), n_inliers=50)
    p0, p1, pred = probe_corners(frame(0.0), frame(-2.0), still, th, CAM.K, depth)
    assert len(p0) > TH.background_corners  # denser than the static corners
    u0, v0, u1, v1 = STEPS
    inb = (p0[:, 0] > u0 + 8) & (p0[:, 0] < u1 - 8) & (p0[:, 1] > v0 + 8) & (p0[:, 1] < v1 - 8)
    out = (p0[:, 0] < u0 - 12) | (p0[:, 0] > u1 + 12)
    res = (p1 - pred)[:, 1]
    assert inb.sum() >= 3 and np.median(res[inb]) == pytest.approx(-2.0, abs=0.3)
    assert np.median(np.abs(res[out])) < 0.1
    # without a rigid motion there is nothing to predict from
    assert len(probe_corners(frame(0.0), frame(-2.0), WalkerMotion("none"), th, CAM.K,
                             depth)[0]) == 0


def _level_walk(beyond: str, speed_px: float, n: int = 24) -> list:
    """Tracker states for a level floor (1.6 m below a camera pitched 45 deg down) whose band
    of steps scrolls by ``speed_px`` per frame, no candidate, motion proposals with probe
    corners; beyond the floor (rows < 140) a landing 2 m lower ("low") or a surface rising like
    a flight ("up")."""
    th = dataclasses.replace(TH, motion_proposals=True, proposal_every=1, probe_corners=150)
    depth, g = _plane_depth(0.0, pitch_deg=45.0)
    other, _ = (_plane_depth(0.0, cam_h=3.6, pitch_deg=45.0) if beyond == "low"
                else _plane_depth(0.6, cam_h=1.6, pitch_deg=45.0))
    depth[:140] = other[:140]
    tr = EscalatorTracker(th, CAM)
    states = []
    for k in range(n):
        t = k / 15
        states = tr.update(frame(speed_px * k), [], int(1e9 + t * 1e9), np.zeros(3),
                           depth_m=depth, gravity_cam=g)
    return states


def test_tracker_level_steps_proposed_by_motion_with_a_drop_beyond_are_a_down_escalator() -> None:
    st = [s for s in _level_walk("low", -2.0) if s.moving]
    assert st and all(s.direction == "down" and s.motion == "away" for s in st)


def test_tracker_level_steps_proposed_by_motion_below_a_rising_flight_get_no_class() -> None:
    # the level entry of an up escalator looks the same, but beyond it something rises higher
    # than a handrail: no down class, so never a (wrong) down escalator
    assert not any(s.moving for s in _level_walk("up", -2.0))


def test_a_drop_with_something_higher_than_a_handrail_beyond_is_no_down_flight() -> None:
    from assistant.track.escalator_tracker import RegionTrack

    # a level floor 1.6 m below a camera pitched 20 deg down; the region's level surface ends
    # in a band without depth (a drop for drop_beyond); further up a wall 4 m away rises
    # higher than a handrail above the floor (the foot of an up escalator: its incline and
    # balustrades rise beyond the level entry)
    depth, g = _plane_depth(0.0, pitch_deg=20.0)
    depth[250:300] = np.nan
    p = math.radians(20.0)
    fh = np.array([0.0, -math.sin(p), math.cos(p)])
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    ray = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], axis=-1)
    wall = (4.0 / (ray @ fh)).astype(np.float32)
    depth[:250] = wall[:250]
    region = (280, 300, 360, 350)
    for veto, expect in ((True, None), (False, "down")):
        tr = EscalatorTracker(dataclasses.replace(TH, drop_handrail_veto=veto), CAM)
        t = RegionTrack(0, region, 0)
        for k in range(4):
            tr._measure_surface(t, depth, CAM.K, g, k * 66_666_667)
        assert sum(d for _, d, _ in t.drops) == 4  # drop_beyond sees a drop every frame
        assert tr._flight_of(t) == expect


def test_tracker_second_opinion_only_for_moving_regions() -> None:
    """The Farnebäck second opinion cannot change a verdict without flow_veto: with use_flow
    it is computed (and reported) for regions called moving only; the verdicts are the same
    either way, and without use_flow (the default) it is not computed at all."""
    flow = dataclasses.replace(TH, use_flow=True)
    fixed = _run(0.0, "up", sway_px=4.0, th=flow)
    assert all(not st[0].moving and not math.isfinite(st[0].flow_px_s) for _, st in fixed if st)
    moving = _run(-30.0, "up", sway_px=3.0, th=flow)
    assert math.isfinite(moving[-1][1][0].flow_px_s) and moving[-1][1][0].moving
    plain = _run(-30.0, "up", sway_px=3.0, th=dataclasses.replace(TH, use_flow=False))
    assert [repr([(x.moving, x.direction, x.rate_px_s) for x in st]) for _, st in plain] == \
        [repr([(x.moving, x.direction, x.rate_px_s) for x in st]) for _, st in moving]
    assert not any(math.isfinite(x.flow_px_s) for _, st in plain for x in st)
    th = dataclasses.replace(TH, use_flow=True, flow_veto=True)
    tr = EscalatorTracker(th, CAM)
    for k in range(8):
        st = tr.update(frame(0.0), [candidate("up")], int(k / 15 * 1e9))
    assert math.isfinite(st[0].flow_px_s)  # with the veto it is computed for every region


# ---------------------------------------------------------------------------------------------
# The flight class of a level entry from the structure beside and beyond it (rail_class)
# ---------------------------------------------------------------------------------------------

def _entry_scene(kind: str, edge_m: float = 5.0, pitch_deg: float = 20.0) -> tuple:
    """Depth of a level floor 1.6 m below a camera pitched ``pitch_deg`` down, ray-cast, with:

    * "down": the top of a down escalator: 1.2 m wide steps level up to ``edge_m`` ahead,
      balustrades (opaque, 0.95 m high, at 0.6 m either side) level beside them from 1 m ahead,
      then the steps, the balustrades and everything beyond fall away at 30 deg (a floor 4 m
      lower beyond);
    * "up": the foot of an up escalator: the same, but beyond ``edge_m`` the steps and the
      balustrades rise at 30 deg;
    * "bare": as "down" without the balustrades;
    * "floor": the floor goes on (no balustrade);
    * "gallery": the floor ends at ``edge_m`` in a 1 m drop behind a 1 m railing across the
      view (no balustrade beside the floor);
    * "hidden": the top of a down escalator whose fall is not seen: as "down", but the
      balustrades beyond ``edge_m`` (glass) and the lower floor (beyond the depth range) give
      no depth; galleries level with the walker's floor go on beside the escalator (|x| 0.7-3
      m) to 3 m beyond the edge; "hidden1": the same with the balustrade at x = -0.6 only;
      "hidden_near": the same with the galleries ending at the edge (the view beyond ends
      within a flat entry); "hidden_far": "hidden" with the far side of the void, level with
      the walker's floor, 2-4 m beyond the edge straight ahead (seen over the fall);
    * "hidden_up": the foot of an up escalator whose incline and balustrades beyond
      ``edge_m`` give no depth (textureless panels, a stereo failure), the galleries as in
      "hidden": nothing beyond rises above a handrail because the rise is not seen.

    Returns (depth (H, W) float32, gravity (3,), the image box of the level steps 0.3-1.0 m
    before ``edge_m``).
    """
    p = math.radians(pitch_deg)
    g = np.array([0.0, math.cos(p), math.sin(p)])
    fh = np.array([0.0, -math.sin(p), math.cos(p)])
    side = np.array([1.0, 0.0, 0.0])
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    ray = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], axis=-1)
    rx, ry, rz = ray @ side, ray @ fh, -(ray @ g)  # lateral, forward, up per unit depth
    t30 = math.tan(math.radians(30.0))
    hidden = kind.startswith("hidden")
    sgn = {"down": -1.0, "up": 1.0, "bare": -1.0}.get(
        "up" if kind == "hidden_up" else "down" if hidden else kind, 0.0)
    best = np.full((H, W), np.inf)

    def take(t: np.ndarray, ok: np.ndarray) -> None:
        ok = ok & np.isfinite(t) & (t > 0)
        best[ok] = np.minimum(best[ok], t[ok])

    def ground(y: np.ndarray) -> np.ndarray:  # height of the steps' surface at y
        return -1.6 + sgn * t30 * np.maximum(y - edge_m, 0.0)

    with np.errstate(divide="ignore", invalid="ignore"):
        # the walker's floor (all of it up to the edge; for "floor" everywhere)
        t = -1.6 / rz
        lim = np.inf if kind == "floor" else edge_m
        take(t, ry * t < lim)
        if kind in ("up", "down", "bare") or hidden:
            # the inclined steps between the balustrades: h = -1.6 + sgn t30 (y - edge)
            t = (-1.6 - sgn * t30 * edge_m) / (rz - sgn * t30 * ry)
            take(t, (ry * t >= edge_m) & (np.abs(rx * t) < 0.6) & (ry * t < edge_m + 8.0)
                 & (kind != "hidden_up"))
            rails = {"bare": (), "hidden1": (-0.6,)}.get(kind, (-0.6, 0.6))
            for x0 in rails:  # balustrades: planes x = +-0.6
                t = x0 / rx
                y, h = ry * t, rz * t
                take(t, (y > 1.0) & (y < (edge_m if hidden else edge_m + 8.0))
                     & (h <= ground(y) + 0.95) & (h >= ground(y) - 0.3))
        if hidden:
            # the galleries beside the escalator, level with the walker's floor
            t = -1.6 / rz
            y_end = edge_m if kind == "hidden_near" else edge_m + 3.0
            take(t, (ry * t < y_end) & (np.abs(rx * t) > 0.7) & (np.abs(rx * t) < 3.0))
            if kind == "hidden_far":  # the far side of the void, straight ahead
                take(t, (ry * t >= edge_m + 2.0) & (ry * t < edge_m + 4.0)
                     & (np.abs(rx * t) < 3.0))
        if kind in ("down", "gallery", "bare"):
            t = (-5.6 if kind == "down" else -2.6) / rz  # the lower floor beyond
            take(t, ry * t >= edge_m)
        if kind == "gallery":
            t = edge_m / ry  # the railing across the view at the edge, 1 m high
            take(t, (rz * t >= -1.6) & (rz * t <= -0.6))
    depth = np.where(np.isfinite(best) & (best < 20.0), best, np.nan).astype(np.float32)
    # the box of the level steps 0.3-1.0 m before the edge, |x| < 0.4
    pts = np.array([[x, y, -1.6] for x in (-0.4, 0.4) for y in (edge_m - 1.0, edge_m - 0.3)])
    cam = pts[:, 0:1] * side + pts[:, 2:3] * (-g) + pts[:, 1:2] * fh
    uv = cam[:, :2] / cam[:, 2:3] * [CAM.fx, CAM.fy] + [CAM.cx, CAM.cy]
    box = (int(uv[:, 0].min()), int(uv[:, 1].min()), int(uv[:, 0].max()), int(uv[:, 1].max()))
    return depth, g, box


@pytest.mark.parametrize("kind,expect", [("down", "down"), ("up", "up"), ("floor", None),
                                         ("gallery", None), ("bare", None)])
def test_rail_class_tells_a_down_top_from_an_up_foot_by_the_balustrades(kind: str,
                                                                         expect: str | None
                                                                         ) -> None:
    from assistant.detect.escalator import height_grid, rail_class

    depth, g, box = _entry_scene(kind)
    grid = height_grid(depth, CAM.K, g)
    assert grid is not None
    rc = rail_class(grid, box, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low, TH.rail_entry_m)
    assert rc.flight == expect
    assert abs(rc.floor_dh_m) < 0.05  # the steps are level with the walker's floor
    if kind == "bare":  # the same fall beyond, but no balustrade beside the steps
        assert rc.n_low >= TH.beyond_min_low and rc.n_side == 0


def test_rail_class_hidden_fall_takes_a_down_top_whose_fall_is_not_seen() -> None:
    """The top of a down escalator seen from 5 m whose fall is hidden (glass balustrades
    beyond the entry, the lower floor beyond the depth range): no point lower than a drop, so
    no class; with ``hidden_fall`` it is "down" (``fall_seen`` False) when nothing beyond
    rises above a handrail, the view reaches past a flat entry and balustrades stand on both
    sides. A floor with one balustrade beside it, or a view that ends at the entry, is not;
    a seen rise (the foot of an up escalator) stays "up"."""
    from assistant.detect.escalator import height_grid, rail_class

    def rc(kind: str, hidden: bool):
        depth, g, box = _entry_scene(kind)
        grid = height_grid(depth, CAM.K, g)
        assert grid is not None
        return rail_class(grid, box, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low,
                          TH.rail_entry_m, hidden_fall=hidden)

    off = rc("hidden", False)
    assert off.flight is None and off.n_low < TH.beyond_min_low and off.n_high == 0
    on = rc("hidden", True)
    assert on.flight == "down" and not on.fall_seen
    assert on.seen_m >= TH.rail_entry_m
    assert min(on.n_left, on.n_right) >= TH.beyond_min_low
    one = rc("hidden1", True)  # a balustrade on one side only
    assert one.flight is None and min(one.n_left, one.n_right) < TH.beyond_min_low
    assert one.n_side >= TH.beyond_min_low  # enough for the classes that see the fall
    near = rc("hidden_near", True)  # the view ends within a flat entry
    assert near.flight is None and near.seen_m < TH.rail_entry_m
    assert rc("down", True).flight == "down" and rc("down", True).fall_seen
    assert rc("up", True).flight == "up"


def test_rail_class_hidden_lateral_needs_the_belt_beyond_the_entry_seen() -> None:
    """``hidden_lateral`` (ours, session 14): nothing higher than a handrail beyond a level
    entry is evidence of a hidden down top only where an up escalator's incline would rise,
    straight on beyond the entry in the region's own lateral band, is seen past a flat entry.
    The foot of an up escalator whose incline gives no depth, with galleries beside it, is
    "down" without it (the wrong direction) and unclassed with it; a down top whose band is
    unseen (the fall hidden, nothing beyond) waits; one seen over its fall stays "down"."""
    from assistant.detect.escalator import height_grid, rail_class

    def rc(kind: str, lateral: bool):
        depth, g, box = _entry_scene(kind)
        grid = height_grid(depth, CAM.K, g)
        assert grid is not None
        return rail_class(grid, box, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low,
                          TH.rail_entry_m, hidden_fall=True, hidden_lateral=lateral)

    assert rc("hidden_up", False).flight == "down"  # the failure this guards against
    up = rc("hidden_up", True)
    assert up.flight is None and up.n_high == 0
    assert rc("hidden", True).flight is None
    far = rc("hidden_far", True)
    assert far.flight == "down" and not far.fall_seen
    assert rc("hidden_far", False).flight == "down"
    assert rc("down", True).flight == "down" and rc("down", True).fall_seen
    assert rc("up", True).flight == "up"


def test_rail_class_up_near_side_takes_the_balustrade_beside_the_entry_not_its_rise() -> None:
    """A box over an up escalator's foot whose far part reaches the first rising steps (a
    tread-line box taller than the flat entry): beside its far distances the balustrade already
    rises above a handrail's height, which the side test takes for a wall, so no class; with
    ``up_near_side`` the balustrade beside its near half (level) gives "up". The down top, the
    floor, the gallery and the bare fall keep their classes."""
    from assistant.detect.escalator import height_grid, rail_class

    depth, g, box = _entry_scene("up")
    grid = height_grid(depth, CAM.K, g)
    assert grid is not None
    tall = (box[0], box[1] - 50, box[2], box[3])  # reaches ~0.4 m up the incline

    def rc(b: tuple, near: bool, gr=grid):
        return rail_class(gr, b, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low,
                          TH.rail_entry_m, up_near_side=near)

    off = rc(tall, False)
    assert off.flight is None and off.n_high >= TH.beyond_min_low and off.n_side == 0
    on = rc(tall, True)
    assert on.flight == "up" and on.n_side >= TH.beyond_min_low
    assert rc(box, True).flight == "up"
    for kind, expect in (("down", "down"), ("floor", None), ("gallery", None), ("bare", None)):
        d2, g2, b2 = _entry_scene(kind)
        gr2 = height_grid(d2, CAM.K, g2)
        assert gr2 is not None
        assert rc(b2, True, gr2).flight == expect


def level_steps_rates(away_mps: float, seed: int):
    """Ten frame pairs of a region's rates (``RegionTrack.rates``): eq. 4 about -15 px/s (the
    steps move up the image, away from the walker), no rise or sinking, their 3D away rate
    ``away_mps`` (noisy), the walker at 1.2 m/s."""
    from collections import deque

    rng = np.random.default_rng(seed)
    return deque((k, -15.0 + rng.normal(0, 1.5), float("nan"), rng.normal(0, 0.05),
                  away_mps + rng.normal(0, 0.15), rng.normal(0, 0.05), 1.2)
                 for k in range(10))


def test_tracker_hidden_fall_class_needs_3d_motion_and_no_rise_beyond() -> None:
    """A region classed "down" by rail_class without the fall seen (a tread-line region that
    a Hough candidate has joined since: the tread lines' own confirmation no longer applies)
    is called moving only when its steps' 3D velocity along the level flight confirms eq. 4
    (static floors and steps moving towards the walker are not), and its class goes once a
    kept frame saw a point beyond it higher than a handrail (an up escalator's incline)."""
    from collections import deque

    from assistant.track.escalator_tracker import RailLook, RegionTrack

    def state(away_mps: float, on: bool = True, high: int = 0):
        th = dataclasses.replace(TH, rail_flights=True, rail_hidden_fall=on)
        tr = EscalatorTracker(th, CAM)
        t = RegionTrack(0, (250, 150, 400, 200), 0, from_treads=False)
        t.rates = level_steps_rates(away_mps, seed=3)
        t.slopes = deque((k, 0.0, None) for k in range(10))
        t.rails = deque(RailLook(k, "down", False, high if k == 3 else 0) for k in range(10))
        return tr._state(t, None)

    assert state(0.45, on=False).flight is None  # the setting off: such frames do not count
    s = state(0.45)
    assert s.flight == "down" and s.moving and s.direction == "down"
    assert not state(0.0).moving  # a static floor: eq. 4 alone does not call it
    assert not state(-0.45).moving  # 3D towards, eq. 4 away
    assert state(0.45, high=3).flight is None  # a rise beyond seen once: no down top


def test_rail_class_needs_the_level_to_end_and_the_region_level_with_the_floor() -> None:
    from assistant.detect.escalator import height_grid, rail_class

    # a floor region 3 m before the top of a down escalator: the same structure beyond, but
    # its floor goes on further than an escalator's flat entry
    depth, g, box = _entry_scene("down", edge_m=6.0)
    _, _, near = _entry_scene("down", edge_m=3.5)
    grid = height_grid(depth, CAM.K, g)
    assert grid is not None
    rc = rail_class(grid, near, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low,
                    TH.rail_entry_m)
    assert rc.flight is None and rc.level_m > TH.rail_entry_m
    # a region raised above the walker's floor (the first treads of an up escalator seen from
    # close by): the floor below it is lower, no class
    up = depth.copy()
    u0, v0, u1, v1 = box
    raised, _ = _plane_depth(0.0, cam_h=1.1, pitch_deg=20.0)
    up[v0:v1, u0:u1] = raised[v0:v1, u0:u1]
    rc = rail_class(height_grid(up, CAM.K, g), box, TH.drop_m, TH.handrail_max_m,
                    TH.beyond_min_low, TH.rail_entry_m)
    assert rc.flight is None and rc.floor_dh_m < -TH.drop_m


def test_tracker_rail_flights_give_a_level_entry_its_class() -> None:
    from assistant.track.escalator_tracker import RegionTrack

    for kind in ("down", "up"):
        depth, g, box = _entry_scene(kind)
        for on, up in ((False, False), (True, False), (True, True)):
            tr = EscalatorTracker(dataclasses.replace(TH, rail_flights=on, rail_up=up), CAM)
            t = RegionTrack(0, box, 0)
            tr._measure_surface(t, depth, CAM.K, g, 0)
            want = kind if on and (kind == "down" or up) else None
            assert tr._flight_of(t) == want, (kind, on, up)


def test_tracker_rail_up_treads_gives_up_to_tread_line_regions_only() -> None:
    """With rail_up_treads (rail_up off) a level up entry gets "up" from rail_class only when a
    tread-line box was placed on the region (on_treads); a region without tread lines (a
    floor beside the escalator, a Hough candidate) does not; "down" is not affected."""
    from assistant.track.escalator_tracker import RegionTrack

    th = dataclasses.replace(TH, rail_flights=True, rail_up=False, rail_up_treads=True)
    for kind in ("up", "down"):
        depth, g, box = _entry_scene(kind)
        for on_treads in (False, True):
            tr = EscalatorTracker(th, CAM)
            t = RegionTrack(0, box, 0, on_treads=on_treads)
            tr._measure_surface(t, depth, CAM.K, g, 0)
            want = kind if (kind == "down" or on_treads) else None
            assert tr._flight_of(t) == want, (kind, on_treads)


def test_a_region_carried_out_of_the_image_is_forgotten_not_kept_as_a_sliver() -> None:
    # The candidate is seen on the first two frames; then the walker's head lifts the whole
    # scene up by 16 px per frame and the tested region is carried across the image's top
    # border. Its box is clipped there: without min_inside_frac it lives on as a sliver a few
    # pixels tall (fresh2 approach-up 34 and 35: fixed flights called escalators on such
    # slivers); with it, it is forgotten once less than that share of a region's height is left.
    th = dataclasses.replace(TH, keep_s=2.0, incline_candidates=False, motion_proposals=False)
    s = math.hypot(W, H) / math.hypot(640, 480)
    for frac in (0.0, 0.25):
        tr = EscalatorTracker(dataclasses.replace(th, min_inside_frac=frac), CAM)
        heights = []
        for k in range(16):
            tr.update(frame(0.0, ego=(0.0, -16.0 * k)), [candidate("up")] if k < 2 else [],
                      int(k / 15 * 1e9), np.zeros(3))
            heights.append([t.region[3] - t.region[1] for t in tr.tracks])
        assert heights[1] and heights[1][0] >= TH.region_h_px * s - 2  # the candidate's box
        if frac == 0.0:
            assert tr.tracks and min(heights[-1]) < 0.25 * TH.region_h_px * s  # a sliver
            assert tr.tracks[0].region[1] == 0
        else:
            assert not tr.tracks  # forgotten
            assert all(h >= frac * TH.region_h_px * s for hs in heights for h in hs)


def test_tread_regions_on_level_steps_are_confirmed_by_their_3d_velocity() -> None:
    """The flat steps at a down escalator's top move away horizontally and do not sink: a
    tread-line region whose class comes from a drop beyond it cannot pass the rise
    confirmation; with ``tread_level_confirm_3d`` its steps' 3D velocity along the level
    flight confirms it (and fixed steps, or steps moving the other way, do not)."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    def state(away_mps: float, on: bool, inclined: bool = False):
        th = dataclasses.replace(TH, tread_rise_confirm=True, tread_level_confirm_3d=on)
        tr = EscalatorTracker(th, CAM)
        t = RegionTrack(0, (250, 150, 400, 200), 0, from_treads=True)
        t.rates = level_steps_rates(away_mps, seed=2)
        if inclined:
            t.slopes = deque((k, -0.6, "down") for k in range(10))
        else:
            t.slopes = deque((k, 0.0, None) for k in range(10))
            t.drops = deque((k, True, False) for k in range(10))  # level, a drop beyond: "down"
        return tr._state(t, None)

    assert state(0.45, False).flight == "down"
    assert not state(0.45, False).moving  # the rise confirmation: level steps do not sink
    s = state(0.45, True)
    assert s.moving and s.direction == "down" and s.motion == "away"
    assert not state(0.0, True).moving  # fixed level steps: their 3D velocity is noise
    assert not state(-0.45, True).moving  # 3D says towards, eq. 4 away: not confirmed
    # a region inclined like a flight still needs its steps to sink
    assert not state(0.45, True, inclined=True).moving


def test_rail_descending_gives_a_box_over_the_level_top_and_the_incline_edge_its_class() -> None:
    """A box over the level top steps of a down escalator and the first of its falling incline
    measures about 17 deg: neither level (12) nor a flight (18). Only with ``rail_descending``
    does rail_class look at it (as the drop test does with ``drop_descending``); the same box
    at the foot of an up escalator gets no class either way."""
    from assistant.detect.escalator import flight_slope
    from assistant.track.escalator_tracker import RegionTrack

    for kind, want in (("down", "down"), ("up", None)):
        depth, g, (u0, v0, u1, v1) = _entry_scene(kind)
        box = (u0, v0 - 10, u1, v1 - 10)  # moved up the image, over the edge of the incline
        b = flight_slope(depth, box, CAM.K, g)[0]
        if kind == "down":
            assert math.tan(math.radians(TH.level_max_deg)) < -b \
                < math.tan(math.radians(TH.incline_min_deg)), b
        for on in (False, True):
            tr = EscalatorTracker(dataclasses.replace(TH, rail_flights=True, rail_descending=on),
                                  CAM)
            t = RegionTrack(0, box, 0)
            tr._measure_surface(t, depth, CAM.K, g, 0)
            assert tr._flight_of(t) == (want if on else None), (kind, on)


@pytest.mark.parametrize("n", [1, 2, 3, 8, 51, 250])
def test_median1d_and_percentiles1d_give_numpys_values(n: int) -> None:
    """The tracker's small-array order statistics are ``np.median`` / ``np.percentile``
    exactly (the same bits, odd and even sizes, ties, float32 kept float32)."""
    from assistant.detect.escalator import median1d, percentiles1d

    rng = np.random.default_rng(n)
    for a in (rng.normal(size=n), np.round(rng.normal(size=n), 1),
              rng.normal(size=n).astype(np.float32)):
        assert median1d(a) == float(np.median(a))
        if a.dtype == np.float64:
            qs = (10.0, 90.0, 0.0, 50.0, 100.0, 37.5)
            assert percentiles1d(a, qs) == tuple(float(x) for x in np.percentile(a, qs))
    assert median1d(np.array([3.0, 1.0])) == 2.0  # the two middle values' mean
    # a NaN gives NaN, as np.median (eq. 4's static predictions without depth are NaN rows)
    a = rng.normal(size=n)
    a[n // 2] = np.nan
    assert np.isnan(median1d(a)) and np.isnan(np.median(a))


def test_surface_measurements_with_a_frames_rays_are_those_without() -> None:
    """flight_slope / drop_beyond given the frame's rays (made once per frame by the tracker)
    measure what they measure when they make them themselves; invalid gravity gives no rays."""
    from assistant.detect.escalator import drop_beyond, flight_slope, frame_rays

    def same(a: tuple, b: tuple) -> bool:
        return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                   for x, y in zip(a, b, strict=True))

    depth, g = _plane_depth(0.6, pitch_deg=20.0)
    rays = frame_rays(CAM.K, g, CAM.width, CAM.height)
    assert rays is not None and rays.xn.shape == (CAM.width,) and rays.yn.shape == (CAM.height,)
    for region in ((270, 250, 370, 300), (0, 0, 60, 40), (580, 340, 640, 400)):
        assert same(flight_slope(depth, region, CAM.K, g, rays=rays),
                    flight_slope(depth, region, CAM.K, g))
    d, g = _level_then_drop(True)
    rays = frame_rays(CAM.K, g, CAM.width, CAM.height)
    for region in ((280, 170, 360, 220), (280, 250, 360, 300)):
        assert same(drop_beyond(d, region, CAM.K, g, 50, 0.4, rays=rays),
                    drop_beyond(d, region, CAM.K, g, 50, 0.4))
    assert frame_rays(CAM.K, np.zeros(3), CAM.width, CAM.height) is None


def _odometry_frames(n: int, *, step_m: float = 0.001, predicted: tuple[int, ...] = ()
                     ) -> list:
    """OdometryResults of a camera moving ``step_m`` per frame along its x axis (pose measured
    but on the ``predicted`` frames), with static points below the drop of
    :func:`_level_then_drop` tracked in place (the synthetic frames do not move)."""
    from assistant.track.odometry import OdometryResult

    u, v = np.meshgrid(np.arange(20, W - 20, 25.0), np.arange(200, H - 20, 25.0))
    pts = np.stack([u.ravel(), v.ravel()], axis=1)
    pts = pts[(pts[:, 0] < STEPS[0] - 40) | (pts[:, 0] > STEPS[2] + 40)]
    out = []
    for k in range(n):
        T = np.eye(4)
        T[0, 3] = step_m * k
        ok = k not in predicted
        out.append(OdometryResult(T, len(pts) if ok else 0, 1.0 if ok else 0.0, ok,
                                  flow_prev_px=pts.copy(), flow_cur_px=pts.copy(),
                                  flow_inlier=np.full(len(pts), ok)))
    return out


def _run_with_odometry(th: EscalatorThresholds, odo: list | None, speed: float = 20.0
                       ) -> tuple[EscalatorTracker, list]:
    depth, g = _level_then_drop(True)
    # (no history pairs: they are fitted on the tracker's own corners, which these tests count)
    tr = EscalatorTracker(dataclasses.replace(th, incline_candidates=False, rise_check=False,
                                              measure_history_pairs=0), CAM)
    st: list = []
    for k in range(20):
        t = k / 15
        st = tr.update(frame(speed * t), [candidate("none")], int(t * 1e9), np.zeros(3),
                       depth_m=depth, gravity_cam=g, odometry=None if odo is None else odo[k])
    return tr, st


def test_tracker_takes_the_walkers_motion_from_the_odometry(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``ego_from_odometry`` the frame pair's motion is the odometry's relative pose
    (previous camera into the current one) and the tracker's own static corners, KLT and PnP
    are not run; the steps are measured against that motion as against its own."""
    import assistant.track.escalator_tracker as et

    own_tr, own = _run_with_odometry(TH, None)
    assert own[0].moving and own[0].direction == "up"

    def never(*a: object, **kw: object) -> None:
        raise AssertionError("the tracker's own fit ran although the odometry's motion was given")

    monkeypatch.setattr(et, "walker_motion", never)
    monkeypatch.setattr(et, "static_corners", never)
    th = dataclasses.replace(TH, ego_from_odometry=True)
    tr, st = _run_with_odometry(th, _odometry_frames(20))
    assert tr.ego_source == "odometry" and set(tr.ego_sources) == {"odometry"}
    # inv(T_cur) T_prev: the camera moved +1 mm along x, static points -1 mm in its frame
    assert tr.last_t == pytest.approx([-0.001, 0.0, 0.0], abs=1e-9)
    assert tr.bg_displacement is not None and tr.bg_displacement.n > 20
    assert st[0].moving and st[0].direction == own[0].direction
    assert st[0].n_pairs == own[0].n_pairs


def test_tracker_falls_back_to_its_own_fit_where_the_odometry_predicted(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A predicted odometry pose (``ok`` False) is no measurement of the frame pair: that pair
    and the next (whose previous pose was predicted) are fitted by the tracker itself, and
    ``ego_source`` says why; without an odometry result (or with the switch off) the tracker
    fits every pair itself, as before."""
    import assistant.track.escalator_tracker as et

    calls: list[int] = []
    real = et.walker_motion

    def counted(*a: object, **kw: object) -> object:
        calls.append(1)
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(et, "walker_motion", counted)
    th = dataclasses.replace(TH, ego_from_odometry=True, ego_odometry_tracks=False)
    tr, st = _run_with_odometry(th, _odometry_frames(20, predicted=(10,)))
    assert tr.ego_sources["own (odometry pose predicted, not measured)"] == 2
    assert len(calls) == 2 and tr.ego_sources["odometry"] >= 10
    assert st[0].moving and st[0].direction == "up"
    # no odometry given: the tracker's own fit on every measured pair
    calls.clear()
    tr, st_none = _run_with_odometry(th, None)
    assert set(tr.ego_sources) == {"own (no odometry result this frame)"}
    assert len(calls) == tr.ego_sources["own (no odometry result this frame)"] > 10
    # the switch off: the odometry's results are ignored, the verdicts are the old path's
    tr_off, st_off = _run_with_odometry(dataclasses.replace(TH, ego_from_odometry=False),
                                        _odometry_frames(20))
    assert set(tr_off.ego_sources) == {"own (ego_from_odometry off)"}
    assert [(s.moving, s.direction, s.n_pairs) for s in st_off] == \
        [(s.moving, s.direction, s.n_pairs) for s in st_none]


def test_a_drop_needs_the_fall_seen_with_drop_fall_seen() -> None:
    from assistant.track.escalator_tracker import RegionTrack

    # The level floor's band beyond has no depth (a drop for drop_beyond). With a textured
    # image there (a lower floor out of the depth range) the fall is seen; with a textureless
    # one (a balustrade panel's inner face seen at an angle beyond an up escalator's level
    # entry, session 14) it is not, so with drop_fall_seen the region gets no down class.
    region = (280, 170, 360, 220)
    depth, g = _level_then_drop(True)
    textured, plain = _band_images(5)
    for seen, image, expect in ((True, textured, "down"), (True, plain, None),
                                (False, plain, "down")):
        tr = EscalatorTracker(dataclasses.replace(TH, drop_fall_seen=seen), CAM)
        tr._gray = image
        t = RegionTrack(0, region, 0)
        for k in range(4):
            tr._measure_surface(t, depth, CAM.K, g, k * 66_666_667)
        assert sum(d for _, d, _ in t.drops) == 4  # missing depth beyond: a drop every frame
        assert [f for _, f in t.falls] == ([image is textured] * 4 if seen else [])
        assert tr._flight_of(t) == expect
    # valid points beyond lower than a drop (a landing 2 m lower) are the fall seen, whatever
    # the texture
    low, _ = _plane_depth(0.0, cam_h=3.6, pitch_deg=20.0)
    depth2 = depth.copy()
    depth2[:170] = low[:170]
    tr = EscalatorTracker(dataclasses.replace(TH, drop_fall_seen=True), CAM)
    tr._gray = plain
    t = RegionTrack(0, region, 0)
    for k in range(4):
        tr._measure_surface(t, depth2, CAM.K, g, k * 66_666_667)
    assert tr._flight_of(t) == "down"


def test_own_fit_on_the_odometry_tracks_where_its_pose_was_predicted(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``ego_odometry_tracks`` a pair whose odometry pose was predicted is fitted by the
    tracker's own RANSAC EPnP on the odometry's tracked features outside the flights (no own
    corners, no own KLT), and the verdict is the same."""
    import assistant.track.escalator_tracker as et

    def never(*a: object, **kw: object) -> None:
        raise AssertionError("the tracker's own corners / KLT ran although the odometry's "
                             "tracks were given")

    fits: list[np.ndarray] = []
    real = et.walker_motion

    def recording(bg_prev: np.ndarray, bg_cur: np.ndarray, *a: object, **kw: object) -> object:
        fits.append(np.asarray(bg_prev).copy())
        return real(bg_prev, bg_cur, *a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(et, "walker_motion", recording)
    monkeypatch.setattr(et, "static_corners", never)
    monkeypatch.setattr(et, "klt", never)
    odo = _odometry_frames(20, predicted=(10,))
    th = dataclasses.replace(TH, ego_from_odometry=True, ego_odometry_tracks=True)
    tr, st = _run_with_odometry(th, odo)
    key = "own on the odometry's tracks (odometry pose predicted, not measured)"
    assert tr.ego_sources[key] == 2 and len(fits) == 2
    # the fit's static points: the odometry's features, none inside the flight's corridor
    pts = odo[10].flow_prev_px
    assert 0 < len(fits[0]) <= len(pts)
    assert {tuple(p) for p in fits[0]} <= {tuple(np.float32(p)) for p in pts}
    assert st[0].moving and st[0].direction == "up"
    # off: the tracker's own KLT on those pairs
    import assistant.detect.escalator as esc

    monkeypatch.setattr(et, "klt", esc.klt)
    tr_off, st_off = _run_with_odometry(dataclasses.replace(th, ego_odometry_tracks=False), odo)
    assert tr_off.ego_sources["own (odometry pose predicted, not measured)"] == 2
    assert key not in tr_off.ego_sources
    assert st_off[0].moving and st_off[0].direction == "up"


def test_motion3d_quantum_floor_keeps_both_disparity_modes() -> None:
    """A fixed flight walked towards at 6.2 m (1.1 m/s): its steps' depth either stays on one
    disparity step (their away rate reads the walker's speed) or moves to the next (the
    negative remainder), two modes. A 3 MAD cut around the larger mode keeps it alone and the
    3D test calls a strong 'moving away'; with ``motion3d_quantum_px`` the cut's floor is one
    disparity step's depth change per pair (2.1 m/s at 6.2 m), both modes stay and their mean
    is no motion. Near (2.5 m, a step's change 0.35 m/s) the floor is the old 1 m/s, and a
    belt's steady away rate is still found."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    cam = dataclasses.replace(CAM, baseline_m=0.075)
    dt = 1 / 15
    rng = np.random.default_rng(5)
    modes = [1.0, 1.0, -1.5, 1.0, 1.0, -1.5, 1.0, 1.0, -1.5, 1.0, 1.0]

    def m3(away: list[float], z_m: float, quantum_px: float):
        th = dataclasses.replace(TH, motion3d_quantum_px=quantum_px)
        tr = EscalatorTracker(th, cam)
        t = RegionTrack(0, (250, 150, 330, 220), 0)
        q = z_m ** 2 * quantum_px / (cam.fx * cam.baseline_m) / dt
        t.rates = deque((k, rng.normal(0, 2.0), math.nan, 0.0, a + rng.normal(0, 0.05),
                         rng.normal(0, 0.02), 1.1, math.nan, q if quantum_px > 0 else math.nan)
                        for k, a in enumerate(away))
        t.slopes = deque((k, 0.5, "up") for k in range(len(away)))
        return tr._motion3d(t, "up")[0]

    assert m3(modes, 6.2, 0.0) is not None  # the cut keeps the larger mode alone: moving
    assert m3(modes, 6.2, 0.125) is None  # both modes kept: no motion
    steady = [0.8] * 11
    assert m3(steady, 2.5, 0.125) == m3(steady, 2.5, 0.0) == "up"  # floor 1 m/s as before


def _latched_region(rails=(), drops=(), beyond=(), rates=None):
    """A level region (RegionTrack) with ten frame pairs of level steps moving away
    (:func:`level_steps_rates`) and the given rail_class looks, drop frames and heights beyond."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    t = RegionTrack(0, (250, 150, 400, 200), 0)
    t.rates = level_steps_rates(0.45, seed=3) if rates is None else rates
    t.slopes = deque((k, 0.0, None) for k in range(10))
    t.rails, t.drops, t.beyond = deque(rails), deque(drops), deque(beyond)
    return t


def test_tracker_corrects_a_hidden_fall_direction_once_the_rise_beyond_is_seen() -> None:
    """blind22 up 428 walking (session 14): the foot of an up escalator whose incline and
    panels beyond give no depth is a hidden-fall "down" (ray-cast "hidden_up"), its level
    steps move away, so it is called "escalator going down"; a later look sees the incline
    rise beyond it (ray-cast "up": points higher than a handrail). With
    ``direction_correction`` the moving region's class, and its direction, are revised to
    "up" and the state says it is a correction; without it the wrong "down" is held while the
    region moves. A later look that again sees nothing beyond (missing depth) never brings
    the "down" back."""
    from assistant.detect.escalator import height_grid, rail_class
    from assistant.track.escalator_tracker import RailLook

    def look(kind: str, k: int) -> RailLook:
        depth, g, box = _entry_scene(kind)
        grid = height_grid(depth, CAM.K, g)
        assert grid is not None
        rc = rail_class(grid, box, TH.drop_m, TH.handrail_max_m, TH.beyond_min_low,
                        TH.rail_entry_m, hidden_fall=True)
        return RailLook(k, rc.flight, rc.fall_seen, rc.n_high)

    hidden, seen = look("hidden_up", 0), look("up", 1)
    assert hidden.flight == "down" and not hidden.fall_seen and hidden.n_high == 0
    assert seen.n_high > 0  # the incline beyond rises higher than a handrail
    for on in (True, False):
        th = dataclasses.replace(TH, rail_flights=True, rail_hidden_fall=True,
                                 direction_correction=on)
        tr = EscalatorTracker(th, CAM)
        t = _latched_region(rails=[hidden._replace(timestamp_ns=k) for k in range(4)])
        first = tr._state(t, None)
        assert first.moving and first.direction == "down" and not first.corrected
        t.rails.append(seen._replace(timestamp_ns=4))
        later = tr._state(t, None)
        assert later.moving
        if not on:
            assert later.direction == "down" and not later.corrected  # latched (the bug)
            continue
        assert later.direction == "up" and later.flight == "up" and later.corrected
        # the look that saw the rise leaves the kept frames; missing depth again: still "up"
        t.rails.clear()
        t.rails.extend(hidden._replace(timestamp_ns=k) for k in range(5, 9))
        again = tr._state(t, None)
        assert again.moving and again.direction == "up" and again.corrected
        # and after the verdict ended, the region is called "up" again, never "down"
        t.moving = False
        t.flight_moving = t.direction_moving = None
        assert tr._state(t, None).direction == "up"


def test_tracker_corrects_only_a_drop_class_that_rested_on_missing_depth() -> None:
    """A level region classed "down" by a drop band without valid depth (blind17 up 373
    walking: an up escalator's entry seen past a balustrade panel whose textureless face fills
    the band) is revised to "up" once a point beyond rises higher than a handrail; one whose
    band measured the fall (valid points lower than a drop) is direct evidence and is never
    revised. A rise read on level steps revises nothing: they neither rise nor sink (fresh2
    down 33: the level top steps of a down escalator read a rise at t 2.8, and an "up" then
    would have been a wrong correction)."""
    th = dataclasses.replace(TH, direction_correction=True, drop_flights=True,
                             rise_check=True)
    low = [(k, 0.3, 0) for k in range(4)]
    for measured in (False, True):
        tr = EscalatorTracker(th, CAM)
        t = _latched_region(drops=[(k, True, measured) for k in range(4)], beyond=low)
        first = tr._state(t, None)
        assert first.moving and first.direction == "down"
        t.beyond.append((4, 1.4, 0))  # the incline beyond, 1.4 m above the region
        later = tr._state(t, None)
        if measured:
            # the fall was measured: the class is direct, the point beyond does not revise it
            # (here the region then has no drop class either, so the verdict holds as it was)
            assert not later.corrected and later.direction in ("down", None)
        else:
            assert later.moving and later.direction == "up" and later.corrected
    # a rise read on the level steps (rise_check's test passed): not revised
    rng = np.random.default_rng(5)
    from collections import deque
    rising = deque((k, -15.0 + rng.normal(0, 1.5), float("nan"), 0.2 + rng.normal(0, 0.03),
                    0.45 + rng.normal(0, 0.15), rng.normal(0, 0.05), 1.2) for k in range(10))
    tr = EscalatorTracker(th, CAM)
    t = _latched_region(drops=[(k, True, False) for k in range(4)], beyond=low)
    assert tr._state(t, None).direction == "down"
    t.rates = rising
    got = tr._state(t, None)
    assert got.direction != "up" and not got.corrected


def test_a_fast_head_turn_is_no_evidence_for_a_first_verdict_from_either_motion_source() -> None:
    """With ``evidence_max_rotation_dps`` a frame pair whose gyro rate is above it adds no rate
    to a region not yet moving (the residual of removing a fast turn swamps the steps' motion),
    whatever the walker's motion came from: the odometry's pose here has no rotation, the gyro
    says the head turned. Once the region moves, such a pair is measured again (hysteresis)."""
    depth, g = _level_then_drop(True)
    fast = np.array([0.0, math.radians(100.0), 0.0])  # 100 deg/s yaw

    def run(th: EscalatorThresholds, turn: set[int]) -> list:
        # (no history pairs: they are fitted on the tracker's own corners; the test counts
        # the odometry's fits and the pairs from the first frame on)
        tr = EscalatorTracker(dataclasses.replace(th, incline_candidates=False, rise_check=False,
                                                  ego_from_odometry=True,
                                                  measure_history_pairs=0), CAM)
        odo = _odometry_frames(20)
        out = []
        for k in range(20):
            t = k / 15
            st = tr.update(frame(20.0 * t), [candidate("none")], int(t * 1e9),
                           fast if k in turn else np.zeros(3), depth_m=depth, gravity_cam=g,
                           odometry=odo[k])
            out.append(st[0])
        assert set(tr.ego_sources) == {"odometry"}
        return out

    first = {1, 2, 3, 4, 5}
    base = run(TH, first)
    k0 = next(k for k, s in enumerate(base) if s.moving)
    assert k0 <= max(first)  # off: called on the turning pairs, which are evidence like any other
    gated = run(dataclasses.replace(TH, evidence_max_rotation_dps=60.0), first)
    k1 = next(k for k, s in enumerate(gated) if s.moving)
    # the first verdict needs min_window_frames pairs after the turn (frames 6.. are calm)
    assert k1 == max(first) + TH.min_window_frames
    assert gated[k1].direction == base[k0].direction == "up"
    assert all(s.n_pairs == 0 for s in gated[:max(first) + 1])
    # a turn while the region moves: still measured, the verdict held
    later = run(dataclasses.replace(TH, evidence_max_rotation_dps=60.0), {12, 13})
    assert all(s.moving for s in later[k0:])
    assert later[13].n_pairs > later[11].n_pairs
    # below the bound the pairs are evidence
    slow = run(dataclasses.replace(TH, evidence_max_rotation_dps=120.0), first)
    assert next(k for k, s in enumerate(slow) if s.moving) == k0


@pytest.mark.parametrize("gate, bound, above, fast", [
    # 0.10 m towards and 0.06 m up in 1/15 s: 1.75 m/s, rise 0.9 m/s
    ("evidence_max_speed_mps", 1.25, 2.0, (-0.10, 0.06)),
    # 0.01 m towards and 0.05 m up: rise 0.75 m/s, speed 0.76 m/s
    ("evidence_max_rise_mps", 0.55, 0.8, (-0.01, 0.05)),
])
def test_steps_measured_faster_than_any_escalator_are_no_evidence_for_a_first_verdict(
        monkeypatch: pytest.MonkeyPatch, gate: str, bound: float, above: float,
        fast: tuple[float, float]) -> None:
    """With ``evidence_max_speed_mps`` (the steps' 3D speed) or ``evidence_max_rise_mps``
    (their rise) a frame pair whose steps move faster than any escalator runs is a wrong
    measurement (session 16: head sway left a down flight's steps "coming up" at 1.4-1.8 m/s,
    rising 0.7 m/s): it adds no rate to a region not yet moving. Once the region moves, such
    a pair is measured again (hysteresis)."""
    import assistant.track.escalator_tracker as et

    depth, g = _level_then_drop(True)
    real = et.step_motion

    def run(th: EscalatorThresholds, fast_pairs: set[int]) -> list:
        k_now = {"k": 0}

        def fake(*a: object, **kw: object) -> object:
            fm = real(*a, **kw)  # type: ignore[arg-type]
            if k_now["k"] in fast_pairs:
                return dataclasses.replace(fm, away_m=fast[0], rise_m=fast[1])
            return dataclasses.replace(fm, away_m=-0.01, rise_m=0.006)  # 0.17 m/s

        monkeypatch.setattr(et, "step_motion", fake)
        # (no history pairs: the test counts the pairs from the first frame on)
        tr = EscalatorTracker(dataclasses.replace(th, incline_candidates=False,
                                                  rise_check=False, measure_history_pairs=0),
                              CAM)
        out = []
        for k in range(20):
            k_now["k"] = k
            t = k / 15
            st = tr.update(frame(20.0 * t), [candidate("none")], int(t * 1e9), np.zeros(3),
                           depth_m=depth, gravity_cam=g)
            out.append(st[0])
        return out

    first = {1, 2, 3, 4, 5}
    base = run(TH, first)
    k0 = next(k for k, s in enumerate(base) if s.moving)
    assert k0 <= max(first)  # off: the fast pairs are evidence like any other
    gated = run(dataclasses.replace(TH, **{gate: bound}), first)
    k1 = next(k for k, s in enumerate(gated) if s.moving)
    assert all(s.n_pairs == 0 for s in gated[:max(first) + 1])
    assert k1 == max(first) + TH.min_window_frames
    assert gated[k1].direction == base[k0].direction
    # fast pairs while the region moves: still measured, the verdict held
    later = run(dataclasses.replace(TH, **{gate: bound}), {12, 13})
    assert all(s.moving for s in later[k0:])
    assert later[13].n_pairs > later[11].n_pairs
    # under the bound the pairs are evidence
    slow = run(dataclasses.replace(TH, **{gate: above}), first)
    assert next(k for k, s in enumerate(slow) if s.moving) == k0


def test_tracker_measures_a_new_flights_earlier_frame_pairs_with_measure_history_pairs() -> None:
    """An up escalator whose candidate (and so its region) first comes at frame 8, its class
    at once (the incline): without history its first pair is the next frame's and the verdict
    needs min_window_frames pairs; with ``measure_history_pairs`` 3 this pair and the three
    before are measured on the kept frames when the class comes (timestamps oldest first), so
    the verdict can come on that frame. Fixed steps (no scroll) are never called moving, and a
    region already measured is not measured again. With ``history_min_class_frames`` 2 the
    verdict waits for the class's second frame."""
    k0 = _ONSET_FRAME

    def run(pairs: int, speed_px_s: float, min_class: int = 1) -> tuple[list, EscalatorTracker]:
        return _up_flight_from_onset(dataclasses.replace(
            TH, measure_history_pairs=pairs, history_min_class_frames=min_class), speed_px_s)

    off, _ = run(0, 30.0)
    assert off[k0] is not None and off[k0].flight == "up" and off[k0].n_pairs == 0
    first_off = next(k for k, s in enumerate(off) if s is not None and s.moving)
    assert first_off >= k0 + TH.min_window_frames
    on, tr = run(3, 30.0)
    assert on[k0] is not None and on[k0].n_pairs == 4
    first_on = next(k for k, s in enumerate(on) if s is not None and s.moving)
    assert first_on == k0 and on[first_on].direction == "up"
    ts = [x[0] for x in tr.tracks[0].rates]
    assert ts == sorted(ts) and ts[0] == int((k0 - 3) / 15 * 1e9)
    assert tr.tracks[0].history_measured and len(tr._history) == 4
    # afterwards one pair per frame, as without history
    assert [s.n_pairs for s in on[k0:k0 + 4]] == [4, 5, 6, 7]
    # the class must rest on two kept frames first: the verdict a frame later
    two, _ = run(3, 30.0, min_class=2)
    assert not two[k0].moving and two[k0].n_pairs == 4
    assert two[k0 + 1].moving and two[k0 + 1].direction == "up"
    fixed, _ = run(3, 0.0)
    assert not any(s is not None and s.moving for s in fixed)
    assert fixed[k0] is not None and fixed[k0].n_pairs == 4


_ONSET_FRAME = 8  # the frame the candidate of _up_flight_from_onset comes


def _up_flight_from_onset(th: EscalatorThresholds, speed_px_s: float
                          ) -> tuple[list, EscalatorTracker]:
    """An up flight (plane depth, slope 0.6) whose steps scroll at ``speed_px_s`` (0: fixed),
    its candidate from frame ``_ONSET_FRAME`` on, 6 frames after it: the first state of every
    frame (None before the candidate) and the tracker."""
    up_depth, g = _plane_depth(0.6, pitch_deg=10.0)
    tr = EscalatorTracker(th, CAM)
    out = []
    for k in range(_ONSET_FRAME + 6):
        t = k / 15
        st = tr.update(frame(-speed_px_s * t), [candidate("none")] if k >= _ONSET_FRAME else [],
                       int(t * 1e9), np.zeros(3), depth_m=up_depth, gravity_cam=g)
        out.append(st[0] if st else None)
    return out, tr


def _descending_track(history_ns: int | None):
    """A down flight's region with ten pairs whose 3D velocity says moving down the incline at
    0.5 m/s and whose eq. 4 rate is ~0; ``history_ns`` as measure_history_pairs sets it."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    t = RegionTrack(0, (250, 150, 400, 200), 0)
    rng = np.random.default_rng(1)
    a = math.radians(30.0)
    rise = [-0.5 * math.sin(a) + rng.normal(0, 0.08) for _ in range(10)]
    t.rates = deque((k, rng.normal(0, 2.0), float("nan"), rise[k],
                     0.5 * math.cos(a) + rng.normal(0, 0.15), rise[k], 0.0)
                    for k in range(10))
    t.slopes = deque((k, -math.tan(a), "down") for k in range(10))
    t.history_ns = history_ns
    return t


def test_history_pairs_do_not_call_a_region_moving_by_the_3d_test_alone() -> None:
    """A down flight with ten pairs whose 3D velocity says moving down the incline and whose
    eq. 4 rate is ~0: as live pairs the 3D test calls it moving; when the first six were
    measured on the kept frames (``history_ns``), without ``history_3d`` the 3D test counts
    only the four live ones (fewer than motion3d_min_frames) and it is not moving yet."""
    assert TH.motion3d and TH.motion3d_min_frames > 4

    def state(history_ns: int | None, history_3d: bool):
        tr = EscalatorTracker(dataclasses.replace(TH, history_3d=history_3d), CAM)
        return tr._state(_descending_track(history_ns), None)

    assert state(None, False).moving and state(None, False).direction == "down"
    assert not state(5, False).moving
    assert state(5, True).moving
    assert state(-1, False).moving  # the history pairs have left the window


def test_history_pairs_give_no_head_start_to_a_class_resting_on_missing_depth() -> None:
    """A class that rests on missing depth (a hidden fall, a drop band that never measured the
    fall) is the weak class a later look may revise (session 16, blind22 up 424 walking: the
    level entry of an up escalator, called "down" at 0.27 s on history pairs). With
    ``history_missing_waits`` such a region gets no verdict while its window holds history
    pairs; with the history pairs gone from the window, or with a class from direct evidence,
    the verdict is as before."""
    def state(history_ns: int | None, missing: bool, waits: bool):
        tr = EscalatorTracker(dataclasses.replace(TH, history_3d=True,
                                                  history_missing_waits=waits), CAM)
        tr._missing_basis = lambda t, flight: missing  # type: ignore[method-assign]
        return tr._state(_descending_track(history_ns), None)

    assert state(5, False, True).moving  # direct evidence: history pairs count
    assert not state(5, True, True).moving  # weak class: waits for live pairs
    assert state(5, True, False).moving  # the guard off
    assert state(-1, True, True).moving  # the history pairs have left the window
    assert state(None, True, True).moving  # no history pairs at all


def test_history_pnp_only_measures_no_history_pair_on_a_gyro_translation_fit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The up escalator of the history test, with every walker-motion fit the gyro's rotation
    with a fitted translation ("gyro_t": what an earlier pair's few corners gave on blind24
    approach-up 448 walking, a fixed flight then called moving at 0.60 s, session 16). With
    ``history_pnp_only`` no history pair is measured on such a fit: the region's first pairs
    are the live ones, one per frame, and its verdict needs min_window_frames of them, as
    without history. Off, the four pairs are measured at once as with PnP fits."""
    import assistant.track.escalator_tracker as et
    from assistant.detect.escalator import WalkerMotion

    def gyro_t(bg_prev, bg_cur, th, **kw):  # type: ignore[no-untyped-def]
        return WalkerMotion("gyro_t", np.zeros(3), np.zeros(3), n_inliers=len(bg_prev))

    monkeypatch.setattr(et, "walker_motion", gyro_t)
    k0 = _ONSET_FRAME

    def run(pnp_only: bool) -> list:
        return _up_flight_from_onset(dataclasses.replace(
            TH, measure_history_pairs=3, history_min_class_frames=1,
            history_pnp_only=pnp_only), 30.0)[0]

    off = run(False)
    assert off[k0].n_pairs == 4 and off[k0].moving and off[k0].direction == "up"
    on = run(True)
    assert on[k0] is not None and on[k0].flight == "up" and on[k0].n_pairs == 0
    assert [s.n_pairs for s in on[k0 + 1:k0 + 5]] == [1, 2, 3, 4]
    first_on = next(k for k, s in enumerate(on) if s is not None and s.moving)
    assert first_on >= k0 + TH.min_window_frames and on[first_on].direction == "up"


def test_history_missing_live_lets_a_weak_class_wait_for_live_pairs_only() -> None:
    """With ``history_missing_live`` n, a class resting on missing depth waits not for its
    history pairs to leave the window but for n live pairs after them: the track holds ten
    pairs, the six oldest history (``history_ns`` 5), so four live ones."""
    def state(live: int):
        tr = EscalatorTracker(dataclasses.replace(TH, history_3d=True, history_missing_waits=True,
                                                  history_missing_live=live), CAM)
        tr._missing_basis = lambda t, flight: True  # type: ignore[method-assign]
        return tr._state(_descending_track(5), None)

    assert not state(0).moving  # the session-16 hold: the history is still in the window
    assert state(4).moving and state(4).direction == "down"  # four live pairs are there
    assert not state(5).moving  # a fifth is not yet


def test_cand_rise_confirm_needs_the_steps_rise_for_a_candidates_inclined_flight() -> None:
    """A candidate's region on a down flight (inclined frames) whose eq. 4 rate says the steps
    move away at 30 px/s: without ``cand_rise_confirm`` it is moving whatever its steps' rise;
    with it, only when they also sink (a down escalator's steps sink at v sin(incline)), not
    when they stay level (a fixed flight's eq. 4 residual while walking towards it)."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    def track(rise_mps: float) -> RegionTrack:
        t = RegionTrack(0, (250, 150, 400, 200), 0)
        t.candidate_frames = 5
        rng = np.random.default_rng(2)
        a = math.radians(30.0)
        t.slopes = deque((k, -math.tan(a), "down") for k in range(10))
        rows = []
        for k in range(10):
            rise = rise_mps + rng.normal(0, 0.02)
            rows.append((k, -30.0 + rng.normal(0, 2.0), float("nan"), rise, 0.0, rise, 0.0))
        t.rates = deque(rows)
        return t

    def state(rise_mps: float, confirm: bool):
        tr = EscalatorTracker(dataclasses.replace(TH, cand_rise_confirm=confirm), CAM)
        return tr._state(track(rise_mps), None)

    assert state(0.0, False).moving
    assert not state(0.0, True).moving  # level steps: no rise to confirm eq. 4
    sinking = state(-0.25, True)
    assert sinking.moving and sinking.direction == state(-0.25, False).direction == "down"
