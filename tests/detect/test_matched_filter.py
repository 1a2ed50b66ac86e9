"""Matched-filter costs C1 / C2 (Harms et al. 2015, eqs. 2-4) against a brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.detect.matched_filter import (
    flat_window_px,
    matched_filter_costs,
    riser_window_px,
    window_maps,
    window_px,
)
from tests.detect.stair_scene import CAMERA


def _reference(i_delta: np.ndarray, s_px: np.ndarray, frac: float,
               s_flat: np.ndarray | None = None,
               s_vert: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Direct loop over pixels of eqs. 2-3 (the definition, slow); the flat side (below for
    C1, above for C2) spans ``s_flat`` if given, the vertical side ``s_vert``."""
    h, w = i_delta.shape
    s_flat = s_px if s_flat is None else s_flat
    s_vert = s_px if s_vert is None else s_vert
    c1 = np.full((h, w), np.nan)
    c2 = np.full((h, w), np.nan)

    def window(v: int, u: int, n_above: int, n_below: int) -> tuple[np.ndarray, np.ndarray] | None:
        above = i_delta[max(v - n_above, 0):v, u]
        below = i_delta[v + 1:v + 1 + n_below, u]
        above = above[np.isfinite(above)]
        below = below[np.isfinite(below)]
        if len(above) < max(frac * n_above, 1.0) or len(below) < max(frac * n_below, 1.0):
            return None
        return above, below

    for v in range(h):
        for u in range(w):
            s = int(s_px[v, u])
            if s <= 0:
                continue
            half = max((int(s_vert[v, u]) + 1) // 2, 1)
            half_flat = max((int(s_flat[v, u]) + 1) // 2, 1)
            ab = window(v, u, half, half_flat)
            if ab is not None:
                c1[v, u] = 0.5 * (np.mean(ab[1] ** 2) + np.mean((1 - ab[0]) ** 2))
            ab = window(v, u, half_flat, half)
            if ab is not None:
                c2[v, u] = 0.5 * (np.mean((1 - ab[1]) ** 2) + np.mean(ab[0] ** 2))
    return c1, c2


def test_vectorised_equals_definition() -> None:
    rng = np.random.default_rng(0)
    i = rng.random((40, 13)).astype(np.float32)
    i[rng.random(i.shape) < 0.15] = np.nan
    s = rng.integers(0, 12, size=i.shape).astype(np.int32)
    out = matched_filter_costs(i, s, 0.5)
    r1, r2 = _reference(i, s, 0.5)
    np.testing.assert_array_equal(np.isnan(out.c1), np.isnan(r1))
    ok = np.isfinite(r1)
    np.testing.assert_allclose(out.c1[ok], r1[ok], atol=1e-5)
    np.testing.assert_allclose(out.c2[ok], r2[ok], atol=1e-5)


def test_flat_window_equals_definition() -> None:
    rng = np.random.default_rng(1)
    i = rng.random((40, 13)).astype(np.float32)
    i[rng.random(i.shape) < 0.15] = np.nan
    s = rng.integers(0, 12, size=i.shape).astype(np.int32)
    sf = np.minimum(s, rng.integers(1, 12, size=i.shape)).astype(np.int32)
    out = matched_filter_costs(i, s, 0.5, sf)
    r1, r2 = _reference(i, s, 0.5, sf)
    for got, ref in ((out.c1, r1), (out.c2, r2)):
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
        ok = np.isfinite(ref)
        np.testing.assert_allclose(got[ok], ref[ok], atol=1e-5)


def test_flat_window_is_the_tread_foreshortening() -> None:
    """Level camera: a vertical surface moves fy / Z rows per metre at every row, a horizontal
    one ``(v - cy) / fy`` times that, so the flat side is s_p tan(depression) (at least s_min,
    at most s_p); straight ahead (the horizon) a tread is seen edge-on."""
    cam = CAMERA
    g = np.array([0.0, 1.0, 0.0])
    s = np.full((cam.height, cam.width // 4), 40, np.int32)
    sf = flat_window_px(s, cam, g, stride=4, s_min=2)
    for v in (0, 150, 199, 250, 300, 399):
        for j in (0, 40, 80, 159):
            xp = (4 * j - cam.cx) / cam.fx
            ratio = min(abs(v - cam.cy) / cam.fy / np.hypot(1.0, xp), 1.0)
            assert sf[v, j] == max(2, int(np.rint(40 * ratio)))
    # pitched down 30 deg: at the image centre the ratio is tan(30 deg)
    p = np.radians(30.0)
    g = np.array([0.0, np.cos(p), np.sin(p)])
    sf = flat_window_px(np.full((cam.height, cam.width), 40, np.int32), cam, g)
    v, u = int(cam.cy + 0.5), int(cam.cx + 0.5)
    assert abs(sf[v, u] - 40 * np.tan(p)) <= 1.0
    assert np.all(sf <= 40) and np.all(sf >= 2)


def test_riser_window_equals_definition() -> None:
    rng = np.random.default_rng(2)
    i = rng.random((40, 13)).astype(np.float32)
    i[rng.random(i.shape) < 0.15] = np.nan
    s = rng.integers(0, 12, size=i.shape).astype(np.int32)
    sf = np.minimum(s, rng.integers(1, 12, size=i.shape)).astype(np.int32)
    sv = np.minimum(s, rng.integers(1, 12, size=i.shape)).astype(np.int32)
    out = matched_filter_costs(i, s, 0.5, sf, sv)
    r1, r2 = _reference(i, s, 0.5, sf, sv)
    for got, ref in ((out.c1, r1), (out.c2, r2)):
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
        ok = np.isfinite(ref)
        np.testing.assert_allclose(got[ok], ref[ok], atol=1e-5)


def test_riser_window_is_the_inverse_foreshortening() -> None:
    """Level camera: the vertical side is shortened only where a tread is seen better than a
    riser (more than 45 deg below the horizon), to s_p / tan(depression); pitched down 60 deg
    (looking down at the first steps of a flight) the image centre gets s_p / tan(60 deg), and
    where the flat side is shortened the vertical one is not."""
    cam = CAMERA
    g = np.array([0.0, 1.0, 0.0])
    s = np.full((cam.height, cam.width // 4), 40, np.int32)
    sv = riser_window_px(s, cam, g, stride=4, s_min=2)
    sf = flat_window_px(s, cam, g, stride=4, s_min=2)
    for v in (0, 150, 199, 250, 300, 399):
        for j in (0, 40, 80, 159):
            xp = (4 * j - cam.cx) / cam.fx
            t = abs(v - cam.cy) / cam.fy / np.hypot(1.0, xp)
            ratio = 1.0 if t < 1e-12 else min(1.0 / t, 1.0)
            assert sv[v, j] == max(2, int(np.rint(40 * ratio)))
    assert np.all((sv == 40) | (sf == 40))
    p = np.radians(60.0)
    g = np.array([0.0, np.cos(p), np.sin(p)])
    sv = riser_window_px(np.full((cam.height, cam.width), 40, np.int32), cam, g)
    v, u = int(cam.cy + 0.5), int(cam.cx + 0.5)
    assert abs(sv[v, u] - 40 / np.tan(p)) <= 1.0
    assert np.all(sv <= 40) and np.all(sv >= 2)


def test_step_profiles_give_minima_at_the_edge() -> None:
    h = 100
    col = np.zeros(h, np.float32)
    col[:50] = 1.0  # vertical above row 50, flat from row 50 down: a concave edge at 49.5
    i = np.tile(col[:, None], (1, 3))
    s = np.full(i.shape, 20, np.int32)
    out = matched_filter_costs(i, s)
    assert int(np.nanargmin(out.c1[:, 1])) in (49, 50)
    assert np.nanmin(out.c1[:, 1]) < 0.03
    assert np.nanmin(out.c2[:, 1]) > 0.4  # no convex edge anywhere
    out2 = matched_filter_costs(1.0 - i, s)  # flat above, vertical below: convex
    assert int(np.nanargmin(out2.c2[:, 1])) in (49, 50)
    assert np.nanmin(out2.c1[:, 1]) > 0.4


def test_uniform_surfaces_cost_one_half() -> None:
    for val in (0.0, 1.0):
        out = matched_filter_costs(np.full((30, 4), val, np.float32), np.full((30, 4), 6))
        ok = np.isfinite(out.c1)
        assert ok.sum() > 0
        np.testing.assert_allclose(out.c1[ok], 0.5, atol=1e-6)
        np.testing.assert_allclose(out.c2[ok], 0.5, atol=1e-6)


def test_window_eq4_depth_and_disparity_agree() -> None:
    z = np.array([[1.0, 2.0, 4.0, np.nan]], np.float32)
    s_depth = window_px(CAMERA, 0.2, depth_m=z, s_min=1, s_max=500)
    d = CAMERA.fx * CAMERA.baseline_m / z
    s_disp = window_px(CAMERA, 0.2, disparity_px=d, s_min=1, s_max=500)
    np.testing.assert_array_equal(s_depth, [[80, 40, 20, 0]])
    np.testing.assert_array_equal(s_disp, s_depth)
    clipped = window_px(CAMERA, 0.2, depth_m=z, s_min=30, s_max=50)
    np.testing.assert_array_equal(clipped, [[50, 40, 30, 0]])
    with pytest.raises(ValueError):
        window_px(CAMERA, 0.2)


def _array_reference(i_delta: np.ndarray, s_px: np.ndarray,
                     frac: float) -> tuple[np.ndarray, np.ndarray]:
    """The plain-numpy cumulative-sum version the compiled kernel replaced (float32 cumsums,
    one gather per half window), kept here as the reference of the kernel."""
    h, w = i_delta.shape
    valid = np.isfinite(i_delta)
    x = np.where(valid, i_delta, 0).astype(np.float32)
    cs = [np.zeros((h + 1, w), np.float32) for _ in range(3)]
    np.cumsum(x, axis=0, out=cs[0][1:])
    np.cumsum(x * x, axis=0, out=cs[1][1:])
    np.cumsum(valid.view(np.uint8), axis=0, out=cs[2][1:], dtype=np.float32)
    half = np.where(s_px > 0, np.maximum((s_px + 1) // 2, 1), 0)
    rows = np.arange(h)[:, None]
    cols = np.arange(w)[None, :]
    a = np.maximum(rows - half, 0)
    b = np.minimum(rows + 1 + half, h)
    am, aq, an = (c[:-1] - c[a, cols] for c in cs)
    bm, bq, bn = (c[b, cols] - c[1:] for c in cs)
    need = np.maximum(np.float32(frac) * half, 1.0)
    bad = (half == 0) | (an < need) | (bn < need)
    with np.errstate(divide="ignore", invalid="ignore"):
        c1 = (np.float32(1.0) - np.float32(2.0) * (am / an) + aq / an + bq / bn) * np.float32(0.5)
        c2 = (np.float32(1.0) - np.float32(2.0) * (bm / bn) + bq / bn + aq / an) * np.float32(0.5)
    c1[bad] = np.nan
    c2[bad] = np.nan
    return c1, c2


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), hole=st.floats(0.0, 0.9), frac=st.floats(0.0, 1.0),
       h=st.integers(1, 60), w=st.integers(1, 9))
def test_kernel_equals_numpy_cumsums(seed: int, hole: float, frac: float, h: int, w: int) -> None:
    rng = np.random.default_rng(seed)
    i = rng.random((h, w)).astype(np.float32)
    i[rng.random(i.shape) < hole] = np.nan
    s = rng.integers(0, 30, size=i.shape).astype(np.int32)
    out = matched_filter_costs(i, s, frac)
    r1, r2 = _array_reference(i, s, frac)
    np.testing.assert_array_equal(np.isnan(out.c1), np.isnan(r1))
    np.testing.assert_array_equal(np.isnan(out.c2), np.isnan(r2))
    ok = np.isfinite(r1)
    np.testing.assert_allclose(out.c1[ok], r1[ok], rtol=0, atol=2e-6)
    np.testing.assert_allclose(out.c2[ok], r2[ok], rtol=0, atol=2e-6)


def test_window_kernel_equals_formula() -> None:
    rng = np.random.default_rng(3)
    d = (rng.random((30, 40)) * 90).astype(np.float32)
    d[rng.random(d.shape) < 0.2] = np.nan
    d[0, :5] = [0.0, -1.0, np.inf, 1e-6, 1e6]
    s = window_px(CAMERA, 0.2, disparity_px=d, s_min=2, s_max=120)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(d) & (d > 0)
        ref = np.where(ok, np.clip(np.rint(d * np.float32(0.2 / CAMERA.baseline_m)), 2, 120), 0)
    np.testing.assert_array_equal(s, ref.astype(np.int32))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(CAMERA.fx * CAMERA.baseline_m) / d
    s = window_px(CAMERA, 0.2, depth_m=z, s_min=3, s_max=50)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(z) & (z > 0)
        ref = np.where(ok, np.clip(np.rint(np.float32(CAMERA.fy * 0.2) / z), 3, 50), 0)
    np.testing.assert_array_equal(s, ref.astype(np.int32))


@pytest.mark.parametrize("pitch_deg,stride", [(0.0, 1), (30.0, 2), (60.0, 2), (-20.0, 3)])
def test_window_maps_equal_the_three_windows(pitch_deg: float, stride: int) -> None:
    """The one-pass window maps are exactly eq. 4, the flat and the riser window."""
    rng = np.random.default_rng(int(pitch_deg) + 100)
    h, w = 60, 80
    d = (rng.random((h, w)) * 90).astype(np.float32)
    d[rng.random(d.shape) < 0.2] = np.nan
    d[0, :4] = [0.0, -1.0, np.inf, 1e-6]
    a = np.radians(pitch_deg)
    g = np.array([0.05, np.cos(a), np.sin(a)])
    with np.errstate(divide="ignore"):
        z = np.float32(CAMERA.fx * CAMERA.baseline_m) / d
    for src in ("disparity", "depth"):
        kw = {"disparity_px": d} if src == "disparity" else {"depth_m": z}
        with np.errstate(divide="ignore"):
            s0 = window_px(CAMERA, 0.2, s_min=2, s_max=120, **kw)
            s, sf, sv = window_maps(CAMERA, 0.2, g, s_min=2, s_max=120, stride=stride,
                                    side_min=7, **kw)
        np.testing.assert_array_equal(s, s0)
        np.testing.assert_array_equal(sf, flat_window_px(s0, CAMERA, g, stride, 7))
        np.testing.assert_array_equal(sv, riser_window_px(s0, CAMERA, g, stride, 7))
        _, nf, nv = window_maps(CAMERA, 0.2, g, s_min=2, s_max=120, stride=stride,
                                side_min=7, flat=False, vert=False, **kw)
        assert nf is None and nv is None
