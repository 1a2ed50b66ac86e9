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

Vectorised with column-wise cumulative sums of I_δ, I_δ² and the valid count: each half-window
sum is one difference of two gathered cumulative sums, so the cost is O(1) per pixel for any s_p
and there is no Python loop over pixels. The sums and the per-pixel gather are one compiled pass
(numba, :func:`_costs_kernel`), in float32 in the order of the array expressions it replaced;
the window of eq. 4 is computed in the same way (:func:`_window_kernel`).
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
            d = x[v, u]
            if not (np.isfinite(d) and d > 0.0):
                continue
            s = k / d if inverse else d * k
            r = np.rint(s)
            if r < lo:
                r = lo
            elif r > hi:
                r = hi
            out[v, u] = np.int32(r)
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
def _costs_kernel(i_delta: np.ndarray, s_px: np.ndarray,
                  min_valid_fraction: np.float32) -> tuple[np.ndarray, np.ndarray]:
    """C1 and C2 (eqs. 2-3) from column cumulative sums of I_δ, I_δ² and the valid count.

    Parameters
    ----------
    i_delta : ndarray, shape (H, W), float32
        I_δ in [0, 1], NaN invalid.
    s_px : ndarray, shape (H, W), int32
        Template length per pixel; half window ``max(1, (s + 1) // 2)``, 0 = skip.
    min_valid_fraction : float32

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
            half = max((s + 1) // 2, 1)
            need = max(np.float64(min_valid_fraction) * half, 1.0)
            a = max(v - half, 0)  # above: rows [v - half, v)
            b = min(v + 1 + half, h)  # below: rows (v, v + half]
            na = csn[v, u] - csn[a, u]
            nb = csn[b, u] - csn[v + 1, u]
            if na < need or nb < need:
                c1[v, u] = nan
                c2[v, u] = nan
                continue
            ma = (cs1[v, u] - cs1[a, u]) / na
            qa = (cs2[v, u] - cs2[a, u]) / na
            mb = (cs1[b, u] - cs1[v + 1, u]) / nb
            qb = (cs2[b, u] - cs2[v + 1, u]) / nb
            # C1 = 1/2 [mean_below(I^2) + mean_above((1 - I)^2)], (1 - I)^2 = 1 - 2 I + I^2
            x1 = one - two * ma
            x1 += qa
            x1 += qb
            c1[v, u] = x1 * half_f
            x2 = one - two * mb
            x2 += qb
            x2 += qa
            c2[v, u] = x2 * half_f
    return c1, c2


def matched_filter_costs(i_delta: np.ndarray, s_px: np.ndarray,
                         min_valid_fraction: float = 0.5) -> MatchedFilterCosts:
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

    Returns
    -------
    MatchedFilterCosts
    """
    s = np.asarray(s_px, dtype=np.int32)
    c1, c2 = _costs_kernel(np.asarray(i_delta, dtype=np.float32), s,
                           np.float32(min_valid_fraction))
    return MatchedFilterCosts(c1=c1, c2=c2, s_px=s)
