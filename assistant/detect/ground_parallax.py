"""Drop edges from the stereo pair itself: ground-plane parallax with sub-pixel phase correlation.

For a low-baseline, uncalibrated stereo camera (the DUO MLX of SurDis: 30 mm baseline, a kerb
1.3 m ahead is ~1 px of disparity change) a block matcher's integer-locked disparity cannot show
a 10 cm drop. The method here measures the drop directly as *planar parallax*:

1. **Vertical self-calibration** (:func:`estimate_pair_alignment`). For a rectified pair the
   vertical disparity of every point is zero whatever its depth, so any vertical shift between the
   images is a rig error. Phase correlation (Kuglin & Hines, "The phase correlation image
   alignment method", IEEE Conf. Cybernetics and Society 1975) of a grid of textured patches gives
   (dx, dy) per patch; an iteratively reweighted least-squares fit of
   ``dy = dy0 + m (v - cy)`` (a vertical offset and a relative magnification ``m`` of the two
   lenses) and the median over a sequence of pairs are the correction. The same magnification is
   assumed horizontally (an isotropic focal-length mismatch). The sign of the horizontal shifts
   says which image is really the left one (``disparity_sign``).

2. **Ground-plane homography** (:func:`fit_ground_plane`). For a rectified pair the disparity of a
   plane is affine in the pixel, ``d = alpha (u - cx) + beta (v - cy) + gamma`` (the ground-plane
   homography of a rectified rig is a horizontal shear: the "inverse perspective mapping" of
   Bertozzi & Broggi, "GOLD: a parallel real-time stereo vision system for generic obstacle and
   lane detection", IEEE Trans. Image Processing 7(1), 1998, Sec. II-B). It is fitted (IRLS,
   Huber-like weights) to the phase-correlation disparities of patches in the bottom rows of the
   image, which show the surface the walker stands on. With ``n`` the plane's unit normal and
   ``h`` the camera height, ``d = f B n . r / h`` for the ray ``r = ((u-cx)/f, (v-cy)/f, 1)``,
   so ``n ~ (alpha, beta, gamma / f)`` and ``h = B / |(alpha, beta, gamma / f)|``.

3. **Residual parallax** (:func:`parallax_heights`). The right image is warped by the ground
   homography, so the ground has zero residual disparity and any other surface a residual
   ``delta`` -- the plane + parallax decomposition (Sawhney, "3D geometry from planar parallax",
   CVPR 1994, eq. 5: the residual is proportional to the point's height over the reference plane
   divided by its depth). For a rectified pair and a surface parallel to the ground at ``dh``
   below it, ``d = d_g h / (h + dh)``, hence

       dh = h (d_g / (d_g + delta) - 1)                                                   (1)

   which needs only the baseline (through ``h``): no focal length. ``delta`` is measured per patch
   (``patch_rows`` x ``band_px``, every ``step_v`` rows, columns every ``band_px / 2``) by phase
   correlation of the warped pair, with the sub-pixel peak of Foroosh, Zerubia & Berthod,
   "Extension of phase correlation to subpixel registration", IEEE Trans. Image Processing 11(3),
   2002, eq. 10 (``dx = C(1) / (C(1) + C(0))`` toward the larger neighbour): the peak is
   interpolated on the correlation surface, not on integer disparities, so there is no
   pixel-locking sawtooth.

4. **Drops** (:func:`parallax_drops`). Along each column band the height profile ``dh(v)`` of
   (1) is searched, like the smoothed-step kind of :mod:`assistant.detect.drops`, for a row where
   the mean height of the ``k`` samples above (far side) lies at least ``min_step_m`` below the
   mean of the ``k`` samples below (near side), both sides flat (spread under ``flat_max_m``), the
   difference the largest within ``k`` samples (non-maximum suppression). Candidates of adjacent
   bands within ``link_rows`` rows of each other are chained; a chain of at least ``min_bands``
   bands is a drop edge, its image line fitted by least squares and its 3D end points the rays
   cut with the near side's plane (the ground plane raised or lowered by the near side's height).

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


def phase_correlate_batch(a: np.ndarray, b: np.ndarray,
                          eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel shifts of a batch of patch pairs by phase correlation.

    Parameters
    ----------
    a, b : ndarray, shape (N, h, w), float32
        Patches of the reference and of the moving image (already windowed).
    eps : float
        Regulariser of the cross-power spectrum normalisation.

    Returns
    -------
    dx, dy : ndarray, shape (N,)
        Shift of ``b`` relative to ``a`` (px): b(x) ~ a(x - (dx, dy)), i.e. ``cv2.phaseCorrelate``
        's convention. Sub-pixel by Foroosh et al. 2002, eq. 10, along each axis.
    peak : ndarray, shape (N,)
        Height of the correlation peak (0..1; about 1 for a pure translation).
    """
    n, h, w = a.shape
    fa = np.fft.rfft2(a)
    fb = np.fft.rfft2(b)
    cp = fb * np.conj(fa)
    cp /= np.abs(cp) + eps
    c = np.fft.irfft2(cp, s=(h, w))
    flat = c.reshape(n, -1)
    k = np.argmax(flat, axis=1)
    ky, kx = np.divmod(k, w)
    idx = np.arange(n)
    c0 = flat[idx, k]

    def sub(axis_len: int, kk: np.ndarray, get: callable) -> np.ndarray:  # type: ignore[valid-type]
        cp1 = get((kk + 1) % axis_len)
        cm1 = get((kk - 1) % axis_len)
        use_p = cp1 >= cm1
        c1 = np.where(use_p, cp1, cm1)
        c1 = np.maximum(c1, 0.0)
        frac = c1 / np.maximum(c1 + c0, 1e-12)
        return np.where(use_p, frac, -frac)

    fx = sub(w, kx, lambda q: c[idx, ky, q])
    fy = sub(h, ky, lambda q: c[idx, q, kx])
    dx = np.where(kx > w // 2, kx - w, kx) + fx
    dy = np.where(ky > h // 2, ky - h, ky) + fy
    return dx.astype(np.float64), dy.astype(np.float64), c0.astype(np.float64)


def _patches(img: np.ndarray, tops: np.ndarray, lefts: np.ndarray, ph: int,
             pw: int) -> np.ndarray:
    """Stack of patches img[top:top+ph, left:left+pw] for every (top, left) pair (N, ph, pw)."""
    win = np.lib.stride_tricks.sliding_window_view(img, (ph, pw))
    return np.ascontiguousarray(win[tops, lefts], dtype=np.float32)


def _hann(ph: int, pw: int) -> np.ndarray:
    return cv2.createHanningWindow((pw, ph), cv2.CV_32F)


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
                            patch: tuple[int, int] = (48, 96), min_std: float = 8.0,
                            min_peak: float = 0.3, max_disp_px: float = 40.0) -> PairAlignment:
    """Vertical offset and relative magnification of a stereo rig, from its own images.

    Parameters
    ----------
    pairs : iterable of (left, right)
        8-bit or float gray images, shape (H, W) of ``camera``.
    camera : CameraModel
    patch : (rows, cols)
        Phase-correlation patch size (px); the grid steps by half a patch.
    min_std, min_peak, max_disp_px
        A patch is used when its gray-level std is at least ``min_std``, its correlation peak at
        least ``min_peak`` and its horizontal shift within ``max_disp_px``.

    Returns
    -------
    PairAlignment
        Median over the pairs of the per-pair IRLS fit of ``dy = dy0 + mag (v - cy)``; the
        disparity sign is the sign of the median horizontal shift (majority over pairs).

    Raises
    ------
    ValueError
        When no pair has enough textured patches (at least 20).
    """
    ph, pw = patch
    hann = _hann(ph, pw)
    fits: list[tuple[float, float]] = []
    signs: list[float] = []
    for left, right in pairs:
        lf = np.asarray(left, np.float32)
        rf = np.asarray(right, np.float32)
        h, w = lf.shape
        tops, lefts = np.meshgrid(np.arange(0, h - ph + 1, ph // 2),
                                  np.arange(0, w - pw + 1, pw // 2), indexing="ij")
        tops, lefts = tops.ravel(), lefts.ravel()
        pa = _patches(lf, tops, lefts, ph, pw)
        pb = _patches(rf, tops, lefts, ph, pw)
        ok = pa.std(axis=(1, 2)) >= min_std
        pa, pb, tops, lefts = pa[ok], pb[ok], tops[ok], lefts[ok]
        if len(pa) < 20:
            continue
        pa = (pa - pa.mean(axis=(1, 2), keepdims=True)) * hann
        pb = (pb - pb.mean(axis=(1, 2), keepdims=True)) * hann
        dx, dy, pk = phase_correlate_batch(pa, pb)
        good = (pk >= min_peak) & (np.abs(dx) <= max_disp_px) & (dx != 0)
        if good.sum() < 20:
            continue
        signs.append(float(np.median(np.sign(dx[good]))))
        v = tops[good] + ph / 2 - 0.5 - camera.cy
        A = np.column_stack([np.ones(v.size), v])
        sol, _sig, _w = _irls_fit(A, dy[good], pk[good])
        fits.append((float(sol[0]), float(sol[1])))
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
                     min_zncc: float = 0.5, refine: int = 2) -> GroundPlane | None:
    """The disparity plane of the surface in the bottom rows of the image.

    A wide sweep of the planes ``s d_prior`` (s in 0.6 .. 1.5) over the patches of the bottom
    ``init_rows`` rows gives each patch a disparity ``s d_prior``; a plane is fitted to them
    (IRLS), then refined ``refine`` times by a narrow sweep (s in 0.88 .. 1.12 around the
    current plane) over the bottom ``rows`` rows only (the initial band may reach past the edge
    of the surface the walker stands on).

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
                max_near_m: float) -> list[tuple[int, float, float]]:
    """Drop candidates in one band's height profile (samples top -> bottom).

    Returns (index of the first near-side sample, drop height, near-side height) for every
    sample i where the median of prof[i-k:i] (far side) exceeds that of prof[i:i+k] (near) by
    at least ``min_step_m``, both sides' spread (1.4826 MAD) is under ``flat_max_m``, the near
    side is within ``max_near_m`` of the ground plane, at least k - 1 samples of each side are
    valid and the difference is the largest within ±k samples."""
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
        diff[i] = mf - mn
        near[i] = mn
    out = []
    for i in range(n):
        if diff[i] >= min_step_m and diff[i] >= diff[max(0, i - k):i + k + 1].max():
            out.append((i, float(diff[i]), float(near[i])))
    return out


def parallax_drops(rows: np.ndarray, cols: np.ndarray, height_m: np.ndarray,
                   plane: GroundPlane, camera: CameraModel, *, k: int = 5,
                   min_step_m: float = 0.05, flat_max_m: float = 0.05, max_near_m: float = 0.5,
                   link_rows: float = 16.0, min_bands: int = 3) -> list[ParallaxDrop]:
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
        The near side lies within this of the ground plane (m).
    link_rows : float
        Candidates of adjacent bands at most this many rows apart are chained (px).
    min_bands : int
        Bands a drop edge spans at least.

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
        seg = LineSegment3D(p0=pts[0], p1=pts[1], kind="drop", frame="camera",
                            support=len(ch), residual=float(np.std(uv[:, 1] - (m * uv[:, 0] + b))),
                            height_m=-near_h, uv0=uv0, uv1=uv1, drop_height_m=drop_h)
        out.append(ParallaxDrop(uv0, uv1, uv, drop_h, near_h,
                                _ground_distance(pts[0], pts[1], n_vec), seg))
    out.sort(key=lambda q: -0.5 * (q.uv0[1] + q.uv1[1]))
    return out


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
    plane = fit_ground_plane(left, ra, camera, alignment.disparity_sign, prior)
    if plane is None:
        return ParallaxResult(None, np.zeros(0), np.zeros(0), np.zeros((0, 0)), [])
    rows, cols, hgt = parallax_heights(left, ra, camera, plane, alignment.disparity_sign)
    drops = parallax_drops(rows, cols, hgt, plane, camera, **drop_kw)  # type: ignore[arg-type]
    return ParallaxResult(plane, rows, cols, hgt, drops)
