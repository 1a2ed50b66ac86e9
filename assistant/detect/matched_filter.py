"""Column-wise matched filter for stair edges (Harms et al. 2015, Sec. III B, eqs. 2-4).

Along every image column the orientation image I_δ (0 = flat, 1 = vertical, see
:mod:`assistant.detect.orientation`) is compared with the two ideal step profiles of an ascending
stair seen from the front, read from the bottom of the image upwards:

- concave edge (floor or tread meets the riser above it): flat below, vertical above;
- convex edge (nosing: riser meets the tread above it): vertical below, flat above.

The template spans s_p pixels centred on the pixel p = (u, v): with the half window
``s = max(1, round(s_p / 2))`` it covers rows v - s .. v - 1 above and v + 1 .. v + s below. The
costs are mean squared deviations from the template,

    C1(p) = 1/2 [ mean_below(I_δ²) + mean_above((1 - I_δ)²) ]      (concave, eq. 2)
    C2(p) = 1/2 [ mean_below((1 - I_δ)²) + mean_above(I_δ²) ]      (convex, eq. 3)

in [0, 1], low where the profile matches. Means run over the valid pixels of each half window;
a half window with fewer than ``min_valid_fraction * s`` valid pixels gives NaN. The window is
depth adaptive so that the whole template always spans the same metric height h_m (eq. 4):

    s_p = d_p h_m / b   (disparity d_p, baseline b)   or   s_p = f_y h_m / Z_p   (depth Z_p).

Beyond the paper (:func:`flat_window_px`): eq. 4 sizes both halves as if the two surfaces at
the edge were fronto-parallel. A riser nearly is, but a tread seen from eye height at a grazing
angle (the upper steps of a flight 3-4 m ahead) projects onto a few rows only, and a flat half
of ``s_p / 2`` rows then reaches over the tread into the next riser: the cost of a perfect
edge rises to ~0.25, above any threshold. The flat half (below for C1, above for C2) is
therefore shortened by the foreshortening of a horizontal surface against a vertical one at
that pixel (at most eq. 4, at least one normal box), so that both halves cover about the same
metric length of their own surfaces. Close to a flight, looking down at it, it is the other
way round: the riser is foreshortened against the tread, and :func:`riser_window_px` shortens
the vertical half in the same way (``EdgeThresholds.foreshortened_riser``).

Vectorised with column-wise cumulative sums of I_δ, I_δ² and the valid count: each half-window
sum is one difference of two gathered cumulative sums, so the cost is O(1) per pixel for any s_p
and there is no Python loop over pixels. The sums and the per-pixel gather are one compiled pass
(numba, :func:`_costs_kernel`), in float32 in the order of the array expressions it replaced;
the window of eq. 4 and both foreshortened side windows are one compiled pass too
(:func:`window_maps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from assistant.types import CameraModel


@dataclass(frozen=True)
class MatchedFilterCosts:
    """The two cost images and the window used, all (H, W) float32 (NaN invalid)."""

    c1: np.ndarray  # concave: flat below, vertical above
    c2: np.ndarray  # convex: vertical below, flat above
    s_px: np.ndarray  # half window s_p in pixels (int32, 0 where depth invalid)


@numba.njit(cache=True, nogil=True, inline="always")
def _half_window(d: float, k: np.float32, inverse: bool, lo: np.float32,
                 hi: np.float32) -> np.int32:
    """Eq. 4 at one pixel: ``rint(k / d)`` (depth) or ``rint(k * d)`` (disparity) clipped to
    [lo, hi]; 0 where ``d`` is not finite or <= 0."""
    if not (np.isfinite(d) and d > 0.0):
        return np.int32(0)
    r = np.rint(k / d if inverse else d * k)
    if r < lo:
        r = lo
    elif r > hi:
        r = hi
    return np.int32(r)


@numba.njit(cache=True, nogil=True, inline="always")
def _column_rates(g: np.ndarray, xp: float) -> tuple[float, float, float, float, float, float]:
    """The plane of an image column (``X - x' Z = 0``, normal n) and gravity ``g``: the
    (y, z) components of its horizontal direction t_h = g x n and of its vertical one t_v
    (g projected), and their norms (at least 1e-12): (th1, th2, tv1, tv2, |t_h|, |t_v|)."""
    nn = np.sqrt(1.0 + xp * xp)
    n0, n2 = 1.0 / nn, -xp / nn
    a0, a1, a2 = g[1] * n2, g[2] * n0 - g[0] * n2, -g[1] * n0
    gn = g[0] * n0 + g[2] * n2
    b0, b1, b2 = g[0] - gn * n0, g[1], g[2] - gn * n2
    return (a1, a2, b1, b2, max(np.sqrt(a0 * a0 + a1 * a1 + a2 * a2), 1e-12),
            max(np.sqrt(b0 * b0 + b1 * b1 + b2 * b2), 1e-12))


@numba.njit(cache=True, nogil=True, inline="always")
def _side_window(s: int, num: float, den: float, s_min: int) -> np.int32:
    """A side template length: ``rint(s * min(num / den, 1))`` (ratio 1 when ``den`` is ~0),
    at least ``s_min`` and at most ``s``."""
    ratio = 1.0 if den < 1e-12 else min(num / den, 1.0)
    r = np.rint(s * ratio)
    if r < s_min:
        r = s_min
    if r > s:
        r = s
    return np.int32(r)


@numba.njit(cache=True, nogil=True)
def _window_kernel(x: np.ndarray, k: np.float32, inverse: bool, s_min: int,
                   s_max: int) -> np.ndarray:
    """``rint(clip(k * x))`` (disparity) or ``rint(clip(k / x))`` (depth), clipped to
    [s_min, s_max], int32 (H, W); 0 where x is not finite or <= 0."""
    h, w = x.shape
    out = np.zeros((h, w), dtype=np.int32)
    lo = np.float32(s_min)
    hi = np.float32(s_max)
    for v in range(h):
        for u in range(w):
            out[v, u] = _half_window(x[v, u], k, inverse, lo, hi)
    return out


def window_px(camera: CameraModel, h_m: float, *, depth_m: np.ndarray | None = None,
              disparity_px: np.ndarray | None = None, s_min: int = 2,
              s_max: int = 120) -> np.ndarray:
    """Per-pixel half window s_p of eq. 4 in whole pixels, clipped to [s_min, s_max].

    Uses ``s_p = d h_m / b`` when a disparity image and a baseline are given, otherwise
    ``s_p = f_y h_m / Z``. Returns int32 (H, W); 0 where the input is invalid.
    """
    if disparity_px is not None and camera.baseline_m > 0:
        return _window_kernel(np.asarray(disparity_px, dtype=np.float32),
                              np.float32(h_m / camera.baseline_m), False, s_min, s_max)
    if depth_m is not None:
        return _window_kernel(np.asarray(depth_m, dtype=np.float32),
                              np.float32(camera.fy * h_m), True, s_min, s_max)
    raise ValueError("window_px needs depth_m, or disparity_px with camera.baseline_m > 0")


@numba.njit(cache=True, nogil=True)
def _flat_window_kernel(s_px: np.ndarray, g: np.ndarray, cx: float, cy: float, fx: float,
                        fy: float, stride: int, s_min: int, vertical: bool = False
                        ) -> np.ndarray:
    """Flat-side template length per pixel: ``s_p`` times the foreshortening ratio of a
    horizontal to a vertical surface at that pixel's ray, at most ``s_p``, at least ``s_min``
    (int32 (H, W); 0 where ``s_p`` is 0). Column j of ``s_px`` is image column ``j * stride``.
    ``vertical``: the vertical side instead, ``s_p`` times the inverse ratio (a riser seen
    from above against the tread), at most ``s_p``, at least ``s_min``."""
    h, w = s_px.shape
    out = np.zeros((h, w), dtype=np.int32)
    for j in range(w):
        # the plane of image column u through the camera centre
        th1, th2, tv1, tv2, nh, nv = _column_rates(g, (j * stride - cx) / fx)
        for v in range(h):
            s = s_px[v, j]
            if s <= 0:
                continue
            yp = (v - cy) / fy
            # rows per metre (times Z / fy) of each displacement: |t_y - t_z y'| / |t|
            kv = abs(tv1 - tv2 * yp) / nv
            kh = abs(th1 - th2 * yp) / nh
            out[v, j] = (_side_window(s, kv, kh, s_min) if vertical
                         else _side_window(s, kh, kv, s_min))
    return out


def flat_window_px(s_px: np.ndarray, camera: CameraModel, gravity_cam: np.ndarray,
                   stride: int = 1, s_min: int = 2) -> np.ndarray:
    """Template length on the horizontal side of an edge, foreshortened like a tread.

    Eq. 4 sizes the template as if both surfaces at the edge were fronto-parallel. A riser is
    nearly so, but a tread seen from eye height at a grazing angle projects onto a few rows
    only, and a flat half window of ``s_p / 2`` rows then reaches over the tread into the next
    riser. The filter runs along image columns: the points of column u lie in the plane
    ``X = x' Z`` (``x' = (u - c_x) / f_x``) through the camera centre, and a unit displacement
    ``t`` in that plane of the point at depth Z moves its image row by ``(f_y / Z) |t_y - t_z
    y'|`` (``y' = (v - c_y) / f_y``). For the horizontal direction in the column plane (``g``
    crossed with its normal) and the vertical one (``g`` projected into it) the ratio of the two
    is the foreshortening of a tread against a riser at that pixel.
    The flat half spans ``s_p`` times this ratio (at most 1: where the tread is seen at least as
    well as the riser, eq. 4 is kept), so both halves cover about the same metric length of
    their own surfaces.

    Parameters
    ----------
    s_px : ndarray, shape (H, W'), int32
        Template lengths of eq. 4 (:func:`window_px`) on the columns 0, stride, 2 stride, ...
    camera : CameraModel
    gravity_cam : ndarray, shape (3,)
        Unit gravity (down) in the camera frame.
    stride : int
    s_min : int
        Shortest flat-side template (px).

    Returns
    -------
    ndarray, shape (H, W'), int32
    """
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    g = g / np.linalg.norm(g)
    return _flat_window_kernel(np.ascontiguousarray(s_px, dtype=np.int32), g, float(camera.cx),
                               float(camera.cy), float(camera.fx), float(camera.fy),
                               max(1, int(stride)), int(s_min))


def riser_window_px(s_px: np.ndarray, camera: CameraModel, gravity_cam: np.ndarray,
                    stride: int = 1, s_min: int = 2) -> np.ndarray:
    """Template length on the vertical side of an edge, foreshortened like a riser seen from
    above.

    The counterpart of :func:`flat_window_px`: close to a flight, looking down at it, the
    treads are seen nearly face on and a riser projects onto fewer rows than a tread of the
    same metric length; a vertical half window of ``s_p / 2`` rows then reaches over the riser
    onto the next tread, and the cost of a true edge rises above any threshold (the first
    steps at the foot of a flight, 0.7-1.2 m ahead). The vertical half spans ``s_p`` times the
    inverse of the tread-to-riser foreshortening ratio (at most 1: where the riser is seen at
    least as well as the tread, eq. 4 is kept). At every pixel at most one of the two halves
    is shortened.

    Parameters and returns as :func:`flat_window_px`.
    """
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    g = g / np.linalg.norm(g)
    return _flat_window_kernel(np.ascontiguousarray(s_px, dtype=np.int32), g, float(camera.cx),
                               float(camera.cy), float(camera.fx), float(camera.fy),
                               max(1, int(stride)), int(s_min), True)


@numba.njit(cache=True, nogil=True)
def _windows_kernel(x: np.ndarray, k: np.float32, inverse: bool, s_min: int, s_max: int,
                    g: np.ndarray, cx: float, cy: float, fx: float, fy: float, stride: int,
                    side_min: int, flat: bool, vert: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The window of eq. 4 (:func:`_window_kernel`) and both foreshortened side windows
    (:func:`_flat_window_kernel`, flat and vertical) in one row-major pass.

    The foreshortening ratio of a pixel depends on its column plane (constants per column,
    computed once) and its row; both side windows come from the same two rates ``kv``, ``kh``.
    Same values as the three kernels one after the other. Returns (s_px, s_flat, s_vert), int32
    (H, W); a side window that is not asked for (``flat`` / ``vert`` False) is ``s_px`` itself.
    """
    h, w = x.shape
    s_out = np.zeros((h, w), dtype=np.int32)
    f_out = np.zeros((h, w), dtype=np.int32) if flat else s_out
    v_out = np.zeros((h, w), dtype=np.int32) if vert else s_out
    lo = np.float32(s_min)
    hi = np.float32(s_max)
    th1 = np.empty(w)
    th2 = np.empty(w)
    tv1 = np.empty(w)
    tv2 = np.empty(w)
    nh = np.empty(w)
    nv = np.empty(w)
    for j in range(w):
        # the plane of image column u through the camera centre
        th1[j], th2[j], tv1[j], tv2[j], nh[j], nv[j] = _column_rates(g, (j * stride - cx) / fx)
    for v in range(h):
        yp = (v - cy) / fy
        for j in range(w):
            s = _half_window(x[v, j], k, inverse, lo, hi)
            if s <= 0:
                continue
            s_out[v, j] = s
            if not (flat or vert):
                continue
            # rows per metre (times Z / fy) of each displacement: |t_y - t_z y'| / |t|
            kv = abs(tv1[j] - tv2[j] * yp) / nv[j]
            kh = abs(th1[j] - th2[j] * yp) / nh[j]
            if flat:
                f_out[v, j] = _side_window(s, kh, kv, side_min)
            if vert:
                v_out[v, j] = _side_window(s, kv, kh, side_min)
    return s_out, f_out, v_out


def window_maps(camera: CameraModel, h_m: float, gravity_cam: np.ndarray, *,
                depth_m: np.ndarray | None = None, disparity_px: np.ndarray | None = None,
                s_min: int = 2, s_max: int = 120, stride: int = 1, side_min: int = 2,
                flat: bool = True, vert: bool = True
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """:func:`window_px` (eq. 4), :func:`flat_window_px` and :func:`riser_window_px` in one
    pass (:func:`_windows_kernel`), with the same values.

    Parameters
    ----------
    camera, h_m, depth_m, disparity_px, s_min, s_max
        As :func:`window_px` (``depth_m`` / ``disparity_px`` on the columns 0, stride, ...).
    gravity_cam : ndarray, shape (3,)
        Gravity (down) in the camera frame.
    stride : int
        Column ``j`` of the maps is image column ``j * stride``.
    side_min : int
        Shortest side window (px).
    flat, vert : bool
        Compute the flat-side / vertical-side window.

    Returns
    -------
    s_px, s_flat, s_vert : ndarray, shape (H, W'), int32
        ``s_flat`` / ``s_vert`` None when not asked for.
    """
    if disparity_px is not None and camera.baseline_m > 0:
        x, k, inverse = (np.ascontiguousarray(disparity_px, dtype=np.float32),
                         np.float32(h_m / camera.baseline_m), False)
    elif depth_m is not None:
        x, k, inverse = (np.ascontiguousarray(depth_m, dtype=np.float32),
                         np.float32(camera.fy * h_m), True)
    else:
        raise ValueError("window_maps needs depth_m, or disparity_px with camera.baseline_m > 0")
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    g = g / np.linalg.norm(g)
    s, sf, sv = _windows_kernel(x, k, inverse, int(s_min), int(s_max), g, float(camera.cx),
                                float(camera.cy), float(camera.fx), float(camera.fy),
                                max(1, int(stride)), int(side_min), bool(flat), bool(vert))
    return s, (sf if flat else None), (sv if vert else None)


@numba.njit(cache=True, nogil=True)
def _costs_kernel(i_delta: np.ndarray, s_px: np.ndarray, s_flat: np.ndarray,
                  min_valid_fraction: np.float32, s_vert: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """C1 and C2 (eqs. 2-3) from column cumulative sums of I_δ, I_δ² and the valid count.

    Parameters
    ----------
    i_delta : ndarray, shape (H, W), float32
        I_δ in [0, 1], NaN invalid.
    s_px : ndarray, shape (H, W), int32
        Template length per pixel; half window ``max(1, (s + 1) // 2)``, 0 = skip.
    s_flat : ndarray, shape (H, W), int32
        Template length on the flat side (below for C1, above for C2).
    min_valid_fraction : float32
    s_vert : ndarray, shape (H, W), int32
        Template length on the vertical side (``s_px`` for eq. 4 as in the paper).

    Returns
    -------
    c1, c2 : ndarray, shape (H, W), float32; NaN where a half window has too few valid pixels.
    """
    h, w = i_delta.shape
    cs1 = np.zeros((h + 1, w), dtype=np.float32)
    cs2 = np.zeros((h + 1, w), dtype=np.float32)
    csn = np.zeros((h + 1, w), dtype=np.float32)
    for v in range(h):
        for u in range(w):
            x = i_delta[v, u]
            if np.isfinite(x):
                cs1[v + 1, u] = cs1[v, u] + x
                cs2[v + 1, u] = cs2[v, u] + x * x
                csn[v + 1, u] = csn[v, u] + np.float32(1.0)
            else:
                cs1[v + 1, u] = cs1[v, u]
                cs2[v + 1, u] = cs2[v, u]
                csn[v + 1, u] = csn[v, u]
    c1 = np.empty((h, w), dtype=np.float32)
    c2 = np.empty((h, w), dtype=np.float32)
    nan = np.float32(np.nan)
    one = np.float32(1.0)
    two = np.float32(2.0)
    half_f = np.float32(0.5)
    for v in range(h):
        for u in range(w):
            s = s_px[v, u]
            if s <= 0:
                c1[v, u] = nan
                c2[v, u] = nan
                continue
            half = max((s_vert[v, u] + 1) // 2, 1)
            half_fl = max((s_flat[v, u] + 1) // 2, 1)
            # C1: flat below (half_fl), vertical above (half); C2: vertical below, flat above
            c1[v, u] = nan
            c2[v, u] = nan
            for which in range(2):
                h_above = half if which == 0 else half_fl
                h_below = half_fl if which == 0 else half
                a = max(v - h_above, 0)  # above: rows [v - h_above, v)
                b = min(v + 1 + h_below, h)  # below: rows (v, v + h_below]
                na = csn[v, u] - csn[a, u]
                nb = csn[b, u] - csn[v + 1, u]
                if (na < max(np.float64(min_valid_fraction) * h_above, 1.0)
                        or nb < max(np.float64(min_valid_fraction) * h_below, 1.0)):
                    continue
                ma = (cs1[v, u] - cs1[a, u]) / na
                qa = (cs2[v, u] - cs2[a, u]) / na
                mb = (cs1[b, u] - cs1[v + 1, u]) / nb
                qb = (cs2[b, u] - cs2[v + 1, u]) / nb
                if which == 0:
                    # C1 = 1/2 [mean_below(I^2) + mean_above((1 - I)^2)]
                    x1 = one - two * ma
                    x1 += qa
                    x1 += qb
                    c1[v, u] = x1 * half_f
                else:
                    x2 = one - two * mb
                    x2 += qb
                    x2 += qa
                    c2[v, u] = x2 * half_f
    return c1, c2


def matched_filter_costs(i_delta: np.ndarray, s_px: np.ndarray,
                         min_valid_fraction: float = 0.5,
                         s_flat_px: np.ndarray | None = None,
                         s_vert_px: np.ndarray | None = None) -> MatchedFilterCosts:
    """C1 and C2 of eqs. 2-3 with a per-pixel window.

    Parameters
    ----------
    i_delta : ndarray, shape (H, W)
        Orientation image in [0, 1], NaN invalid.
    s_px : ndarray, shape (H, W), int
        Template length s_p in pixels for each pixel (eq. 4); each half window (above, below)
        is ``max(1, round(s_p / 2))`` rows. 0 = skip the pixel (cost NaN).
    min_valid_fraction : float
        Fraction of each half window that must hold valid I_δ values.
    s_flat_px : ndarray, shape (H, W), int, optional
        Template length on the flat side of the edge (:func:`flat_window_px`); None = ``s_px``
        on both sides (eq. 4 as in the paper).
    s_vert_px : ndarray, shape (H, W), int, optional
        Template length on the vertical side (:func:`riser_window_px`); None = ``s_px``.

    Returns
    -------
    MatchedFilterCosts
    """
    s = np.ascontiguousarray(s_px, dtype=np.int32)
    sf = s if s_flat_px is None else np.ascontiguousarray(s_flat_px, dtype=np.int32)
    sv = s if s_vert_px is None else np.ascontiguousarray(s_vert_px, dtype=np.int32)
    if sf.shape != s.shape or sv.shape != s.shape:
        raise ValueError(f"matched_filter_costs: s_flat_px is {sf.shape}, s_vert_px is "
                         f"{sv.shape}, s_px is {s.shape}")
    c1, c2 = _costs_kernel(np.asarray(i_delta, dtype=np.float32), s, sf,
                           np.float32(min_valid_fraction), sv)
    return MatchedFilterCosts(c1=c1, c2=c2, s_px=s)
