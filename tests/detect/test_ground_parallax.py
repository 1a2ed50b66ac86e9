"""Ground-plane parallax drops (assistant/detect/ground_parallax.py) on synthetic stereo pairs.

The pairs are ray-cast from the analytic scenes of ``stair_scene``: every pixel of the left and
of the right camera (the left moved by the baseline along its x axis) looks up a fixed random
texture at its world point, so the pair is exactly rectified and the disparity exact; a
vertical offset and a magnification can be added to the right image to test the
self-calibration.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assistant.detect.ground_parallax import (
    PairAlignment,
    align_right,
    detect_parallax_drops,
    estimate_pair_alignment,
    mount_plane,
)
from assistant.types import CameraModel
from tests.detect.stair_scene import camera_pose, render

# a SurDis-like rig: short baseline, wide lens, chest height
CAM = CameraModel(fx=350.0, fy=350.0, cx=319.5, cy=199.5, width=640, height=400,
                  baseline_m=0.03)
_TEX_M = 0.01  # texel size (m)


def _texture(seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.normal(0.0, 1.0, (1600, 1600)).astype(np.float32), (0, 0), 2.0)
    return (128.0 + 40.0 * t / t.std()).astype(np.float32)


TEX = _texture()


def _view(rects: list, T: np.ndarray) -> np.ndarray:
    """Gray image of the scene from T: the texture at each hit point (x, y on horizontal
    surfaces, x, z on the risers), 8 m x 8 m, repeated."""
    z = render(rects, T, CAM)
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    P = np.stack([(u - CAM.cx) / CAM.fx * z, (v - CAM.cy) / CAM.fy * z, z], -1) @ T[:3, :3].T
    P += T[:3, 3]
    zz = P[..., 2]
    horiz = np.abs(zz - np.round(zz / 0.01) * 0.01) < 1e-6  # tread levels are whole cm here
    a = np.where(horiz, P[..., 1], P[..., 2] + 3.0)
    mx = np.mod(P[..., 0] / _TEX_M + 800.0, 1600.0).astype(np.float32)
    my = np.mod(a / _TEX_M + 800.0, 1600.0).astype(np.float32)
    img = cv2.remap(TEX, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    img[~np.isfinite(z)] = 200.0  # sky
    return np.clip(img, 0, 255).astype(np.uint8)


def _pair(rects: list, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Tr = T.copy()
    Tr[:3, 3] = T[:3, 3] + CAM.baseline_m * T[:3, 0]
    return _view(rects, T), _view(rects, Tr)


def _kerb(y0: float, r: float) -> list:
    return [(2, 0.0, (-20.0, 20.0), (-20.0, y0)), (1, y0, (-20.0, 20.0), (-r, 0.0)),
            (2, -r, (-20.0, 20.0), (y0, 40.0))]


ALIGNED = PairAlignment(0.0, 0.0, -1, 0)


def test_alignment_self_calibration_recovers_offset_and_magnification() -> None:
    T = camera_pose(1.0, 19.0)
    left, right = _pair(_kerb(2.0, 0.15), T)
    true = PairAlignment(-1.2, 0.005, -1, 0)
    # the right image as the misaligned rig would record it: inverse of align_right
    h, w = right.shape
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    s = 1.0 + true.mag
    mx = (CAM.cx + (uu - CAM.cx) / s).astype(np.float32)
    my = (CAM.cy + (vv - true.dy0_px - CAM.cy) / s).astype(np.float32)
    bad = cv2.remap(right, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    al = estimate_pair_alignment([(left, bad)], CAM, min_std=4.0)
    assert al.disparity_sign == -1
    assert al.dy0_px == pytest.approx(true.dy0_px, abs=0.1)
    assert al.mag == pytest.approx(true.mag, abs=0.001)
    # and corrected with it, the pair is row-aligned again
    fixed = align_right(bad, CAM, al)
    err = np.abs(fixed[100:300, 100:540] - right[100:300, 100:540].astype(np.float32))
    assert float(np.median(err)) < 4.0


@pytest.mark.parametrize("y0, r", [(1.6, 0.15), (2.2, 0.12), (1.3, 0.10)])
def test_kerb_found_at_its_distance_and_height(y0: float, r: float) -> None:
    T = camera_pose(1.0, 19.0)
    res = detect_parallax_drops(*_pair(_kerb(y0, r), T), CAM, ALIGNED, mount_plane(CAM, 1.0, 19.0))
    assert res.plane is not None
    n, h = res.plane.normal_and_height(CAM)
    assert h == pytest.approx(1.0, abs=0.03)
    assert res.drops, "kerb not found"
    q = res.drops[0]
    assert q.distance_m == pytest.approx(y0, abs=0.15)
    assert q.drop_height_m == pytest.approx(r, abs=0.04)
    assert abs(q.uv0[1] - q.uv1[1]) < 10  # a horizontal image line


@pytest.mark.parametrize("pitch, height", [(19.0, 1.0), (30.0, 1.4), (12.0, 0.9)])
def test_flat_floor_and_step_up_give_no_drop(pitch: float, height: float) -> None:
    T = camera_pose(height, pitch)
    flat = [(2, 0.0, (-20.0, 20.0), (-20.0, 40.0))]
    prior = mount_plane(CAM, 1.0, 19.0)  # the prior is only a start: the fit finds the floor
    res = detect_parallax_drops(*_pair(flat, T), CAM, ALIGNED, prior)
    assert res.drops == []
    # a kerb *up* (the far side higher) is not a drop either
    up = [(2, 0.0, (-20.0, 20.0), (-20.0, 2.0)), (1, 2.0, (-20.0, 20.0), (0.0, 0.15)),
          (2, 0.15, (-20.0, 20.0), (2.0, 40.0))]
    res = detect_parallax_drops(*_pair(up, T), CAM, ALIGNED, prior)
    assert res.drops == []


def test_bad_input_is_reported() -> None:
    img = np.zeros((100, 100), np.uint8)
    with pytest.raises(ValueError, match="camera expects"):
        detect_parallax_drops(img, img, CAM, ALIGNED, mount_plane(CAM, 1.0, 19.0))
    with pytest.raises(ValueError, match="no stereo pair"):
        estimate_pair_alignment([(img, img)], CAM)
