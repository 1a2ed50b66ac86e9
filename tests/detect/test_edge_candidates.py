"""Escalator test regions from stair edges and from drops in the depth map (edge_candidates)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from assistant.detect.edge_candidates import (
    drop_regions,
    edge_regions,
    incline_map,
    incline_regions,
    usable_edges,
)
from assistant.pipeline import nominal_gravity_cam, synthetic_floor_depth
from assistant.settings import EscalatorThresholds
from assistant.track.escalator_tracker import EscalatorTracker
from assistant.types import LineSegment3D
from tests.detect.stair_scene import OAKD_CAMERA

CAM = OAKD_CAMERA
G_LEVEL = np.array([0.0, 1.0, 0.0])  # camera level: gravity along +y


def seg(u0: float, u1: float, v: float, z: float = 4.0, kind: str = "convex",
        dv: float = 0.0, dy_m: float = 0.0) -> LineSegment3D:
    """A segment seen at depth ``z`` between image columns u0..u1 on row v (level camera)."""
    def back(u: float, vv: float) -> np.ndarray:
        return np.array([(u - CAM.cx) / CAM.fx * z, (vv - CAM.cy) / CAM.fy * z, z])

    p0, p1 = back(u0, v), back(u1, v + dv)
    p1[1] += dy_m
    return LineSegment3D(p0, p1, kind, uv0=(u0, v), uv1=(u1, v + dv))  # type: ignore[arg-type]


def test_edge_regions_filter_and_group() -> None:
    th = EscalatorThresholds()
    good = [seg(280, 360, 150), seg(285, 355, 170, z=3.8)]  # two stacked nosings
    bad = [seg(100, 104, 100),  # too short (4 px)
           seg(400, 480, 300, z=12.0),  # too far
           seg(500, 560, 80, kind="concave"),  # not a kind that starts regions
           seg(100, 160, 300, dy_m=0.5)]  # steep in 3D: not a step edge
    assert usable_edges(bad, th, 640, 400, G_LEVEL) == []
    regions = edge_regions(good + bad, th, 640, 400, G_LEVEL)
    assert len(regions) == 1
    u0, v0, u1, v1 = regions[0]
    s = math.hypot(640, 400) / 800.0
    assert abs((u0 + u1) / 2 - 320) <= 3 and abs((v0 + v1) / 2 - 160) <= 3
    assert abs((u1 - u0) - 150 * s) <= 2 and abs((v1 - v0) - 50 * s) <= 2
    # clipped to the edges' extent on request
    clipped = edge_regions(good, dataclasses.replace(th, edge_clip_span=True), 640, 400)
    assert clipped[0][0] >= 280 and clipped[0][2] <= 361


def test_edge_regions_separate_groups_and_limit() -> None:
    th = EscalatorThresholds()
    segs = [seg(40, 120, 100), seg(300, 380, 250, z=3.0), seg(500, 600, 60, z=6.0)]
    assert len(edge_regions(segs, th, 640, 400, G_LEVEL)) == 3
    two = edge_regions(segs, th, 640, 400, G_LEVEL, max_regions=2)
    assert len(two) == 2
    assert two[0][0] >= 450  # the longest edge first
    assert edge_regions([], th, 640, 400) == []


def test_drop_regions_floor_that_ends() -> None:
    th = EscalatorThresholds()
    pitch = 25.0
    g = nominal_gravity_cam(pitch)
    floor = synthetic_floor_depth(CAM, 1.5, pitch)
    # horizontal distance of each pixel's floor point; beyond 4 m the floor is gone (no depth)
    v = np.arange(CAM.height, dtype=np.float64)
    ry = (v - CAM.cy) / CAM.fy
    fwd = np.array([0.0, -g[2], g[1]])
    dist = floor * (ry * fwd[1] + fwd[2])[:, None]
    ends = floor.copy()
    ends[dist > 4.0] = np.nan
    regions = drop_regions(ends, CAM.K, g, th)
    assert len(regions) == 1
    u0, v0, u1, v1 = regions[0]
    v_edge = int(np.nanmax(np.where(np.isnan(ends[:, 320]))[0]))  # last row without floor
    assert v0 <= v_edge + 4 <= v1
    assert v_edge - v0 < (v1 - v0) / 2  # most of the region is the level surface before it
    # the floor that goes on (to the depth range) is no drop
    assert drop_regions(floor, CAM.K, g, th) == []
    # a floor that ends beyond drop_max_depth_m: not looked at
    far = floor.copy()
    far[dist > 7.0] = np.nan
    assert drop_regions(far, CAM.K, g, th) == []


def test_tracker_starts_regions_on_edges_only_when_enabled() -> None:
    rng = np.random.default_rng(0)
    gray = rng.integers(0, 255, (400, 640), dtype=np.uint8)
    segs = [seg(280, 360, 150)]
    off = EscalatorTracker(EscalatorThresholds(), CAM, 15.0)
    assert off.update(gray, [], 0, edge_segments=segs) == []
    on = EscalatorTracker(dataclasses.replace(EscalatorThresholds(), edge_candidates=True),
                          CAM, 15.0)
    states = on.update(gray, [], 0, edge_segments=segs)
    assert len(states) == 1 and states[0].candidate is None and not states[0].moving
    assert on.tracks[0].from_edges
    # the same place again: the region is kept, not duplicated
    assert len(on.update(gray, [], 66_666_667, edge_segments=segs)) == 1


def incline_depth(start_m: float = 4.0, deg: float = 30.0, cam_h: float = 1.5,
                  noise_rel: float = 0.0, seed: int = 0, u_span: tuple[int, int] = (240, 400)
                  ) -> np.ndarray:
    """Depth of a level camera ``cam_h`` above a floor; in columns ``u_span`` a flight rising at
    ``deg`` from ``start_m`` ahead (a ramp through the step nosings); depth noise of
    ``noise_rel`` * z^2 (stereo: along the rays)."""
    v = (np.arange(CAM.height) + 0.5 - CAM.cy) / CAM.fy
    y = np.broadcast_to(v[:, None], (CAM.height, CAM.width))
    with np.errstate(divide="ignore"):
        z_floor = np.where(y > 1e-6, cam_h / y, np.nan)
        t = math.tan(math.radians(deg))
        z_ramp = (cam_h + start_m * t) / (y + t)
    z = z_floor.copy()
    u = np.arange(CAM.width)
    cols = (u >= u_span[0]) & (u < u_span[1])
    ramp = (z_ramp >= start_m) & ((z_ramp - start_m) * t <= 3.0) & cols[None, :]
    z = np.where(ramp & ~(z_floor < start_m), z_ramp, z)
    z = np.where(z > 10.0, np.nan, z)
    rng = np.random.default_rng(seed)
    return (z * (1 + noise_rel * z * rng.standard_normal(z.shape))).astype(np.float32)


def test_incline_map_measures_a_flight_and_keeps_a_noisy_floor_level() -> None:
    th = EscalatorThresholds()
    d = incline_depth(noise_rel=0.004)
    slope, share, mean_z, resid, grid = incline_map(d, CAM.K, G_LEVEL, stride_px=8, block=(4, 4))
    us, vs = grid[0, :slope.shape[1]], grid[1, :slope.shape[0]]
    # on the flight (columns 260-380, rows that see it within 4.5-8 m): ~30 deg
    z_mid = d[np.ix_(vs, us)]
    on = (us[None, :] > 270) & (us[None, :] < 370) & (z_mid > 4.8) & (z_mid < 7.5) \
        & np.isfinite(slope)
    assert on.sum() >= 5
    assert abs(np.degrees(np.arctan(np.median(slope[on]))) - 30.0) < 6.0
    # the floor, seen obliquely with depth noise along the rays: level, nowhere a flight
    floor = (vs[:, None] > 220) & ((us[None, :] < 200) | (us[None, :] > 440)) & np.isfinite(slope)
    lo = math.tan(math.radians(th.incline_min_deg))
    assert np.all(np.abs(slope[floor]) < lo)
    inner = floor & (vs[:, None] > 300) & (vs[:, None] < 360) & (us[None, :] > 40) \
        & (us[None, :] < 180)
    assert inner.sum() >= 20
    assert np.all(share[inner] > 0.9)
    limit = th.incline_max_resid_m + th.incline_resid_rel * mean_z[inner] ** 2
    assert np.all(resid[inner] <= limit)


def test_incline_regions_lie_on_the_flight_only() -> None:
    th = EscalatorThresholds()
    regions = incline_regions(incline_depth(noise_rel=0.004), CAM.K, G_LEVEL, th)
    assert regions
    (u0, v0, u1, v1), size = regions[0]
    assert size >= th.incline_min_cells
    assert u0 >= 230 and u1 <= 410  # on the flight's columns
    assert 128 <= (v0 + v1) / 2 <= 365  # and rows
    assert incline_regions(incline_depth(u_span=(0, 0), noise_rel=0.004), CAM.K, G_LEVEL,
                           th) == []
    assert incline_regions(incline_depth(), CAM.K, np.zeros(3), th) == []


def test_tracker_starts_regions_on_inclines_only_when_enabled() -> None:
    d = incline_depth(noise_rel=0.002)
    gray = np.full(d.shape, 128, np.uint8)
    for on in (False, True):
        th = dataclasses.replace(EscalatorThresholds(), incline_candidates=on)
        tr = EscalatorTracker(th, CAM, 15.0)
        states = tr.update(gray, [], 0, depth_m=d, gravity_cam=G_LEVEL)
        if not on:
            assert states == []
            continue
        assert states and all(s.flight == "up" for s in states)
        # the next frame's inclined region is the same region, not a new one
        ids = {s.track_id for s in states}
        states2 = tr.update(gray, [], 66_000_000, depth_m=d, gravity_cam=G_LEVEL)
        assert {s.track_id for s in states2} == ids


def test_an_inclined_region_over_an_idle_region_marks_it_for_the_rise_check() -> None:
    # A candidate's region that an inclined region of the depth map later refreshes holds those
    # inclines in its surface history, so it needs the steps' rise to agree like a region the
    # inclines started (session 7: a far surface on crossing-s1 was called moving otherwise).
    from assistant.types import StairCandidate

    d = incline_depth(noise_rel=0.002)
    gray = np.full(d.shape, 128, np.uint8)
    tr = EscalatorTracker(dataclasses.replace(EscalatorThresholds(), incline_candidates=True),
                          CAM, 15.0)
    regions = incline_regions(d, CAM.K, G_LEVEL, tr.th)
    (u0, v0, u1, v1), _ = regions[0]
    vc = (v0 + v1) / 2
    lines = np.array([[u0, vc - 8, u1, vc - 8], [u0, vc, u1, vc], [u0, vc + 8, u1, vc + 8]])
    cand = StairCandidate(lines, ((u0 + u1) / 2, 0.0, (u0 + u1) / 2, 399.0), (u0, v0, u1, v1),
                          np.zeros(0))
    tr.update(gray, [cand], 0, depth_m=np.full(d.shape, np.nan, np.float32),
              gravity_cam=G_LEVEL)  # no depth yet: a candidate's region only
    assert [t.from_inclines for t in tr.tracks] == [False]
    tr.update(gray, [], 66_000_000, depth_m=d, gravity_cam=G_LEVEL)
    assert any(t.from_inclines for t in tr.tracks)
    assert len([t for t in tr.tracks if t.from_inclines]) <= len(regions)
