"""Staircase candidates from concurrent parallel lines (Munoz et al. 2016, Sec. 3.1)."""

from __future__ import annotations

import csv
import math

import cv2
import numpy as np
import pytest

from assistant.detect.hough import (
    depths_at,
    edge_map,
    filter_lines,
    find_candidates,
    pixel_scale,
    row_medians,
    sample_profile,
)
from assistant.settings import CandidateThresholds
from assistant.types import CameraModel
from tests.conftest import real_data

W, H = 640, 400
CAM = CameraModel(441.25, 441.25, 320.0, 200.0, W, H)
TH = CandidateThresholds()


def stair_image(n: int = 7, jump_m: float = 0.3) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """A flight seen from below: bright treads and dark risers in bands whose height grows toward
    the bottom (perspective), centred in the image, on a textured wall. Depth falls by
    ``jump_m`` per step from 5 m. Returns gray, depth, and the rows of the step edges."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(90, 140, (H, W)).astype(np.float32), (0, 0), 3)
    depth = np.full((H, W), 8.0, np.float32)
    v = 70.0
    rows = []
    for k in range(n):
        hgt = 18.0 + 5.0 * k
        v0, v1 = int(v), int(v + hgt)
        img[v0:v0 + int(hgt * 0.4), 180:460] = 200.0  # tread
        img[v0 + int(hgt * 0.4):v1, 180:460] = 60.0  # riser
        depth[v0:v1, 180:460] = 5.0 - jump_m * k
        rows += [float(v0), v0 + hgt * 0.4]
        v += hgt
    return np.clip(img, 0, 255).astype(np.uint8), depth, rows


def rotate(img: np.ndarray, deg: float, interp: int = cv2.INTER_LINEAR) -> np.ndarray:
    m = cv2.getRotationMatrix2D((CAM.cx, CAM.cy), deg, 1.0)
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=interp,
                          borderMode=cv2.BORDER_REPLICATE)


def test_pixel_scale_is_one_at_640x480_and_grows_with_size() -> None:
    assert pixel_scale(640, 480) == pytest.approx(1.0)
    assert pixel_scale(1280, 960) == pytest.approx(2.0)


def test_a_flight_gives_one_candidate_with_its_lines_midline_and_profile() -> None:
    gray, depth, rows = stair_image()
    cands = find_candidates(gray, depth, CAM, TH)
    assert cands, "no candidate on a clean flight"
    c = cands[0]
    assert len(c.lines_px) >= 5
    v_mid = (c.lines_px[:, 1] + c.lines_px[:, 3]) / 2
    assert np.all(np.diff(v_mid) > 0)  # top to bottom
    u0, v0, u1, v1 = c.midline_px
    assert abs(u0 - 320) < 30 and abs(u1 - 320) < 30 and v0 == 0 and v1 == H - 1
    assert c.profile_m.shape == (TH.profile_length,)
    assert np.nanmin(c.profile_m) >= 5.0 - 0.3 * 7 - 1e-3
    assert c.bbox_px[0] >= 160 and c.bbox_px[2] <= 480
    assert c.label is None


def test_without_depth_the_image_only_stage_still_proposes() -> None:
    gray, _, _ = stair_image()
    c = find_candidates(gray, None, CAM, TH)
    assert c and c[0].profile_m.size == 0


def test_depth_distance_limit_rejects_lines_far_apart_in_depth() -> None:
    gray, depth, _ = stair_image(jump_m=0.6)  # 0.6 m between neighbouring steps
    th = CandidateThresholds(max_depth_jump_m=0.3, min_lines=4)
    assert not find_candidates(gray, depth, CAM, th)
    assert find_candidates(gray, None, CAM, th)  # the same image without depth passes


def test_horizontal_is_measured_in_the_gravity_frame() -> None:
    gray, depth, _ = stair_image()
    roll = math.radians(35.0)  # head tilted: stair edges appear 35 deg from the image rows
    g2 = rotate(gray, math.degrees(roll))
    d2 = rotate(depth, math.degrees(roll), cv2.INTER_NEAREST)
    assert not find_candidates(g2, d2, CAM, TH, roll_rad=0.0)
    cands = find_candidates(g2, d2, CAM, TH, roll_rad=roll)
    assert cands and len(cands[0].lines_px) >= 5
    u0, v0, u1, v1 = cands[0].midline_px
    # The midpoint line follows gravity: leaning by the roll from the image column.
    assert math.atan2(u1 - u0, v1 - v0) == pytest.approx(roll, abs=math.radians(1.0))
    lines = cands[0].lines_px
    keep = filter_lines(lines, TH, W, H, roll)
    assert keep.all()


def test_pixel_thresholds_scale_with_resolution() -> None:
    gray, depth, _ = stair_image()
    big_cam = CAM.scaled(2 * W, 2 * H)
    g2 = cv2.resize(gray, (2 * W, 2 * H), interpolation=cv2.INTER_LINEAR)
    d2 = cv2.resize(depth, (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)
    a = find_candidates(gray, depth, CAM, TH)[0]
    b = find_candidates(g2, d2, big_cam, TH)[0]
    assert abs(len(a.lines_px) - len(b.lines_px)) <= 0.25 * len(a.lines_px)
    # Same flight: left, top and right of the boxes agree (the bottom may differ by a step).
    assert np.allclose(np.array(b.bbox_px)[:3] / 2.0, a.bbox_px[:3], atol=15)


def test_blank_image_and_bad_inputs() -> None:
    blank = np.full((H, W), 128, np.uint8)
    assert find_candidates(blank, None, CAM, TH) == []
    assert edge_map(blank, TH).max() == 0
    with pytest.raises(ValueError, match="camera model"):
        find_candidates(np.zeros((100, 100), np.uint8), None, CAM, TH)
    with pytest.raises(ValueError, match="depth map"):
        find_candidates(blank, np.zeros((10, 10), np.float32), CAM, TH)


def test_sample_profile_reads_invalid_depth_as_nan() -> None:
    d = np.array([[1.0, 0.0], [np.inf, 2.0]], np.float32)
    p = sample_profile(d, np.array([0.0, 0.0]), np.array([0.0, 1.0]), 2)
    assert p[0] == 1.0 and np.isnan(p[1])
    p = sample_profile(d, np.array([1.0, 0.0]), np.array([1.0, 3.0]), 4)
    assert np.isnan(p[0]) and p[1] == 2.0 and np.isnan(p[3])


def test_real_photos_proposal_rate_and_fool_rate() -> None:
    """Image-only stage on real photographs: proposals on stairs; look-alikes are expected to
    fool it (that is why candidates are validated with depth)."""
    root = real_data("stair-photos")
    hits = {"stairs": [], "none": []}
    with open(root / "labels.csv") as fh:
        for row in csv.DictReader(fh):
            img = cv2.imread(str(root / row["file"]), cv2.IMREAD_GRAYSCALE)
            s = 640.0 / max(img.shape)
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            h, w = img.shape
            cam = CameraModel(0.8 * w, 0.8 * w, w / 2, h / 2, w, h)
            hits[row["label"]].append(bool(find_candidates(img, None, cam, TH)))
    assert len(hits["stairs"]) == 6 and len(hits["none"]) == 5
    assert sum(hits["stairs"]) >= 5
    assert sum(hits["none"]) >= 2  # parallel-line look-alikes do fool the image-only stage


def test_row_medians_are_numpys_medians_row_by_row() -> None:
    rng = np.random.default_rng(3)
    for dtype in (np.float32, np.float64):
        vals = rng.uniform(0.5, 9.0, (400, 25)).astype(dtype)
        vals[rng.random(vals.shape) < 0.4] = np.nan
        vals[7] = np.nan  # a row without any value
        vals[8, :] = 2.5  # ties
        got = row_medians(vals)
        assert got.dtype == dtype
        for row, m in zip(vals, got, strict=True):
            ok = ~np.isnan(row)
            if ok.any():
                assert m == np.median(row[ok])  # exactly, not approximately
            else:
                assert np.isnan(m)


def test_depths_at_is_the_median_of_each_clipped_window() -> None:
    rng = np.random.default_rng(4)
    d = rng.uniform(1.0, 8.0, (60, 80)).astype(np.float32)
    d[rng.random(d.shape) < 0.3] = np.nan
    d[rng.random(d.shape) < 0.05] = 0.0
    d[rng.random(d.shape) < 0.05] = np.inf
    d[20:30, 30:40] = np.nan  # a window without valid depth
    u = np.r_[rng.uniform(-3.0, 83.0, 300), 35.0, 0.4, 79.9]
    v = np.r_[rng.uniform(-3.0, 63.0, 300), 25.0, 59.6, 0.0]
    got = depths_at(d, u, v, 2)
    for ui, vi, g in zip(u, v, got, strict=True):
        cu, cv = int(ui), int(vi)
        patch = d[max(0, cv - 2):max(0, min(60, cv + 3)), max(0, cu - 2):max(0, min(80, cu + 3))]
        ok = np.isfinite(patch) & (patch > 0)
        if ok.any():
            assert g == float(np.median(patch[ok]))
        else:
            assert np.isnan(g)
    assert np.isnan(depths_at(None, u, v, 2)).all()
