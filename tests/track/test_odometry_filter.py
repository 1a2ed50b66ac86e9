"""The odometry's attitude filter: gyro integration, gyro-bias estimation, photometric gain;
the gravity quality's weight; the accelerometer-carried velocity."""

from __future__ import annotations

import numpy as np

from assistant.settings import OdometryThresholds
from assistant.track.odometry import (
    VisualOdometry,
    integrate_gyro,
    predicted_height_change,
    rotation_angle_deg,
    so3_exp,
    translation_given_rotation,
    vertical_trend_mps,
)
from assistant.types import ImuSample
from tests.track.test_odometry import CAM, _gyro, _walk, pose, render


def _ramp_samples(t0: int, t1: int, h_ns: int, a: float) -> list[ImuSample]:
    return [ImuSample(int(t), (0.0, 0.0, 9.81), (0.0, a * t * 1e-9, 0.0))
            for t in range(t0 + h_ns, t1 + 1, h_ns)]


def test_integrate_gyro_is_exact_for_a_linear_rate() -> None:
    # rate a*t about y from 0.1 s to 0.2 s, samples every 5 ms: angle a/2 (t1^2 - t0^2)
    a, t0, t1, h = 2.0, 100_000_000, 200_000_000, 5_000_000
    prev = ImuSample(t0, (0.0, 0.0, 9.81), (0.0, a * t0 * 1e-9, 0.0))
    samples = _ramp_samples(t0, t1, h, a)
    R = integrate_gyro(samples, t0, t1, previous=prev)
    exact = np.degrees(a / 2 * (0.2 ** 2 - 0.1 ** 2))
    assert R is not None and abs(rotation_angle_deg(R) - exact) < 1e-9
    # a sample-and-hold integration (each sample's rate over the interval before it) errs by
    # a h (t1 - t0) / 2 here: the case the linear interpolation exists for
    hold = sum(s.gyro_radps[1] * h * 1e-9 for s in samples)
    assert abs(np.degrees(hold) - exact) > 1e-3
    # the bias is subtracted in the IMU frame
    Rb = integrate_gyro(samples, t0, t1, bias_radps=np.array([0.0, 0.1, 0.0]), previous=prev)
    assert Rb is not None
    assert abs(rotation_angle_deg(Rb) - (exact - np.degrees(0.1 * 0.1))) < 1e-9


def test_translation_given_rotation_recovers_the_translation() -> None:
    rng = np.random.default_rng(0)
    X = rng.uniform([-1, -1, 2], [1, 1, 6], (50, 3))
    R = so3_exp(np.array([0.01, -0.03, 0.02]))
    t = np.array([0.05, -0.02, -0.1])
    P = X @ R.T + t
    img = np.stack([CAM.fx * P[:, 0] / P[:, 2] + CAM.cx, CAM.fy * P[:, 1] / P[:, 2] + CAM.cy], 1)
    est = translation_given_rotation(X, img, CAM.K, R, np.zeros(3), iterations=5)
    np.testing.assert_allclose(est, t, atol=1e-6)


def _biased(samples: list[ImuSample], b: np.ndarray) -> list[ImuSample]:
    return [ImuSample(s.timestamp_ns, s.accel_mps2, tuple(np.asarray(s.gyro_radps) + b))
            for s in samples]


def test_gyro_bias_is_estimated_and_carries_a_blackout() -> None:
    """A gyro with a bias of ~1.5 deg/s: vision over 3 s teaches the filter the bias, so that
    through 8 blank frames (0.5 s) the predicted rotation stays within 0.1 deg. Integrating
    the raw gyro over the gap would be off by 0.8 deg."""
    b = np.radians(np.array([0.8, -1.2, 0.6]))
    walk = _walk(n=54, turn_deg_s=10.0)
    th = OdometryThresholds(gyro_bias_sigma_dps=3.0)
    vo = VisualOdometry(CAM, th, initial_T_world_cam=walk[0][1])
    prev = walk[0]
    results = []
    for k, (ts, T) in enumerate(walk):
        gray, depth = render(T)
        if k >= 46:
            gray = np.full_like(gray, 128)
            depth = np.full_like(depth, np.nan)
        gyro = _biased(_gyro(prev[1], T, prev[0], ts), b) if ts > prev[0] else []
        results.append(vo.update(gray, depth, ts, gyro=gyro))
        prev = (ts, T)
    assert all(r.ok for r in results[:46]) and not any(r.ok for r in results[46:])
    assert np.degrees(np.linalg.norm(vo.bias_cam - b)) < 0.15, np.degrees(vo.bias_cam)
    # rotation through the blackout, relative to its start
    R0 = results[45].T_world_cam[:3, :3]
    R1 = results[-1].T_world_cam[:3, :3]
    rel_est = R0.T @ R1
    rel_true = walk[45][1][:3, :3].T @ walk[-1][1][:3, :3]
    assert rotation_angle_deg(rel_est.T @ rel_true) < 0.1
    raw_err = np.degrees(np.linalg.norm(b)) * (walk[-1][0] - walk[45][0]) * 1e-9
    assert raw_err > 0.7


def test_photometric_gain_keeps_tracks_through_an_exposure_change() -> None:
    """From the third frame on the images are 8 % brighter (auto-exposure): with the gain
    compensation Lucas-Kanade keeps its tracks; without it most fail the forward-backward check
    at once."""
    walk = _walk(n=3)
    inliers = {}
    for on in (True, False):
        vo = VisualOdometry(CAM, OdometryThresholds(photometric_gain=on),
                            initial_T_world_cam=walk[0][1])
        prev = walk[0]
        out = []
        for k, (ts, T) in enumerate(walk):
            gray, depth = render(T)
            if k == 2:
                gray = np.clip(gray.astype(np.float32) * 1.08, 0, 255).astype(np.uint8)
            gyro = _gyro(prev[1], T, prev[0], ts) if ts > prev[0] else []
            out.append(vo.update(gray, depth, ts, gyro=gyro).n_inliers)
            prev = (ts, T)
        inliers[on] = out
    assert inliers[True][2] > 0.8 * inliers[True][1]
    assert inliers[False][2] < 0.5 * inliers[False][1]


def _bob(t: np.ndarray, slope: float, f_hz: float = 1.8, amp_m: float = 0.02) -> np.ndarray:
    """Head height of a walker: a trend plus the once-per-step bob."""
    return 1.7 + slope * t + amp_m * np.sin(2 * np.pi * f_hz * t + 0.4)


def test_walking_model_predicts_the_head_bob_through_a_gap() -> None:
    """Heights measured at 20 fps for 1.2 s, then vision fails for 0.2 s. The constant-velocity
    prediction (the last measured vertical velocity) is off by the bob's full rate over the
    gap; the trend alone by the bob's displacement; trend + harmonic by about nothing."""
    rng = np.random.default_rng(0)
    for slope in (0.0, 0.25):  # flat ground and a climb
        t = np.arange(0.0, 1.2, 0.05)
        z = _bob(t, slope) + 0.001 * rng.standard_normal(len(t))
        hist = list(zip(t.tolist(), z.tolist(), strict=True))
        assert abs(vertical_trend_mps(hist, 0.6) - slope) < 0.04  # type: ignore[operator]
        t0, t1 = float(t[-1]), float(t[-1]) + 0.2
        true = float(_bob(np.array([t1]), slope)[0] - _bob(np.array([t0]), slope)[0])
        cv = (z[-1] - z[-2]) / 0.05 * 0.2  # constant velocity from the last two poses
        pred = predicted_height_change(hist, t0, t1, 0.6, 1.2, 2.6)
        assert pred is not None
        assert abs(pred - true) < 0.004
        assert abs(cv - true) > 3 * abs(pred - true)
    # too short a history: no model
    assert predicted_height_change([(0.0, 1.7), (0.05, 1.7), (0.1, 1.7)], 0.1, 0.15, 0.6,
                                   1.2, 2.6) is None
    # no bob (standing): the trend, zero
    flat = [(0.05 * k, 1.7) for k in range(30)]
    assert abs(predicted_height_change(flat, 1.45, 1.5, 0.6, 1.2, 2.6)) < 1e-9  # type: ignore[arg-type]


def _accelerating(n: int, fps: float = 15.0, v0: float = 0.5, a: float = 0.6):
    """A walker speeding up along +y (gait start) at constant attitude: frames and, per frame,
    IMU samples whose accelerometer reads the specific force of that motion."""
    out = []
    for k in range(n):
        t = k / fps
        out.append((int(round(t * 1e9)), pose(0.0, v0 * t + 0.5 * a * t * t, 1.7, 0.0, 25.0)))
    R = out[0][1][:3, :3]
    f = tuple(R.T @ np.array([0.0, a, 9.80665]))  # R_cam_world (a_world - g_world)

    def imu(t0: int, t1: int) -> list[ImuSample]:
        return [ImuSample(int(t), f, (0.0, 0.0, 0.0))
                for t in np.linspace(t0, t1, 14)[1:].astype(np.int64)]
    return out, imu


def test_accelerometer_carries_the_velocity_through_a_gap() -> None:
    """A walker accelerating at 0.6 m/s^2; vision fails for the last 6 frames (0.4 s). The
    smoothed velocity between measured poses lags the speed-up and the predicted track falls
    short; the accelerometer-carried velocity does not."""
    walk, imu = _accelerating(36)
    err = {}
    for gain in (0.0, 0.5):
        vo = VisualOdometry(CAM, OdometryThresholds(accel_velocity_gain=gain),
                            initial_T_world_cam=walk[0][1])
        prev = walk[0][0]
        for k, (ts, T) in enumerate(walk):
            gray, depth = render(T)
            if k >= 30:
                gray = np.full_like(gray, 128)
                depth = np.full_like(depth, np.nan)
            r = vo.update(gray, depth, ts, imu=imu(prev, ts) if ts > prev else [])
            prev = ts
        assert not r.ok
        err[gain] = float(np.linalg.norm(r.T_world_cam[:3, 3] - walk[-1][1][:3, 3]))
    assert err[0.5] < 0.02, err
    assert err[0.0] > 2 * err[0.5], err


def test_gravity_quality_weights_the_gravity_update() -> None:
    """A standing camera given a gravity 2 deg off the truth: the attitude leans toward it
    more with quality 1 than with quality 0.6, and not at all below gravity_min_quality
    (the same as without gravity)."""
    T = pose(0.0, 0.0, 1.7, 0.0, 25.0)
    g_true = T[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    g_off = so3_exp(np.radians([2.0, 0.0, 0.0])) @ g_true
    gray, depth = render(T)
    th = OdometryThresholds(initial_attitude_sigma_deg=0.05)  # a confident start
    tilt = {}
    for q in (1.0, 0.6, 0.4, None):
        vo = VisualOdometry(CAM, th, initial_T_world_cam=T)
        for k in range(8):
            ts = int(k * 1e9 / 15)
            if q is None:
                r = vo.update(gray, depth, ts, imu=_gyro(T, T, ts - 66_666_666, ts) if k else [])
            else:
                r = vo.update(gray, depth, ts, gravity_cam=g_off, gravity_quality=q,
                              imu=_gyro(T, T, ts - 66_666_666, ts) if k else [])
        tilt[q] = rotation_angle_deg(r.T_world_cam[:3, :3].T @ T[:3, :3])
    assert tilt[1.0] > 1.5 * tilt[0.6] > 0.0, tilt
    assert tilt[0.4] == tilt[None] < 0.05, tilt
