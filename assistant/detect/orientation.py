"""Gravity-aligned orientation image I_δ (Harms et al. 2015, Sec. III A, eq. 1).

For every pixel with a surface normal ``n`` and the gravity direction ``g`` (unit, camera frame)
the deviation angle is

    δ = arccos(|n · g|)  ∈ [0, π/2]                                                  (eq. 1)

so horizontal surfaces (treads, floor) have δ = 0 and vertical ones (risers, walls) δ = π/2.
The orientation image is δ normalised to [0, 1]: ``I_δ = 2 δ / π`` (0 = flat, 1 = vertical),
NaN where the normal is invalid. The absolute value makes the result independent of the normal's
sign convention.

:func:`orientation_from_components` (the detector's path) computes ``|n · g| / |n|`` in one
compiled pass (numba, :func:`_cos_kernel`, float32 in the order of the array expressions it
replaced) and takes the arccos of the whole image with numpy: the same values.
"""

from __future__ import annotations

import numba
import numpy as np


def unit_gravity(gravity_cam: np.ndarray) -> np.ndarray:
    """The gravity vector as a float64 unit 3-vector; ValueError if it is not a usable vector."""
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) < 1e-9:
        raise ValueError(f"gravity_cam must be a finite non-zero 3-vector, got {gravity_cam!r}")
    return g / np.linalg.norm(g)


def deviation_angle(normals: np.ndarray, gravity_cam: np.ndarray) -> np.ndarray:
    """δ of eq. 1 in radians.

    Parameters
    ----------
    normals : ndarray, shape (H, W, 3)
        Unit normals in the camera frame (NaN invalid).
    gravity_cam : ndarray, shape (3,)
        Gravity direction in the camera frame (any length; normalised here).

    Returns
    -------
    ndarray, shape (H, W), float32
        Angle between the normal and the gravity axis in [0, π/2]; NaN where invalid.
    """
    g = unit_gravity(gravity_cam).astype(np.float32)
    c = np.abs(normals @ g)
    np.clip(c, 0.0, 1.0, out=c)
    return np.arccos(c).astype(np.float32)


def orientation_image(normals: np.ndarray, gravity_cam: np.ndarray) -> np.ndarray:
    """I_δ = 2 δ / π in [0, 1] (0 = horizontal surface, 1 = vertical), float32, NaN invalid."""
    return (deviation_angle(normals, gravity_cam) * np.float32(2.0 / np.pi)).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _cos_kernel(nx: np.ndarray, ny: np.ndarray, nz: np.ndarray, g0: np.float32,
                g1: np.float32, g2: np.float32) -> np.ndarray:
    """``clip(|n · g| / |n|, 0, 1)`` per pixel of (H, W) float32 components, float32, NaN
    where a component is NaN or ``|n|`` is 0 (the float32 operations of the array code)."""
    h, w = nx.shape
    out = np.empty((h, w), dtype=np.float32)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for v in range(h):
        for u in range(w):
            a, b, c = nx[v, u], ny[v, u], nz[v, u]
            dot = a * g0
            dot += b * g1
            dot += c * g2
            dot = abs(dot)
            nn = a * a
            nn += b * b
            nn += c * c
            nn = np.sqrt(nn)
            x = dot / nn if nn != zero else (np.float32(np.nan) if dot == zero or
                                             np.isnan(dot) else np.float32(np.inf))
            if x < zero:
                x = zero
            elif x > one:
                x = one
            out[v, u] = x
    return out


def orientation_from_components(nx: np.ndarray, ny: np.ndarray, nz: np.ndarray,
                                gravity_cam: np.ndarray) -> np.ndarray:
    """I_δ from un-normalised normal components (faster path of :func:`orientation_image`).

    Parameters
    ----------
    nx, ny, nz : ndarray, shape (H, W)
        Normal components (any positive scale), NaN invalid.
    gravity_cam : ndarray, shape (3,)

    Returns
    -------
    ndarray, shape (H, W), float32
        I_δ = 2 arccos(|n · g| / |n|) / π in [0, 1], NaN invalid.
    """
    g = unit_gravity(gravity_cam).astype(np.float32)
    dot = _cos_kernel(np.ascontiguousarray(nx, dtype=np.float32),
                      np.ascontiguousarray(ny, dtype=np.float32),
                      np.ascontiguousarray(nz, dtype=np.float32), g[0], g[1], g[2])
    np.arccos(dot, out=dot)
    dot *= np.float32(2.0 / np.pi)
    return dot
