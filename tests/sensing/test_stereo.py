"""Host stereo: the Lucas-Kanade sub-pixel refinement that removes SGBM's pixel locking."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.pipeline import host_stereo
from assistant.sensing.stereo import refine_disparity_lk
from assistant.types import CameraModel


def _texture(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth random texture (blurred noise, gray levels 0..255, float64)."""
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)), (0, 0), 1.5)
    return (t - t.min()) / (t.max() - t.min()) * 255.0


def _pair(disp: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Left = texture; right(x) = left(x + d(x)) so that left(x) = right(x - d(x))."""
    h, w = disp.shape
    right = _texture(h, w, seed)
    xs = np.arange(w, dtype=np.float32)[None, :] - disp.astype(np.float32)
    ys = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    left = cv2.remap(right.astype(np.float32), np.ascontiguousarray(xs),
                     np.ascontiguousarray(ys), cv2.INTER_CUBIC)
    return (np.clip(left, 0, 255).astype(np.uint8), np.clip(right, 0, 255).astype(np.uint8))


def _floor_disparity(h: int, w: int) -> np.ndarray:
    """A floor seen from above: disparity growing linearly down the image (10..30 px)."""
    rows = np.linspace(10.0, 30.0, h, dtype=np.float32)[:, None]
    return np.broadcast_to(rows, (h, w)).copy()


def test_refinement_removes_integer_locking() -> None:
    """Start from the true disparity rounded to whole pixels (the worst pixel locking): the
    refined disparity is within 0.1 px (median) and no longer piles up at integers."""
    truth = _floor_disparity(120, 200)
    left, right = _pair(truth)
    locked = np.round(truth)
    out = refine_disparity_lk(left, right, locked, window=15, iterations=2)
    inner = (slice(10, -10), slice(45, -10))
    err_in = np.abs(locked - truth)[inner]
    err = np.abs(out - truth)[inner]
    assert np.median(err_in) > 0.2
    assert np.median(err) < 0.1
    frac = np.modf(out[inner])[0]
    near_integer = np.mean((frac < 0.1) | (frac > 0.9))
    assert near_integer < 0.35  # 0.2 when uniform; 1.0 for the locked input


def test_invalid_pixels_stay_invalid_and_do_not_spread() -> None:
    truth = _floor_disparity(80, 160)
    left, right = _pair(truth, seed=3)
    d = np.round(truth)
    d[30:40, 60:90] = np.nan
    d[0:5, :] = 0.0
    out = refine_disparity_lk(left, right, d, window=15)
    assert np.isnan(out[30:40, 60:90]).all()
    assert np.isnan(out[0:5, :]).all()
    ring = np.isfinite(out[25:45, 55:95])
    assert ring.sum() == ring.size - 10 * 30  # every valid neighbour keeps a value


def test_no_flying_pixels_across_a_depth_jump() -> None:
    """A near box (20 px) in front of a far wall (6 px): the window across the boundary must not
    average the two surfaces into values between them."""
    truth = np.full((100, 200), 6.0, dtype=np.float32)
    truth[:, 100:] = 20.0
    left, right = _pair(truth, seed=5)
    out = refine_disparity_lk(left, right, truth.copy(), window=15)
    between = (out > 7.5) & (out < 18.5)
    assert not between[:, 40:].any()


def test_textureless_pixels_keep_their_input() -> None:
    flat = np.full((60, 100), 128, dtype=np.uint8)
    d = np.full((60, 100), 12.0, dtype=np.float32)
    out = refine_disparity_lk(flat, flat, d)
    np.testing.assert_array_equal(out, d)


def test_bad_arguments_raise() -> None:
    a = np.zeros((10, 10), np.uint8)
    with pytest.raises(ValueError, match="equal"):
        refine_disparity_lk(a, np.zeros((10, 11), np.uint8), np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="odd"):
        refine_disparity_lk(a, a, np.zeros((10, 10), np.float32), window=4)


@settings(max_examples=15, deadline=None)
@given(shift=st.floats(0.0, 0.95), base=st.integers(5, 40))
def test_constant_subpixel_shift_is_recovered(shift: float, base: int) -> None:
    """Property: for any fronto-parallel plane, one step from the integer below the truth lands
    within 0.1 px of it."""
    truth = np.full((60, 160), base + shift, dtype=np.float32)
    left, right = _pair(truth, seed=base)
    out = refine_disparity_lk(left, right, np.floor(truth), window=15, iterations=2)
    assert abs(float(np.median(out[10:-10, 50:-10])) - (base + shift)) < 0.1


def test_host_sgbm_is_refined() -> None:
    """The pipeline's SGBM matcher refines its output: on a tilted textured floor its disparity
    is not pixel-locked (OpenCV's own is, at 4 fractional bits)."""
    cam = CameraModel(width=320, height=200, fx=220.0, fy=220.0, cx=160.0, cy=100.0,
                      baseline_m=0.075)
    truth = _floor_disparity(200, 320) * 0.8
    left, right = _pair(truth, seed=11)
    m = host_stereo(cam, 0.35, "sgbm")
    assert m.refine_window == 15
    out = m.disparity(left, right)
    inner = (slice(20, -20), slice(60, -20))
    ok = np.isfinite(out[inner])
    assert ok.mean() > 0.9
    assert np.median(np.abs(out[inner][ok] - truth[inner][ok])) < 0.1
