"""Escalator motion test on a staircase candidate (Munoz et al. 2016, Sec. 3.2): pure functions.

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016, Sec. 3.2: Shi-Tomasi corners are detected in a region around the
staircase candidate (150x50 pixels at 640x480), tracked from frame to frame with the pyramidal
Lucas-Kanade (KLT) tracker, and the mean vertical displacement of the tracked features (eq. 4),

    d_t = (1 / N) * sum_i (v_i(t) - v_i(t-1)),

is compared with a threshold: a moving escalator's steps drift consistently up or down the image,
fixed steps do not. The paper adds dense optical flow along the midpoint line as a second
opinion. The paper's camera is static; a wearer's is not, so here the walker's own motion is
removed first, point by point with depth ("depth-aware"):

1. Static corners over the whole frame, outside the columns of the flights being tested
   (:func:`static_corners`, :func:`flight_corridor`), are tracked with KLT (started where the
   gyro rotation puts them) and the walker's rigid motion is fitted to them with their depth
   (:func:`walker_motion`): RANSAC PnP (:func:`ego_pnp`), or, with too few inliers (at the foot
   of an escalator the steps fill the view), the gyro rotation with only the translation fitted
   around a prior (:func:`ego_gyro_translation`). Without depth: a RANSAC affine image motion or
   the gyro rotation homography ``K R^T K^-1``.
2. Each step corner of the region is predicted where a *static* point at its own depth would
   go, tracked from there (:func:`step_motion`), and eq. 4 is the mean gravity-vertical residual
   (tracked - predicted; rotated by the camera roll): zero for fixed steps whatever the walker
   does, the steps' own image motion on a running escalator. The Farnebäck second opinion
   (:func:`midline_flow_residual`) removes the same predicted motion pixel by pixel.
3. Over frames, :func:`motion_test` is a sequential test of the rates (mean after a 3-MAD
   cut, t statistic, sign agreement); :func:`sprt_test` (ours, session 9) is Wald's sequential
   probability ratio test of the same rates against the eq. 4 noise measured on the static
   corners of the same frame pairs (:func:`static_sigma_px`), which decides in a few pairs when
   the evidence is strong.
4. Ours, not the paper's: with the depth of both frames, the step features' own 3D motion
   (:func:`step_displacement`: each feature's previous 3D point moved by the walker's rigid
   motion, against its 3D point where it was tracked; the tracker subtracts the static
   corners' same displacement, which is the walker's translation error). Its rise in the
   gravity frame (:func:`step_rise`) says the travel direction without the flight's class:
   steps on the incline of an up escalator rise, on a down one they sink; the tracker
   withdraws a verdict whose flight class contradicts a significant rise (:func:`rise_test`).
   Its velocity along the flight's incline (:func:`incline_velocity`) is positive evidence
   beside eq. 4: eq. 4 is the image-vertical rate, which vanishes when the steps move along
   the line of sight (a down escalator seen from its top), the 3D velocity does not.
5. Ours: regions can also be proposed by their motion instead of by image lines
   (:func:`moving_regions`): the static corners tracked for the walker's motion that do not
   follow it (residual from :func:`static_prediction`, off depth edges, :func:`depth_smooth`)
   and cluster. Dense corners (:func:`probe_points`, :func:`probe_corners`) are tested too
   (session 8): the static corners are sparse, and an escalator's steps seen from a few metres
   carry only a few corners on their tread lines. What lies beyond such a level region
   (:func:`beyond_heights`) tells the top of a down escalator (points lower than the steps,
   nothing higher than its handrails) from the level entry of an up one (its incline and
   balustrades rise beyond).
6. Ours (session 9): the flight class of any level region from the structure beside and beyond
   it (:func:`rail_class` on a per-frame :func:`height_grid`): balustrades beside it up to a
   handrail's height, its level (that of the walker's floor) ending within an escalator's flat
   entry, and beyond it points falling below a drop with nothing above a handrail (the top of a
   down escalator) or rising above a handrail with nothing below a drop (the foot of an up
   one). With the flight's class, eq. 4's sign gives the direction (the level steps move away
   from a walker at either entry).

Which regions are flights, and their class, comes from the incline of the region's surface in
the gravity frame (:func:`flight_slope`: height over horizontal distance from the depth map,
as in the paper's depth profile, Sec. 3.3; fitted by :func:`incline_fit`, which stereo noise
along the viewing ray does not flatten), so an escalator the SVM does not recognise is still
tested. The level steps at the top of a down escalator are not inclined; a level region whose
surface ends in a drop just beyond it (:func:`drop_beyond`) is the top of a down flight.
Between candidates, a tested region follows the walker's motion (:func:`propagate_region`).
Direction: steps moving away from the walker rise in the image whether the
flight is seen from its foot or its top (further points along the flight project higher).
With the flight's class that gives the travel direction: an up flight moving away is an up
escalator, a down flight moving away is a down escalator, and the reverse.

:func:`region_motion` is the single-call variant with the background taken beside and below
the region only (the session-1 method, kept for callers without state).

The stateful part (keeping corners and results across frames) is
``assistant/track/escalator_tracker.py``; everything here is a function of its arguments.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.detect.hough import pixel_scale
from assistant.settings import EscalatorThresholds
from assistant.types import StairCandidate

Box = tuple[int, int, int, int]  # u0, v0, u1, v1 (inclusive-exclusive)


def steps_region(candidate: StairCandidate, th: EscalatorThresholds, width: int,
                 height: int) -> Box:
    """The paper's region around a candidate: ``region_w_px`` x ``region_h_px`` (640x480 pixels,
    scaled with the image) centred on the candidate's lines, clipped horizontally to the span of
    its step lines (the escalator may be narrower than the region) and to the image."""
    return lines_region(candidate.lines_px, th, width, height)


def lines_region(lines_px: np.ndarray, th: EscalatorThresholds, width: int, height: int) -> Box:
    """:func:`steps_region` of a candidate whose lines are ``lines_px`` ((k, 4) image
    segments, k >= 1)."""
    s = pixel_scale(width, height)
    lines = np.asarray(lines_px, dtype=np.float64).reshape(-1, 4)
    uc = float(np.add.reduce(lines[:, [0, 2]], axis=None)) / (2 * len(lines))  # = np.mean
    vc = float(np.add.reduce(lines[:, [1, 3]], axis=None)) / (2 * len(lines))
    hw, hh = th.region_w_px * s / 2.0, th.region_h_px * s / 2.0
    span_lo = median1d(np.minimum(lines[:, 0], lines[:, 2]))
    span_hi = median1d(np.maximum(lines[:, 0], lines[:, 2]))
    u0, u1 = max(uc - hw, span_lo), min(uc + hw, span_hi)
    if u1 - u0 < 8:
        u0, u1 = uc - hw, uc + hw
    return (int(max(0, math.floor(u0))), int(max(0, math.floor(vc - hh))),
            int(min(width, math.ceil(u1))), int(min(height, math.ceil(vc + hh))))


def background_boxes(region: Box, width: int, height: int) -> list[Box]:
    """Static surroundings of a steps region: strips left and right of it (same rows, as wide as
    the region, extended one region height up and down) and one strip below it."""
    u0, v0, u1, v1 = region
    w, h = u1 - u0, v1 - v0
    boxes = [(u0 - w, v0 - h, u0 - max(2, w // 10), v1 + h),
             (u1 + max(2, w // 10), v0 - h, u1 + w, v1 + h),
             (u0, v1 + max(2, h // 5), u1, v1 + 2 * h)]
    out = []
    for a, b, c, d in boxes:
        a, b, c, d = max(0, a), max(0, b), min(width, c), min(height, d)
        if c - a >= 8 and d - b >= 8:
            out.append((a, b, c, d))
    return out


def shi_tomasi(gray: np.ndarray, box: Box, max_corners: int, quality: float,
               min_distance_px: float) -> np.ndarray:
    """Shi-Tomasi corners (cv2.goodFeaturesToTrack) inside ``box``: (N, 2) float32 (u, v)."""
    u0, v0, u1, v1 = box
    if u1 - u0 < 3 or v1 - v0 < 3 or max_corners <= 0:
        return np.zeros((0, 2), np.float32)
    roi = gray[v0:v1, u0:u1]
    pts = cv2.goodFeaturesToTrack(roi, maxCorners=int(max_corners), qualityLevel=quality,
                                  minDistance=max(1.0, min_distance_px), blockSize=5)
    if pts is None:
        return np.zeros((0, 2), np.float32)
    return (pts.reshape(-1, 2) + np.array([u0, v0], np.float32)).astype(np.float32)


def klt(prev: np.ndarray, cur: np.ndarray, pts: np.ndarray, th: EscalatorThresholds,
        guess: np.ndarray | None = None, levels: int | None = None, roi: Box | None = None,
        fb: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade from ``prev`` to ``cur`` with a forward-backward check.

    ``guess`` (N, 2) are predicted positions in ``cur`` (e.g. from the walker's motion): with it,
    the search starts there, which keeps the tracker from slipping by one step period on the
    repetitive texture of a flight. ``levels`` overrides ``th.klt_levels``; ``roi`` restricts
    the tracking to a crop of both images (points must stay well inside it). ``fb=False`` skips
    the backward pass (half the cost; for points a RANSAC fit screens anyway).

    Returns the tracked points (N, 2) and a boolean mask of good tracks (N,).
    """
    if len(pts) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    if roi is not None:
        # Track inside a crop: the pyramid is built for the crop only (much cheaper than the
        # whole frame); points are shifted in and out.
        u0, v0, u1, v1 = roi
        off = np.array([u0, v0], np.float32)
        p1, ok = klt(prev[v0:v1, u0:u1], cur[v0:v1, u0:u1], pts - off, th,
                     None if guess is None else guess - off, levels, fb=fb)
        return p1 + off, ok
    p0 = pts.reshape(-1, 1, 2).astype(np.float32)
    win = (int(th.klt_window_px), int(th.klt_window_px))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    lv = int(th.klt_levels if levels is None else levels)
    if guess is not None:
        g = guess.reshape(-1, 1, 2).astype(np.float32)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, g.copy(), winSize=win, maxLevel=lv,
                                             criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    else:
        p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=win, maxLevel=lv,
                                             criteria=crit)
    h, w = cur.shape[:2]
    q = p1.reshape(-1, 2)
    inside = (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    if not fb:
        return q, (st.ravel() == 1) & inside
    p0r, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, p0.copy(), winSize=win, maxLevel=lv,
                                           criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    err = np.linalg.norm((p0r - p0).reshape(-1, 2), axis=1)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (err < th.fb_max_px) & inside
    return q, ok


def ego_affine(p_prev: np.ndarray, p_cur: np.ndarray, reproj_px: float, min_points: int
               ) -> np.ndarray | None:
    """RANSAC affine motion (2x3) of static background points, or None with too few inliers."""
    if len(p_prev) < min_points:
        return None
    a, inl = cv2.estimateAffine2D(p_prev.reshape(-1, 1, 2), p_cur.reshape(-1, 1, 2),
                                  method=cv2.RANSAC, ransacReprojThreshold=reproj_px,
                                  maxIters=200, confidence=0.99)
    if a is None or inl is None or int(inl.sum()) < min_points:
        return None
    return a


def backproject(pts: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame 3D points (N, 3) of image points from a depth map (nearest pixel; NaN rows
    where depth is invalid)."""
    h, w = depth_m.shape
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    z = depth_m[v, u].astype(np.float64)
    z[~np.isfinite(z) | (z <= 0)] = np.nan
    x = (pts[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (pts[:, 1] - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def ego_pnp(bg_prev: np.ndarray, bg_cur: np.ndarray, depth_prev: np.ndarray, K: np.ndarray,
            reproj_px: float, min_points: int, X_prev: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The walker's rigid motion between frames from static background corners with depth:
    RANSAC PnP of their 3D points (previous frame) against their tracked positions. Unlike an
    image-plane model it also explains the parallax of walking forward. Returns (rvec, tvec,
    number of inliers) mapping previous-camera points into the current camera, or None.
    ``X_prev`` (N, 3), when given, is ``backproject(bg_prev, depth_prev, K)`` already made."""
    X = backproject(bg_prev, depth_prev, K) if X_prev is None else X_prev
    ok = np.isfinite(X).all(axis=1)
    if ok.sum() < max(min_points, 6):
        return None
    found, rvec, tvec, inl = cv2.solvePnPRansac(
        X[ok].astype(np.float64), bg_cur[ok].astype(np.float64), K, None,
        reprojectionError=reproj_px, iterationsCount=30, confidence=0.99,
        flags=cv2.SOLVEPNP_EPNP)
    if not found or inl is None or len(inl) < min_points:
        return None
    return rvec, tvec, len(inl)


def ego_gyro_translation(bg_prev: np.ndarray, bg_cur: np.ndarray, depth_prev: np.ndarray,
                         K: np.ndarray, gyro_radps: np.ndarray, dt_s: float, reproj_px: float,
                         t_prior: np.ndarray | None = None, sigma_t_m: float = 0.02,
                         min_points: int = 6, iterations: int = 40, seed: int = 0,
                         X_prev: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray, int]:
    """The walker's rigid motion with the rotation from the gyro and only the translation
    fitted to static corners with depth (3 unknowns, linear): works with far fewer static
    points than a full PnP, e.g. at the foot of an escalator where the steps fill the view.

    A static point X (previous camera) is seen at ``X' = R^T X + t`` with ``R = exp([w dt]x)``;
    with the tracked normalised position (x, y) of X', ``t_x - x t_z = x (R^T X)_z - (R^T X)_x``
    and the same for y. RANSAC over pairs of points (``iterations``, inliers within
    ``reproj_px``; the prior is one more hypothesis), then the MAP translation on the inliers
    with the Gaussian prior ``t ~ N(t_prior, sigma_t_m^2)`` (``t_prior`` = the previous frame's
    translation, zero by default: a walker's velocity changes little between frames, and with
    few static points the prior keeps a handful of badly placed ones from inventing motion).

    Returns (rvec, tvec, number of inliers) like :func:`ego_pnp`; with fewer than
    ``min_points`` inliers the translation is the prior (a few points at depth edges or on
    moving steps would otherwise invent a motion). ``X_prev`` as in :func:`ego_pnp`.
    """
    rvec = np.asarray(gyro_radps, dtype=np.float64).reshape(3) * float(dt_s)
    R, _ = cv2.Rodrigues(rvec)
    Rt = R.T
    rv, _ = cv2.Rodrigues(Rt)
    t0 = np.zeros(3) if t_prior is None else np.asarray(t_prior, dtype=np.float64).reshape(3)
    X = backproject(bg_prev, depth_prev, K) if X_prev is None else X_prev
    ok = np.isfinite(X).all(axis=1)
    if ok.sum() < max(2, min_points):
        return rv.reshape(3, 1), t0.reshape(3, 1), 0
    Y = X[ok] @ Rt.T  # R^T X for every point
    q = bg_cur[ok].astype(np.float64)
    xn = (q[:, 0] - K[0, 2]) / K[0, 0]
    yn = (q[:, 1] - K[1, 2]) / K[1, 1]
    A, b, best, best_n = _translation_ransac(Y, xn, yn, K, reproj_px, t0, iterations,
                                             np.random.default_rng(seed))
    if best_n < min_points:
        return rv.reshape(3, 1), t0.reshape(3, 1), best_n
    rows = np.repeat(np.flatnonzero(best) * 2, 2) + np.tile([0, 1], best_n)
    # MAP: pixel noise reproj_px / 2 on the normalised equations, prior sigma_t_m on t
    w_data = (K[0, 0] / (0.5 * reproj_px)) ** 2
    w_prior = 1.0 / sigma_t_m ** 2
    Ai, bi = A[rows], b[rows]
    t = np.linalg.solve(w_data * Ai.T @ Ai + w_prior * np.eye(3), w_data * Ai.T @ bi + w_prior * t0)
    return rv.reshape(3, 1), t.reshape(3, 1), int((_translation_residual_px(Y, xn, yn, K, t)
                                                   < reproj_px).sum())


def _translation_residual_px(Y: np.ndarray, xn: np.ndarray, yn: np.ndarray, K: np.ndarray,
                             t: np.ndarray) -> np.ndarray:
    """Pixel distance (N,) between the tracked normalised positions (``xn``, ``yn``) and the
    projections of the rotated static points ``Y`` (N, 3) moved by ``t`` (3,); NaN behind the
    camera."""
    Z = Y + t
    z = np.where(Z[:, 2] > 1e-6, Z[:, 2], np.nan)
    du = K[0, 0] * (Z[:, 0] / z - xn)
    dv = K[1, 1] * (Z[:, 1] / z - yn)
    return np.hypot(du, dv)


def _translation_equations(Y: np.ndarray, xn: np.ndarray, yn: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """The equations linear in the walker's translation t of rotated static points ``Y`` (N, 3)
    seen at normalised (``xn``, ``yn``): ``t_x - x t_z = x Y_z - Y_x`` and the same for y, as
    ``A`` (2N, 3) and ``b`` (2N,) (rows 2i, 2i + 1 for point i)."""
    n = len(Y)
    A = np.zeros((2 * n, 3))
    A[0::2, 0] = 1.0
    A[0::2, 2] = -xn
    A[1::2, 1] = 1.0
    A[1::2, 2] = -yn
    b = np.empty(2 * n)
    b[0::2] = xn * Y[:, 2] - Y[:, 0]
    b[1::2] = yn * Y[:, 2] - Y[:, 1]
    return A, b


def _translation_ransac(Y: np.ndarray, xn: np.ndarray, yn: np.ndarray, K: np.ndarray,
                        reproj_px: float, t0: np.ndarray, iterations: int,
                        rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """RANSAC of the walker's translation with the rotation known (:func:`ego_gyro_translation`):
    ``Y`` (N, 3) the static points rotated into the current camera's orientation, (``xn``,
    ``yn``) their tracked normalised positions. Each point gives two equations linear in t,
    ``t_x - x t_z = x Y_z - Y_x`` and the same for y (the stacked ``A`` (2N, 3), ``b`` (2N,));
    a pair of points fixes t. ``t0`` is one more hypothesis; ``iterations`` random pairs are
    solved at once (batched normal equations). Returns (A, b, the best hypothesis's inlier mask
    (N,) within ``reproj_px``, its inlier count)."""
    n = len(Y)
    A, b = _translation_equations(Y, xn, yn)
    best = _translation_residual_px(Y, xn, yn, K, t0) < reproj_px
    best_n = int(best.sum())
    # all RANSAC hypotheses at once: the 4x3 system of each pair of points, solved by its
    # normal equations (batched)
    first = rng.integers(0, n, iterations)
    ij = np.stack([first, (first + 1 + rng.integers(0, n - 1, iterations)) % n], axis=1)
    rows = np.stack([2 * ij[:, 0], 2 * ij[:, 0] + 1, 2 * ij[:, 1], 2 * ij[:, 1] + 1], axis=1)
    As, bs = A[rows], b[rows]  # (iterations, 4, 3), (iterations, 4)
    AtA = np.einsum("kij,kil->kjl", As, As) + 1e-9 * np.eye(3)
    Atb = np.einsum("kij,ki->kj", As, bs)
    good = np.abs(np.linalg.det(AtA)) > 1e-12
    if good.any():
        ts = np.linalg.solve(AtA[good], Atb[good][..., None])[..., 0]  # (m, 3)
        Z = Y[None, :, :] + ts[:, None, :]
        z = np.where(Z[..., 2] > 1e-6, Z[..., 2], np.nan)
        res = np.hypot(K[0, 0] * (Z[..., 0] / z - xn), K[1, 1] * (Z[..., 1] / z - yn))
        counts = (res < reproj_px).sum(axis=1)
        k = int(np.argmax(counts))
        if int(counts[k]) > best_n:
            best_n, best = int(counts[k]), res[k] < reproj_px
    return A, b, best, best_n


def reprojection_gauss_newton(X: np.ndarray, xn: np.ndarray, yn: np.ndarray, K: np.ndarray,
                              R: np.ndarray, t: np.ndarray, iterations: int
                              ) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the pixel reprojection error of a rigid motion (Hartley & Zisserman,
    Multiple View Geometry, 2nd ed. 2003, App. A6.1, eq. A6.4 ``(J^T J) delta = -J^T e``):
    static points ``X`` (N, 3, previous camera) seen at normalised positions (``xn``, ``yn``)
    (N,) in the current camera, the motion ``X' = R X + t`` started at ``R`` (3, 3), ``t`` (3,).
    The update is 6-dimensional, a rotation ``exp([d_w]x)`` applied on the left and a
    translation ``d_t``: with ``Y = R X`` and ``P = Y + t``, ``dP/d_w = -[Y]x``, ``dP/d_t = I``,
    and the pixel error ``(f_x (P_x/P_z - xn), f_y (P_y/P_z - yn))``. Returns (R, t) after
    ``iterations`` steps. Started near the solution (the gyro's rotation, a translation from
    :func:`_translation_ransac` or the previous frame's), one or two steps converge."""
    fx, fy = float(K[0, 0]), float(K[1, 1])
    n = len(X)
    J = np.empty((2 * n, 6))
    e = np.empty(2 * n)
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64).reshape(3)
    for _ in range(iterations):
        Y = X @ R.T
        P = Y + t
        iz = 1.0 / P[:, 2]
        u, v = P[:, 0] * iz, P[:, 1] * iz
        fiz, giz = fx * iz, fy * iz
        Ju, Jv = J[:n], J[n:]
        Ju[:, 0] = -fiz * u * Y[:, 1]
        Ju[:, 1] = fiz * (Y[:, 2] + u * Y[:, 0])
        Ju[:, 2] = -fiz * Y[:, 1]
        Ju[:, 3] = fiz
        Ju[:, 4] = 0.0
        Ju[:, 5] = -fiz * u
        Jv[:, 0] = -giz * (Y[:, 2] + v * Y[:, 1])
        Jv[:, 1] = giz * v * Y[:, 0]
        Jv[:, 2] = giz * Y[:, 0]
        Jv[:, 3] = 0.0
        Jv[:, 4] = giz
        Jv[:, 5] = -giz * v
        e[:n] = fx * (u - xn)
        e[n:] = fy * (v - yn)
        d = np.linalg.solve(J.T @ J + 1e-12 * np.eye(6), -(J.T @ e))
        dR, _ = cv2.Rodrigues(d[:3].reshape(3, 1))
        R = dR @ R
        t = t + d[3:]
    return R, t


def ego_gyro_guided(bg_prev: np.ndarray, bg_cur: np.ndarray, depth_prev: np.ndarray,
                    K: np.ndarray, gyro_radps: np.ndarray, dt_s: float, reproj_px: float,
                    min_points: int, t_guess: np.ndarray | None = None,
                    t_prior: np.ndarray | None = None, hypothesis_mult: float = 2.0,
                    iterations: int = 40, seed: int = 0, X_prev: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The walker's full rigid motion (6 DoF, like :func:`ego_pnp`) from static corners with
    depth, guided by the gyro instead of found by RANSAC PnP (ours; the IMU rotation as the
    hypothesis of the visual fit as in Kneip, Chli, Siegwart, "Robust real-time visual odometry
    with a single camera and an IMU", BMVC 2011, Sec. 3).

    1. Hypothesis: the gyro's rotation ``R^T``, ``R = exp([w dt]x)`` (camera frame), with
       ``t_guess`` (the previous frame's translation: a walker's velocity changes little in a
       frame) when at least half of the points (and ``min_points``) project within
       ``hypothesis_mult * reproj_px`` of where they were tracked; else the translation by
       RANSAC over pairs of points with the rotation fixed (:func:`_translation_ransac`, ``t_prior``
       one more hypothesis), inliers within the same distance.
    2. One Gauss-Newton step of all six parameters on those inliers
       (:func:`reprojection_gauss_newton`: the gyro's rotation error is fitted, not assumed
       zero), the inliers re-selected within ``reproj_px``, one more step on them.

    On the simulated windows of fresh2 (the tracker's 1249 frame pairs with all escalator
    switches on, against the true relative pose; ``benchmarks/bench_ego_fit.py``,
    ``benchmarks/results/escalator_s11_ego_fit.json``): rotation error 0.035 deg median, 0.57
    at most (RANSAC EPnP, :func:`ego_pnp`: 0.052, 1.42), translation error 2.1 mm median, 27
    at most (EPnP 3.9, 80), 1204 pairs fitted (EPnP 1132, each of them fitted here too), 0.26
    ms median CPU (EPnP 0.80).

    Returns (rvec, tvec, number of inliers within ``reproj_px``) mapping previous-camera points
    into the current camera, or None with fewer than ``min_points`` inliers (the caller falls
    back to :func:`ego_pnp` / :func:`ego_gyro_translation`). ``X_prev`` as in :func:`ego_pnp`.
    """
    X = backproject(bg_prev, depth_prev, K) if X_prev is None else X_prev
    ok = np.isfinite(X).all(axis=1)
    need = max(min_points, 6)
    if ok.sum() < need:
        return None
    X = X[ok]
    q = bg_cur[ok].astype(np.float64)
    n = len(X)
    xn = (q[:, 0] - K[0, 2]) / K[0, 0]
    yn = (q[:, 1] - K[1, 2]) / K[1, 1]
    Rg, _ = cv2.Rodrigues(np.asarray(gyro_radps, dtype=np.float64).reshape(3, 1) * float(dt_s))
    Rg = Rg.T
    thr = hypothesis_mult * reproj_px

    def residual(R: np.ndarray, t: np.ndarray) -> np.ndarray:
        return _translation_residual_px(X @ R.T, xn, yn, K, t)

    inl = None
    if t_guess is not None:
        t = np.asarray(t_guess, dtype=np.float64).reshape(3)
        inl = residual(Rg, t) < thr
        if int(inl.sum()) < max(need, n // 2):
            inl = None
    if inl is None:
        t0 = np.zeros(3) if t_prior is None else np.asarray(t_prior, dtype=np.float64).reshape(3)
        _, _, inl, _ = _translation_ransac(X @ Rg.T, xn, yn, K, thr, t0, iterations,
                                           np.random.default_rng(seed))
        # the best hypothesis' translation is not returned: refit it with the rotation
        t = t0 if int(inl.sum()) < need else _ls_translation(X[inl] @ Rg.T, xn[inl], yn[inl])
    if int(inl.sum()) < need:
        return None
    R, t = reprojection_gauss_newton(X[inl], xn[inl], yn[inl], K, Rg, t, 1)
    inl = residual(R, t) < reproj_px
    if int(inl.sum()) < need:
        return None
    R, t = reprojection_gauss_newton(X[inl], xn[inl], yn[inl], K, R, t, 1)
    n_in = int((residual(R, t) < reproj_px).sum())
    if n_in < min_points:
        return None
    rv, _ = cv2.Rodrigues(R)
    return rv.reshape(3, 1), t.reshape(3, 1), n_in


def _ls_translation(Y: np.ndarray, xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
    """Least-squares translation (3,) of rotated static points ``Y`` (N, 3) seen at normalised
    (``xn``, ``yn``): :func:`_translation_equations` solved by least squares."""
    A, b = _translation_equations(Y, xn, yn)
    return np.linalg.lstsq(A, b, rcond=None)[0]


def gyro_homography(K: np.ndarray, gyro_radps: np.ndarray, dt_s: float) -> np.ndarray:
    """Image motion of static far points when the camera turns by ``gyro_radps * dt_s``.

    ``gyro_radps`` is the mean angular rate in the *camera* frame. A static direction d seen at
    t-1 is seen at t as R^T d with R = exp([w dt]x), so pixels map by H = K R^T K^-1.
    """
    rvec = np.asarray(gyro_radps, dtype=np.float64).reshape(3) * float(dt_s)
    R, _ = cv2.Rodrigues(rvec)
    return K @ R.T @ np.linalg.inv(K)


def apply_motion(pts: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine or 3x3 homography to (N, 2) points."""
    p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    if M.shape == (2, 3):
        return p @ M[:, :2].T + M[:, 2]
    q = np.hstack([p, np.ones((len(p), 1))]) @ M.T
    return q[:, :2] / q[:, 2:3]


def unit_gravity(gravity_cam: np.ndarray) -> np.ndarray | None:
    """``gravity_cam`` as a unit (3,) float64 vector in the camera frame; None when it is not
    finite or zero."""
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    ng = float(np.linalg.norm(g))
    if not math.isfinite(ng) or ng <= 0:
        return None
    return g / ng


def median1d(a: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array: the middle order statistic, or the two middle
    ones' mean (the same value, in the array's dtype), without ``np.median``'s per-call
    overhead (a few microseconds that dominate on the tracker's arrays of tens to hundreds of
    values). NaN when ``a`` holds a NaN, as ``np.median``."""
    if np.isnan(a).any():
        return float("nan")
    n = a.size
    k = n >> 1
    if n & 1:
        return float(np.partition(a, k)[k])
    p = np.partition(a, (k - 1, k))
    return float((p[k - 1] + p[k]) / 2)


def percentiles1d(a: np.ndarray, qs: tuple[float, ...]) -> tuple[float, ...]:
    """``np.percentile(a, qs)`` (its default "linear" method, Hyndman & Fan 1996 definition
    7) of a non-empty 1-D float64 array without NaN, as floats: the same values from one
    partition, without its per-call overhead."""
    n = a.size
    at = []
    for q in qs:
        vi = (n - 1) * (q / 100)
        i = math.floor(vi)
        at.append((vi, i, min(i + 1, n - 1)))
    p = np.partition(a, sorted({k for _, i, j in at for k in (i, j)}))
    out = []
    for vi, i, j in at:
        t = vi - i
        lo, hi = float(p[i]), float(p[j])
        diff = hi - lo
        # numpy's _lerp: from the nearer end
        out.append(hi - diff * (1 - t) if t >= 0.5 else lo + diff * t)
    return tuple(out)


@dataclass(frozen=True)
class FrameRays:
    """One frame's viewing rays in the gravity frame, shared by the surface measurements of
    all its regions (:func:`frame_rays`): ``g`` the unit gravity (3,), ``fh`` the unit
    horizontal viewing direction (3,) (:func:`horizontal_forward`; None when the camera looks
    straight down), ``xn`` (W,) and ``yn`` (H,) the normalised image coordinates
    ``(u - cx) / fx`` and ``(v - cy) / fy`` of every column and row."""

    g: np.ndarray
    fh: np.ndarray | None
    xn: np.ndarray
    yn: np.ndarray

    def along(self, a: np.ndarray, cols: slice, rows: slice) -> np.ndarray:
        """The ray of each pixel of the grid ``rows`` x ``cols`` dotted with ``a`` (3,): (R, C);
        times the depth it is the pixel's 3D point's coordinate along ``a``."""
        return (self.xn[cols] * a[0])[None, :] + (self.yn[rows] * a[1] + a[2])[:, None]


def frame_rays(K: np.ndarray, gravity_cam: np.ndarray, width: int, height: int
               ) -> FrameRays | None:
    """:class:`FrameRays` of a ``width`` x ``height`` image with camera matrix ``K``; None when
    the gravity is invalid."""
    g = unit_gravity(gravity_cam)
    if g is None:
        return None
    return FrameRays(g, horizontal_forward(g),
                     (np.arange(width) - K[0, 2]) / K[0, 0],
                     (np.arange(height) - K[1, 2]) / K[1, 1])


def _grid_heights(depth_m: np.ndarray, us: np.ndarray, vs: np.ndarray, K: np.ndarray,
                  g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heights along up (``-g``, unit gravity; metres from the camera centre) and depths (m)
    of the pixels of the grid ``us`` x ``vs`` with valid depth, each (N,)."""
    if len(vs) == 0 or len(us) == 0:
        return np.zeros(0), np.zeros(0)
    uu, vv = np.meshgrid(us, vs)
    z = depth_m[vv, uu].astype(np.float64).ravel()
    ok = np.isfinite(z) & (z > 0)
    ray_h = -(((uu.ravel() - K[0, 2]) / K[0, 0]) * g[0]
              + ((vv.ravel() - K[1, 2]) / K[1, 1]) * g[1] + g[2])
    return (ray_h * z)[ok], z[ok]


def flight_slope(depth_m: np.ndarray, region: Box, K: np.ndarray, gravity_cam: np.ndarray,
                 stride_px: int = 4, *, rays: FrameRays | None = None,
                 min_valid: float = 0.0) -> tuple[float, int]:
    """Incline of the surface seen in ``region``: slope of height over horizontal distance in the
    gravity frame (depth-aware, in the spirit of Munoz et al.'s depth profile, Sec. 3.3).

    The valid depth pixels of the central half of the region (every ``stride_px``-th row and
    column) are back-projected; their height ``h = -X . g`` and horizontal distance along the
    viewing direction ``d = X . f_h`` (``f_h`` = optical axis with its gravity part removed) are
    fitted by a line ``h = a + b d`` (:func:`incline_fit`: free of the attenuation by depth
    noise), refitted once without the points beyond 2.5 RMS of the line. A flight going up
    away from the walker has b > 0 (about tan 25-40 deg for stairs and escalators), a flight
    going down b < 0, a floor b ~ 0 and a wall |b| -> infinity.

    Parameters
    ----------
    depth_m : (H, W) float depth, metres, NaN / <= 0 invalid
    region : (u0, v0, u1, v1) pixels
    K : (3, 3) camera matrix
    gravity_cam : (3,) gravity (down) in the camera frame, any length > 0
    rays : FrameRays, optional
        :func:`frame_rays` of this frame (``K`` and ``gravity_cam``), made once per frame by a
        caller measuring several regions; made here when not given.
    min_valid : float
        Share of the sampled pixels that must have valid depth (0 to 1). A box that has slid
        onto a textureless balustrade keeps a few valid points on its edges, and their line is
        not the surface's incline (session 13: a box on an up escalator's balustrade measured
        -0.5 from 20-32 of ~100 points and turned the flight "down").

    Returns
    -------
    (slope b (dimensionless, NaN when undetermined), number of pixels used)
    """
    h_img, w_img = depth_m.shape[:2]
    if rays is None:
        rays = frame_rays(K, gravity_cam, w_img, h_img)
    if rays is None or rays.fh is None:  # or looking straight down: no horizontal direction
        return float("nan"), 0
    u0, v0, u1, v1 = region
    q = (u1 - u0) // 4
    cs, rs = slice(u0 + q, max(u0 + q + 1, u1 - q), stride_px), slice(v0, v1, stride_px)
    zz = depth_m[rs, cs].astype(np.float64)
    if zz.size == 0:
        return float("nan"), 0
    ok = np.isfinite(zz)
    ok &= zz > 0
    n_ok = int(np.count_nonzero(ok))
    if n_ok < 8 or n_ok < min_valid * zz.size:
        return float("nan"), n_ok
    z = zz[ok]
    # h = -X . g and d = X . f_h with X = ray * z
    h = -rays.along(rays.g, cs, rs)[ok] * z
    d = rays.along(rays.fh, cs, rs)[ok] * z

    def fit(dd: np.ndarray, hh: np.ndarray) -> float:
        dc, hc = dd - dd.mean(), hh - hh.mean()
        return incline_fit(float(dc @ dc), float(dc @ hc), float(hc @ hc))

    if float(d.max() - d.min()) < 0.05:
        return float("nan"), n_ok
    b = fit(d, h)
    if not math.isfinite(b):
        return float("nan"), n_ok
    # one trimming pass: points off the line by more than 2.5 RMS (depth edges, a wall or the
    # floor at the region's border) are dropped and the line refitted
    r = h - h.mean() - b * (d - d.mean())
    keep = np.abs(r) <= 2.5 * math.sqrt(float(r @ r) / len(r)) + 1e-3
    n_keep = int(np.count_nonzero(keep))
    if n_keep >= 8:
        dk = d[keep]
        if float(dk.max() - dk.min()) >= 0.05:
            b = fit(dk, h[keep])
    return b, n_keep


def incline_fit(var_d: float, cov_dh: float, var_h: float, min_rho: float = 0.5) -> float:
    """Slope (height over horizontal distance) of a surface from the (co)variances of the
    horizontal distance ``d`` and the height ``h`` of its points (any common scale).

    Stereo depth noise lies along the viewing ray, which is close to horizontal: it is noise in
    ``d``, and the least-squares slope of h on d is attenuated by it (regression dilution: at
    5-7 m a 30 deg escalator measured 17-25 deg). Where the points are well correlated
    (|rho| >= ``min_rho``) the slope is therefore taken from the regression of d on h,
    ``var_h / cov_dh``, which that noise does not bias; otherwise (a floor: h is noise only)
    the least-squares ``cov_dh / var_d``. NaN when undetermined.
    """
    if not var_d > 1e-9:
        return float("nan")
    ols = cov_dh / var_d
    if var_h > 1e-12 and abs(cov_dh) >= min_rho * math.sqrt(var_d * var_h):
        return var_h / cov_dh
    return ols


def drop_beyond(depth_m: np.ndarray, region: Box, K: np.ndarray, gravity_cam: np.ndarray,
                band_px: int, drop_m: float, stride_px: int = 4, reach: float = 1.3, *,
                rays: FrameRays | None = None, gray: np.ndarray | None = None,
                texture_std: float = 0.0, rise_veto_m: float = 0.0
                ) -> tuple[bool | None, float]:
    """Does a level surface end in a drop just beyond ``region``? (The top of a down flight or
    of a down escalator, whose level steps are seen before the incline, which falls away out
    of view.)

    The ``band_px`` rows above the region (further along a level surface), over the central half
    of its columns, are compared with the region's own valid depth points. Only the band's
    pixels where the region's level surface, continued, would be seen within ``reach`` times
    the region's furthest depth count (nearer the horizon a floor that goes on may simply be
    out of the depth range). The surface drops when most of those pixels have no valid depth
    (the view falls to a landing out of range) or when their median height (gravity frame) is
    more than ``drop_m`` below the region's. A floor that goes on, a wall or a rising flight
    beyond are not drops.

    Returns
    -------
    (True / False, or None when undetermined: fewer than 8 valid points in the region or 8
    counted pixels in the band; the band's height minus the region's, metres, NaN when the band
    has too few valid points)

    ``rays`` (:func:`frame_rays` of this frame) may be given by a caller measuring several
    regions of one frame.

    With ``gray`` (the (H, W) uint8 image of ``depth_m``) and ``texture_std`` > 0, band pixels
    without valid depth whose image is textureless (local standard deviation over 7 x 7 pixels
    under ``texture_std`` gray levels) are not counted: stereo matching has nothing to match
    there at any distance (a balustrade panel, a plain wall), so their missing depth says
    nothing about a view falling out of range. A lower floor out of range still shows its
    texture. (Ours, session 13: an up escalator's level entry seen past its left balustrade
    panel, whose textureless inner face filled the band, was classed "down".)

    With ``rise_veto_m`` > 0, a band with too little valid depth whose valid points (at least 8)
    lie at a median height more than ``rise_veto_m`` above the region is undetermined instead
    of a drop: what is seen beyond rises (the edge of a balustrade panel, a wall), so the
    missing depth is not a view falling away (ours, session 13; the same up escalator entry: its
    band's few valid points were 0.1-0.3 m higher than the entry).
    """
    h_img, w_img = depth_m.shape[:2]
    if rays is None:
        rays = frame_rays(K, gravity_cam, w_img, h_img)
    if rays is None:
        return None, float("nan")
    g = rays.g
    u0, v0, u1, v1 = region
    q = (u1 - u0) // 4
    cs = slice(u0 + q, max(u0 + q + 1, u1 - q), stride_px)

    def sample(va: int, vb: int) -> tuple[np.ndarray, np.ndarray, slice]:
        """Depths (R, C; NaN invalid) of the sampled pixels of rows [va, vb), which ok, and
        the rows' slice."""
        rs = slice(max(0, va), max(0, vb), stride_px)
        z = depth_m[rs, cs].astype(np.float64)
        ok = np.isfinite(z)
        ok &= z > 0
        return z, ok, rs

    z_own, ok, rs_own = sample(v0, v1)
    if np.count_nonzero(ok) < 8:
        return None, float("nan")
    zo = z_own[ok]
    h_own = -rays.along(g, cs, rs_own)[ok] * zo
    h_ref = median1d(h_own)
    z_b, ok_b, rs_b = sample(v0 - band_px, v0)
    if z_b.size == 0 or h_ref >= 0:
        return None, float("nan")
    down = rays.along(g, cs, rs_b)  # > 0: the ray looks below the horizon
    # the depth at which the region's level surface, continued, would be seen along each ray
    z_exp = np.full(down.shape, np.inf)
    np.divide(-h_ref, down, out=z_exp, where=down > 1e-6)
    count = z_exp <= reach * float(zo.max())
    if gray is not None and texture_std > 0 and np.any(count & ~ok_b):
        count &= ok_b | _textured(gray, rs_b, cs, texture_std)
    n_count = int(np.count_nonzero(count))
    if n_count < 8:
        return None, float("nan")
    valid = count & ok_b
    n_valid = int(np.count_nonzero(valid))
    if n_valid < max(8, 0.4 * n_count):
        if rise_veto_m > 0 and n_valid >= 8 \
                and median1d(-down[valid] * z_b[valid]) - h_ref > rise_veto_m:
            return None, float("nan")
        return True, float("nan")
    dh = median1d(-down[valid] * z_b[valid]) - h_ref
    return dh < -drop_m, dh


def _textured(gray: np.ndarray, rs: slice, cs: slice, min_std: float, half: int = 3
              ) -> np.ndarray:
    """Whether the image has texture at the sampled pixels ``gray[rs, cs]``: the standard
    deviation of the (2 half + 1)^2 pixels around each is at least ``min_std`` gray levels.
    Only the rows and columns around the samples are filtered. Returns a bool array of the
    samples' shape."""
    h, w = gray.shape[:2]
    rows = np.arange(h)[rs]
    cols = np.arange(w)[cs]
    if rows.size == 0 or cols.size == 0:
        return np.zeros((rows.size, cols.size), bool)
    r0, r1 = max(0, int(rows[0]) - half), min(h, int(rows[-1]) + half + 1)
    c0, c1 = max(0, int(cols[0]) - half), min(w, int(cols[-1]) + half + 1)
    g = gray[r0:r1, c0:c1].astype(np.float32)
    k = (2 * half + 1, 2 * half + 1)
    m = cv2.blur(g, k, borderType=cv2.BORDER_REFLECT)
    m2 = cv2.blur(g * g, k, borderType=cv2.BORDER_REFLECT)
    var = np.maximum(m2 - m * m, 0.0)[np.ix_(rows - r0, cols - c0)]
    return var >= min_std * min_std


def beyond_heights(depth_m: np.ndarray, region: Box, K: np.ndarray, gravity_cam: np.ndarray,
                   drop_m: float, reach_m: float = 6.0, widen: float = 0.3, stride_px: int = 3
                   ) -> tuple[float, int]:
    """What lies beyond a level region, up the image (ours; for steps found by their motion).

    At the top of a down escalator the level steps end where the incline falls away: nothing
    beyond them rises higher than the balustrades' handrails beside them, and the far part of
    the incline, the descending handrails or the lower floor are seen lower than the steps. At
    the foot of an up escalator the level entry steps look the same, but beyond them the incline
    and its balustrades rise above the handrail height. The region's columns (widened by
    ``widen`` of its width on each side, to take the balustrades in) are sampled every
    ``stride_px`` from the image top down to the region's top row; only valid points no further
    than ``reach_m`` beyond the region's furthest depth count (the far walls and the ceiling of
    the hall do not).

    Returns
    -------
    (height of the highest such point above the region's median height, metres (gravity frame;
    NaN when undetermined), number of such points more than ``drop_m`` below the region)
    """
    g = unit_gravity(gravity_cam)
    if g is None:
        return float("nan"), 0
    h_img, w_img = depth_m.shape[:2]
    u0, v0, u1, v1 = region
    m = int(widen * (u1 - u0))
    us = np.arange(max(0, u0 - m), min(w_img, u1 + m), stride_px)
    q = (u1 - u0) // 4
    uc = np.arange(u0 + q, max(u0 + q + 1, u1 - q), stride_px)
    h_own, z_own = _grid_heights(depth_m, uc, np.arange(v0, v1, stride_px), K, g)
    if len(z_own) < 8:
        return float("nan"), 0
    h_ref = float(np.median(h_own))
    hb, zb = _grid_heights(depth_m, us, np.arange(0, max(0, v0), stride_px), K, g)
    near = zb <= float(np.max(z_own)) + reach_m
    if not near.any():
        return float("nan"), 0
    hb = hb[near] - h_ref
    return float(hb.max()), int(np.sum(hb < -drop_m))


@dataclass(frozen=True)
class RailClass:
    """The flight class of a level region from the structure beside and beyond it
    (:func:`rail_class`).

    ``flight`` is "down", "up" or None (undetermined); ``n_high`` / ``n_low`` count the points
    beyond the region (in its widened columns, within reach) higher than a handrail above it /
    lower than a drop below it; ``floor_dh_m`` is the height of the surface between the walker
    and the region minus the region's (metres, NaN when unseen); ``level_m`` how far the
    region's level surface goes on beyond its far edge in its own lateral band (metres, 0 when
    it does not); ``n_side`` counts the points beside the region (its widened columns, at its
    own horizontal distances) between ``drop_m`` and a handrail's height above it.
    ``fall_seen`` is False for a "down" (or a down looked at) given by ``hidden_fall`` without
    the fall seen; ``seen_m`` is then how far beyond the region's far edge the valid points of
    its widened columns reach (metres, horizontal) and ``n_left`` / ``n_right`` count the
    balustrade points beside it on either side of its lateral middle.
    """

    flight: str | None
    n_high: int
    n_low: int
    floor_dh_m: float
    level_m: float = 0.0
    n_side: int = 0
    fall_seen: bool = True
    seen_m: float = 0.0
    n_left: int = 0
    n_right: int = 0


@dataclass(frozen=True)
class HeightGrid:
    """A frame's depth on a pixel grid, in the gravity frame (:func:`height_grid`).

    Arrays (R, C) for the pixels ``(c * stride_px, r * stride_px)``: ``h_m`` the height along up
    (``-gravity``, metres from the camera centre), ``d_m`` the horizontal distance along the
    viewing direction (:func:`horizontal_forward`), ``lat_m`` the horizontal distance across it
    (right-handed with up), ``z_m`` the depth; NaN where the depth is invalid.
    """

    stride_px: int
    h_m: np.ndarray
    d_m: np.ndarray
    lat_m: np.ndarray
    z_m: np.ndarray


def height_grid(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray,
                stride_px: int = 3, *, rays: FrameRays | None = None) -> HeightGrid | None:
    """Every ``stride_px``-th pixel of ``depth_m`` (metres, NaN / <= 0 invalid) back-projected
    with ``K`` into the gravity frame of ``gravity_cam`` (:class:`HeightGrid`); None when the
    gravity is invalid or the camera looks straight down. ``rays`` (:func:`frame_rays` of this
    frame) may be given by a caller that has made them already."""
    h, w = depth_m.shape[:2]
    if rays is None:
        rays = frame_rays(K, gravity_cam, w, h)
    if rays is None or rays.fh is None:
        return None
    cs, rs = slice(0, w, stride_px), slice(0, h, stride_px)
    z = depth_m[rs, cs].astype(np.float64)
    z[~(z > 0)] = np.nan  # NaN and <= 0
    z[np.isinf(z)] = np.nan

    def along(a: np.ndarray) -> np.ndarray:
        out = rays.along(a, cs, rs)
        out *= z
        return out

    up = along(rays.g)
    np.negative(up, out=up)
    return HeightGrid(int(stride_px), up, along(rays.fh), along(np.cross(rays.g, rays.fh)), z)


def rail_class(grid: HeightGrid, region: Box, drop_m: float, handrail_m: float,
               min_points: int, entry_m: float, *, reach_m: float = 6.0,
               widen: float = 0.3, hidden_fall: bool = False,
               up_near_side: bool = False, hidden_lateral: bool = False) -> RailClass:
    """Which way a level escalator entry goes, from its 3D structure (ours; for the level steps
    at an escalator's ends, where the flight class of Munoz et al. 2016, Sec. 3.2, needs more
    than the region's own incline).

    An escalator's balustrades and handrails (about 1 m above the steps) run level beside the
    flat entry steps and then follow the incline: beyond the foot of an up escalator they and
    the steps rise above handrail height; beyond the top of a down one they, the steps and the
    lower floor fall away below the steps. The glass has no stereo depth, but the balustrades'
    frames, the handrails and the steps do. So, in the gravity frame, with ``h`` the height
    above the region's median height and only points no further than ``reach_m`` beyond the
    region's furthest depth (the hall's far walls and ceiling do not count), in the region's
    columns widened by ``widen`` of its width on each side (to take the balustrades in),
    sampled on the grid from the image top down to the region's top row:

    * "down" when at least ``min_points`` points beyond the region's far edge lie more than
      ``drop_m`` below it and none rises higher than ``handrail_m`` above it;
    * "up" when at least ``min_points`` rise higher than ``handrail_m`` and fewer than
      ``min_points`` lie lower than ``drop_m``;
    * None otherwise.

    Both need the region to be level with the walker's own floor: the rows below it (the
    surface between the walker and the region, central half of its columns) must have a median
    height within ``drop_m`` of the region's. A level-looking region on the first raised treads
    of an up escalator seen from close by has the floor below it lower, and points lower than a
    drop beyond it (the floor beside the incline). And both need the level to end within
    ``entry_m`` beyond the region (an escalator's flat entry steps are at most 1.6 m long, EN
    115-1): in the region's own lateral band (its points' spread across the viewing direction,
    gravity frame), no point within ``drop_m / 2`` of its height lies further than ``entry_m``
    beyond its far edge. A floor region metres before the flight (between the walker and it)
    sees the same structure beyond, but its floor goes on. And both need the balustrades
    beside the entry: at least ``min_points`` points in the widened columns, at the region's own
    horizontal distances, between ``drop_m`` and ``handrail_m`` above it, and none higher (a
    wall beside it is no balustrade). A floor before a gallery's edge, whose railing runs across
    the view beyond it, has none beside it.

    With ``hidden_fall`` a region is also "down" when the fall itself is not seen: the top
    of a down escalator seen from 4.8-5.4 m at an angle, where the near glass balustrade
    hides the incline and the lower floor lies beyond the depth range (18-20 m), so that no
    point lower than a drop is seen. Beyond the foot of an up escalator its incline, steps and
    balustrades rise above handrail height within about 2 m of the flat entry (1.15 m at
    27-35 deg), so "nothing beyond higher than ``handrail_m``" is evidence of a down top only
    where the view reaches past the flat entry: the valid points beyond (the widened
    columns, within reach) must reach at least ``entry_m`` beyond the region's far edge. And
    the entry lies between its two balustrades: at least ``min_points`` of the balustrade
    points beside it on each side of its lateral middle (a floor beside the escalator has
    one). The level test above does not stop this class: seen at an angle, the points
    straight ahead beyond the entry (along the viewing direction, in the region's lateral
    band) are the gallery floor beside the escalator, seen over its descending balustrade,
    not the belt going on. Such a class (``fall_seen`` False; the other classes still need
    the level to end) is weaker than the others: the tracker drops it once any kept frame
    saw a point higher than a handrail beyond, and calls the region moving only when its
    steps' own 3D velocity along the level flight confirms eq. 4 of Munoz et al. 2016,
    Sec. 3.2 (flat steps at an escalator's end move horizontally away; static floors do not
    move at all).

    Parameters
    ----------
    grid : HeightGrid
        This frame's depth in the gravity frame (:func:`height_grid`, computed once per frame
        for all regions; its ``stride_px`` is the sampling step).
    region : (u0, v0, u1, v1) pixels
    drop_m, handrail_m, entry_m : metres (``th.drop_m``, ``th.handrail_max_m``,
        ``th.rail_entry_m``)
    min_points : points needed for either class (``th.beyond_min_low``)
    hidden_fall : bool
        also the "down" class without the fall seen (``th.rail_hidden_fall``, above)
    up_near_side : bool
        for the "up" class, the balustrades beside are looked for at the near half of the
        region's horizontal distances only (``th.rail_up_near_side``): at an up escalator's foot
        the balustrade beside the flat entry (its newel end, EN 115-1 5.6.2, handrail 0.9-1.1 m
        above the step nose, 5.6.1) is level, but it rises with the incline right beyond the
        entry, and seen at an angle its rising part lies at the horizontal distances (along the
        viewing direction) of the region's far part: there it is higher than a handrail (fresh2
        up 31 at 6.4 m: 1.15-1.3 m, simulator's true depth as the stereo's), which the test
        above takes for a wall beside. A wall beside stands beside the near half too. (Not
        asked: balustrades on both sides, as for ``hidden_fall``; seen at an angle only one
        is seen there.)

    Returns
    -------
    RailClass
    """
    none = RailClass(None, 0, 0, float("nan"))
    st = grid.stride_px
    n_r, n_c = grid.h_m.shape
    u0, v0, u1, v1 = region
    q = (u1 - u0) // 4

    def cols(a: int, b: int) -> slice:
        return slice(max(0, -(-a // st)), min(n_c, max(0, -(-b // st))))

    def rows(a: int, b: int) -> slice:
        return slice(max(0, -(-a // st)), min(n_r, max(0, -(-b // st))))

    cc, rr = cols(u0 + q, max(u0 + q + 1, u1 - q)), rows(v0, v1)
    h_own = grid.h_m[rr, cc]
    ok = np.isfinite(h_own)  # = where z_m is finite
    if np.count_nonzero(ok) < 8:
        return none
    h_ref = median1d(h_own[ok])
    d_own, lat_own = grid.d_m[rr, cc][ok], grid.lat_m[rr, cc][ok]
    d_far, d_near = float(d_own.max()), float(d_own.min())
    z_reach = float(grid.z_m[rr, cc][ok].max()) + reach_m
    # the walker's floor between them and the region (its median height)
    h_fl = grid.h_m[rows(v1, n_r * st), cc]
    h_fl = h_fl[np.isfinite(h_fl)]
    if len(h_fl) < 8:
        return none
    floor_dh = median1d(h_fl) - h_ref
    if abs(floor_dh) > drop_m:
        return RailClass(None, 0, 0, floor_dh)
    lat_lo, lat_hi = percentiles1d(lat_own, (10.0, 90.0))
    # does the region's level go on beyond it? (its own columns first: the cheap test that
    # rejects most floor regions); NaN compares false
    cs, rb = cols(u0, u1), rows(0, v0)
    ds, ls = grid.d_m[rb, cs], grid.lat_m[rb, cs]
    level = np.abs(grid.h_m[rb, cs] - h_ref) < 0.5 * drop_m
    level &= ds > d_far
    level &= ls >= lat_lo
    level &= ls <= lat_hi
    level &= grid.z_m[rb, cs] <= z_reach
    level_m = float(ds[level].max() - d_far) if level.any() else 0.0
    goes_on = level_m > entry_m
    if goes_on and not hidden_fall:
        return RailClass(None, 0, 0, floor_dh, level_m)
    # beside and beyond: the widened columns, from the image top down to the region's bottom
    # row, within reach (beyond: the rows above the region's top row)
    m = int(widen * (u1 - u0))
    cw = cols(u0 - m, u1 + m)
    r_b = rows(0, v0).stop
    ra = rows(0, v1)
    hb = grid.h_m[ra, cw] - h_ref
    db = grid.d_m[ra, cw]
    lb = grid.lat_m[ra, cw]
    valid = grid.z_m[ra, cw] <= z_reach  # z_m finite where h_m is
    hb_b, db_b, valid_b = hb[:r_b], db[:r_b], valid[:r_b]
    n_high = int(np.count_nonzero(valid_b & (hb_b > handrail_m)))
    n_low = int(np.count_nonzero(valid_b & (hb_b < -drop_m) & (db_b > d_far)))
    out = RailClass(None, n_high, n_low, floor_dh, level_m)
    if n_low >= min_points and n_high == 0 and not goes_on:
        flight = "down"
    elif n_high >= min_points and n_low < min_points and not goes_on:
        flight = "up"
    elif hidden_fall and n_high == 0:
        # the fall hidden: how far beyond its far edge the view reaches (valid points)
        far = db_b[valid_b]
        seen_m = float(far.max()) - d_far if far.size else 0.0
        out = dataclasses.replace(out, fall_seen=False, seen_m=seen_m)
        if seen_m < entry_m:
            return out  # the view ends within a flat entry: an up incline beyond is unseen
        if hidden_lateral:
            # where an up escalator's incline would be: straight on beyond the entry, in the
            # region's own lateral band. Nothing there higher than a handrail is evidence
            # only when that band itself is seen past the flat entry (valid points); points
            # beside it (the floor beside the escalator) say nothing about the belt
            lat_b = lb[:r_b]
            band = valid_b & (db_b > d_far) & (lat_b >= lat_lo) & (lat_b <= lat_hi)
            seen_lat = float(db_b[band].max()) - d_far if band.any() else 0.0
            if seen_lat < entry_m:
                return out
        flight = "down"
    else:
        return out
    # beside: the balustrades at the region's own distances, up to a handrail's height (for
    # "up" with up_near_side: the near half of them, beside the level entry)
    d_side = 0.5 * (d_near + d_far) if (up_near_side and flight == "up") else d_far
    at = valid & (db >= d_near) & (db <= d_side)
    hs = hb[at]
    rail = (hs > drop_m) & (hs <= handrail_m)
    n_side = 0 if np.any(hs > handrail_m) else int(np.count_nonzero(rail))
    out = dataclasses.replace(out, n_side=n_side)
    if n_side < min_points:
        return out
    if not out.fall_seen:
        # an entry lies between two balustrades: rail points on either side of its middle
        # (a floor beside the escalator has the balustrade on one side only)
        lat_side = lb[at][rail]
        lat_mid = median1d(lat_own)
        n_left = int(np.count_nonzero(lat_side < lat_mid))
        n_right = int(np.count_nonzero(lat_side > lat_mid))
        out = dataclasses.replace(out, n_left=n_left, n_right=n_right)
        if min(n_left, n_right) < min_points:
            return out
    return dataclasses.replace(out, flight=flight)


def slope_class(slope: float, th: EscalatorThresholds) -> str | None:
    """"up" / "down" for an incline within the escalator / stair range of ``th``, else None."""
    if not math.isfinite(slope):
        return None
    lo, hi = math.tan(math.radians(th.incline_min_deg)), math.tan(math.radians(th.incline_max_deg))
    if lo <= abs(slope) <= hi:
        return "up" if slope > 0 else "down"
    return None


def gravity_vertical(roll_rad: float) -> np.ndarray:
    """Unit image vector (du, dv) pointing down along gravity for a camera roll ``roll_rad``."""
    return np.array([math.sin(roll_rad), math.cos(roll_rad)])


def mean_vertical_displacement(p_prev: np.ndarray, p_cur: np.ndarray, M: np.ndarray | None,
                               roll_rad: float = 0.0) -> tuple[float, int]:
    """Eq. 4: mean displacement (pixels, + = down the image along gravity) of step features
    after removing the walker's motion ``M`` (2x3 affine, 3x3 homography, or None for a static
    camera). Gross outliers (beyond 3 MAD of the median) are dropped first.

    Returns
    -------
    (mean displacement px, number of features used)
    """
    if len(p_prev) == 0:
        return float("nan"), 0
    pred = p_prev.astype(np.float64) if M is None else apply_motion(p_prev, M)
    d = (np.asarray(p_cur, dtype=np.float64) - pred) @ gravity_vertical(roll_rad)
    med = median1d(d)
    mad = median1d(np.abs(d - med)) * 1.4826 + 0.05
    keep = np.abs(d - med) <= 3.0 * mad
    return float(np.mean(d[keep])), int(keep.sum())


@dataclass(frozen=True)
class FrameMotion:
    """Result of one frame-to-frame escalator test on one region.

    ``displacement_px`` is eq. 4 (+ = steps move down the image), ``n_features`` the step
    features used, ``ego`` how the walker's motion was removed ("affine", "gyro" or "none"),
    ``flow_px`` the Farnebäck second opinion (median residual vertical flow on the midpoint line,
    NaN when not computed), ``rise_m`` the median rise of the step features between the frames
    in the gravity frame (metres, + = up; :func:`step_rise`, NaN without both depths),
    ``away_m`` their median horizontal displacement away from the walker
    (:func:`step_displacement`), ``depth_m`` the median depth of those features in the
    previous frame (metres; NaN without depth or with ``th.motion3d_quantum_px`` 0).
    """

    displacement_px: float
    n_features: int
    ego: str
    flow_px: float = float("nan")
    rise_m: float = float("nan")
    away_m: float = float("nan")
    depth_m: float = float("nan")


def background_corners(gray: np.ndarray, region: Box, th: EscalatorThresholds) -> np.ndarray:
    """Shi-Tomasi corners in the static surroundings of ``region`` (:func:`background_boxes`),
    found with one masked call: (N, 2) float32."""
    h, w = gray.shape[:2]
    boxes = background_boxes(region, w, h)
    if not boxes:
        return np.zeros((0, 2), np.float32)
    a0, b0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
    a1, b1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
    mask = np.zeros((b1 - b0, a1 - a0), np.uint8)
    for u0, v0, u1, v1 in boxes:
        mask[v0 - b0:v1 - b0, u0 - a0:u1 - a0] = 255
    s = pixel_scale(w, h)
    pts = cv2.goodFeaturesToTrack(gray[b0:b1, a0:a1], maxCorners=int(th.max_corners),
                                  qualityLevel=th.corner_quality,
                                  minDistance=max(1.0, th.corner_min_dist_px * s), blockSize=5,
                                  mask=mask)
    if pts is None:
        return np.zeros((0, 2), np.float32)
    return (pts.reshape(-1, 2) + np.array([a0, b0], np.float32)).astype(np.float32)


def region_motion(prev: np.ndarray, cur: np.ndarray, region: Box, th: EscalatorThresholds, *,
                  roll_rad: float = 0.0, K: np.ndarray | None = None,
                  gyro_radps: np.ndarray | None = None, dt_s: float = 0.0,
                  depth_prev: np.ndarray | None = None) -> FrameMotion:
    """Sec. 3.2 for one region and one pair of frames.

    1. Background corners (beside and below the region) are tracked with pyramidal KLT; the
       walker's own motion is fitted to them: with the previous depth map and K, a rigid motion
       by RANSAC PnP (explains rotation and the parallax of walking); otherwise a RANSAC affine
       image motion. Without enough background, the gyro rotation homography is used; without a
       gyro, none (the paper's static camera).
    2. Shi-Tomasi corners in ``region`` of ``prev`` are tracked into ``cur`` starting from where
       the walker's motion puts them (one pyramid level: the residual is small), forward-backward
       checked.
    3. Eq. 4 on the residual: :func:`mean_vertical_displacement`.
    """
    h, w = prev.shape[:2]
    s = pixel_scale(w, h)
    M: np.ndarray | None = None
    rigid: tuple[np.ndarray, np.ndarray, int] | None = None
    ego = "none"
    boxes = [region, *background_boxes(region, w, h)]
    margin = int(2 * th.klt_window_px * (2 ** th.klt_levels) // 2 + 8)
    roi = (max(0, min(b[0] for b in boxes) - margin), max(0, min(b[1] for b in boxes) - margin),
           min(w, max(b[2] for b in boxes) + margin), min(h, max(b[3] for b in boxes) + margin))
    bg = background_corners(prev, region, th)
    if len(bg) >= th.min_background_points:
        b1, bok = klt(prev, cur, bg, th, roi=roi)
        if depth_prev is not None and K is not None:
            rigid = ego_pnp(bg[bok], b1[bok], depth_prev, K, th.ego_reproj_px * s,
                            th.min_background_points)
            if rigid is not None:
                ego = "pnp"
        if rigid is None:
            M = ego_affine(bg[bok], b1[bok], th.ego_reproj_px * s, th.min_background_points)
            if M is not None:
                ego = "affine"
    if rigid is None and M is None and gyro_radps is not None and K is not None and dt_s > 0:
        M = gyro_homography(K, np.asarray(gyro_radps, float), dt_s)
        ego = "gyro"
    pts = shi_tomasi(prev, region, th.max_corners, th.corner_quality, th.corner_min_dist_px * s)
    if rigid is not None and K is not None and depth_prev is not None:
        X = backproject(pts, depth_prev, K)
        have = np.isfinite(X).all(axis=1)
        pts, X = pts[have], X[have]
        if len(pts):
            proj, _ = cv2.projectPoints(X, rigid[0], rigid[1], K, None)
            guess = proj.reshape(-1, 2)
        else:
            guess = np.zeros((0, 2))
        p1, ok = klt(prev, cur, pts, th, guess=guess, levels=1, roi=roi)
        # Residual against where a static point would be: eq. 4 on (tracked - predicted).
        disp, n = mean_vertical_displacement(guess[ok], p1[ok], None, roll_rad)
    else:
        guess = None if M is None else apply_motion(pts, M)
        p1, ok = klt(prev, cur, pts, th, guess=guess, levels=1 if guess is not None else None,
                     roi=roi)
        disp, n = mean_vertical_displacement(pts[ok], p1[ok], M, roll_rad)
    if n < th.min_step_points:
        disp = float("nan")
    return FrameMotion(disp, n, ego)


@dataclass(frozen=True)
class WalkerMotion:
    """The walker's own motion between two frames, as seen by static points.

    ``kind`` is "pnp" (rigid 3D motion ``rvec`` / ``tvec`` mapping previous-camera points into
    the current camera: rotation and the parallax of walking), "gyro_t" (the same, rotation from
    the gyro, translation fitted), "affine" / "gyro" (a 2x3 affine
    or a 3x3 rotation homography ``M`` of the image) or "none" (static camera, the paper's case).
    ``n_inliers`` static points support it (0 for "gyro" / "none").
    """

    kind: str
    rvec: np.ndarray | None = None
    tvec: np.ndarray | None = None
    M: np.ndarray | None = None
    n_inliers: int = 0

    @property
    def rigid(self) -> bool:
        """True for a rigid 3D motion (``rvec`` / ``tvec``): "pnp" or "gyro_t"."""
        return self.kind in ("pnp", "gyro_t") and self.rvec is not None


def flight_corridor(region: Box, width: int, height: int, min_half_px: float = 0.0) -> Box:
    """Columns that may hold a moving flight around ``region``: the region widened by its own
    width (at least ``min_half_px``) on each side, over the whole image height (a flight recedes
    up and down the image from the region)."""
    u0, _, u1, _ = region
    m = max(u1 - u0, min_half_px)
    return (int(max(0, u0 - m)), 0, int(min(width, u1 + m)), int(height))


def static_corners(gray: np.ndarray, exclude: list[Box], th: EscalatorThresholds) -> np.ndarray:
    """Shi-Tomasi corners on the whole frame outside the ``exclude`` boxes (the flights being
    tested), found at half resolution (cheaper; KLT refines them at full resolution):
    at most ``th.background_corners`` corners, (N, 2) float32 (u, v)."""
    return _half_res_corners(gray, exclude, int(th.background_corners), th.corner_quality,
                             th.background_min_dist_px)


def _half_res_corners(gray: np.ndarray, exclude: list[Box], max_corners: int, quality: float,
                      min_dist_px: float) -> np.ndarray:
    """Shi-Tomasi corners of ``gray`` found at half resolution outside the ``exclude`` boxes:
    at most ``max_corners``, ``min_dist_px`` apart at 640x480 (scaled to the image), as
    full-resolution pixels, (N, 2) float32 (u, v)."""
    h, w = gray.shape[:2]
    small = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    mask = np.full(small.shape, 255, np.uint8)
    for u0, v0, u1, v1 in exclude:
        mask[v0 // 2:(v1 + 1) // 2, u0 // 2:(u1 + 1) // 2] = 0
    s = pixel_scale(w, h)
    pts = cv2.goodFeaturesToTrack(small, maxCorners=max_corners, qualityLevel=quality,
                                  minDistance=max(1.0, min_dist_px * s / 2),
                                  blockSize=3, mask=mask)
    if pts is None:
        return np.zeros((0, 2), np.float32)
    return (pts.reshape(-1, 2) * 2.0 + 0.5).astype(np.float32)


def walker_motion(bg_prev: np.ndarray, bg_cur: np.ndarray, th: EscalatorThresholds, *,
                  K: np.ndarray | None = None, depth_prev: np.ndarray | None = None,
                  gyro_radps: np.ndarray | None = None, dt_s: float = 0.0,
                  scale: float = 1.0, t_prior: np.ndarray | None = None,
                  t_guess: np.ndarray | None = None, X_prev: np.ndarray | None = None
                  ) -> WalkerMotion:
    """The walker's motion from static points tracked from ``bg_prev`` to ``bg_cur`` ((N, 2)
    each): with ``th.ego_gyro_guided`` and the gyro, first the 6-DoF fit guided by the gyro
    rotation and ``t_guess`` (the previous translation; :func:`ego_gyro_guided`, kind "pnp");
    else RANSAC PnP with the previous depth (:func:`ego_pnp`, at least
    ``th.min_pnp_inliers`` inliers), else the gyro rotation with a translation fitted to the
    points with depth around ``t_prior`` (:func:`ego_gyro_translation`, "gyro_t"), else (no
    depth or no gyro) a RANSAC affine image motion, else the gyro rotation homography, else
    none.
    ``scale`` maps the 640x480 pixel tolerances to the image; ``X_prev`` (N, 3), when given,
    is ``backproject(bg_prev, depth_prev, K)`` already made (shared with the caller)."""
    if len(bg_prev) >= th.min_background_points:
        if (th.ego_gyro_guided and depth_prev is not None and K is not None
                and gyro_radps is not None and dt_s > 0):
            rigid = ego_gyro_guided(bg_prev, bg_cur, depth_prev, K, gyro_radps, dt_s,
                                    th.ego_reproj_px * scale, th.min_pnp_inliers,
                                    t_guess=t_guess, t_prior=t_prior, X_prev=X_prev)
            if rigid is not None:
                return WalkerMotion("pnp", rigid[0], rigid[1], n_inliers=int(rigid[2]))
        if depth_prev is not None and K is not None:
            rigid = ego_pnp(bg_prev, bg_cur, depth_prev, K, th.ego_reproj_px * scale,
                            th.min_pnp_inliers, X_prev=X_prev)
            if rigid is not None:
                return WalkerMotion("pnp", rigid[0], rigid[1], n_inliers=int(rigid[2]))
    if depth_prev is not None and K is not None and gyro_radps is not None and dt_s > 0:
        rv, tv, n = ego_gyro_translation(bg_prev, bg_cur, depth_prev, K, gyro_radps, dt_s,
                                         2.0 * th.ego_reproj_px * scale, t_prior,
                                         th.translation_prior_m, th.min_background_points,
                                         X_prev=X_prev)
        return WalkerMotion("gyro_t", rv, tv, n_inliers=n)
    if len(bg_prev) >= th.min_background_points:
        M = ego_affine(bg_prev, bg_cur, th.ego_reproj_px * scale, th.min_background_points)
        if M is not None:
            return WalkerMotion("affine", M=M)
    if gyro_radps is not None and K is not None and dt_s > 0:
        return WalkerMotion("gyro", M=gyro_homography(K, np.asarray(gyro_radps, float), dt_s))
    return WalkerMotion("none")


def propagate_region(region: Box, motion: WalkerMotion, width: int, height: int,
                     K: np.ndarray | None = None, depth_prev: np.ndarray | None = None) -> Box:
    """``region`` of the previous frame moved to where the walker's ``motion`` takes a static
    point at its centre (the region's median valid depth for a rigid motion, the image motion
    ``M`` otherwise), clipped to the image; unchanged when the motion cannot say.

    Between two frames the steps themselves move only a few pixels; the walker's motion moves
    the whole flight, so a region kept without a new candidate stays on it this way.
    """
    u0, v0, u1, v1 = region
    c = np.array([[(u0 + u1) / 2.0, (v0 + v1) / 2.0]])
    new: np.ndarray | None = None
    if motion.rigid and K is not None and depth_prev is not None:
        patch = depth_prev[max(0, v0):max(v0 + 1, v1), max(0, u0):max(u0 + 1, u1)]
        ok = np.isfinite(patch) & (patch > 0)
        if ok.any():
            z = median1d(patch[ok])
            X = np.array([[(c[0, 0] - K[0, 2]) / K[0, 0] * z, (c[0, 1] - K[1, 2]) / K[1, 1] * z,
                           z]])
            proj, _ = cv2.projectPoints(X, motion.rvec, motion.tvec, K, None)
            new = proj.reshape(1, 2)
    elif motion.M is not None:
        new = apply_motion(c, motion.M)
    if new is None or not np.isfinite(new).all():
        return region
    du, dv = (new - c)[0]
    hw, hh = (u1 - u0) / 2.0, (v1 - v0) / 2.0
    cu = float(np.clip(c[0, 0] + du, 0, width - 1))
    cv = float(np.clip(c[0, 1] + dv, 0, height - 1))
    return (int(max(0, math.floor(cu - hw))), int(max(0, math.floor(cv - hh))),
            int(min(width, math.ceil(cu + hw))), int(min(height, math.ceil(cv + hh))))


def static_prediction(p_prev: np.ndarray, motion: WalkerMotion, K: np.ndarray | None = None,
                      depth_prev: np.ndarray | None = None, X_prev: np.ndarray | None = None
                      ) -> np.ndarray:
    """Where ``motion`` takes a *static* point seen at each of ``p_prev`` ((N, 2) pixels): the
    rigid motion applied to the point's own depth (``depth_prev``) for "pnp" / "gyro_t", the
    image motion ``M`` otherwise (unchanged for "none"). (N, 2) float64; NaN rows where a rigid
    prediction has no valid depth. ``X_prev`` (N, 3), when given, is ``backproject(p_prev,
    depth_prev, K)`` already made."""
    p = np.asarray(p_prev, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros((0, 2))
    if motion.rigid and K is not None and depth_prev is not None:
        X = backproject(p, depth_prev, K) if X_prev is None else X_prev
        have = np.isfinite(X).all(axis=1)
        out = np.full((len(p), 2), np.nan)
        if have.any():
            proj, _ = cv2.projectPoints(X[have], motion.rvec, motion.tvec, K, None)
            out[have] = proj.reshape(-1, 2)
        return out
    return p.copy() if motion.M is None else apply_motion(p, motion.M)


def static_residual_px(p_prev: np.ndarray, p_cur: np.ndarray, motion: WalkerMotion,
                       K: np.ndarray | None = None, depth_prev: np.ndarray | None = None
                       ) -> np.ndarray:
    """Distance (pixels, (N,)) between where ``motion`` puts each point of ``p_prev`` and where
    it was tracked (``p_cur``): small for static points, large for points on moving steps or
    mis-tracked ones; NaN where a "pnp" prediction has no depth."""
    if len(p_prev) == 0:
        return np.zeros(0)
    pred = static_prediction(p_prev, motion, K, depth_prev)
    return np.linalg.norm(pred - np.asarray(p_cur, dtype=np.float64).reshape(-1, 2), axis=1)


def static_sigma_px(pred: np.ndarray, p_cur: np.ndarray, roll_rad: float = 0.0,
                    min_points: int = 5) -> float:
    """The noise level of eq. 4 measured on the static corners of the same frame pair: the
    robust standard deviation (1.4826 x the median absolute deviation, pixels) of their
    gravity-vertical residuals, tracked (``p_cur``) minus where the walker's motion puts a static
    point (``pred``, :func:`static_prediction`); both (N, 2). A step feature of fixed steps has
    the same residual distribution (KLT noise plus the parallax error of its depth), so a
    region's per-pair rate is compared against it (the sequential test of
    :func:`sprt_test`). NaN with fewer than ``min_points`` finite residuals."""
    d = (np.asarray(p_cur, np.float64).reshape(-1, 2)
         - np.asarray(pred, np.float64).reshape(-1, 2)) @ gravity_vertical(roll_rad)
    d = d[np.isfinite(d)]
    if d.size < min_points:
        return float("nan")
    return float(np.median(np.abs(d - np.median(d)))) * 1.4826


def depth_smooth(pts: np.ndarray, depth_m: np.ndarray, max_rel: float, radius_px: int = 2
                 ) -> np.ndarray:
    """(N,) bool: the depth in the (2 r + 1)^2 window around each point is valid everywhere and
    spreads by at most ``max_rel`` of its median (the point is not on a depth edge, where a
    corner is an occlusion junction that does not move like either surface)."""
    if len(pts) == 0:
        return np.zeros(0, bool)
    h, w = depth_m.shape
    r = int(radius_px)
    off = np.arange(-r, r + 1)
    u = np.clip(np.rint(pts[:, 0]).astype(int)[:, None, None] + off[None, None, :], 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int)[:, None, None] + off[None, :, None], 0, h - 1)
    z = depth_m[v, u].reshape(len(pts), -1).astype(np.float64)
    valid = np.isfinite(z).all(axis=1) & (z > 0).all(axis=1)
    out = np.zeros(len(pts), bool)
    if valid.any():
        zv = z[valid]
        out[valid] = (zv.max(axis=1) - zv.min(axis=1)) <= max_rel * np.median(zv, axis=1)
    return out


def moving_regions(p_prev: np.ndarray, p_cur: np.ndarray, pred: np.ndarray,
                   th: EscalatorThresholds, width: int, height: int, *, roll_rad: float = 0.0,
                   depth_prev: np.ndarray | None = None, max_regions: int = 2) -> list[Box]:
    """Regions where tracked corners move against the static scene: escalator steps proposed by
    their motion, not by image lines.

    The walker's motion is removed point by point (``pred``: where each corner of ``p_prev``
    would be if static, :func:`static_prediction`), so the residual ``p_cur - pred`` is the
    point's own image motion (Munoz et al. 2016, Sec. 3.2, eq. 4 per point). A corner moves when
    its gravity-vertical residual is at least ``th.proposal_min_px`` (640x480 pixels, scaled)
    and ``th.proposal_rel`` of the point's predicted static motion (depth noise errs in
    proportion to the parallax), at most ``th.max_step_px``, its horizontal residual is not
    much larger (a slipped or mis-tracked corner), and, with ``depth_prev``, it is not on a
    depth edge
    (:func:`depth_smooth`). Moving corners of one sign within a steps region (``region_w_px`` x
    ``2 region_h_px``) of each other are a cluster; a cluster of at least
    ``th.proposal_min_corners`` corners gives a region ``region_h_px`` high centred on its median
    row, as wide as its corners' span (between a sixth of ``region_w_px`` and all of it). Largest
    clusters first, at most ``max_regions``.

    Parameters
    ----------
    p_prev, p_cur : (N, 2) corners in the previous frame and where they were tracked, pixels
    pred : (N, 2) static predictions of ``p_prev`` (NaN rows unknown)
    th : EscalatorThresholds
    width, height : image size, pixels
    roll_rad : camera roll (gravity-vertical direction in the image)
    depth_prev : (H, W) depth of the previous frame, metres (NaN invalid), optional

    Returns
    -------
    list of (u0, v0, u1, v1) boxes clipped to the image.
    """
    if len(p_prev) == 0:
        return []
    s = pixel_scale(width, height)
    res = np.asarray(p_cur, np.float64).reshape(-1, 2) - np.asarray(pred, np.float64)
    gv = gravity_vertical(roll_rad)
    rv = res @ gv
    ru = res @ np.array([gv[1], -gv[0]])
    # depth noise moves a static prediction in proportion to the parallax it corrects: near
    # points that move fast in the image need a larger residual
    flow = np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(p_prev, np.float64), axis=1)
    ok = (np.isfinite(rv) & (np.abs(rv) >= np.maximum(th.proposal_min_px * s,
                                                      th.proposal_rel * flow))
          & (np.abs(rv) <= th.max_step_px * s) & (np.abs(ru) <= 2.0 * np.abs(rv) + s))
    if depth_prev is not None and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = depth_smooth(np.asarray(p_prev)[idx], depth_prev, th.proposal_depth_rel)
    if int(ok.sum()) < th.proposal_min_corners:
        return []
    P = np.asarray(p_prev, np.float64)[ok]
    sg = np.sign(rv[ok])
    hw, hh = th.region_w_px * s / 2.0, th.region_h_px * s
    near = ((np.abs(P[:, None, 0] - P[None, :, 0]) <= hw)
            & (np.abs(P[:, None, 1] - P[None, :, 1]) <= hh) & (sg[:, None] == sg[None, :]))
    free = np.ones(len(P), bool)
    out: list[Box] = []
    while len(out) < max_regions:
        counts = (near & free[None, :]).sum(axis=1) * free
        i = int(np.argmax(counts))
        if counts[i] < th.proposal_min_corners:
            break
        members = near[i] & free
        cv = float(np.median(P[members, 1]))
        lo, hi = float(P[members, 0].min()), float(P[members, 0].max())
        cu = (lo + hi) / 2.0
        free &= ~members
        # as wide as the moving corners (the steps between the balustrades: a region with
        # the static balustrades in it measures their incline, not the flight's), at least
        # a sixth of the paper's width
        rw = min(max((hi - lo) / 2.0 + th.corner_min_dist_px * s, th.region_w_px * s / 12.0),
                 th.region_w_px * s / 2.0)
        rh = th.region_h_px * s / 2.0
        out.append((int(max(0, math.floor(cu - rw))), int(max(0, math.floor(cv - rh))),
                    int(min(width, math.ceil(cu + rw))), int(min(height, math.ceil(cv + rh)))))
    return out


def probe_points(prev: np.ndarray, th: EscalatorThresholds, depth_prev: np.ndarray,
                 exclude: list[Box] | None = None) -> np.ndarray:
    """Dense Shi-Tomasi corners of ``prev`` for proposals (half resolution, at most
    ``th.probe_corners``, ``th.probe_min_dist_px`` apart at 640x480, outside ``exclude``) that
    have valid depth: (N, 2) float32 (u, v)."""
    h, w = prev.shape[:2]
    if th.probe_corners <= 0:
        return np.zeros((0, 2), np.float32)
    p0 = _half_res_corners(prev, list(exclude or ()), int(th.probe_corners), th.corner_quality,
                           th.probe_min_dist_px)
    if len(p0) == 0:
        return p0
    iu = np.clip(np.round(p0[:, 0]).astype(int), 0, w - 1)
    iv = np.clip(np.round(p0[:, 1]).astype(int), 0, h - 1)
    z = depth_prev[iv, iu]
    return p0[np.isfinite(z) & (z > 0)]


def probe_corners(prev: np.ndarray, cur: np.ndarray, motion: WalkerMotion,
                  th: EscalatorThresholds, K: np.ndarray, depth_prev: np.ndarray,
                  exclude: list[Box] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense corners tracked against the walker's motion, for proposals (ours; Munoz et al.
    2016, Sec. 3.2, eq. 4 per point).

    The static corners that give the walker's motion are sparse (``background_min_dist_px``
    apart) and drop any corner that does not follow that motion, so the steps of an escalator
    seen from a few metres (a few corners on their tread lines) rarely make a cluster. Here the
    corners of :func:`probe_points` are predicted where a *static* point would go
    (:func:`static_prediction` of the rigid ``motion``), tracked from there with one-level KLT
    (forward-backward checked) and returned for :func:`moving_regions`. (The tracker tracks
    them in the same KLT call as its static corners instead, from the gyro's guess.)

    Returns
    -------
    (p_prev (N, 2), p_cur (N, 2), pred (N, 2)) of the good tracks, pixels.
    """
    empty = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)))
    if not motion.rigid or th.probe_corners <= 0:
        return empty
    h, w = prev.shape[:2]
    p0 = probe_points(prev, th, depth_prev, exclude)
    if len(p0) == 0:
        return empty
    pred = static_prediction(p0, motion, K, depth_prev)
    have = np.isfinite(pred).all(axis=1)
    have &= (pred[:, 0] >= 2) & (pred[:, 0] < w - 2) & (pred[:, 1] >= 2) & (pred[:, 1] < h - 2)
    p0, pred = p0[have], pred[have]
    p1, ok = klt(prev, cur, p0, th, guess=pred, levels=1)
    return p0[ok].astype(np.float64), p1[ok].astype(np.float64), pred[ok]


@dataclass(frozen=True)
class StepDisplacement:
    """How tracked step features moved in 3D between two frames, the walker's motion removed
    (:func:`step_displacement`): medians over the features, metres, in the gravity frame.

    ``rise_m`` is along up (``-gravity``), ``away_m`` along the horizontal viewing direction
    (the optical axis with its gravity part removed: + = away from the walker), ``n`` the
    features used. NaN with fewer than 3 features.
    """

    rise_m: float
    away_m: float
    n: int


def horizontal_forward(gravity_cam: np.ndarray) -> np.ndarray | None:
    """Unit horizontal viewing direction in the camera frame: the optical axis (0, 0, 1) with
    its part along gravity removed; None when gravity is invalid or the camera looks straight
    down."""
    g = unit_gravity(gravity_cam)
    if g is None:
        return None
    fh = np.array([0.0, 0.0, 1.0]) - g[2] * g
    nf = float(np.linalg.norm(fh))
    return fh / nf if nf > 1e-6 else None


def step_displacement(p_prev: np.ndarray, p_cur: np.ndarray, motion: WalkerMotion,
                      K: np.ndarray, depth_prev: np.ndarray, depth_cur: np.ndarray,
                      gravity_cam: np.ndarray, X_prev: np.ndarray | None = None
                      ) -> StepDisplacement:
    """The step features' own 3D displacement between two frames (ours, the depth-aware
    extension of Munoz et al. 2016, Sec. 3.2, eq. 4).

    Each feature's 3D point of the previous frame (``p_prev`` back-projected with
    ``depth_prev``) is moved by the walker's rigid ``motion`` into the current camera, where a
    *static* point would be; the difference to its 3D point where it was tracked (``p_cur``
    with ``depth_cur``) is the feature's own motion. Its medians along up (``-gravity_cam``)
    and along the horizontal viewing direction (:func:`horizontal_forward`) are returned.

    Eq. 4 measures the steps' image-vertical motion, which vanishes when they move along the
    line of sight (a down escalator seen from its top); their 3D motion does not: on the
    incline it is along the flight's slope (:func:`incline_velocity`), on the level steps at
    the ends horizontal along the axis. Fixed steps do not move (stereo noise only).
    ``X_prev`` (N, 3), when given, is ``backproject(p_prev, depth_prev, K)`` already made.
    """
    nan = StepDisplacement(float("nan"), float("nan"), 0)
    g = unit_gravity(gravity_cam)
    fh = horizontal_forward(gravity_cam)
    if not motion.rigid or len(p_prev) == 0 or g is None or fh is None:
        return nan
    X0 = backproject(p_prev, depth_prev, K) if X_prev is None else X_prev
    X1 = backproject(p_cur, depth_cur, K)
    ok = np.isfinite(X0).all(axis=1) & np.isfinite(X1).all(axis=1)
    if ok.sum() < 3:
        return StepDisplacement(float("nan"), float("nan"), int(ok.sum()))
    R, _ = cv2.Rodrigues(np.asarray(motion.rvec, dtype=np.float64))
    X0c = X0[ok] @ R.T + np.asarray(motion.tvec, dtype=np.float64).reshape(1, 3)
    D = X1[ok] - X0c
    return StepDisplacement(median1d(-D @ g), median1d(D @ fh), int(ok.sum()))


def incline_velocity(away_mps: np.ndarray, rise_mps: np.ndarray, slope: float) -> np.ndarray:
    """Velocity (m/s) along a flight's incline, + = away from the walker along the flight:
    the away and rise rates of :func:`step_displacement` projected on the unit vector
    ``(1, slope) / sqrt(1 + slope^2)`` (horizontal away, up) of a flight of that ``slope``
    (height over horizontal distance, + = rising away from the walker; 0 for the level steps
    at an escalator's ends).

    Positive: the steps move away from the walker along the flight, the sign convention of a
    negative eq. 4 rate (:func:`travel_direction`), but measured in 3D, so it does not vanish
    when the steps move along the line of sight.
    """
    b = float(slope) if math.isfinite(slope) else 0.0
    return (np.asarray(away_mps, np.float64) + b * np.asarray(rise_mps, np.float64)) / \
        math.sqrt(1.0 + b * b)


def step_rise(p_prev: np.ndarray, p_cur: np.ndarray, motion: WalkerMotion, K: np.ndarray,
              depth_prev: np.ndarray, depth_cur: np.ndarray, gravity_cam: np.ndarray
              ) -> tuple[float, int]:
    """How far tracked step features rose between two frames, in the gravity frame: the
    ``rise_m`` of :func:`step_displacement` (median, metres, + = up) and the features used.

    Escalator steps on the incline rise on an up escalator and sink on a down one, whichever
    end the walker sees them from; fixed steps and the level steps at the ends do not move
    vertically. Stereo noise makes one frame pair weak evidence; the tracker sums it over its
    window. NaN with fewer than 3 features.
    """
    d = step_displacement(p_prev, p_cur, motion, K, depth_prev, depth_cur, gravity_cam)
    return d.rise_m, d.n


def step_motion(prev: np.ndarray, cur: np.ndarray, region: Box, motion: WalkerMotion,
                th: EscalatorThresholds, *, roll_rad: float = 0.0, K: np.ndarray | None = None,
                depth_prev: np.ndarray | None = None, depth_cur: np.ndarray | None = None,
                gravity_cam: np.ndarray | None = None) -> FrameMotion:
    """Eq. 4 on the step features of ``region`` after removing the walker's ``motion``.

    Shi-Tomasi corners of ``region`` in ``prev`` are predicted into ``cur`` where a *static*
    point would go (rigid motion with each corner's own depth for "pnp", the image motion
    otherwise), tracked from there with one-level KLT inside a crop around the region
    (forward-backward checked), and the mean gravity-vertical residual (tracked - predicted)
    is eq. 4: zero for fixed steps, the steps' own image motion on a running escalator. With
    ``depth_cur`` and ``gravity_cam`` as well, ``rise_m`` and ``away_m`` are their own 3D
    displacement (:func:`step_displacement`).
    """
    h, w = prev.shape[:2]
    s = pixel_scale(w, h)
    u0, v0, u1, v1 = region
    m = int(3 * th.klt_window_px + th.max_step_px * s)
    roi = (max(0, u0 - m), max(0, v0 - m), min(w, u1 + m), min(h, v1 + m))
    pts = shi_tomasi(prev, region, th.max_corners, th.corner_quality, th.corner_min_dist_px * s)
    X: np.ndarray | None = None  # the corners' 3D points, shared with step_displacement
    if motion.rigid and K is not None and depth_prev is not None:
        X = backproject(pts, depth_prev, K)
        have = np.isfinite(X).all(axis=1)
        pts, X = pts[have], X[have]
        if len(pts) == 0:
            return FrameMotion(float("nan"), 0, motion.kind)
        proj, _ = cv2.projectPoints(X, motion.rvec, motion.tvec, K, None)
        guess = proj.reshape(-1, 2)
    elif motion.M is not None:
        guess = apply_motion(pts, motion.M)
    else:
        guess = pts.astype(np.float64)
    inside = ((guess[:, 0] >= roi[0] + 2) & (guess[:, 0] < roi[2] - 2)
              & (guess[:, 1] >= roi[1] + 2) & (guess[:, 1] < roi[3] - 2))
    pts, guess = pts[inside], guess[inside]
    p1, ok = klt(prev, cur, pts, th, guess=guess, levels=1, roi=roi)
    disp, n = mean_vertical_displacement(guess[ok], p1[ok], None, roll_rad)
    if n < th.min_step_points:
        disp = float("nan")
    rise = away = z_med = float("nan")
    if (depth_cur is not None and gravity_cam is not None and depth_prev is not None
            and K is not None and motion.rigid and math.isfinite(disp)):
        X_ok = None if X is None else X[inside][ok]
        d3 = step_displacement(pts[ok], p1[ok], motion, K, depth_prev, depth_cur, gravity_cam,
                               X_prev=X_ok)
        rise, away = d3.rise_m, d3.away_m
        if th.motion3d_quantum_px > 0 and X_ok is not None and len(X_ok):
            z_med = median1d(X_ok[:, 2])  # only the 3D test's quantum floor reads it
    return FrameMotion(disp, n, motion.kind, rise_m=rise, away_m=away, depth_m=z_med)


def midline_flow(prev: np.ndarray, cur: np.ndarray, region: Box, roll_rad: float = 0.0,
                 strip_px: int = 8) -> float:
    """Second opinion (Sec. 3.2): Farnebäck dense flow (half resolution) over the region and the
    strips beside it; the median gravity-vertical flow in a vertical strip on the candidate's
    midpoint line minus the median in the side strips (the walker's motion), pixels."""
    h, w = prev.shape[:2]
    u0, v0, u1, v1 = region
    rw = u1 - u0
    a0, a1 = max(0, u0 - rw), min(w, u1 + rw)
    if a1 - a0 < 16 or v1 - v0 < 8:
        return float("nan")
    p_s = cv2.resize(prev[v0:v1, a0:a1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    c_s = cv2.resize(cur[v0:v1, a0:a1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    flow = cv2.calcOpticalFlowFarneback(p_s, c_s, None, 0.5, 2, 9, 2, 5, 1.1, 0) * 2.0
    fv = flow[..., 0] * math.sin(roll_rad) + flow[..., 1] * math.cos(roll_rad)
    uc = ((u0 + u1) // 2 - a0) // 2
    half = max(1, strip_px // 4)
    steps = fv[:, max(0, uc - half):uc + half + 1]
    lu, ru = (u0 - a0) // 2, (u1 - a0) // 2
    side = np.concatenate([fv[:, :max(0, lu - 1)].ravel(), fv[:, ru + 1:].ravel()])
    if steps.size == 0:
        return float("nan")
    base = float(np.median(side)) if side.size else 0.0
    return float(np.median(steps)) - base


def midline_flow_residual(prev: np.ndarray, cur: np.ndarray, region: Box, motion: WalkerMotion,
                          K: np.ndarray | None, depth_prev: np.ndarray | None,
                          roll_rad: float = 0.0, strip_px: int = 8) -> float:
    """Second opinion (Sec. 3.2) with the walker's motion removed point by point: Farnebäck
    dense flow (half resolution) over ``region``; at every pixel of a vertical strip on the
    candidate's midpoint line the flow a *static* point would have (the rigid ``motion`` applied
    to the pixel's own depth, or the image motion ``motion.M``) is subtracted; the median
    gravity-vertical residual, pixels (+ = down the image). NaN without enough valid pixels.
    """
    h, w = prev.shape[:2]
    u0, v0, u1, v1 = region
    if u1 - u0 < 8 or v1 - v0 < 8:
        return float("nan")
    p_s = cv2.resize(prev[v0:v1, u0:u1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    c_s = cv2.resize(cur[v0:v1, u0:u1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    if min(p_s.shape) < 4:
        return float("nan")
    flow = cv2.calcOpticalFlowFarneback(p_s, c_s, None, 0.5, 2, 9, 2, 5, 1.1, 0) * 2.0
    uc = (u1 - u0) // 4
    half = max(1, strip_px // 4)
    cols = np.arange(max(0, uc - half), min(flow.shape[1], uc + half + 1))
    rows = np.arange(flow.shape[0])
    cc, rr = np.meshgrid(cols, rows)
    pts = np.stack([u0 + 2.0 * cc.ravel() + 0.5, v0 + 2.0 * rr.ravel() + 0.5], axis=1)
    f = flow[rr.ravel(), cc.ravel()].astype(np.float64)
    if motion.rigid and K is not None and depth_prev is not None:
        X = backproject(pts, depth_prev, K)
        have = np.isfinite(X).all(axis=1)
        if have.sum() < 4:
            return float("nan")
        proj, _ = cv2.projectPoints(X[have], motion.rvec, motion.tvec, K, None)
        static = proj.reshape(-1, 2) - pts[have]
        f = f[have]
    elif motion.M is not None:
        static = apply_motion(pts, motion.M) - pts
    else:
        static = np.zeros_like(pts)
    res = (f - static) @ gravity_vertical(roll_rad)
    return float(np.median(res)) if res.size else float("nan")


@dataclass(frozen=True)
class MotionTest:
    """Evidence over a window of eq. 4 rates (pixels/s, + = down the image).

    ``rate_px_s`` is the mean after gross outliers (KLT slips by one step period) are cut at
    3 MAD of the median, ``t`` its t statistic (mean / standard error), ``agree`` the share of
    all rates with the sign of the mean, ``n`` the rates kept.
    """

    rate_px_s: float
    t: float
    agree: float
    n: int


def motion_test(rates_px_s: np.ndarray, slip_floor: float = 1.0) -> MotionTest:
    """Sequential test of eq. 4 over the frame pairs so far (:class:`MotionTest`): a running
    escalator gives rates of one sign well away from zero, fixed steps zero-mean noise, so the
    t statistic grows like sqrt(n) for the first and stays O(1) for the second.

    A rate is cut as a gross outlier (a KLT slip by one step period) when it lies more than
    3 MAD + ``slip_floor`` (the rates' own unit) from the median. The floor keeps rates that
    agree closely (a belt's steady motion gives near-equal rates, MAD near 0) from cutting a
    rate that differs by a few px/s: such a rate is no slip (``th.slip_floor_px_s``)."""
    r = np.asarray(rates_px_s, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0:
        return MotionTest(float("nan"), 0.0, 0.0, 0)
    med = median1d(r)
    dev = np.abs(r - med)
    mad = median1d(dev) * 1.4826
    keep = dev <= 3.0 * mad + slip_floor
    k = r[keep]
    mean = float(k.mean())
    se = float(k.std(ddof=1)) / math.sqrt(k.size) if k.size > 1 else float("inf")
    t = mean / se if se > 0 else math.copysign(float("inf"), mean) if mean else 0.0
    agree = float(np.mean(np.sign(r) == np.sign(mean))) if mean != 0 else 0.0
    return MotionTest(mean, float(t), agree, int(k.size))


@dataclass(frozen=True)
class SequentialTest:
    """State of the two one-sided sequential probability ratio tests of :func:`sprt_test`.

    ``llr_up`` / ``llr_down`` are the log-likelihood ratios of "the steps move down / up the
    image at ``mu1``" against "they do not move" (+ / - rates), each restarted at zero when it
    falls below it (Page's CUSUM: a sequence of Wald tests); ``n_up`` / ``n_down`` the frame
    pairs since that restart; ``decision`` +1 / -1 when one reached its threshold (the sign of
    the rate, + = down the image), else 0.
    """

    llr_up: float
    llr_down: float
    n_up: int
    n_down: int
    decision: int


def sprt_test(rates_px_s: np.ndarray, noise_px_s: np.ndarray, mu1_px_s: float,
              sigma0_px_s: float, threshold: float, clip: float = 1.5,
              min_pairs: int = 2) -> SequentialTest:
    """Wald's sequential probability ratio test (Wald 1945) of eq. 4's per-pair rates (ours).

    Each frame pair's rate ``r_k`` (px/s) is taken as Gaussian around the steps' rate with
    variance ``s_k^2 = max(noise_k, mad)^2 + sigma0^2``:

    - ``noise_k``: the eq. 4 noise measured on the static corners of the same frame pair
      (:func:`static_sigma_px` / dt; NaN: none);
    - ``mad``: the rates' own robust scatter over the window (1.4826 x their median absolute
      deviation): a region whose rates scatter more than the static corners' (on a depth edge,
      say) is trusted no more than its rates agree;
    - ``sigma0``: the floor of the errors neither shows (the region's own depth error times the
      walker's motion).

    H0: the steps do not move (mean 0); H1+ / H1-: they move at ``+mu1`` / ``-mu1``. One pair's
    log-likelihood ratio is ``(+-mu1 * x_k - mu1^2 / 2) / s_k^2``, with ``x_k`` the rate clipped
    to ``+-(mu1 + clip * s_k)`` (Huber's robust test: one KLT slip cannot decide). Each sum is
    restarted at zero when it falls below it (Page 1954: a chain of Wald tests), so evidence
    for H0 does not pile up while the walker approaches and the test can still decide when the
    steps start to show motion. H1 is accepted when a sum reaches ``threshold`` (Wald's
    ``log((1 - beta) / alpha)``, about ``log(1 / alpha)`` for a small miss rate beta) after at
    least ``min_pairs`` pairs since its restart.

    Fixed steps give rates of a few px/s, around the static corners' own scatter; a running
    escalator tens of px/s. So strong evidence decides after ``min_pairs`` pairs, where the t
    test of :func:`motion_test` needs ``min_window_frames``, and weak evidence waits.

    Parameters
    ----------
    rates_px_s, noise_px_s : (n,) arrays, px/s, oldest first (NaN rates are skipped)
    mu1_px_s : float, > 0
        H1's rate.
    sigma0_px_s : float, >= 0
    threshold : float, > 0
    clip : float
    min_pairs : int

    Returns
    -------
    SequentialTest
    """
    r = np.asarray(rates_px_s, np.float64)
    q = np.asarray(noise_px_s, np.float64)
    q = np.where(np.isfinite(q), q, 0.0)
    fin = r[np.isfinite(r)]
    if fin.size >= 2:
        # the rates' own robust scatter over the window: a region whose features do not share
        # the static corners' noise (a depth edge, a mis-associated box) shows it here
        q = np.maximum(q, 1.4826 * float(np.median(np.abs(fin - np.median(fin)))))
    mu = float(mu1_px_s)
    up = down = 0.0
    n_up = n_down = 0
    for rk, qk in zip(r, q, strict=True):
        if not math.isfinite(rk):
            continue
        s2 = max(qk * qk + sigma0_px_s * sigma0_px_s, 1e-12)
        lim = mu + clip * math.sqrt(s2)
        x = min(lim, max(-lim, rk))
        up += (mu * x - 0.5 * mu * mu) / s2
        down += (-mu * x - 0.5 * mu * mu) / s2
        n_up, n_down = n_up + 1, n_down + 1
        if up < 0.0:
            up, n_up = 0.0, 0
        if down < 0.0:
            down, n_down = 0.0, 0
    decision = 0
    if up >= threshold and n_up >= min_pairs and up >= down:
        decision = 1
    elif down >= threshold and n_down >= min_pairs:
        decision = -1
    return SequentialTest(up, down, n_up, n_down, decision)


def rise_test(rise_mps: np.ndarray) -> MotionTest:
    """:func:`motion_test` on the rise rates of the step features (:func:`step_rise` / dt,
    metres per second, + = up): ``rate_px_s`` of the result is then the mean rise in m/s."""
    return motion_test(rise_mps)


def travel_direction(rate_px_s: float, stair_label: str | None) -> tuple[str, str | None]:
    """("away" | "towards", "up" | "down" | None) from the sign of the vertical image rate
    (negative = rising in the image = moving away) and the flight's class."""
    motion = "away" if rate_px_s < 0 else "towards"
    if stair_label not in ("up", "down"):
        return motion, None
    if motion == "away":
        return motion, stair_label
    return motion, "down" if stair_label == "up" else "up"
