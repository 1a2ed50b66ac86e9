"""Drop edges from the stereo pair itself: ground-plane parallax by a ground-parallel plane sweep.

For a low-baseline, uncalibrated stereo camera (the DUO MLX of SurDis: 30 mm baseline) a kerb
1.5 m ahead changes the disparity by about 1 px, and a block matcher's integer-locked disparity
cannot show it. The method here measures the drop directly as *planar parallax* relative to the
ground the walker stands on:

1. **Vertical self-calibration** (:func:`estimate_pair_alignment`, once per rig or sequence).
   For a rectified pair the vertical disparity of every point is zero whatever its depth, so a
   vertical shift between the images is a rig error. Normalised cross-correlation of a grid of
   textured patches searched in 2D (``cv2.matchTemplate``), with a three-point parabola for the
   sub-pixel peak along each axis, gives (dx, dy) per patch; an
   iteratively reweighted least-squares fit of ``dy = dy0 + mag (v - cy)`` (a vertical offset and
   a relative magnification of the two lenses) is re-estimated on the corrected right image until
   the residual shift is near zero, and the median over a sequence of pairs is the correction.
   The same magnification is assumed along u (an isotropic focal-length mismatch). The sign of
   the horizontal shifts says which image is really the left one (``disparity_sign``).

2. **Ground-plane homography** (:func:`fit_ground_plane`). For a rectified pair the disparity of
   a plane is affine in the pixel, ``d = alpha (u - cx) + beta (v - cy) + gamma``: the
   ground-plane homography of a rectified rig is a horizontal shear, the "inverse perspective
   mapping" of Bertozzi & Broggi, "GOLD: a parallel real-time stereo vision system for generic
   obstacle and lane detection", IEEE Trans. Image Processing 7(1), 1998, Sec. II. Starting from
   the rig's nominal mount (:func:`mount_plane`), a plane sweep (below) over the patches of the
   bottom rows -- the surface the walker stands on -- gives each patch a sub-pixel disparity and
   the plane is fitted to them (IRLS, Huber-like weights), refitted on a narrower band, then
   grown up each patch column as long as the surface stays on the plane (so that the fit spans
   the whole near surface, up to its edge). With ``n`` the plane's unit normal and ``h`` the
   camera height, ``d = f B n . r / h`` for the ray ``r = ((u-cx)/f, (v-cy)/f, 1)``, so
   ``n ~ (alpha, beta, gamma / f)`` and ``h = B / |(alpha, beta, gamma / f)|``.

3. **Residual parallax** (:func:`parallax_heights`). The planes parallel to the ground at ``dh``
   below it have disparity ``d = s d_g`` with ``s = h / (h + dh)``: for a rectified pair the
   plane + parallax decomposition (Sawhney, "3D geometry from planar parallax", CVPR 1994: the
   residual parallax is proportional to height over the reference plane divided by depth) is a
   single scale. A plane sweep over these planes (Collins, "A space-sweep approach to true
   multi-image matching", CVPR 1996, swept along the ground normal as in Gallup, Frahm,
   Mordohai, Yang & Pollefeys, "Real-time plane-sweeping stereo with multiple sweeping
   directions", CVPR 2007, Sec. 3) warps the right image by each plane's homography, sums the
   zero-mean normalised cross-correlation over each patch (``patch_rows`` x ``band_px``, every
   ``step_v`` rows, columns every ``band_px / 2``) and refines the best plane with a parabola
   through its neighbours' scores. Hence

       dh = h (1 / s - 1)                                                                 (1)

   which needs only the baseline (through ``h``), not the focal length. The sweep interpolates
   the images (bicubic) rather than the matching cost over whole pixels, so there is no
   pixel-locking sawtooth; both images are first smoothed with a Gaussian of ``blur_sigma_px``
   (1 px), which makes a right image that was itself resampled (as the simulator's is) match the
   left equally well at every sub-pixel phase.

4. **Drops** (:func:`parallax_drops`). Along each column band the height profile ``dh(v)`` of
   (1) is searched, like the smoothed-step kind of :mod:`assistant.detect.drops`, for a row where
   the median height of the ``k`` samples above (far side) lies at least ``min_step_m`` below the
   median of the ``k`` samples below (near side), both sides flat (robust spread under
   ``flat_max_m``), the near side within ``max_near_m`` of the ground plane, neither side falling
   away like a ramp (each side's own fall, summed, at most half the difference: a 6 deg ramp
   seen at 4-5 m changes by 5-10 cm over ``k`` samples, as a step does), the difference the
   largest within ``k`` samples (non-maximum suppression). Candidates of adjacent bands within
   ``link_rows`` rows of each other are chained; a chain of at least ``min_bands`` bands is a
   drop edge, its image line fitted by least squares and its 3D end points the rays cut with the
   near side's plane (the ground plane moved by the near side's height). Its distance is the
   horizontal distance from the point below the camera to the edge's line; edges beyond
   ``max_distance_m`` (5 m) are not reported.

Everything is per frame and stateless; the detector reads no files.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.types import CameraModel, LineSegment3D


@dataclass(frozen=True)
class PairAlignment:
    """Correction of a stereo pair's vertical misalignment (pixels of the left image).

    Attributes
    ----------
    dy0_px : float
        Vertical shift of the right image relative to the left at the principal point row (px):
        a left pixel in row v is seen in row ``cy + (1 + mag) (v - cy) + dy0_px`` of the right.
    mag : float
        Relative magnification of the right image minus 1 (also applied along u).
    disparity_sign : int
        +1 when the "right" image shows the scene displaced to the right (x_r = x_l + d, a pair
        stored in reversed order), -1 for the usual x_r = x_l - d.
    pairs : int
        Number of pairs the estimate is the median of.
    """

    dy0_px: float = 0.0
    mag: float = 0.0
    disparity_sign: int = -1
    pairs: int = 0


@dataclass(frozen=True)
class GroundPlane:
    """The ground's disparity plane ``d = alpha (u - cx) + beta (v - cy) + gamma`` (px).

    Attributes
    ----------
    alpha, beta : float
        Disparity slopes (px per column, px per row).
    gamma : float
        Disparity at the principal point (px).
    rms_px : float
        Robust scale (1.4826 MAD) of the fit residuals (px).
    patches : int
        Patches used.
    """

    alpha: float
    beta: float
    gamma: float
    rms_px: float
    patches: int

    def disparity(self, u: np.ndarray, v: np.ndarray, camera: CameraModel) -> np.ndarray:
        """Ground disparity (px) at pixels (u, v)."""
        return self.alpha * (u - camera.cx) + self.beta * (v - camera.cy) + self.gamma

    def normal_and_height(self, camera: CameraModel) -> tuple[np.ndarray, float]:
        """Unit normal of the ground in the camera frame (pointing down, toward the ground) and
        the camera's height above it (m), from ``d = f B n . r / h``."""
        vec = np.array([self.alpha, self.beta, self.gamma / camera.fx], dtype=np.float64)
        nv = float(np.linalg.norm(vec))
        return vec / nv, camera.baseline_m / nv


@dataclass(frozen=True)
class ParallaxDrop:
    """One drop edge found by :func:`parallax_drops`.

    Attributes
    ----------
    uv0, uv1 : tuple of float
        Image end points (px) of the fitted line.
    points_uv : ndarray, shape (N, 2)
        The per-band detections (u, v) it was fitted to.
    drop_height_m : float
        Median over the bands of (near-side height - far-side height) (m, > 0).
    near_height_m : float
        Median height of the near side relative to the ground plane (m, + = below the ground).
    distance_m : float
        Horizontal distance (m, along the ground plane) from the point under the camera to the
        edge's line: how far ahead the step is.
    segment : LineSegment3D
        The edge in the camera frame (``kind="drop"``), end points on the near side's plane.
    """

    uv0: tuple[float, float]
    uv1: tuple[float, float]
    points_uv: np.ndarray
    drop_height_m: float
    near_height_m: float
    distance_m: float
    segment: LineSegment3D


@dataclass(frozen=True)
class ParallaxResult:
    """Per-frame output of :func:`detect_parallax_drops`.

    Attributes
    ----------
    plane : GroundPlane or None
        The ground plane (None when it could not be fitted: then there are no drops).
    rows, cols : ndarray
        Centre rows (n_rows,) and centre columns (n_bands,) of the parallax samples (px).
    height_m : ndarray, shape (n_rows, n_bands)
        Height below the ground plane of each sample (m, + = lower), NaN where unmatched.
    drops : list of ParallaxDrop
    """

    plane: GroundPlane | None
    rows: np.ndarray
    cols: np.ndarray
    height_m: np.ndarray
    drops: list[ParallaxDrop]


def _peak_offset(cm: np.ndarray, c0: np.ndarray, cp: np.ndarray) -> np.ndarray:
    """Sub-sample offset (-0.5..0.5) of a peak from its score and its two neighbours' (parabola
    through the three points)."""
    den = cm - 2.0 * c0 + cp
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (cm - cp) / den, 0.0)
    return np.clip(np.nan_to_num(off, nan=0.0), -0.5, 0.5)


def match_patches(left: np.ndarray, right: np.ndarray, tops: np.ndarray, lefts: np.ndarray,
                  ph: int, pw: int, dx_lo: np.ndarray, dx_hi: np.ndarray,
                  max_dy_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2D shift of each left patch in the right image by normalised cross-correlation.

    Parameters
    ----------
    left, right : ndarray, shape (H, W), float32
    tops, lefts : ndarray of int, shape (N,)
        Top-left corners of the ``ph`` x ``pw`` left patches.
    dx_lo, dx_hi : ndarray of int, shape (N,)
        Horizontal search range of each patch (px, ``x_right - x_left``).
    max_dy_px : int
        Vertical search range (px, both ways).

    Returns
    -------
    dx, dy : ndarray, shape (N,)
        Shift ``x_right - x_left``, ``y_right - y_left`` (px) of the best match, sub-pixel by a
        parabola through the scores of the neighbours along each axis (symmetric, so unbiased
        at a zero residual shift, where :func:`estimate_pair_alignment` iterates to); NaN where
        the search window leaves the image or the best match is on its border.
    score : ndarray, shape (N,)
        ZNCC of the best match (``cv2.matchTemplate``, ``TM_CCOEFF_NORMED``).
    """
    h, w = left.shape
    n = tops.size
    dx = np.full(n, np.nan)
    dy = np.full(n, np.nan)
    score = np.full(n, -1.0)
    for i in range(n):
        t, lft = int(tops[i]), int(lefts[i])
        r0, r1 = t - max_dy_px, t + ph + max_dy_px
        c0, c1 = lft + int(dx_lo[i]), lft + pw + int(dx_hi[i])
        if r0 < 0 or c0 < 0 or r1 > h or c1 > w:
            continue
        res = cv2.matchTemplate(right[r0:r1, c0:c1], left[t:t + ph, lft:lft + pw],
                                cv2.TM_CCOEFF_NORMED)
        _mn, mx, _lmn, (jx, jy) = cv2.minMaxLoc(res)
        if not (0 < jx < res.shape[1] - 1 and 0 < jy < res.shape[0] - 1):
            continue
        ox = _peak_offset(np.array(res[jy, jx - 1]), np.array(mx), np.array(res[jy, jx + 1]))
        oy = _peak_offset(np.array(res[jy - 1, jx]), np.array(mx), np.array(res[jy + 1, jx]))
        dx[i] = dx_lo[i] + jx + float(ox)
        dy[i] = -max_dy_px + jy + float(oy)
        score[i] = mx
    return dx, dy, score


def _patches(img: np.ndarray, tops: np.ndarray, lefts: np.ndarray, ph: int,
             pw: int) -> np.ndarray:
    """Stack of patches img[top:top+ph, left:left+pw] for every (top, left) pair (N, ph, pw)."""
    win = np.lib.stride_tricks.sliding_window_view(img, (ph, pw))
    return np.ascontiguousarray(win[tops, lefts], dtype=np.float32)


def _irls_fit(A: np.ndarray, y: np.ndarray, w0: np.ndarray,
              iters: int = 8) -> tuple[np.ndarray, float, np.ndarray]:
    """Robust least squares (weights w0 times Huber-like 1 / max(1, |e| / 2 sigma))."""
    w = w0.copy()
    sol = np.zeros(A.shape[1])
    sig = math.inf
    for _ in range(iters):
        sw = np.sqrt(w)
        sol, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        e = y - A @ sol
        sig = float(1.4826 * np.median(np.abs(e))) + 1e-6
        w = w0 / np.maximum(1.0, np.abs(e) / (2.0 * sig))
    return sol, sig, w


def estimate_pair_alignment(pairs: Iterable[tuple[np.ndarray, np.ndarray]], camera: CameraModel,
                            patch: tuple[int, int] = (32, 64), min_std: float = 8.0,
                            min_score: float = 0.7, max_disp_px: int = 32,
                            max_dy_px: int = 3, refine: int = 2) -> PairAlignment:
    """Vertical offset and relative magnification of a stereo rig, from its own images.

    Parameters
    ----------
    pairs : iterable of (left, right)
        8-bit or float gray images, shape (H, W) of ``camera``.
    camera : CameraModel
    patch : (rows, cols)
        Patch size (px); the patches tile the image.
    min_std, min_score, max_disp_px, max_dy_px
        A patch is used when its gray-level std is at least ``min_std`` and its best match
        (searched over +-``max_disp_px`` columns and +-``max_dy_px`` rows) has a ZNCC of at
        least ``min_score``.
    refine : int
        Rounds of re-estimation on the right image corrected by the estimate so far (searched
        over +-2 px around each patch's last shift), until the residual vertical shift is near
        zero, where the sub-pixel peak is unbiased.

    Returns
    -------
    PairAlignment
        Median over the pairs of the per-pair IRLS fit of ``dy = dy0 + mag (v - cy)``; the
        disparity sign is the sign of the median horizontal shift (majority over pairs).

    Raises
    ------
    ValueError
        When no pair has enough textured, matching patches (at least 20).
    """
    ph, pw = patch
    fits: list[tuple[float, float]] = []
    signs: list[float] = []
    for left, right in pairs:
        lf = np.asarray(left, np.float32)
        h, w = lf.shape
        tops, lefts = np.meshgrid(np.arange(max_dy_px + 2, h - ph - max_dy_px - 2, ph),
                                  np.arange(max_disp_px + 2, w - pw - max_disp_px - 2, pw),
                                  indexing="ij")
        tops, lefts = tops.ravel(), lefts.ravel()
        ok = _patches(lf, tops, lefts, ph, pw).std(axis=(1, 2)) >= min_std
        tops, lefts = tops[ok], lefts[ok]
        if tops.size < 20:
            continue
        v = tops + ph / 2 - 0.5 - camera.cy
        A = np.column_stack([np.ones(v.size), v])
        est = PairAlignment()
        lo = np.full(tops.size, -max_disp_px)
        hi = np.full(tops.size, max_disp_px)
        sign = 0.0
        for _ in range(refine + 1):
            rf = align_right(right, camera, est)
            dx, dy, sc = match_patches(lf, rf, tops, lefts, ph, pw, lo, hi, max_dy_px)
            good = np.isfinite(dx) & (sc >= min_score)
            if good.sum() < 20:
                break
            sign = float(np.median(np.sign(dx[good])))
            sol, _sig, _w = _irls_fit(A[good], dy[good], sc[good])
            est = PairAlignment(est.dy0_px + float(sol[0]), est.mag + float(sol[1]))
            c = np.round(np.nan_to_num(dx, nan=0.0)).astype(int)
            lo, hi = np.where(good, c - 2, lo), np.where(good, c + 2, hi)
        else:
            signs.append(sign)
            fits.append((est.dy0_px, est.mag))
    if not fits:
        raise ValueError("estimate_pair_alignment: no stereo pair had 20 textured, matching "
                         "patches; cannot measure the vertical misalignment")
    f = np.asarray(fits)
    return PairAlignment(dy0_px=float(np.median(f[:, 0])), mag=float(np.median(f[:, 1])),
                         disparity_sign=1 if sum(s > 0 for s in signs) > len(signs) / 2 else -1,
                         pairs=len(fits))


def align_right(right: np.ndarray, camera: CameraModel, al: PairAlignment) -> np.ndarray:
    """The right image resampled into the left's rows (float32): pixel (u, v) of the result is
    the right image at ``(cx + (1 + mag)(u - cx), cy + (1 + mag)(v - cy) + dy0)``."""
    h, w = right.shape
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    s = np.float32(1.0 + al.mag)
    mx = (np.float32(camera.cx) + s * (uu - np.float32(camera.cx))).astype(np.float32)
    my = (np.float32(camera.cy) + s * (vv - np.float32(camera.cy))
          + np.float32(al.dy0_px)).astype(np.float32)
    return cv2.remap(np.asarray(right, np.float32), mx, my, cv2.INTER_CUBIC,
                     borderMode=cv2.BORDER_REPLICATE)


def _zncc_sweep(left: np.ndarray, right_aligned: np.ndarray, camera: CameraModel,
                plane: GroundPlane, disparity_sign: int, scales: np.ndarray, tops: np.ndarray,
                lefts: np.ndarray, ph: int, pw: int) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    """Plane sweep over the ground-parallel planes ``d = s d_g`` (one per scale ``s``).

    For each plane the right image is warped by the plane's homography (for a rectified pair a
    horizontal shift by ``s d_g(u, v)``) and the zero-mean normalised cross-correlation with the
    left image is summed over each patch (integral images). The best plane of each patch is
    refined by a parabola through the scores of its two neighbours.

    Returns
    -------
    s_best : ndarray, shape (N,)
        Sub-plane scale of each patch (NaN when the best plane is the first or last).
    score : ndarray, shape (N,)
        ZNCC at the best plane.
    std : ndarray, shape (N,)
        Gray-level std of the left patch.
    """
    lf = np.asarray(left, np.float32)
    h, w = lf.shape
    r0 = int(tops.min())
    r1 = int(tops.max()) + ph
    sub = lf[r0:r1]
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(r0, r1, dtype=np.float32))
    dg = plane.disparity(uu, vv, camera).astype(np.float32)
    npx = float(ph * pw)
    t, lft = tops - r0, lefts

    def box(ii: np.ndarray) -> np.ndarray:
        return (ii[t + ph, lft + pw] - ii[t, lft + pw] - ii[t + ph, lft] + ii[t, lft])

    sl = box(cv2.integral(sub, sdepth=cv2.CV_64F))
    sll = box(cv2.integral(sub * sub, sdepth=cv2.CV_64F))
    var_l = np.maximum(sll / npx - (sl / npx) ** 2, 0.0)
    scores = np.empty((scales.size, tops.size))
    for i, sc in enumerate(scales):
        mx = (uu + np.float32(disparity_sign * sc) * dg).astype(np.float32)
        rw = cv2.remap(np.asarray(right_aligned, np.float32), mx, vv, cv2.INTER_CUBIC,
                       borderMode=cv2.BORDER_REPLICATE)
        sr = box(cv2.integral(rw, sdepth=cv2.CV_64F))
        srr = box(cv2.integral(rw * rw, sdepth=cv2.CV_64F))
        slr = box(cv2.integral(sub * rw, sdepth=cv2.CV_64F))
        var_r = np.maximum(srr / npx - (sr / npx) ** 2, 0.0)
        cov = slr / npx - sl * sr / (npx * npx)
        scores[i] = cov / np.sqrt(np.maximum(var_l * var_r, 1e-6))
    k = np.argmax(scores, axis=0)
    idx = np.arange(tops.size)
    kk = np.clip(k, 1, scales.size - 2)
    c0, c1, c2 = scores[kk - 1, idx], scores[kk, idx], scores[kk + 1, idx]
    den = c0 - 2.0 * c1 + c2
    off = np.where(den < 0, 0.5 * (c0 - c2) / np.where(den < 0, den, -1.0), 0.0)
    step = float(scales[1] - scales[0])
    s_best = scales[kk] + np.clip(off, -0.5, 0.5) * step
    s_best = np.where((k == 0) | (k == scales.size - 1), np.nan, s_best)
    return s_best, scores[k, idx], np.sqrt(var_l)


def mount_plane(camera: CameraModel, height_m: float, pitch_deg: float) -> GroundPlane:
    """The ground's disparity plane of a camera ``height_m`` above a level floor, pitched down by
    ``pitch_deg`` with no roll (the rig's nominal mount): alpha = 0, beta = B cos(p) / h,
    gamma = B f sin(p) / h."""
    p = math.radians(pitch_deg)
    b = camera.baseline_m / height_m
    return GroundPlane(0.0, b * math.cos(p), b * camera.fy * math.sin(p), math.nan, 0)


def fit_ground_plane(left: np.ndarray, right_aligned: np.ndarray, camera: CameraModel,
                     disparity_sign: int, prior: GroundPlane, rows: int = 64,
                     init_rows: int = 112, patch: tuple[int, int] = (16, 96),
                     min_zncc: float = 0.5, refine: int = 2, grow: int = 2,
                     grow_rows: int = 240, grow_tol_m: float = 0.03) -> GroundPlane | None:
    """The disparity plane of the surface in the bottom rows of the image.

    A wide sweep of the planes ``s d_prior`` (s in 0.6 .. 1.5) over the patches of the bottom
    ``init_rows`` rows gives each patch a disparity ``s d_prior``; a plane is fitted to them
    (IRLS), then refined ``refine`` times by a narrow sweep (s in 0.88 .. 1.12 around the
    current plane) over the bottom ``rows`` rows only (the initial band may reach past the edge
    of the surface the walker stands on), then grown upward over that surface (``grow``).

    Parameters
    ----------
    left, right_aligned : ndarray, shape (H, W)
        Left image and the right image after :func:`align_right`.
    camera : CameraModel
    disparity_sign : int
        See :class:`PairAlignment`.
    prior : GroundPlane
        Starting plane, e.g. :func:`mount_plane` of the rig's nominal mount.
    rows, init_rows : int
        Heights of the bottom bands (px) of the refined and of the initial fit.
    patch : (rows, cols)
        Patch size (px); patches every ``rows / 2`` rows and ``cols / 4`` columns.
    min_zncc : float
        Patches whose best ZNCC is lower are not used.
    refine : int
        Narrow sweep-and-refit rounds.
    grow, grow_rows, grow_tol_m
        Region-growing rounds over the bottom ``grow_rows`` rows: the plane is refitted on the
        patches reached from the bottom of each patch column while their height stays within
        ``grow_tol_m`` (m) of the plane, so that the fit spans the whole near surface up to its
        edge (a longer lever arm for the slope ``beta`` than the bottom band alone).

    Returns
    -------
    GroundPlane or None
        None when fewer than 12 patches matched or the fit is not a plane below the camera
        (``beta <= 0``: disparity must grow toward the bottom of the image).
    """
    ph, pw = patch
    h, w = np.asarray(left).shape
    plane = prior
    for it in range(refine + 1):
        r0 = max(0, h - (init_rows if it == 0 else rows))
        tops, lefts = np.meshgrid(np.arange(r0, h - ph + 1, max(ph // 2, 1)),
                                  np.arange(0, w - pw + 1, max(pw // 4, 1)), indexing="ij")
        tops, lefts = tops.ravel(), lefts.ravel()
        uc = lefts + pw / 2 - 0.5 - camera.cx
        vc = tops + ph / 2 - 0.5 - camera.cy
        A = np.column_stack([uc, vc, np.ones(uc.size)])
        scales = np.arange(0.6, 1.5001, 0.02) if it == 0 else np.arange(0.88, 1.1201, 0.01)
        s_best, score, _std = _zncc_sweep(left, right_aligned, camera, plane, disparity_sign,
                                          scales, tops, lefts, ph, pw)
        good = np.isfinite(s_best) & (score >= min_zncc)
        if good.sum() < 12:
            return None
        dref = s_best * (plane.alpha * uc + plane.beta * vc + plane.gamma)
        sol, sig, _w = _irls_fit(A[good], dref[good], score[good])
        if not sol[1] > 0:
            return None
        plane = GroundPlane(float(sol[0]), float(sol[1]), float(sol[2]), sig, int(good.sum()))
    for _ in range(grow):
        # region growing: up each column of patches from the bottom, as long as the surface
        # stays within grow_tol_m of the plane (two outliers in a row end the column: the edge
        # of the surface the walker stands on), then refit on all patches reached
        r0 = max(0, h - grow_rows)
        tops1 = np.arange(r0, h - ph + 1, max(ph // 2, 1))
        lefts1 = np.arange(0, w - pw + 1, max(pw // 4, 1))
        tops, lefts = np.meshgrid(tops1, lefts1, indexing="ij")
        tops, lefts = tops.ravel(), lefts.ravel()
        uc = lefts + pw / 2 - 0.5 - camera.cx
        vc = tops + ph / 2 - 0.5 - camera.cy
        A = np.column_stack([uc, vc, np.ones(uc.size)])
        s_best, score, _std = _zncc_sweep(left, right_aligned, camera, plane, disparity_sign,
                                          np.arange(0.88, 1.1201, 0.01), tops, lefts, ph, pw)
        _n, hgt = plane.normal_and_height(camera)
        with np.errstate(divide="ignore", invalid="ignore"):
            dh = hgt * (1.0 / s_best - 1.0)
        valid = np.isfinite(dh) & (score >= min_zncc)
        grid_dh = np.where(valid, dh, np.nan).reshape(tops1.size, lefts1.size)
        reach = np.zeros(grid_dh.shape, bool)
        for j in range(lefts1.size):
            bad = 0
            for i in range(tops1.size - 1, -1, -1):
                x = grid_dh[i, j]
                if not np.isfinite(x):
                    continue
                if abs(x) > grow_tol_m:
                    bad += 1
                    if bad >= 2:
                        break
                    continue
                bad = 0
                reach[i, j] = True
        good = reach.ravel()
        if good.sum() < 12:
            break
        dref = s_best * (plane.alpha * uc + plane.beta * vc + plane.gamma)
        sol, sig, _w = _irls_fit(A[good], dref[good], score[good])
        if not sol[1] > 0:
            break
        plane = GroundPlane(float(sol[0]), float(sol[1]), float(sol[2]), sig, int(good.sum()))
    return plane


def parallax_heights(left: np.ndarray, right_aligned: np.ndarray, camera: CameraModel,
                     plane: GroundPlane, disparity_sign: int, *, band_px: int = 96,
                     patch_rows: int = 16, step_v: int = 4, min_ground_disp_px: float = 2.0,
                     min_zncc: float = 0.5, min_std: float = 2.0,
                     scales: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """Height below the ground plane, eq. (1), on a grid of patches, by a plane sweep.

    The sweep runs over the ground-parallel planes ``d = s d_g`` (Collins, "A space-sweep
    approach to true multi-image matching", CVPR 1996, with the sweep direction along the
    ground normal as in Gallup et al., "Real-time plane-sweeping stereo with multiple sweeping
    directions", CVPR 2007, Sec. 3): each plane's homography warps the right image, the ZNCC is
    summed per patch, and the best plane, refined by a parabola, gives ``s``; eq. (1) is then
    ``dh = h (1 / s - 1)``.

    Parameters
    ----------
    left, right_aligned : ndarray, shape (H, W)
    camera : CameraModel
        Needs ``baseline_m`` (the height scale) and ``fx`` (the plane normal).
    plane : GroundPlane
    disparity_sign : int
    band_px : int
        Patch width (px); columns every ``band_px // 2``.
    patch_rows : int
        Patch height (px); rows every ``step_v``.
    min_ground_disp_px : float
        Rows whose ground disparity (at the image centre column) is below this are skipped (the
        ground there is too far, or above the horizon).
    min_zncc, min_std
        A sample is NaN when its best ZNCC is below ``min_zncc`` or its gray-level std below
        ``min_std``, or when the best plane is at either end of the sweep.
    scales : ndarray, optional
        The swept scales (default 0.55 .. 1.12 in steps of 0.015: from about 0.8 m below the
        ground to 0.1 m above it for a camera 1 m high).

    Returns
    -------
    rows : ndarray, shape (n_rows,)
        Centre row of each sample row (px).
    cols : ndarray, shape (n_bands,)
        Centre column of each band (px).
    height_m : ndarray, shape (n_rows, n_bands)
        Height of the matched surface below the ground plane (m; + = lower, - = higher).
    """
    h, w = np.asarray(left).shape
    ph, pw = patch_rows, band_px
    if scales is None:
        scales = np.arange(0.55, 1.1201, 0.015)
    vmin = camera.cy + (min_ground_disp_px - plane.gamma) / plane.beta
    top0 = int(np.clip(math.ceil(vmin - ph / 2), 0, h - ph))
    tops1 = np.arange(top0, h - ph + 1, step_v)
    lefts1 = np.arange(0, w - pw + 1, max(pw // 2, 1))
    rows = tops1 + ph / 2 - 0.5
    cols = lefts1 + pw / 2 - 0.5
    if tops1.size == 0:
        return rows, cols, np.full((0, lefts1.size), np.nan)
    tops, lefts = np.meshgrid(tops1, lefts1, indexing="ij")
    tops, lefts = tops.ravel(), lefts.ravel()
    s_best, score, std = _zncc_sweep(left, right_aligned, camera, plane, disparity_sign,
                                     np.asarray(scales, np.float64), tops, lefts, ph, pw)
    _n, hgt = plane.normal_and_height(camera)
    dgc = plane.disparity(lefts + pw / 2 - 0.5, tops + ph / 2 - 0.5, camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        dh = hgt * (1.0 / s_best - 1.0)
    ok = np.isfinite(s_best) & (score >= min_zncc) & (std >= min_std) & (dgc >= min_ground_disp_px)
    out = np.where(ok, dh, np.nan).reshape(tops1.size, lefts1.size)
    return rows, cols, out


def _band_steps(prof: np.ndarray, k: int, min_step_m: float, flat_max_m: float,
                max_near_m: float, max_trend: float = 0.5) -> list[tuple[int, float, float]]:
    """Drop candidates in one band's height profile (samples top -> bottom).

    Returns (index of the first near-side sample, drop height, near-side height) for every
    sample i where the median of prof[i-k:i] (far side) exceeds that of prof[i:i+k] (near) by
    at least ``min_step_m``, both sides' spread (1.4826 MAD) is under ``flat_max_m``, the near
    side is within ``max_near_m`` of the ground plane, at least k - 1 samples of each side are
    valid, the sides do not themselves fall away like a ramp (the fall of each side from its
    inner to its outer pair of samples -- the sample next to the edge, often a mixed patch,
    left out -- summed over both sides is at most ``max_trend`` times the difference; needs
    k >= 4) and the difference is the largest within ±k samples."""
    n = prof.size
    diff = np.full(n, -np.inf)
    near = np.full(n, np.nan)
    for i in range(k, n - k + 1):
        far_s = prof[i - k:i]
        near_s = prof[i:i + k]
        far_s = far_s[np.isfinite(far_s)]
        near_s = near_s[np.isfinite(near_s)]
        if far_s.size < k - 1 or near_s.size < k - 1:
            continue
        mf, mn = float(np.median(far_s)), float(np.median(near_s))
        sf = 1.4826 * float(np.median(np.abs(far_s - mf)))
        sn = 1.4826 * float(np.median(np.abs(near_s - mn)))
        if sf > flat_max_m or sn > flat_max_m or abs(mn) > max_near_m:
            continue
        if k >= 4:
            with np.errstate(all="ignore"):
                t_far = np.nanmedian(prof[i - k:i - k + 2]) - np.nanmedian(prof[i - 3:i - 1])
                t_near = np.nanmedian(prof[i + 1:i + 3]) - np.nanmedian(prof[i + k - 2:i + k])
            fall = max(float(np.nan_to_num(t_far)), 0.0) + max(float(np.nan_to_num(t_near)), 0.0)
            if fall > max_trend * (mf - mn):
                continue
        diff[i] = mf - mn
        near[i] = mn
    out = []
    for i in range(n):
        if diff[i] >= min_step_m and diff[i] >= diff[max(0, i - k):i + k + 1].max():
            out.append((i, float(diff[i]), float(near[i])))
    return out


def parallax_drops(rows: np.ndarray, cols: np.ndarray, height_m: np.ndarray,
                   plane: GroundPlane, camera: CameraModel, *, k: int = 5,
                   min_step_m: float = 0.05, flat_max_m: float = 0.05, max_near_m: float = 0.12,
                   link_rows: float = 16.0, min_bands: int = 4,
                   max_distance_m: float = 5.0) -> list[ParallaxDrop]:
    """Drop edges in a grid of heights below the ground (see the module docstring, step 4).

    Parameters
    ----------
    rows, cols, height_m
        From :func:`parallax_heights`.
    plane : GroundPlane
    camera : CameraModel
    k : int
        Samples on each side of a step.
    min_step_m : float
        Smallest drop (m).
    flat_max_m : float
        Largest robust spread of the heights on either side (m).
    max_near_m : float
        The near side lies within this of the ground plane (m): the edge of the surface the
        walker stands on (the first step down), not a crease further along a ramp or the later
        nosings of a flight (those the depth-based detector of :mod:`assistant.detect.drops`
        reports).
    link_rows : float
        Candidates of adjacent bands at most this many rows apart are chained (px).
    min_bands : int
        Bands a drop edge spans at least.
    max_distance_m : float
        Working range: edges farther than this (m, horizontal) are not reported. The height
        noise of (1) grows as h / d_g, i.e. with the distance, and at 5-9 m a 0.2-0.3 px
        matching error on a textured floor already reads as a 5-10 cm step.

    Returns
    -------
    list of ParallaxDrop
        Nearest first (largest image row at the middle).
    """
    nb = cols.size
    cands: list[list[tuple[float, float, float]]] = []
    for j in range(nb):
        lst = _band_steps(height_m[:, j], k, min_step_m, flat_max_m, max_near_m)
        # the edge lies between the last far and the first near sample
        cands.append([(float(0.5 * (rows[i - 1] + rows[i])), dd, nh) for i, dd, nh in lst])
    used = [np.zeros(len(c), bool) for c in cands]
    chains: list[list[tuple[float, float, float, float]]] = []
    for j in range(nb):
        for a, (v, dd, nh) in enumerate(cands[j]):
            if used[j][a]:
                continue
            used[j][a] = True
            chain = [(float(cols[j]), v, dd, nh)]
            jj, vv = j, v
            while jj + 1 < nb:
                best, bi = link_rows + 1, -1
                for b, (v2, _d2, _n2) in enumerate(cands[jj + 1]):
                    if not used[jj + 1][b] and abs(v2 - vv) < best:
                        best, bi = abs(v2 - vv), b
                if bi < 0 or best > link_rows:
                    break
                used[jj + 1][bi] = True
                jj += 1
                vv, d2, n2 = cands[jj][bi]
                chain.append((float(cols[jj]), vv, d2, n2))
            if len(chain) >= min_bands:
                chains.append(chain)
    n_vec, hgt = plane.normal_and_height(camera)
    out = []
    for ch in chains:
        c = np.asarray(ch)
        uv = c[:, :2]
        A = np.column_stack([uv[:, 0], np.ones(len(uv))])
        (m, b), *_ = np.linalg.lstsq(A, uv[:, 1], rcond=None)
        u0, u1 = float(uv[0, 0]), float(uv[-1, 0])
        uv0, uv1 = (u0, float(m * u0 + b)), (u1, float(m * u1 + b))
        near_h = float(np.median(c[:, 3]))
        pts = []
        for uu_, vv_ in (uv0, uv1):
            r = np.array([(uu_ - camera.cx) / camera.fx, (vv_ - camera.cy) / camera.fy, 1.0])
            den = float(n_vec @ r)
            t = (hgt + near_h) / den if den > 1e-6 else math.nan
            pts.append(r * t)
        drop_h = float(np.median(c[:, 2]))
        dist = _ground_distance(pts[0], pts[1], n_vec)
        if not dist <= max_distance_m:
            continue
        seg = LineSegment3D(p0=pts[0], p1=pts[1], kind="drop", frame="camera",
                            support=len(ch), residual=float(np.std(uv[:, 1] - (m * uv[:, 0] + b))),
                            height_m=-near_h, uv0=uv0, uv1=uv1, drop_height_m=drop_h)
        out.append(ParallaxDrop(uv0, uv1, uv, drop_h, near_h, dist, seg))
    out.sort(key=lambda q: -0.5 * (q.uv0[1] + q.uv1[1]))
    return out


def local_contrast_normalise(img: np.ndarray, sigma_px: float, eps: float = 2.0) -> np.ndarray:
    """``(I - G*I) / sqrt(G*(I - G*I)^2 + eps^2)`` with G a Gaussian of ``sigma_px``: every
    pixel's texture gets about unit contrast, so that in a patch straddling a bright, contrasty
    surface and a dark, flat one (pavement and road) the NCC is not decided by the contrasty
    part alone, which would move the measured edge toward the other side (Pinto, Cox & DiCarlo,
    "Why is real-world visual object recognition hard?", PLoS Comput. Biol. 2008, the local
    normalisation stage; float32 out)."""
    f = np.asarray(img, np.float32)
    m = cv2.GaussianBlur(f, (0, 0), sigma_px)
    d = f - m
    v = cv2.GaussianBlur(d * d, (0, 0), sigma_px)
    return (d / np.sqrt(v + np.float32(eps * eps))).astype(np.float32)


def _ground_distance(p0: np.ndarray, p1: np.ndarray, n: np.ndarray) -> float:
    """Distance (m) from the camera's vertical (the line through the origin along ``n``) to
    the line p0-p1, both projected on the plane normal to ``n``."""
    a = p0 - (p0 @ n) * n
    b = p1 - (p1 @ n) * n
    d = b - a
    dd = float(d @ d)
    if not dd > 0:
        return float(np.linalg.norm(a))
    t = -float(a @ d) / dd
    return float(np.linalg.norm(a + t * d))


def detect_parallax_drops(left: np.ndarray, right: np.ndarray, camera: CameraModel,
                          alignment: PairAlignment, prior: GroundPlane,
                          blur_sigma_px: float = 1.0, lcn_sigma_px: float = 4.0,
                          **drop_kw: float) -> ParallaxResult:
    """Drop edges of one stereo pair by ground-plane parallax (steps 2-4 of the module
    docstring).

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The pair as stored (gray).
    camera : CameraModel
        Assumed intrinsics and baseline (heights scale with ``baseline_m``; 3D points with
        ``fx`` too).
    alignment : PairAlignment
        From :func:`estimate_pair_alignment` (once per rig or sequence).
    prior : GroundPlane
        Starting ground plane (:func:`mount_plane` of the rig's nominal mount).
    blur_sigma_px : float
        Gaussian pre-filter of both images (px; 0 = none).
    lcn_sigma_px : float
        Scale of the local contrast normalisation of both images (px; 0 = none), see
        :func:`local_contrast_normalise`.
    **drop_kw
        Passed to :func:`parallax_drops`.

    Returns
    -------
    ParallaxResult
    """
    if left.shape != (camera.height, camera.width) or right.shape != left.shape:
        raise ValueError(f"detect_parallax_drops: images {left.shape} / {right.shape}, camera "
                         f"expects {(camera.height, camera.width)}")
    if camera.baseline_m <= 0:
        raise ValueError("detect_parallax_drops: the camera needs a stereo baseline > 0")
    ra = align_right(right, camera, alignment)
    lf = np.asarray(left, np.float32)
    if blur_sigma_px > 0:
        lf = cv2.GaussianBlur(lf, (0, 0), blur_sigma_px)
        ra = cv2.GaussianBlur(ra, (0, 0), blur_sigma_px)
    if lcn_sigma_px > 0:
        lf = local_contrast_normalise(lf, lcn_sigma_px)
        ra = local_contrast_normalise(ra, lcn_sigma_px)
    left = lf
    plane = fit_ground_plane(left, ra, camera, alignment.disparity_sign, prior)
    if plane is None:
        return ParallaxResult(None, np.zeros(0), np.zeros(0), np.zeros((0, 0)), [])
    # texture test on the images as matched: gray levels, or about unit contrast after the LCN
    rows, cols, hgt = parallax_heights(left, ra, camera, plane, alignment.disparity_sign,
                                       min_std=0.3 if lcn_sigma_px > 0 else 2.0)
    drops = parallax_drops(rows, cols, hgt, plane, camera, **drop_kw)  # type: ignore[arg-type]
    return ParallaxResult(plane, rows, cols, hgt, drops)
