"""Gravity estimation: IMU complementary filter and ground-plane RANSAC fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assistant.sensing.gravity import (
    GroundPlaneGravity,
    ImuGravityFilter,
    angle_deg,
    fit_floor,
    strided_points,
)
from assistant.settings import GravityThresholds
from assistant.types import ImuSample
from tests.detect.stair_scene import CAMERA, camera_pose, gravity_cam, render, stairs

TH = GravityThresholds()


def walking_imu(seconds: float = 20.0, rate_hz: float = 200.0, seed: int = 0,
                gyro_bias: float = 0.01, accel_amp: float = 2.5
                ) -> tuple[list[ImuSample], np.ndarray]:
    """IMU samples of a walking head (pitch/roll sway, turning, heel-strike accelerations)
    and the true gravity direction in the IMU frame at every sample."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(0.0, seconds, dt)
    step_hz = 1.9
    pitch = np.radians(20 + 6 * np.sin(2 * np.pi * 0.3 * t) + 2 * np.sin(2 * np.pi * step_hz * t))
    roll = np.radians(3 * np.sin(2 * np.pi * step_hz / 2 * t))
    yaw = np.radians(40 * np.sin(2 * np.pi * 0.05 * t))
    R = Rotation.from_euler("ZXY", np.stack([yaw, pitch, roll], 1))  # world <- imu
    acc_world = np.zeros((len(t), 3))
    acc_world[:, 2] = accel_amp * np.sin(2 * np.pi * step_hz * t)
    acc_world[:, 1] = 0.4 * accel_amp * np.sin(2 * np.pi * step_hz * t + 1.0)
    spec = acc_world + np.array([0.0, 0.0, 9.80665])
    f_imu = R.inv().apply(spec) + 0.05 * rng.standard_normal((len(t), 3))
    rel = R[:-1].inv() * R[1:]
    w = np.vstack([rel.as_rotvec() / dt, np.zeros((1, 3))])
    bias = gyro_bias * rng.standard_normal(3)
    w = w + bias + 0.005 * rng.standard_normal(w.shape)
    g_true = R.inv().apply(np.array([0.0, 0.0, -1.0]))
    samples = []
    for k in range(len(t)):
        # gyro sample k holds the rate over (t_k-1, t_k]
        wk = w[k - 1] if k > 0 else np.zeros(3)
        samples.append(ImuSample(int(round(t[k] * 1e9)), tuple(f_imu[k]), tuple(wk)))
    return samples, g_true


def test_walking_error_below_targets() -> None:
    samples, g_true = walking_imu(gyro_bias=np.radians(0.2))  # BMI270-like initial gyro bias
    f = ImuGravityFilter(np.eye(3), TH)
    errs = []
    per_frame = 13  # ~15 fps
    for k in range(0, len(samples), per_frame):
        est = f.update(samples[k:k + per_frame])
        assert est is not None
        j = min(k + per_frame, len(samples)) - 1
        if k > 400:  # after 2 s of convergence
            errs.append(angle_deg(est.gravity_cam, g_true[j]))
    # harsher than the simulator (±2.5 m/s² vertical, ±1 m/s² fore-aft at the step frequency):
    # the targets (median 1, p95 3 deg) are measured on simulated walks by
    # benchmarks/bench_gravity.py; here a slightly looser median bound
    assert np.median(errs) < 1.2
    assert np.percentile(errs, 95) < 3.0


def test_gyro_only_would_drift_accel_only_would_shake() -> None:
    """The filter beats both of its inputs alone (so neither part is dead code)."""
    samples, g_true = walking_imu(gyro_bias=0.03, seed=2)
    acc_err = [angle_deg(-np.asarray(s.accel_mps2), g) for s, g in zip(samples, g_true,
                                                                       strict=True)]
    f = ImuGravityFilter(np.eye(3), TH)
    errs = []
    for k in range(0, len(samples), 13):
        est = f.update(samples[k:k + 13])
        errs.append(angle_deg(est.gravity_cam, g_true[min(k + 13, len(samples)) - 1]))
    assert np.median(errs[30:]) < 0.5 * np.median(acc_err)
    gyro_only = ImuGravityFilter(np.eye(3), GravityThresholds(accel_gate_mps2=0.0))
    e2 = []
    for k in range(0, len(samples), 13):
        est = gyro_only.update(samples[k:k + 13])
        e2.append(angle_deg(est.gravity_cam, g_true[min(k + 13, len(samples)) - 1]))
    assert np.median(errs[-50:]) < np.median(e2[-50:])


def test_extrinsics_none_and_prior() -> None:
    R = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    f = ImuGravityFilter(R, TH)
    assert f.update([]) is None
    still = [ImuSample(i * 5_000_000, (0.0, 0.0, 9.81), (0.0, 0.0, 0.0)) for i in range(20)]
    est = f.update(still)
    assert est is not None and est.source == "imu"
    np.testing.assert_allclose(est.gravity_cam, R @ np.array([0.0, 0.0, -1.0]), atol=1e-9)
    again = f.update([])
    assert again is not None and again.source == "prior" and again.quality <= est.quality
    nan = ImuSample(10**9, (np.nan, 0.0, 9.81), (0.0, 0.0, 0.0))
    assert f.update([nan]).source == "prior"
    with pytest.raises(ValueError, match="rotation"):
        ImuGravityFilter(np.ones((3, 3)), TH)


@pytest.mark.parametrize("pitch", [15.0, 35.0])
def test_ground_plane_with_stairs_and_noise(pitch: float) -> None:
    rects, _ = stairs("up", n=4)
    T = camera_pose(1.6, pitch, yaw_deg=10.0)
    z = render(rects, T, noise_rel=0.003, seed=1)
    gp = GroundPlaneGravity(CAMERA, TH)
    est = gp.update(z)
    assert est.source == "ground_plane"
    assert angle_deg(est.gravity_cam, gravity_cam(T)) < 1.0
    # tracking: the head pitches 5 degrees more, seeded by the previous estimate
    T2 = camera_pose(1.6, pitch + 5.0, yaw_deg=10.0)
    z2 = render(rects, T2, noise_rel=0.003, seed=2)
    for _ in range(4):
        est = gp.update(z2)
    assert angle_deg(est.gravity_cam, gravity_cam(T2)) < 1.0


def test_ground_plane_without_floor_keeps_prior() -> None:
    T = camera_pose(1.6, 0.0)
    wall = render([(1, 2.0, (-50.0, 50.0), (-50.0, 50.0))], T)  # only a wall in view
    prior = gravity_cam(T)
    gp = GroundPlaneGravity(CAMERA, TH, prior_gravity_cam=prior)
    est = gp.update(wall)
    assert est.source == "prior" and est.quality == 0.0
    np.testing.assert_allclose(est.gravity_cam, prior, atol=1e-12)
    empty = gp.update(np.full_like(wall, np.nan))
    assert empty.source == "prior"


# ---- the floor term of the IMU filter ----------------------------------------------------

FLOOR: list = [(2, 0.0, (-40.0, 40.0), (-40.0, 80.0))]  # a level floor at z = 0


def _disparity_noise(z: np.ndarray, sigma_px: float, seed: int) -> np.ndarray:
    """Depth with Gaussian disparity noise (what a stereo matcher's error is)."""
    fb = CAMERA.fx * CAMERA.baseline_m
    d = fb / z + sigma_px * np.random.default_rng(seed).standard_normal(z.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, fb / d, np.nan).astype(np.float32)


def _pitch_err_deg(n: np.ndarray, g: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(n[2], n[1]) - np.arctan2(g[2], g[1])))


def test_fit_floor_unbiased_under_disparity_noise() -> None:
    """The floor fills most of the view: a median cut along gravity would keep only the points
    whose noise put them low (far ones most) and tilt the plane; the banded cut and the fit in
    inverse depth do not."""
    T = camera_pose(1.7, 30.0)
    g = gravity_cam(T)
    z = render(FLOOR, T)
    pts = [strided_points(_disparity_noise(z, 0.15, s), CAMERA, 8, 4.0) for s in range(8)]

    def mean_err(band_m: float) -> float:
        rng = np.random.default_rng(0)
        errs = []
        for p in pts:
            f = fit_floor(p, g, max_deviation_deg=10.0, inlier_m=0.03, iterations=30,
                          max_points=4000, rng=rng, band_m=band_m)
            assert f is not None
            errs.append(_pitch_err_deg(f.normal_cam, g))
        return float(np.mean(errs))

    assert abs(mean_err(0.4)) < 0.05
    assert abs(mean_err(-1e9)) > 0.1  # the plain median cut (band_m = -inf) is biased
    f = fit_floor(strided_points(z, CAMERA, 8, 4.0), g, max_deviation_deg=10.0, inlier_m=0.03,
                  iterations=30, max_points=4000, rng=np.random.default_rng(1))
    assert f is not None and abs(f.distance_m - 1.7) < 1e-3 and angle_deg(f.normal_cam, g) < 0.01


def _accelerating_walk(seconds: float = 12.0, rate_hz: float = 200.0, fps: float = 15.0):  # noqa: ANN202
    """A camera at constant attitude starting (+0.8 m/s^2 for 1.5 s) and stopping (-0.8 m/s^2):
    the walker's gait initiation, which tilts the accelerometer's gravity by 4.7 deg. Returns
    per-frame IMU sample lists and the frame times."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, seconds, 1.0 / rate_hz)
    a_fwd = np.where((t > 2.0) & (t < 3.5), 0.8, 0.0) - np.where((t > 8.0) & (t < 9.5), 0.8, 0.0)
    T = camera_pose(1.7, 30.0)
    R = T[:3, :3]  # world <- cam (the IMU is the camera here)
    spec_world = np.stack([np.zeros_like(t), a_fwd, np.full_like(t, 9.80665)], axis=1)
    f_cam = spec_world @ R + 0.02 * rng.standard_normal((len(t), 3))
    w = np.radians(0.05) + 0.002 * rng.standard_normal((len(t), 3))
    samples = [ImuSample(int(round(tk * 1e9)), tuple(f), tuple(wk))
               for tk, f, wk in zip(t, f_cam, w, strict=True)]
    frames = np.arange(0.0, seconds, 1.0 / fps)
    per_frame, j = [], 0
    for tf in frames:
        k = j
        while k < len(samples) and samples[k].timestamp_ns <= tf * 1e9:
            k += 1
        per_frame.append(samples[j:k])
        j = k
    return per_frame, T


def test_floor_term_removes_the_gait_initiation_tilt() -> None:
    per_frame, T = _accelerating_walk()
    g_true = gravity_cam(T)
    depths = [_disparity_noise(render(FLOOR, T), 0.1, s) for s in range(4)]
    imu_only = ImuGravityFilter(np.eye(3), TH)
    floor = ImuGravityFilter(np.eye(3), TH, camera=CAMERA)
    e_imu, e_floor, used = [], [], 0
    for k, s in enumerate(per_frame):
        a = imu_only.update(s)
        b = floor.update(s, depths[k % 4])
        used += floor.floor_used
        if k > 15:
            e_imu.append(angle_deg(a.gravity_cam, g_true))
            e_floor.append(angle_deg(b.gravity_cam, g_true))
    assert max(e_imu) > 1.5  # the accelerometer alone is pulled by the walker's acceleration
    assert max(e_floor) < 0.6
    assert np.median(e_floor) < 0.2
    assert used > 0.9 * len(per_frame)


def test_floor_term_ignores_a_ramp_and_needs_a_camera() -> None:
    """A floor tilted 6 deg from gravity (a ramp) disagrees with the IMU and is not used."""
    per_frame, T = _accelerating_walk(seconds=4.0)
    g_true = gravity_cam(T)
    ramp = render(FLOOR, camera_pose(1.7, 36.0))  # the floor seen 6 deg off gravity
    f = ImuGravityFilter(np.eye(3), TH, camera=CAMERA)
    for s in per_frame[:25]:  # before the walker starts to accelerate
        est = f.update(s, ramp)
        assert not f.floor_used
    assert f.last_floor is not None  # found, but disagreeing
    assert angle_deg(est.gravity_cam, g_true) < 0.3
    with pytest.raises(ValueError, match="camera"):
        no_cam = ImuGravityFilter(np.eye(3), TH)
        no_cam.update(per_frame[29])
        no_cam.update(per_frame[30], ramp)
    # the camera may instead come with the depth
    with_cam = ImuGravityFilter(np.eye(3), TH)
    with_cam.update(per_frame[29])
    with_cam.update(per_frame[30], ramp, camera=CAMERA)
    assert with_cam.last_floor is not None and not with_cam.floor_used


def test_floor_term_ignores_a_narrow_strip() -> None:
    """Near the stairs the floor fit can land on one tread: a strip 0.28 m deep, whose tilt
    across the strip its inliers fix only weakly (approach-up seed 10: 0.7-1.8 deg off). The
    inliers' spread across the strip (about 0.08 m) is far below a floor's, and the filter does
    not use such a fit; the same camera over the open floor does."""
    T = camera_pose(1.7, 30.0)
    strip: list = [(2, 0.0, (-0.9, 0.9), (2.0, 2.28))]  # one tread-sized patch of level ground
    z_strip = _disparity_noise(render(strip, T), 0.1, 0)
    z_floor = _disparity_noise(render(FLOOR, T), 0.1, 0)
    g = gravity_cam(T)
    rng = np.random.default_rng(0)
    kw = dict(max_deviation_deg=10.0, inlier_m=0.03, iterations=30, max_points=4000, rng=rng)
    fs = fit_floor(strided_points(z_strip, CAMERA, 8, 4.0), g, **kw)  # type: ignore[arg-type]
    ff = fit_floor(strided_points(z_floor, CAMERA, 8, 4.0), g, **kw)  # type: ignore[arg-type]
    assert fs is not None and ff is not None
    assert 0.05 < fs.spread_m < 0.1  # a uniform 0.28 m strip: 0.28 / sqrt(12) = 0.081 m
    assert ff.spread_m > 0.5
    per_frame, _ = _accelerating_walk(seconds=2.0)
    on_strip = ImuGravityFilter(np.eye(3), TH, camera=CAMERA)
    on_floor = ImuGravityFilter(np.eye(3), TH, camera=CAMERA)
    used_strip = used_floor = 0
    for s in per_frame[:20]:
        on_strip.update(s, z_strip)
        on_floor.update(s, z_floor)
        used_strip += on_strip.floor_used
        used_floor += on_floor.floor_used
    assert on_strip.last_floor is not None and used_strip == 0
    assert used_floor >= 18


def test_quality_falls_with_the_time_since_the_floor() -> None:
    """Quality 1 on frames whose floor corrected the filter; once the floor is gone it falls
    monotonically toward quality_floor_deg / quality_accel_deg, which an IMU-only filter
    reports throughout (the expected error of the accelerometer-only estimate)."""
    per_frame, T = _accelerating_walk(seconds=6.0)
    floor_depth = _disparity_noise(render(FLOOR, T), 0.1, 0)
    no_floor = np.full_like(floor_depth, np.nan)
    with_floor = ImuGravityFilter(np.eye(3), TH, camera=CAMERA)
    imu_only = ImuGravityFilter(np.eye(3), TH)
    low = TH.quality_floor_deg / TH.quality_accel_deg
    q_on, q_off = [], []
    for k, s in enumerate(per_frame):
        b = imu_only.update(s)
        a = with_floor.update(s, floor_depth if k < 45 else no_floor)
        if k > 0:
            assert b is not None and b.quality == pytest.approx(low)
        if 10 <= k < 45:
            assert with_floor.floor_used
            q_on.append(a.quality)
        elif k >= 45:
            q_off.append(a.quality)
    assert min(q_on) == pytest.approx(1.0)
    assert all(x > y for x, y in zip(q_off, q_off[1:], strict=False))
    assert q_off[0] < 1.0 and q_off[-1] == pytest.approx(low, abs=0.02)


def test_floor_term_does_not_follow_a_gentle_ramp() -> None:
    """A level floor, then a floor seen 1.5 deg off (the foot of a ramp, part floor part
    incline), 3 deg, then 4.5 deg off (the ramp itself), each within floor_agree_deg of a state
    already pulled toward the last. Vetted only against its own state the floor term follows
    the ramp step by step (ramp seed 43: 4 deg off); vetted also against the
    accelerometer-only state, which the floor never moves, it lets the ramp itself go."""
    import dataclasses

    per_frame, T = _accelerating_walk(seconds=9.0)
    per_frame = per_frame[:20] + per_frame[60:]  # skip the gait start: the IMU at rest
    g_true = gravity_cam(T)
    flat = _disparity_noise(render(FLOOR, T), 0.1, 0)
    foot = _disparity_noise(render(FLOOR, camera_pose(1.7, 31.5)), 0.1, 1)
    mid = _disparity_noise(render(FLOOR, camera_pose(1.7, 33.0)), 0.1, 3)
    ramp = _disparity_noise(render(FLOOR, camera_pose(1.7, 34.5)), 0.1, 2)
    err = {}
    for vet in (0.0, TH.floor_acc_agree_deg):
        f = ImuGravityFilter(np.eye(3), dataclasses.replace(TH, floor_acc_agree_deg=vet),
                             camera=CAMERA)
        e = []
        for k, s in enumerate(per_frame):
            est = f.update(s, flat if k < 15 else foot if k < 35 else mid if k < 55 else ramp)
            e.append(angle_deg(est.gravity_cam, g_true))
        err[vet] = max(e)
    assert err[0.0] > 3.5, err  # followed the ramp nearly all the way
    # the foot and the 3 deg stretch lie within the vet's 3 deg and are partly followed
    assert err[TH.floor_acc_agree_deg] < 2.5, err
