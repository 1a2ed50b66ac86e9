"""Normals from depth (assistant/detect/normals.py) on exact analytic depth images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.detect.normals import (
    backproject,
    image_gradients,
    normal_components,
    normals_from_depth,
    normals_from_disparity,
    points_and_height,
    sanitize_depth,
)
from assistant.sensing.stereo import depth_from_disparity
from tests.detect.stair_scene import CAMERA, camera_pose, gravity_cam, render


def _floor(pitch_deg: float = 30.0, height: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    T = camera_pose(height, pitch_deg)
    z = render([(2, 0.0, (-50.0, 50.0), (-50.0, 50.0))], T)
    return z, gravity_cam(T)


def test_floor_normal_is_minus_gravity() -> None:
    z, g = _floor()
    n = normals_from_depth(z, CAMERA)
    ok = np.all(np.isfinite(n), axis=-1)
    assert ok.mean() > 0.3
    dots = n[ok] @ g
    assert np.all(dots < -0.9999)  # pointing up, towards the camera side


def test_unit_length_and_wall_normal() -> None:
    T = camera_pose(1.6, 0.0)
    z = render([(1, 3.0, (-50.0, 50.0), (-50.0, 50.0))], T)  # wall y = 3 facing the camera
    n = normals_from_depth(z, CAMERA)
    ok = np.all(np.isfinite(n), axis=-1)
    np.testing.assert_allclose(np.linalg.norm(n[ok], axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(n[ok].mean(axis=0), [0.0, 0.0, -1.0], atol=1e-4)


def test_invalid_pixels_stay_invalid_and_do_not_smear() -> None:
    z, g = _floor()
    ref = normals_from_depth(z, CAMERA)
    holed = z.copy()
    holed[250:260, 300:310] = np.nan
    holed[300, 100] = 0.0  # zero depth is invalid too
    n = normals_from_depth(holed, CAMERA)
    assert np.all(np.isnan(n[250:260, 300:310]))
    assert np.all(np.isnan(n[300, 100]))
    ring = np.zeros(z.shape, dtype=bool)
    ring[247:263, 297:313] = True
    ring[250:260, 300:310] = False
    both = ring & np.all(np.isfinite(n), axis=-1) & np.all(np.isfinite(ref), axis=-1)
    assert both.sum() > 100
    np.testing.assert_allclose(n[both], ref[both], atol=1e-2)  # < 0.6 deg


def test_depth_discontinuity_does_not_tilt_normals() -> None:
    T = camera_pose(1.6, 0.0)
    # a near wall on the left half, a far wall on the right: a vertical jump edge in the image
    rects = [(1, 2.0, (-50.0, 0.0), (-50.0, 50.0)), (1, 4.0, (-50.0, 50.0), (-50.0, 50.0))]
    z = render(rects, T)
    n = normals_from_depth(z, CAMERA, window_px=7)
    ok = np.all(np.isfinite(n), axis=-1)
    # every valid normal, including those next to the jump, faces the camera
    assert ok[:, 310:330].sum() > 0
    np.testing.assert_allclose(n[ok][:, 2], -1.0, atol=1e-4)


def test_disparity_path_matches_depth_path() -> None:
    z, _ = _floor()
    d = CAMERA.fx * CAMERA.baseline_m / z
    zz = depth_from_disparity(d, CAMERA)
    np.testing.assert_allclose(zz[np.isfinite(z)], z[np.isfinite(z)], rtol=1e-5)
    n1 = normals_from_depth(z, CAMERA)
    n2 = normals_from_disparity(d, CAMERA)
    ok = np.all(np.isfinite(n1), axis=-1)
    np.testing.assert_allclose(n2[ok], n1[ok], atol=1e-3)
    bad = depth_from_disparity(np.array([[0.0, -1.0, np.nan, 2.0]], np.float32), CAMERA)
    assert np.isnan(bad[0, :3]).all() and np.isfinite(bad[0, 3])


def test_disparity_needs_baseline() -> None:
    from dataclasses import replace
    with pytest.raises(ValueError, match="baseline"):
        depth_from_disparity(np.ones((4, 4)), replace(CAMERA, baseline_m=0.0))


def test_components_match_unit_normals_and_backprojection() -> None:
    z, _ = _floor()
    nx, ny, nz = normal_components(z, CAMERA)
    n = normals_from_depth(z, CAMERA)
    m = np.sqrt(nx**2 + ny**2 + nz**2)
    ok = np.isfinite(m)
    np.testing.assert_allclose(n[..., 0][ok], (nx / m)[ok], atol=1e-6)
    p = backproject(z, CAMERA)
    v, u = 300, 400
    assert p[v, u, 2] == pytest.approx(z[v, u])
    assert p[v, u, 0] == pytest.approx(z[v, u] * (u - CAMERA.cx) / CAMERA.fx, rel=1e-5)


def _numpy_gradients(img: np.ndarray, window_px: tuple[int, int], max_rel_jump: float,
                     min_valid_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The plain-numpy version the compiled passes replaced (the reference of the kernels)."""
    x = np.array(img, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        x[~(np.isfinite(x) & (x > 0))] = np.nan
    h, w = x.shape
    valid = np.isfinite(x)
    x0 = np.where(valid, x, np.float32(0.0))
    lim = np.float32(2.0 * max_rel_jump) * x0
    du = np.zeros((h, w), np.float32)
    du[:, 1:-1] = x0[:, 2:] - x0[:, :-2]
    ok_u = np.zeros((h, w), bool)
    ok_u[:, 1:-1] = valid[:, 2:] & valid[:, :-2]
    ok_u &= np.abs(du) < lim
    dv = np.zeros((h, w), np.float32)
    dv[1:-1] = x0[2:] - x0[:-2]
    ok_v = np.zeros((h, w), bool)
    ok_v[1:-1] = valid[2:] & valid[:-2]
    ok_v &= np.abs(dv) < lim
    min_count = max(1.0, min_valid_fraction * window_px[0] * window_px[1])
    out = []
    for d, ok in ((du, ok_u), (dv, ok_v)):
        d = np.where(ok, d, np.float32(0.0))
        s = cv2.boxFilter(d, cv2.CV_32F, window_px, normalize=False,
                          borderType=cv2.BORDER_CONSTANT)
        n = cv2.boxFilter(ok.astype(np.float32), cv2.CV_32F, window_px, normalize=False,
                          borderType=cv2.BORDER_CONSTANT)
        with np.errstate(divide="ignore", invalid="ignore"):
            m = s / n
        m[n < min_count] = np.nan
        m *= np.float32(0.5)
        m[~valid] = np.nan
        out.append(m)
    return out[0], out[1]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), hole=st.floats(0.0, 0.8),
       kw=st.sampled_from([1, 3, 5, 21]), kh=st.sampled_from([1, 3, 7]),
       jump=st.floats(0.001, 0.5), stride=st.integers(1, 4))
def test_kernels_equal_numpy_reference(seed: int, hole: float, kw: int, kh: int, jump: float,
                                       stride: int) -> None:
    """Compiled differences / box means / components equal the numpy expressions, NaN holes,
    zero and negative values included; the strided output is the full one's column subset."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(3, 40)), int(rng.integers(3, 50))
    img = (1.0 + 0.05 * rng.standard_normal((h, w))).astype(np.float32)
    img[rng.random((h, w)) < hole] = np.nan
    img[rng.random((h, w)) < 0.05] = 0.0
    img[rng.random((h, w)) < 0.02] = -1.0
    ref_u, ref_v = _numpy_gradients(img, (kw, kh), jump, 0.4)
    gu, gv = image_gradients(img, (kw, kh), jump, 0.4)
    np.testing.assert_array_equal(gu, ref_u)
    np.testing.assert_array_equal(gv, ref_v)
    cam = CAMERA
    nx, ny, nz = normal_components(None, cam, (kw, kh), jump, disparity_px=img)
    with np.errstate(invalid="ignore"):
        x = np.where(np.isfinite(img) & (img > 0), img, np.nan).astype(np.float32)
    uu = (np.arange(w, dtype=np.float32) - np.float32(cam.cx))[None, :]
    vv = (np.arange(h, dtype=np.float32) - np.float32(cam.cy))[:, None]
    np.testing.assert_array_equal(nx, ref_u * np.float32(-cam.fx))
    np.testing.assert_array_equal(ny, ref_v * np.float32(-cam.fy))
    np.testing.assert_array_equal(nz, uu * ref_u + vv * ref_v - x)
    sx, sy, sz = normal_components(None, cam, (kw, kh), jump, disparity_px=img, stride=stride)
    for full, part in ((nx, sx), (ny, sy), (nz, sz)):
        np.testing.assert_array_equal(full[:, ::stride], part)


def test_points_and_height_match_backprojection() -> None:
    z, g = _floor()
    z = z.astype(np.float32)
    z[::7, ::5] = np.nan
    p, hs = points_and_height(z, CAMERA, g, stride=3)
    ref = backproject(z, CAMERA)
    np.testing.assert_array_equal(p, ref)
    href = -(ref.astype(np.float64) @ g)[:, ::3]
    np.testing.assert_array_equal(np.isnan(hs), np.isnan(href))
    ok = np.isfinite(href)
    np.testing.assert_allclose(hs[ok], href[ok], atol=2e-6)
    np.testing.assert_allclose(hs[ok], -1.6, atol=1e-4)  # the floor, 1.6 m below the camera


def test_sanitize_depth_equals_mask_expression() -> None:
    rng = np.random.default_rng(2)
    a = rng.random((40, 64)) * 5
    a[::3, ::7] = np.nan
    a[::5, ::3] = 0.0
    a[1, ::9] = -1.0
    a[2, ::11] = np.inf
    a0 = a.copy()
    ref = a.astype(np.float32)
    ref[~(np.isfinite(ref) & (ref > 0))] = np.nan
    out = sanitize_depth(a[:, ::2])  # a strided float64 view: copied, converted, contiguous
    np.testing.assert_array_equal(out, ref[:, ::2])
    assert out.dtype == np.float32 and out.flags.c_contiguous
    np.testing.assert_array_equal(a, a0)  # the input is not modified
