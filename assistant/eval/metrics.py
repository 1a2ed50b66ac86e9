"""Scoring a walk: pure functions on per-frame predictions and ground truth.

Nothing here runs the pipeline or reads files. :func:`score_walk` turns one walk's sequence of
:class:`FramePrediction` (built from the pipeline's ``FrameResult`` by
:func:`prediction_from_result`, or by hand in tests) plus its :class:`~assistant.types.FrameTruth`
and :class:`~assistant.types.WalkTruth` into a :class:`WalkScore`: the raw, JSON-able material
(counts, matched pairs, per-frame errors, timings). :func:`summarize` pools any number of walk
scores into the numbers of the evaluation document (``docs/eval-schema.md``).

What is measured, and after whom
--------------------------------
- Detection per frame (Munoz, Rong, Tian 2016, Sec. 4 and Table 1: per-class recognition rates
  and the confusion matrix of up / down / not stairs; here extended by the two escalator
  classes). The predicted class of a frame is the class of the nearest reported staircase, or
  ``none``. Precision = TP / (TP + FP), recall = TP / (TP + FN), F1 = 2PR / (P + R).
- Geometry per staircase (Harms, Rehder, Schwarze, Lauer 2015, Sec. IV and Table I: riser height,
  tread depth, width and pitch as signed error mean +- std and in percent of the truth), here over
  every frame in which a reported staircase is matched to a true one, plus the step count and the
  distance to the first step (error against distance, as the paper's Fig. 9 discusses).
- Timeliness: the true distance to a staircase's first step at the frame it was first reported and
  first announced; staircases never announced are *missed*.
- Speed (Harms et al. 2015, Table II: per-stage processing time), median and 95th percentile.

The matching rule (documented in ``docs/eval-schema.md``)
--------------------------------------------------------
At each frame, every reported staircase may be matched to at most one *candidate* true staircase
and vice versa. With the camera pose in the frame truth, every staircase of the walk is a
candidate, at the horizontal distance and bearing of its first step in walking order
(``steps[0]``, the stair model's definition of "first step"); without a pose, the staircases the
frame truth names (``first_step_distance_m``, ``in_view``, ``in_range``) at the frame truth's
distance. A pair is *admissible* when

    |d_pred - d_true| <= max(rule.distance_abs_m, rule.distance_rel * d_true)

and, when both bearings are known, |bearing_pred - bearing_true| <= rule.bearing_deg. Admissible
pairs are assigned greedily in order of (class differs, |d_pred - d_true|, true id, predicted id):
a pair of the same class (direction and kind) always wins over a pair of another class, then the
closer distance wins. Geometry errors are taken over all matched pairs (the class error is counted
by the confusion matrix, not by dropping the geometry). A report that matches no first step but
fits another step of a true staircase is *on* it (a misplaced first step). A report that fits
neither but lies on a labelled *ledge* (``WalkTruth.ledges``: a drop edge that is no staircase,
such as a gallery's end beside a down escalator, a storey above the lower level behind a glass
rail) is a *ledge report* (:func:`on_ledge`): a real drop, not a phantom, but no staircase
either. A reported id never matched, never on a true staircase and never on a ledge in any frame
of a walk whose truth can judge it is a *false staircase*; ids only ever on a ledge are counted
apart (``ledge_reports``), and ``false_staircases_with_ledges`` is the count under the rule
without ledges (both figures are reported).

Frame-level detection truth: a frame is *positive* when a true staircase with steps still ahead
is in range (``FrameTruth.in_range`` and ``steps_ahead``), or, for walks whose truth has no
staircase geometry (box-labelled real sets), when its label is not ``none`` or it has a stair
box. A frame that is not positive but has a staircase in view or in range, or a report matched
to a real staircase, is *ignored* by the detection counts (reporting a far or a passed staircase
is neither right nor wrong). Frames without any truth are ignored by every truth-based number.
Timeliness distances are the frame truth's distance to the first step still ahead.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from assistant.types import (
    SCENE_LABELS,
    Announcement,
    CameraModel,
    FrameTruth,
    LedgeTruth,
    StaircaseTruth,
    WalkTruth,
)

STAIR_CLASSES: tuple[str, ...] = ("up", "down", "escalator_up", "escalator_down")
LABELS: tuple[str, ...] = tuple(SCENE_LABELS)
#: announcement topics that tell the walker a staircase is there (its *first* announcement)
ANNOUNCE_TOPICS: frozenset[str] = frozenset({"stairs", "escalator", "kerb", "drop"})
NAN = float("nan")


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PredictedStaircase:
    """One staircase as the pipeline reports it at one frame.

    Attributes
    ----------
    id : int
        The tracker's id (stable over frames).
    label : {"up", "down", "escalator_up", "escalator_down"}
        Class, from direction and kind (:func:`staircase_label`).
    first_step_distance_m : float
        Horizontal distance from the camera to the first step edge, metres.
    bearing_deg : float
        Horizontal angle to the first step's centre, degrees, positive = right (NaN unknown).
    riser_m, tread_m, width_m : float
        Estimated step dimensions, metres (NaN unknown).
    pitch_deg : float
        Estimated pitch of the flight, degrees (NaN unknown).
    n_steps : int
        Number of steps the model holds.
    steps_ahead : int
        Steps still ahead of the walker (-1 unknown).
    confidence : float
        In [0, 1].
    edge_uv : tuple of 4 floats or None
        The first step edge in the image (u0, v0, u1, v1), pixels, for box-labelled sets.
    """

    id: int
    label: str
    first_step_distance_m: float
    bearing_deg: float = NAN
    riser_m: float = NAN
    tread_m: float = NAN
    width_m: float = NAN
    pitch_deg: float = NAN
    n_steps: int = 0
    steps_ahead: int = -1
    confidence: float = 1.0
    edge_uv: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class FramePrediction:
    """What the pipeline reported at one frame: staircases, announcements, stage timings (ms)."""

    index: int
    timestamp_ns: int
    staircases: tuple[PredictedStaircase, ...] = ()
    announcements: tuple[Announcement, ...] = ()
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    depth_valid_fraction: float = NAN
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class MatchRule:
    """Gates of the predicted-to-true staircase matching (see the module docstring)."""

    distance_abs_m: float = 0.5
    distance_rel: float = 0.25
    bearing_deg: float = 30.0


@dataclass(frozen=True)
class ScoreOptions:
    """Knobs of :func:`score_walk`.

    ``step_count_range_m``: the step count is judged on frames with the walker within this
    distance of the first step (issue 6: "once the walker is within 3 m"). ``announce_ahead_m``:
    the timeliness rate counts staircases first announced at least this far from the first step.
    ``reference``: plane-fit reference dimensions for sets without truth (CityU), e.g.
    ``{"riser_m": 0.170, "tread_m": 0.297}``.
    """

    rule: MatchRule = field(default_factory=MatchRule)
    step_count_range_m: float = 3.0
    announce_ahead_m: float = 2.5
    distance_bins_m: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0)
    reference: Mapping[str, float] | None = None


DEFAULT_OPTIONS = ScoreOptions()


def staircase_label(direction: str, kind: str) -> str:
    """The scene class of a staircase: its kind for escalators, else its direction."""
    if kind in ("escalator_up", "escalator_down"):
        return kind
    if direction not in ("up", "down"):
        raise ValueError(f"staircase direction must be 'up' or 'down', got {direction!r}")
    return direction


def _finite(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return NAN
    return v if math.isfinite(v) else NAN


def project_world_segment(
    p0_world: np.ndarray, p1_world: np.ndarray, pose_world_cam: np.ndarray, camera: CameraModel
) -> tuple[float, float, float, float] | None:
    """Project a world segment into the image with pose ``T_world_cam``; None if behind camera.

    Returns (u0, v0, u1, v1) in pixels of the pinhole ``camera``.
    """
    T = np.asarray(pose_world_cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    out: list[float] = []
    for p in (p0_world, p1_world):
        pc = R.T @ (np.asarray(p, dtype=np.float64) - t)
        if pc[2] <= 1e-6:
            return None
        out += [camera.fx * pc[0] / pc[2] + camera.cx, camera.fy * pc[1] / pc[2] + camera.cy]
    return (out[0], out[1], out[2], out[3])


def prediction_from_result(result: Any, camera: CameraModel | None = None) -> FramePrediction:
    """Build a :class:`FramePrediction` from the pipeline's ``FrameResult``.

    The first step edge of each staircase is taken from ``steps[0].edge_world`` (its ``uv0`` /
    ``uv1`` if set, else projected with ``result.pose_world_cam`` and ``camera``).
    """
    pose = getattr(result, "pose_world_cam", None)
    stairs: list[PredictedStaircase] = []
    for s in getattr(result, "staircases", ()) or ():
        edge_uv = None
        steps = tuple(getattr(s, "steps", ()) or ())
        if steps:
            e = steps[0].edge_world
            if e.uv0 is not None and e.uv1 is not None:
                edge_uv = (float(e.uv0[0]), float(e.uv0[1]), float(e.uv1[0]), float(e.uv1[1]))
            elif camera is not None and pose is not None and e.frame == "world":
                edge_uv = project_world_segment(e.p0, e.p1, pose, camera)
            elif camera is not None and e.frame == "camera":
                edge_uv = project_world_segment(e.p0, e.p1, np.eye(4), camera)
        stairs.append(PredictedStaircase(
            id=int(s.id),
            label=staircase_label(s.direction, s.kind),
            first_step_distance_m=_finite(s.first_step_distance_m),
            bearing_deg=_finite(s.bearing_deg),
            riser_m=_finite(s.riser_m),
            tread_m=_finite(s.tread_m),
            width_m=_finite(s.width_m),
            pitch_deg=_finite(s.pitch_deg),
            n_steps=len(steps),
            steps_ahead=int(s.steps_ahead),
            confidence=float(s.confidence),
            edge_uv=edge_uv,
        ))
    return FramePrediction(
        index=int(result.index),
        timestamp_ns=int(result.timestamp_ns),
        staircases=tuple(stairs),
        announcements=tuple(getattr(result, "announcements", ()) or ()),
        timings_ms={str(k): float(v) for k, v in (getattr(result, "timings_ms", {}) or {}).items()},
        depth_valid_fraction=_finite(getattr(result, "depth_valid_fraction", NAN)),
        warnings=tuple(str(w) for w in (getattr(result, "warnings", ()) or ())),
    )


# --------------------------------------------------------------------------------------------
# Truth geometry helpers
# --------------------------------------------------------------------------------------------


def _horizontal_point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    p, a, b = p[:2], a[:2], b[:2]
    ab = b - a
    L2 = float(ab @ ab)
    s = 0.0 if L2 == 0 else float(np.clip((p - a) @ ab / L2, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def _heading_axes(T: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The camera's horizontal heading ``f`` and the direction to its right ``r`` (unit (2,)
    vectors in the gravity-aligned world; bearings are positive to the right) from a 4x4
    ``T_world_cam``; None when it looks straight down or up (heading undefined)."""
    fwd = T[:3, 2][:2]
    n = float(np.linalg.norm(fwd))
    if n < 1e-6:
        return None
    f = fwd / n
    return f, np.array([f[1], -f[0]])


def true_bearing_deg(stair: StaircaseTruth, pose_world_cam: np.ndarray | None) -> float:
    """Horizontal angle (degrees, positive = right) from the camera's heading to the centre of
    the first step's nosing (``steps[0]``), in the gravity-aligned world; NaN if unknown."""
    if pose_world_cam is None or not stair.steps:
        return NAN
    T = np.asarray(pose_world_cam, dtype=np.float64)
    axes = _heading_axes(T)
    if axes is None:
        return NAN
    f, r = axes
    v = np.asarray(stair.steps[0].nosing_world, dtype=np.float64).mean(axis=0)[:2] - T[:2, 3]
    return float(np.degrees(np.arctan2(v @ r, v @ f)))


def true_distance_m(stair: StaircaseTruth, pose_world_cam: np.ndarray | None) -> float:
    """Horizontal distance from the camera to the first step's nosing segment; NaN if unknown."""
    if pose_world_cam is None or not stair.steps:
        return NAN
    T = np.asarray(pose_world_cam, dtype=np.float64)
    nos = np.asarray(stair.steps[0].nosing_world, dtype=np.float64)
    return _horizontal_point_segment_distance(T[:3, 3], nos[0], nos[1])


@dataclass(frozen=True)
class TrueView:
    """A true staircase as a matching candidate at one frame.

    ``distance_m`` / ``bearing_deg`` refer to its first step in walking order (``steps[0]``),
    the definition the stair model reports; ``ahead_distance_m`` is the frame truth's distance
    to the first step still ahead (equal to ``distance_m`` until the walker is on the flight).
    """

    id: int
    label: str
    distance_m: float
    bearing_deg: float = NAN
    ahead_distance_m: float = NAN


def frame_candidates(truth: FrameTruth, walk: WalkTruth | None) -> list[TrueView]:
    """The true staircases a report at this frame may be matched to (see the module docstring).

    With the camera pose and the walk's geometry every staircase of the walk is a candidate (a
    staircase the tracker keeps after it left the view is real, not false), its distance and
    bearing computed from ``steps[0]``; otherwise the ones the frame truth names, at the frame
    truth's distance.
    """
    stairs = {s.id: s for s in (walk.staircases if walk is not None else ())}
    named = [*truth.first_step_distance_m, *truth.in_view, *truth.in_range]
    if truth.pose_world_cam is not None:
        named += [i for i, s in stairs.items() if s.steps]
    out: list[TrueView] = []
    for i in dict.fromkeys(named):
        s = stairs.get(i)
        fr = truth.first_step_distance_m.get(i)
        ahead = _finite(fr) if fr is not None else NAN
        geo = true_distance_m(s, truth.pose_world_cam) if s is not None else NAN
        d = geo if math.isfinite(geo) else ahead
        if not math.isfinite(d):
            continue
        label = staircase_label(s.direction, s.kind) if s is not None else "none"
        b = true_bearing_deg(s, truth.pose_world_cam) if s is not None else NAN
        out.append(TrueView(int(i), label, float(d), b,
                            ahead if math.isfinite(ahead) else float(d)))
    return out


def match_frame(
    preds: Sequence[PredictedStaircase], cands: Sequence[TrueView], rule: MatchRule = MatchRule()
) -> list[tuple[int, int]]:
    """Match reported to true staircases at one frame; returns (pred index, cand index) pairs.

    The greedy rule of the module docstring: admissible pairs ordered by (class differs,
    |distance error|, true id, predicted id).
    """
    pairs: list[tuple[bool, float, int, int, int, int]] = []
    for pi, p in enumerate(preds):
        if not math.isfinite(p.first_step_distance_m):
            continue
        for ci, c in enumerate(cands):
            dd = abs(p.first_step_distance_m - c.distance_m)
            if dd > max(rule.distance_abs_m, rule.distance_rel * c.distance_m):
                continue
            if math.isfinite(p.bearing_deg) and math.isfinite(c.bearing_deg):
                db = abs((p.bearing_deg - c.bearing_deg + 180.0) % 360.0 - 180.0)
                if db > rule.bearing_deg:
                    continue
            pairs.append((p.label != c.label, dd, c.id, p.id, pi, ci))
    pairs.sort()
    used_p: set[int] = set()
    used_c: set[int] = set()
    out: list[tuple[int, int]] = []
    for *_k, pi, ci in pairs:
        if pi in used_p or ci in used_c:
            continue
        used_p.add(pi)
        used_c.add(ci)
        out.append((pi, ci))
    return sorted(out)


def on_staircase(
    pred: PredictedStaircase, truth: FrameTruth, walk: WalkTruth | None,
    rule: MatchRule = MatchRule(),
) -> tuple[int, int] | None:
    """Whether a report that matched no first step lies on a true staircase: its first-step
    distance (and bearing) fit some *other* step k of a true staircase under the same gates.

    Returns (true id, k) for the best-fitting step, or None (also without a pose / geometry).
    Such a report is a *misplaced first step*, not a false staircase.
    """
    if walk is None or truth.pose_world_cam is None or not math.isfinite(
            pred.first_step_distance_m):
        return None
    T = np.asarray(truth.pose_world_cam, dtype=np.float64)
    best: tuple[float, int, int] | None = None
    for st in walk.staircases:
        for k, step in enumerate(st.steps):
            nos = np.asarray(step.nosing_world, dtype=np.float64)
            d = _horizontal_point_segment_distance(T[:3, 3], nos[0], nos[1])
            dd = abs(pred.first_step_distance_m - d)
            if dd > max(rule.distance_abs_m, rule.distance_rel * d):
                continue
            if math.isfinite(pred.bearing_deg):
                one = dataclasses.replace(st, steps=(step,))
                b = true_bearing_deg(one, T)
                if math.isfinite(b) and abs((pred.bearing_deg - b + 180.0) % 360.0
                                            - 180.0) > rule.bearing_deg:
                    continue
            if best is None or dd < best[0]:
                best = (dd, st.id, k)
    return (best[1], best[2]) if best is not None else None


def on_ledge(
    pred: PredictedStaircase, truth: FrameTruth, ledges: Sequence[LedgeTruth],
    rule: MatchRule = MatchRule(),
) -> int | None:
    """Whether a report that matched no staircase lies on a labelled ledge (a drop edge that is
    no staircase, :class:`~assistant.types.LedgeTruth`).

    The reported first step is placed where the report says it is: at its first-step distance
    from the camera along its bearing, horizontally in the gravity-aligned world. The report is
    on a ledge when that point lies within ``max(rule.distance_abs_m, rule.distance_rel * d)``
    of the ledge's edge segment (horizontal distance; the same gates as the matching). Returns
    the nearest such ledge's id, or None (also without a pose, a finite distance and bearing, or
    ledges).
    """
    if (not ledges or truth.pose_world_cam is None
            or not math.isfinite(pred.first_step_distance_m)
            or not math.isfinite(pred.bearing_deg)):
        return None
    T = np.asarray(truth.pose_world_cam, dtype=np.float64)
    axes = _heading_axes(T)
    if axes is None:
        return None
    f, r = axes
    b = math.radians(pred.bearing_deg)
    d = float(pred.first_step_distance_m)
    p = T[:2, 3] + d * (math.cos(b) * f + math.sin(b) * r)
    gate = max(rule.distance_abs_m, rule.distance_rel * d)
    best: tuple[float, int] | None = None
    for lg in ledges:
        e = np.asarray(lg.edge_world, dtype=np.float64)
        dd = _horizontal_point_segment_distance(p, e[0], e[1])
        if dd <= gate and (best is None or dd < best[0]):
            best = (dd, lg.id)
    return best[1] if best is not None else None


# --------------------------------------------------------------------------------------------
# Per-walk score
# --------------------------------------------------------------------------------------------


@dataclass
class WalkScore:
    """Raw, JSON-able evaluation material of one walk (pooled by :func:`summarize`).

    ``confusion[i][j]`` counts frames of true class ``LABELS[i]`` predicted as ``LABELS[j]``.
    ``matches`` holds one row per matched (frame, reported, true) triple with signed errors;
    ``staircases`` one row per relevant true staircase (timeliness); ``false_ids`` the reported
    ids never matched, never on a true staircase and never on a ledge; ``ledge_ids`` those never
    matched nor on a staircase but on a labelled ledge (:func:`on_ledge`) on some frame;
    ``ledges`` one row per frame and report on a ledge; ``false_frames`` frames with a report
    associated with nothing, ``false_frames_with_ledges`` the same without the ledges (a ledge
    report counts as false); ``timings_ms`` per stage the list over frames.
    """

    name: str
    frames: int = 0
    frames_with_truth: int = 0
    has_truth: bool = False
    has_geometry: bool = False
    negative: bool = False
    judge_false: bool = False
    scenario: str | None = None
    seed: int | None = None
    duration_s: float | None = None
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    ignored_frames: int = 0
    confusion: list[list[int]] = field(
        default_factory=lambda: [[0] * len(LABELS) for _ in LABELS])
    matches: list[dict] = field(default_factory=list)
    misplaced: list[dict] = field(default_factory=list)
    staircases: list[dict] = field(default_factory=list)
    false_ids: list[int] = field(default_factory=list)
    false_frames: int = 0
    ledge_ids: list[int] = field(default_factory=list)
    ledges: list[dict] = field(default_factory=list)
    false_frames_with_ledges: int = 0
    reported_ids: list[int] = field(default_factory=list)
    announcements: list[dict] = field(default_factory=list)
    timings_ms: dict[str, list[float]] = field(default_factory=dict)
    total_ms: list[float] = field(default_factory=list)
    frame_rows: list[dict] = field(default_factory=list)
    box_frames: int = 0
    box_hits: int = 0
    box_reported: int = 0
    box_per_class: dict[str, list[int]] = field(default_factory=dict)
    reference: dict[str, list[float]] = field(default_factory=dict)
    reference_frames: int = 0
    reference_reported: int = 0
    warnings: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> WalkScore:
        return cls(**dict(d))


def _none_if_nan(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _box_class(label: str) -> str | None:
    """Map a box label of a real set (``down_steps``, ``up_stairs``, ...) to a scene class."""
    lab = label.lower()
    if "escalator" in lab:
        return "escalator_down" if "down" in lab else "escalator_up"
    if "down" in lab:
        return "down"
    if "up" in lab:
        return "up"
    if lab in ("stairs", "stair", "steps", "step", "kerb", "curb"):
        return "stairs"
    return None


def _edge_in_box(edge_uv: tuple[float, float, float, float] | None, box: Any) -> bool:
    if edge_uv is None:
        return False
    u = (edge_uv[0] + edge_uv[2]) / 2.0
    v = (edge_uv[1] + edge_uv[3]) / 2.0
    return bool(box.u_min <= u <= box.u_max and box.v_min <= v <= box.v_max)


def _frame_pred_label(p: FramePrediction) -> str:
    fin = [s for s in p.staircases if math.isfinite(s.first_step_distance_m)]
    pool = fin or list(p.staircases)
    if not pool:
        return "none"
    key = (lambda s: s.first_step_distance_m) if fin else (lambda s: -s.confidence)
    return min(pool, key=key).label


def score_walk(
    predictions: Sequence[FramePrediction],
    truths: Sequence[FrameTruth | None] | None = None,
    walk_truth: WalkTruth | None = None,
    *,
    name: str = "walk",
    options: ScoreOptions = DEFAULT_OPTIONS,
) -> WalkScore:
    """Score one walk.

    Parameters
    ----------
    predictions : sequence of FramePrediction
        One per processed frame, in order.
    truths : sequence of FrameTruth or None, optional
        The frame truth aligned with ``predictions`` (None where a frame has none). Omit for a
        walk without truth: only announcements and speed are then scored.
    walk_truth : WalkTruth or None
        The walk's staircases (geometry), or None.
    name : str
        Walk name used in rows of the result.
    options : ScoreOptions

    Returns
    -------
    WalkScore
    """
    if truths is None:
        truths = [None] * len(predictions)
    if len(truths) != len(predictions):
        raise ValueError(f"{name}: {len(predictions)} predictions but {len(truths)} truths")
    stairs = {s.id: s for s in (walk_truth.staircases if walk_truth is not None else ())}
    sc = WalkScore(name=name, frames=len(predictions))
    if walk_truth is not None:
        sc.scenario, sc.seed = walk_truth.scenario, walk_truth.seed
        sc.negative = walk_truth.negative
    sc.has_geometry = bool(stairs)
    sc.judge_false = sc.has_geometry or sc.negative
    lab_idx = {lab: i for i, lab in enumerate(LABELS)}
    t0 = predictions[0].timestamp_ns if predictions else 0
    if len(predictions) >= 2:
        dt = (predictions[-1].timestamp_ns - t0) / 1e9
        sc.duration_s = dt * len(predictions) / (len(predictions) - 1)

    # per true id: first frame reported / announced (truth distance there); ever in range
    relevant: dict[int, bool] = {}
    first_rep: dict[int, tuple[int, float]] = {}
    first_ann: dict[int, tuple[int, float]] = {}
    pred_matched: dict[int, Counter] = defaultdict(Counter)
    pred_on: dict[int, Counter] = defaultdict(Counter)
    pred_ledge: dict[int, Counter] = defaultdict(Counter)
    ledges = tuple(walk_truth.ledges) if walk_truth is not None else ()
    first_assoc: dict[int, tuple[int, float]] = {}
    pred_seen_with_truth: set[int] = set()
    reported: set[int] = set()
    ref_keys = dict(options.reference or {})

    for p, t in zip(predictions, truths, strict=True):
        ts = (p.timestamp_ns - t0) / 1e9
        # speed
        tot = p.timings_ms.get("total")
        for k, v in p.timings_ms.items():
            if k != "total":
                sc.timings_ms.setdefault(k, []).append(float(v))
        if tot is None and p.timings_ms:
            tot = sum(float(v) for v in p.timings_ms.values())
        if tot is not None:
            sc.total_ms.append(float(tot))
        for w in p.warnings:  # counted by code, the text before the first colon
            code = w.split(":", 1)[0].strip()
            sc.warnings[code] = sc.warnings.get(code, 0) + 1
        for s in p.staircases:
            reported.add(s.id)
        pred_label = _frame_pred_label(p)
        row: dict[str, Any] = {
            "index": p.index, "t_s": ts, "pred": pred_label, "truth": None,
            "n_reported": len(p.staircases),
            "stairs": [[s.id, s.label, _none_if_nan(s.first_step_distance_m),
                        list(s.edge_uv) if s.edge_uv is not None else None]
                       for s in p.staircases],
        }
        # reference geometry (real sets without truth: CityU)
        if ref_keys:
            sc.reference_frames += 1
            fin = [s for s in p.staircases if math.isfinite(s.first_step_distance_m)]
            if p.staircases:
                sc.reference_reported += 1
                best = min(fin, key=lambda s: s.first_step_distance_m) if fin else max(
                    p.staircases, key=lambda s: s.confidence)
                for key, ref in ref_keys.items():
                    est = _finite(getattr(best, key, NAN))
                    if math.isfinite(est):
                        sc.reference.setdefault(key, []).append(est - float(ref))
        matched_here: dict[int, int] = {}
        if t is not None:
            sc.has_truth = True
            sc.frames_with_truth += 1
            cands = frame_candidates(t, walk_truth)
            pairs = match_frame(p.staircases, cands, options.rule)
            in_range = set(t.in_range)
            for i in in_range:
                if t.steps_ahead.get(i, 1) > 0:
                    relevant[i] = True
            for pi, ci in pairs:
                ps, cv = p.staircases[pi], cands[ci]
                matched_here[ps.id] = cv.id
                pred_matched[ps.id][cv.id] += 1
                if cv.id not in first_rep:
                    first_rep[cv.id] = (p.index, cv.ahead_distance_m)
                st = stairs.get(cv.id)
                m: dict[str, Any] = {
                    "walk": name, "index": p.index, "t_s": ts, "pred_id": ps.id, "true_id": cv.id,
                    "pred_label": ps.label, "true_label": cv.label,
                    "true_distance_m": cv.distance_m,
                    "distance_err_m": ps.first_step_distance_m - cv.distance_m,
                }
                if st is not None:
                    m.update({
                        "riser_err_m": ps.riser_m - st.riser_m if math.isfinite(ps.riser_m)
                        else None,
                        "tread_err_m": ps.tread_m - st.tread_m if math.isfinite(ps.tread_m)
                        else None,
                        "width_err_m": ps.width_m - st.width_m if math.isfinite(ps.width_m)
                        else None,
                        "pitch_err_deg": ps.pitch_deg - st.pitch_deg
                        if math.isfinite(ps.pitch_deg) else None,
                        "true_riser_m": st.riser_m, "true_tread_m": st.tread_m,
                        "true_width_m": st.width_m, "true_pitch_deg": st.pitch_deg,
                        "n_steps": ps.n_steps, "true_n_steps": st.n_steps,
                    })
                sc.matches.append(m)
            on_here: dict[int, int] = {}
            for s in p.staircases:
                pred_seen_with_truth.add(s.id)
                if s.id in matched_here:
                    continue
                hit = on_staircase(s, t, walk_truth, options.rule)
                if hit is not None:
                    on_here[s.id] = hit[0]
                    pred_on[s.id][hit[0]] += 1
                    sc.misplaced.append({
                        "walk": name, "index": p.index, "pred_id": s.id, "true_id": hit[0],
                        "step": hit[1], "pred_distance_m": s.first_step_distance_m,
                        "first_step_distance_m": next(
                            (c.distance_m for c in cands if c.id == hit[0]), None)})
            assoc_here = {**on_here, **matched_here}
            ledge_here: dict[int, int] = {}
            for s in p.staircases:
                if s.id in assoc_here:
                    continue
                lid = on_ledge(s, t, ledges, options.rule)
                if lid is not None:
                    ledge_here[s.id] = lid
                    pred_ledge[s.id][lid] += 1
                    sc.ledges.append({"walk": name, "index": p.index, "pred_id": s.id,
                                      "ledge_id": lid, "pred_label": s.label,
                                      "n_steps": s.n_steps,
                                      "riser_m": _none_if_nan(s.riser_m),
                                      "pred_distance_m": s.first_step_distance_m})
            for tid in set(assoc_here.values()):
                if tid not in first_assoc:
                    first_assoc[tid] = (p.index, next(
                        (c.ahead_distance_m for c in cands if c.id == tid), NAN))
            row["matched"] = sorted([pid, tid] for pid, tid in matched_here.items())
            row["on"] = sorted([pid, tid] for pid, tid in on_here.items())
            if sc.judge_false and any(s.id not in assoc_here for s in p.staircases):
                sc.false_frames_with_ledges += 1
                if any(s.id not in assoc_here and s.id not in ledge_here for s in p.staircases):
                    sc.false_frames += 1
            # announcements -> first announced
            ann_topics = [a for a in p.announcements if a.topic in ANNOUNCE_TOPICS]
            if ann_topics:
                explicit = [getattr(a, "staircase_id", None) for a in ann_topics]
                ids_pred = [i for i in explicit if i is not None]
                if ids_pred:
                    true_ids = {assoc_here[i] for i in ids_pred if i in assoc_here}
                else:
                    true_ids = set(assoc_here.values())
                cand_d = {c.id: c.ahead_distance_m for c in cands}
                for tid in true_ids:
                    if tid not in first_ann:
                        first_ann[tid] = (p.index, cand_d.get(tid, NAN))
            # frame-level detection
            box_cls = [c for c in (_box_class(b.label) for b in t.boxes) if c in LABELS]
            ahead_in_range = [i for i in in_range if t.steps_ahead.get(i, 1) > 0]
            truth_pos = bool(ahead_in_range) or (not stairs and (t.label != "none"
                                                                 or bool(box_cls)))
            ignore = not truth_pos and (bool(t.in_view) or bool(in_range) or bool(assoc_here))
            tl = t.label if truth_pos else "none"
            if truth_pos and tl == "none" and box_cls:
                tl = box_cls[0]
            if truth_pos and tl == "none":
                near = [c for c in cands if c.id in ahead_in_range]
                tl = min(near, key=lambda c: c.distance_m).label if near else "none"
            row["truth"] = tl
            row["ignored"] = ignore
            row["true_distance_m"] = min((c.ahead_distance_m for c in cands
                                          if c.id in ahead_in_range), default=None)
            if ignore:
                sc.ignored_frames += 1
            else:
                pred_pos = bool(p.staircases)
                if truth_pos and pred_pos:
                    sc.tp += 1
                elif truth_pos:
                    sc.fn += 1
                elif pred_pos:
                    sc.fp += 1
                else:
                    sc.tn += 1
                if tl in lab_idx and pred_label in lab_idx:
                    sc.confusion[lab_idx[tl]][lab_idx[pred_label]] += 1
            # box labels (SurDis): a reported staircase of the box's class with its edge inside
            # (only walks without staircase geometry: simulated walks carry boxes too, but are
            # scored on the geometry)
            boxes = [(b, _box_class(b.label)) for b in t.boxes] if not stairs else []
            boxes = [(b, c) for b, c in boxes if c is not None]
            if boxes:
                sc.box_frames += 1
                if p.staircases:
                    sc.box_reported += 1
                hit = any(
                    _edge_in_box(s.edge_uv, b) and (c == "stairs" or s.label == c)
                    for b, c in boxes for s in p.staircases)
                sc.box_hits += int(hit)
                for c in {c for _b, c in boxes}:
                    e = sc.box_per_class.setdefault(c, [0, 0])
                    e[0] += 1
                    e[1] += int(any(_edge_in_box(s.edge_uv, b) and (c == "stairs"
                                                                    or s.label == c)
                                    for b, cc in boxes if cc == c for s in p.staircases))
        sc.frame_rows.append(row)
        for a in p.announcements:
            sc.announcements.append({
                "walk": name, "index": p.index, "t_s": ts, "topic": a.topic,
                "priority": int(a.priority), "text": a.text, "truth": row["truth"],
            })
    sc.reported_ids = sorted(reported)
    unmatched = (sorted(i for i in pred_seen_with_truth
                        if not pred_matched.get(i) and not pred_on.get(i))
                 if sc.judge_false else [])
    sc.false_ids = [i for i in unmatched if not pred_ledge.get(i)]
    sc.ledge_ids = [i for i in unmatched if pred_ledge.get(i)]
    for tid in sorted(relevant):
        st = stairs.get(tid)
        rep = first_assoc.get(tid)
        mat = first_rep.get(tid)
        ann = first_ann.get(tid)
        assoc = sorted(pid for pid, cnt in pred_matched.items()
                       if cnt and cnt.most_common(1)[0][0] == tid)
        sc.staircases.append({
            "walk": name, "id": tid,
            "label": staircase_label(st.direction, st.kind) if st is not None else None,
            "n_steps": st.n_steps if st is not None else None,
            "first_reported_m": _none_if_nan(rep[1]) if rep else None,
            "first_reported_index": rep[0] if rep else None,
            "first_matched_m": _none_if_nan(mat[1]) if mat else None,
            "first_matched_index": mat[0] if mat else None,
            "first_announced_m": _none_if_nan(ann[1]) if ann else None,
            "first_announced_index": ann[0] if ann else None,
            "pred_ids": assoc,
        })
    return sc


# --------------------------------------------------------------------------------------------
# Pooling
# --------------------------------------------------------------------------------------------


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b else None


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 0.0 if p + r == 0 else 2.0 * p * r / (p + r)


def error_stats(values: Sequence[float], truth: Sequence[float] | None = None,
                scale: float = 1.0) -> dict[str, Any]:
    """Signed error statistics: n, mean, std (population, ddof = 0), mean_abs, median_abs,
    p95_abs (linear interpolation), and with ``truth`` the percent error mean and std
    (100 * error / truth). Values are multiplied by ``scale`` (e.g. 100 for m -> cm); every
    number is None when there are no values."""
    v = np.asarray([x for x in values], dtype=np.float64) * scale
    out: dict[str, Any] = {"n": int(v.size)}
    if v.size == 0:
        out.update({"mean": None, "std": None, "mean_abs": None, "median_abs": None,
                    "p95_abs": None})
        if truth is not None:
            out.update({"percent_mean": None, "percent_std": None})
        return out
    a = np.abs(v)
    out.update({"mean": float(v.mean()), "std": float(v.std()), "mean_abs": float(a.mean()),
                "median_abs": float(np.median(a)), "p95_abs": float(np.percentile(a, 95))})
    if truth is not None:
        tr = np.asarray(truth, dtype=np.float64) * scale
        pc = 100.0 * v / tr
        out.update({"percent_mean": float(pc.mean()), "percent_std": float(pc.std())})
    return out


def _time_stats(values: Sequence[float]) -> dict[str, Any]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0, "median": None, "p95": None, "p99": None, "mean": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "mean": float(v.mean())}


def summarize(scores: Sequence[WalkScore], options: ScoreOptions = DEFAULT_OPTIONS) -> dict:
    """Pool walk scores into the numbers of the evaluation document (``docs/eval-schema.md``).

    Counts are summed and error lists concatenated over walks, so a summary of many walks weighs
    frames, not walks. Keys whose truth no walk has are None (null in JSON), never 0.
    """
    frames = sum(s.frames for s in scores)
    truth_walks = [s for s in scores if s.has_truth]
    det: dict[str, Any]
    if truth_walks:
        tp = sum(s.tp for s in truth_walks)
        fp = sum(s.fp for s in truth_walks)
        fn = sum(s.fn for s in truth_walks)
        tn = sum(s.tn for s in truth_walks)
        C = np.sum([np.asarray(s.confusion, dtype=np.int64) for s in truth_walks], axis=0)
        prec, rec = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
        per_class = {}
        for i, lab in enumerate(LABELS):
            pc, rc = _ratio(C[i, i], C[:, i].sum()), _ratio(C[i, i], C[i, :].sum())
            per_class[lab] = {"precision": pc, "recall": rc, "f1": _f1(pc, rc),
                              "support": int(C[i, :].sum()), "predicted": int(C[:, i].sum())}
        det = {
            "frames": tp + fp + fn + tn,
            "ignored_frames": sum(s.ignored_frames for s in truth_walks),
            "tp": tp, "fp": fp, "fn": fn, "tn": tn,
            "precision": prec, "recall": rec, "f1": _f1(prec, rec),
            "accuracy": _ratio(int(np.trace(C)), int(C.sum())),
            "per_class": per_class,
            "confusion": {"labels": list(LABELS), "matrix": C.tolist(),
                          "rows": "truth", "columns": "prediction"},
        }
    else:
        det = {"frames": None, "ignored_frames": None, "tp": None, "fp": None, "fn": None,
               "tn": None, "precision": None, "recall": None, "f1": None, "accuracy": None,
               "per_class": {lab: {"precision": None, "recall": None, "f1": None,
                                   "support": None, "predicted": None} for lab in LABELS},
               "confusion": None}

    # geometry over matched frames
    geo_walks = [s for s in scores if s.has_geometry]
    matches = [m for s in scores for m in s.matches]
    geo: dict[str, Any] = {}
    if geo_walks:
        for key, ekey, tkey, scale in (("riser_cm", "riser_err_m", "true_riser_m", 100.0),
                                       ("tread_cm", "tread_err_m", "true_tread_m", 100.0),
                                       ("width_cm", "width_err_m", "true_width_m", 100.0),
                                       ("pitch_deg", "pitch_err_deg", "true_pitch_deg", 1.0)):
            rows = [m for m in matches if m.get(ekey) is not None]
            st = error_stats([m[ekey] for m in rows], [m[tkey] for m in rows], scale)
            st["truth_mean"] = (float(np.mean([m[tkey] for m in rows])) * scale
                                if rows else None)
            geo[key] = st
        near = [m for m in matches if "n_steps" in m
                and m["true_distance_m"] <= options.step_count_range_m]
        per_st: dict[tuple[str, int], list[int]] = defaultdict(list)
        for m in near:
            per_st[(m["walk"], m["true_id"])].append(m["n_steps"] - m["true_n_steps"])
        exact = [float(np.median(v)) == 0.0 for v in per_st.values()]
        geo["step_count_exact_rate"] = _ratio(sum(exact), len(exact))
        geo["step_count_frame_exact_rate"] = _ratio(
            sum(m["n_steps"] == m["true_n_steps"] for m in near), len(near))
        geo["step_count_staircases"] = len(exact)
        geo["step_count_err"] = error_stats([m["n_steps"] - m["true_n_steps"] for m in near])
        dist = error_stats([m["distance_err_m"] for m in matches])
        bins = list(options.distance_bins_m)
        by_bin = []
        for lo, hi in zip(bins[:-1], bins[1:], strict=True):
            sel = [m["distance_err_m"] for m in matches if lo <= m["true_distance_m"] < hi]
            st = error_stats(sel)
            by_bin.append({"lo_m": lo, "hi_m": hi, "n": st["n"], "mean": st["mean"],
                           "mean_abs": st["mean_abs"], "p95_abs": st["p95_abs"]})
        dist["by_distance"] = by_bin
        for lim in (3.0, 6.0):
            st = error_stats([m["distance_err_m"] for m in matches
                              if m["true_distance_m"] <= lim])
            dist[f"within_{int(lim)}m"] = {"n": st["n"], "mean_abs": st["mean_abs"],
                                          "p95_abs": st["p95_abs"]}
        geo["distance_m"] = dist
        geo["matched_frames"] = len(matches)
        geo["class_agreement"] = _ratio(sum(m["pred_label"] == m["true_label"] for m in matches),
                                        len(matches))
    else:
        for key in ("riser_cm", "tread_cm", "width_cm", "pitch_deg"):
            geo[key] = error_stats([], [], 1.0) | {"truth_mean": None}
        geo.update({"step_count_exact_rate": None, "step_count_frame_exact_rate": None,
                    "step_count_staircases": None, "step_count_err": error_stats([]),
                    "distance_m": {"n": 0, "mean": None, "std": None, "mean_abs": None,
                                   "median_abs": None, "p95_abs": None, "by_distance": [],
                                   "within_3m": None, "within_6m": None},
                    "matched_frames": None, "class_agreement": None})

    # timeliness
    rows = [r for s in scores for r in s.staircases]
    if geo_walks:
        ann = [r["first_announced_m"] for r in rows]
        got = [a for a in ann if a is not None]
        tim = {
            "staircases": rows,
            "first_announced_m": ann,
            "first_reported_m": [r["first_reported_m"] for r in rows],
            "missed": sum(a is None for a in ann),
            "never_reported": sum(r["first_reported_m"] is None for r in rows),
            "announced_median_m": float(np.median(got)) if got else None,
            f"announced_at_least_{options.announce_ahead_m:g}m_rate": _ratio(
                sum(a >= options.announce_ahead_m for a in got), len(ann)),
        }
    else:
        tim = {"staircases": None, "first_announced_m": None, "first_reported_m": None,
               "missed": None, "never_reported": None, "announced_median_m": None,
               f"announced_at_least_{options.announce_ahead_m:g}m_rate": None}

    # false staircases: reported ids never matched, on walks with truth (ledge reports apart)
    judged = [s for s in truth_walks if s.judge_false]
    false_st = sum(len(s.false_ids) for s in judged) if judged else None
    ledge_st = sum(len(s.ledge_ids) for s in judged) if judged else None
    neg = [s for s in truth_walks if s.negative]

    # announcements
    anns = [a for s in scores for a in s.announcements]
    dur = [s.duration_s for s in scores if s.duration_s]
    total_s = float(sum(dur)) if dur else None
    announcements = {
        "count": len(anns),
        "per_minute": (60.0 * len(anns) / total_s) if total_s else None,
        "by_topic": dict(sorted(Counter(a["topic"] for a in anns).items())),
        "duration_s": total_s,
        "timeline": anns,
    }

    # speed
    stage_names = sorted({k for s in scores for k in s.timings_ms})
    stages = {k: _time_stats([v for s in scores for v in s.timings_ms.get(k, [])])
              for k in stage_names}
    totals = [v for s in scores for v in s.total_ms]
    tstats = _time_stats(totals)
    speed = {"fps": (1000.0 / tstats["mean"]) if tstats["mean"] else None,
             "total_ms": tstats, "stages_ms": stages}

    # box labels
    bw = [s for s in scores if s.box_frames]
    if bw:
        bf = sum(s.box_frames for s in bw)
        per: dict[str, list[int]] = {}
        for s in bw:
            for c, (n, h) in s.box_per_class.items():
                e = per.setdefault(c, [0, 0])
                e[0] += n
                e[1] += h
        boxes = {"frames": bf, "hits": sum(s.box_hits for s in bw),
                 "hit_rate": _ratio(sum(s.box_hits for s in bw), bf),
                 "reported_rate": _ratio(sum(s.box_reported for s in bw), bf),
                 "per_class": {c: {"frames": n, "hit_rate": _ratio(h, n)}
                               for c, (n, h) in sorted(per.items())}}
    else:
        boxes = None

    # reference geometry (CityU)
    rw = [s for s in scores if s.reference_frames]
    if rw:
        keys = sorted({k for s in rw for k in s.reference})
        reference = {"frames": sum(s.reference_frames for s in rw),
                     "reported_rate": _ratio(sum(s.reference_reported for s in rw),
                                             sum(s.reference_frames for s in rw)),
                     "values": dict(options.reference or {})}
        for k in keys:
            vals = [v for s in rw for v in s.reference.get(k, [])]
            scale = 100.0 if k.endswith("_m") else 1.0
            unit = k[:-2] + "_cm" if k.endswith("_m") else k
            reference[unit] = error_stats(vals, scale=scale)
    else:
        reference = None

    return {
        "frames": frames,
        "frames_with_truth": sum(s.frames_with_truth for s in scores),
        "walks": len(scores),
        "detection": det,
        "false_staircases": false_st,
        "false_staircase_frames": sum(s.false_frames for s in judged) if judged else None,
        "ledge_reports": ({
            "staircases": ledge_st,
            "frames": sum(len({r["index"] for r in s.ledges}) for s in judged),
        } if judged else None),
        "false_staircases_with_ledges": (false_st + ledge_st) if judged else None,
        "false_staircase_frames_with_ledges": (sum(s.false_frames_with_ledges for s in judged)
                                               if judged else None),
        "misplaced_first_step": ({
            "frames": sum(len(s.misplaced) for s in judged),
            "staircases": sum(len({m["pred_id"] for m in s.misplaced} - {
                m["pred_id"] for m in s.matches}) for s in judged),
            "median_distance_err_m": (float(np.median([
                m["pred_distance_m"] - m["first_step_distance_m"] for s in judged
                for m in s.misplaced if m["first_step_distance_m"] is not None]))
                if any(s.misplaced for s in judged) else None),
        } if judged else None),
        "negatives": ({"walks": len(neg), "frames": sum(s.frames for s in neg),
                       "false_staircases": sum(len(s.false_ids) for s in neg),
                       "frames_with_report": sum(
                           sum(1 for r in s.frame_rows if r["n_reported"]) for s in neg)}
                      if neg else None),
        "geometry": geo,
        "timeliness": tim,
        "announcements": announcements,
        "speed": speed,
        "boxes": boxes,
        "reference": reference,
    }
