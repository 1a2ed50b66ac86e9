"""Stair model (Harms et al. 2015, Sec. III E) on hand-built tracks and noisy synthetic walks.

The synthetic generator here (``make_stair`` / ``camera_pose`` / ``observe``) builds the exact
edges of a known staircase, looks at them from a known pose path with a pinhole camera
(frustum and depth-range clipping, the occlusion of lower nosings on descending stairs, missed
detections, depth-dependent noise) and is also used by ``tests/track/test_line_map.py``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from assistant.settings import LineMapThresholds, StairModelThresholds
from assistant.track.line_map import LineMap, LineTrack
from assistant.track.stair_model import StairModel, apply_recognition, fit_staircases
from assistant.types import CameraModel, LineSegment3D

CAM = CameraModel(441.25, 441.25, 320.0, 200.0, 640, 400, 0.075)


# ------------------------------------------------------------------------------------------
# synthetic staircases, poses and observations
# ------------------------------------------------------------------------------------------


@dataclass
class SynthEdge:
    kind: str
    p0: np.ndarray
    p1: np.ndarray
    step: int
    occluder: SynthEdge | None = None  # the nosing that may hide this one (descending stairs)


def make_stair(n: int = 6, riser: float = 0.17, tread: float = 0.29, width: float = 1.2,
               y0: float = 4.0, direction: str = "up", yaw_deg: float = 0.0,
               x0: float = 0.0, z0: float = 0.0, landing_after: int | None = None,
               landing_m: float = 1.2, y_off: float = 0.0) -> list[SynthEdge]:
    """Edges of a straight flight whose first riser (up) / top nosing (down) is ``y0`` ahead
    along +y (rotated by ``yaw_deg`` about the origin, positive = to the right)."""
    out: list[SynthEdge] = []
    a = np.radians(yaw_deg)
    # axis into the flight, and the edge direction, before translation
    axis = np.array([np.sin(a), np.cos(a), 0.0])
    along = np.array([np.cos(a), -np.sin(a), 0.0])
    sign = 1.0 if direction == "up" else -1.0
    prev: SynthEdge | None = None
    extra = 0.0
    for i in range(n):
        if landing_after is not None and i == landing_after:
            extra = landing_m - tread
        s = y0 + i * tread + extra
        c = np.array([x0, y_off, z0]) + axis * s
        zn = z0 + sign * (i + 1) * riser if direction == "up" else z0 - i * riser
        nos_c = np.array([c[0], c[1], zn])
        nos = SynthEdge("convex" if direction == "up" else "drop",
                        nos_c - along * width / 2, nos_c + along * width / 2, i, prev)
        out.append(nos)
        if direction == "up":
            cc = np.array([c[0], c[1], zn - riser])
            out.append(SynthEdge("concave", cc - along * width / 2, cc + along * width / 2, i))
        else:
            prev = nos
    return out


def camera_pose(y: float, z: float = 1.75, pitch_deg: float = 30.0, x: float = 0.0,
                yaw_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """T_world_cam of a camera at (x, y, z) heading +y (turned right by yaw), pitched down."""
    p, yw, r = np.radians(pitch_deg), np.radians(yaw_deg), np.radians(roll_deg)
    # camera axes for heading +y
    xc = np.array([1.0, 0.0, 0.0])
    zc = np.array([0.0, np.cos(p), -np.sin(p)])
    yc = np.cross(zc, xc)
    R = np.stack([xc, yc, zc], axis=1)
    cr, sr = np.cos(r), np.sin(r)
    R = R @ np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
    cy, sy = np.cos(-yw), np.sin(-yw)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ R
    T[:3, 3] = (x, y, z)
    return T


def _clip_frustum(a: np.ndarray, b: np.ndarray, cam: CameraModel, near: float, far: float
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """Clip a camera-frame segment to the view frustum (planes through the optical centre)."""
    u0, u1 = -cam.cx / cam.fx, (cam.width - 1 - cam.cx) / cam.fx
    v0, v1 = -cam.cy / cam.fy, (cam.height - 1 - cam.cy) / cam.fy
    planes = [  # n . p >= 0 inside
        np.array([1.0, 0.0, -u0]), np.array([-1.0, 0.0, u1]),
        np.array([0.0, 1.0, -v0]), np.array([0.0, -1.0, v1]),
    ]
    t0, t1 = 0.0, 1.0
    d = b - a
    for n, off in [(p, 0.0) for p in planes] + [(np.array([0, 0, 1.0]), -near),
                                                (np.array([0, 0, -1.0]), far)]:
        fa = float(n @ a) + off
        fd = float(n @ d)
        if abs(fd) < 1e-12:
            if fa < 0:
                return None
            continue
        t = -fa / fd
        if fd > 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 >= t1:
            return None
    return a + t0 * d, a + t1 * d


def _visible_down(e: SynthEdge, cam_w: np.ndarray, clearance_deg: float = 1.0) -> bool:
    """A lower nosing is visible only if the sight line clears the nosing above it."""
    if e.occluder is None:
        return True
    m, o = 0.5 * (e.p0 + e.p1), 0.5 * (e.occluder.p0 + e.occluder.p1)
    # elevation of the camera seen from the occluding nosing vs. the pitch line through both
    dh_cam = np.linalg.norm((cam_w - o)[:2])
    el_cam = np.degrees(np.arctan2(cam_w[2] - o[2], dh_cam))
    el_pitch = np.degrees(np.arctan2(o[2] - m[2], np.linalg.norm((o - m)[:2])))
    return bool(el_cam > el_pitch + clearance_deg)


def observe(edges: list[SynthEdge], T_world_cam: np.ndarray, rng: np.random.Generator | None,
            cam: CameraModel = CAM, p_miss: float = 0.1, sigma0: float = 0.004,
            sigma_quad: float = 0.002, far: float = 6.0, min_len: float = 0.25,
            end_short_m: float = 0.045, end_sigma_m: float = 0.005) -> list[LineSegment3D]:
    """Camera-frame detections of ``edges`` from ``T_world_cam`` (noise-free if rng is None).

    Each end falls short of the true end by |N(0, ``end_short_m``)| plus N(0, ``end_sigma_m``):
    the real edge detector on simulated walks (benchmarks/eval_tracking.py cache, approach-up
    seeds 1-6, true poses) ends its nosings 3.7 cm short on average (std 4.7 cm, p90 +0.4 cm
    beyond the true end): ends are cut, rarely overshoot."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    out: list[LineSegment3D] = []
    for e in edges:
        if rng is not None and rng.random() < p_miss:
            continue
        if not _visible_down(e, t):
            continue
        a = R.T @ (e.p0 - t)
        b = R.T @ (e.p1 - t)
        clipped = _clip_frustum(a, b, cam, 0.3, far)
        if clipped is None:
            continue
        a, b = clipped
        if np.linalg.norm(b - a) < min_len:
            continue
        if rng is not None:
            mid = 0.5 * (a + b)
            z = float(mid[2])
            sig = sigma0 + sigma_quad * z * z
            ray = mid / np.linalg.norm(mid)
            off = ray * rng.normal(0, sig) + rng.normal(0, 0.3 * sig, 3)
            dirn = (b - a) / np.linalg.norm(b - a)
            a = a + off + dirn * (abs(rng.normal(0, end_short_m)) + rng.normal(0, end_sigma_m))
            b = b + off - dirn * (abs(rng.normal(0, end_short_m)) + rng.normal(0, end_sigma_m))
        uv = [(cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy) for p in (a, b)]
        out.append(LineSegment3D(a, b, e.kind, "camera", 100, 0.0, None, uv[0], uv[1]))  # type: ignore[arg-type]
    return out


def track(seg: LineSegment3D, tid: int, n: int = 10, in_view: bool = True) -> LineTrack:
    return LineTrack(tid, seg, n, 0, True, n, 0, ((seg.kind, n),), (False, False), in_view)


def perfect_tracks(edges: list[SynthEdge]) -> list[LineTrack]:
    return [track(LineSegment3D(e.p0, e.p1, e.kind, "world", 10), i)  # type: ignore[arg-type]
            for i, e in enumerate(edges)]


TH = StairModelThresholds()


# ------------------------------------------------------------------------------------------
# fit_staircases on exact tracks
# ------------------------------------------------------------------------------------------


def test_up_flight_exact_geometry() -> None:
    edges = make_stair(n=6, riser=0.17, tread=0.29, width=1.2, y0=4.0)
    out = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)
    assert len(out) == 1
    sc = out[0]
    assert sc.direction == "up" and sc.n_steps == 6 and sc.steps_ahead == 6
    assert sc.riser_m == pytest.approx(0.17, abs=1e-9)
    assert sc.tread_m == pytest.approx(0.29, abs=1e-9)
    assert sc.width_m == pytest.approx(1.2, abs=1e-9)
    assert sc.pitch_deg == pytest.approx(np.degrees(np.arctan2(0.17, 0.29)), abs=1e-6)
    assert sc.first_step_distance_m == pytest.approx(4.0, abs=1e-9)
    assert sc.bearing_deg == pytest.approx(0.0, abs=1e-6)
    assert sc.approach_deg == pytest.approx(0.0, abs=1e-6)
    assert not sc.on_stairs
    # the first riser comes from the concave pair, the others from nosing differences
    assert all(s.riser_m == pytest.approx(0.17, abs=1e-9) for s in sc.steps)
    assert [s.tread_m for s in sc.steps[:-1]] == pytest.approx([0.29] * 5)
    assert np.isnan(sc.steps[-1].tread_m)
    assert 0.0 < sc.confidence <= 1.0
    assert set(sc.confidences) >= {"count", "riser", "tread", "width", "distance", "direction"}


def test_down_flight_from_drop_edges_only() -> None:
    edges = make_stair(n=5, direction="down", y0=3.0)
    assert all(e.kind == "drop" for e in edges)
    out = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)
    assert len(out) == 1
    sc = out[0]
    assert sc.direction == "down" and sc.n_steps == 5
    assert sc.first_step_distance_m == pytest.approx(3.0, abs=1e-9)
    assert sc.riser_m == pytest.approx(0.17) and sc.tread_m == pytest.approx(0.29)
    # the first step in walking order is the top nosing (the floor edge)
    assert sc.steps[0].edge_world.midpoint[2] == pytest.approx(0.0)


def test_same_flight_seen_from_top_is_down_and_from_bottom_is_up() -> None:
    edges = make_stair(n=6, y0=3.0)
    top = 3.0 + 5 * 0.29 + 2.0
    out = fit_staircases(perfect_tracks(edges), camera_pose(top, z=6 * 0.17 + 1.75,
                                                            yaw_deg=180.0), TH)
    assert out[0].direction == "down"
    assert out[0].first_step_distance_m == pytest.approx(2.0, abs=1e-9)
    assert out[0].approach_deg == pytest.approx(0.0, abs=1e-6)


def test_rotated_flight_bearing_and_approach() -> None:
    # flight rotated 30 deg to the right about the origin, walker at the origin heading +y
    edges = make_stair(n=5, y0=3.0, yaw_deg=30.0)
    sc = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)[0]
    assert sc.approach_deg == pytest.approx(30.0, abs=1e-6)
    assert sc.bearing_deg == pytest.approx(30.0, abs=1e-6)
    assert sc.first_step_distance_m == pytest.approx(3.0, abs=1e-6)
    # looking 30 deg to the right, the stair is straight ahead
    sc2 = fit_staircases(perfect_tracks(edges), camera_pose(0.0, yaw_deg=30.0), TH)[0]
    assert sc2.bearing_deg == pytest.approx(0.0, abs=1e-6)
    assert sc2.approach_deg == pytest.approx(0.0, abs=1e-6)


def test_landing_splits_flights() -> None:
    edges = make_stair(n=8, y0=3.0, landing_after=4, landing_m=1.3)
    out = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)
    assert [sc.n_steps for sc in out] == [4, 4]
    assert [sc.flight for sc in out] == [0, 1]
    assert out[0].first_step_distance_m < out[1].first_step_distance_m


def test_steps_ahead_count_down_while_climbing() -> None:
    edges = make_stair(n=6, y0=1.0, riser=0.17, tread=0.3)
    seen = []
    for k in range(6):
        y = 1.0 + k * 0.3 + 0.15  # camera over the middle of tread k
        T = camera_pose(y, z=1.75 + (k + 1) * 0.17)
        tr = [track(t.segment, t.id, in_view=False) for t in perfect_tracks(edges)]
        sc = fit_staircases(tr, T, TH)[0]
        assert sc.direction == "up" and sc.n_steps == 6
        assert sc.on_stairs == (k < 5)  # k = 5: over the top nosing's floor, off the flight
        seen.append(sc.steps_ahead)
    assert seen == [5, 4, 3, 2, 1, 0]


def test_tolerances_reject_inconsistent_risers() -> None:
    edges = make_stair(n=4, y0=3.0)
    # push the third nosing up by 0.08 m: risers 0.17, 0.25, 0.09 differ by more than 0.05
    bad = []
    for e in edges:
        if e.kind == "convex" and e.step == 2:
            e = SynthEdge(e.kind, e.p0 + [0, 0, 0.08], e.p1 + [0, 0, 0.08], e.step)
        bad.append(e)
    out = fit_staircases(perfect_tracks(bad), camera_pose(0.0), TH)
    assert all(sc.n_steps < 4 for sc in out)


def test_negatives_clutter_gives_nothing() -> None:
    rng = np.random.default_rng(3)
    clutter = []
    for i in range(12):  # random horizontal edges at random heights and orientations
        c = rng.uniform([-3, 1, -0.3], [3, 7, 1.5])
        a = rng.uniform(0, np.pi)
        d = np.array([np.cos(a), np.sin(a), 0.0]) * rng.uniform(0.3, 1.5) / 2
        clutter.append(track(LineSegment3D(c - d, c + d, "convex", "world", 10), 100 + i))
    assert fit_staircases(clutter, camera_pose(0.0), TH) == []


# ------------------------------------------------------------------------------------------
# kerbs and single steps
# ------------------------------------------------------------------------------------------


def test_kerb_up_is_a_one_step_staircase() -> None:
    kerb = make_stair(n=1, riser=0.12, y0=2.0)
    out = fit_staircases(perfect_tracks(kerb), camera_pose(0.0), TH, floor_z=0.0)
    assert len(out) == 1
    sc = out[0]
    assert sc.n_steps == 1 and sc.direction == "up" and sc.steps_ahead == 1
    assert sc.riser_m == pytest.approx(0.12) and np.isnan(sc.tread_m)
    assert sc.first_step_distance_m == pytest.approx(2.0)
    assert sc.width_m == pytest.approx(1.2)
    # one edge is weaker evidence than a flight: honest, at most half confidence
    assert 0.0 < sc.confidence <= 0.5
    assert sc.confidences["riser"] > 0.0 and sc.confidences["tread"] == 0.0
    # the low end of a kerb (8 cm) is still one; a 5 cm lip or a 30 cm block is not
    for riser, n in ((0.085, 1), (0.05, 0), (0.30, 0)):
        got = fit_staircases(perfect_tracks(make_stair(n=1, riser=riser, y0=2.0)),
                             camera_pose(0.0), TH, floor_z=0.0)
        assert len(got) == n, riser
    # switched off: nothing (the old behaviour)
    off = StairModelThresholds(kerbs=False)
    assert fit_staircases(perfect_tracks(kerb), camera_pose(0.0), off, floor_z=0.0) == []


def test_single_step_must_be_at_the_floor_ahead_and_seen() -> None:
    kerb = make_stair(n=1, riser=0.12, y0=2.0)
    # the same step on a bench or table top (0.45 m up) is no kerb
    lifted = make_stair(n=1, riser=0.12, y0=2.0, z0=0.45)
    assert fit_staircases(perfect_tracks(lifted), camera_pose(0.0), TH, floor_z=0.0) == []
    # passed (walker beyond the edge, facing on) or only kept out of view: not said
    assert fit_staircases(perfect_tracks(kerb), camera_pose(2.5, z=1.87), TH,
                          floor_z=0.12) == []
    hidden = [track(t.segment, t.id, in_view=False) for t in perfect_tracks(kerb)]
    assert fit_staircases(hidden, camera_pose(0.0), TH, floor_z=0.0) == []
    # too few detections, too short, too far
    few = [track(t.segment, t.id, n=4) for t in perfect_tracks(kerb)]
    assert fit_staircases(few, camera_pose(0.0), TH, floor_z=0.0) == []
    short = make_stair(n=1, riser=0.12, y0=2.0, width=0.5)
    assert fit_staircases(perfect_tracks(short), camera_pose(0.0), TH, floor_z=0.0) == []
    far = make_stair(n=1, riser=0.12, y0=7.0)
    assert fit_staircases(perfect_tracks(far), camera_pose(0.0), TH, floor_z=0.0) == []


def test_lone_drop_is_a_kerb_down_only_when_enabled() -> None:
    drop = make_stair(n=1, direction="down", y0=2.5)
    assert [e.kind for e in drop] == ["drop"]
    # the drop's height is not measured from tracks (wall bases look alike): off by default
    assert fit_staircases(perfect_tracks(drop), camera_pose(0.0), TH, floor_z=0.0) == []
    on = StairModelThresholds(kerb_drop_alone=True)
    out = fit_staircases(perfect_tracks(drop), camera_pose(0.0), on, floor_z=0.0)
    assert len(out) == 1
    sc = out[0]
    assert sc.n_steps == 1 and sc.direction == "down"
    assert np.isnan(sc.riser_m) and sc.confidences["riser"] == 0.0
    assert sc.first_step_distance_m == pytest.approx(2.5)
    # a drop-off well below the floor edge's height, or a drop on a table, is not one
    lifted = make_stair(n=1, direction="down", y0=2.5, z0=0.7)
    assert fit_staircases(perfect_tracks(lifted), camera_pose(0.0), on, floor_z=0.0) == []


def _with_drop(tracks: list[LineTrack], h: float | None, n: int = 6) -> list[LineTrack]:
    """Tracks whose drop edges carry the drop detector's height (``drop_height_m``)."""
    return [dataclasses.replace(t, drop_height_m=h, n_drop_heights=n)
            if t.segment.kind == "drop" else t for t in tracks]


def test_kerb_down_from_the_measured_drop_height() -> None:
    drop = make_stair(n=1, direction="down", y0=2.5)
    out = fit_staircases(_with_drop(perfect_tracks(drop), 0.12), camera_pose(0.0), TH,
                         floor_z=0.0)
    assert len(out) == 1
    sc = out[0]
    assert sc.n_steps == 1 and sc.direction == "down" and sc.steps_ahead == 1
    assert sc.riser_m == pytest.approx(0.12) and sc.confidences["riser"] > 0.0
    assert sc.first_step_distance_m == pytest.approx(2.5) and 0.0 < sc.confidence <= 0.5
    # the top of a flight whose lower nosings are not tracked yet: a step down is said now
    deep = fit_staircases(_with_drop(perfect_tracks(drop), 0.45), camera_pose(0.0), TH,
                          floor_z=0.0)
    assert len(deep) == 1 and deep[0].direction == "down"
    # a 4 cm lip, a ledge deeper than drop_flight_max_m, too few heights, no heights: nothing
    for h, n in ((0.04, 6), (3.5, 6), (0.12, 1), (None, 0)):
        got = fit_staircases(_with_drop(perfect_tracks(drop), h, n), camera_pose(0.0), TH,
                             floor_z=0.0)
        assert got == [], (h, n)
    # a drop with a height but on a table (not at the walker's floor) is no kerb
    lifted = make_stair(n=1, direction="down", y0=2.5, z0=0.7)
    assert fit_staircases(_with_drop(perfect_tracks(lifted), 0.12), camera_pose(0.0), TH,
                          floor_z=0.0) == []


def test_lone_step_walked_along_is_not_said() -> None:
    # a kerb-like edge running along the walking direction (a stairwell side, a stringer)
    along = make_stair(n=1, riser=0.12, y0=2.0, yaw_deg=80.0, x0=1.0)
    assert fit_staircases(perfect_tracks(along), camera_pose(0.0), TH, floor_z=0.0) == []
    # the same edge 30 degrees off square is still a kerb to step onto
    oblique = make_stair(n=1, riser=0.12, y0=2.0, yaw_deg=30.0)
    assert len(fit_staircases(perfect_tracks(oblique), camera_pose(0.0), TH, floor_z=0.0)) == 1


def test_flight_just_climbed_is_not_reported_behind() -> None:
    edges = make_stair(n=6, y0=1.0, riser=0.17, tread=0.3)
    model = StairModel(TH)
    top_z = 1.75 + 6 * 0.17
    # climb: on the flight, steps counting down
    for k in range(5):
        T = camera_pose(1.0 + k * 0.3 + 0.15, z=1.75 + (k + 1) * 0.17)
        tr = [track(t.segment, t.id, in_view=False) for t in perfect_tracks(edges)]
        got = model.update(tr, T, floor_z=(k + 1) * 0.17)
        assert got and got[0].on_stairs and got[0].direction == "up"
    # off the top, walking on and turning right: the flight now lies down behind -> not said
    tr = [track(t.segment, t.id, in_view=False) for t in perfect_tracks(edges)]
    for y, yaw in ((2.9, 0.0), (3.2, 40.0), (3.4, 80.0)):
        got = model.update(tr, camera_pose(y, z=top_z, yaw_deg=yaw), floor_z=6 * 0.17)
        assert got == [], (y, yaw)
    # the stateless fit still sees it (as a flight down): only the model suppresses it
    assert fit_staircases(tr, camera_pose(3.4, z=top_z, yaw_deg=80.0), TH,
                          floor_z=6 * 0.17)[0].direction == "down"
    # turning round to face it again (to go back down): said again, as a flight down
    got = model.update(tr, camera_pose(3.4, z=top_z, yaw_deg=180.0), floor_z=6 * 0.17)
    assert len(got) == 1 and got[0].direction == "down"


def test_flight_walked_away_from_is_not_reported() -> None:
    edges = make_stair(n=4, y0=3.0)
    model = StairModel(TH)
    ahead = model.update(perfect_tracks(edges), camera_pose(0.0))
    assert len(ahead) == 1
    assert model.update(perfect_tracks(edges), camera_pose(0.0, yaw_deg=170.0)) == []


def test_escalator_kind_from_accumulated_recognition() -> None:
    edges = make_stair(n=6, y0=3.0)
    moving_up = {"label": "escalator_up", "score": 0.8, "moving": True, "motion": "up"}
    model = StairModel(TH)
    kinds = []
    for f in range(6):
        rec = moving_up if f % 2 == 0 else None  # the check speaks on some frames only
        got = model.update(perfect_tracks(edges), camera_pose(0.1 * f), recognition=rec)
        kinds.append(got[0].kind)
    # one verdict is not enough; after two it is an escalator, and it stays one in between
    assert kinds == ["fixed", "fixed", "escalator_up", "escalator_up", "escalator_up",
                     "escalator_up"]
    clean = got[0].confidences["kind"]
    assert 0.5 < clean <= 1.0
    # disagreement (motion the other way on some frames) lowers the kind confidence
    mixed = StairModel(TH)
    for f in range(6):
        rec = dict(moving_up, motion="down") if f == 3 else moving_up
        got = mixed.update(perfect_tracks(edges), camera_pose(0.1 * f), recognition=rec)
    assert got[0].kind == "escalator_up" and got[0].confidences["kind"] < clean
    # "not moving" verdicts keep a flight fixed
    still = StairModel(TH)
    for f in range(6):
        got = still.update(perfect_tracks(edges), camera_pose(0.1 * f),
                           recognition={"label": "up", "score": 0.9, "moving": False})
    assert got[0].kind == "fixed" and got[0].confidences["kind"] > 0.5


def _tilted(edges: list[SynthEdge], deg: float) -> list[SynthEdge]:
    """The edges in a world frame tilted forward by ``deg`` (odometry tilt): z += y tan."""
    k = np.tan(np.radians(deg))
    return [SynthEdge(e.kind, e.p0 + [0, 0, k * e.p0[1]], e.p1 + [0, 0, k * e.p1[1]], e.step)
            for e in edges]


def test_local_risers_resist_the_odometry_tilt() -> None:
    # a world tilted 1.5 degrees forward biases the riser from nosing heights by tread * tilt
    down = _tilted(make_stair(n=6, direction="down", y0=2.0, riser=0.17, tread=0.29), 1.5)
    cam = camera_pose(0.0)
    plain = fit_staircases(perfect_tracks(down), cam, TH)[0]
    assert abs(plain.riser_m - 0.17) > 0.005
    # the drop detector's heights are measured along gravity at each nosing: the true riser
    fixed = fit_staircases(_with_drop(perfect_tracks(down), 0.17), cam, TH)[0]
    assert fixed.riser_m == pytest.approx(0.17, abs=1e-6)
    assert abs(fixed.pitch_deg - np.degrees(np.arctan2(0.17, 0.29))) < 0.1
    off = StairModelThresholds(drop_risers=False)
    assert fit_staircases(_with_drop(perfect_tracks(down), 0.17), cam, off)[0].riser_m == \
        pytest.approx(plain.riser_m)
    # up: Harms' step pairs (nosing minus its concave corner) are local heights too
    up = _tilted(make_stair(n=6, y0=2.0, riser=0.17, tread=0.29), 1.5)
    sc = fit_staircases(perfect_tracks(up), cam, TH)[0]
    assert abs(sc.riser_m - 0.17) < 0.002
    assert abs(fit_staircases(perfect_tracks(up), cam, off)[0].riser_m - 0.17) > 0.005


def test_invalid_tracks_in_view_are_ignored() -> None:
    tr = [LineTrack(t.id, t.segment, 2, 0, False, 2, 0, (), (False, False), True)
          for t in perfect_tracks(make_stair(n=5, y0=3.0))]
    assert fit_staircases(tr, camera_pose(0.0), TH) == []


def test_ids_stable_and_recognition() -> None:
    edges = make_stair(n=5, y0=3.0)
    model = StairModel(TH)
    ids = {model.update(perfect_tracks(edges), camera_pose(y))[0].id for y in (0.0, 0.5, 1.0)}
    assert ids == {0}
    sc = model.staircases[0]
    agree = apply_recognition(sc, {"label": "up", "score": 0.9})
    disagree = apply_recognition(sc, {"label": "down", "score": 0.9})
    assert agree.confidence > sc.confidence > disagree.confidence
    assert disagree.confidences["direction"] < sc.confidences["direction"]
    esc = apply_recognition(sc, {"label": "escalator_up", "score": 0.8, "moving": True,
                                 "motion": "up"})
    assert esc.kind == "escalator_up" and esc.confidences["kind"] >= 0.8
    clash = apply_recognition(sc, {"label": "escalator_down", "score": 0.8, "moving": True,
                                   "motion": "up"})
    assert clash.kind == "escalator_up" and clash.confidence < sc.confidence
    got = model.update(perfect_tracks(edges), camera_pose(1.0),
                       recognition={"label": "none", "score": 1.0})
    assert got[0].confidence < sc.confidence and got[0].recognition == {"label": "none",
                                                                         "score": 1.0}


# ------------------------------------------------------------------------------------------
# end to end on noisy synthetic walks: line map + stair model
# ------------------------------------------------------------------------------------------


def _walk(edges: list[SynthEdge], seed: int, y_end: float, z_of_y=None, steps: int = 60
          ) -> tuple[list, list[float]]:
    rng = np.random.default_rng(seed)
    lm = LineMap(LineMapThresholds(), CAM)
    model = StairModel(TH)
    results, ys = [], np.linspace(0.0, y_end, steps)
    for f, y in enumerate(ys):
        z = 1.75 if z_of_y is None else z_of_y(y)
        T = camera_pose(y, z=z + 0.02 * np.sin(f * 0.8), pitch_deg=30 + 2 * np.sin(f * 0.5),
                        roll_deg=1.5 * np.sin(f * 0.4), x=0.03 * np.sin(f * 0.4))
        tracks = lm.update(observe(edges, T, rng), T, f)
        results.append(model.update(tracks, T))
    return results, list(ys)


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_up_walk_geometry(seed: int) -> None:
    edges = make_stair(n=8, riser=0.16, tread=0.31, width=1.4, y0=6.0)
    results, ys = _walk(edges, seed, 3.5)
    final = results[-1]
    assert len(final) == 1
    sc = final[0]
    assert sc.direction == "up" and sc.n_steps == 8
    assert abs(sc.riser_m - 0.16) < 0.01 and abs(sc.tread_m - 0.31) < 0.015
    assert abs(sc.width_m - 1.4) < 0.1
    assert abs(sc.first_step_distance_m - (6.0 - ys[-1])) < 0.1
    # detected (valid) while still >= 2.5 m away
    first = next(i for i, r in enumerate(results) if r)
    assert 6.0 - ys[first] >= 2.5


def test_noisy_down_walk_detected_before_the_edge() -> None:
    edges = make_stair(n=6, direction="down", y0=4.5)
    results, ys = _walk(edges, 5, 3.0)
    down = [(6.0, r) for r in results if r and r[0].direction == "down"]
    assert down, "a down staircase must be reported from the drop edges"
    first = next(i for i, r in enumerate(results) if r)
    assert 4.5 - ys[first] >= 1.5
    sc = results[-1][0]
    assert abs(sc.first_step_distance_m - (4.5 - ys[-1])) < 0.1


def test_unseen_top_nosing_from_its_concave_foot() -> None:
    # one full step (nosing + concave below) and the concave foot of the next riser, as in a
    # close-up single frame: two steps, riser from the pair, tread from nosing to the next foot
    edges = [e for e in make_stair(n=2, riser=0.17, tread=0.30, y0=1.0)
             if not (e.kind == "convex" and e.step == 1)]
    sc = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)
    assert len(sc) == 1 and sc[0].n_steps == 2 and sc[0].direction == "up"
    assert sc[0].riser_m == pytest.approx(0.17) and sc[0].tread_m == pytest.approx(0.30)
    # without the trailing foot a lone step is a single step (a kerb): one step, no tread
    one = fit_staircases(perfect_tracks(edges[:2]), camera_pose(0.0), TH, floor_z=0.0)
    assert len(one) == 1 and one[0].n_steps == 1 and one[0].direction == "up"
    assert one[0].riser_m == pytest.approx(0.17) and np.isnan(one[0].tread_m)


def test_flight_must_start_at_the_walkers_floor() -> None:
    # the same flight lifted 1.2 m (shelves, a table top) is not a staircase to announce
    lifted = make_stair(n=4, y0=3.0, z0=1.2)
    assert fit_staircases(perfect_tracks(lifted), camera_pose(0.0), TH) == []
    # ... unless the walker's floor really is there (floor_z given, e.g. from the detector)
    got = fit_staircases(perfect_tracks(lifted), camera_pose(0.0, z=2.95), TH, floor_z=1.2)
    assert len(got) == 1 and got[0].n_steps == 4


# ------------------------------------------------------------------------------------------
# lone steps that are the first step of a flight (session 3)
# ------------------------------------------------------------------------------------------


def test_first_step_of_a_flight_is_not_a_lone_step_while_the_next_is_young() -> None:
    # approach to a flight: the first step (nosing + corner) is tracked and valid, the second
    # riser's edges are young tracks (1-2 detections, not yet valid): the suite said "step up,
    # 4 metres" here before the flight chained. It must wait for the flight.
    edges = make_stair(n=6, riser=0.17, tread=0.30, y0=4.0)
    tr = perfect_tracks(edges)
    first = [t for t in tr if edges[t.id].step == 0]
    young = [dataclasses.replace(t, valid=False, n_detections=1, hits_recent=1)
             for t in tr if edges[t.id].step == 1]
    assert fit_staircases(first + young, camera_pose(0.0), TH, floor_z=0.0) == []
    # only the second riser's foot (concave, at the first nosing's height) is young: same
    foot = [t for t in young if t.segment.kind == "concave"]
    assert fit_staircases(first + foot, camera_pose(0.0), TH, floor_z=0.0) == []
    # the same step with nothing beyond it is a single step, said as one
    one = fit_staircases(first, camera_pose(0.0), TH, floor_z=0.0)
    assert len(one) == 1 and one[0].n_steps == 1 and one[0].direction == "up"
    # switched off: the session-2 behaviour (the lone first step is said)
    off = StairModelThresholds(lone_hold=False)
    assert len(fit_staircases(first + young, camera_pose(0.0), off, floor_z=0.0)) == 1


def test_lone_step_up_waits_until_the_floor_beyond_is_in_range() -> None:
    kerb = make_stair(n=1, riser=0.12, y0=5.0)
    # 5 m away, the floor 0.6 m beyond it is not seen: it may be the first step of a flight
    assert fit_staircases(perfect_tracks(kerb), camera_pose(0.0), TH, floor_z=0.0) == []
    # 4 m away it is (lone_clear_range_m 5 m): a kerb
    near = make_stair(n=1, riser=0.12, y0=4.0)
    assert len(fit_staircases(perfect_tracks(near), camera_pose(0.0), TH, floor_z=0.0)) == 1


def test_lone_drop_waits_while_a_lower_nosing_is_young() -> None:
    drop = make_stair(n=4, direction="down", y0=3.0)
    tr = _with_drop(perfect_tracks(drop), 0.17)
    top = [tr[0]]
    young = [dataclasses.replace(tr[1], valid=False, n_detections=2, hits_recent=2)]
    assert fit_staircases(top + young, camera_pose(0.0), TH, floor_z=0.0) == []
    got = fit_staircases(top, camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].n_steps == 1 and got[0].direction == "down"


def test_distance_to_a_partly_tracked_first_step_is_to_the_whole_step() -> None:
    # a wide flight seen from off to one side: the first nosing tracked only on its far half
    # (the near half out of view), the others whole. The distance is to the step, not to the
    # part of its nosing seen.
    edges = make_stair(n=4, riser=0.17, tread=0.30, width=2.0, y0=3.0)
    tr = perfect_tracks(edges)
    e0 = edges[0]
    cut = LineSegment3D(0.5 * (e0.p0 + e0.p1), e0.p1.copy(), "convex", "world", 10)
    tr[0] = track(cut, 0)
    T = camera_pose(0.0, x=-1.5)
    sc = fit_staircases(tr, T, TH, floor_z=0.0)
    assert len(sc) == 1 and sc[0].n_steps == 4
    true_d = float(np.hypot(1.5 - 1.0, 3.0))  # to the near end of the whole first nosing
    assert sc[0].first_step_distance_m == pytest.approx(true_d, abs=0.02)
    old = fit_staircases(tr, T, StairModelThresholds(distance_full_width=False), floor_z=0.0)
    assert old[0].first_step_distance_m > true_d + 0.25


@pytest.mark.parametrize("direction", ["down", "up"])
def test_flight_with_a_track_the_other_way_round_is_one_staircase(direction: str) -> None:
    # a track's direction sign is whatever its first detection had: one nosing of a flight
    # stored p1 -> p0 split the flight in two staircases (descend seed 2: 3 steps at 0.08 m
    # and 2 steps at 0.59 m, the same stairs said twice)
    edges = make_stair(n=5, riser=0.19, tread=0.26, y0=2.0, direction=direction, yaw_deg=20)
    tr = perfect_tracks(edges)
    nos = [k for k, e in enumerate(edges) if e.kind != "concave"]
    k = nos[3]
    s = tr[k].segment
    tr[k] = track(LineSegment3D(s.p1, s.p0, s.kind, "world", 10), tr[k].id)
    out = fit_staircases(tr, camera_pose(0.0), TH, floor_z=0.0)
    assert len(out) == 1, [(sc.n_steps, round(sc.first_step_distance_m, 2)) for sc in out]
    assert out[0].n_steps == 5 and out[0].direction == direction
    assert out[0].tread_m == pytest.approx(0.26, abs=1e-6)


def test_deep_lone_drop_is_not_held_back() -> None:
    # the top of a flight seen to its foot (drop height 0.9 m) is said at once ("stairs
    # down"), young lower nosings or not
    drop = make_stair(n=4, direction="down", y0=3.0)
    tr = _with_drop(perfect_tracks(drop), 0.9)
    young = [dataclasses.replace(tr[1], valid=False, n_detections=2, hits_recent=2)]
    got = fit_staircases([tr[0]] + young, camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].direction == "down" and got[0].riser_m == pytest.approx(0.9)


def test_kerb_close_in_front_is_kept_below_the_image() -> None:
    # 1 m in front the kerb's edge has left the image at its bottom border: the track is kept
    # out of view (Sec. III D) and, seen within T_p frames, the step is still said
    kerb = make_stair(n=1, riser=0.12, y0=1.0)
    below = [dataclasses.replace(t, in_view=False, valid=False, hits_recent=2)
             for t in perfect_tracks(kerb)]
    got = fit_staircases(below, camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].n_steps == 1
    # not seen for T_p frames (hits_recent 0), or further than kerb_keep_m: not said
    stale = [dataclasses.replace(t, hits_recent=0) for t in below]
    assert fit_staircases(stale, camera_pose(0.0), TH, floor_z=0.0) == []
    far = [dataclasses.replace(t, in_view=False, valid=False, hits_recent=2)
           for t in perfect_tracks(make_stair(n=1, riser=0.12, y0=2.0))]
    assert fit_staircases(far, camera_pose(0.0), TH, floor_z=0.0) == []


def test_young_nosing_continuing_a_flight_is_counted_but_not_measured() -> None:
    # approaching a flight down, its next lower nosing has one detection: it continues the
    # flight exactly (one riser, one tread), so it is counted at once; the riser and tread
    # stay those of the valid tracks
    edges = make_stair(n=4, riser=0.17, tread=0.29, direction="down", y0=2.0)
    tr = perfect_tracks(edges)
    s = tr[3].segment
    moved = LineSegment3D(s.p0 + [0.0, 0.05, 0.03], s.p1 + [0.0, 0.05, 0.03], s.kind, "world", 1)
    young = dataclasses.replace(track(moved, 3, n=1), valid=False, hits_recent=1)
    got = fit_staircases(tr[:3] + [young], camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].n_steps == 4
    assert got[0].riser_m == pytest.approx(0.17) and got[0].tread_m == pytest.approx(0.29)
    off = StairModelThresholds(young_extend=0)
    assert fit_staircases(tr[:3] + [young], camera_pose(0.0), off, floor_z=0.0)[0].n_steps == 3
    # a young track off the flight's rhythm (half a tread further) is not counted
    wrong = LineSegment3D(s.p0 + [0.0, 0.15, 0.0], s.p1 + [0.0, 0.15, 0.0], s.kind, "world", 1)
    young_w = dataclasses.replace(track(wrong, 3, n=1), valid=False, hits_recent=1)
    assert fit_staircases(tr[:3] + [young_w], camera_pose(0.0), TH, floor_z=0.0)[0].n_steps == 3


def _rotated(seg: LineSegment3D, deg: float) -> LineSegment3D:
    a = np.radians(deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    m = 0.5 * (np.asarray(seg.p0) + np.asarray(seg.p1))
    return LineSegment3D(m + Rz @ (seg.p0 - m), m + Rz @ (seg.p1 - m), seg.kind, "world", 10)


def test_far_young_track_oriented_a_little_off_does_not_split_the_flight() -> None:
    # seen from 4.5 m, a nosing of 4 detections is oriented to a few degrees only: 13 deg
    # off its neighbours split approach-up seed 4 into "3 steps" and "2 steps"
    edges = make_stair(n=5, riser=0.15, tread=0.35, y0=4.5)
    tr = perfect_tracks(edges)
    k = next(i for i, e in enumerate(edges) if e.kind == "convex" and e.step == 3)
    tr[k] = track(_rotated(tr[k].segment, 13.0), tr[k].id, n=4)
    got = fit_staircases(tr, camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].n_steps == 5
    # (without the gap bridge, which would interpolate the nosing the chain left out)
    strict = StairModelThresholds(orient_noise_k=0.0, bridge_gaps=False)
    assert [sc.n_steps for sc in fit_staircases(tr, camera_pose(0.0), strict, floor_z=0.0)] \
        != [5]
    # the same 13 deg on a well-measured track close by is no part of the flight (Δo_stair)
    near = make_stair(n=5, riser=0.15, tread=0.35, y0=1.0)
    trn = perfect_tracks(near)
    trn[k] = track(_rotated(trn[k].segment, 13.0), trn[k].id, n=200)
    got = fit_staircases(trn, camera_pose(0.0), StairModelThresholds(bridge_gaps=False),
                         floor_z=0.0)
    assert [sc.n_steps for sc in got] != [5]


def test_flight_broken_by_one_unseen_nosing_is_one_staircase() -> None:
    # climb-up seed 1: the detector misses one nosing in the middle of a flight; the rise
    # across the gap (two risers) is no link, and the flight was said as two staircases
    edges = make_stair(n=7, riser=0.15, tread=0.37, y0=1.5)
    gone = next(i for i, e in enumerate(edges) if e.kind == "convex" and e.step == 3)
    tr = [t for i, t in enumerate(perfect_tracks(edges)) if i != gone]
    got = fit_staircases(tr, camera_pose(0.0), TH, floor_z=0.0)
    assert len(got) == 1 and got[0].n_steps == 7, [sc.n_steps for sc in got]
    assert got[0].riser_m == pytest.approx(0.15) and got[0].tread_m == pytest.approx(0.37)
    off = StairModelThresholds(bridge_gaps=False)
    assert len(fit_staircases(tr, camera_pose(0.0), off, floor_z=0.0)) == 2
    # with no track where the missing step would be (its foot gone too), not bridged
    foot = next(i for i, e in enumerate(edges) if e.kind == "concave" and e.step == 3)
    bare = [t for t in tr if t.id != foot]
    assert len(fit_staircases(bare, camera_pose(0.0), TH, floor_z=0.0)) != 1


# ------------------------------------------------------------------------------------------
# count completeness (session 5): both ends of a flight seen
# ------------------------------------------------------------------------------------------


def _walk_complete(edges: list[SynthEdge], seed: int, y_end: float, steps: int = 60,
                   camera: CameraModel | None = CAM) -> tuple[list, list[float]]:
    """Like ``_walk`` with the camera given to the model (count completeness)."""
    rng = np.random.default_rng(seed)
    lm = LineMap(LineMapThresholds(), CAM)
    model = StairModel(TH, camera)
    results, ys = [], np.linspace(0.0, y_end, steps)
    for f, y in enumerate(ys):
        T = camera_pose(y, z=1.75 + 0.02 * np.sin(f * 0.8), pitch_deg=30 + 2 * np.sin(f * 0.5),
                        roll_deg=1.5 * np.sin(f * 0.4), x=0.03 * np.sin(f * 0.4))
        tracks = lm.update(observe(edges, T, rng), T, f)
        results.append(model.update(tracks, T, floor_z=0.0))
    return results, list(ys)


def test_next_step_place_beyond_both_ends() -> None:
    from assistant.track.stair_model import next_step_place

    up = fit_staircases(perfect_tracks(make_stair(n=4, riser=0.17, tread=0.3, y0=3.0)),
                        camera_pose(0.0), TH)[0]
    p0, p1, end = next_step_place(up, far=True)
    mid = 0.5 * (p0 + p1)
    # beyond the top nosing (y = 3.0 + 3 * 0.3, z = 4 * 0.17): one tread on, one riser up
    assert end == pytest.approx([0.0, 3.9, 0.68])
    assert mid == pytest.approx([0.0, 4.2, 0.85])
    q0, q1, first = next_step_place(up, far=False)
    assert 0.5 * (q0 + q1) == pytest.approx([0.0, 2.7, 0.0])  # before the first: the floor
    down = fit_staircases(perfect_tracks(make_stair(n=4, direction="down", y0=2.0)),
                          camera_pose(0.0), TH)[0]
    p0, p1, end = next_step_place(down, far=True)
    assert 0.5 * (p0 + p1) == pytest.approx([0.0, 2.0 + 4 * 0.29, -4 * 0.17])
    # a flight whose top step is the foot of an unseen riser has no seen far end
    edges = [e for e in make_stair(n=2, riser=0.17, tread=0.30, y0=1.0)
             if not (e.kind == "convex" and e.step == 1)]
    sc = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)[0]
    assert next_step_place(sc, far=True) is None


def test_place_beyond_a_flight_down_is_hidden_from_afar() -> None:
    from assistant.track.stair_model import next_step_place, place_in_view

    edges = make_stair(n=4, direction="down", riser=0.18, tread=0.26, y0=3.5)
    sc = fit_staircases(perfect_tracks(edges), camera_pose(0.0), TH)[0]
    p0, p1, end = next_step_place(sc, far=True)
    # from 3.5 m before the top nosing the sight line to the bottom passes below the flight's
    # last nosing (pitch 35 deg > the camera's 1.75 m over ~4.5 m): hidden
    assert not place_in_view(p0, p1, end, camera_pose(0.0), CAM, TH, occluded_by_end=True)
    # from 1.5 m before the top the lower floor is in sight
    assert place_in_view(p0, p1, end, camera_pose(2.0), CAM, TH, occluded_by_end=True)
    # from 0.5 m it has left the image at the bottom
    assert not place_in_view(p0, p1, end, camera_pose(3.0), CAM, TH, occluded_by_end=True)
    # behind the camera: never
    assert not place_in_view(p0, p1, end, camera_pose(8.0), CAM, TH, occluded_by_end=True)


def test_short_flight_up_is_complete_once_its_top_is_seen() -> None:
    edges = make_stair(n=4, riser=0.17, tread=0.30, width=1.3, y0=5.5)
    results, ys = _walk_complete(edges, 3, 3.5)
    final = results[-1][0]
    assert final.n_steps == 4 and final.count_complete
    assert final.confidences["count_complete"] >= 1.0 - TH.complete_p_miss ** 6
    # every frame said complete has the whole count
    assert all(r[0].n_steps == 4 for r in results if r and r[0].count_complete)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_long_flight_is_never_complete_while_its_far_end_is_unseen(direction: str) -> None:
    # 14 steps: from 2.5 m the helmet camera (30 deg down) sees neither the top of the flight
    # up nor the foot of the flight down
    edges = make_stair(n=14, riser=0.17, tread=0.28, y0=6.0, direction=direction)
    results, ys = _walk_complete(edges, 4, 3.5)
    reported = [r[0] for r in results if r]
    assert reported, "the flight is reported"
    assert all(sc.n_steps < 14 for sc in reported)
    assert not any(sc.count_complete for sc in reported)
    assert all(sc.confidences["count_complete"] == 0.0 for sc in reported)


def test_no_camera_never_complete() -> None:
    edges = make_stair(n=4, riser=0.17, tread=0.30, width=1.3, y0=5.5)
    results, _ = _walk_complete(edges, 3, 3.5, camera=None)
    assert results[-1] and results[-1][0].n_steps == 4
    assert not any(sc.count_complete for r in results for sc in r)


def test_a_track_at_the_next_step_place_withdraws_the_complete_count() -> None:
    from assistant.track.stair_model import next_step_place, place_empty

    edges = make_stair(n=4, riser=0.17, tread=0.30, width=1.3, y0=2.0)
    model = StairModel(TH, CAM)
    T = camera_pose(0.0)
    frame = iter(range(1, 1000))
    for _ in range(TH.complete_min_frames):
        tracks = _seen_on(perfect_tracks(edges), next(frame))
        out = model.update(tracks, T, floor_z=0.0)
    assert out[0].n_steps == 4 and out[0].count_complete
    # a young nosing track (one detection, not valid) where a fifth step would be: not
    # counted as a step yet, but the count is no longer complete
    p0, p1, _ = next_step_place(out[0], far=True)
    p0, p1 = p0 + np.array([0.0, 0.12, 0.03]), p1 + np.array([0.0, 0.12, 0.03])
    assert not place_empty(p0, p1, out[0], [track(LineSegment3D(p0, p1, "convex", "world", 1),
                                                    99, n=1)], True)
    # ... placed where no flight continues it exactly (0.12 m off): the flight stays at 4
    f = next(frame)
    young = LineTrack(99, LineSegment3D(p0, p1, "convex", "world", 1), 1, f, False, 1, f,
                      (("convex", 1),), (False, False), True)
    out = model.update(_seen_on(perfect_tracks(edges), f) + [young], T, floor_z=0.0)
    assert out[0].n_steps == 4 and not out[0].count_complete
    # the place seen empty again: complete after complete_min_frames more frames, not before
    for k in range(TH.complete_min_frames):
        out = model.update(_seen_on(perfect_tracks(edges), next(frame)), T, floor_z=0.0)
        assert out[0].count_complete == (k == TH.complete_min_frames - 1)
    # frames on which nothing was detected (the same tracks, no new detection) do not count
    model = StairModel(TH, CAM)
    tracks = _seen_on(perfect_tracks(edges), 1)
    for _ in range(3 * TH.complete_min_frames):
        out = model.update(tracks, T, floor_z=0.0)
    assert not out[0].count_complete


def _seen_on(tracks: list[LineTrack], frame: int) -> list[LineTrack]:
    """The tracks as the line map publishes them after a frame that detected each of them."""
    return [dataclasses.replace(t, last_seen_frame=frame) for t in tracks]


def test_absorbed_first_nosing_does_not_complete_the_near_end() -> None:
    """Mixed-walk seed 1, flight #9 (6 steps up, said "5 steps" as complete): the detector
    found every nosing, but false drop edges at the foot of the first riser shared the first
    nosing's track (convex and drop edges share tracks) and dragged it 0.11 m down. The model
    dropped that track; the place of one more step before its new first step -- the first
    nosing itself -- had no track within half a riser for 6 frames, and the count of 5 was
    claimed complete. Two tests now refuse it: the first nosing detected at the place on
    this frame (the line map's detections), and the first step lying two risers above the
    walker's floor."""
    from assistant.track.line_map import Tracks
    from assistant.track.stair_model import next_step_place, place_empty

    riser, tread = 0.139, 0.364
    edges = make_stair(n=6, riser=riser, tread=tread, width=1.53, y0=2.5)
    nosings = [e for e in edges if e.kind == "convex"]
    concave = [e for e in edges if e.kind == "concave"]
    first = nosings[0]
    # the corrupted track: on the first nosing's line 0.11 m down, twice as long (the floor
    # line runs beyond the flight)
    low = np.array([0.0, -0.04, -0.11])
    wide = (first.p1 - first.p0) * 0.5
    absorbed = LineTrack(90, LineSegment3D(first.p0 + low - wide, first.p1 + low + wide, "drop",
                                           "world", 60, 0.06), 60, 0, True, 15, 0,
                         (("convex", 20), ("drop", 40)), (False, False), True)
    kept = [track(LineSegment3D(e.p0, e.p1, e.kind, "world", 10), i)  # type: ignore[arg-type]
            for i, e in enumerate(nosings[1:] + concave[1:])]
    # what the detector gave on each frame: every nosing, the first one too
    det = (np.array([e.p0 for e in nosings]), np.array([e.p1 for e in nosings]),
           np.zeros(len(nosings), dtype=bool))

    def frame_tracks(f: int, with_detections: bool = True) -> Tracks:
        out = Tracks(_seen_on(kept + [absorbed], f))
        out.detections = det if with_detections else None
        return out

    T = camera_pose(0.0)
    sc = fit_staircases(frame_tracks(1), T, TH, floor_z=0.0)[0]
    assert sc.n_steps == 5  # the first nosing is not a step of the model
    q0, q1, _ = next_step_place(sc, far=False)
    # the tracks alone show nothing at the first nosing's place; the detections do
    assert place_empty(q0, q1, sc, frame_tracks(1), False)
    assert not place_empty(q0, q1, sc, frame_tracks(1), False, detections=det)
    # the whole model: never complete, with either test alone
    no_floor = dataclasses.replace(TH, complete_floor_check=False)
    for th, with_det in ((TH, True), (TH, False), (no_floor, True)):
        model = StairModel(th, CAM)
        for f in range(1, 4 * th.complete_min_frames):
            out = model.update(frame_tracks(f, with_det), camera_pose(min(0.02 * f, 0.5)),
                               floor_z=0.0)
            assert out and out[0].n_steps == 5 and not out[0].count_complete
    # the old rule (tracks only, no floor test) claims the count complete: what the walk said
    model = StairModel(no_floor, CAM)
    claims = [model.update(frame_tracks(f, False), camera_pose(min(0.02 * f, 0.5)),
                           floor_z=0.0)[0].count_complete
              for f in range(1, 4 * TH.complete_min_frames)]
    assert claims[-1]


def test_line_map_returns_the_frames_detections_in_the_world() -> None:
    lm = LineMap(LineMapThresholds(), CAM)
    T = camera_pose(1.0)
    segs = observe(make_stair(n=3, y0=4.0), T, np.random.default_rng(2))
    out = lm.update(segs, T, 0)
    assert isinstance(out, tuple) and out.detections is not None
    p0, p1, concave = out.detections
    kept = [g for g in segs if g.length_m >= LineMapThresholds().min_length_m]
    assert p0.shape == (len(kept), 3) and concave.shape == (len(kept),)
    want = np.array([T[:3, :3] @ np.asarray(g.p0) + T[:3, 3] for g in kept])
    assert np.allclose(np.sort(p0, axis=0), np.sort(want, axis=0))
    assert concave.sum() == sum(g.kind == "concave" for g in kept)


def test_a_first_step_two_risers_above_the_floor_is_never_complete() -> None:
    # a flight up whose first nosing was never tracked at all (no track anywhere near it):
    # the place before its second nosing shows nothing, but that nosing is two risers above
    # the walker's floor, so a step before it is missing
    edges = make_stair(n=5, riser=0.17, tread=0.30, width=1.3, y0=2.5)
    nosings = [e for e in edges if e.kind == "convex"]
    concave = [e for e in edges if e.kind == "concave"]
    kept = [track(LineSegment3D(e.p0, e.p1, e.kind, "world", 10), i)  # type: ignore[arg-type]
            for i, e in enumerate(nosings[1:] + concave[1:])]
    model = StairModel(TH, CAM)
    for f in range(1, 4 * TH.complete_min_frames):
        out = model.update(_seen_on(kept, f), camera_pose(min(0.02 * f, 0.5)), floor_z=0.0)
        assert out and out[0].n_steps == 4 and not out[0].count_complete
    # the whole flight: complete (its first step is one riser above the floor)
    model = StairModel(TH, CAM)
    full = perfect_tracks(edges)
    for f in range(1, 4 * TH.complete_min_frames):
        out = model.update(_seen_on(full, f), camera_pose(min(0.02 * f, 0.5)), floor_z=0.0)
    assert out[0].n_steps == 5 and out[0].count_complete


def test_shallow_drop_at_the_foot_of_a_flight_down_is_no_step() -> None:
    # a flight of 5 down seen from its top; one step's place beyond its foot, an edge whose
    # drop detector measured 0.09 m below it (the floor's edge, noise at the riser's foot): no
    # sixth step of a flight of 0.17 m risers (descend seed 5 said twelve steps of eleven)
    edges = make_stair(n=5, direction="down", y0=2.0)
    tracks = [dataclasses.replace(t, drop_height_m=0.17, n_drop_heights=6)
              for t in perfect_tracks(edges)]
    foot = edges[-1]
    shift = np.array([0.0, 0.29, -0.17])
    extra = LineTrack(50, LineSegment3D(foot.p0 + shift, foot.p1 + shift, "drop", "world", 6),
                      6, 0, True, 6, 0, (("drop", 6),), (False, False), True,
                      drop_height_m=0.09, n_drop_heights=6)
    T = camera_pose(0.0)
    assert fit_staircases(tracks + [extra], T, TH)[0].n_steps == 5
    # with the drop of a riser it is a sixth step; and the check can be turned off
    deep = dataclasses.replace(extra, drop_height_m=0.17)
    assert fit_staircases(tracks + [deep], T, TH)[0].n_steps == 6
    off = dataclasses.replace(TH, young_drop_check=False)
    assert fit_staircases(tracks + [extra], T, off)[0].n_steps == 6


def test_a_corrected_escalator_direction_withdraws_the_earlier_verdicts() -> None:
    """The escalator check said "down" for several frames, then revised it to "up" (that
    "down" rested on missing depth: ``recognition["corrected"]``). The earlier verdicts saw
    the steps move in the direction now revised: their weight goes to "up", so the very frame
    of the correction reports the escalator going up (never "fixed" in between); without the
    flag the evidence "down" built up still outweighs it."""
    edges = make_stair(n=6, y0=3.0)
    down = {"label": "none", "score": 0.5, "moving": True, "motion": "down"}
    for flag, want in ((True, "escalator_up"), (False, "escalator_down")):
        model = StairModel(TH)
        for f in range(6):
            got = model.update(perfect_tracks(edges), camera_pose(0.1 * f), recognition=down)
        assert got[0].kind == "escalator_down"
        rec = dict(down, motion="up")
        if flag:
            rec["corrected"] = True
        for f in range(6, 8):
            got = model.update(perfect_tracks(edges), camera_pose(0.1 * f), recognition=rec)
            assert got[0].kind == want, (flag, f, got[0].kind)
