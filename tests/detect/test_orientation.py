"""Orientation image I_δ (Harms et al. 2015, eq. 1)."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.detect.normals import normal_components, normals_from_depth
from assistant.detect.orientation import (
    deviation_angle,
    orientation_from_components,
    orientation_image,
    unit_gravity,
)
from tests.detect.stair_scene import CAMERA, camera_pose, gravity_cam, render, stairs


def test_known_angles() -> None:
    g = np.array([0.0, 1.0, 0.0])
    a = np.radians(np.array([0.0, 30.0, 60.0, 90.0, 120.0, 180.0]))
    n = np.stack([np.sin(a), np.cos(a), np.zeros_like(a)], axis=-1)[None].astype(np.float32)
    d = deviation_angle(n, g)[0]
    np.testing.assert_allclose(np.degrees(d), [0, 30, 60, 90, 60, 0], atol=1e-3)
    i = orientation_image(n, g * 5.0)[0]  # any length of g
    np.testing.assert_allclose(i, [0, 1 / 3, 2 / 3, 1, 2 / 3, 0], atol=1e-5)


def test_nan_propagates_and_range() -> None:
    rng = np.random.default_rng(1)
    n = rng.standard_normal((20, 30, 3)).astype(np.float32)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[3, 4] = np.nan
    i = orientation_image(n, np.array([0.1, 0.9, 0.3]))
    assert np.isnan(i[3, 4])
    ok = np.isfinite(i)
    assert ok.sum() == 20 * 30 - 1
    assert i[ok].min() >= 0.0 and i[ok].max() <= 1.0


def test_stairs_treads_flat_risers_vertical() -> None:
    rects, _ = stairs("up")
    T = camera_pose(1.6, 30.0)
    z = render(rects, T)
    g = gravity_cam(T)
    i = orientation_image(normals_from_depth(z, CAMERA), g)
    # the column through the image centre crosses floor, risers and treads
    col = i[:, 320]
    ok = np.isfinite(col)
    vals = col[ok]
    assert (vals < 0.02).sum() > 50 and (vals > 0.98).sum() > 50
    assert ((vals > 0.1) & (vals < 0.9)).mean() < 0.15  # only at the transitions
    fast = orientation_from_components(*normal_components(z, CAMERA), g)
    both = np.isfinite(i) & np.isfinite(fast)
    np.testing.assert_allclose(fast[both], i[both], atol=1e-3)


@pytest.mark.parametrize("bad", [np.zeros(3), np.array([np.nan, 1.0, 0.0]), np.ones(2)])
def test_bad_gravity_raises(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="gravity_cam"):
        unit_gravity(bad)


def test_compiled_cosine_equals_array_expressions() -> None:
    """The one-pass I_δ equals the float32 array expressions it replaced, NaN and zero
    normals included."""
    rng = np.random.default_rng(7)
    nx, ny, nz = (rng.normal(size=(50, 60)).astype(np.float32) for _ in range(3))
    nx[rng.random(nx.shape) < 0.1] = np.nan
    nx[0, :3] = ny[0, :3] = nz[0, :3] = 0.0
    g_in = np.array([0.1, 0.9, 0.4])
    g = unit_gravity(g_in).astype(np.float32)
    dot = nx * g[0]
    dot += ny * g[1]
    dot += nz * g[2]
    np.abs(dot, out=dot)
    nn = nx * nx
    nn += ny * ny
    nn += nz * nz
    np.sqrt(nn, out=nn)
    with np.errstate(divide="ignore", invalid="ignore"):
        dot /= nn
    np.clip(dot, 0.0, 1.0, out=dot)
    np.arccos(dot, out=dot)
    dot *= np.float32(2.0 / np.pi)
    got = orientation_from_components(nx, ny, nz, g_in)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, dot)
