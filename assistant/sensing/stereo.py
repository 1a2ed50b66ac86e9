"""Host stereo matching on a rectified pair: semi-global matching (OpenCV's StereoSGBM) and
local block matching (OpenCV's StereoBM).

Semi-global matching (Hirschmueller 2008, "Stereo processing by semiglobal matching and mutual
information", IEEE TPAMI 30(2)): a per-pixel matching cost (here Birchfield-Tomasi on a block,
OpenCV's variant) is aggregated along 8 (``MODE_HH``) or 5 directions with the smoothness
penalties P1 (disparity change of 1) and P2 (larger jumps), Eq. 11-13; sub-pixel disparity by a
parabola fit, a left-right consistency check (Sec. 3.5 "disp12MaxDiff") and speckle filtering
(Sec. 3.4.1) remove mismatches. Depth from disparity is the rectified-pair relation
``Z = f B / d`` (Hartley and Zisserman, *Multiple View Geometry*, 2nd ed., Sec. 11.6).

Block matching (Konolige 1997, "Small vision systems: hardware and implementation", Proc. 8th
Int. Symp. on Robotics Research, Sec. 3 "Area correlation"): the images are normalised by a
prefilter (x-Sobel or normalised response), the sum of absolute differences over a square window
is minimised along the epipolar line, and a match is rejected when the window has too little
texture (Sec. 3.2 "interest operator"), when the best cost is not unique, or when the
left-right check fails (Sec. 3.3); sub-pixel disparity by fitting a parabola through the three
costs around the minimum. Scharstein and Szeliski (2002, "A taxonomy and evaluation of dense
two-frame stereo correspondence algorithms", IJCV 47, Sec. 5.2) describe the trade-off measured
here: SGM's smoothness term fills weakly textured areas, but OpenCV's SGBM sub-pixel estimate is
pulled towards integer disparities ("pixel locking", Shimizu and Okutomi 2005), which on a
walked floor turns a smooth ground plane into terraces that look like step edges; the local SAD
parabola is not biased that way (``benchmarks/bench_stereo.py`` measures both against the
simulator's exact depth).

Sub-pixel refinement (:func:`refine_disparity_lk`): the pixel locking of SGBM is removed by a
Gauss-Newton step of the brightness-constancy model along the epipolar line, the 1-D case of
Lucas and Kanade (1981, "An iterative image registration technique with an application to stereo
vision", Proc. IJCAI, Sec. 3, eq. for h in one dimension): with ``R_w(x) = R(x - d(x))`` the
right image warped by the current disparity and ``g`` its x-gradient there, the disparity error
of a window W is ``e = sum_W (R_w - L) g / sum_W g^2``. Shimizu and Okutomi (2005, "Sub-pixel
estimation error cancellation on area-based matching", IJCV 63(3), Sec. 2) show that the bias of
estimating the sub-pixel offset from costs sampled at integer disparities is what produces
locking; the gradient step uses the image itself between the integer samples and has no such
bias to first order.
"""

from __future__ import annotations

import cv2
import numpy as np

from assistant.types import CameraModel


def num_disparities(camera: CameraModel, min_depth_m: float, max_disparities: int) -> int:
    """OpenCV ``numDisparities`` for searching down to ``min_depth_m``: ``f B / min_depth_m``
    rounded up to a multiple of 16 (at least 16), capped at ``max_disparities`` (itself rounded
    down to a multiple of 16). Raises ValueError for a camera without a baseline."""
    if camera.baseline_m <= 0:
        raise ValueError("camera.baseline_m must be > 0 for stereo matching")
    max_d = camera.fx * camera.baseline_m / max(min_depth_m, 1e-3)
    return min(max(int(np.ceil(max_d / 16.0)) * 16, 16), max(16, max_disparities // 16 * 16))


class _OpenCvMatcher:
    """What the two matchers share: an OpenCV matcher object and its fixed-point output."""

    matcher: cv2.StereoMatcher

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity of the left image (px, float32 H x W, NaN invalid)."""
        if left.shape != right.shape or left.ndim != 2:
            raise ValueError(f"left {left.shape} and right {right.shape} must be equal 2-D "
                             "gray images")
        raw = self.matcher.compute(np.ascontiguousarray(left, dtype=np.uint8),
                                   np.ascontiguousarray(right, dtype=np.uint8))
        disp = raw.astype(np.float32) / np.float32(16.0)  # 4 fractional bits
        disp[raw <= 0] = np.nan
        return disp


class SgbmMatcher(_OpenCvMatcher):
    """An OpenCV ``StereoSGBM`` matcher for one rectified camera, built once and reused per frame.

    Parameters
    ----------
    camera : CameraModel
        The rectified left camera; ``fx`` and ``baseline_m`` (> 0) set the disparity range.
    min_depth_m : float
        Nearest depth to search: ``numDisparities = f B / min_depth_m``, rounded up to a multiple
        of 16 and capped at ``max_disparities``.
    block_size : int
        Matching block side (odd, px); P1 = 8 b^2 and P2 = 32 b^2 (Eq. 11-13).
    uniqueness, speckle_window, speckle_range : int
        OpenCV's filters (Hirschmueller 2008, Sec. 3.4-3.5); ``speckle_range`` in OpenCV's units.
    mode : int
        OpenCV aggregation mode (``cv2.STEREO_SGBM_MODE_*``).
    max_disparities : int
        Upper bound on ``numDisparities``.
    refine_window : int
        Window side (odd, px) of the Lucas-Kanade sub-pixel refinement that removes SGBM's pixel
        locking (:func:`refine_disparity_lk`); 0 (default) returns OpenCV's disparity as it is.
    refine_iterations : int
        Gauss-Newton iterations of that refinement.
    """

    def __init__(self, camera: CameraModel, *, min_depth_m: float = 0.35, block_size: int = 5,
                 uniqueness: int = 10, speckle_window: int = 100, speckle_range: int = 32,
                 mode: int = cv2.STEREO_SGBM_MODE_SGBM, max_disparities: int = 4096,
                 refine_window: int = 0, refine_iterations: int = 1) -> None:
        num = num_disparities(camera, min_depth_m, max_disparities)
        bs = block_size
        self.camera = camera
        if refine_window and refine_window % 2 == 0:
            raise ValueError(f"refine_window must be 0 or odd, got {refine_window}")
        self.refine_window = refine_window
        self.refine_iterations = refine_iterations
        self.matcher = cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=num, blockSize=bs, P1=8 * bs * bs, P2=32 * bs * bs,
            disp12MaxDiff=1, uniquenessRatio=uniqueness, speckleWindowSize=speckle_window,
            speckleRange=speckle_range, mode=mode)

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity of the left image (px, float32 H x W, NaN invalid), refined to sub-pixel
        by :func:`refine_disparity_lk` when ``refine_window`` > 0."""
        disp = super().disparity(left, right)
        if self.refine_window:
            disp = refine_disparity_lk(left, right, disp, window=self.refine_window,
                                       iterations=self.refine_iterations)
        return disp


class BlockMatcher(_OpenCvMatcher):
    """An OpenCV ``StereoBM`` block matcher (Konolige 1997) for one rectified camera, built once.

    Parameters
    ----------
    camera : CameraModel
        The rectified left camera; ``fx`` and ``baseline_m`` (> 0) set the disparity range.
    min_depth_m : float
        Nearest depth to search: ``numDisparities = f B / min_depth_m`` rounded up to a multiple of
        16, capped at ``max_disparities``.
    block_size : int
        SAD window side (odd, 5..255 px).
    uniqueness : int
        Percent margin by which the best SAD must beat the second best (Konolige 1997, Sec. 3.3).
    texture_threshold : int
        Minimum sum of prefiltered absolute gradient in the window (Konolige 1997, Sec. 3.2).
    speckle_window, speckle_range : int
        Speckle filter: connected regions smaller than ``speckle_window`` px whose disparity varies
        by at most ``speckle_range`` px are removed (as in :class:`SgbmMatcher`).
    max_disparities : int
        Upper bound on ``numDisparities``.
    """

    def __init__(self, camera: CameraModel, *, min_depth_m: float = 0.35, block_size: int = 15,
                 uniqueness: int = 10, texture_threshold: int = 10, speckle_window: int = 50,
                 speckle_range: int = 2, max_disparities: int = 256) -> None:
        if block_size % 2 == 0 or not 5 <= block_size <= 255:
            raise ValueError(f"block_size must be odd and in 5..255, got {block_size}")
        num = num_disparities(camera, min_depth_m, max_disparities)
        self.camera = camera
        m = cv2.StereoBM_create(numDisparities=num, blockSize=block_size)
        m.setUniquenessRatio(uniqueness)
        m.setTextureThreshold(texture_threshold)
        m.setSpeckleWindowSize(speckle_window)
        m.setSpeckleRange(speckle_range)
        m.setDisp12MaxDiff(1)
        self.matcher = m


def disparity_sgbm(left: np.ndarray, right: np.ndarray, camera: CameraModel, *,
                   min_depth_m: float = 0.35, block_size: int = 5, uniqueness: int = 10,
                   speckle_window: int = 100, speckle_range_px: int = 2,
                   full_dp: bool = False) -> np.ndarray:
    """Disparity of the left image (px, float32 H x W, NaN invalid) by SGBM, one pair.

    Parameters
    ----------
    left, right : uint8 (H, W) rectified gray images.
    camera : the rectified left camera (``fx`` and ``baseline_m`` set the disparity range).
    min_depth_m : nearest depth to search (see :class:`SgbmMatcher`).
    block_size : matching block side (odd, px).
    uniqueness, speckle_window, speckle_range_px : OpenCV's filters (Hirschmueller 2008,
        Sec. 3.4-3.5).
    full_dp : 8-path aggregation (slower) instead of 5 paths.
    """
    if left.shape != right.shape or left.ndim != 2:
        raise ValueError(f"left {left.shape} and right {right.shape} must be equal 2-D gray images")
    return SgbmMatcher(
        camera, min_depth_m=min_depth_m, block_size=block_size, uniqueness=uniqueness,
        speckle_window=speckle_window, speckle_range=speckle_range_px * 16,
        mode=cv2.STEREO_SGBM_MODE_HH if full_dp else cv2.STEREO_SGBM_MODE_SGBM,
    ).disparity(left, right)


def refine_disparity_lk(left: np.ndarray, right: np.ndarray, disparity_px: np.ndarray, *,
                        window: int = 5, iterations: int = 2, max_step_px: float = 1.0,
                        min_gradient: float = 2.0) -> np.ndarray:
    """Sub-pixel disparity refined by Lucas-Kanade steps along the epipolar line (Lucas and
    Kanade 1981, Sec. 3; see the module docstring), removing the pixel locking of SGBM.

    Each iteration warps the right image by the current disparity (bilinear), and replaces the
    disparity of every pixel by the gradient-weighted window mean of each pixel's own
    Gauss-Newton estimate: ``d' = sum_W g^2 (d + (R_w - L) / g) / sum_W g^2`` with ``g`` the
    x-gradient of the warped right image (central differences). That mean belongs to the
    weights' centroid ``c = sum_W g^2 q / sum_W g^2``, not to the pixel ``p``; on a slanted
    surface it is moved back along the local disparity gradient, ``d'(p) - grad d' . (c - p)``
    (a locally planar disparity, the first-order term). A pixel keeps its input value
    when its window has too little texture (``sum_W g^2 < window^2 * min_gradient^2``) or when the
    refined value moved by more than ``max_step_px`` from the input (a window across a depth
    discontinuity, whose mean would be a "flying pixel" between the two surfaces). Invalid input
    (NaN, <= 0) stays invalid and carries no weight in its neighbours' windows.

    Parameters
    ----------
    left, right : ndarray, shape (H, W), uint8 or float
        The rectified pair (left is the reference image).
    disparity_px : ndarray, shape (H, W), float32
        Disparity of the left image in pixels (NaN invalid), e.g. from :class:`SgbmMatcher`.
    window : int
        Side of the square window W (odd, px).
    iterations : int
        Gauss-Newton iterations (each about 3 ms CPU at 640x400).
    max_step_px : float
        Largest accepted change from the input disparity (px).
    min_gradient : float
        Minimum RMS x-gradient in the window (gray levels per px).

    Returns
    -------
    ndarray, shape (H, W), float32
        Refined disparity (px), NaN where the input was invalid.
    """
    if left.shape != right.shape or left.ndim != 2 or disparity_px.shape != left.shape:
        raise ValueError(f"left {left.shape}, right {right.shape} and disparity "
                         f"{disparity_px.shape} must be equal 2-D arrays")
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be odd and >= 1, got {window}")
    d_in = np.asarray(disparity_px, dtype=np.float32)
    valid = np.isfinite(d_in) & (d_in > 0)
    lf = np.asarray(left, dtype=np.float32)
    rf = np.asarray(right, dtype=np.float32)
    h, w = lf.shape
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    gx_r = cv2.Sobel(rf, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)  # central difference
    ksize = (window, window)
    d = np.where(valid, d_in, np.float32(0.0))
    min_energy = np.float32(window * window * min_gradient * min_gradient)
    for _ in range(max(iterations, 0)):
        map_x = np.ascontiguousarray(xs - d, dtype=np.float32)
        map_y = np.ascontiguousarray(ys, dtype=np.float32)
        rw = cv2.remap(rf, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g = cv2.remap(gx_r, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        inside = valid & (map_x >= 0) & (map_x <= w - 1)
        g = np.where(inside, g, np.float32(0.0))
        g2 = g * g
        num = cv2.boxFilter(g2 * d + (rw - lf) * g, cv2.CV_32F, ksize, normalize=False)
        den = cv2.boxFilter(g2, cv2.CV_32F, ksize, normalize=False)
        ok = valid & (den >= min_energy)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = num / den
            # the weighted mean is the disparity at the weights' centroid, not at the pixel: on a
            # slanted surface (a floor) move it back along the local disparity gradient
            off_x = cv2.boxFilter(g2 * xs, cv2.CV_32F, ksize, normalize=False) / den - xs
            off_y = cv2.boxFilter(g2 * ys, cv2.CV_32F, ksize, normalize=False) / den - ys
        m = np.where(ok, mean, d).astype(np.float32)
        grad_x = cv2.Sobel(m, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
        grad_y = cv2.Sobel(m, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
        new = np.where(ok, mean - grad_x * np.where(ok, off_x, np.float32(0.0))
                       - grad_y * np.where(ok, off_y, np.float32(0.0)), d)
        ok &= np.abs(new - d_in) <= max_step_px
        d = np.where(ok, new, np.where(valid, d_in, np.float32(0.0))).astype(np.float32)
    out = d.astype(np.float32)
    out[~valid] = np.nan
    return out


def depth_from_disparity(disparity_px: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Depth in metres from disparity in pixels, ``Z = fx * b / d``.

    The one conversion used by the simulator, the edge detector and the pipeline.

    Parameters
    ----------
    disparity_px : ndarray, shape (H, W)
        Disparity in pixels; NaN, infinite, zero or negative values are invalid.
    camera : CameraModel
        Needs ``fx`` and ``baseline_m > 0``.

    Returns
    -------
    ndarray, shape (H, W), float32
        Depth in metres, NaN where the disparity is invalid.
    """
    if camera.baseline_m <= 0:
        raise ValueError("depth_from_disparity: camera.baseline_m must be > 0 "
                         "(use a rig profile with a stereo baseline)")
    d = np.asarray(disparity_px, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(camera.fx * camera.baseline_m) / d
    z[~(np.isfinite(d) & (d > 0))] = np.nan
    return z
