"""Visual odometry from the gray + depth stream, with a gyro prior and gravity for roll/pitch.

The line map of Harms et al. 2015 (Sec. III D) needs the camera motion between frames to hold
its tracks in a fixed world frame; the paper uses stereo visual odometry for this. This module
is a keyframe-based 3D-2D odometry in the usual form (Nister, Naroditsky, Bergen, "Visual
odometry", CVPR 2004; Scaramuzza & Fraundorfer, "Visual Odometry Part I", IEEE RAM 2011,
Sec. "3D-to-2D: motion from 3D structure"), whose attitude is an error-state Kalman filter on
the gyro:

1. *Features*: Shi-Tomasi corners (Shi & Tomasi, "Good features to track", CVPR 1994,
   ``cv2.goodFeaturesToTrack``) on a keyframe, only where the depth is valid, inside the
   odometry range and locally smooth (no depth discontinuity within the window), back-projected
   to 3D with the keyframe's depth averaged in inverse depth over that window
   (:func:`smoothed_depth`). Noise in the 3D points is noise in the regressor of the pose fit:
   image flow is proportional to t / Z, and with noisy 1 / Z a least-squares fit shrinks t by
   var(1/Z) / (var(1/Z) + var(noise)) (regression dilution; Fuller, *Measurement Error Models*,
   1987, Sec. 1.1). On the simulator that shrank forward motion by about 2 % and tilted the
   track upward; averaging the disparity over a 7x7 window cuts the drift of approach-up seed 2
   from 1.87 % to 0.31 % of the distance walked.
2. *Tracking*: pyramidal Lucas-Kanade (Bouguet's pyramidal implementation,
   ``cv2.calcOpticalFlowPyrLK``) from the keyframe image to the current one, started at the
   previous frame's positions (so Lucas-Kanade errors do not accumulate frame to frame), with a
   forward-backward consistency check. The current image is first scaled to the keyframe's
   mean gray level (a global gain, the one-parameter case of the affine photometric model of
   Jin, Favaro & Soatto, "Real-time feature tracking and outlier rejection with changes in
   illumination", ICCV 2001): auto-exposure hunting (2-6 % per frame in the simulator) broke
   the brightness-constancy assumption and lost up to half of the tracks in one frame.
   *Pairwise rescue* (``pairwise_rescue``): a frame whose keyframe track leaves fewer than
   ``min_features`` tracks the lost features from the previous frame instead (the same
   pyramidal Lucas-Kanade and forward-backward check between the two consecutive images;
   the 3D points stay the keyframe's). Lucas-Kanade's translation-only patch model breaks
   when a patch deforms too much between the keyframe and the frame: on a rendered escalator
   approach (cache4 escalator-up 14 walking, frame 20) the near speckled floor's perspective
   change over two frames lost 229 of 247 tracks while a one-frame track kept them. Only
   then: frame-to-frame tracks carry their error on, and rescuing every lost track raised
   the heading drift of climb-up seed 1 from 0.01 to 0.64 deg per 10 m.
3. *Pose*: RANSAC PnP (``cv2.solvePnPRansac``) of the keyframe 3D points against their current
   image positions, started from the prediction (gyro rotation + constant velocity), then
   refined on the inliers with Levenberg-Marquardt (``cv2.solvePnPRefineLM``).
4. *Attitude filter*: a multiplicative (error-state) Kalman filter on the attitude and the gyro
   bias (Markley, "Attitude error representations for Kalman filtering", JGCD 26(2), 2003;
   Trawny & Roumeliotis, "Indirect Kalman filter for 3D attitude estimation", TR 2005-002,
   Sec. 3-4), with the keyframe's attitude as a stochastic clone (Roumeliotis & Burdick,
   "Stochastic cloning", ICRA 2002) because PnP measures the rotation *relative to the
   keyframe*. State error: world-frame attitude error (3), camera-frame gyro bias error (3),
   keyframe attitude error (3).

   - Prediction: the bias-corrected gyro, integrated with the rate interpolated linearly
     between samples (:func:`integrate_gyro`); the old sample-and-hold integration erred by
     0.02 deg per frame (0.07 deg at a head turn), ten times the gyro's white noise.
   - PnP update: residual ``log(R_kf R_ck^T R_pred^T)``, Jacobian ``[I, 0, -I]``, noise
     ``pnp_rot_sigma_deg + pnp_rot_sigma_deg_per_m * |t|`` (depth errors of the keyframe grow
     with the baseline). The translation is then re-solved with the fused rotation held fixed
     (:func:`translation_given_rotation`): yaw and sideways motion are nearly ambiguous in PnP.
   - Gravity update: the gravity estimate in the world, ``R g``, should be (0, 0, -1);
     residual ``R g - (0, 0, -1)``, Jacobian ``[[d]x, 0, 0]`` (rank 2: no heading), noise
     ``gravity_sigma_deg / quality`` with the estimate's ``GravityEstimate.quality`` (the
     pipeline passes it; for the IMU filter it is the floor-aided error over the expected
     error, see :mod:`assistant.sensing.gravity`), skipped below ``gravity_min_quality``.
     This keeps roll and pitch honest and, through the filter's correlations, estimates two
     of the three bias components. Why the quality: with one fixed noise (1 deg) the attitude
     followed the floor-aided gravity (0.27 deg rms) too loosely while walking and the
     accelerometer-only gravity of the stop at the stairs (0.8 deg) too closely; on
     approach-up seed 10, looking 30-50 deg down at the first step, that tilt leaked into the
     optical axis's heading (1.05 deg per 10 m, the evaluator's heading).

   Why: the simulated gyro (the OAK-D's BMI270 model) has a bias of about 0.2 deg/s per axis,
   which the old odometry never estimated; it used the gyro only as a gate, took the rotation
   from single-frame PnP and chained the PnP errors over 35-70 keyframes per walk (0.5-0.7 deg
   of heading on the short walks). With the bias known to ~0.03 deg/s, the gyro carries the
   rotation between keyframes and PnP only removes the slow drift.
   *Gyro gate*: a PnP rotation further than ``gyro_gate_deg`` from the (bias-corrected) gyro
   prediction is rejected: on the zebra crossing (stripes on dark asphalt) PnP gave per-frame
   rotation errors of 0.7-3.3 deg. Good frames disagree by 0.05-0.15 deg; a 1 deg gate let
   through a 20-inlier solution 0.8 deg off on crossing seed 41 whose centre was 5 cm short
   of the true 8 cm step (the stripes' repeated corners mistracked alike), so the gate is
   0.5 deg. Before the accelerometer carried the velocity, the smoothed velocity lagged the
   walker's gait start by 10-15 % and the predicted frames of the crossing's vision gaps fell
   0.1-0.12 m short over the walk (crossing seeds 1 and 41).
   *Motion gate*: a walking head cannot jump. A PnP position further than
   ``translation_gate_m + translation_gate_mps * t`` from the constant-velocity prediction
   (``t``: time since the last measured pose) is rejected like a gyro-gate failure (Scaramuzza
   & Fraundorfer, "Visual Odometry Part II", IEEE RAM 2012, Sec. "Outlier removal": motion
   constraints to reject wrong solutions). On approach-up seed 8 RANSAC PnP once accepted a
   0.33 m backward step during a 0.07 m forward one (8.4 % drift of that walk).
   When vision fails the pose is predicted: bias-corrected gyro rotation, the horizontal
   velocity carried by the accelerometer (:meth:`VisualOdometry._world_accel`: the specific
   force rotated into the world, gravity added back; a complementary filter pulls it toward
   the velocity between measured poses with ``accel_velocity_gain`` per measured frame, so the
   correction after a predicted stretch does not become a velocity spike; Higgins, "A
   comparison of complementary and Kalman filtering", IEEE TAES 11(3), 1975) and the height
   from the *walking model*
   (:func:`predicted_height_change`: a trend plus one harmonic of the step frequency, fitted
   to the measured heights of the last ``vertical_window_s``). Carrying the head bob's last
   vertical velocity through the gap lifted crossing seed 1 by 0.3 m over 12 m.
   *Keyframe retry*: a frame whose pose is not measured keeps the keyframe for up to
   ``keyframe_retry_frames`` frames while its features are still tracked, so the next frame is
   measured against the keyframe's known pose and the prediction's error of the gap is not
   frozen into a keyframe taken at a predicted pose.

The world frame is built from the first frame: z up from the initial gravity (or the given
initial pose), the camera's initial heading is +y, origin at the first camera centre.
A new keyframe is taken when too few features survive or the camera moved far from the
keyframe; tracking against a keyframe, not frame to frame, keeps drift down.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.settings import OdometryThresholds
from assistant.types import CameraModel, ImuSample

G_MPS2 = 9.80665  # standard gravity
# a walking head's horizontal acceleration stays within about +-3 m/s^2 (heel strikes); a frame
# whose mean reads more than this is a wrong IMU extrinsic or a knock, not walking
MAX_WALK_ACCEL_MPS2 = 5.0

__all__ = ["OdometryResult", "VisualOdometry", "world_from_gravity", "integrate_gyro", "so3_exp",
           "rotation_angle_deg", "smoothed_depth", "translation_given_rotation",
           "vertical_trend_mps", "predicted_height_change"]


@dataclass(frozen=True)
class OdometryResult:
    """Pose of the current camera.

    Attributes
    ----------
    T_world_cam : ndarray, shape (4, 4)
        Camera-to-world transform (world z up).
    n_inliers : int
        PnP inliers (0 on the first frame and when vision failed).
    quality : float
        In [0, 1]: inlier share times a reprojection-error term; 1.0 on the first frame.
    ok : bool
        False when the pose was only predicted (gyro / constant velocity), not measured.
    keyframe : bool
        This frame became the keyframe.
    reason : str
        Why ``ok`` is False ("" otherwise).
    flow_prev_px, flow_cur_px : ndarray, shape (N, 2), optional
        The features tracked into this frame: their positions in the previous frame (where
        the tracking started) and in this one, pixels; None on the first frame and when
        nothing was tracked. The escalator check reads them (with ``flow_inlier``) as the
        static scene of this frame pair instead of tracking corners of its own.
    flow_inlier : ndarray, shape (N,) bool, optional
        Which of them are inliers of this frame's PnP (all False when the pose was not
        measured): the points that follow the walker's motion.
    """

    T_world_cam: np.ndarray
    n_inliers: int
    quality: float
    ok: bool
    keyframe: bool = False
    reason: str = ""
    flow_prev_px: np.ndarray | None = None
    flow_cur_px: np.ndarray | None = None
    flow_inlier: np.ndarray | None = None


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (radians), Rodrigues' formula."""
    R, _ = cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))
    return R


def rotation_angle_deg(R: np.ndarray) -> float:
    """Rotation angle (degrees) of a rotation matrix."""
    c = (float(np.trace(R)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    s = float(np.linalg.norm(v))
    c = float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return so3_exp(perp / np.linalg.norm(perp) * np.pi)
    return so3_exp(v / s * np.arctan2(s, c))


def world_from_gravity(gravity_cam: np.ndarray | None) -> np.ndarray:
    """Initial ``T_world_cam``: z up from gravity, heading (optical axis, horizontal) +y.

    Parameters
    ----------
    gravity_cam : ndarray, shape (3,), or None
        Unit gravity (pointing down) in the camera frame. None: camera assumed level.
    """
    g = np.array([0.0, 1.0, 0.0]) if gravity_cam is None else np.asarray(gravity_cam, float)
    g = g / np.linalg.norm(g)
    ez = -g  # world up, in camera coordinates
    fwd = np.array([0.0, 0.0, 1.0])
    ey = fwd - (fwd @ ez) * ez
    if np.linalg.norm(ey) < 1e-6:  # looking straight down: heading from the image's up
        up_img = np.array([0.0, -1.0, 0.0])
        ey = up_img - (up_img @ ez) * ez
    ey /= np.linalg.norm(ey)
    ex = np.cross(ey, ez)
    T = np.eye(4)
    T[:3, :3] = np.stack([ex, ey, ez], axis=0)  # rows: world axes in camera coords
    return T


def integrate_gyro(samples: Sequence[ImuSample], t0_ns: int, t1_ns: int,
                   bias_radps: np.ndarray | None = None,
                   previous: ImuSample | None = None) -> np.ndarray | None:
    """Rotation of the IMU over [t0, t1] from its gyro samples: R_imu(t0)_imu(t1).

    The rate (minus ``bias_radps``, IMU frame, if given) is interpolated linearly between the
    samples' times (held constant before the first and after the last) and integrated exactly
    for that interpolant: the interval is cut at every sample time and each piece is rotated
    by its mean rate, the rate at its midpoint (the trapezoidal rule; Savage, "Strapdown
    inertial navigation integration algorithm design part 1: attitude algorithms", JGCD 21(1),
    1998, Sec. "Attitude update": first-order algorithm on the integrated rate). A sample-and-
    hold integration errs by about ``(w1 - w0) h / 2`` per frame (h: sample period), 0.05 deg at
    a 30 deg/s head turn, enough to pull a gyro-bias estimate.

    Parameters
    ----------
    samples : sequence of ImuSample
        Samples of (about) the interval, any order.
    t0_ns, t1_ns : int
        The interval.
    bias_radps : ndarray (3,), optional
        Gyro bias to subtract, rad/s, IMU frame.
    previous : ImuSample, optional
        The last sample before ``samples`` (e.g. the previous frame's last), so that the rate
        at ``t0`` is interpolated rather than held.

    Returns None when no sample of ``samples`` falls in (t0, t1] and none after it.
    """
    if not samples or t1_ns <= t0_ns:
        return None
    ss = sorted(samples, key=lambda s: s.timestamp_ns)
    if all(s.timestamp_ns <= t0_ns for s in ss):
        return None
    if previous is not None and previous.timestamp_ns < ss[0].timestamp_ns:
        ss = [previous, *ss]
    b = np.zeros(3) if bias_radps is None else np.asarray(bias_radps, dtype=np.float64)
    tk = np.array([s.timestamp_ns for s in ss], dtype=np.int64)
    wk = np.array([s.gyro_radps for s in ss], dtype=np.float64) - b
    inner = tk[(tk > t0_ns) & (tk < t1_ns)]
    cuts = np.concatenate([[t0_ns], inner, [t1_ns]]).astype(np.int64)
    mid = (cuts[:-1] + cuts[1:]) * 0.5
    rel = (tk - tk[0]).astype(np.float64)
    w_mid = np.stack([np.interp(mid - tk[0], rel, wk[:, a]) for a in range(3)], axis=1)
    dts = np.diff(cuts) * 1e-9
    R = np.eye(3)
    for w, dt in zip(w_mid, dts, strict=True):
        R = R @ so3_exp(w * dt)
    return R


def vertical_trend_mps(heights: Sequence[tuple[float, float]], min_span_s: float
                       ) -> float | None:
    """Vertical velocity of the walking model: the slope of a straight line fitted to the
    measured camera heights of the last window, m/s.

    A walking head moves up and down by a few centimetres once per step (the vertical
    oscillation of the centre of mass, about 2-5 cm peak to peak at 1.6-2 steps per second;
    Saunders, Inman & Eberhart, "The major determinants in normal and pathological gait",
    J. Bone Joint Surg. 35-A(3), 1953; Orendurff et al., "The effect of walking speed on
    center of mass displacement", J. Rehabil. Res. Dev. 41(6A), 2004) on top of the slow
    climb of a ramp or a flight. The bob's velocity (about +-0.15 m/s in the simulator)
    reverses every quarter of a second, so carrying the last measured vertical velocity
    through frames where vision fails (a constant-velocity model) lifts or sinks the head by
    its full rate for the whole gap, and the next keyframe is taken at that wrong height
    (crossing seed 1: +0.3 m over 12 m). Over a window of a second or more (two steps or
    more) the bob averages out and the least-squares slope of height over time is the trend.

    Parameters
    ----------
    heights : sequence of (time_s, z_m)
        Measured camera heights (world z), oldest first.
    min_span_s : float
        Fewer than 3 samples or a shorter time span give None (no trend yet).

    Returns
    -------
    float or None
        The slope, m/s.
    """
    if len(heights) < 3:
        return None
    a = np.asarray(heights, dtype=np.float64)
    t = a[:, 0] - a[-1, 0]
    if float(-t[0]) < min_span_s:
        return None
    tc = t - t.mean()
    den = float(tc @ tc)
    if den <= 0:
        return None
    return float(tc @ (a[:, 1] - a[:, 1].mean()) / den)


def predicted_height_change(heights: Sequence[tuple[float, float]], t0_s: float, t1_s: float,
                            min_span_s: float, min_hz: float, max_hz: float,
                            step_hz: float = 0.05) -> float | None:
    """Change of the camera height from ``t0_s`` to ``t1_s`` by the walking model: a trend plus
    one harmonic of the step frequency fitted to the recent measured heights.

    The model ``z(t) = a + b t + c cos(w t) + d sin(w t)`` is fitted by least squares for every
    step frequency ``w / 2 pi`` on a grid from ``min_hz`` to ``max_hz`` (the cadence of walking
    is 1.6-2.2 steps per second, and the vertical head motion has one cycle per step;
    Saunders, Inman & Eberhart 1953; Grieve & Gear, "The relationships between length of
    stride, step frequency, time of swing and speed of walking", Ergonomics 9(5), 1966), and
    the frequency with the smallest residual is kept (the periodogram peak of a sinusoid in a
    linear trend; Quinn & Hannan, *The Estimation and Tracking of Frequency*, 2001, Sec. 2.1).
    If the harmonic explains less than half of the detrended variance (standing, turning, an
    irregular gait) only the trend is used (:func:`vertical_trend_mps`).

    Parameters
    ----------
    heights : sequence of (time_s, z_m)
        Measured camera heights, oldest first.
    t0_s, t1_s : float
        The interval to predict (usually the previous and the current frame's times).
    min_span_s : float
        The samples must span at least this long (else None).
    min_hz, max_hz, step_hz : float
        The frequency grid, Hz.

    Returns
    -------
    float or None
        ``z(t1) - z(t0)``, metres; None without enough samples.
    """
    trend = vertical_trend_mps(heights, min_span_s)
    if trend is None:
        return None
    a = np.asarray(heights, dtype=np.float64)
    t = a[:, 0] - a[-1, 0]
    z = a[:, 1]
    # residual of the straight line whose slope is the trend (its least-squares fit)
    r0 = (z - z.mean()) - trend * (t - t.mean())
    var0 = float(r0 @ r0)
    best: tuple[float, float, np.ndarray] | None = None
    if len(t) >= 8 and var0 > 0:
        for f in np.arange(min_hz, max_hz + 1e-9, step_hz):
            w = 2.0 * np.pi * f
            A = np.stack([np.ones_like(t), t, np.cos(w * t), np.sin(w * t)], axis=1)
            c, *_ = np.linalg.lstsq(A, z, rcond=None)
            r = z - A @ c
            sse = float(r @ r)
            if best is None or sse < best[0]:
                best = (sse, w, c)
    u0, u1 = t0_s - a[-1, 0], t1_s - a[-1, 0]
    if best is None or best[0] > 0.5 * var0:
        return trend * (t1_s - t0_s)
    _, w, c = best

    def model(u: float) -> float:
        return float(c[1] * u + c[2] * np.cos(w * u) + c[3] * np.sin(w * u))

    return model(u1) - model(u0)


def smoothed_depth(depth_m: np.ndarray, window_px: int) -> np.ndarray:
    """Depth from the mean inverse depth (disparity up to a constant) over a square window.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W)
        Depth in metres; NaN, inf or <= 0 invalid.
    window_px : int
        Side of the window (px); 1 returns the depth unchanged (invalid as NaN).

    Returns
    -------
    ndarray, shape (H, W), float32
        ``1 / mean(1 / Z)`` over the valid pixels of the window, NaN where the pixel itself is
        invalid or fewer than half of the window's pixels are valid. Averaging in inverse depth
        averages the stereo matcher's disparity error, which is what is (roughly) Gaussian.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(d) & (d > 0)
    if window_px <= 1:
        return np.where(ok, d, np.float32(np.nan)).astype(np.float32)
    k = int(window_px)
    inv = np.zeros_like(d)
    np.divide(1.0, d, out=inv, where=ok)
    s = cv2.boxFilter(inv, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    n = cv2.boxFilter(ok.astype(np.float32), -1, (k, k), normalize=False,
                      borderType=cv2.BORDER_CONSTANT)
    out = np.full_like(d, np.nan)
    good = ok & (n >= 0.5 * k * k) & (s > 0)
    out[good] = n[good] / s[good]
    return out


def _inv(T: np.ndarray) -> np.ndarray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (radians) of a rotation matrix."""
    w, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return w.ravel()


def translation_given_rotation(obj: np.ndarray, img: np.ndarray, K: np.ndarray,
                               R_ck: np.ndarray, t0: np.ndarray, iterations: int = 3
                               ) -> np.ndarray:
    """Gauss-Newton for the translation of a pose whose rotation is fixed.

    Minimises the reprojection error ``sum |pi(K (R_ck X + t)) - x|^2`` over ``t`` only
    (Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., Sec. A6.1, Gauss-Newton with the
    3-parameter Jacobian of the projection in ``t``).

    Parameters
    ----------
    obj : ndarray, shape (N, 3)
        Points in the keyframe camera frame, metres.
    img : ndarray, shape (N, 2)
        Their pixel positions in the current image.
    K : ndarray, shape (3, 3)
    R_ck : ndarray, shape (3, 3)
        Fixed rotation keyframe -> current camera.
    t0 : ndarray, shape (3,)
        Start (e.g. the PnP translation), metres.

    Returns
    -------
    ndarray, shape (3,)
        The translation (current-camera frame), metres.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P0 = obj @ R_ck.T
    t = np.asarray(t0, dtype=np.float64).ravel().copy()
    for _ in range(iterations):
        P = P0 + t
        z = np.maximum(P[:, 2], 1e-6)
        iz = 1.0 / z
        ru = fx * P[:, 0] * iz + cx - img[:, 0]
        rv = fy * P[:, 1] * iz + cy - img[:, 1]
        J = np.zeros((2 * len(P), 3))
        J[0::2, 0] = fx * iz
        J[0::2, 2] = -fx * P[:, 0] * iz * iz
        J[1::2, 1] = fy * iz
        J[1::2, 2] = -fy * P[:, 1] * iz * iz
        r = np.empty(2 * len(P))
        r[0::2], r[1::2] = ru, rv
        dt, *_ = np.linalg.lstsq(J, -r, rcond=None)
        t += dt
        if float(np.linalg.norm(dt)) < 1e-7:
            break
    return t


class VisualOdometry:
    """Keyframe 3D-2D visual odometry (see the module docstring). Call :meth:`update` per frame.

    Parameters
    ----------
    camera : CameraModel
        Rectified left camera the gray and depth images belong to.
    th : OdometryThresholds
    initial_T_world_cam : ndarray (4, 4), optional
        Pose of the first frame (e.g. from ground truth); default: built from the first
        gravity estimate (:func:`world_from_gravity`), origin at the camera.

    Attributes
    ----------
    bias_cam : ndarray, shape (3,)
        State: gyro bias estimate in the camera frame, rad/s.
    P : ndarray, shape (9, 9)
        State: covariance of the attitude error (world frame, rad), the bias error (camera
        frame, rad/s) and the keyframe's attitude error (stochastic clone), in that order.
    """

    def __init__(self, camera: CameraModel, th: OdometryThresholds, *,
                 initial_T_world_cam: np.ndarray | None = None) -> None:
        self.camera = camera
        self.th = th
        self.K = camera.K
        self._initial = None if initial_T_world_cam is None else np.asarray(
            initial_T_world_cam, dtype=np.float64).copy()
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next frame starts a new world frame."""
        self._T_world_cam: np.ndarray | None = None
        self._T_world_kf: np.ndarray | None = None
        self._prev_gray: np.ndarray | None = None
        self._prev_ts: int | None = None
        self._pts: np.ndarray | None = None  # (N, 1, 2) float32, last image positions
        self._kf_pts = np.zeros((0, 1, 2), np.float32)  # the same features in the keyframe
        self._kf_gray: np.ndarray | None = None
        self._obj: np.ndarray | None = None  # (N, 3) keyframe-frame 3D points
        self._kf_count = 0
        self._vel = np.zeros(3)  # world translation per second
        # measured camera heights (time s, z m) of the last ``vertical_window_s``: the walking
        # model's vertical trend (see :func:`vertical_trend_mps`)
        self._heights: deque[tuple[float, float]] = deque()
        self._last_ok_ts: int | None = None  # time of the last measured pose
        self._last_ok_c: np.ndarray | None = None
        self._failed = 0  # frames in a row whose pose was not measured
        self.bias_cam = np.zeros(3)
        self.P = np.zeros((9, 9))
        self._last_sample: ImuSample | None = None

    @property
    def T_world_cam(self) -> np.ndarray | None:  # noqa: N802 - textbook name
        return None if self._T_world_cam is None else self._T_world_cam.copy()

    # ------------------------------------------------------------------------------------
    def _feature_mask(self, depth: np.ndarray) -> np.ndarray:
        th = self.th
        d = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        k = np.ones((5, 5), np.uint8)
        dmax = cv2.dilate(d, k)
        dmin = cv2.erode(np.where(d > 0, d, np.float32(1e6)).astype(np.float32), k)
        ok = (d > th.min_depth_m) & (d < th.max_depth_m)
        ok &= (dmax - dmin) < (th.smooth_rel * d + 0.02)
        return ok.astype(np.uint8) * 255

    def _clone(self) -> None:
        """The keyframe's attitude error is the current one (stochastic cloning)."""
        P = self.P
        P[6:9, :] = P[0:3, :]
        P[:, 6:9] = P[:, 0:3]
        P[6:9, 6:9] = P[0:3, 0:3]

    def _new_keyframe(self, gray: np.ndarray, depth: np.ndarray) -> None:
        th = self.th
        mask = self._feature_mask(depth)
        corners = cv2.goodFeaturesToTrack(gray, maxCorners=th.max_features,
                                          qualityLevel=th.corner_quality,
                                          minDistance=th.min_corner_distance_px, mask=mask,
                                          blockSize=5)
        self._T_world_kf = self._T_world_cam.copy()  # type: ignore[union-attr]
        self._clone()
        self._kf_count = 0
        if corners is None or len(corners) == 0:
            self._pts = np.zeros((0, 1, 2), np.float32)
            self._kf_pts = self._pts.copy()
            self._kf_gray = gray
            self._obj = np.zeros((0, 3))
            return
        # corners snapped to pixel centres, so the 3D point and its image position agree
        uv = corners.reshape(-1, 2)
        ui = np.clip(np.rint(uv[:, 0]).astype(int), 0, depth.shape[1] - 1)
        vi = np.clip(np.rint(uv[:, 1]).astype(int), 0, depth.shape[0] - 1)
        uv = np.stack([ui, vi], axis=1).astype(np.float64)
        zs = smoothed_depth(depth, th.keyframe_depth_window_px)
        z = zs[vi, ui].astype(np.float64)
        good = np.isfinite(z)
        uv, z = uv[good], z[good]
        c = self.camera
        x = (uv[:, 0] - c.cx) / c.fx * z
        y = (uv[:, 1] - c.cy) / c.fy * z
        self._obj = np.stack([x, y, z], axis=1)
        self._pts = uv.reshape(-1, 1, 2).astype(np.float32)
        self._kf_pts = self._pts.copy()
        self._kf_gray = gray
        self._kf_count = len(self._obj)

    def _track_fb(self, ref: np.ndarray, gray: np.ndarray, ref_pts: np.ndarray,
                  guess: np.ndarray, lk: dict) -> tuple[np.ndarray, np.ndarray]:
        """Pyramidal Lucas-Kanade of features at ``ref_pts`` (N, 1, 2) float32 in the image
        ``ref`` into ``gray``, started at ``guess`` (overwritten), with the forward-backward
        check: ``gray`` first brought to ``ref``'s mean level (``th.photometric_gain``).
        Returns the tracked positions (N, 1, 2) float32 and a (N,) mask of the features both
        passes found with a forward-backward error under ``fb_max_px``. The one tracking
        step of the keyframe track and of the pairwise rescue."""
        cur = gray
        if self.th.photometric_gain:
            # auto-exposure changes the gain between the two images; LK assumes constant
            # brightness, so bring this image to the reference's level
            gain = float(cv2.mean(ref)[0]) / max(float(cv2.mean(gray)[0]), 1e-3)
            cur = cv2.convertScaleAbs(gray, alpha=gain)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(ref, cur, ref_pts, guess,
                                              flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, ref, nxt, ref_pts.copy(),
                                                flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        fb = np.linalg.norm((back - ref_pts).reshape(-1, 2), axis=1)
        return nxt, (st.ravel() == 1) & (st2.ravel() == 1) & (fb < self.th.fb_max_px)

    def _start(self, gray: np.ndarray, depth: np.ndarray, gravity_cam: np.ndarray | None,
               ts: int) -> OdometryResult:
        th = self.th
        T0 = self._initial if self._initial is not None else world_from_gravity(gravity_cam)
        self._T_world_cam = T0.copy()
        self.P = np.zeros((9, 9))
        self.P[0:3, 0:3] = np.eye(3) * np.radians(th.initial_attitude_sigma_deg) ** 2
        self.P[3:6, 3:6] = np.eye(3) * np.radians(th.gyro_bias_sigma_dps) ** 2
        self._new_keyframe(gray, depth)
        self._prev_gray = gray
        self._prev_ts = ts
        return OdometryResult(T0.copy(), 0, 1.0, True, True)

    # ------------------------------------------------------------------------------------
    def _predict(self, R_prev_cur: np.ndarray | None, dt: float) -> np.ndarray:
        """Attitude prediction: bias-corrected gyro rotation, error-state covariance."""
        th = self.th
        R_prev = self._T_world_cam[:3, :3]  # type: ignore[index]
        F = np.eye(9)
        Q = np.zeros((9, 9))
        if R_prev_cur is not None:
            R_pred = R_prev @ R_prev_cur
            F[0:3, 3:6] = -R_prev * dt  # a bias error integrates into the attitude
            q_att = np.radians(th.gyro_noise_dps_rthz) ** 2 * dt
        else:
            R_pred = R_prev.copy()  # no gyro: constant attitude, wide uncertainty
            q_att = np.radians(th.no_gyro_rate_dps) ** 2 * dt * dt
        Q[0:3, 0:3] = np.eye(3) * q_att
        Q[3:6, 3:6] = np.eye(3) * np.radians(th.gyro_bias_walk_dps_rts) ** 2 * dt
        self.P = F @ self.P @ F.T + Q
        return R_pred

    def _kalman(self, r: np.ndarray, H: np.ndarray, Rm: np.ndarray) -> np.ndarray:
        """Error-state Kalman update (Joseph form); returns the error-state correction."""
        P = self.P
        S = H @ P @ H.T + Rm
        Kg = np.linalg.solve(S, H @ P).T
        dx = Kg @ r
        IKH = np.eye(9) - Kg @ H
        self.P = IKH @ P @ IKH.T + Kg @ Rm @ Kg.T
        return dx

    def _apply(self, dx: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Inject an error-state correction into the attitude, bias and keyframe attitude."""
        R = so3_exp(dx[0:3]) @ R
        self.bias_cam = self.bias_cam + dx[3:6]
        Tk = self._T_world_kf.copy()  # type: ignore[union-attr]
        Tk[:3, :3] = so3_exp(dx[6:9]) @ Tk[:3, :3]
        self._T_world_kf = Tk
        return R

    def _world_accel(self, samples: Sequence, R_ci: np.ndarray,
                     R_prev_cur: np.ndarray | None) -> np.ndarray | None:
        """The camera's mean linear acceleration over the frame interval, world frame, m/s^2.

        The accelerometer measures the specific force ``f = R_imu_world (a - g)`` with
        ``g = (0, 0, -9.80665)`` (Titterton & Weston, *Strapdown Inertial Navigation
        Technology*, 2nd ed., Sec. 3.2), so ``a = R_world_cam R_cam_imu f + g``; the mean of
        the interval's samples is rotated by the attitude at mid-interval (half the gyro
        rotation). None without accelerometer samples, or when the result exceeds
        ``MAX_WALK_ACCEL_MPS2`` (no walking head accelerates so; e.g. a wrong ``R_cam_imu``)."""
        if not samples or not isinstance(samples[0], ImuSample):
            return None
        f = np.array([s.accel_mps2 for s in samples], dtype=np.float64)
        f = f[np.all(np.isfinite(f), axis=1)]
        if not len(f):
            return None
        R = self._T_world_cam[:3, :3]  # type: ignore[index]
        if R_prev_cur is not None:
            R = R @ so3_exp(0.5 * _log(R_prev_cur))
        a = R @ (R_ci @ f.mean(axis=0)) + np.array([0.0, 0.0, -G_MPS2])
        return a if float(np.linalg.norm(a)) <= MAX_WALK_ACCEL_MPS2 else None

    # ------------------------------------------------------------------------------------
    def update(self, gray: np.ndarray, depth_m: np.ndarray, timestamp_ns: int, *,
               gyro: Sequence[ImuSample] | Sequence[Sequence[float]] = (),
               gravity_cam: np.ndarray | None = None, R_cam_imu: np.ndarray | None = None,
               imu: Sequence[ImuSample] | None = None,
               gravity_quality: float | None = None) -> OdometryResult:
        """Estimate the pose of this frame.

        Parameters
        ----------
        gray : ndarray, (H, W) uint8
            Rectified left image.
        depth_m : ndarray, (H, W) float32
            Depth in metres aligned with ``gray`` (NaN, 0 or inf = invalid).
        timestamp_ns : int
        gyro : sequence of ImuSample (or of 3-tuples of rad/s, then evenly spread over the
            frame interval)
            IMU samples since the previous frame.
        gravity_cam : ndarray (3,), optional
            Unit gravity in the camera frame (pointing down).
        R_cam_imu : ndarray (3, 3), optional
            IMU-to-camera rotation (default identity).
        imu : sequence of ImuSample, optional
            Alias of ``gyro`` (the pipeline passes the frame's IMU samples this way).
        gravity_quality : float, optional
            ``GravityEstimate.quality`` of ``gravity_cam``, in (0, 1]: the gravity update's
            noise is ``gravity_sigma_deg / quality`` (quality 1: the floor-aided error level of
            :class:`assistant.sensing.gravity.ImuGravityFilter`); below
            ``gravity_min_quality`` the gravity is not used. None:
            ``gravity_default_quality``.

        Returns
        -------
        OdometryResult
        """
        th = self.th
        if gray is None or depth_m is None:
            raise ValueError(f"timestamp {timestamp_ns}: odometry needs both gray and depth")
        if gray.ndim != 2 or depth_m.shape != gray.shape:
            raise ValueError(f"timestamp {timestamp_ns}: gray {gray.shape} and depth "
                             f"{depth_m.shape} must be the same H x W")
        if gray.dtype != np.uint8:
            gray = np.clip(gray, 0, 255).astype(np.uint8)
        depth = np.asarray(depth_m, dtype=np.float32)
        g = None
        if gravity_cam is not None:
            g = np.asarray(gravity_cam, dtype=np.float64)
            g = g / np.linalg.norm(g) if np.all(np.isfinite(g)) and np.linalg.norm(g) > 0 else None
        if self._T_world_cam is None or self._prev_ts is None or self._prev_gray is None:
            first = [s for s in (list(imu) if imu else list(gyro)) if isinstance(s, ImuSample)]
            self._last_sample = max(first, key=lambda s: s.timestamp_ns) if first else None
            return self._start(gray, depth, g, timestamp_ns)
        if timestamp_ns <= self._prev_ts:
            raise ValueError(f"timestamp {timestamp_ns} is not after the previous frame's "
                             f"{self._prev_ts}; frames must come in time order")
        dt = (timestamp_ns - self._prev_ts) * 1e-9
        # ---- prediction: bias-corrected gyro rotation (camera frame) and constant velocity
        R_ci = np.eye(3) if R_cam_imu is None else np.asarray(R_cam_imu, dtype=np.float64)
        samples = list(imu) if imu else list(gyro)
        R_prev_cur = None
        if samples:
            b_imu = R_ci.T @ self.bias_cam
            if isinstance(samples[0], ImuSample):
                R_imu = integrate_gyro(samples, self._prev_ts, timestamp_ns,  # type: ignore[arg-type]
                                       b_imu, self._last_sample)
                self._last_sample = max(samples, key=lambda s: s.timestamp_ns)  # type: ignore[arg-type, return-value]
            else:
                R_imu = np.eye(3)
                for w in samples:
                    R_imu = R_imu @ so3_exp((np.asarray(w, dtype=np.float64) - b_imu)
                                            * dt / len(samples))
            if R_imu is not None:
                R_prev_cur = R_ci @ R_imu @ R_ci.T
        T_prev = self._T_world_cam
        R_pred = self._predict(R_prev_cur, dt)
        T_pred = T_prev.copy()
        T_pred[:3, :3] = R_pred
        v_pred = self._vel.copy()
        a_w = (self._world_accel(samples, R_ci, R_prev_cur)
               if th.accel_velocity_gain > 0 else None)
        if a_w is not None:
            # the accelerometer carries the horizontal velocity between measured poses (gait
            # start): the constant-acceleration step; the height stays with the walking model
            a_w[2] = 0.0
            v_pred = self._vel + a_w * dt
        if th.vertical_window_s > 0:
            # walking model: the head's height is a trend (ramps, stairs) plus a zero-mean
            # bob; only the trend is predictable through frames where vision fails
            trend = vertical_trend_mps(self._heights, th.vertical_window_s * 0.5)
            if trend is not None:
                v_pred[2] = trend
        T_pred[:3, 3] = T_prev[:3, 3] + (v_pred * dt if a_w is None else
                                         (self._vel + 0.5 * a_w * dt) * dt)
        if a_w is not None:
            T_pred[2, 3] = T_prev[2, 3] + v_pred[2] * dt
        # ---- track features from the previous image
        n_track = 0
        flow_prev = flow_cur = flow_inl = None  # this frame pair's tracked features
        ok, reason, n_inl, quality = False, "", 0, 0.0
        R_new = R_pred
        t_new = T_pred[:3, 3].copy()
        if self._pts is not None and len(self._pts) >= 4:
            lk = dict(winSize=(th.lk_window_px, th.lk_window_px), maxLevel=th.lk_levels,
                      criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03))
            # track from the keyframe image (started at the previous positions): no
            # frame-to-frame accumulation of Lucas-Kanade error; forward-backward check
            guess = self._pts.copy()
            # the previous frame's positions (calcOpticalFlowPyrLK overwrites ``guess`` with
            # the tracked ones)
            prev_pos = self._pts.reshape(-1, 2).copy()
            nxt, good = self._track_fb(self._kf_gray, gray, self._kf_pts, guess, lk)
            h, w = gray.shape
            p = nxt.reshape(-1, 2)
            if (th.pairwise_rescue and self._kf_gray is not self._prev_gray
                    and int(good.sum()) < th.min_features):
                # too few features left to measure the pose: the keyframe's patches no longer
                # match (near, finely textured floor under forward motion: its perspective
                # deformation over two or more frames breaks Lucas-Kanade's translation
                # model). The lost ones are tracked from the previous frame instead, with
                # their own forward-backward check; only then (frame-to-frame tracks carry
                # their error on to the next frames: with every failed track rescued, climb-up
                # seed 1's heading drift grew from 0.01 to 0.64 deg per 10 m)
                lost = np.flatnonzero(~good)
                p0 = prev_pos[lost].reshape(-1, 1, 2).astype(np.float32)
                p_pair, good_pair = self._track_fb(self._prev_gray, gray, p0, p0.copy(), lk)
                p[lost] = p_pair.reshape(-1, 2)
                good[lost] = good_pair
            keep = (good & (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h))
            flow_prev = prev_pos[keep]
            self._pts = nxt[keep]
            self._kf_pts = self._kf_pts[keep]
            self._obj = self._obj[keep]  # type: ignore[index]
            n_track = int(keep.sum())
            flow_cur = p[keep].copy()
            flow_inl = np.zeros(n_track, bool)
        # ---- pose from the keyframe's 3D points
        if n_track >= th.min_features:
            T_wk = self._T_world_kf
            T_cur_kf_pred = _inv(T_pred) @ T_wk  # type: ignore[operator]
            rvec0, _ = cv2.Rodrigues(T_cur_kf_pred[:3, :3])
            tvec0 = T_cur_kf_pred[:3, 3].reshape(3, 1).copy()
            obj = self._obj.astype(np.float64)  # type: ignore[union-attr]
            img = self._pts.reshape(-1, 2).astype(np.float64)  # type: ignore[union-attr]
            found, rvec, tvec, inl = cv2.solvePnPRansac(
                obj, img, self.K, None, rvec0.copy(), tvec0, useExtrinsicGuess=True,
                iterationsCount=th.ransac_iterations, reprojectionError=th.ransac_reproj_px,
                confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
            if found and inl is not None and len(inl) >= th.min_inliers:
                idx = inl.ravel()
                rvec, tvec = cv2.solvePnPRefineLM(obj[idx], img[idx], self.K, None, rvec, tvec)
                proj, _ = cv2.projectPoints(obj[idx], rvec, tvec, self.K, None)
                rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img[idx]) ** 2, 1))))
                R_ck, _ = cv2.Rodrigues(rvec)
                R_meas = T_wk[:3, :3] @ R_ck.T  # type: ignore[index]
                c_meas = T_wk[:3, 3] + T_wk[:3, :3] @ (-R_ck.T @ tvec.ravel())  # type: ignore[index]
                r_att = _log(R_meas @ R_pred.T)  # world-frame attitude innovation
                gate = float(np.degrees(np.linalg.norm(r_att)))
                jump = float(np.linalg.norm(c_meas - T_pred[:3, 3]))
                since = (timestamp_ns - (self._last_ok_ts if self._last_ok_ts is not None
                                         else self._prev_ts)) * 1e-9
                jump_max = th.translation_gate_m + th.translation_gate_mps * since
                if R_prev_cur is not None and gate > th.gyro_gate_deg:
                    reason = f"PnP rotation {gate:.1f} deg from the gyro prediction"
                elif jump > jump_max:
                    reason = (f"PnP position {jump:.2f} m from the constant-velocity "
                              f"prediction (at most {jump_max:.2f} m in {since:.2f} s)")
                else:
                    ok = True
                    n_inl = len(idx)
                    quality = float(np.clip(n_inl / max(n_track, 1), 0, 1)
                                    * np.exp(-0.5 * (rms / th.ransac_reproj_px) ** 2))
                    # attitude update: PnP measures the rotation relative to the keyframe
                    base = float(np.linalg.norm(tvec))
                    sig = np.radians(th.pnp_rot_sigma_deg + th.pnp_rot_sigma_deg_per_m * base)
                    H = np.zeros((3, 9))
                    H[:, 0:3] = np.eye(3)
                    H[:, 6:9] = -np.eye(3)
                    dx = self._kalman(r_att, H, np.eye(3) * sig * sig)
                    R_new = self._apply(dx, R_pred)
                    T_wk = self._T_world_kf
                    # translation consistent with the fused rotation (rotation held fixed)
                    R_ck_f = R_new.T @ T_wk[:3, :3]  # type: ignore[index]
                    t_ck = translation_given_rotation(obj[idx], img[idx], self.K, R_ck_f,
                                                      tvec.ravel())
                    t_new = T_wk[:3, 3] + T_wk[:3, :3] @ (-R_ck_f.T @ t_ck)  # type: ignore[index]
                    flow_inl[idx] = True  # type: ignore[index]
                    # drop the outliers from the tracked set
                    self._pts = self._pts[idx]  # type: ignore[index]
                    self._kf_pts = self._kf_pts[idx]
                    self._obj = self._obj[idx]  # type: ignore[index]
            else:
                reason = f"PnP failed ({0 if inl is None else len(inl)} inliers)"
        else:
            reason = f"only {n_track} features tracked"
        # ---- gravity keeps roll and pitch honest (a vector measurement of the attitude)
        if gravity_quality is None:
            q_g = th.gravity_default_quality
        else:
            q_g = float(gravity_quality)
            if not np.isfinite(q_g) or q_g < max(th.gravity_min_quality, 1e-3):
                g = None  # too poor to hold roll and pitch to
        if g is not None and th.gravity_sigma_deg > 0:
            down = np.array([0.0, 0.0, -1.0])
            m = R_new @ g
            r_g = m - down
            if float(np.degrees(np.arcsin(min(1.0, np.linalg.norm(np.cross(m, down))))))\
                    < th.gravity_max_deg:
                H = np.zeros((3, 9))
                H[:, 0:3] = _skew(down)
                sg = np.radians(th.gravity_sigma_deg / min(q_g, 1.0))
                dx = self._kalman(r_g, H, np.eye(3) * sg * sg)
                R_new = self._apply(dx, R_new)
        T_new = np.eye(4)
        T_new[:3, :3] = R_new
        if not ok and th.vertical_window_s > 0:
            # the pose is predicted: the height from the walking model (trend + head bob)
            dz = predicted_height_change(self._heights, self._prev_ts * 1e-9,
                                         timestamp_ns * 1e-9, th.vertical_window_s * 0.5,
                                         th.bob_min_hz, th.bob_max_hz)
            if dz is not None:
                t_new[2] = T_prev[2, 3] + dz
        T_new[:3, 3] = t_new
        if ok:
            # velocity between measured poses: after a predicted stretch, the correction of
            # the prediction is not a velocity of this one frame
            if self._last_ok_ts is not None and self._last_ok_c is not None:
                span = (timestamp_ns - self._last_ok_ts) * 1e-9
                v = (T_new[:3, 3] - self._last_ok_c) / span
            else:
                span = dt
                v = (T_new[:3, 3] - T_prev[:3, 3]) / dt
            if a_w is not None:
                # complementary velocity filter: the accelerometer's prediction, pulled
                # toward the measured mean velocity of the span (moved to its end)
                gk = th.accel_velocity_gain
                vh = v_pred + gk * (v + 0.5 * a_w * span - v_pred)
                self._vel = np.array([vh[0], vh[1], 0.7 * self._vel[2] + 0.3 * v[2]])
            else:
                self._vel = 0.7 * self._vel + 0.3 * v
            t_s = timestamp_ns * 1e-9
            self._heights.append((t_s, float(T_new[2, 3])))
            while self._heights and self._heights[0][0] < t_s - th.vertical_window_s:
                self._heights.popleft()
            self._last_ok_ts = timestamp_ns
            self._last_ok_c = T_new[:3, 3].copy()
        elif a_w is not None:
            self._vel = np.array([v_pred[0], v_pred[1], self._vel[2]])
        self._T_world_cam = T_new
        # ---- keyframe management
        kf = False
        moved = np.linalg.norm(T_new[:3, 3] - self._T_world_kf[:3, 3])  # type: ignore[index]
        turned = rotation_angle_deg(T_new[:3, :3].T @ self._T_world_kf[:3, :3])  # type: ignore[index]
        n_left = 0 if self._pts is None else len(self._pts)
        self._failed = 0 if ok else self._failed + 1
        # a frame whose pose PnP could not measure (too few inliers, or rejected by a gate)
        # keeps the keyframe while enough of its features are still tracked: the next frame is
        # measured against the keyframe's known pose again, so the predicted poses of the gap
        # (constant velocity, walking model) leave no error behind. A new keyframe taken at a
        # predicted pose would carry the prediction's error into every later pose.
        retry = (not ok and self._failed <= th.keyframe_retry_frames
                 and n_track >= th.min_features)
        thin = n_left < max(th.min_features * 2, th.keyframe_keep * self._kf_count)
        if ((not ok and not retry) or (ok and thin)
                or moved > th.keyframe_max_m or turned > th.keyframe_max_deg):
            self._new_keyframe(gray, depth)
            kf = True
        self._prev_gray = gray
        self._prev_ts = timestamp_ns
        return OdometryResult(T_new.copy(), n_inl, quality, ok, kf, reason,
                              flow_prev, flow_cur, flow_inl)
