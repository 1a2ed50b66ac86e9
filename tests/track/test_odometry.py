"""Visual odometry on rendered synthetic images (a textured corridor) with known poses."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from assistant.settings import OdometryThresholds
from assistant.track.odometry import (
    VisualOdometry,
    integrate_gyro,
    rotation_angle_deg,
    so3_exp,
    world_from_gravity,
)
from assistant.types import CameraModel, ImuSample

CAM = CameraModel(220.6, 220.6, 160.0, 100.0, 320, 200, 0.075)


def _texture(seed: int = 0, n: int = 512) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.zeros((n, n), np.float32)
    for sigma, amp in ((1.0, 0.5), (3.0, 0.8), (9.0, 1.0)):
        t += amp * cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0),
                                    sigma)
    t -= t.min()
    return (t / t.max() * 255).astype(np.float32)


TEX = _texture()
# corridor: floor z=0, walls x=+-1.6, ceiling z=2.8, end wall y=14, back wall y=-3
PLANES = [  # (normal, offset d: n.p = d, texture axes (u, v))
    (np.array([0, 0, 1.0]), 0.0, (0, 1)),
    (np.array([0, 0, -1.0]), -2.8, (0, 1)),
    (np.array([1.0, 0, 0]), -1.6, (1, 2)),
    (np.array([-1.0, 0, 0]), -1.6, (1, 2)),
    (np.array([0, -1.0, 0]), -14.0, (0, 2)),
    (np.array([0, 1.0, 0]), -3.0, (0, 2)),
]


def render(T_world_cam: np.ndarray, cam: CameraModel = CAM) -> tuple[np.ndarray, np.ndarray]:
    """Gray (uint8) and depth (float32 m) images of the corridor from ``T_world_cam``."""
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    rays_c = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, float)], -1)
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    rays = rays_c @ R.T
    best_t = np.full(u.shape, np.inf)
    tu = np.zeros(u.shape)
    tv = np.zeros(u.shape)
    for n, d, (a, b) in PLANES:
        den = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (d - c @ n) / den
        hit = (t > 0) & (t < best_t)
        best_t = np.where(hit, t, best_t)
        with np.errstate(invalid="ignore"):
            p = c + rays * t[..., None]
        tu = np.where(hit, p[..., a], tu)
        tv = np.where(hit, p[..., b], tv)
    scale = 25.0  # texture pixels per metre (low: no aliasing when minified)
    mx = np.mod(tu * scale, TEX.shape[1] - 1).astype(np.float32)
    my = np.mod(tv * scale, TEX.shape[0] - 1).astype(np.float32)
    gray = cv2.remap(TEX, mx, my, cv2.INTER_LINEAR)
    depth = (best_t * rays_c[..., 2]).astype(np.float32)
    return np.clip(gray, 0, 255).astype(np.uint8), depth


def pose(x: float, y: float, z: float, yaw_deg: float, pitch_deg: float,
         roll_deg: float = 0.0) -> np.ndarray:
    p, yw, r = np.radians(pitch_deg), np.radians(yaw_deg), np.radians(roll_deg)
    xc = np.array([1.0, 0.0, 0.0])
    zc = np.array([0.0, np.cos(p), -np.sin(p)])
    yc = np.cross(zc, xc)
    R = np.stack([xc, yc, zc], axis=1) @ so3_exp(np.array([0, 0, r]))
    R = so3_exp(np.array([0, 0, -yw])) @ R
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (x, y, z)
    return T


def _walk(n: int = 40, speed: float = 1.2, fps: float = 15.0, turn_deg_s: float = 0.0):
    out = []
    for k in range(n):
        t = k / fps
        T = pose(0.15 * np.sin(1.5 * t), speed * t, 1.7 + 0.02 * np.sin(11 * t),
                 turn_deg_s * t + 3 * np.sin(2 * t), 25 + 3 * np.sin(3 * t), 2 * np.sin(2.5 * t))
        out.append((int(t * 1e9), T))
    return out


def _gyro(T0: np.ndarray, T1: np.ndarray, t0: int, t1: int, n: int = 13) -> list[ImuSample]:
    """Constant-rate gyro samples (IMU frame = camera frame) taking T0's rotation to T1's; the
    accelerometer reads gravity's specific force in T1's camera frame (no linear
    acceleration)."""
    R = T0[:3, :3].T @ T1[:3, :3]
    w, _ = cv2.Rodrigues(R)
    rate = w.ravel() / ((t1 - t0) * 1e-9)
    ts = np.linspace(t0, t1, n + 1)[1:].astype(np.int64)
    f = tuple(T1[:3, :3].T @ np.array([0.0, 0.0, 9.80665]))
    return [ImuSample(int(t), f, tuple(rate)) for t in ts]


def test_helpers() -> None:
    w = np.array([0.1, -0.2, 0.3])
    assert rotation_angle_deg(so3_exp(w)) == pytest.approx(np.degrees(np.linalg.norm(w)))
    T = world_from_gravity(np.array([0.0, np.cos(0.5), np.sin(0.5)]))
    g_world = T[:3, :3] @ np.array([0.0, np.cos(0.5), np.sin(0.5)])
    assert g_world == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    assert T[:3, :3] @ np.array([0.0, 0.0, 1.0]) == pytest.approx(
        [0.0, np.cos(0.5), -np.sin(0.5)], abs=1e-12)
    samples = [ImuSample(i * 5_000_000, (0, 0, 0), (0.0, 0.0, 1.0)) for i in range(1, 21)]
    R = integrate_gyro(samples, 0, 100_000_000)
    assert R is not None and rotation_angle_deg(R) == pytest.approx(np.degrees(0.1), rel=1e-6)
    assert integrate_gyro([], 0, 10) is None


def test_tracks_a_walk_with_small_drift() -> None:
    walk = _walk(n=45, turn_deg_s=10.0)
    vo = VisualOdometry(CAM, OdometryThresholds(), initial_T_world_cam=walk[0][1])
    prev = walk[0]
    n_ok = 0
    for ts, T in walk:
        gray, depth = render(T)
        gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
        r = vo.update(gray, depth, ts, gyro=gyro)
        n_ok += r.ok
        prev = (ts, T)
    T_true = walk[-1][1]
    dist = float(np.linalg.norm(T_true[:3, 3] - walk[0][1][:3, 3]))
    err = float(np.linalg.norm(r.T_world_cam[:3, 3] - T_true[:3, 3]))
    assert n_ok == len(walk)
    assert err < 0.02 * dist, (err, dist)
    assert rotation_angle_deg(r.T_world_cam[:3, :3].T @ T_true[:3, :3]) < 0.5
    assert r.n_inliers >= 15 and 0.0 < r.quality <= 1.0


def test_world_from_first_gravity_and_noisy_depth() -> None:
    walk = _walk(n=25)
    rng = np.random.default_rng(1)
    T0 = walk[0][1]
    g0 = T0[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    vo = VisualOdometry(CAM, OdometryThresholds())
    for ts, T in walk:
        gray, depth = render(T)
        depth = depth * (1 + rng.normal(0, 0.003 * depth)).astype(np.float32)  # ~z^2 noise
        depth[rng.random(depth.shape) < 0.05] = np.nan
        g = T[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        r = vo.update(gray, depth, ts, gravity_cam=g)
    assert vo.T_world_cam is not None
    # the world frame is z-up from the first gravity: compare relative motion
    rel_true = np.linalg.inv(T0) @ walk[-1][1]
    rel_est = np.linalg.inv(world_from_gravity(g0)) @ r.T_world_cam
    dist = float(np.linalg.norm(rel_true[:3, 3]))
    assert np.linalg.norm(rel_est[:3, 3] - rel_true[:3, 3]) < 0.03 * dist
    # roll/pitch stay honest: the estimate's gravity matches the true one
    g_est = r.T_world_cam[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    g_true = walk[-1][1][:3, :3].T @ np.array([0.0, 0.0, -1.0])
    assert np.degrees(np.arccos(np.clip(g_est @ g_true, -1, 1))) < 0.5


def test_blank_images_fall_back_to_the_gyro_and_recover() -> None:
    walk = _walk(n=12)
    vo = VisualOdometry(CAM, OdometryThresholds(), initial_T_world_cam=walk[0][1])
    prev = walk[0]
    results = []
    for k, (ts, T) in enumerate(walk):
        gray, depth = render(T)
        if k in (5, 6):
            gray = np.full_like(gray, 128)
            depth = np.full_like(depth, np.nan)
        gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
        results.append(vo.update(gray, depth, ts, gyro=gyro))
        prev = (ts, T)
    assert not results[5].ok and not results[6].ok and results[5].reason
    # the rotation is carried by the gyro through the gap
    assert rotation_angle_deg(results[6].T_world_cam[:3, :3].T @ walk[6][1][:3, :3]) < 0.5
    assert all(r.ok for r in results[8:])


def test_bad_input_messages() -> None:
    vo = VisualOdometry(CAM, OdometryThresholds())
    gray, depth = render(_walk(n=1)[0][1])
    with pytest.raises(ValueError, match="same H x W"):
        vo.update(gray, depth[:10], 0)
    vo.update(gray, depth, 100)
    with pytest.raises(ValueError, match="time order"):
        vo.update(gray, depth, 50)


def test_smoothed_depth_is_exact_on_a_plane_and_averages_disparity_noise() -> None:
    """Inverse depth of a plane is affine in (u, v), so its window mean is the centre value;
    white disparity noise shrinks by about the window side; invalid pixels stay invalid."""
    from assistant.track.odometry import smoothed_depth

    h, w = 60, 80
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    inv = 0.25 + 0.002 * u + 0.004 * v  # a tilted plane, 1/Z affine in the image
    z = (1.0 / inv).astype(np.float32)
    zs = smoothed_depth(z, 7)
    inner = (slice(3, h - 3), slice(3, w - 3))
    np.testing.assert_allclose(zs[inner], z[inner], rtol=1e-5)
    rng = np.random.default_rng(0)
    noisy = (1.0 / (inv + rng.normal(0.0, 0.01, inv.shape))).astype(np.float32)
    err_raw = np.std(1.0 / noisy[inner] - inv[inner])
    err_s = np.std(1.0 / smoothed_depth(noisy, 7)[inner] - inv[inner])
    assert err_s < err_raw / 5.0
    holes = z.copy()
    holes[10, 10] = np.nan
    holes[20, 20] = 0.0
    out = smoothed_depth(holes, 7)
    assert np.isnan(out[10, 10]) and np.isnan(out[20, 20])
    assert np.isfinite(out[10, 12])
    np.testing.assert_allclose(smoothed_depth(z, 1), z)


def test_motion_gate_rejects_a_jump_and_recovers() -> None:
    """One frame's image is seen from 0.5 m further ahead (what a wrong PnP solution looks
    like): a head cannot move that far in 1/15 s, so the pose is predicted, not measured."""
    walk = _walk(n=24)
    vo = VisualOdometry(CAM, OdometryThresholds(), initial_T_world_cam=walk[0][1])
    prev = walk[0]
    results = []
    for k, (ts, T) in enumerate(walk):
        T_img = T.copy()
        if k == 10:
            T_img[:3, 3] += T[:3, :3] @ np.array([0.0, 0.0, 0.5])
        gray, depth = render(T_img)
        gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
        results.append(vo.update(gray, depth, ts, gyro=gyro))
        prev = (ts, T)
    assert not results[10].ok and "constant-velocity" in results[10].reason
    assert all(r.ok for r in results[:10]) and all(r.ok for r in results[13:])
    T_true = walk[-1][1]
    dist = float(np.linalg.norm(T_true[:3, 3] - walk[0][1][:3, 3]))
    assert np.linalg.norm(results[-1].T_world_cam[:3, 3] - T_true[:3, 3]) < 0.03 * dist
    # without the gate the jump is taken as motion
    loose = VisualOdometry(CAM, OdometryThresholds(translation_gate_m=100.0),
                           initial_T_world_cam=walk[0][1])
    prev = walk[0]
    for k, (ts, T) in enumerate(walk[:11]):
        T_img = T.copy()
        if k == 10:
            T_img[:3, 3] += T[:3, :3] @ np.array([0.0, 0.0, 0.5])
        gray, depth = render(T_img)
        gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
        r = loose.update(gray, depth, ts, gyro=gyro)
        prev = (ts, T)
    assert r.ok and np.linalg.norm(r.T_world_cam[:3, 3] - walk[10][1][:3, 3]) > 0.3


@pytest.mark.realdata
@pytest.mark.slow
def test_surdis_down_step_held_by_one_line_map_track(
        surdis_detections: list[dict], surdis_walk: tuple[Path, Path]) -> None:
    """surdis-21 (issue 6, real data): with the odometry's poses the line map holds the
    down-step in one track over the sequence, and the walker's distance to it falls as they
    approach. Assumed calibration (SurDis publishes none): the surdis-assumed rig, f = 350 px,
    principal point at the image centre, baseline 0.03 m. Without odometry (a gravity-aligned
    pose per frame from the ground plane) the edge broke into several tracks."""
    from benchmarks.eval_surdis_tracking import evaluate

    src, walk = surdis_walk
    res = evaluate(src, baseline=True, det=surdis_detections, walk=walk)
    s = res["odometry"]["summary"]
    assert res["in_box_frames"] >= 40
    assert s["frames"] >= 30  # one track holds the in-box drop on most frames
    assert s["longest_run_frames"] >= 30
    assert s["span_frames"] >= 40  # of the sequence's 50
    assert s["spearman_track_distance"] <= -0.9
    first, last = s["track_distance_first_last_m"]
    assert first - last >= 0.4
    b = res["ground_plane_pose"]["summary"]
    assert b["frames"] < s["frames"]


def test_flow_gives_each_pairs_tracked_features_and_the_pnp_inliers() -> None:
    """``flow_prev_px`` / ``flow_cur_px`` are the features tracked from the previous frame
    into this one (the escalator check reads them as its static scene): a static point's
    previous position is where the walker's true relative motion takes it from, and
    ``flow_inlier`` marks exactly the PnP's ``n_inliers``."""
    from assistant.detect.escalator import backproject

    walk = _walk(n=6)
    vo = VisualOdometry(CAM, OdometryThresholds(), initial_T_world_cam=walk[0][1])
    prev = walk[0]
    prev_depth = None
    for k, (ts, T) in enumerate(walk):
        gray, depth = render(T)
        gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
        r = vo.update(gray, depth, ts, gyro=gyro)
        if k == 0:
            assert r.flow_prev_px is None and r.flow_inlier is None
        else:
            assert r.ok and r.flow_prev_px is not None and r.flow_cur_px is not None
            n = len(r.flow_prev_px)
            assert r.flow_cur_px.shape == (n, 2) and r.flow_inlier.shape == (n,)
            assert int(r.flow_inlier.sum()) == r.n_inliers > 20
            # the previous positions are in the previous frame: moved by the true relative
            # pose they land where they were tracked to (the scene is static)
            M = np.linalg.inv(T) @ prev[1]
            inl = r.flow_inlier
            X = backproject(r.flow_prev_px[inl], prev_depth, CAM.K)
            have = np.isfinite(X).all(axis=1)
            Xc = X[have] @ M[:3, :3].T + M[:3, 3]
            uv = Xc[:, :2] / Xc[:, 2:] * [CAM.fx, CAM.fy] + [CAM.cx, CAM.cy]
            err = np.linalg.norm(uv - r.flow_cur_px[inl][have], axis=1)
            assert have.sum() > 20 and float(np.median(err)) < 0.5
        prev, prev_depth = (ts, T), depth


def _project(T_from: np.ndarray, T_to: np.ndarray, uv: np.ndarray,
             depth_from: np.ndarray) -> np.ndarray:
    """Image positions in ``T_to`` of the pixels ``uv`` (N, 2) seen at ``T_from`` (static
    scene, depth sampled at the nearest pixel)."""
    ui = np.clip(np.rint(uv).astype(int), 0, [CAM.width - 1, CAM.height - 1])
    z = depth_from[ui[:, 1], ui[:, 0]].astype(np.float64)
    p = np.stack([(uv[:, 0] - CAM.cx) / CAM.fx * z, (uv[:, 1] - CAM.cy) / CAM.fy * z, z], 1)
    M = np.linalg.inv(T_to) @ T_from
    q = p @ M[:3, :3].T + M[:3, 3]
    return np.stack([CAM.fx * q[:, 0] / q[:, 2] + CAM.cx, CAM.fy * q[:, 1] / q[:, 2] + CAM.cy], 1)


@pytest.mark.parametrize("rescue", [False, True])
def test_pairwise_rescue_tracks_what_the_keyframe_lost_from_the_previous_frame(
        rescue: bool) -> None:
    # 10 deg of roll per frame: two frames from the keyframe, Lucas-Kanade's translation model
    # loses most of the keyframe's patches (20 deg of in-patch rotation), while one frame's
    # 10 deg still tracks; with pairwise_rescue the lost ones are tracked from the previous
    # frame, to their true positions
    th = OdometryThresholds(min_features=80, pairwise_rescue=rescue)
    poses = [pose(0.0, 0.05 * k, 1.6, 0.0, 25.0, 10.0 * k) for k in range(3)]
    vo = VisualOdometry(CAM, th, initial_T_world_cam=poses[0])
    prev = None
    frames = [render(T) for T in poses]
    for k, (T, (gray, depth)) in enumerate(zip(poses, frames, strict=True)):
        ts = k * 66_666_667
        r = vo.update(gray, depth, ts, gyro=_gyro(prev[1], T, prev[0], ts) if prev else [])
        prev = (ts, T)
    assert r.flow_cur_px is not None and r.flow_prev_px is not None
    n = len(r.flow_cur_px)
    if not rescue:
        assert n < th.min_features and not r.ok and r.reason.startswith("only")
        return
    assert n >= 2 * th.min_features
    truth = _project(poses[1], poses[2], r.flow_prev_px.astype(np.float64), frames[1][1])
    err = np.linalg.norm(r.flow_cur_px - truth, axis=1)
    assert float(np.median(err)) < 0.5, float(np.median(err))
