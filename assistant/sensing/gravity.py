"""Gravity direction in the camera frame: IMU complementary filter, or ground-plane RANSAC.

The edge detector of Harms et al. 2015 (Sec. III A, eq. 1) needs the gravity direction in the
camera frame for its orientation image; the paper takes it from an IMU and proposes, for a
system without one, to track the ground-plane normal over time. Both are here, as small filters
with explicit state (filterpy style: the state is in public attributes, ``update`` advances it).

:class:`ImuGravityFilter` is a complementary filter on the unit sphere: the explicit
complementary filter of Mahony, Hamel, Pflimlin ("Nonlinear complementary filters on the special
orthogonal group", IEEE TAC 2008, eqs. 32-33) reduced to the gravity direction:

- prediction: gravity is fixed in the world, so in the sensor frame it rotates opposite to the
  body: ``g <- exp(-[ω dt]x) g`` for every gyro sample (exact rotation, Rodrigues);
- correction: the accelerometer measures specific force ``f = a_lin - g_vec`` (it reads +9.81 m/s²
  upwards at rest), so ``m = -f / |f|`` is a gravity measurement. With the error
  ``e = m x g`` the rate used is ``ω - b + k_P e`` (``k_P = 1 / τ``) and the gyro bias estimate
  follows ``b <- b - k_I e dt``, which removes the steady drift a plain complementary filter keeps
  (error ≈ bias · τ);
- gating against walking accelerations (heel strikes, ~±3 m/s² at 2 Hz): a sample is used only if
  ``| |f| - 9.81 | < accel_gate_mps2``, and its weight falls as ``(gate / angle)²`` when it
  disagrees with the prediction by more than ``accel_angle_gate_deg`` (down-weighted, not
  dropped, so that the filter can always recover from a wrong state).

Why the accelerometer alone is not enough while walking: the walker's own horizontal
accelerations are indistinguishable from a tilt. Starting to walk and stopping (about 0.8 m/s²
for a second or two, the simulator's gait initiation) tilt ``m`` by 4.7°, which no gate on
``|f|`` sees (``|f|`` changes by 0.03 m/s²); the filter follows by 2-2.5° and the gyro-bias
integrator, wound up meanwhile, takes several seconds to let go. On the simulated walks that is
the "per-walk constant pitch bias" of -0.2 to -1.3° (exact IMU samples give the same error, so
it is not the sensor noise). The fix is a second, acceleration-free gravity measurement:

- *floor term* (optional, when ``update`` is given the frame's depth): the floor plane is fitted
  near the current estimate (:func:`fit_floor`: RANSAC, Fischler and Bolles 1981, then least
  squares in inverse depth, :func:`fit_plane_inverse_depth`), and if its normal ``n`` agrees
  with the estimate within ``floor_agree_deg`` (a ramp or a stair's pitch plane does not) the
  state is rotated toward it, ``g <- exp(-[a (n x g)]x) g`` with ``a = Δt / floor_tau_s``, the
  same complementary correction as the accelerometer's with the floor as the measurement
  (Mahony et al. 2008, Sec. V: several vector measurements, each with its own gain). While the
  floor is seen, and for ``floor_hold_s`` after (the gyro carries its correction; the walker's
  stop at the foot of a flight tilts the accelerometer for 1-2 s just when the floor leaves
  the view), the accelerometer's time constant is ``floor_accel_tau_s``. This is the
  ground-plane tracking Harms et al. propose without an IMU, used as an aid to it.
  A fit whose inliers form a narrow strip (``FloorFit.spread_m`` below
  ``floor_min_spread_m``: one stair tread, 0.28 m deep, which the fit finds once the walker
  stands at the stairs) is not used: its tilt across the strip is fixed only by the strip's
  depth, and on approach-up seed 10 such fits were 0.7-1.8 deg off.

*Ramp vet*: the floor is used only if its normal also lies within ``floor_acc_agree_deg`` of
an accelerometer-only state (the same gyro propagation and accelerometer correction at
``complementary_tau_s``, never corrected by the floor). Checked against its own state alone,
the floor term followed a gentle ramp step by step: the foot of the ramp (part floor, part
incline, 1.5 deg) pulled the state, the ramp itself (4.5 deg) then lay within
``floor_agree_deg`` of it, and on ramp seed 43 the estimate ended 4 deg off (p95 4.0 -> 1.2 deg
with the vet; the 50 other cached walks: median 0.255 -> 0.254, p95 0.746 -> 0.737 deg).

*Quality* (``GravityEstimate.quality`` of this filter): the ratio ``e_floor / e(t)`` of the
rms error on a frame whose floor corrected the state (``quality_floor_deg``) to the expected
rms error ``t`` seconds after the floor's last correction, ``e(t) = e_acc - (e_acc - e_floor)
exp(-t / quality_tau_s)``, rising toward the accelerometer-only error ``quality_accel_deg``.
On the simulated walks (approach-up seeds 1, 2 and 10 with the floor term) the error was
0.27 deg rms on frames with the floor, 0.49 within 0.2 s of its last use, 0.54 within 0.5 s,
0.63 within 1 s and 0.8 after: the walker's stop at the foot of a flight tilts the
accelerometer just when the floor leaves the view. (The share of accepted accelerometer
samples, the quality before session 6, was 1.0 on exactly those frames: standing still, every
sample passes the gate.) The odometry divides its gravity noise by this quality.

:class:`GroundPlaneGravity` fits a plane to floor points by RANSAC, with candidate points
restricted to pixels whose 3D point lies low along the previous gravity estimate and whose
plane hypotheses must stay within ``max_prior_deviation_deg`` of it; the normal is refined by least
squares on the inliers and smoothed over frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from assistant.detect.normals import backproject
from assistant.settings import GravityThresholds
from assistant.types import CameraModel, GravityEstimate, ImuSample

G_MPS2 = 9.80665


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` costs ~10 us of argument handling per call,
    and the IMU loop makes three per sample)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _tilt(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """The correction axis ``a x b`` of two unit vectors (rotating ``b`` about it moves it
    towards ``a``) and the angle between them, rad (from the cross product's norm)."""
    e = _cross3(a, b)
    return e, float(np.arcsin(min(1.0, float(np.linalg.norm(e)))))


def _gate_weight(ang: float, gate: float) -> float:
    """Weight of an accelerometer correction ``ang`` rad off the state: 1 within ``gate``, then
    falling as ``(gate / ang)^2`` (a walker's accelerations tilt the measured vector)."""
    return 1.0 if ang <= gate else (gate / ang) ** 2


def _rotate(v: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Rotate ``v`` by the rotation vector ``rotvec`` (Rodrigues' formula)."""
    th = float(np.linalg.norm(rotvec))
    if th < 1e-12:
        return v + _cross3(rotvec, v)
    k = rotvec / th
    c, s = np.cos(th), np.sin(th)
    return v * c + _cross3(k, v) * s + k * float(k @ v) * (1.0 - c)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors in degrees."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through points (N, 3): unit normal n and offset d with n·x + d = 0."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    return n, -float(n @ c)


def fit_plane_inverse_depth(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Plane through camera-frame points (N, 3) by least squares in inverse depth.

    A plane ``n · X = D`` seen by a pinhole camera is affine in inverse depth:
    ``1 / Z = (n_x x + n_y y + n_z) / D`` with the normalised image coordinates
    ``x = X / Z, y = Y / Z`` (the reason planes are lines in v-disparity images; Labayrade,
    Aubert, Tarel, "Real time obstacle detection in stereovision on non flat road geometry
    through v-disparity representation", IV 2002, Sec. 2). Stereo noise is (roughly) Gaussian
    in disparity, i.e. in ``1 / Z``, and the image coordinates are exact, so ordinary least
    squares of ``1 / Z`` on ``(x, y, 1)`` is unbiased. A total-least-squares fit in 3D
    (:func:`fit_plane`) is not: the noise runs along the rays and grows as ``Z^2``, which tilted
    the simulated floor by 0.2-0.3 deg (the regression-dilution effect, Fuller 1987, Sec. 1.1).

    Returns
    -------
    normal : ndarray, shape (3,)
        Unit normal, oriented away from the camera (``n · X > 0`` on the plane).
    distance_m : float
        Distance of the camera centre from the plane.
    """
    P = np.asarray(points, dtype=np.float64)
    z = P[:, 2]
    A = np.stack([P[:, 0] / z, P[:, 1] / z, np.ones_like(z)], axis=1)
    coef, *_ = np.linalg.lstsq(A, 1.0 / z, rcond=None)
    s = float(np.linalg.norm(coef))
    return coef / s, 1.0 / s


@dataclass(frozen=True)
class FloorFit:
    """The floor plane of one frame, in the camera frame.

    Attributes
    ----------
    normal_cam : ndarray, shape (3,)
        Unit normal pointing down (on the side of the prior gravity): a gravity measurement.
    distance_m : float
        Distance of the camera centre from the plane (its height above the floor), metres.
    inliers : int
        RANSAC inliers among the candidate points.
    inlier_fraction : float
        ``inliers`` over the number of candidates.
    spread_m : float
        Standard deviation of the refined inliers along the plane's *narrower* in-plane
        direction (the square root of the second largest eigenvalue of their scatter matrix),
        metres. The plane's tilt about the other in-plane direction is fixed only by this
        spread: a disparity bias ``b`` at the strip's edges tilts it by about ``b / spread``.
        A stair tread is a 0.25-0.30 m strip (spread about 0.08 m); the floor in front of a
        walker spans metres.
    """

    normal_cam: np.ndarray
    distance_m: float
    inliers: int
    inlier_fraction: float
    spread_m: float = float("inf")


def strided_points(depth_m: np.ndarray, camera: CameraModel, stride_px: int,
                   max_depth_m: float) -> np.ndarray:
    """Camera-frame 3D points (N, 3) float64 of every ``stride_px``-th pixel (from pixel
    ``stride_px // 2``, in both directions) with valid depth below ``max_depth_m``.

    Only the sampled pixels are back-projected (a 640x400 image at stride 8 is 4000 points).
    """
    z = np.asarray(depth_m)
    o = stride_px // 2
    zs = z[o::stride_px, o::stride_px].astype(np.float64)
    v = np.arange(o, z.shape[0], stride_px, dtype=np.float64)[:zs.shape[0]]
    u = np.arange(o, z.shape[1], stride_px, dtype=np.float64)[:zs.shape[1]]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(zs) & (zs > 0) & (zs < max_depth_m)
    vi, ui = np.nonzero(ok)
    zz = zs[vi, ui]
    return np.stack([(u[ui] - camera.cx) / camera.fx * zz, (v[vi] - camera.cy) / camera.fy * zz,
                     zz], axis=1)


def fit_floor(points: np.ndarray, prior_gravity_cam: np.ndarray, *, max_deviation_deg: float,
              inlier_m: float, iterations: int, max_points: int, rng: np.random.Generator,
              min_inliers: int = 20, band_m: float = 0.4) -> FloorFit | None:
    """RANSAC floor plane seeded by a prior gravity direction (Fischler and Bolles 1981).

    Candidates are the points in the lower half along the prior gravity (the floor is below
    the camera; walls and furniture tops mostly are not), widened to all points within
    ``band_m`` of the lowest (98th percentile) so that the cut never splits the floor itself,
    at most ``max_points`` of them drawn at random. Three-point hypotheses whose normal
    deviates more than ``max_deviation_deg`` from the prior are skipped; the hypothesis with
    the most inliers (distance below ``inlier_m``) is refined by least squares in inverse depth
    on its inliers (:func:`fit_plane_inverse_depth`).

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Camera-frame points, metres.
    prior_gravity_cam : ndarray, shape (3,)
        Unit gravity (pointing down) the floor normal is expected near.

    Returns
    -------
    FloorFit or None
        None when there are too few points, no hypothesis within the deviation, fewer than
        ``min_inliers`` inliers, or the refined normal leaves the allowed deviation.
    """
    g = np.asarray(prior_gravity_cam, dtype=np.float64)
    if len(points) < 30:
        return None
    below = points @ g
    # the lower half along the prior, but never a cut through the floor's own band: when the
    # floor is most of the view, a median cut keeps only the points whose noise put them low,
    # far points more than near ones, and tilts the fit (0.2 deg on the simulated corridor)
    q50, q98 = np.quantile(below, [0.5, 0.98])  # one sort for both
    cut = min(float(q50), float(q98) - band_m)
    cand = points[below >= cut]
    if len(cand) > max_points:
        cand = cand[rng.choice(len(cand), max_points, replace=False)]
    cos_dev = np.cos(np.radians(max_deviation_deg))
    idx = rng.integers(0, len(cand), size=(iterations, 3))
    a, b, c = cand[idx[:, 0]], cand[idx[:, 1]], cand[idx[:, 2]]
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=1)
    good = nn > 1e-9
    n[good] /= nn[good, None]
    n[n @ g < 0] *= -1.0
    good &= n @ g >= cos_dev
    if not good.any():
        return None
    n, a = n[good], a[good]
    # inlier counts of all hypotheses at once: |(p - a_k) . n_k| < inlier_m
    dist = np.abs(cand @ n.T - np.sum(a * n, axis=1)[None, :])
    counts = (dist < inlier_m).sum(axis=0)
    k = int(np.argmax(counts))
    if counts[k] < min_inliers:
        return None
    # refinement on the inliers of a band that is symmetric in disparity: the plane distance
    # of a disparity error grows as Z * D, so the band widens in proportion to the depth
    # (``inlier_m`` at 2 m); a band of constant width would cut the far points' long
    # (farther) tail of the depth error more than its near one and tilt the fit
    normal, distance = n[k], float(a[k] @ n[k])
    for _ in range(2):
        res = np.abs(cand @ normal - distance)
        inl = res < inlier_m * np.maximum(cand[:, 2], 0.5) / 2.0
        if inl.sum() < min_inliers:
            return None
        normal, distance = fit_plane_inverse_depth(cand[inl])
    if normal @ g < 0:
        normal = -normal
    if normal @ g < cos_dev:
        return None
    # the inliers' extent in the plane: eigenvalues of the 3x3 scatter, ascending; the middle
    # one is the variance along the narrower in-plane direction
    q = cand[inl]
    ev = np.linalg.eigvalsh(np.cov(q.T)) if len(q) > 3 else np.zeros(3)
    return FloorFit(normal, distance, int(counts[k]), float(counts[k]) / len(cand),
                    float(np.sqrt(max(float(ev[1]), 0.0))))


class ImuGravityFilter:
    """Complementary filter for the gravity direction from gyro + accelerometer samples, with
    an optional slow correction from the floor plane.

    Parameters
    ----------
    R_cam_imu : ndarray, shape (3, 3)
        Rotation mapping IMU-frame vectors into the camera frame (rig profile ``imu_to_cam``).
    th : GravityThresholds
    camera : CameraModel, optional
        Needed only to use ``depth_m`` in :meth:`update` (the floor term).
    seed : int
        Seed of the floor RANSAC sampler.

    Attributes
    ----------
    g_imu : ndarray, shape (3,) or None
        State: unit gravity direction (pointing down) in the IMU frame; None until the first
        accelerometer sample initialises it.
    g_acc : ndarray, shape (3,) or None
        State: the accelerometer-only gravity (no floor term), which vets the floor.
    bias_imu : ndarray, shape (3,)
        State: gyro bias estimate, rad/s.
    last_timestamp_ns : int or None
    accepted, rejected : int
        Accelerometer samples used / gated out since the last ``update``.
    last_floor : FloorFit or None
        The floor plane of the last ``update`` that was given depth (None if none was found).
    floor_used : bool
        Whether that floor agreed with the IMU and corrected the state.
    """

    def __init__(self, R_cam_imu: np.ndarray, th: GravityThresholds,
                 camera: CameraModel | None = None, seed: int = 0) -> None:
        R = np.asarray(R_cam_imu, dtype=np.float64).reshape(3, 3)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-3):
            raise ValueError("ImuGravityFilter: R_cam_imu is not a rotation matrix; check the "
                             "rig profile's imu.imu_to_cam")
        self.R_cam_imu = R
        self.th = th
        self.camera = camera
        self.rng = np.random.default_rng(seed)
        self.g_imu: np.ndarray | None = None
        self.g_acc: np.ndarray | None = None
        self.bias_imu = np.zeros(3)
        self.last_timestamp_ns: int | None = None
        self.accepted = 0
        self.rejected = 0
        self.last_floor: FloorFit | None = None
        self.floor_used = False
        self._floor_ns: int | None = None
        self._floor_used_ns: int | None = None

    def reset(self) -> None:
        self.g_imu = None
        self.g_acc = None
        self.bias_imu = np.zeros(3)
        self.last_timestamp_ns = None
        self.last_floor = None
        self.floor_used = False
        self._floor_ns = None
        self._floor_used_ns = None

    def _init_from(self, samples: Sequence[ImuSample]) -> bool:
        acc = np.array([s.accel_mps2 for s in samples], dtype=np.float64)
        f = acc.mean(axis=0)
        n = float(np.linalg.norm(f))
        if not np.isfinite(n) or n < 1e-6:
            return False
        self.g_imu = -f / n
        self.g_acc = self.g_imu.copy()
        self.last_timestamp_ns = int(samples[-1].timestamp_ns)
        return True

    def update(self, samples: Sequence[ImuSample], depth_m: np.ndarray | None = None, *,
               camera: CameraModel | None = None, floor_points_cam: np.ndarray | None = None
               ) -> GravityEstimate | None:
        """Advance the filter over ``samples`` (oldest first) and return the estimate.

        Parameters
        ----------
        samples : sequence of ImuSample
            The IMU samples since the previous call (non-finite ones are skipped).
        depth_m : ndarray (H, W), optional
            This frame's depth (metres, NaN invalid). With it (and ``camera`` given at
            construction) the floor plane is fitted near the IMU estimate and, when it agrees
            within ``floor_agree_deg``, pulls the state toward its normal with time constant
            ``floor_tau_s``.
        camera : CameraModel, optional
            The camera ``depth_m`` belongs to (default: the one given at construction).
        floor_points_cam : ndarray (N, 3), optional
            Camera-frame points to fit the floor to instead of ``depth_m`` (e.g. already
            back-projected by :func:`strided_points`).

        Returns None while the filter has never seen a sample. With no new samples the last
        estimate is returned with ``source="prior"`` and halved quality (the floor term is
        not applied then: the state and the depth would be from different times).
        """
        samples = [s for s in samples
                   if np.all(np.isfinite(s.accel_mps2)) and np.all(np.isfinite(s.gyro_radps))]
        if self.g_imu is None:
            if not samples or not self._init_from(samples):
                return None
            return self._estimate(quality=0.5)
        if not samples:
            return self._estimate(quality=0.5 * self._quality(), source="prior")
        kp = 1.0 / self.th.complementary_tau_s
        ki = self.th.gyro_bias_gain
        if self._floor_recent():
            # the floor is an acceleration-free gravity measurement: while it is seen, the
            # accelerometer (pulled by the walker's own accelerations) is trusted less
            kp = 1.0 / self.th.floor_accel_tau_s
            ki = ki * self.th.complementary_tau_s / self.th.floor_accel_tau_s
        gate = self.th.accel_gate_mps2
        ang_gate = np.radians(self.th.accel_angle_gate_deg)
        acc_ok = rej = 0
        g = self.g_imu
        ga = self.g_acc if self.g_acc is not None else g.copy()
        kp_acc = 1.0 / self.th.complementary_tau_s
        # the accelerometer-only state is needed only to vet the floor term
        floor_on = (self.th.floor_tau_s > 0 and self.th.floor_acc_agree_deg > 0
                    and (depth_m is not None or floor_points_cam is not None))
        b = self.bias_imu
        t_prev = self.last_timestamp_ns
        for s in samples:
            t = int(s.timestamp_ns)
            dt = 0.0 if t_prev is None else (t - t_prev) * 1e-9
            if dt < 0:
                continue  # out-of-order sample: skip it
            if dt > 1.0:
                dt = 1.0  # long gap: do not integrate a gyro reading over it
            t_prev = t
            w = np.asarray(s.gyro_radps, dtype=np.float64) - b
            wa = w
            f = np.asarray(s.accel_mps2, dtype=np.float64)
            fn = float(np.linalg.norm(f))
            if fn > 1e-6 and abs(fn - G_MPS2) < gate:
                meas = -f / fn
                e, ang = _tilt(meas, g)  # rotating g about e moves it towards meas
                weight = _gate_weight(ang, ang_gate)
                w = w + kp * weight * e
                b = b - ki * weight * e * dt
                if floor_on:
                    ea, anga = _tilt(meas, ga)
                    wa = wa + kp_acc * _gate_weight(anga, ang_gate) * ea
                acc_ok += 1
            else:
                rej += 1
            g = _rotate(g, -w * dt)
            g = g / np.linalg.norm(g)
            if floor_on:
                ga = _rotate(ga, -wa * dt)
                ga = ga / np.linalg.norm(ga)
        self.bias_imu = b
        self.g_imu = g
        self.g_acc = ga
        self.last_timestamp_ns = t_prev
        self.accepted, self.rejected = acc_ok, rej
        if depth_m is not None or floor_points_cam is not None:
            self._floor_update(depth_m, floor_points_cam, camera or self.camera)
        return self._estimate(self._quality())

    def _floor_recent(self) -> bool:
        """Whether the floor term corrected the state within the last ``floor_hold_s``."""
        return (self._floor_used_ns is not None and self.last_timestamp_ns is not None
                and (self.last_timestamp_ns - self._floor_used_ns) * 1e-9 <= self.th.floor_hold_s)

    def _floor_update(self, depth_m: np.ndarray | None, points: np.ndarray | None,
                      camera: CameraModel | None) -> None:
        """The floor term: a complementary correction toward the floor normal (see module)."""
        th = self.th
        self.last_floor, self.floor_used = None, False
        if th.floor_tau_s <= 0:
            return
        if points is None:
            if camera is None:
                raise ValueError("ImuGravityFilter.update: depth_m given but no camera; pass "
                                 "camera= to update or to the constructor")
            points = strided_points(depth_m, camera,  # type: ignore[arg-type]
                                    th.floor_stride_px, th.floor_max_depth_m)
        assert self.g_imu is not None and self.last_timestamp_ns is not None
        g_cam = self.R_cam_imu @ self.g_imu
        fit = fit_floor(points, g_cam, max_deviation_deg=th.floor_ransac_deviation_deg,
                        inlier_m=th.ransac_inlier_m, iterations=th.floor_iterations,
                        max_points=th.ransac_max_points, rng=self.rng,
                        min_inliers=th.floor_min_inliers)
        self.last_floor = fit
        t = self.last_timestamp_ns
        dt = 0.0 if self._floor_ns is None else min(max((t - self._floor_ns) * 1e-9, 0.0), 0.5)
        self._floor_ns = t
        if fit is None or fit.spread_m < th.floor_min_spread_m:
            # a narrow strip (a stair tread, near the stairs) fixes its tilt across the strip
            # only weakly: its normal is no measurement of gravity (see FloorFit.spread_m)
            return
        n_imu = self.R_cam_imu.T @ fit.normal_cam
        e, ang = _tilt(n_imu, self.g_imu)
        if ang > np.radians(th.floor_agree_deg) or dt <= 0:
            return
        if th.floor_acc_agree_deg > 0 and self.g_acc is not None:
            # a gentle ramp (4-5 deg) agrees with a state the floor term has already pulled
            # toward it: vet the floor against the accelerometer-only state too, which the
            # floor never moves (ramp seed 43: the state followed the ramp to 4 deg off)
            if _tilt(n_imu, self.g_acc)[1] > np.radians(th.floor_acc_agree_deg):
                return
        a = min(1.0, dt / th.floor_tau_s)
        g = _rotate(self.g_imu, -a * e)
        self.g_imu = g / np.linalg.norm(g)
        self.bias_imu = self.bias_imu - th.floor_bias_gain * e * dt
        self.floor_used = True
        self._floor_used_ns = t

    def _quality(self) -> float:
        """Expected error ratio ``e_floor / e(t)`` of the estimate (see the module docstring,
        *quality*): 1 on a frame whose floor corrected the state, falling toward
        ``quality_floor_deg / quality_accel_deg`` as the time ``t`` since then grows."""
        th = self.th
        e0, e1 = th.quality_floor_deg, max(th.quality_accel_deg, th.quality_floor_deg)
        if self._floor_used_ns is None or self.last_timestamp_ns is None:
            return e0 / e1
        t = max((self.last_timestamp_ns - self._floor_used_ns) * 1e-9, 0.0)
        e = e1 - (e1 - e0) * float(np.exp(-t / max(th.quality_tau_s, 1e-6)))
        return e0 / e

    def _estimate(self, quality: float, source: str = "imu") -> GravityEstimate:
        assert self.g_imu is not None
        g_cam = self.R_cam_imu @ self.g_imu
        return GravityEstimate(gravity_cam=g_cam / np.linalg.norm(g_cam),
                               quality=float(np.clip(quality, 0.0, 1.0)),
                               source=source)  # type: ignore[arg-type]


class GroundPlaneGravity:
    """Gravity from the floor plane, tracked over frames (fallback without IMU).

    Parameters
    ----------
    camera : CameraModel
    th : GravityThresholds
    prior_gravity_cam : ndarray, shape (3,), optional
        Initial guess (e.g. from the mount pitch). Without it the camera's +y axis is assumed
        and the first frame may deviate from it by up to 60 degrees.
    seed : int
        Seed of the RANSAC sampler (the filter is deterministic for a given seed).

    Attributes
    ----------
    gravity_cam : ndarray, shape (3,)
        State: the current unit gravity estimate in the camera frame.
    initialised : bool
        Whether a plane has been found yet.
    """

    def __init__(self, camera: CameraModel, th: GravityThresholds,
                 prior_gravity_cam: np.ndarray | None = None, seed: int = 0) -> None:
        self.camera = camera
        self.th = th
        self.rng = np.random.default_rng(seed)
        self.has_prior = prior_gravity_cam is not None
        g = np.array([0.0, 1.0, 0.0]) if prior_gravity_cam is None else np.asarray(
            prior_gravity_cam, dtype=np.float64).reshape(3)
        self.gravity_cam = g / np.linalg.norm(g)
        self.initialised = False
        self.last_inlier_fraction = 0.0

    def update(self, depth_m: np.ndarray) -> GravityEstimate:
        """Fit the floor in ``depth_m`` (H, W metres, NaN invalid) and return the estimate.

        If no acceptable plane is found the previous estimate is returned with
        ``source="prior"`` and quality 0.
        """
        th = self.th
        st = th.ransac_stride_px
        pts = backproject(depth_m, self.camera)[::st, ::st].reshape(-1, 3).astype(np.float64)
        pts = pts[np.all(np.isfinite(pts), axis=1) & (pts[:, 2] < th.ground_max_depth_m)]
        max_dev = th.max_prior_deviation_deg if (self.initialised or self.has_prior) else 60.0
        if len(pts) < 30:
            return GravityEstimate(self.gravity_cam.copy(), 0.0, "prior")
        g = self.gravity_cam
        # floor candidates: the lower part of the points along the prior gravity direction
        below = pts @ g
        cut = np.quantile(below, 0.5)
        cand = pts[below >= cut]
        if len(cand) > th.ransac_max_points:
            cand = cand[self.rng.choice(len(cand), th.ransac_max_points, replace=False)]
        cos_dev = np.cos(np.radians(max_dev))
        best_n, best_count, best_in = None, 0, None
        idx = self.rng.integers(0, len(cand), size=(th.ransac_iterations, 3))
        for i0, i1, i2 in idx:
            a, b, c = cand[i0], cand[i1], cand[i2]
            n = np.cross(b - a, c - a)
            nn = float(np.linalg.norm(n))
            if nn < 1e-9:
                continue
            n /= nn
            if n @ g < 0:
                n = -n
            if n @ g < cos_dev:
                continue
            inl = np.abs((cand - a) @ n) < th.ransac_inlier_m
            cnt = int(inl.sum())
            # among horizontal planes prefer the lowest (the floor, not a table top)
            if cnt > best_count:
                best_n, best_count, best_in = n, cnt, inl
        if best_n is None or best_count < 20:
            return GravityEstimate(self.gravity_cam.copy(), 0.0, "prior")
        n, _ = fit_plane(cand[best_in])
        if n @ g < 0:
            n = -n
        if n @ g < cos_dev:
            return GravityEstimate(self.gravity_cam.copy(), 0.0, "prior")
        beta = th.ground_smoothing if self.initialised else 1.0
        new = (1.0 - beta) * g + beta * n
        self.gravity_cam = new / np.linalg.norm(new)
        self.initialised = True
        self.last_inlier_fraction = best_count / len(cand)
        quality = float(min(1.0, 2.0 * self.last_inlier_fraction))
        return GravityEstimate(self.gravity_cam.copy(), quality, "ground_plane")
