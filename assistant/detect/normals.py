"""Per-pixel surface normals from a depth (or disparity) image with box-filtered gradients.

Harms, Rehder, Schwarze, Lauer, "Detection of Ascending Stairs using Stereo Vision" (IROS 2015),
Sec. III A computes a normal for every pixel of the *disparity* image before the gravity-aligned
orientation (eq. 1). A plane ``n · P = ρ`` seen by a pinhole camera is a linear function in the
disparity (inverse-depth) domain: with ``w = 1 / Z`` and the ray ``r = ((u - cx) / fx,
(v - cy) / fy, 1)``, ``w = (n · r) / ρ``, so ``w_u = n_x / (fx ρ)``, ``w_v = n_y / (fy ρ)`` and

    n  ∝  -(fx w_u,  fy w_v,  w - (u - cx) w_u - (v - cy) w_v)

(the sign makes n point towards the camera). Working on inverse depth has two advantages over
depth: the gradient of a plane is constant, so box-averaging it is unbiased, and stereo noise is
roughly uniform in disparity, so every pixel gets the same smoothing. Disparity images are used
directly (``w ∝ d``); depth images are inverted first.

``w_u`` and ``w_v`` are central differences averaged over a ``window_px`` box (integral-image box
filter, O(1) per pixel). A difference is used only where both neighbours are valid and the jump
between them is smaller than ``max_rel_jump`` of the value (per pixel): invalid pixels stay
invalid and depth discontinuities (occlusion boundaries, drop edges) do not smear normals into
their neighbours.

Implementation: one compiled pass (numba, :func:`_normals_fused`) computes the differences and
their validity row by row, the box sums (running sums over rows and prefix sums along the row,
in double precision, equal to ``cv2.boxFilter`` with a zero border), the box means, the validity
test and the normal components, only on every ``stride``-th column (the costs of Sec. III B run
on such a column subset); no full-size temporary images.
"""

from __future__ import annotations

import numba
import numpy as np

from assistant.types import CameraModel


@numba.njit(cache=True, nogil=True)
def _sanitize_kernel(z: np.ndarray) -> None:
    """In place on a 1-D float32 array: 0, negative and non-finite values to NaN."""
    nan = np.float32(np.nan)
    for i in range(z.size):
        x = z[i]
        if not (np.isfinite(x) and x > 0.0):
            z[i] = nan


def sanitize_depth(depth_m: np.ndarray) -> np.ndarray:
    """Float32 copy of a depth image with 0, negative and non-finite values set to NaN.

    Parameters
    ----------
    depth_m : ndarray, any shape
        Depth (m) or any positive-valued image.

    Returns
    -------
    ndarray, same shape, float32 (C-contiguous, a new array).
    """
    z = np.array(depth_m, dtype=np.float32, copy=True, order="C")
    _sanitize_kernel(z.reshape(-1))
    return z


@numba.njit(cache=True, nogil=True)
def _row_terms(x: np.ndarray, v: int, lim_factor: np.float32, out: np.ndarray) -> None:
    """Central differences of row ``v`` of ``x`` and their validity into ``out`` (4, W) float32:
    ``x(u+1) - x(u-1)``, its validity (1 / 0), ``x(v+1) - x(v-1)``, its validity. A difference
    is valid where the centre and both neighbours are valid (finite, > 0) and its magnitude is
    below ``lim_factor`` (= 2 max_rel_jump) times the centre value; invalid ones are 0. The
    border columns / rows have none."""
    h, w = x.shape
    one = np.float32(1.0)
    for u in range(w):
        out[0, u] = 0.0
        out[1, u] = 0.0
        out[2, u] = 0.0
        out[3, u] = 0.0
        c = x[v, u]
        if not (c > 0.0 and np.isfinite(c)):
            continue
        lim = lim_factor * c
        if 0 < u < w - 1:
            a = x[v, u + 1]
            b = x[v, u - 1]
            if a > 0.0 and np.isfinite(a) and b > 0.0 and np.isfinite(b):
                d = a - b
                if abs(d) < lim:
                    out[0, u] = d
                    out[1, u] = one
        if 0 < v < h - 1:
            a = x[v + 1, u]
            b = x[v - 1, u]
            if a > 0.0 and np.isfinite(a) and b > 0.0 and np.isfinite(b):
                d = a - b
                if abs(d) < lim:
                    out[2, u] = d
                    out[3, u] = one


@numba.njit(cache=True, nogil=True)
def _push_row(x: np.ndarray, v: int, lim_factor: np.float32, slot: np.ndarray,
              acc: np.ndarray) -> None:
    """Row ``v``'s terms into the ring ``slot`` (4, W) and added to the column sums ``acc``."""
    _row_terms(x, v, lim_factor, slot)
    for k in range(4):
        for u in range(slot.shape[1]):
            acc[k, u] += slot[k, u]


@numba.njit(cache=True, nogil=True)
def _normals_fused(x: np.ndarray, lim_factor: np.float32, kw: int, kh: int, min_count: float,
                   stride: int, cx: np.float32, cy: np.float32, fx: np.float32,
                   fy: np.float32, components: bool
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Differences, box sums and box means / normal components in one pass (compiled).

    The box sums (``kw`` wide, ``kh`` high, zero outside the image, anchored at the centre as
    ``cv2.boxFilter``) are running sums over rows in double precision (a ring buffer of the
    last ``kh`` rows of differences) and, per row, prefix sums along u evaluated only at the
    output columns 0, stride, 2 stride, ...

    Parameters
    ----------
    x : ndarray, shape (H, W), float32
        Disparity or inverse depth; NaN or <= 0 invalid.
    lim_factor : float32
        ``2 * max_rel_jump``.
    kw, kh : int
        Box width (along u) and height (along v), px.
    min_count : float
        Fewer valid differences in the box give NaN.
    stride : int
        Output columns 0, stride, 2 stride, ...
    cx, cy, fx, fy : float32
        Intrinsics (px).
    components : bool
        If True return ``(-fx w_u, -fy w_v, u' w_u + v' w_v - w)`` (u' = u - cx,
        v' = v - cy), else ``(w_u, w_v, empty)``.

    Returns
    -------
    three ndarrays, shape (H, ceil(W / stride)), float32; NaN where the centre pixel is
    invalid or its box holds fewer than ``min_count`` valid differences (per direction).
    """
    h, w = x.shape
    ws = (w + stride - 1) // stride
    a = np.empty((h, ws), dtype=np.float32)
    b = np.empty((h, ws), dtype=np.float32)
    c = np.empty((h, ws) if components else (0, 0), dtype=np.float32)
    ring = np.zeros((kh, 4, w), dtype=np.float32)
    acc = np.zeros((4, w), dtype=np.float64)
    pre = np.zeros((4, w + 1), dtype=np.float64)
    half = np.float32(0.5)
    nan = np.float32(np.nan)
    ah = kh // 2
    aw = kw // 2
    # rows of the window of output row v: v - ah .. v - ah + kh - 1
    for r in range(-ah, kh - ah - 1):
        if 0 <= r < h:
            _push_row(x, r, lim_factor, ring[r % kh], acc)
    for v in range(h):
        r = v - ah + kh - 1
        if 0 <= r < h:
            _push_row(x, r, lim_factor, ring[r % kh], acc)
        for k in range(4):
            s = 0.0
            for u in range(w):
                s += acc[k, u]
                pre[k, u + 1] = s
        vv = np.float32(v) - cy
        for j in range(ws):
            u = j * stride
            lo = max(u - aw, 0)
            hi = min(u - aw + kw, w)
            xc = x[v, u]
            ok = xc > 0.0 and np.isfinite(xc)
            n1 = np.float32(pre[1, hi] - pre[1, lo])
            n2 = np.float32(pre[3, hi] - pre[3, lo])
            gu = nan
            gv = nan
            if ok and n1 >= min_count:
                gu = (np.float32(pre[0, hi] - pre[0, lo]) / n1) * half
            if ok and n2 >= min_count:
                gv = (np.float32(pre[2, hi] - pre[2, lo]) / n2) * half
            if components:
                nz = (np.float32(u) - cx) * gu
                nz += vv * gv
                nz -= xc
                a[v, j] = gu * -fx
                b[v, j] = gv * -fy
                c[v, j] = nz
            else:
                a[v, j] = gu
                b[v, j] = gv
        r = v - ah
        if 0 <= r < h:
            slot = ring[r % kh]
            for k in range(4):
                for u in range(w):
                    acc[k, u] -= slot[k, u]
    return a, b, c


def _window(window_px: int | tuple[int, int]) -> tuple[int, int]:
    return (window_px, window_px) if isinstance(window_px, int) else (int(window_px[0]),
                                                                     int(window_px[1]))


def image_gradients(img: np.ndarray, window_px: int | tuple[int, int] = 5,
                    max_rel_jump: float = 0.02,
                    min_valid_fraction: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Box-averaged central differences of an image, ignoring invalid pixels and jumps.

    Parameters
    ----------
    img : ndarray, shape (H, W)
        Positive values (depth, inverse depth or disparity); NaN or <= 0 invalid.
    window_px : int or (int, int)
        Side of the averaging box in pixels (odd), or (width along u, height along v). A box
        wider than high averages more samples along stair edges (which run roughly along u)
        without blurring treads and risers into each other.
    max_rel_jump : float
        A central difference ``|x(+1) - x(-1)|`` larger than ``2 * max_rel_jump * x`` is treated
        as a discontinuity and not used.
    min_valid_fraction : float
        Fraction of the box that must hold usable differences.

    Returns
    -------
    g_u, g_v : ndarray, shape (H, W), float32
        Derivatives along u and v (units of ``img`` per pixel); NaN wherever the input pixel is
        invalid or too few usable differences are in its box.
    """
    x = np.ascontiguousarray(img, dtype=np.float32)
    k = _window(window_px)
    min_count = max(1.0, min_valid_fraction * k[0] * k[1])
    z32 = np.float32(0.0)
    gu, gv, _ = _normals_fused(x, np.float32(2.0 * max_rel_jump), k[0], k[1], min_count, 1,
                               z32, z32, z32, z32, False)
    return gu, gv


def inverse_depth(depth_m: np.ndarray) -> np.ndarray:
    """``1 / Z`` (1/m) as float32, NaN where the depth is invalid."""
    z = sanitize_depth(depth_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.float32(1.0) / z


def normal_components(depth_m: np.ndarray | None, camera: CameraModel,
                      window_px: int | tuple[int, int] = 5,
                      max_rel_jump: float = 0.02, min_valid_fraction: float = 0.4, *,
                      disparity_px: np.ndarray | None = None, stride: int = 1
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Un-normalised normal components (nx, ny, nz), NaN invalid.

    ``n = -(fx w_u, fy w_v, w - (u - cx) w_u - (v - cy) w_v)`` with ``w`` the disparity if
    given, else the inverse depth; n points towards the camera.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), or None
        Depth (m), NaN or <= 0 invalid; used when ``disparity_px`` is None.
    camera : CameraModel
    window_px, max_rel_jump, min_valid_fraction
        See :func:`image_gradients`.
    disparity_px : ndarray, shape (H, W), optional
        Disparity (px), NaN or <= 0 invalid.
    stride : int
        Return only the columns 0, stride, 2 stride, ... (the box sums still use every column).

    Returns
    -------
    nx, ny, nz : ndarray, shape (H, ceil(W / stride)), float32
    """
    if disparity_px is not None:
        wimg = np.ascontiguousarray(disparity_px, dtype=np.float32)
    else:
        wimg = inverse_depth(depth_m)
    k = _window(window_px)
    min_count = max(1.0, min_valid_fraction * k[0] * k[1])
    return _normals_fused(wimg, np.float32(2.0 * max_rel_jump), k[0], k[1], min_count,
                          max(1, int(stride)), np.float32(camera.cx), np.float32(camera.cy),
                          np.float32(camera.fx), np.float32(camera.fy), True)


def normals_from_depth(depth_m: np.ndarray | None, camera: CameraModel,
                       window_px: int | tuple[int, int] = 5,
                       max_rel_jump: float = 0.02, min_valid_fraction: float = 0.4, *,
                       disparity_px: np.ndarray | None = None) -> np.ndarray:
    """Unit surface normals in the camera frame, oriented towards the camera.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W)
        Depth in metres, NaN (or <= 0) invalid.
    camera : CameraModel
        Pinhole intrinsics of the depth image.
    window_px, max_rel_jump, min_valid_fraction
        See :func:`image_gradients`.
    disparity_px : ndarray, shape (H, W), optional
        If given, the normals are computed from it instead of ``depth_m``.

    Returns
    -------
    ndarray, shape (H, W, 3), float32
        Unit normals (x right, y down, z forward); NaN where the depth or its gradient is
        invalid.
    """
    nx, ny, nz = normal_components(depth_m, camera, window_px, max_rel_jump, min_valid_fraction,
                                   disparity_px=disparity_px)
    n = np.stack([nx, ny, nz], axis=-1)
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    with np.errstate(divide="ignore", invalid="ignore"):
        n /= norm[..., None]
    return n


def normals_from_disparity(disparity_px: np.ndarray, camera: CameraModel,
                           window_px: int | tuple[int, int] = 5,
                           max_rel_jump: float = 0.02) -> np.ndarray:
    """Unit normals straight from a disparity image (the paper's input); see
    :func:`normals_from_depth`."""
    return normals_from_depth(None, camera, window_px, max_rel_jump, disparity_px=disparity_px)


def backproject(depth_m: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Camera-frame 3D points (H, W, 3) in metres of a depth image; NaN where invalid."""
    z = sanitize_depth(depth_m)
    h, w = z.shape
    x = (np.arange(w, dtype=np.float32) - np.float32(camera.cx)) / np.float32(camera.fx)
    y = (np.arange(h, dtype=np.float32) - np.float32(camera.cy)) / np.float32(camera.fy)
    p = np.empty((h, w, 3), dtype=np.float32)
    p[..., 0] = z * x[None, :]
    p[..., 1] = z * y[:, None]
    p[..., 2] = z
    return p


@numba.njit(cache=True, nogil=True)
def _points_height_kernel(z: np.ndarray, x: np.ndarray, y: np.ndarray, g: np.ndarray,
                          stride: int) -> tuple[np.ndarray, np.ndarray]:
    h, w = z.shape
    ws = (w + stride - 1) // stride
    p = np.empty((h, w, 3), dtype=np.float32)
    hs = np.empty((h, ws), dtype=np.float32)
    for v in range(h):
        yv = y[v]
        for u in range(w):
            zz = z[v, u]
            p[v, u, 0] = zz * x[u]
            p[v, u, 1] = zz * yv
            p[v, u, 2] = zz
        for j in range(ws):
            u = j * stride
            zz = z[v, u]
            px = zz * x[u]
            py = zz * yv
            hs[v, j] = -(px * g[0] + py * g[1] + zz * g[2])
    return p, hs


def points_and_height(z: np.ndarray, camera: CameraModel, gravity_unit: np.ndarray,
                      stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Back-projected points and their height along -gravity, in one pass.

    Parameters
    ----------
    z : ndarray, shape (H, W), float32
        Sanitised depth (m; NaN invalid, see :func:`sanitize_depth`).
    camera : CameraModel
    gravity_unit : ndarray, shape (3,)
        Unit gravity (down) in the camera frame.
    stride : int
        The heights are returned for the columns 0, stride, 2 stride, ... only.

    Returns
    -------
    points : ndarray, shape (H, W, 3), float32
        As :func:`backproject` (m, camera frame).
    height : ndarray, shape (H, ceil(W / stride)), float32
        ``-g · P`` (m; up is positive), NaN where the depth is invalid.
    """
    h, w = z.shape
    x = (np.arange(w, dtype=np.float32) - np.float32(camera.cx)) / np.float32(camera.fx)
    y = (np.arange(h, dtype=np.float32) - np.float32(camera.cy)) / np.float32(camera.fy)
    return _points_height_kernel(np.ascontiguousarray(z, dtype=np.float32), x, y,
                                 np.asarray(gravity_unit, dtype=np.float32), max(1, int(stride)))
