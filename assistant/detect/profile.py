"""Depth-profile features for up / down / not-stairs recognition (Munoz et al. 2016, Sec. 3.3).

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016. Sec. 3.3 takes the depth values along the vertical line through
the midpoints of a staircase candidate's parallel lines (the 480 values of a 640x480 depth column)
as the feature vector of an SVM (Sec. 3.4). That *raw* profile depends on the camera height,
pitch and intrinsics, so a model trained on one rig does not transfer to another. This module
provides both:

``raw``
    The paper's feature: depth along the midpoint line, resampled to a fixed length, invalid
    samples (inf, 0, negative, NaN) filled from their valid neighbours, then divided by the far
    limit so the values lie in [0, 1].
``shape``
    Scale-free shape descriptors of the log-depth profile relative to its bottom (nearest-floor)
    value: the largest depth discontinuity going up the image and where it is, the number of
    discontinuities, how linear the inverse depth is over the lower and upper halves (a plane is
    a straight line in inverse depth versus image row, whatever the camera height, pitch or focal
    length), and quantiles of the relative log depth. A change of camera height multiplies all
    depths and leaves these unchanged; they need no camera model, so they can be computed from a
    profile alone.
``steps`` (the default of the shipped model in session 2)
    ``shape`` plus two step-edge descriptors (:func:`step_features`) computed at the full
    resolution of the profile: a staircase seen along its fall line alternates treads (depth
    grows quickly with the image row) and risers (depth nearly constant), so the derivative of
    log depth carries a train of sharp, regularly spaced spikes, while a floor, a wall or a ramp
    gives a smooth derivative. The descriptors are the rate of such spikes per 100 near rows
    and the fraction of the log-depth variation carried by them. They are ratios of log-depth
    differences, so they too survive a change of camera height; spike rates are counted on the
    profile resampled to :data:`RAW_LENGTH` rows, so they do not depend on its sampling.
``structure`` (the kind of the shipped model in session 3)
    ``steps`` without the four quantiles of the relative log depth (max, min, 75th percentile,
    median). Those say how far the profile reaches beyond its bottom sample, which depends on
    the camera pitch and vertical field of view as much as on the scene; the 11 remaining
    values describe the profile's structure: its depth discontinuities (size, sign, position,
    count), how planar its lower and upper halves are, and the step-edge spikes. (The slopes of
    the two halves still change somewhat with pitch and focal length.) Dropping the quantiles
    was chosen by comparing results on held-out real sequences (so those figures are somewhat
    optimistic); ``benchmarks/results/classifier_real_heldout*.json`` hold them.
``upward`` (session 4; the kind of the shipped model, chosen by its training CV)
    ``structure`` without the largest *downward* jump (depth falling going up the image: an
    overhang, a door lintel or a ceiling edge above the walking surface). Above a down-flight
    the real profiles usually see such an edge (the far wall or ceiling over the descent), so
    the SVM learns it as evidence of "down"; a floor that runs into an open hall under a lintel
    shows the same edge and was read as "down" (sequence ``open2``). The 10 remaining values
    describe only the ground side: upward discontinuities, planarity of the two halves and the
    step-edge spikes. Whether ``upward`` or ``structure`` is used is chosen by grouped CV inside
    each held-out fold (``benchmarks/eval_classifier_selection.py``).
``upward_knee`` (session 9)
    ``upward`` followed by the four *knee* descriptors (:func:`knee_features`) of what the
    near surface runs into: a plane seen along the column is a straight line in inverse depth
    versus image row, so the profile's normalised inverse depth is fitted by two lines with a
    free break. The ratio of the upper line's slope to the lower one's is about 0 for a
    vertical face (shelving, a wall: floor, then a face), between 0 and 1 for an incline (an
    up flight), and the log-depth jump at the break is large when the floor ends at a drop and
    a far face is seen beyond it (a down flight from its top). These separate the simulated
    shelving from up flights, but on the real profile set's camera they cost 1.4-2.8 points
    (its smoothed depth makes the top of an up flight look like a face), so the knee block is
    a *sensor-specific* block (the target-only copy of the feature augmentation of Daume III,
    "Frustratingly easy domain adaptation", ACL 2007, Sec. 4): measured on the pipeline's
    sensor, zero on the real profile set's (``profile_features(..., sensor="real")``).
``upward_knee_dk`` (session 17)
    ``upward_knee`` with the knee block measured on *both* sensors, each in its own columns: the
    full feature augmentation of Daume III (ACL 2007, Sec. 4, the source- and target-specific
    copies) for that block: ``upward`` (shared), then the knee block of the pipeline's sensor
    (zero on the real set's camera), then the knee block of the real set's camera (zero on the
    pipeline's). The real sensor's knee then informs the real rows without being read on the
    simulated rows' scale (the shared knee block cost 1.4-2.8 points in session 9).
``invariant`` (session 13)
    Only descriptors that read the same on the real profile set's smooth depth and on the
    OAK-D's quantised disparity, with no sensor-specific block: ``upward`` without its two
    step-edge spike descriptors, then :func:`knee_features` on every sensor, then the
    floor-relative height descriptors (:func:`floor_height_features`, the projective form of
    "height above the floor", free of camera height, pitch and intrinsics). Measured on the
    real set (every 15th profile) against its copies seen through the OAK-D's disparity model
    (:func:`requantise_disparity`): the spike rate moves by 33 standard deviations of the real
    set and the spike-carried variation by 1.0; every descriptor kept here by at most 0.05
    (the floor fit's residual 0.17).
``geometry``
    The profile lifted to 3D with the camera model and rotated into the gravity frame: for each
    sample, its horizontal distance from the camera and its height above the nearest (bottom)
    sample. Gravity comes from the IMU when it is known; otherwise the pitch is estimated from the
    profile itself, assuming the scene is made of horizontal and vertical planes (treads, risers,
    floors, walls), see :func:`estimate_pitch_manhattan`. Those two curves, resampled along the
    profile, plus the orientation histogram of its segments, are invariant to camera height
    (heights are relative), pitch (gravity frame) and focal length (metric units).

Invalid depth (0, inf, negative, NaN) is converted to NaN on entry, explicitly, and never reaches
the classifier as a number: the raw feature fills gaps by interpolation between valid neighbours,
and the geometric feature skips them.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

FeatureKind = Literal["raw", "shape", "steps", "structure", "upward", "upward_knee",
                      "upward_knee_dk", "upward_knee_qs", "invariant", "invariant_rs", "geometry"]
#: Sensors a profile can come from: the pipeline's (the OAK-D, and its simulation) or the
#: camera of the real profile set (``../shared/data/stair-profiles``).
Sensor = Literal["pipeline", "real"]

#: Number of samples of the raw profile in the real data set (a 376-row depth column).
RAW_LENGTH = 376
#: Samples of each resampled geometric curve.
GEOM_SAMPLES = 48
#: Bins of the segment-orientation histogram (0..180 deg in the gravity frame).
ORIENT_BINS = 12
#: Horizontal-distance bins (metres beyond the nearest sample) of the height map.
DIST_BINS = np.arange(0.0, 4.01, 0.25)


def clean_profile(profile_m: np.ndarray, min_m: float = 0.1, max_m: float = 20.0) -> np.ndarray:
    """Return the profile as float64 with every invalid sample set to NaN.

    Parameters
    ----------
    profile_m : ndarray, shape (N,)
        Depth (metres) along the midpoint line, top of the image first.
    min_m, max_m : float
        Valid depth range; 0, negative, inf, NaN and values outside the range become NaN.

    Returns
    -------
    ndarray, shape (N,), float64, NaN where invalid.
    """
    p = np.asarray(profile_m, dtype=np.float64).ravel().copy()
    bad = ~np.isfinite(p) | (p <= 0.0) | (p < min_m) | (p > max_m)
    p[bad] = np.nan
    return p


def fill_invalid(profile: np.ndarray, fill_m: float) -> np.ndarray:
    """Fill NaN samples by linear interpolation between valid neighbours.

    Leading / trailing gaps take the nearest valid value; an all-invalid profile becomes
    ``fill_m`` everywhere.
    """
    p = np.asarray(profile, dtype=np.float64).copy()
    ok = np.isfinite(p)
    if not ok.any():
        p[:] = fill_m
        return p
    if ok.all():
        return p
    idx = np.arange(p.size)
    p[~ok] = np.interp(idx[~ok], idx[ok], p[ok])
    return p


def resample(values: np.ndarray, n: int) -> np.ndarray:
    """Linearly resample a 1-D array (no NaN) to ``n`` samples over the same extent."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == n:
        return v.copy()
    if v.size == 1:
        return np.full(n, v[0])
    x_old = np.linspace(0.0, 1.0, v.size)
    x_new = np.linspace(0.0, 1.0, n)
    return np.interp(x_new, x_old, v)


def raw_features(profile_m: np.ndarray, n: int = RAW_LENGTH, max_m: float = 20.0) -> np.ndarray:
    """The paper's feature (Sec. 3.3): the depth profile resampled to ``n`` values in [0, 1].

    Invalid samples are filled from valid neighbours (an all-invalid profile reads as ``max_m``),
    then the profile is divided by ``max_m``.
    """
    p = fill_invalid(clean_profile(profile_m, max_m=max_m), max_m)
    return (resample(p, n) / max_m).astype(np.float64)


SHAPE_LENGTH = 13


def relative_log_depth(raw: np.ndarray, max_m: float = 20.0, n: int = 47) -> np.ndarray:
    """Log depth of a cleaned profile (:func:`clean_profile`, top first) relative to its bottom
    (the median of its lowest 1/24, at least 4 samples: the nearest floor), invalid samples
    interpolated (:func:`fill_invalid`) and the depth capped at ``max_m``, resampled to ``n``
    values (:func:`resample`). Scale-free: the same for any camera height along the column;
    ``exp(-r)`` is the inverse depth normalised by the bottom value."""
    z = np.minimum(fill_invalid(raw, max_m), max_m)
    rel = np.log(z) - np.log(np.median(z[-max(4, raw.size // 24):]))
    return resample(rel, n)


def shape_features(profile_m: np.ndarray, max_m: float = 20.0, far_m: float = 10.0) -> np.ndarray:
    """Scale-free shape descriptors of a depth profile (13 values), see the module docstring.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth in metres along the midpoint line, top first; inf / 0 / NaN invalid (N >= 16).
    max_m : float
        Far limit; invalid samples are interpolated from valid neighbours, all-invalid reads
        as ``max_m``.
    far_m : float
        Samples beyond this (or invalid) count as "far / unseen".

    Returns
    -------
    ndarray (13,): far fraction, largest upward log-depth jump, its position (0 top .. 1 bottom),
    number of jumps > 0.12, largest downward jump, slope and RMS residual of the normalised
    inverse depth over the lower half and over the upper half, and max / min / 75th percentile /
    median of the relative log depth.
    """
    raw = clean_profile(profile_m, max_m=max_m)
    n_in = raw.size
    if n_in < 16:
        raise ValueError(f"profile has {n_in} samples; shape features need at least 16")
    far = float(np.mean(~np.isfinite(raw) | (np.nan_to_num(raw, nan=np.inf) > far_m)))
    r = relative_log_depth(raw, max_m)
    up = r[:-1] - r[1:]  # > 0 where depth grows going up the image
    x = np.linspace(0.0, 1.0, r.size)
    q = np.exp(-r)  # inverse depth normalised by the bottom value
    half = r.size // 2

    def line(xs: np.ndarray, ys: np.ndarray) -> tuple[float, float]:
        a = np.vstack([xs, np.ones_like(xs)]).T
        c = np.linalg.lstsq(a, ys, rcond=None)[0]
        return float(c[0]), float(np.sqrt(np.mean((ys - a @ c) ** 2)))

    s_lo, e_lo = line(x[half:], q[half:])
    s_hi, e_hi = line(x[:half], q[:half])
    return np.array([
        far, float(up.max()), float(np.argmax(up)) / up.size, float(np.sum(up > 0.12)),
        float((-up).max()), s_lo, e_lo, s_hi, e_hi, float(r.max()), float(r.min()),
        float(np.percentile(r, 75)), float(np.median(r)),
    ])


#: Number of step-edge descriptors (:func:`step_features`).
STEP_LENGTH = 2


def running_median(values: np.ndarray, window: int) -> np.ndarray:
    """Median over a centred window of ``window`` samples (odd), edges padded with the end
    values (like ``scipy.ndimage.median_filter(..., mode="nearest")``)."""
    v = np.asarray(values, dtype=np.float64)
    half = window // 2
    padded = np.pad(v, half, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.partition(win, half, axis=1)[:, half]  # the middle of 2 * half + 1 values


def step_features(profile_m: np.ndarray, *, max_m: float = 20.0, near_m: float = 6.0,
                  window: int = 31, spike_log: float = 0.006, inv_depth_step: float = 0.0,
                  quant_sigmas: float = 3.0) -> np.ndarray:
    """Step-edge descriptors of a depth profile (2 values), see the module docstring.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth in metres along the midpoint line, top first; inf / 0 / NaN invalid (N >= 16).
        Resampled (linearly in log depth) to :data:`RAW_LENGTH` samples first.
    max_m : float
        Far limit; invalid samples are interpolated from valid neighbours.
    near_m : float
        Only rows nearer than this count (stereo noise grows with depth squared; far rows are
        spiky whatever the scene).
    window : int
        Rows of the running median that is the smooth part of the log-depth derivative.
    spike_log : float
        A local maximum of the high-passed derivative above this (log depth per row; 0.006 is
        a 0.6 % depth step between neighbouring rows) is a spike.
    inv_depth_step : float
        The sensor's inverse-depth resolution (1/m; ``1 / (2^bits f B)``, 0.0038 for the
        OAK-D's 1/8 px disparity; 0 for a smooth sensor, the default, which leaves the
        descriptors as they were). One quantisation step is a log-depth step of
        ``inv_depth_step * z`` at depth ``z``, so every row's high-passed derivative is first
        lowered by ``quant_sigmas`` such steps (session 13): the spikes then count the scene's
        edges, not the sensor's quantisation.
    quant_sigmas : float
        Quantisation steps removed from the high-passed derivative: 3, because with the
        simulator's 0.1 px matching noise (0.8 of a 1/8 px step) the derivative of two
        quantised rows has a standard deviation of about 1.2 steps, so 3 steps is 2.5 of them.

    Returns
    -------
    ndarray (2,): spikes per 100 near rows; positive high-pass variation over the total
    absolute variation of log depth (0..1). Both are 0 when fewer than 8 rows are near.
    """
    raw = clean_profile(profile_m, max_m=max_m)
    if raw.size < 16:
        raise ValueError(f"profile has {raw.size} samples; step features need at least 16")
    r = np.log(np.minimum(fill_invalid(raw, max_m), max_m))
    r = resample(r, RAW_LENGTH)
    d = r[:-1] - r[1:]  # > 0 where depth grows going up the image
    near = np.exp(np.minimum(r[:-1], r[1:])) < near_m
    n_near = int(near.sum())
    if n_near < 8:
        return np.zeros(STEP_LENGTH)
    hp = np.where(near, d - running_median(d, window), 0.0)
    if inv_depth_step > 0.0:
        z_row = np.exp(np.minimum(r[:-1], r[1:]))
        hp = np.where(near, hp - quant_sigmas * inv_depth_step * z_row, 0.0)
    peak = (hp[1:-1] > hp[:-2]) & (hp[1:-1] >= hp[2:]) & (hp[1:-1] > spike_log)
    rate = 100.0 * float(peak.sum()) / n_near
    carried = float(np.clip(hp[near], 0.0, None).sum() / (np.abs(d[near]).sum() + 1e-9))
    return np.array([rate, carried])


def steps_features(profile_m: np.ndarray, max_m: float = 20.0) -> np.ndarray:
    """:func:`shape_features` followed by :func:`step_features` (15 values)."""
    return np.concatenate([shape_features(profile_m, max_m=max_m),
                           step_features(profile_m, max_m=max_m)])


#: Indices of :func:`shape_features` kept by the ``structure`` kind: far fraction, the largest
#: upward jump and its position, the jump count, the largest downward jump, and slope and RMS
#: residual of the lower and upper halves (the four relative-log-depth quantiles are dropped).
STRUCTURE_SHAPE_INDEX = (0, 1, 2, 3, 4, 5, 6, 7, 8)
#: Number of ``structure`` features.
STRUCTURE_LENGTH = len(STRUCTURE_SHAPE_INDEX) + STEP_LENGTH


def structure_features(profile_m: np.ndarray, max_m: float = 20.0,
                       inv_depth_step: float = 0.0) -> np.ndarray:
    """:func:`shape_features` without its four relative-log-depth quantiles, followed by
    :func:`step_features` (11 values, see the module docstring; ``inv_depth_step``: the
    sensor's inverse-depth resolution, passed to :func:`step_features`)."""
    return np.concatenate([shape_features(profile_m, max_m=max_m)[list(STRUCTURE_SHAPE_INDEX)],
                           step_features(profile_m, max_m=max_m, inv_depth_step=inv_depth_step)])


#: Indices of :func:`structure_features` kept by the ``upward`` kind: everything but the largest
#: downward jump (index 4).
UPWARD_INDEX = tuple(i for i in range(STRUCTURE_LENGTH) if i != 4)
#: Number of ``upward`` features.
UPWARD_LENGTH = len(UPWARD_INDEX)


def upward_features(profile_m: np.ndarray, max_m: float = 20.0,
                    inv_depth_step: float = 0.0) -> np.ndarray:
    """:func:`structure_features` without the largest downward jump (10 values, see the module
    docstring)."""
    return structure_features(profile_m, max_m=max_m,
                              inv_depth_step=inv_depth_step)[list(UPWARD_INDEX)]


#: Number of knee descriptors (:func:`knee_features`).
KNEE_LENGTH = 4


def knee_features(profile_m: np.ndarray, max_m: float = 20.0, n: int = 47,
                  break_range: tuple[float, float] = (0.15, 0.85)) -> np.ndarray:
    """What the near surface of a profile runs into (4 values, see the module docstring).

    The inverse depth of the profile, normalised by its bottom (nearest-floor) value as in
    :func:`shape_features` and resampled to ``n`` samples (top first), is fitted by two
    least-squares lines, one above and one below a break; the break is the sample in
    ``break_range`` (fractions of the profile, top = 0) with the smallest total squared
    residual. Any plane crossed by the column is a straight line in inverse depth versus image
    row (whatever the camera height, pitch or focal length), so the two lines are the near
    surface and the surface beyond it.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth in metres along the midpoint line, top first; inf / 0 / NaN invalid (N >= 16).
    max_m : float
        Far limit; invalid samples are interpolated from valid neighbours.
    n : int
        Samples of the resampled inverse-depth profile.
    break_range : (float, float)
        Fractions of the profile between which the break is searched.

    Returns
    -------
    ndarray (4,): slope ratio upper / lower line (clipped to [-3, 3]; 0 = a vertical face
    above a floor, 0..1 an incline, 1 one plane), the log-depth jump from the lower to the
    upper line at the break (clipped to [-3, 3]; > 0: the upper surface is farther, a drop),
    the break position (0 top .. 1 bottom) and the RMS residual of the two lines.
    """
    raw = clean_profile(profile_m, max_m=max_m)
    if raw.size < 16:
        raise ValueError(f"profile has {raw.size} samples; knee features need at least 16")
    q = np.exp(-relative_log_depth(raw, max_m, n))
    x = np.linspace(0.0, 1.0, n)
    # cumulative sums give every split's two least-squares lines in O(n)
    cx, cq = np.cumsum(x), np.cumsum(q)
    cxx, cxq, cqq = np.cumsum(x * x), np.cumsum(x * q), np.cumsum(q * q)

    def fit(lo: int, hi: int) -> tuple[float, float, float]:
        """Slope, intercept and squared residual of samples lo..hi-1."""
        def part(c: np.ndarray) -> float:
            return float(c[hi - 1] - (c[lo - 1] if lo > 0 else 0.0))
        m = hi - lo
        sx, sq, sxx, sxq, sqq = part(cx), part(cq), part(cxx), part(cxq), part(cqq)
        vxx = sxx - sx * sx / m
        slope = (sxq - sx * sq / m) / vxx if vxx > 1e-12 else 0.0
        icpt = (sq - slope * sx) / m
        sse = max(sqq - sq * sq / m - slope * (sxq - sx * sq / m), 0.0)
        return slope, icpt, sse

    best: tuple[float, int, tuple, tuple] | None = None
    for b in range(max(2, int(break_range[0] * n)), min(n - 2, int(break_range[1] * n))):
        up, lo_ = fit(0, b), fit(b, n)
        if best is None or up[2] + lo_[2] < best[0]:
            best = (up[2] + lo_[2], b, up, lo_)
    assert best is not None
    sse, b, (s_up, i_up, _), (s_lo, i_lo, _) = best
    xb = x[b]
    q_up, q_lo = max(s_up * xb + i_up, 1e-3), max(s_lo * xb + i_lo, 1e-3)
    ratio = float(np.clip(s_up / s_lo, -3.0, 3.0)) if abs(s_lo) > 1e-6 else 0.0
    jump = float(np.clip(np.log(q_lo) - np.log(q_up), -3.0, 3.0))
    return np.array([ratio, jump, b / n, float(np.sqrt(sse / n))])


def upward_knee_features(profile_m: np.ndarray, max_m: float = 20.0,
                         sensor: Sensor = "pipeline") -> np.ndarray:
    """:func:`upward_features` followed by :func:`knee_features` (14 values); on the real
    profile set's camera (``sensor="real"``) the knee block is zero (see the module
    docstring)."""
    knee = (knee_features(profile_m, max_m=max_m) if sensor == "pipeline"
            else np.zeros(KNEE_LENGTH))
    return np.concatenate([upward_features(profile_m, max_m=max_m), knee])


def upward_knee_dk_features(profile_m: np.ndarray, max_m: float = 20.0,
                            sensor: Sensor = "pipeline") -> np.ndarray:
    """:func:`upward_features`, then the knee block (:func:`knee_features`) of the pipeline's
    sensor, then that of the real profile set's camera (18 values; the block of the other
    sensor is zero, see the module docstring).

    Raises
    ------
    ValueError
        If ``sensor`` is not ``"pipeline"`` or ``"real"``.
    """
    if sensor not in ("pipeline", "real"):
        raise ValueError(f"unknown sensor {sensor!r}; use 'pipeline' or 'real'")
    knee = knee_features(profile_m, max_m=max_m)
    zero = np.zeros(KNEE_LENGTH)
    blocks = (knee, zero) if sensor == "pipeline" else (zero, knee)
    return np.concatenate([upward_features(profile_m, max_m=max_m), *blocks])


def upward_knee_qs_features(profile_m: np.ndarray, *, sensor: Sensor,
                            inv_depth_step: float | None, max_m: float = 20.0) -> np.ndarray:
    """:func:`upward_knee_features` whose spike descriptors, on the pipeline's sensor, discount
    its disparity quantisation (:func:`step_features` with ``inv_depth_step``; session 13).

    On the real profile set's camera (smooth depth) the vector is exactly
    :func:`upward_knee_features`'. On the OAK-D the plain spike rate reads 25-28 per 100 rows
    on every class (the 1/8 px steps), and it moves by 33 real-set standard deviations when a
    real profile is re-quantised like the OAK-D; with 3 quantisation steps discounted it reads
    0 / 0.6 / 0 (up / down / flat medians) on such re-quantised real profiles and 0 / 1.2 / 0 on
    the simulated training candidates (seeds 0-5, 20-31): the same scene edges on both.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth (metres) along the line, top first; invalid samples as in :func:`step_features`.
    sensor : {"pipeline", "real"}
        The camera the profile comes from.
    inv_depth_step : float or None
        The pipeline sensor's inverse-depth resolution, 1/m (``1 / (2^bits fx B)``); required
        on ``"pipeline"``, ignored on ``"real"``.
    max_m : float
        Far limit of valid depth.

    Raises
    ------
    ValueError
        If ``sensor`` is ``"pipeline"`` and ``inv_depth_step`` is None or not positive.
    """
    if sensor == "real":
        return upward_knee_features(profile_m, max_m=max_m, sensor="real")
    if inv_depth_step is None or not inv_depth_step > 0.0:
        raise ValueError(f"inv_depth_step is {inv_depth_step!r}: the upward_knee_qs features of "
                         "the pipeline's sensor need its inverse-depth resolution, "
                         "1 / (2^subpixel_bits * fx * baseline_m) in 1/m")
    return np.concatenate([upward_features(profile_m, max_m=max_m, inv_depth_step=inv_depth_step),
                           knee_features(profile_m, max_m=max_m)])


#: Number of floor-relative height descriptors (:func:`floor_height_features`).
FLOOR_LENGTH = 10
#: Height above the floor (in camera heights) beyond which a sample is off the floor: 0.08 is
#: 0.12 m for a camera 1.5 m up, under one riser (0.15-0.18 m).
FLOOR_TAU = 0.08


def floor_relative_height(profile_m: np.ndarray, *, max_m: float = 20.0,
                          floor_frac: float = 0.25, min_floor: int = 8
                          ) -> tuple[np.ndarray, float] | None:
    """Height of each sample above the near floor, in units of the camera's height over it.

    Along any straight image line, a pinhole camera's ray through the sample at parameter
    ``t`` drops ``(alpha t + beta)`` metres per metre of depth, so a point at depth ``Z`` lies
    ``Y = (alpha t + beta) Z`` below the camera (the line's image coordinates are affine in
    ``t``, and so is the dot product of gravity with the back-projected ray ``K^-1 (u, v, 1)``;
    Hartley and Zisserman, Sec. 6.1 and 8.6). A horizontal floor ``h`` below the camera is
    therefore a straight line in inverse depth, ``q_floor(t) = (alpha t + beta) / h``, and any
    sample's height above that floor, divided by ``h``, is

        ``H(t) = 1 - q_floor(t) / q(t)``,

    with no camera height, pitch, roll or intrinsics left in it: the projective form of the
    issue's "height above the floor in the gravity frame" (Munoz et al. 2016, Sec. 3.3 asks for
    features that survive a change of rig). ``q_floor`` is fitted to the bottom ``floor_frac``
    of the valid samples (the walker's own floor, nearest the feet), by least squares trimmed
    once to the samples within three median absolute residuals. Treads of an up flight then
    read about +0.1 per step, a down flight's lower steps and landing negative, a wall or a
    shelf face rises towards 1 (the camera's height) and beyond. Quantised disparity (the
    OAK-D's 1/8 px, 0.0038 1/m) moves ``H`` by about 1 % at 3 m: the block survives it.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth (metres) along the line, top first; inf / 0 / NaN / out of range invalid. Invalid
        samples are skipped (never interpolated).
    max_m : float
        Far limit of valid depth.
    floor_frac : float
        Fraction of the valid samples, from the bottom, that the floor line is fitted to.
    min_floor : int
        Fewest valid samples the floor fit needs.

    Returns
    -------
    (H, t) or None
        ``H`` (N,) float64, NaN where the sample is invalid, and ``t`` the relative residual of
        the floor fit (RMS of ``q - q_floor`` over the median floor ``q``). ``None`` when fewer
        than ``min_floor`` samples are valid or the fitted floor is not nearer than the
        profile at its bottom (``q_floor <= 0`` there: no floor under the line).
    """
    z = clean_profile(profile_m, max_m=max_m)
    n = z.size
    ok = np.flatnonzero(np.isfinite(z))
    if ok.size < max(min_floor, 2):
        return None
    x = np.linspace(0.0, 1.0, n)
    q = 1.0 / z
    fl = ok[-max(min_floor, int(round(floor_frac * ok.size))):]
    a = np.vstack([x[fl], np.ones(fl.size)]).T
    c = np.linalg.lstsq(a, q[fl], rcond=None)[0]
    res = np.abs(q[fl] - a @ c)
    keep = res <= 3.0 * max(float(np.median(res)), 1e-9)
    if keep.sum() >= min_floor:
        c = np.linalg.lstsq(a[keep], q[fl][keep], rcond=None)[0]
    qf = c[0] * x + c[1]
    if qf[fl[-1]] <= 0.0:
        return None
    rel = float(np.sqrt(np.mean((q[fl] - qf[fl]) ** 2)) / max(float(np.median(q[fl])), 1e-9))
    return 1.0 - qf / q, rel


def floor_height_features(profile_m: np.ndarray, max_m: float = 20.0,
                          tau: float = FLOOR_TAU) -> np.ndarray:
    """Descriptors of the floor-relative height profile (10 values, :func:`floor_relative_height`).

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth (metres) along the line, top first; invalid samples are skipped (N >= 16).
    max_m : float
        Far limit of valid depth.
    tau : float
        |H| above which a sample is off the floor (camera heights, :data:`FLOOR_TAU`).

    Returns
    -------
    ndarray (10,): fraction of the valid samples below the floor (H < -tau: beyond a drop) and
    above it (H > tau); the 5th, 25th, 50th, 75th and 95th percentiles of H; the median H of
    the 10 % of samples just above where the floor ends (going up the image from the bottom,
    the first 5 consecutive valid samples off the floor; 0 if it never ends); that position
    (0 top .. 1 bottom; 0 if it never ends); the floor fit's relative residual. H is clipped to
    [-2, 2] (a sample far beyond a drop has H near -inf). All zero when there is no floor fit
    (:func:`floor_relative_height` returns None).
    """
    raw = clean_profile(profile_m, max_m=max_m)
    if raw.size < 16:
        raise ValueError(f"profile has {raw.size} samples; floor features need at least 16")
    fit = floor_relative_height(raw, max_m=max_m)
    if fit is None:
        return np.zeros(FLOOR_LENGTH)
    h_all, rel = fit
    ok = np.flatnonzero(np.isfinite(h_all))
    h = np.clip(h_all[ok], -2.0, 2.0)  # valid samples, top first
    off = np.abs(h) > tau
    run = np.convolve(off[::-1].astype(int), np.ones(5, int), mode="valid")  # bottom first
    starts = np.flatnonzero(run == 5)
    if starts.size:
        i_end = h.size - 1 - int(starts[0])  # the bottom-most of the 5 off-floor samples
        span = max(5, int(round(0.1 * h.size)))
        beyond = float(np.median(h[max(0, i_end - span + 1):i_end + 1]))
        where = float(ok[i_end]) / (raw.size - 1)
    else:
        beyond, where = 0.0, 0.0
    pct = np.percentile(h, [5, 25, 50, 75, 95])
    return np.concatenate([[float(np.mean(h < -tau)), float(np.mean(h > tau))], pct,
                           [beyond, where, min(rel, 1.0)]])


#: Indices of :func:`upward_features` kept by the ``invariant`` kind: all but the two step-edge
#: spike descriptors (:func:`step_features`), which read the OAK-D's disparity quantisation.
INVARIANT_UPWARD_INDEX = tuple(range(UPWARD_LENGTH - STEP_LENGTH))
#: Number of ``invariant`` features.
INVARIANT_LENGTH = len(INVARIANT_UPWARD_INDEX) + KNEE_LENGTH + FLOOR_LENGTH


def _invariant_parts(profile_m: np.ndarray, max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`invariant_features` and the spike descriptors it leaves out (the last
    ``STEP_LENGTH`` values of :func:`upward_features`, i.e. :func:`step_features`), from one
    :func:`upward_features` call."""
    up = upward_features(profile_m, max_m=max_m)
    inv = np.concatenate([up[list(INVARIANT_UPWARD_INDEX)],
                          knee_features(profile_m, max_m=max_m),
                          floor_height_features(profile_m, max_m=max_m)])
    return inv, up[UPWARD_LENGTH - STEP_LENGTH:]


def invariant_features(profile_m: np.ndarray, max_m: float = 20.0) -> np.ndarray:
    """:func:`upward_features` without the spike descriptors, :func:`knee_features` and
    :func:`floor_height_features` (22 values, the same on every sensor; see the module
    docstring)."""
    return _invariant_parts(profile_m, max_m)[0]


def invariant_rs_features(profile_m: np.ndarray, sensor: Sensor = "pipeline",
                          max_m: float = 20.0) -> np.ndarray:
    """:func:`invariant_features` followed by the two spike descriptors of
    :func:`step_features` as a block of the real profile set's camera only (24 values; session
    13): the spikes carry "stairs" on the real set's smooth depth and only the disparity
    quantisation on the OAK-D, so they are the sensor-specific block (the source-only copy of
    Daume III, ACL 2007, Sec. 4), zero on ``sensor="pipeline"``, while every descriptor that
    reads the same on both sensors is shared."""
    inv, spikes = _invariant_parts(profile_m, max_m)
    return np.concatenate([inv, spikes if sensor == "real" else np.zeros(STEP_LENGTH)])


#: Rows of the box filter of :func:`smooth_inverse_depth` used to make the simulated OAK-D's
#: profiles look like the real profile set's (``--augment-smoothed``, session 11). Chosen
#: before any accuracy was seen, by matching feature distributions only: over the windows
#: 5, 7, 9, 11, 15, the simulated training candidates (seeds 0-5, 20-31) smoothed with 11 rows
#: have the smallest mean gap to the real set's class means of the ten ``upward`` features
#: (0.68 standard deviations of the real set, against 3.84 unsmoothed: the spike rate reads
#: 24-27 per 100 rows on every simulated class, 0.7-1.5 on the real set; smoothed 0.66 / 1.67
#: / 0.15 for up / down / flat, real 1.51 / 1.54 / 0.71).
SMOOTH_AUGMENT_WINDOW = 11


def smooth_inverse_depth(profile_m: np.ndarray, window: int = SMOOTH_AUGMENT_WINDOW,
                         max_m: float = 20.0) -> np.ndarray:
    """A profile with its inverse depth averaged over ``window`` neighbouring rows.

    The pipeline's OAK-D (and its simulation) measures disparity in 1/8 px steps, so a depth
    profile is a staircase in inverse depth: steps of about 0.0038 1/m between rows, 43 % of
    neighbouring simulated samples equal. The real profile set's sensor is smooth (median step
    0.0005 1/m, 0.7 % equal), so the step-edge spikes of :func:`step_features` mean "stairs"
    there and only "quantised" on the OAK-D. A centred box filter over ``window`` rows of the
    inverse depth (inverse depth is linear in the image row on any plane, so planes stay
    planes; only the quantisation steps and the sharpest edges are averaged away) turns a
    simulated profile into one with the real set's smoothness, for training augmentation: the
    smoothed copy is a row of the *real* sensor (``sensor="real"``), kept in its source file's
    group. This is data augmentation by a model of the sensor difference, the target-domain
    copy of the augmentation of Daume III ("Frustratingly easy domain adaptation", ACL 2007,
    Sec. 4) applied to inputs rather than features.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth in metres along the midpoint line, top first; inf / 0 / NaN invalid.
    window : int
        Rows of the box filter (odd, >= 1; 1 returns the cleaned profile).
    max_m : float
        Far limit (:func:`clean_profile`); invalid samples are interpolated for the filter
        (:func:`fill_invalid`) and stay invalid (NaN) in the result.

    Returns
    -------
    ndarray (N,) float64, metres, NaN where the input was invalid.

    Raises
    ------
    ValueError
        If ``window`` is not a positive odd integer.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window is {window}; it must be a positive odd number of rows")
    z = clean_profile(profile_m, max_m=max_m)
    ok = np.isfinite(z)
    if window == 1 or not ok.any():
        return z
    q = 1.0 / fill_invalid(z, max_m)
    half = window // 2
    c = np.concatenate([[0.0], np.cumsum(np.pad(q, half, mode="edge"))])
    out = window / (c[window:] - c[:-window])
    out[~ok] = np.nan
    return out


def requantise_disparity(profile_m: np.ndarray, fx_baseline_px_m: float, *,
                         subpixel_bits: int = 3, noise_px: float = 0.1,
                         rng: np.random.Generator | None = None,
                         correlated_rows: int = 4) -> np.ndarray:
    """A smooth depth profile as a stereo camera with quantised disparity would report it.

    The stereo model of :mod:`assistant.sensing.simulate.noise` applied along one column:
    disparity ``d = f B / Z`` (Hartley and Zisserman, Sec. 11.6), matching noise
    ``N(0, noise_px^2)`` (half of the variance white, half correlated over
    ``correlated_rows`` rows, as the simulator's block-matching smear), then quantisation to
    ``2^-subpixel_bits`` px (the OAK-D's 3 fractional bits), and back to depth. Used (session
    11) to show real stair geometry to the pipeline's side of the model: the real profile set's
    rows requantised like the OAK-D are rows of the *pipeline* sensor.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth in metres, top first; inf / 0 / NaN invalid (they stay invalid).
    fx_baseline_px_m : float
        Focal length (px) times baseline (m) of the emulated camera (oakd-helmet:
        441.25 * 0.075 = 33.1 px m: steps of 0.0038 1/m).
    subpixel_bits : int
        Fractional bits of the disparity.
    noise_px : float
        Standard deviation of the disparity noise (0 = quantisation only; then ``rng`` is
        not needed).
    rng : numpy Generator, optional
        Source of the noise (required when ``noise_px > 0``).
    correlated_rows : int
        Length of the box that correlates half of the noise.

    Returns
    -------
    ndarray (N,) float64, metres, NaN where invalid or where the noisy disparity is <= 0.

    Raises
    ------
    ValueError
        If ``fx_baseline_px_m <= 0``, or noise is asked for without ``rng``.
    """
    if fx_baseline_px_m <= 0:
        raise ValueError(f"fx_baseline_px_m is {fx_baseline_px_m}; it must be > 0 (fx * B)")
    z = clean_profile(profile_m, min_m=1e-6, max_m=np.inf)
    ok = np.isfinite(z)
    d = fx_baseline_px_m / np.where(ok, z, 1.0)
    if noise_px > 0:
        if rng is None:
            raise ValueError("noise_px > 0 needs an rng (numpy.random.Generator)")
        k = max(1, int(correlated_rows))
        white = rng.normal(0.0, 1.0, z.size)
        corr = np.convolve(rng.normal(0.0, 1.0, z.size + k - 1), np.ones(k) / np.sqrt(k),
                           mode="valid")  # unit variance, correlated over k rows
        d = d + noise_px * np.sqrt(0.5) * (white + corr)
    q = 2.0 ** -subpixel_bits
    d = np.round(d / q) * q
    good = ok & (d > 0)
    return np.where(good, fx_baseline_px_m / np.where(good, d, 1.0), np.nan)


def profile_points(profile_m: np.ndarray, rows_px: np.ndarray, cols_px: np.ndarray,
                   fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Back-project profile samples to camera-frame 3D points.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth z in metres (NaN where invalid).
    rows_px, cols_px : ndarray (N,)
        Image coordinates (v, u) of each sample.
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels.

    Returns
    -------
    ndarray (N, 3) of camera-frame points (x right, y down, z forward), NaN where invalid.
    """
    z = np.asarray(profile_m, dtype=np.float64)
    x = (np.asarray(cols_px, dtype=np.float64) - cx) / fx * z
    y = (np.asarray(rows_px, dtype=np.float64) - cy) / fy * z
    return np.stack([x, y, z], axis=1)


def gravity_frame(points_cam: np.ndarray, gravity_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split camera-frame points into horizontal distance and height along gravity.

    Parameters
    ----------
    points_cam : ndarray (N, 3)
        Camera-frame points, metres (NaN rows allowed).
    gravity_cam : ndarray (3,)
        Gravity direction (pointing down) in the camera frame; normalised here.

    Returns
    -------
    dist_m : ndarray (N,)
        Horizontal distance from the camera centre, metres.
    height_m : ndarray (N,)
        Height relative to the camera centre (up positive), metres.
    """
    g = np.asarray(gravity_cam, dtype=np.float64)
    g = g / np.linalg.norm(g)
    down = points_cam @ g
    horiz = points_cam - down[:, None] * g[None, :]
    return np.linalg.norm(horiz, axis=1), -down


def pitch_to_gravity(pitch_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """Gravity (down) in the camera frame for a camera pitched down by ``pitch_rad`` and rolled
    by ``roll_rad`` (clockwise as seen by the wearer is positive)."""
    # Pitch down by p: the world down vector seen from the camera is (0, cos p, -sin p)... with
    # z forward pointing below the horizon, "down" has a positive forward component.
    g = np.array([0.0, np.cos(pitch_rad), np.sin(pitch_rad)])
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return r @ g


def estimate_pitch_manhattan(y_m: np.ndarray, z_m: np.ndarray, *, prior_rad: float = 0.35,
                             max_range_m: float = 6.0) -> float:
    """Estimate the camera pitch from a profile of horizontal and vertical surfaces.

    Indoor profiles are made of horizontal (floor, treads) and vertical (risers, walls) pieces.
    The orientations of the segments between consecutive valid points, in the camera's y-z plane,
    therefore cluster at two angles 90 deg apart; their common angle modulo 90 deg is found as the
    circular mean of 4x the segment angles, weighted by segment length over squared depth (stereo
    noise grows with z^2). Of the two candidates, the horizontal direction is the one closer to
    ``prior_rad`` (the nominal pitch of the mount).

    Parameters
    ----------
    y_m, z_m : ndarray (N,)
        Camera-frame y (down) and z (forward) of the profile samples, metres, NaN where invalid.
    prior_rad : float
        Nominal downward pitch, radians.
    max_range_m : float
        Samples further than this are ignored (too noisy).

    Returns
    -------
    float
        Downward pitch in radians.
    """
    ok = np.isfinite(y_m) & np.isfinite(z_m) & (z_m < max_range_m)
    y, z = y_m[ok], z_m[ok]
    if y.size < 4:
        return prior_rad
    dz, dy = np.diff(z), -np.diff(y)  # up is -y
    w = np.hypot(dz, dy) / np.maximum(z[1:], 0.3) ** 2
    jump = np.hypot(dz, dy) > 0.25  # depth discontinuities are not surfaces
    w = np.where(jump, 0.0, w)
    if w.sum() <= 0:
        return prior_rad
    ang = np.arctan2(dy, dz)  # orientation of the segment (mod pi)
    c = np.sum(w * np.cos(4 * ang))
    s = np.sum(w * np.sin(4 * ang))
    theta = np.arctan2(s, c) / 4.0  # in (-pi/4, pi/4]
    cands = theta + np.array([-np.pi / 2, 0.0, np.pi / 2])
    # A floor seen by a camera pitched down by p rises in camera coordinates at angle p.
    return float(cands[np.argmin(np.abs(cands - prior_rad))])


def geometry_curves(profile_m: np.ndarray, *, rows_px: np.ndarray | None = None,
                    cols_px: np.ndarray | None = None, fx: float = 350.0, fy: float = 350.0,
                    cx: float = 336.0, cy: float = 188.0, gravity_cam: np.ndarray | None = None,
                    prior_pitch_rad: float = 0.35, max_m: float = 20.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The profile as (horizontal distance, height) in the gravity frame, invalid samples removed.

    Heights are relative to the bottom-most valid sample (the point nearest the walker's feet),
    distances relative to the nearest horizontal distance, so both survive a change of camera
    height. ``rows_px`` default to 0..N-1 (a full image column), ``cols_px`` to ``cx``. Without
    ``gravity_cam`` the pitch is estimated by :func:`estimate_pitch_manhattan` (roll 0).

    Returns
    -------
    dist_m, height_m : ndarray (M,), M <= N, in profile order (top of the image first).
    """
    p = clean_profile(profile_m, max_m=max_m)
    n = p.size
    rows = np.arange(n, dtype=np.float64) if rows_px is None else np.asarray(rows_px, float)
    cols = np.full(n, cx) if cols_px is None else np.asarray(cols_px, float)
    pts = profile_points(p, rows, cols, fx, fy, cx, cy)
    if gravity_cam is None:
        pitch = estimate_pitch_manhattan(pts[:, 1], pts[:, 2], prior_rad=prior_pitch_rad)
        gravity_cam = pitch_to_gravity(pitch)
    ok = np.isfinite(p)
    if ok.sum() < 2:
        return np.zeros(0), np.zeros(0)
    dist, height = gravity_frame(pts[ok], gravity_cam)
    height = height - height[-1]
    dist = dist - np.min(dist)
    return dist, height


def geometry_features(dist_m: np.ndarray, height_m: np.ndarray,
                      n: int = GEOM_SAMPLES) -> np.ndarray:
    """Fixed-length feature vector from a gravity-frame profile.

    Concatenates: height and distance resampled to ``n`` samples along the profile (bottom first),
    the height map over horizontal distance (median height in :data:`DIST_BINS`, with the
    fraction of bins observed), the length-weighted orientation histogram of the profile's
    segments (horizontal = 0 deg, vertical = 90 deg), and summary numbers (the largest drop below
    the start, the largest rise, the fraction of depth discontinuities).
    """
    d = np.asarray(dist_m, dtype=np.float64)[::-1]  # bottom (near) first
    h = np.asarray(height_m, dtype=np.float64)[::-1]
    nb = len(DIST_BINS) - 1
    size = 2 * n + 2 * nb + ORIENT_BINS + 4
    if d.size < 2:
        return np.zeros(size)
    hs = np.clip(resample(h, n), -3.0, 3.0)
    ds = np.clip(resample(d, n), 0.0, 8.0) / 4.0
    # Height over horizontal distance.
    which = np.digitize(d, DIST_BINS) - 1
    hmap = np.zeros(nb)
    seen = np.zeros(nb)
    for b in range(nb):
        sel = which == b
        if sel.any():
            hmap[b] = np.median(h[sel])
            seen[b] = 1.0
    # Carry the last observed height forward so unobserved bins are not read as "flat".
    last = 0.0
    for b in range(nb):
        if seen[b]:
            last = hmap[b]
        else:
            hmap[b] = last
    dd, dh = np.diff(d), np.diff(h)
    seg = np.hypot(dd, dh)
    jump = seg > 0.2
    ang = np.degrees(np.arctan2(np.abs(dh), np.abs(dd) + 1e-9))  # 0 horizontal .. 90 vertical
    sign = np.sign(dh)
    ang_signed = np.where(sign >= 0, ang, -ang)  # -90 (dropping) .. 90 (rising)
    w = np.where(jump, 0.0, seg)
    hist, _ = np.histogram(ang_signed, bins=ORIENT_BINS, range=(-90.0, 90.0), weights=w)
    hist = hist / max(hist.sum(), 1e-9)
    extras = np.array([
        np.clip(-np.min(h), 0.0, 3.0),
        np.clip(np.max(h), 0.0, 3.0),
        float(jump.mean()) if jump.size else 0.0,
        np.clip(np.max(d), 0.0, 8.0) / 4.0,
    ])
    return np.concatenate([hs, ds, np.clip(hmap, -3.0, 3.0), seen, hist, extras])


def profile_features(profile_m: np.ndarray, kind: FeatureKind = "shape", *,
                     rows_px: np.ndarray | None = None, cols_px: np.ndarray | None = None,
                     fx: float = 350.0, fy: float = 350.0, cx: float = 336.0, cy: float = 188.0,
                     gravity_cam: np.ndarray | None = None, prior_pitch_rad: float = 0.35,
                     max_m: float = 20.0, sensor: Sensor = "pipeline",
                     inv_depth_step: float | None = None) -> np.ndarray:
    """Feature vector of one depth profile.

    Parameters
    ----------
    profile_m : ndarray (N,)
        Depth along the midpoint line in metres, top of the image first; inf / 0 / NaN invalid.
    kind : {"raw", "shape", "steps", "structure", "upward", "upward_knee", "upward_knee_dk",
            "upward_knee_qs", "invariant", "invariant_rs", "geometry"}
        ``raw`` is the paper's feature (:func:`raw_features`), ``shape`` the scale-free
        descriptors (:func:`shape_features`), ``steps`` those plus the step-edge descriptors
        (:func:`steps_features`), ``structure`` ``steps`` without the reach quantiles
        (:func:`structure_features`), ``upward`` ``structure`` without the downward jump
        (:func:`upward_features`), ``upward_knee`` that plus the knee descriptors
        (:func:`upward_knee_features`), ``upward_knee_dk`` that with a knee block per sensor
        (:func:`upward_knee_dk_features`), ``upward_knee_qs`` that with quantisation-aware spikes
        (:func:`upward_knee_qs_features`), ``invariant`` the sensor-free one
        (:func:`invariant_features`), ``invariant_rs`` that with the spikes as a block of the
        real set's camera (:func:`invariant_rs_features`), ``geometry`` the gravity-frame one
        (:func:`geometry_features`).
    rows_px, cols_px : ndarray (N,), optional
        Image coordinates of the samples (default: a full column 0..N-1 at ``cx``).
    fx, fy, cx, cy : float
        Intrinsics (defaults: the 672x376 stereo camera assumed for the real profile set).
    gravity_cam : ndarray (3,), optional
        Gravity (down) in the camera frame; estimated from the profile when absent.
    prior_pitch_rad : float
        Nominal pitch used to disambiguate the estimate.
    max_m : float
        Far limit of valid depth.
    sensor : {"pipeline", "real"}
        The camera the profile comes from; only ``upward_knee``, ``upward_knee_dk``,
        ``upward_knee_qs`` and ``invariant_rs`` depend on it (a block is zero on the other
        sensor).
    inv_depth_step : float, optional
        The pipeline sensor's inverse-depth resolution (1/m), needed by ``upward_knee_qs`` on
        ``sensor="pipeline"`` (:func:`upward_knee_qs_features`).

    Returns
    -------
    ndarray (F,) float64.
    """
    if kind == "raw":
        return raw_features(profile_m, max_m=max_m)
    if kind == "shape":
        return shape_features(profile_m, max_m=max_m)
    if kind == "steps":
        return steps_features(profile_m, max_m=max_m)
    if kind == "structure":
        return structure_features(profile_m, max_m=max_m)
    if kind == "upward":
        return upward_features(profile_m, max_m=max_m)
    if kind in ("upward_knee", "upward_knee_dk", "upward_knee_qs", "invariant_rs") \
            and sensor not in ("pipeline", "real"):
        raise ValueError(f"unknown sensor {sensor!r}; use 'pipeline' or 'real'")
    if kind == "upward_knee":
        return upward_knee_features(profile_m, max_m=max_m, sensor=sensor)
    if kind == "upward_knee_dk":
        return upward_knee_dk_features(profile_m, max_m=max_m, sensor=sensor)
    if kind == "upward_knee_qs":
        return upward_knee_qs_features(profile_m, sensor=sensor, inv_depth_step=inv_depth_step,
                                       max_m=max_m)
    if kind == "invariant":
        return invariant_features(profile_m, max_m=max_m)
    if kind == "invariant_rs":
        return invariant_rs_features(profile_m, sensor=sensor, max_m=max_m)
    if kind == "geometry":
        d, h = geometry_curves(profile_m, rows_px=rows_px, cols_px=cols_px, fx=fx, fy=fy, cx=cx,
                               cy=cy, gravity_cam=gravity_cam, prior_pitch_rad=prior_pitch_rad,
                               max_m=max_m)
        return geometry_features(d, h)
    raise ValueError(f"unknown feature kind {kind!r}; use 'raw', 'shape', 'steps', "
                     "'structure', 'upward', 'upward_knee', 'upward_knee_dk', 'upward_knee_qs', "
                     "'invariant', "
                     "'invariant_rs' or 'geometry'")
