"""Tread-line regions (detect/tread_lines.py): full-resolution step lines, metric length."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from assistant.detect.hough import find_candidates, line_sets, set_lines
from assistant.detect.tread_lines import (
    chain_segments,
    line_depths,
    shortest_line_px,
    tread_candidates,
    tread_edge_maps,
    tread_lines,
    tread_regions,
)
from assistant.settings import CandidateThresholds, EscalatorThresholds
from assistant.track.escalator_tracker import EscalatorTracker
from tests.detect.stair_scene import OAKD_CAMERA

CAM = OAKD_CAMERA
TH = EscalatorThresholds()
TC = CandidateThresholds()


def scene(belt_m: float = 0.6, z_m: float = 5.5, rows: tuple[int, ...] = (100, 112, 125, 139),
          seed: int = 0, roll_deg: float = 0.0, floor_lines: bool = False
          ) -> tuple[np.ndarray, np.ndarray]:
    """A noisy gray image with bright tread lines (2 px thick) ``belt_m`` wide at depth ``z_m``
    centred on column 320 on ``rows``, turned by ``roll_deg`` about the principal point; depth
    ``z_m`` everywhere (NaN nowhere). ``floor_lines``: long lines across the whole image too."""
    rng = np.random.default_rng(seed)
    img = np.clip(90 + 6 * rng.standard_normal((CAM.height, CAM.width)), 0, 255)
    half = belt_m * CAM.fx / z_m / 2
    s, c = math.sin(math.radians(roll_deg)), math.cos(math.radians(roll_deg))
    vv, uu = np.mgrid[0:CAM.height, 0:CAM.width].astype(np.float64)
    # coordinates in the gravity frame (the rows of the gravity-aligned image)
    du, dv = uu - CAM.cx, vv - CAM.cy
    gu, gv = c * du - s * dv + CAM.cx, s * du + c * dv + CAM.cy
    for r in rows:
        img[(np.abs(gv - r) < 1.0) & (np.abs(gu - 320) <= half)] = 135
    if floor_lines:
        for r in (300, 330, 362):
            img[np.abs(gv - r) < 1.0] = 135
    return img.astype(np.uint8), np.full((CAM.height, CAM.width), z_m, np.float32)


def test_shortest_line_is_a_belt_at_the_far_end_of_the_range() -> None:
    assert shortest_line_px(CAM, TH) == pytest.approx(
        TH.tread_belt_min_m * CAM.fx / TH.tread_max_depth_m)


def test_edge_maps_keep_rising_and_falling_edges_apart() -> None:
    gray, _ = scene(rows=(150,))
    rising, falling = tread_edge_maps(gray, 9, TH.tread_noise_sigmas)
    cols = slice(300, 340)
    assert rising[148:151, cols].any(axis=0).mean() > 0.8
    assert falling[150:153, cols].any(axis=0).mean() > 0.8
    # the noise of the floor gives (almost) nothing at five sigmas
    assert rising[250:, :].mean() < 0.002 and falling[250:, :].mean() < 0.002
    half = tread_edge_maps(gray, 9, TH.tread_noise_sigmas, col_step=2)[0]
    assert half.shape == (400, 320)


def test_chain_segments_fit_tilted_chains_and_bridge_gaps() -> None:
    e = np.zeros((100, 200), bool)
    u = np.arange(20, 120)
    e[np.rint(40 + 0.1 * (u - 20)).astype(int), u] = True  # a line 100 px long, slope 0.1
    e[40:60, 150] = True  # a vertical chain: not a line
    e[80, 20:60] = True
    e[80, 62:100] = True  # a gap of 2 px
    segs = chain_segments(e, 30.0, math.tan(math.radians(25)), 2)
    assert len(segs) == 2
    top = segs[np.argmin(segs[:, 1])]
    assert top[0] == pytest.approx(20, abs=0.5) and top[2] == pytest.approx(119, abs=0.5)
    assert top[1] == pytest.approx(40, abs=0.7) and top[3] == pytest.approx(50, abs=0.7)
    low = segs[np.argmax(segs[:, 1])]
    assert low[0] == pytest.approx(20, abs=0.5) and low[2] == pytest.approx(99, abs=0.5)
    # without bridging the gap, two pieces too short for 45 px
    assert len(chain_segments(e, 45.0, 1.0, 0)) == 1


def test_line_depths_median_and_invalid() -> None:
    d = np.full((50, 50), 3.0, np.float32)
    d[:, 25:] = np.nan
    z = line_depths(np.array([[0, 10, 20, 10], [30, 10, 49, 10], [10, 20, 40, 20]]), d)
    assert z[0] == pytest.approx(3.0) and math.isnan(z[1]) and z[2] == pytest.approx(3.0)


def test_far_narrow_belt_gives_one_region_on_its_lines() -> None:
    gray, depth = scene()
    lines, z, length = tread_lines(gray, depth, CAM, TC, TH)
    assert len(lines) >= 4
    assert np.allclose(z, 5.5)
    assert (length >= TH.tread_belt_min_m).all() and (length <= 0.65).all()
    regions = tread_regions(gray, depth, CAM, TC, TH)
    assert len(regions) == 1
    u0, v0, u1, v1 = regions[0]
    half = 0.6 * CAM.fx / 5.5 / 2
    assert 320 - half - 3 <= u0 < 320 and 320 < u1 <= 320 + half + 3  # the belt's span
    assert v0 <= 112 <= v1 and v0 <= 125 <= v1
    # the Hough candidates (half size, 5x5 blur, 30 px minimum) find no set there
    assert find_candidates(gray, depth, CAM, TC) == []


def test_the_length_limit_is_metric() -> None:
    # the same 0.6 m belt nearer is longer in pixels but passes; a 0.2 m stroke at 5.5 m
    # (shorter than a belt) and the same lines at 12 m (beyond the range) do not
    near_gray, near_depth = scene(z_m=4.0, rows=(150, 166, 184, 204))
    assert len(tread_regions(near_gray, near_depth, CAM, TC, TH)) == 1
    # nearer than tread_min_depth_m the Hough candidates see the steps: none here
    near_gray, near_depth = scene(z_m=3.0, rows=(150, 170, 192, 216))
    assert tread_regions(near_gray, near_depth, CAM, TC, TH) == []
    assert len(tread_regions(near_gray, near_depth, CAM, TC,
                             dataclasses.replace(TH, tread_min_depth_m=0.0))) == 1
    short_gray, short_depth = scene(belt_m=0.2)
    assert tread_regions(short_gray, short_depth, CAM, TC, TH) == []
    far_gray, _ = scene()
    assert tread_regions(far_gray, np.full((400, 640), 12.0, np.float32), CAM, TC, TH) == []
    # a floor's lines across the image are longer than any belt
    wide = dataclasses.replace(TH, tread_belt_max_m=1.2)
    gray, depth = scene(rows=(), floor_lines=True)
    assert tread_regions(gray, depth, CAM, TC, wide) == []


def test_a_rolled_camera_sees_the_same_set() -> None:
    for roll_deg in (8.0, -15.0):
        gray, depth = scene(roll_deg=roll_deg)
        cands = tread_candidates(gray, depth, CAM, TC, TH, roll_rad=math.radians(roll_deg))
        assert len(cands) == 1 and len(cands[0].lines_px) >= 4
        # the lines come back in image pixels, tilted by the roll
        ln = cands[0].lines_px
        ang = np.degrees(np.arctan2(ln[:, 3] - ln[:, 1], ln[:, 2] - ln[:, 0]))
        assert np.allclose(ang, -roll_deg, atol=2.5)


def test_line_sets_is_the_grouping_of_find_candidates() -> None:
    lines = np.array([[280, 100, 360, 100], [282, 120, 358, 121], [284, 142, 356, 142.0]])
    depth = np.full((400, 640), 4.0, np.float32)
    (c,) = line_sets(lines, depth, CAM, TC)
    assert c.lines_px.shape == (3, 4) and c.bbox_px[1] == 100 and len(c.profile_m) == 376
    assert line_sets(lines[:2], depth, CAM, TC) == []


def test_bad_input_is_named() -> None:
    gray, depth = scene()
    with pytest.raises(ValueError, match="camera model"):
        tread_lines(gray[:, :320], depth, CAM, TC, TH)
    with pytest.raises(ValueError, match="depth map"):
        tread_lines(gray, depth[:, :320], CAM, TC, TH)


def test_tracker_starts_tread_regions_only_when_enabled() -> None:
    gray, depth = scene()
    g = np.array([0.0, 1.0, 0.0])
    off = EscalatorTracker(dataclasses.replace(TH, tread_candidates=False), CAM, 15.0)
    assert off.update(gray, [], 0, depth_m=depth, gravity_cam=g) == []
    on = EscalatorTracker(dataclasses.replace(TH, tread_candidates=True), CAM, 15.0)
    states = on.update(gray, [], 0, depth_m=depth, gravity_cam=g)
    assert len(states) == 1 and on.tracks[0].from_treads and not states[0].moving
    # the same place again: the region is kept, not duplicated
    assert len(on.update(gray, [], 66_666_667, depth_m=depth, gravity_cam=g)) == 1
    # every 2nd frame only
    two = EscalatorTracker(dataclasses.replace(TH, tread_candidates=True, tread_every=2,
                                               tread_carry=False, keep_s=0.0), CAM, 15.0)
    assert len(two.update(gray, [], 0, depth_m=depth, gravity_cam=g)) == 1
    assert two.update(gray, [], 66_666_667, depth_m=depth, gravity_cam=g) == []


def test_a_held_moving_verdict_ends_when_its_direction_turns() -> None:
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    tr = EscalatorTracker(TH, CAM)
    t = RegionTrack(0, (250, 150, 400, 200), 0)
    rng = np.random.default_rng(0)

    def rates(rate: float, k0: int) -> deque:
        return deque((k0 + k, rate + rng.normal(0, 1.0), float("nan"), 0.0, float("nan"),
                      float("nan"), 0.0) for k in range(10))

    t.slopes = deque((k, 0.6, "up") for k in range(10))  # an up flight
    t.rates = rates(-12.0, 0)  # rising in the image: moving away, up
    first = tr._state(t, None)
    assert first.moving and first.direction == "up"
    # the region slides onto something else whose rate has the other sign: above half the
    # threshold, the hysteresis alone would keep it moving, now called "down"
    t.rates = rates(+3.0, 10)
    assert not tr._state(t, None).moving
    assert not tr._state(t, None).moving  # and it is no held verdict any more


def test_chain_segments_extent_is_opencvs_component_statistics() -> None:
    """The chains' column extent is taken from their pixel lists: it must be the LEFT / WIDTH
    that cv2.connectedComponentsWithStats gives (random sparse maps with short strokes)."""
    import cv2

    rng = np.random.default_rng(5)
    for trial in range(20):
        e = rng.random((120, 160)) < 0.004
        for _ in range(12):  # horizontal strokes with small gaps, some long enough
            v, u, n = rng.integers(0, 120), rng.integers(0, 150), rng.integers(3, 60)
            e[v, u:u + n] = True
            e[v, min(159, u + n // 2)] = trial % 2 == 0
        gap = 1 + trial % 3
        segs = chain_segments(e, 12.0, 0.5, gap)
        joined = cv2.dilate(e.astype(np.uint8), np.ones((1, 2 * gap + 1), np.uint8))
        n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
        wide = stats[1:, cv2.CC_STAT_WIDTH] >= 12.0 + 2 * gap
        # every segment spans a wide component's columns less the bridging (clipped)
        left = stats[1:, cv2.CC_STAT_LEFT][wide]
        right = left + stats[1:, cv2.CC_STAT_WIDTH][wide] - 1
        spans = set(zip(np.maximum(0, left + gap).tolist(),
                        np.minimum(159, right - gap).tolist(), strict=True))
        got = set(zip(segs[:, 0].astype(int).tolist(), segs[:, 2].astype(int).tolist(),
                      strict=True))
        assert got <= spans and len(segs) >= 1


def test_tread_regions_are_the_regions_of_tread_candidates() -> None:
    """tread_regions groups the lines without the candidates' depth profiles
    (``hough.set_lines``): the same sets, the same order, the same boxes as
    steps_region of tread_candidates, with two sets and a rolled camera too."""
    from assistant.detect.escalator import steps_region

    two = dataclasses.replace(TH, tread_max_regions=5)
    for kw in ({}, {"roll_deg": 8.0}, {"rows": (100, 112, 125, 139, 250, 262, 275)}):
        roll = math.radians(kw.get("roll_deg", 0.0))
        gray, depth = scene(**kw)
        cands = tread_candidates(gray, depth, CAM, TC, two, roll_rad=roll)
        assert cands
        assert tread_regions(gray, depth, CAM, TC, two, roll_rad=roll) == \
            [steps_region(c, two, CAM.width, CAM.height) for c in cands]
    lines = np.array([[280, 100, 360, 100], [282, 120, 358, 121], [284, 142, 356, 142.0]])
    depth = np.full((400, 640), 4.0, np.float32)
    (seg,) = set_lines(lines, depth, CAM, TC)
    (c,) = line_sets(lines, depth, CAM, TC)
    assert np.array_equal(seg, c.lines_px)


def test_edge_noise_level_is_numpys_median() -> None:
    from assistant.detect.tread_lines import _int_median

    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 6400):
        a = rng.integers(0, 900, size=(n, 1)).astype(np.int16)
        assert _int_median(a) == float(np.median(a))


def test_tread_carry_skips_only_frames_with_the_walkers_motion(monkeypatch) -> None:
    """tread_carry: frames without a measured walker motion (nothing tested) always look for
    tread lines; of the frames with it, every tread_every-th looks and the others place the
    last look's boxes again (moved with that motion), so the region stays seen."""
    import assistant.track.escalator_tracker as et
    from assistant.detect.escalator import WalkerMotion

    gray, depth = scene()
    g = np.array([0.0, 1.0, 0.0])
    calls: list[int] = []
    real = et.tread_regions

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(et, "tread_regions", counted)
    th = dataclasses.replace(TH, tread_candidates=True, tread_every=2, tread_carry=True,
                             keep_s=0.0)
    tr = EscalatorTracker(th, CAM, 15.0)
    dt = 66_666_667
    for k in range(3):  # no flight, no walker motion: a look every frame
        assert len(tr.update(gray, [], k * dt, depth_m=depth, gravity_cam=g)) == 1
    assert len(calls) == 3
    box = tr.tracks[0].region
    # the region is now a flight under test: the walker's motion is measured every frame
    monkeypatch.setattr(EscalatorTracker, "_flight_of", lambda self, t: "up")
    monkeypatch.setattr(EscalatorTracker, "_walker_motion",
                        lambda self, *a, **k: WalkerMotion("none"))
    seen = []
    for k in range(3, 7):
        tr.update(gray, [], k * dt, depth_m=depth, gravity_cam=g)
        seen.append(tr.tracks[0].last_seen_ns == k * dt)
    assert len(calls) == 3 + 2  # looks on the 1st and 3rd frame with motion
    assert all(seen) and tr.tracks[0].region == box  # carried ("none" moves nothing), seen
    # without tread_carry the skipped frames place nothing
    calls.clear()
    plain = EscalatorTracker(dataclasses.replace(th, tread_carry=False), CAM, 15.0)
    for k in range(4):
        plain.update(gray, [], k * dt, depth_m=depth, gravity_cam=g)
    assert len(calls) == 2
