"""Line-track map (Harms et al. 2015, Sec. III D) on hand-built and synthetic edge sequences."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from assistant.settings import LineMapThresholds
from assistant.track.line_map import LineMap, line_distance_m, segment_to_world
from assistant.types import LineSegment3D
from tests.track.test_stair_model import CAM, camera_pose, make_stair, observe

TH = LineMapThresholds()


def _cam_seg(T: np.ndarray, p0, p1, kind: str = "convex") -> LineSegment3D:
    """A world segment expressed in the camera frame of ``T`` (with image end points)."""
    R, t = T[:3, :3], T[:3, 3]
    a = R.T @ (np.asarray(p0, float) - t)
    b = R.T @ (np.asarray(p1, float) - t)
    uv = [(CAM.fx * p[0] / p[2] + CAM.cx, CAM.fy * p[1] / p[2] + CAM.cy) for p in (a, b)]
    return LineSegment3D(a, b, kind, "camera", 50, 0.0, None, uv[0], uv[1])  # type: ignore[arg-type]


def test_segment_to_world_round_trip() -> None:
    T = camera_pose(1.0, yaw_deg=20.0)
    s = _cam_seg(T, (-0.5, 4.0, 0.17), (0.5, 4.0, 0.17))
    w = segment_to_world(s, T)
    assert w.frame == "world"
    assert w.p0 == pytest.approx([-0.5, 4.0, 0.17]) and w.p1 == pytest.approx([0.5, 4.0, 0.17])
    assert segment_to_world(w, T) is w


def test_validity_after_n_min_detections_and_filtering() -> None:
    rng = np.random.default_rng(0)
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0)
    truth = (np.array([-0.5, 3.0, 0.17]), np.array([0.5, 3.0, 0.17]))
    valid_at = None
    for f in range(10):
        # position noise (the whole edge), and each end falling short of the true end (as the
        # edge detector's ends do, see observe())
        off = rng.normal(0, 0.01, 3)
        short = np.abs(rng.normal(0, 0.03, 2))
        s = _cam_seg(T, truth[0] + off + [short[0], 0, 0], truth[1] + off - [short[1], 0, 0])
        tracks = lm.update([s], T, f)
        assert len(tracks) == 1
        if tracks[0].valid and valid_at is None:
            valid_at = f
    assert valid_at == TH.n_min - 1
    t = tracks[0]
    assert t.n_detections == 10 and t.hits_recent == 10 and t.last_seen_frame == 9
    mid_err = line_distance_m(np.asarray(t.segment.midpoint), t.segment.direction,
                              0.5 * (truth[0] + truth[1]))
    assert mid_err < 0.01  # averaged below the single-detection noise (~0.014 m)
    assert t.segment.length_m == pytest.approx(1.0, abs=0.02)
    assert t.segment.frame == "world" and t.segment.kind == "convex"


def test_d_min_within_kind_only() -> None:
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0)
    a = _cam_seg(T, (-0.5, 3.0, 0.17), (0.5, 3.0, 0.17), "convex")
    near = _cam_seg(T, (-0.5, 3.17, 0.17), (0.5, 3.17, 0.17), "convex")  # 0.17 m: too close
    concave = _cam_seg(T, (-0.5, 3.0, 0.0), (0.5, 3.0, 0.0), "concave")  # one riser below
    drop = _cam_seg(T, (-0.5, 3.02, 0.17), (0.5, 3.02, 0.17), "drop")  # same nosing
    far = _cam_seg(T, (-0.5, 3.3, 0.34), (0.5, 3.3, 0.34), "convex")  # next nosing
    tracks = lm.update([a, near, concave, drop, far], T, 0)
    kinds = sorted(t.segment.kind for t in tracks)
    assert kinds == ["concave", "convex", "convex"]
    nosing = min((t for t in tracks if t.segment.kind == "convex"), key=lambda t: t.segment.p0[1])
    assert dict(nosing.kind_counts) == {"convex": 1, "drop": 1}


def test_out_of_view_kept_in_view_undetected_erased() -> None:
    th = dataclasses.replace(TH, t_p_frames=5)
    lm = LineMap(th, CAM)
    T = camera_pose(0.0)
    seen = _cam_seg(T, (-0.5, 3.0, 0.17), (0.5, 3.0, 0.17))
    for f in range(4):
        lm.update([seen], T, f)
    tid = lm.tracks[0].id
    # turn around: the track is out of view and must survive any number of frames
    T_back = camera_pose(0.0, yaw_deg=180.0)
    for f in range(4, 30):
        tracks = lm.update([], T_back, f)
        assert [t.id for t in tracks] == [tid]
        assert not tracks[0].in_view
    assert not tracks[0].valid  # no recent detections, but kept for the stair model
    # back in view without detections: erased after T_p frames
    for f in range(30, 34):
        assert len(lm.update([], T, f)) == 1
    assert lm.update([], T, 34) == ()


def test_clipped_ends_do_not_shorten_the_track() -> None:
    lm = LineMap(TH, CAM)
    edge = (np.array([-1.5, 3.0, 0.17]), np.array([1.5, 3.0, 0.17]))
    # far away the whole 3 m edge is visible; close up only the middle (clipped at the border)
    rng = np.random.default_rng(2)
    for f, y in enumerate(np.linspace(-3.5, 1.5, 30)):
        T = camera_pose(y, pitch_deg=25.0)
        segs = observe([_edge(edge)], T, rng, p_miss=0.0)
        lm.update(segs, T, f)
    t = lm.tracks[0]
    assert t.segment.length_m == pytest.approx(3.0, abs=0.06)
    assert t.clipped == (False, False)


def test_extent_is_the_union_of_partial_observations() -> None:
    # a 3 m nosing seen in alternating halves (the detector's test failing along it): the
    # track spans the whole edge, not the average piece
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0, pitch_deg=20.0)
    for f in range(12):
        x0, x1 = ((-1.5, 0.3), (-0.3, 1.5))[f % 2]
        lm.update([_cam_seg(T, (x0, 3.0, 0.17), (x1, 3.0, 0.17))], T, f)
    (t,) = lm.tracks
    assert t.segment.length_m == pytest.approx(3.0, abs=0.01)
    # the session-1 rule (median of each end) gives the average piece instead
    med = LineMap(dataclasses.replace(TH, extent="median"), CAM)
    for f in range(12):
        x0, x1 = ((-1.5, 0.3), (-0.3, 1.5))[f % 2]
        med.update([_cam_seg(T, (x0, 3.0, 0.17), (x1, 3.0, 0.17))], T, f)
    assert med.tracks[0].segment.length_m < 2.5


def test_one_observation_cannot_stretch_a_track() -> None:
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0, pitch_deg=20.0)
    for f in range(10):
        x1 = 1.4 if f == 4 else 0.5  # one detection runs on along a wall base
        lm.update([_cam_seg(T, (-0.5, 3.0, 0.17), (x1, 3.0, 0.17))], T, f)
    assert lm.tracks[0].segment.length_m == pytest.approx(1.0, abs=0.01)


def test_collinear_pieces_of_one_edge_merge() -> None:
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0, pitch_deg=20.0)
    # first two pieces 0.9 m apart (two tracks), later seen with a 0.3 m gap between them
    for f in range(12):
        a, b = ((-1.5, -0.6), (0.3, 1.5)) if f < 4 else ((-1.5, 0.0), (0.3, 1.5))
        segs = [_cam_seg(T, (a[0], 3.0, 0.17), (a[1], 3.0, 0.17)),
                _cam_seg(T, (b[0], 3.0, 0.17), (b[1], 3.0, 0.17))]
        tracks = lm.update(segs, T, f)
        if f == 3:
            assert len(tracks) == 2
    assert len(tracks) == 1
    assert tracks[0].segment.length_m == pytest.approx(3.0, abs=0.01)
    assert tracks[0].n_detections == 24


def test_drop_heights_are_averaged_per_track() -> None:
    lm = LineMap(TH, CAM)
    T = camera_pose(0.0, pitch_deg=20.0)
    base = _cam_seg(T, (-0.5, 3.0, 0.0), (0.5, 3.0, 0.0), "drop")
    for f, h in enumerate((0.15, None, 0.17, float("nan"), 0.16)):
        lm.update([dataclasses.replace(base, drop_height_m=h)], T, f)
    (t,) = lm.tracks
    assert t.drop_height_m == pytest.approx(0.16) and t.n_drop_heights == 3
    assert t.segment.drop_height_m == pytest.approx(0.16)
    assert t.n_detections == 5
    plain = LineMap(TH, CAM)
    plain.update([base], T, 0)
    assert plain.tracks[0].drop_height_m is None and plain.tracks[0].n_drop_heights == 0


def _edge(e):
    from tests.track.test_stair_model import SynthEdge

    return SynthEdge("convex", e[0], e[1], 0)


@pytest.mark.parametrize("filt", ["mean", "weighted_mean", "kalman"])
def test_walk_toward_stairs_one_track_per_edge(filt: str) -> None:
    th = dataclasses.replace(TH, filter=filt)
    edges = make_stair(n=6, riser=0.17, tread=0.29, width=1.2, y0=5.0)
    rng = np.random.default_rng(7)
    lm = LineMap(th, CAM)
    ids_per_frame = []
    by_id: list[dict] = []
    for f, y in enumerate(np.linspace(0.0, 2.5, 40)):
        T = camera_pose(y, z=1.75 + 0.02 * np.sin(f), roll_deg=np.sin(0.3 * f))
        tracks = lm.update(observe(edges, T, rng), T, f)
        ids_per_frame.append({t.id for t in tracks})
        by_id.append({t.id: t for t in tracks})
    valid = [t for t in tracks if t.valid]
    # every true edge is tracked exactly once, and there are no spurious valid tracks
    assert len(valid) == len(edges)
    for e in edges:
        mid = 0.5 * (e.p0 + e.p1)
        d = [np.linalg.norm(np.asarray(t.segment.midpoint) - mid) for t in valid]
        assert min(d) < 0.05
        best = valid[int(np.argmin(d))]
        assert best.segment.kind == e.kind
        assert abs(best.segment.midpoint[2] - mid[2]) < 0.012
    # ids are stable while walking up to the stairs: a track only disappears when it is a
    # duplicate folded into an older track of the same edge (same kind, within merge_m; the
    # survivor may move a little with the folded detections)
    for k, (a, b) in enumerate(zip(ids_per_frame, ids_per_frame[1:], strict=False)):
        for lost in a - b:
            gone = by_id[k][lost]
            older = [t for t in by_id[k + 1].values() if t.id < lost
                     and t.segment.kind == gone.segment.kind
                     and line_distance_m(np.asarray(t.segment.p0), t.segment.direction,
                                         gone.segment.midpoint) < 2 * th.merge_m]
            assert older, f"track {lost} vanished at frame {k + 1} without a duplicate"


def test_bad_pose_message() -> None:
    lm = LineMap(TH, CAM)
    with pytest.raises(ValueError, match="frame 3"):
        lm.update([], np.full((4, 4), np.nan), 3)


def test_short_oblique_pieces_do_not_turn_a_long_track() -> None:
    """weighted_mean: a detection's direction counts by its squared length too (session 7).
    One 1 m detection of a nosing and four 0.3 m pieces of it 8 deg off (within the
    association gate; a stair seen obliquely): the track's direction stays within 2.5 deg of
    the long detection's, where the unweighted average turns it by about 6 deg (approach-up
    seed 1: the flight's first two nosing tracks 15 deg apart failed the two-nosing
    orientation test)."""
    T = camera_pose(0.0)
    c = np.array([0.0, 3.0, 0.17])
    u = np.array([1.0, 0.0, 0.0])
    a = np.radians(8.0)
    v = np.array([np.cos(a), np.sin(a), 0.0])

    def heading(th: LineMapThresholds) -> float:
        lm = LineMap(th, CAM)
        segs = [_cam_seg(T, c - 0.5 * u, c + 0.5 * u)] + [
            _cam_seg(T, c + x * u - 0.15 * v, c + x * u + 0.15 * v) for x in (-0.3, -0.1, 0.1, 0.3)]
        for f, s in enumerate(segs):
            tracks = lm.update([s], T, f)
        assert len(tracks) == 1
        d = tracks[0].segment.direction
        return float(np.degrees(np.arctan2(abs(d[1]), abs(d[0]))))

    assert heading(TH) < 2.5
    assert heading(dataclasses.replace(TH, direction_weight_length=False)) > 5.0
