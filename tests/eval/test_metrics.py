"""Metrics on hand-built predictions with known errors: every number is checked exactly."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from assistant.eval.metrics import (
    LABELS,
    FramePrediction,
    MatchRule,
    PredictedStaircase,
    ScoreOptions,
    TrueView,
    WalkScore,
    match_frame,
    prediction_from_result,
    score_walk,
    staircase_label,
    summarize,
    true_bearing_deg,
    true_distance_m,
)
from assistant.types import (
    Announcement,
    CameraModel,
    FrameTruth,
    LabelBox,
    LedgeTruth,
    LineSegment3D,
    Staircase,
    StaircaseTruth,
    Step,
    StepTruth,
    WalkTruth,
)

NS = 1_000_000_000 // 10  # 10 Hz


def _steps(n: int, riser: float, tread: float, width: float, y0: float,
           sign: float = 1.0) -> tuple[StepTruth, ...]:
    out = []
    for k in range(n):
        y = y0 + k * tread
        z = sign * (k + 1) * riser
        nos = np.array([[-width / 2, y, z], [width / 2, y, z]])
        corners = np.zeros((8, 3))
        out.append(StepTruth(riser, tread, width, nos, corners))
    return tuple(out)


UP = StaircaseTruth(1, "fixed", "up", _steps(8, 0.17, 0.30, 1.2, 6.0), 0.17, 0.30, 1.2)
DOWN = StaircaseTruth(2, "fixed", "down", _steps(5, 0.15, 0.32, 1.5, 4.0, -1.0), 0.15, 0.32, 1.5)


def _pred(pid: int, d: float, label: str = "up", dr: float = 0.01, dt: float = -0.02,
          dw: float = 0.05, n: int = 8, truth: StaircaseTruth = UP) -> PredictedStaircase:
    pitch = math.degrees(math.atan2(truth.riser_m + dr, truth.tread_m + dt))
    return PredictedStaircase(id=pid, label=label, first_step_distance_m=d,
                              riser_m=truth.riser_m + dr, tread_m=truth.tread_m + dt,
                              width_m=truth.width_m + dw, pitch_deg=pitch, n_steps=n)


def _walk_a() -> tuple[list[FramePrediction], list[FrameTruth]]:
    """Stair 1 in range at 5, 4, 3, 2, 1, 0.5 m; then two empty frames.

    Frame 0 missed; frames 1-5 reported (distance +0.1 m, riser +1 cm, tread -2 cm, width +5 cm,
    frame 5 one step short); frame 6 nothing; frame 7 a false 'down' at 2 m. 'stairs' announced
    at frame 2 (true distance 3 m)."""
    dists = [5.0, 4.0, 3.0, 2.0, 1.0, 0.5]
    truths, preds = [], []
    for i, d in enumerate(dists):
        truths.append(FrameTruth(i, i * NS, in_view=(1,), in_range=(1,),
                                 first_step_distance_m={1: d}, steps_ahead={1: 8}, label="up"))
        stairs = () if i == 0 else (_pred(7, d + 0.1, n=7 if i == 5 else 8),)
        ann = (Announcement(i * NS, "stairs", 1, "stairs up, 3 metres"),) if i == 2 else ()
        timings = {"edges": float(10 + i), "track": 2.0}
        preds.append(FramePrediction(i, i * NS, stairs, ann, timings))
    for i in (6, 7):
        truths.append(FrameTruth(i, i * NS, label="none"))
        stairs = (_pred(9, 2.0, label="down"),) if i == 7 else ()
        preds.append(FramePrediction(i, i * NS, stairs, (), {"edges": float(10 + i),
                                                             "track": 2.0}))
    return preds, truths


def _walk_b() -> tuple[list[FramePrediction], list[FrameTruth]]:
    """Stair 2 (down) in range for three frames, never reported."""
    truths = [FrameTruth(i, i * NS, in_view=(2,), in_range=(2,), first_step_distance_m={2: d},
                         label="down") for i, d in enumerate([3.0, 2.0, 1.0])]
    preds = [FramePrediction(i, i * NS, (), (), {"edges": 20.0, "track": 2.0}) for i in range(3)]
    return preds, truths


def _summary() -> dict:
    pa, ta = _walk_a()
    pb, tb = _walk_b()
    sa = score_walk(pa, ta, WalkTruth("a", 1, (UP,)), name="a")
    sb = score_walk(pb, tb, WalkTruth("b", 2, (DOWN,)), name="b")
    return summarize([sa, sb])


def test_detection_counts_and_rates() -> None:
    s = _summary()
    d = s["detection"]
    assert s["frames"] == 11
    assert (d["tp"], d["fp"], d["fn"], d["tn"]) == (5, 1, 4, 1)
    assert d["precision"] == pytest.approx(5 / 6)
    assert d["recall"] == pytest.approx(5 / 9)
    p, r = 5 / 6, 5 / 9
    assert d["f1"] == pytest.approx(2 * p * r / (p + r))


def test_confusion_and_per_class() -> None:
    d = _summary()["detection"]
    labs = d["confusion"]["labels"]
    assert labs == list(LABELS)
    M = np.asarray(d["confusion"]["matrix"])
    ix = {lab: i for i, lab in enumerate(labs)}
    expect = np.zeros((5, 5), dtype=int)
    expect[ix["up"], ix["up"]] = 5
    expect[ix["up"], ix["none"]] = 1
    expect[ix["none"], ix["none"]] = 1
    expect[ix["none"], ix["down"]] = 1
    expect[ix["down"], ix["none"]] = 3
    assert (M == expect).all()
    pc = d["per_class"]
    assert pc["up"]["precision"] == 1.0 and pc["up"]["recall"] == pytest.approx(5 / 6)
    assert pc["down"]["precision"] == 0.0 and pc["down"]["recall"] == 0.0
    assert pc["none"]["precision"] == pytest.approx(1 / 5)
    assert pc["none"]["recall"] == pytest.approx(1 / 2)
    # no escalator in truth or prediction: undefined, never 0
    assert pc["escalator_up"]["precision"] is None and pc["escalator_up"]["recall"] is None
    assert d["accuracy"] == pytest.approx(6 / 11)


def test_geometry_errors_exact() -> None:
    g = _summary()["geometry"]
    assert g["riser_cm"]["n"] == 5
    assert g["riser_cm"]["mean"] == pytest.approx(1.0, abs=1e-9)
    assert g["riser_cm"]["std"] == pytest.approx(0.0, abs=1e-9)
    assert g["riser_cm"]["percent_mean"] == pytest.approx(100 * 0.01 / 0.17)
    assert g["tread_cm"]["mean"] == pytest.approx(-2.0, abs=1e-9)
    assert g["width_cm"]["mean"] == pytest.approx(5.0, abs=1e-9)
    true_pitch = math.degrees(math.atan2(0.17, 0.30))
    est_pitch = math.degrees(math.atan2(0.18, 0.28))
    assert g["pitch_deg"]["mean"] == pytest.approx(est_pitch - true_pitch)
    assert g["distance_m"]["mean_abs"] == pytest.approx(0.1)
    assert g["distance_m"]["p95_abs"] == pytest.approx(0.1)
    assert g["distance_m"]["mean"] == pytest.approx(0.1)
    # frames within 3 m: 3, 2, 1, 0.5 m -> counts 8, 8, 8, 7: per-frame 3 / 4, median exact
    assert g["step_count_frame_exact_rate"] == pytest.approx(3 / 4)
    assert g["step_count_exact_rate"] == 1.0
    bins = {(b["lo_m"], b["hi_m"]): b["n"] for b in g["distance_m"]["by_distance"]}
    assert bins[(0.0, 1.0)] == 1 and bins[(4.0, 6.0)] == 1 and bins[(3.0, 4.0)] == 1


def test_riser_std_with_two_different_errors() -> None:
    """Errors +1 cm and +3 cm: mean 2 cm, population std 1 cm."""
    truths = [FrameTruth(i, i * NS, in_view=(1,), in_range=(1,), first_step_distance_m={1: 2.0},
                         label="up") for i in range(2)]
    preds = [FramePrediction(i, i * NS, (_pred(1, 2.0, dr=dr),)) for i, dr in
             enumerate([0.01, 0.03])]
    g = summarize([score_walk(preds, truths, WalkTruth("x", 0, (UP,)))])["geometry"]
    assert g["riser_cm"]["mean"] == pytest.approx(2.0)
    assert g["riser_cm"]["std"] == pytest.approx(1.0)


def test_false_staircases_and_timeliness() -> None:
    s = _summary()
    assert s["false_staircases"] == 1
    assert s["false_staircase_frames"] == 1
    t = s["timeliness"]
    assert t["first_announced_m"] == [3.0, None]
    assert t["first_reported_m"] == [4.0, None]
    assert t["missed"] == 1
    assert t["never_reported"] == 1
    assert t["announced_at_least_2.5m_rate"] == pytest.approx(1 / 2)


def test_speed_and_announcements() -> None:
    s = _summary()
    edges = [10, 11, 12, 13, 14, 15, 16, 17, 20, 20, 20]
    assert s["speed"]["stages_ms"]["edges"]["median"] == pytest.approx(np.median(edges))
    assert s["speed"]["stages_ms"]["edges"]["p95"] == pytest.approx(np.percentile(edges, 95))
    assert s["speed"]["stages_ms"]["track"]["median"] == 2.0
    assert s["speed"]["fps"] == pytest.approx(1000.0 / (np.mean(edges) + 2.0))
    a = s["announcements"]
    assert a["count"] == 1 and a["by_topic"] == {"stairs": 1}
    # walk a: 8 frames at 10 Hz = 0.8 s; walk b: 3 frames = 0.3 s
    assert a["duration_s"] == pytest.approx(1.1)
    assert a["per_minute"] == pytest.approx(60 / 1.1)


def test_total_timing_key_is_used_when_present() -> None:
    preds = [FramePrediction(0, 0, (), (), {"a": 1.0, "b": 2.0, "total": 5.0})]
    s = summarize([score_walk(preds)])
    assert s["speed"]["total_ms"]["median"] == 5.0
    assert set(s["speed"]["stages_ms"]) == {"a", "b"}


def test_no_truth_gives_nulls_not_zeros() -> None:
    preds = [FramePrediction(i, i * NS, (_pred(1, 2.0),), (), {"x": 1.0}) for i in range(3)]
    s = summarize([score_walk(preds)])
    assert s["frames"] == 3
    assert s["detection"]["precision"] is None and s["detection"]["confusion"] is None
    assert s["detection"]["per_class"]["up"]["recall"] is None
    assert s["false_staircases"] is None
    assert s["geometry"]["riser_cm"]["mean"] is None
    assert s["geometry"]["step_count_exact_rate"] is None
    assert s["geometry"]["distance_m"]["mean_abs"] is None
    assert s["timeliness"]["first_announced_m"] is None
    assert s["boxes"] is None and s["reference"] is None
    assert s["speed"]["fps"] == pytest.approx(1000.0)


def test_negative_walk_counts_every_report_as_false() -> None:
    truths = [FrameTruth(i, i * NS) for i in range(4)]
    preds = [FramePrediction(i, i * NS, (_pred(3, 2.0),) if i in (1, 2) else ()) for i in
             range(4)]
    preds[3] = FramePrediction(3, 3 * NS, (_pred(4, 1.0, label="down"),))
    s = summarize([score_walk(preds, truths, WalkTruth("corridor", 0, (), negative=True))])
    assert s["false_staircases"] == 2
    assert s["negatives"]["false_staircases"] == 2
    assert s["negatives"]["frames_with_report"] == 3
    assert s["detection"]["fp"] == 3 and s["detection"]["tn"] == 1
    assert s["detection"]["recall"] is None
    assert s["detection"]["precision"] == 0.0
    # no staircase truth on a negative: geometry and timeliness are undefined
    assert s["geometry"]["riser_cm"]["mean"] is None
    assert s["timeliness"]["missed"] is None


def test_in_view_but_out_of_range_is_ignored() -> None:
    truths = [FrameTruth(0, 0, in_view=(1,), first_step_distance_m={1: 9.0})]
    preds = [FramePrediction(0, 0, (_pred(5, 9.2),))]
    sc = score_walk(preds, truths, WalkTruth("far", 0, (UP,)))
    assert sc.ignored_frames == 1 and sc.tp + sc.fp + sc.fn + sc.tn == 0
    assert sc.false_ids == []  # matched to the far staircase, so not false
    assert sc.staircases == []  # never in range: not scored for timeliness


def test_match_prefers_same_class_then_distance() -> None:
    cands = [TrueView(1, "up", 3.0), TrueView(2, "down", 3.2)]
    preds = [PredictedStaircase(10, "down", 3.05), PredictedStaircase(11, "up", 3.1)]
    assert match_frame(preds, cands) == [(0, 1), (1, 0)]
    # gates: 0.5 m or 25 % of the true distance, whichever is larger
    assert match_frame([PredictedStaircase(1, "up", 1.6)], [TrueView(1, "up", 1.0)]) == []
    assert match_frame([PredictedStaircase(1, "up", 1.4)], [TrueView(1, "up", 1.0)]) == [(0, 0)]
    assert match_frame([PredictedStaircase(1, "up", 7.4)], [TrueView(1, "up", 6.0)]) == [(0, 0)]
    assert match_frame([PredictedStaircase(1, "up", 7.6)], [TrueView(1, "up", 6.0)]) == []
    # bearing gate when both are known
    far_side = PredictedStaircase(1, "up", 3.0, bearing_deg=40.0)
    assert match_frame([far_side], [TrueView(1, "up", 3.0, bearing_deg=0.0)]) == []
    assert match_frame([far_side], [TrueView(1, "up", 3.0)]) == [(0, 0)]
    assert match_frame([far_side], [TrueView(1, "up", 3.0, 0.0)], MatchRule(bearing_deg=45.0))


def test_wrong_class_still_matched_for_geometry() -> None:
    truths = [FrameTruth(0, 0, in_view=(1,), in_range=(1,), first_step_distance_m={1: 2.0},
                         label="up")]
    preds = [FramePrediction(0, 0, (_pred(1, 2.0, label="down"),))]
    s = summarize([score_walk(preds, truths, WalkTruth("x", 0, (UP,)))])
    assert s["geometry"]["riser_cm"]["n"] == 1
    assert s["geometry"]["class_agreement"] == 0.0
    assert s["false_staircases"] == 0
    assert s["detection"]["per_class"]["up"]["recall"] == 0.0


def test_truth_geometry_helpers() -> None:
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # optical axis along +y
    T[:3, 3] = [0.0, 1.0, 1.7]
    assert true_distance_m(UP, T) == pytest.approx(5.0)
    assert true_bearing_deg(UP, T) == pytest.approx(0.0, abs=1e-9)
    T2 = T.copy()
    T2[0, 3] = -5.0  # walker 5 m to the left: stair centre 45 degrees to the right
    assert true_bearing_deg(UP, T2) == pytest.approx(45.0)
    # distance from geometry when the frame truth has none
    truths = [FrameTruth(0, 0, pose_world_cam=T, in_view=(1,), in_range=(1,), label="up")]
    preds = [FramePrediction(0, 0, (_pred(1, 5.2),))]
    sc = score_walk(preds, truths, WalkTruth("x", 0, (UP,)))
    assert sc.matches[0]["distance_err_m"] == pytest.approx(0.2)


def test_boxes_hit_when_edge_inside() -> None:
    box = LabelBox("down_steps", 100, 200, 300, 300)
    truths = [FrameTruth(i, i * NS, boxes=(box, LabelBox("mixed_gradient", 0, 0, 10, 10)))
              for i in range(4)]
    inside = PredictedStaircase(1, "down", 2.0, edge_uv=(150, 250, 250, 260))
    outside = PredictedStaircase(1, "down", 2.0, edge_uv=(400, 50, 500, 60))
    wrong = PredictedStaircase(1, "up", 2.0, edge_uv=(150, 250, 250, 260))
    preds = [FramePrediction(0, 0, (inside,)), FramePrediction(1, NS, (outside,)),
             FramePrediction(2, 2 * NS, (wrong,)), FramePrediction(3, 3 * NS, ())]
    s = summarize([score_walk(preds, truths, None, name="surdis")])
    b = s["boxes"]
    assert b["frames"] == 4 and b["hits"] == 1
    assert b["hit_rate"] == 0.25 and b["reported_rate"] == 0.75
    assert b["per_class"] == {"down": {"frames": 4, "hit_rate": 0.25}}
    # frame-level: every frame has a down box -> truth positive; box walks judge no false ids
    assert s["detection"]["tp"] == 3 and s["detection"]["fn"] == 1
    assert s["detection"]["per_class"]["down"]["recall"] == pytest.approx(2 / 4)
    assert s["false_staircases"] is None


def test_reference_geometry() -> None:
    stairs = [PredictedStaircase(1, "up", 1.0, riser_m=0.180, tread_m=0.297),
              PredictedStaircase(1, "up", 1.0, riser_m=0.160, tread_m=0.307)]
    preds = [FramePrediction(i, i * NS, (s,)) for i, s in enumerate(stairs)]
    preds.append(FramePrediction(2, 2 * NS, ()))
    opts = ScoreOptions(reference={"riser_m": 0.170, "tread_m": 0.297})
    s = summarize([score_walk(preds, options=opts)], opts)
    r = s["reference"]
    assert r["frames"] == 3 and r["reported_rate"] == pytest.approx(2 / 3)
    assert r["riser_cm"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert r["riser_cm"]["std"] == pytest.approx(1.0)
    assert r["tread_cm"]["mean"] == pytest.approx(0.5)


def test_prediction_from_result_projects_first_edge() -> None:
    cam = CameraModel(400.0, 400.0, 320.0, 200.0, 640, 400)
    edge = LineSegment3D(np.array([-0.5, 1.0, 4.0]), np.array([0.5, 1.0, 4.0]), "convex",
                         frame="world")
    st = Staircase(3, (Step(0.17, 0.3, 1.0, edge),), "down", "fixed", 4.0, 0.0, 0.0, 5, 0.8,
                   riser_m=0.17, tread_m=0.3, width_m=1.0, pitch_deg=29.5)
    res = SimpleNamespace(index=12, timestamp_ns=5, staircases=(st,), announcements=(),
                          timings_ms={"edges": 3}, pose_world_cam=np.eye(4),
                          depth_valid_fraction=0.9, warnings=["low texture"])
    fp = prediction_from_result(res, cam)
    s = fp.staircases[0]
    assert s.label == "down" and s.n_steps == 1 and s.first_step_distance_m == 4.0
    assert s.edge_uv == pytest.approx((270.0, 300.0, 370.0, 300.0))
    assert fp.timings_ms == {"edges": 3.0} and fp.warnings == ("low texture",)
    assert staircase_label("up", "escalator_down") == "escalator_down"


def test_walk_score_round_trips_through_dict() -> None:
    pa, ta = _walk_a()
    sc = score_walk(pa, ta, WalkTruth("a", 1, (UP,)), name="a")
    again = WalkScore.from_dict(sc.to_dict())
    assert summarize([again]) == summarize([sc])


def test_mismatched_lengths_raise() -> None:
    with pytest.raises(ValueError, match="2 predictions but 1 truths"):
        score_walk([FramePrediction(0, 0), FramePrediction(1, 1)], [None])


def _pose_at(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # optical axis along +y
    T[:3, 3] = [x, y, 1.7]
    return T


def test_on_the_flight_matching_uses_the_first_step_geometry() -> None:
    """Walker at y = 7.2 m, on the flight (first nosing at y = 6 m, 1.2 m behind the camera's
    foot point): the frame truth's distance to the next step ahead (0.3 m) is not what the stair
    model reports (the first step, 1.2 m); the match uses the geometry, so the report counts."""
    T = _pose_at(0.0, 7.2)
    ft = FrameTruth(0, 0, pose_world_cam=T, in_view=(1,), in_range=(1,),
                    first_step_distance_m={1: 0.3}, steps_ahead={1: 3}, label="up")
    preds = [FramePrediction(0, 0, (_pred(4, 1.25),))]
    sc = score_walk(preds, [ft], WalkTruth("climb", 0, (UP,)))
    assert sc.tp == 1 and sc.false_ids == []
    assert sc.matches[0]["distance_err_m"] == pytest.approx(0.05)
    assert sc.staircases[0]["first_reported_m"] == pytest.approx(0.3)


def test_passed_and_out_of_view_staircases_are_not_false() -> None:
    # walker past the flight (no steps ahead), it is behind and out of view; the tracker keeps
    # reporting it at its true distance: matched (with the pose), frame ignored, not a false id
    T = _pose_at(0.0, 9.0)
    ft = FrameTruth(0, 0, pose_world_cam=T, steps_ahead={1: 0})
    preds = [FramePrediction(0, 0, (_pred(4, 3.0),))]
    sc = score_walk(preds, [ft], WalkTruth("after", 0, (UP,)))
    assert sc.false_ids == [] and sc.ignored_frames == 1 and sc.fp == 0
    assert sc.staircases == []
    # the same report where no staircase is: false
    far = FramePrediction(0, 0, (_pred(5, 5.0, label="down"),))
    sc2 = score_walk([far], [ft], WalkTruth("after", 0, (UP,)))
    assert sc2.false_ids == [5] and sc2.fp == 1


def test_in_range_without_steps_ahead_is_not_positive() -> None:
    ft = FrameTruth(0, 0, in_view=(1,), in_range=(1,), first_step_distance_m={},
                    steps_ahead={1: 0}, label="none")
    sc = score_walk([FramePrediction(0, 0)], [ft], WalkTruth("top", 0, (UP,)))
    assert sc.fn == 0 and sc.ignored_frames == 1


def test_report_on_a_later_step_is_misplaced_not_false() -> None:
    """Walker 1 m before the first step; the report's first step is the 6th nosing (2.5 m)."""
    T = _pose_at(0.0, 5.0)
    ft = FrameTruth(0, 0, pose_world_cam=T, in_view=(1,), in_range=(1,),
                    first_step_distance_m={1: 1.0}, steps_ahead={1: 8}, label="up")
    preds = [FramePrediction(0, 0, (_pred(6, 2.5),), (Announcement(0, "stairs", 1, "stairs"),))]
    sc = score_walk(preds, [ft], WalkTruth("a", 0, (UP,)))
    assert sc.matches == [] and sc.false_ids == [] and sc.false_frames == 0
    assert sc.misplaced[0]["step"] == 5 and sc.misplaced[0]["true_id"] == 1
    assert sc.staircases[0]["first_reported_m"] == 1.0
    assert sc.staircases[0]["first_matched_m"] is None
    assert sc.staircases[0]["first_announced_m"] == 1.0
    s = summarize([sc])
    assert s["misplaced_first_step"]["frames"] == 1
    assert s["misplaced_first_step"]["staircases"] == 1
    assert s["misplaced_first_step"]["median_distance_err_m"] == pytest.approx(1.5)
    assert s["geometry"]["riser_cm"]["n"] == 0 and s["geometry"]["riser_cm"]["mean"] is None


def test_report_on_a_guarded_ledge_is_counted_apart_not_as_false() -> None:
    """A one-step drop reported where the truth labels a ledge (a gallery's end, a storey above
    the lower level behind a glass rail: escalator-down seed 1) is a ledge report, not a false
    staircase; the old rule's figure is kept beside it. A report elsewhere stays false."""
    ledge = LedgeTruth(0, np.array([[-3.5, 8.0, 0.0], [-0.7, 8.0, 0.0]]), 3.3, 1.0, "glass")
    wt = WalkTruth("escalator-down", 1, (DOWN,), ledges=(ledge,))
    T = _pose_at(0.0, 5.0)
    ft = FrameTruth(0, 0, pose_world_cam=T, in_view=(2,), in_range=(2,),
                    first_step_distance_m={2: 0.5}, steps_ahead={2: 5}, label="down")
    # 3.4 m at 28 deg left: (-1.6, 8.0), on the ledge's edge
    on = PredictedStaircase(id=9, label="down", first_step_distance_m=3.4,
                            bearing_deg=-28.0, n_steps=1, riser_m=0.2)
    off = PredictedStaircase(id=10, label="down", first_step_distance_m=3.4,
                             bearing_deg=28.0, n_steps=1)  # (1.6, 8.0): nothing there
    sc = score_walk([FramePrediction(0, 0, (on,))], [ft], wt)
    assert sc.false_ids == [] and sc.ledge_ids == [9] and sc.false_frames == 0
    assert sc.false_frames_with_ledges == 1
    assert sc.ledges[0]["ledge_id"] == 0 and sc.ledges[0]["riser_m"] == pytest.approx(0.2)
    s = summarize([sc])
    assert s["false_staircases"] == 0 and s["false_staircases_with_ledges"] == 1
    assert s["ledge_reports"] == {"staircases": 1, "frames": 1}
    sc2 = score_walk([FramePrediction(0, 0, (off,))], [ft], wt)
    assert sc2.false_ids == [10] and sc2.ledge_ids == [] and sc2.false_frames == 1
    # without the ledge in the truth the same report is false (the rule before ledges)
    sc3 = score_walk([FramePrediction(0, 0, (on,))], [ft], WalkTruth("escalator-down", 1,
                                                                     (DOWN,)))
    assert sc3.false_ids == [9]
    # a ledge report never stands for a staircase: it is no announced or reported staircase
    assert [r["id"] for r in sc.staircases] == [2] and sc.staircases[0]["pred_ids"] == []
