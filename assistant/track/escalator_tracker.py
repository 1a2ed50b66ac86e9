"""Escalator check over time (Munoz et al. 2016, Sec. 3.2): the stateful part.

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016, Sec. 3.2: features in a region around a staircase candidate are
tracked across frames (Shi-Tomasi + pyramidal KLT); the mean vertical displacement (eq. 4)
tells a moving escalator from fixed steps, its sign the direction. The per-frame measurements
are pure functions of :mod:`assistant.detect.escalator`; this module keeps what must persist:
the previous frame and depth, the static corners tracked for the walker's motion (re-detected
when half are lost) and the walker's last translation (the prior of the gyro + translation
fit), one region per staircase candidate (associated across frames by distance, kept
``keep_s`` after the candidate was last seen) with the inclines of its surface (over
``slope_window_s``: which regions are flights, and their class; a level surface ending in a
drop just beyond is the top of a down flight, ``drop_flights``) and its eq. 4 rates over
``window_s``. A tested region is moved with the walker's motion every frame and, while its
surface is still a flight, kept without a new candidate (``propagate_regions``: the Hough
stage finds far steps only now and then); a region found moving keeps its flight class while
it moves (it slides onto the level steps at the escalator's ends), except that with
``direction_correction`` a class that rested on missing depth (a hidden fall, a drop band
without depth) is revised while the region moves once direct evidence contradicts it (a point
beyond higher than a handrail, the region's incline): the state is then
``corrected``, and the revised class is kept over any later missing-depth frame. A region so
carried across the image border keeps only its clipped box; once less than ``min_inside_frac``
of a region's height is left inside the image it is forgotten (a sliver thinner than the KLT
window measures whatever lies around it: fixed flights were called escalators on such slivers).
A region is called moving by a sequential test on those rates. With ``motion_sprt`` (off by
default: on blind seeds it made a wrong direction) it is Wald's sequential probability ratio test
(:func:`~assistant.detect.escalator.sprt_test`): each pair's rate is weighed against the eq. 4
noise measured on the static corners of the same frame pair
(:func:`~assistant.detect.escalator.static_sigma_px`; the rates' own scatter when larger, plus
``sprt_sigma0_px_s``), H1 being the slowest escalator's rate (``sprt_rate_px_s``), until the
log-likelihood ratio reaches ``sprt_threshold`` after ``sprt_min_pairs`` pairs. Without it: at
least ``min_window_frames`` frame pairs, a mean rate above ``motion_threshold_px_s`` (pixels
per second at 640x480, scaled with the image) with a t statistic of at least ``min_t`` and a
sign agreement of ``sign_consistency``. Once moving, a region stays so while the mean rate
stays above half that threshold (hysteresis). With ``measure_onset`` a region whose class
comes with this frame is measured on this frame pair already (its box moved back by the
walker's motion), not a frame later; with ``measure_partial`` (off: cost) regions with a
frame inclined like a flight or ending in a drop are measured before their class comes;
with ``measure_history_pairs`` a region whose class comes with this frame has this frame pair
and that many earlier ones measured at once on the kept last frames (its box moved back with
each pair's walker motion), so that its evidence is there when the class comes (the 3D test
that calls a region moving on its own counts only the live pairs unless ``history_3d``).
With depth, frame pairs whose walker motion is not rigid (an image-plane fallback that
ignores the parallax of walking) are not evidence.
With depth on both frames each frame pair also gives the step features' rise in the gravity
frame (``step_rise``); a moving verdict whose direction (flight class + sign of the rate)
contradicts a significant rise over the window is withdrawn (``rise_check``: steps that rise
belong to an up escalator whichever end they are seen from). With ``motion3d`` the steps'
3D velocity along the flight's incline (relative to the static corners' own 3D displacement,
the walker's translation error) is a second, positive test beside eq. 4 over the same window
(``motion3d_min_mps``, ``motion3d_min_t``, ``motion3d_min_frames``): it does not vanish when
the steps move along the line of sight, where eq. 4 does. With ``measure_unknown`` regions
of unknown class are measured too (off by default: it costs the KLT update several ms). With
``motion_proposals`` the
walker's motion is also measured on frames without a flight to test (every
``proposal_every``-th), and clusters of static corners moving against it start regions
(``moving_regions``) that are then tested like the candidates' regions; with
``probe_corners`` dense corners (tracked in the same KLT call as the static ones) are tested
too, so that the few corners on the tread lines of an escalator seen from a few metres make a
cluster. Such a region lies on moving steps seen level (the top of a down escalator, the entry
of an up one), so its incline says nothing: until a candidate joins it, it is a down flight only
when points beyond it lie lower than a drop (``beyond_min_low``, the incline falling away) and
none rises higher than a handrail above it (``handrail_max_m``: beyond the entry of an up
escalator its incline and balustrades rise;
:func:`~assistant.detect.escalator.beyond_heights`), and it is first called moving only when its
steps' own 3D velocity along the flight relative to the static background agrees with eq. 4
(``motion_confirm_3d``). With ``drop_handrail_veto`` the same handrail test vetoes the drop
class of any level region. With ``rail_flights`` a level region that has no class from its
incline or a drop gets one from the structure beside and beyond it
(:func:`~assistant.detect.escalator.rail_class`: balustrades beside it, its level ending within
``rail_entry_m``, the fall or rise beyond; "up" only with ``rail_up``; with ``rail_descending``
also a region descending less steeply than a flight), on one height grid per frame, and stays
alive while it keeps that class; with ``rail_hidden_fall`` also a down class without the
fall seen (balustrades on both sides, nothing rising beyond; vetoed by any kept frame with a
point higher than a handrail beyond, and confirmed by the steps' 3D velocity along the level
flight). A tread-line region whose class comes from level frames is
confirmed by its steps' 3D velocity along the level flight instead of their rise with
``tread_level_confirm_3d`` (flat steps do not sink). With
``edge_candidates`` the stair edges of the edge detector (the pipeline passes the previous
frame's) start regions where none is (:mod:`assistant.detect.edge_candidates`); such a region
is called moving only when the steps' rise agrees with its direction (``edge_rise_confirm``).
With ``drop_candidates`` level surfaces that end in a drop in the depth map do the same, and
with ``incline_candidates`` (off by default) the areas of the depth map inclined like a flight
(:func:`~assistant.detect.edge_candidates.incline_regions`); such a region (even once a
candidate joins it) is called moving only when the steps' rise agrees (``incline_rise_confirm``).
A frame pair whose walker translation is the prior alone (``gyro_t`` with fewer static corners
than ``min_background_points``: the prior decays while the walker walks on, so static surfaces
seem to come towards them) is evidence only for a walker last measured standing
(``prior_evidence_max_m``), recently (``prior_evidence_max_age_s``): a walker never measured is
not known to stand. With ``motion3d_veto`` (off) eq. 4 and the 3D test calling opposite
directions withdraw the verdict.

State is explicit (filterpy style): ``tracks`` and ``prev_gray`` are plain attributes; ``reset()``
forgets them.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np

from assistant.detect.edge_candidates import drop_regions, edge_regions, incline_regions
from assistant.detect.escalator import (
    Box,
    FrameRays,
    HeightGrid,
    MotionTest,
    StepDisplacement,
    WalkerMotion,
    apply_motion,
    backproject,
    beyond_heights,
    drop_beyond,
    flight_corridor,
    flight_slope,
    frame_rays,
    gyro_homography,
    height_grid,
    incline_velocity,
    klt,
    midline_flow_residual,
    motion_test,
    moving_regions,
    probe_points,
    propagate_region,
    rail_class,
    rise_test,
    slope_class,
    sprt_test,
    static_corners,
    static_prediction,
    static_sigma_px,
    step_displacement,
    step_motion,
    steps_region,
    travel_direction,
    walker_motion,
)
from assistant.detect.hough import pixel_scale
from assistant.detect.tread_lines import tread_regions
from assistant.settings import CandidateThresholds, EscalatorThresholds
from assistant.types import CameraModel, LineSegment3D, StairCandidate

if TYPE_CHECKING:
    from assistant.track.odometry import OdometryResult


@dataclass(frozen=True)
class EscalatorState:
    """The escalator verdict for one tracked staircase region.

    Attributes
    ----------
    track_id : int
    region_px : (u0, v0, u1, v1)
    moving : bool
        True when the steps move (an escalator in operation).
    direction : {"up", "down"} or None
        Travel direction of the steps (needs the flight's class; None when unknown or not moving).
    motion : {"away", "towards"} or None
        Whether the steps move away from the walker or towards them (None when not moving).
    confidence : float in [0, 1]
    rate_px_s : float
        Median gravity-vertical rate of the steps over the window, pixels/s at 640x480
        (+ = down the image), NaN before the first measurement.
    flow_px_s : float
        Farnebäck second opinion, same units (NaN when off or unavailable).
    n_pairs : int
        Frame pairs in the window.
    label : str or None
        Majority classifier label of the candidates associated with the region.
    candidate : StairCandidate or None
        This frame's candidate for the region, with ``moving`` / ``motion`` set (``motion`` is the
        travel direction "up" / "down", as the stair model expects).
    flight : {"up", "down"} or None
        Class of the flight from the incline of the region's surface in the gravity frame
        (:func:`~assistant.detect.escalator.flight_slope`); None without depth and gravity, or
        when the surface is not inclined like a flight.
    slope : float
        That incline, height over horizontal distance (NaN when not measured).
    corrected : bool
        True while the region moves with a direction that revised the opposite one it was
        first found moving with (``direction_correction``: a class that rested on missing depth,
        contradicted by direct evidence seen later); the announcement layer says it as a
        correction.
    """

    track_id: int
    region_px: Box
    moving: bool
    direction: str | None
    motion: str | None
    confidence: float
    rate_px_s: float
    flow_px_s: float
    n_pairs: int
    label: str | None = None
    candidate: StairCandidate | None = None
    flight: str | None = None
    slope: float = float("nan")
    corrected: bool = False


@dataclass
class _Evidence:
    """The tests of one window of a region's rates (pure functions of ``RegionTrack.rates``),
    computed once per window: on most frames most regions are not measured and their window
    is the one the verdict already tested. ``window`` names it: the deque, its length, its first
    and its last entry (the objects: rates are only appended and the oldest dropped)."""

    window: tuple[deque, int, tuple, tuple]
    rate: np.ndarray  # (n,) eq. 4 rates, px/s
    rise: np.ndarray  # (n,) rise, m/s (x[3])
    away: np.ndarray  # (n,) the steps' away rate relative to the background's, m/s (x[4])
    rise_bg: np.ndarray  # (n,) their rise relative to the background's, m/s (x[5])
    motion: MotionTest  # motion_test(rate)
    flow_px_s: float  # median Farneback rate (NaN: none)
    rise_test: MotionTest  # rise_test(rise)
    walker_mps: float  # median walker speed over the window (0: none)
    # median depth change of one disparity step per second over the window, m/s (NaN: none;
    # th.motion3d_quantum_px): the floor of the 3D test's outlier cut
    quantum_mps: float = float("nan")
    rise_bg_test: MotionTest | None = None  # rise_test(rise_bg), when first asked for
    # motion_test(incline_velocity(away, rise_bg, slope)) by slope, when first asked for
    incline: dict[float, MotionTest] = field(default_factory=dict)


def _evidence(t: RegionTrack, slip_floor_px_s: float = 1.0) -> _Evidence:
    """The tests of ``t``'s current window of rates (:class:`_Evidence`; ``t.rates`` must not be
    empty), from ``t.evidence`` when its window is the same. ``slip_floor_px_s`` is the floor of
    eq. 4's outlier cut (:func:`~assistant.detect.escalator.motion_test`,
    ``th.slip_floor_px_s``); the tracker passes the same value for all its regions."""
    rates = t.rates
    ev = t.evidence
    if ev is not None:
        q, n, first, last = ev.window
        if q is rates and n == len(rates) and first is rates[0] and last is rates[-1]:
            return ev
    cols = np.array([x[1:7] for x in t.rates], dtype=np.float64).T.copy()
    f = cols[1]
    walker = [x[6] for x in t.rates if math.isfinite(x[6])]
    ev = _Evidence((rates, len(rates), rates[0], rates[-1]), cols[0], cols[2], cols[3],
                   cols[4], motion_test(cols[0], slip_floor_px_s),
                   float(np.nanmedian(f)) if np.isfinite(f).any() else float("nan"),
                   rise_test(cols[2]),
                   float(statistics.median(walker)) if walker else 0.0)
    quantum = [x[8] for x in t.rates if len(x) > 8 and math.isfinite(x[8])]
    if quantum:
        ev.quantum_mps = float(statistics.median(quantum))
    t.evidence = ev
    return ev


def _incline_test(ev: _Evidence, slope: float) -> MotionTest:
    """motion_test of the steps' velocity along an incline of ``slope`` (cached in ``ev``)."""
    got = ev.incline.get(slope)
    if got is None:
        # the outlier cut's floor: 1 m/s, or one disparity step's depth change per frame pair
        # when larger (th.motion3d_quantum_px: two quantisation modes are no outliers)
        floor = max(1.0, ev.quantum_mps) if math.isfinite(ev.quantum_mps) else 1.0
        got = ev.incline[slope] = motion_test(incline_velocity(ev.away, ev.rise_bg, slope),
                                              floor)
    return got


class RailLook(NamedTuple):
    """One kept :func:`~assistant.detect.escalator.rail_class` look at a level region."""

    timestamp_ns: int
    flight: str | None  # the class from the structure beside and beyond it, or None
    fall_seen: bool  # False: a "down" (or a down looked at) with the fall hidden (hidden_fall)
    n_high: int  # points beyond higher than a handrail (any vetoes a hidden-fall class)


@dataclass
class RegionTrack:
    """Mutable state of one region: where it is, when it was last detected, recent rates."""

    track_id: int
    region: Box
    last_seen_ns: int
    # (timestamp_ns, rate_px_s, flow_px_s, rise_mps, away_mps, rise_mps, walker_mps,
    # noise_px_s): away and the second rise are the steps' 3D motion relative to the static
    # background's (escalator.step_displacement), walker_mps the walker's own speed
    # (|translation| / dt), noise_px_s the static corners' eq. 4 scatter in the same frame pair
    # (escalator.static_sigma_px / dt; NaN when not measured, and without th.motion_sprt)
    rates: deque = field(default_factory=deque)
    labels: Counter = field(default_factory=Counter)
    # (timestamp_ns, incline slope of the surface, its class "up" / "down" / None)
    slopes: deque = field(default_factory=deque)
    moving: bool = False  # last verdict (hysteresis)
    bbox: Box | None = None  # last associated candidate's box (the flight's extent)
    flight_moving: str | None = None  # the flight class when it was first found moving
    direction_moving: str | None = None  # the travel direction when it was first found moving
    # the flight class when first found moving rested on missing depth (a hidden fall, a drop
    # band without depth: th.direction_correction may revise it on direct evidence)
    flight_missing: bool = False
    # the class direct evidence gave over a missing-depth one (th.direction_correction): kept
    # over any later missing-depth class of the region
    flight_revised: str | None = None
    # (timestamp_ns, level surface ends in a drop, the band's valid points measured the fall:
    # False when the drop rests on the band's missing depth alone)
    drops: deque = field(default_factory=deque)
    from_edges: bool = False  # started by an edge region (its surface history is the edges')
    # started by an inclined region of the depth map (its flight class is from those
    # inclines, even once a candidate joins it)
    from_inclines: bool = False
    # started by a motion proposal (corners moving against the walker's motion)
    from_motion: bool = False
    # started by a set of tread lines (assistant.detect.tread_lines)
    from_treads: bool = False
    # a tread-line box was placed on it at some frame (stays True once a candidate joins)
    on_treads: bool = False
    candidate_frames: int = 0  # frames a staircase candidate was associated with it
    # its earlier frame pairs were measured when its class came (th.measure_history_pairs)
    history_measured: bool = False
    # the timestamp of the newest pair so measured (None: none)
    history_ns: int | None = None
    # (timestamp_ns, highest point beyond above the region m, points beyond lower than a drop)
    beyond: deque = field(default_factory=deque)
    # (timestamp_ns, the fall itself seen) per kept level frame ending in a drop, with
    # th.drop_fall_seen: the drop holds with the band's textureless pixels left out
    falls: deque = field(default_factory=deque)
    # RailLook per kept rail_class look (a level region: the structure beside and beyond it)
    rails: deque = field(default_factory=deque)
    rail_looks: int = 0  # level frames measured (rail_class every th.rail_every-th)
    # the tests of the current window of rates (_Evidence), kept while the window is unchanged
    evidence: _Evidence | None = field(default=None, repr=False, compare=False)

    def rises_above(self, height_m: float) -> bool:
        """A point beyond the region (``beyond``, the kept frames) was higher than ``height_m``
        above it."""
        return any(math.isfinite(hi) and hi > height_m for _, hi, _ in self.beyond)

    def slope(self) -> float:
        """Median incline slope (height / horizontal distance) over the kept frames, NaN when
        none was measured (no depth or no gravity)."""
        vals = [b for _, b, _ in self.slopes if math.isfinite(b)]
        return float(statistics.median(vals)) if vals else float("nan")

    @property
    def center(self) -> tuple[float, float]:
        u0, v0, u1, v1 = self.region
        return (u0 + u1) / 2.0, (v0 + v1) / 2.0

    @property
    def holds_history(self) -> bool:
        """Whether its window of rates still holds pairs measured on the kept frames when
        its class came (``th.measure_history_pairs``, :attr:`history_ns`)."""
        return (self.history_ns is not None and bool(self.rates)
                and self.rates[0][0] <= self.history_ns)

    def live_rates(self) -> deque:
        """Its rates measured after the history pairs (:attr:`history_ns`; all of them when it
        has none)."""
        hist = self.history_ns
        return self.rates if hist is None else deque(x for x in self.rates if x[0] > hist)


def _moved_back(box: Box, motion: WalkerMotion, width: int, height: int,
                K: np.ndarray | None, depth_prev: np.ndarray | None) -> Box:
    """``box`` of the current frame moved back to the previous one: shifted by minus the shift
    :func:`~assistant.detect.escalator.propagate_region` gives it forward with the walker's
    ``motion`` (the first-order inverse), clipped to the image."""
    ahead = propagate_region(box, motion, width, height, K, depth_prev)
    du, dv = ahead[0] - box[0], ahead[1] - box[1]
    return (max(0, box[0] - du), max(0, box[1] - dv), min(width, box[2] - du),
            min(height, box[3] - dv))


def _widen(box: Box, frac: float, width: int, height: int) -> Box:
    """Columns of ``box`` widened by ``frac`` of its width on each side, whole image height."""
    u0, _, u1, _ = box
    m = frac * (u1 - u0)
    return (int(max(0, u0 - m)), 0, int(min(width, u1 + m)), int(height))


def _cover(a: Box, b: Box) -> float:
    """Share of the smaller of two boxes that lies inside the other."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    small = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
    return iw * ih / max(small, 1)


def _outside(pts: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
    """Which of the (N, 2) image points (u, v) lie in none of ``boxes`` ((u0, v0, u1, v1),
    half-open): a bool array (N,)."""
    keep = np.ones(len(pts), bool)
    for u0, v0, u1, v1 in boxes:
        keep &= ~((pts[:, 0] >= u0) & (pts[:, 0] < u1) & (pts[:, 1] >= v0) & (pts[:, 1] < v1))
    return keep


def _mean_rate(gyro: object) -> np.ndarray | None:
    if gyro is None:
        return None
    g = np.asarray(gyro, dtype=np.float64)
    if g.size == 0:
        return None
    g = g.reshape(-1, 3)
    return g.mean(axis=0)


def _rate_dps(gyro: np.ndarray | None) -> float:
    """The magnitude of a mean gyro rate (3,) rad/s in deg/s; NaN without a gyro."""
    return math.degrees(float(np.linalg.norm(gyro))) if gyro is not None else float("nan")


class _PastFrame(NamedTuple):
    """One earlier frame kept for ``th.measure_history_pairs``: its image (H, W) uint8, depth
    (H, W) metres or None, gravity (3,) in the camera frame or None, timestamp, the mean gyro
    rate (3,) rad/s of the frame pair that ends at it (None without a gyro) and the camera roll
    (rad)."""

    gray: np.ndarray
    depth_m: np.ndarray | None
    gravity_cam: np.ndarray | None
    timestamp_ns: int
    gyro: np.ndarray | None
    roll_rad: float


# the tracker's state that the walker's motion of one frame pair reads and writes
# (_walker_motion, _measure_pair): swapped for an earlier pair by _measure_history
_PAIR_STATE = ("prev_gray", "prev_depth", "bg_pts", "last_t", "measured_t_m", "prior_only",
               "bg_displacement", "bg_sigma_px", "last_ego", "ego_source", "ego_sources",
               "proposals", "_odo_given", "_odo_now", "_odo_why", "measured_ns", "_now_ns",
               "_rot_dps")


class EscalatorTracker:
    """Moving-step test per staircase region across frames.

    Parameters
    ----------
    th : EscalatorThresholds
    camera : CameraModel, optional
        Needed for the gyro fallback of the ego-motion removal (K).
    fps : float
        Nominal frame rate (only used when timestamps do not advance).
    candidate_th : CandidateThresholds, optional
        The grouping rules of the tread-line regions (``th.tread_candidates``; Sec. 3.1, the
        same as the Hough candidates'); default: the defaults.
    """

    def __init__(self, th: EscalatorThresholds, camera: CameraModel | None = None,
                 fps: float = 15.0, candidate_th: CandidateThresholds | None = None) -> None:
        self.th = th
        self.camera = camera
        self.fps = fps
        self.candidate_th = candidate_th if candidate_th is not None else CandidateThresholds()
        self.reset()

    def reset(self) -> None:
        """Forget every region and the previous frame."""
        self.prev_gray: np.ndarray | None = None
        self._gray: np.ndarray | None = None  # this frame's image (update)
        self.prev_depth: np.ndarray | None = None
        self.prev_ns: int | None = None
        self.tracks: list[RegionTrack] = []
        # static corners of the previous frame (walker's motion), (N, 2) float32 or None
        self.bg_pts: np.ndarray | None = None
        self.last_ego = "none"
        self.last_t: np.ndarray | None = None  # last rigid translation of the walker, m/frame
        # |translation| of the last frame pair whose translation the static corners measured
        # (not the prior alone), m/frame
        # (NaN: never measured since reset, so no standing walker to lean on;
        # th.prior_evidence_unmeasured) and when, ns
        self.measured_t_m = float("nan")
        self.measured_ns: int | None = None
        self._now_ns: int | None = None  # this frame's timestamp (update), ns
        self.prior_only = False  # this frame pair's translation is the prior alone
        # the static corners' own 3D displacement in the last frame pair (translation error)
        self.bg_displacement: StepDisplacement | None = None
        # the static corners' gravity-vertical residual scatter in the last frame pair (robust
        # sigma, image pixels): the noise level of eq. 4 measured on the same frames
        self.bg_sigma_px = float("nan")
        # regions proposed this frame by corners moving against the walker's motion
        self.proposals: list[Box] = []
        self._frame = 0  # frame pairs seen (proposals without a flight every proposal_every)
        # this frame's depth in the gravity frame for escalator.rail_class (one per frame)
        self._grid: HeightGrid | None = None
        self._grid_ns: int | None = None
        # and its viewing rays in the gravity frame for flight_slope / drop_beyond (one per
        # frame for all regions)
        self._rays: FrameRays | None = None
        self._rays_ns: int | None = None
        self._frames_seen = 0  # frames seen (tread lines every tread_every)
        # the boxes of the last tread-line look, carried between looks (th.tread_carry)
        self._tread_boxes: list[Box] = []
        self._tread_skips = 0  # frames with the walker's motion measured (th.tread_carry)
        self._next_id = 0
        # th.measure_history_pairs: the last frames (oldest first; the newest is the previous
        # frame), consecutive and of one image size
        self._history: deque[_PastFrame] = deque()
        # th.ego_from_odometry: the odometry result given with the previous frame, this frame
        # pair's motion from it (motion, static points previous / current) or None, and why not
        self._prev_odo: OdometryResult | None = None
        self._odo_given: tuple[WalkerMotion, np.ndarray, np.ndarray] | None = None
        self._odo_now: OdometryResult | None = None  # this frame's (th.ego_odometry_tracks)
        self._odo_why = ""
        self._rot_dps = float("nan")  # this frame pair's gyro rate, deg/s (update)
        # where the last measured walker's motion came from: "odometry", or "own (why not the
        # odometry's)"; and how often each, over the frames the motion was measured
        self.ego_source = "none"
        self.ego_sources: Counter[str] = Counter()

    # ------------------------------------------------------------------ one frame
    def update(self, gray: np.ndarray, candidates: Sequence[StairCandidate], timestamp_ns: int,
               /, gyro_radps: object = None, *, roll_rad: float = 0.0,
               depth_m: np.ndarray | None = None, gravity_cam: np.ndarray | None = None,
               edge_segments: Sequence[LineSegment3D] = (),
               odometry: OdometryResult | None = None,
               **also: object) -> list[EscalatorState]:
        """Advance by one frame.

        Parameters
        ----------
        gray : ndarray (H, W) uint8
        candidates : staircase candidates of this frame (from ``find_candidates``, labelled or not)
        timestamp_ns : int
        gyro_radps : (3,) or (N, 3), optional
            Angular rate(s) in the *camera* frame since the previous frame; used to remove the
            walker's rotation when the background has too few features.
        roll_rad : float
            Camera roll from the gravity estimate (vertical is measured along gravity).
        depth_m : ndarray (H, W), optional
            Depth of this frame (metres, NaN invalid). With the previous frame's depth the
            walker's motion is removed as a rigid 3D motion (PnP), parallax included.
        gravity_cam : (3,), optional
            Gravity (down) in the camera frame. With ``depth_m`` it gives each region's incline,
            which decides which regions are flights (and their class) independently of the
            classifier label; without it only regions the classifier calls up / down are tested.
        edge_segments : sequence of LineSegment3D, optional
            Stair edges of the edge detector (camera frame, with image end points; the pipeline
            passes the previous frame's, computed beside this frame's candidates). With
            ``th.edge_candidates`` they start regions where no candidate is
            (:func:`~assistant.detect.edge_candidates.edge_regions`), tested like the others
            once their surface is a flight.
        odometry : OdometryResult, optional
            This frame's visual odometry (:meth:`VisualOdometry.update
            <assistant.track.odometry.VisualOdometry.update>` on the same gray image and depth;
            the pipeline runs it first), given on every frame. With ``th.ego_from_odometry``
            the walker's motion of the frame pair is its relative pose between the previous
            frame's result and this one, and the static scene its PnP inliers
            (:meth:`_odometry_motion`); a pair it cannot give falls back to the tracker's own
            fit (:attr:`ego_source` says why).

        also
            Only ``timestamp_ns`` (the same value again, as the pipeline passes it) is accepted.

        Returns
        -------
        list of EscalatorState, one per region alive after this frame; :func:`annotate` turns
        them into the frame's candidates with ``moving`` / ``motion`` set.
        """
        for key, val in also.items():
            if key != "timestamp_ns":
                raise TypeError(f"EscalatorTracker.update() got an unexpected argument {key!r}")
            if int(val) != int(timestamp_ns):  # type: ignore[call-overload]
                raise ValueError(f"timestamp_ns given twice and different: {timestamp_ns} / {val}")
        if gray.ndim != 2:
            raise ValueError(f"gray image must be 2-D, got shape {gray.shape}")
        th = self.th
        h, w = gray.shape
        s = pixel_scale(w, h)
        ts = int(timestamp_ns)
        dt = (ts - self.prev_ns) * 1e-9 if self.prev_ns is not None else 0.0
        if self.prev_ns is not None and dt <= 0:
            dt = 1.0 / self.fps
        K = self.camera.K if self.camera is not None else None
        gyro = _mean_rate(gyro_radps)
        self._now_ns = ts
        self._gray = gray  # this frame's image, for the drop test's texture (drop_texture_std)
        self._odo_given, self._odo_why = self._odometry_motion(odometry, K)
        self._odo_now = odometry  # th.ego_odometry_tracks: its tracks when its pose is not
        # the head's rotation rate of this frame pair from the gyro, deg/s (NaN: no gyro), for
        # th.evidence_max_rotation_dps: measured by the IMU, whatever source the walker's
        # motion comes from
        self._rot_dps = _rate_dps(gyro)
        # 1. measure every live region between the previous frame and this one
        tested: set[int] = set()
        self.proposals = []
        have_depth = (depth_m is not None and gravity_cam is not None and K is not None
                      and depth_m.shape == gray.shape)
        motion = None  # the walker's motion of this frame pair, once measured
        paired = self.prev_gray is not None and self.prev_gray.shape == gray.shape and dt > 0
        if paired:
            # Only flights can be escalators: regions whose surface is inclined like a flight
            # (depth + gravity), or else that the classifier calls up / down. With depth and
            # th.measure_unknown, regions of unknown class are measured too (after the flights),
            # so that their rates are there when their class comes. At most th.max_regions per
            # frame, the steadiest flights first.
            # With th.measure_partial, so are regions not yet a flight but with a frame
            # inclined like one or ending in a drop (after the flights): their evidence is
            # there when their class comes.
            flights = [t for t in self.tracks if self._flight_of(t) is not None
                       or ((th.measure_unknown or th.motion3d_any_region) and have_depth)]
            if th.measure_partial and have_depth:
                ids = {t.track_id for t in flights}
                flights += [t for t in self.tracks if t.track_id not in ids and self._partial(t)]
                flights.sort(key=lambda t: (self._flight_of(t) is None, -self._support(t)))
            else:
                flights.sort(key=lambda t: -self._support(t))
            flights = flights[:th.max_regions]
            # With depth, the walker's motion is also measured on frames without a flight to
            # test: corners that move against it propose regions (th.motion_proposals).
            self._frame += 1
            propose = (th.motion_proposals and have_depth and self.prev_depth is not None
                       and len(flights) < th.max_regions
                       and (bool(flights) or self._frame % th.proposal_every == 0))
            if flights or propose:
                motion = self._walker_motion(gray, flights, K, gyro, dt, roll_rad, propose,
                                             depth_m if have_depth else None, gravity_cam)
                for tr in flights:
                    self._measure_pair(tr, gray, motion, ts, dt, roll_rad, K,
                                       depth_m if have_depth else None,
                                       gravity_cam if have_depth else None)
                    if th.propagate_regions:
                        tr.region = propagate_region(tr.region, motion, w, h, K,
                                                     self.prev_depth)
                        tested.add(tr.track_id)
            else:
                self.bg_pts = None
                self.last_t = None
        # 2. associate this frame's candidates with regions
        regions = [steps_region(c, th, w, h) for c in candidates]
        matched: dict[int, int] = {}
        used: set[int] = set()
        pairs = []
        for ci, r in enumerate(regions):
            cu, cv = (r[0] + r[2]) / 2.0, (r[1] + r[3]) / 2.0
            for ti, tr in enumerate(self.tracks):
                d = math.hypot(cu - tr.center[0], cv - tr.center[1])
                if d <= th.match_px * s:
                    pairs.append((d, ci, ti))
        for _d, ci, ti in sorted(pairs):
            if ci in matched or ti in used:
                continue
            matched[ci] = ti
            used.add(ti)
        cand_of_track: dict[int, StairCandidate] = {}
        for ci, c in enumerate(candidates):
            if ci in matched:
                tr = self.tracks[matched[ci]]
                tr.region = regions[ci]
            else:
                tr = self._start_region(regions[ci], ts)
            tr.last_seen_ns = ts
            if tr.from_motion and tr.candidate_frames == 0:
                # a candidate joins a region its motion proposed: from now on it is the
                # candidate's region, its surface history that of the candidate's boxes
                tr.from_motion = False
                tr.slopes.clear()
                tr.drops.clear()
                tr.beyond.clear()
                tr.falls.clear()
            # a candidate joins a region the tread lines started: from now on it is the
            # candidate's region (the Hough candidates' rules, tread_rise_confirm no more)
            tr.from_treads = False
            tr.candidate_frames += 1
            tr.bbox = tuple(int(x) for x in c.bbox_px)  # type: ignore[assignment]
            if c.label is not None:
                tr.labels[c.label] += 1
            if have_depth:
                self._measure_surface(tr, depth_m, K, gravity_cam, ts)
            cand_of_track[tr.track_id] = c
        # Regions proposed by moving corners: a region without a candidate this frame nearby
        # moves there and is seen again; else a new region starts.
        proposed: set[int] = set()
        n_motion = len(self.proposals)
        boxes = list(self.proposals)
        if th.edge_candidates and edge_segments:
            boxes += edge_regions(edge_segments, th, w, h, gravity_cam)
        if th.drop_candidates and have_depth:
            boxes += drop_regions(depth_m, K, gravity_cam, th)
        for i_box, r in enumerate(boxes):
            # an edge region only starts a region where none is
            placed = self._place_region(r, ts, th.match_px * s, cand_of_track, proposed, tested,
                                        move_near=i_box < n_motion,
                                        from_edges=i_box >= n_motion)
            if placed is None:
                continue
            tr, new = placed
            if new:
                tr.from_motion = i_box < n_motion
            if have_depth and tr.track_id not in tested:
                self._measure_surface(tr, depth_m, K, gravity_cam, ts)
        # A region whose class came with this frame (a new candidate's region inclined like a
        # flight at once, or one whose surface history just made it a flight) is measured on
        # this frame pair too (th.measure_onset): else its first evidence is a frame later.
        # Its box is this frame's; it is moved back by the walker's motion to the previous one.
        if th.measure_onset and paired:
            onset = [t for t in self.tracks if t.track_id in cand_of_track
                     and t.track_id not in tested and self._flight_of(t) is not None]
            onset.sort(key=lambda t: -self._support(t))
            onset = onset[:max(0, th.max_regions - len(tested))]
            if onset and motion is None:
                motion = self._walker_motion(gray, onset, K, gyro, dt, roll_rad, False,
                                             depth_m if have_depth else None, gravity_cam)
            for tr in onset:
                assert motion is not None
                box = tr.region
                tr.region = _moved_back(box, motion, w, h, K, self.prev_depth)
                self._measure_pair(tr, gray, motion, ts, dt, roll_rad, K,
                                   depth_m if have_depth else None,
                                   gravity_cam if have_depth else None)
                tr.region = box
                tested.add(tr.track_id)
        # Regions where the depth map shows an incline like a flight's: one that covers a
        # region already there refreshes it (moves an idle one there), else a region starts.
        if th.incline_candidates and have_depth:
            for r in (b for b, _ in incline_regions(depth_m, K, gravity_cam, th)):
                cover = [t for t in self.tracks if _cover(t.region, r) >= th.incline_cover]
                if any(t.track_id in cand_of_track or t.track_id in tested
                       or t.track_id in proposed for t in cover):
                    continue
                if cover:
                    tr = max(cover, key=lambda t: _cover(t.region, r))
                    tr.region = r
                    tr.from_inclines = True  # its surface history now holds these inclines
                else:
                    tr = self._start_region(r, ts, from_inclines=True)
                tr.last_seen_ns = ts
                proposed.add(tr.track_id)
                self._measure_surface(tr, depth_m, K, gravity_cam, ts)
        # Regions on sets of tread lines (full resolution, metric length): one near a region
        # without a candidate this frame moves it there (unless it was tested) and keeps it
        # alive; else a region starts, and its surface decides whether it is a flight.
        self._frames_seen += 1
        if th.tread_candidates and have_depth and self.camera is not None:
            if th.tread_carry:
                # only frames whose walker motion was measured are skipped: on those the last
                # look's boxes stand in for the tread lines, moved with that motion (a static
                # flight's tread lines move so); a frame without it is always a look
                if motion is not None:
                    self._tread_skips += 1
                look = motion is None or (self._tread_skips - 1) % th.tread_every == 0
            else:
                look = (self._frames_seen - 1) % th.tread_every == 0
            if look:
                boxes = tread_regions(gray, depth_m, self.camera, self.candidate_th, th,
                                      roll_rad=roll_rad)
                self._tread_boxes = list(boxes)
            elif th.tread_carry:
                assert motion is not None
                self._tread_boxes = [propagate_region(b, motion, w, h, K, self.prev_depth)
                                     for b in self._tread_boxes]
                boxes = self._tread_boxes
            else:
                boxes = []
            for r in boxes:
                # not where a candidate's (or another source's) region already is
                placed = self._place_region(r, ts, th.match_px * s, cand_of_track, proposed, tested,
                                            avoid_proposed=True)
                if placed is None:
                    continue
                tr, new = placed
                if new:
                    tr.from_treads = True
                tr.on_treads = True
                if tr.track_id not in tested:
                    self._measure_surface(tr, depth_m, K, gravity_cam, ts)
        # A tested flight not detected this frame, moved with the walker's motion, stays
        # alive while its surface is still inclined like a flight.
        if th.propagate_regions and have_depth:
            for tr in self.tracks:
                if tr.track_id in tested and tr.track_id not in cand_of_track:
                    b, drop = self._measure_surface(tr, depth_m, K, gravity_cam, ts)
                    railed = (bool(tr.rails) and tr.rails[-1].timestamp_ns == ts
                              and tr.rails[-1].flight)
                    if slope_class(b, th) is not None or drop or railed:
                        tr.last_seen_ns = ts
        # A region whose flight class came with this frame and that has no rates yet (the
        # tread-line and Hough stages find far steps late, and a region is measured only once
        # it is a flight) has this frame pair and up to th.measure_history_pairs earlier ones
        # measured now, on the kept frames: its evidence is then there when its class comes,
        # as if it had been measured from those frames on. The verdict still needs every gate.
        if th.measure_history_pairs > 0 and paired and have_depth:
            fresh = [t for t in self.tracks if t.track_id not in tested and not t.rates
                     and not t.history_measured and self._flight_of(t) is not None]
            fresh.sort(key=lambda t: -self._support(t))
            for tr in fresh[:max(0, th.max_regions - len(tested))]:
                self._measure_history(tr, gray, motion, ts, dt, roll_rad, K, gyro, depth_m,
                                      gravity_cam)
                tested.add(tr.track_id)
        # 3. forget old regions, regions carried out of view, and old rates
        keep_ns = int(th.keep_s * 1e9)
        self.tracks = [t for t in self.tracks if ts - t.last_seen_ns <= keep_ns]
        if th.min_inside_frac > 0:
            # a region no candidate or source placed this frame, carried by the walker's motion
            # across the image border, keeps only its clipped box: once less than
            # min_inside_frac of a region's height is left, it has left the view
            min_h = th.min_inside_frac * th.region_h_px * s
            self.tracks = [t for t in self.tracks if t.track_id in cand_of_track
                           or t.track_id in proposed or t.region[3] - t.region[1] >= min_h]
        win_ns = int(th.window_s * 1e9)
        slope_ns = int(th.slope_window_s * 1e9)
        for t in self.tracks:
            while t.rates and ts - t.rates[0][0] > win_ns:
                t.rates.popleft()
            # the surface history (inclines, drops, what lies beyond, rail classes)
            for hist in (t.slopes, t.drops, t.beyond, t.rails, t.falls):
                while hist and ts - hist[0][0] > slope_ns:
                    hist.popleft()
        self.prev_gray = gray.copy()
        self.prev_depth = None if depth_m is None or depth_m.shape != gray.shape else depth_m
        if th.measure_history_pairs > 0:
            if not paired:
                self._history.clear()  # not consecutive with the kept frames
            self._history.append(_PastFrame(self.prev_gray, self.prev_depth,
                                            gravity_cam if have_depth else None, ts, gyro,
                                            float(roll_rad)))
            while len(self._history) > th.measure_history_pairs + 1:
                self._history.popleft()
        self.prev_ns = ts
        self._prev_odo = odometry
        return [self._state(t, cand_of_track.get(t.track_id)) for t in self.tracks]

    def _odometry_motion(self, odometry: OdometryResult | None, K: np.ndarray | None
                         ) -> tuple[tuple[WalkerMotion, np.ndarray, np.ndarray] | None, str]:
        """The walker's motion of this frame pair from the visual odometry
        (``th.ego_from_odometry``): the relative pose ``T_cur^-1 T_prev`` of the previous
        frame's and this frame's camera poses (previous-camera points into the current camera,
        the convention of :class:`~assistant.detect.escalator.WalkerMotion` "pnp"), with the
        previous / current image positions of the odometry's PnP inliers ((N, 2) each) as the
        static scene. Only when both poses were measured (``OdometryResult.ok``; a predicted
        pose is the gyro and a constant velocity, not this pair's motion) and at least
        ``th.min_pnp_inliers`` inliers were tracked into this frame. Returns (motion, points
        previous, points current) or None with the reason."""
        th = self.th
        if not th.ego_from_odometry:
            return None, "ego_from_odometry off"
        if odometry is None:
            return None, "no odometry result this frame"
        prev = self._prev_odo
        if prev is None:
            return None, "no odometry result on the previous frame"
        if not (prev.ok and odometry.ok):
            return None, "odometry pose predicted, not measured"
        if K is None or self.prev_depth is None:
            return None, "no camera or previous depth"
        inl = odometry.flow_inlier
        if odometry.flow_prev_px is None or odometry.flow_cur_px is None or inl is None:
            return None, "odometry tracked no features into this frame"
        if int(np.count_nonzero(inl)) < th.min_pnp_inliers:
            return None, "odometry has too few PnP inliers"
        T = np.linalg.inv(np.asarray(odometry.T_world_cam, np.float64)) @ np.asarray(
            prev.T_world_cam, np.float64)
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        motion = WalkerMotion("pnp", rvec, T[:3, 3].reshape(3, 1).copy(),
                              n_inliers=int(np.count_nonzero(inl)))
        return ((motion, np.asarray(odometry.flow_prev_px, np.float64)[inl],
                 np.asarray(odometry.flow_cur_px, np.float64)[inl]), "")

    def _prior_evidence(self, ts: int) -> bool:
        """Whether a frame pair whose walker translation is the prior alone
        (:attr:`prior_only`) is evidence: only for a walker last *measured* standing
        (``|t| <= th.prior_evidence_max_m`` per frame), measured at most
        ``th.prior_evidence_max_age_s`` before ``ts``. A walker never measured since
        :meth:`reset` is not known to stand (unless ``th.prior_evidence_unmeasured``): with
        no static corner to measure them (e.g. every corner inside the flights' corridors),
        a walker walking towards a fixed flight makes its steps move in the image as an
        escalator's would (blind25 approach-down 450 walking was called "escalator going up"
        on four such pairs, session 16)."""
        th = self.th
        if self.measured_ns is None or not math.isfinite(self.measured_t_m):
            return th.prior_evidence_unmeasured
        if (ts - self.measured_ns) * 1e-9 > th.prior_evidence_max_age_s:
            return th.prior_evidence_unmeasured
        return self.measured_t_m <= th.prior_evidence_max_m

    def _measure_pair(self, tr: RegionTrack, gray: np.ndarray, motion, ts: int, dt: float,
                      roll_rad: float, K: np.ndarray | None, depth_m: np.ndarray | None,
                      gravity_cam: np.ndarray | None) -> bool:
        """Eq. 4 (and the steps' 3D motion) of ``tr.region`` between the previous frame and
        ``gray`` with the walker's ``motion`` removed; the pair's rates are appended to
        ``tr.rates`` when it is evidence (True), else nothing is (False)."""
        th = self.th
        if th.evidence_max_rotation_dps > 0 and not tr.moving \
                and self._rotation_dps(motion, dt) > th.evidence_max_rotation_dps:
            # The head turns fast: removing the walker's motion moves a step feature's static
            # prediction by fx |w| dt pixels, and the removal's relative error (the estimated
            # rotation's, and its trade against the translation for points at other depths
            # than the static ones) leaves a residual that grows with it, larger than the
            # escalator's own motion. Such a pair is no evidence for a first verdict, from
            # either motion source (the rate is the gyro's); a region already moving keeps
            # its hysteresis on it.
            return False
        h, w = gray.shape
        s = pixel_scale(w, h)
        fm = step_motion(self.prev_gray, gray, tr.region, motion, th,
                         roll_rad=roll_rad, K=K, depth_prev=self.prev_depth,
                         depth_cur=depth_m, gravity_cam=gravity_cam)
        # The Farnebäck second opinion (Sec. 3.2) can change the verdict only with
        # th.flow_veto; without it, it is computed for regions called moving (the
        # opinion reported beside their verdict) and skipped for the others (it
        # costs ~0.7 ms per region and frame for a number no one reads).
        flow = (midline_flow_residual(self.prev_gray, gray, tr.region, motion, K,
                                      self.prev_depth, roll_rad)
                if th.use_flow and (th.flow_veto or tr.moving) else float("nan"))
        # With depth the walker's motion must be the rigid one: an image-plane
        # fallback (affine / gyro) ignores the parallax of walking, so such a frame
        # pair is not evidence either way.
        rigid_needed = self.prev_depth is not None and K is not None
        # A translation that is the prior alone (too few static corners) decays
        # towards zero while the walker walks on: the static scene then seems to
        # move towards them. Such a pair is evidence only for a walker who was
        # last measured standing (th.prior_evidence_max_m).
        prior_ok = not self.prior_only or self._prior_evidence(ts)
        if not (math.isfinite(fm.displacement_px) and prior_ok
                and (motion.rigid or not rigid_needed)):
            return False
        # the steps' 3D motion relative to the static background's (a translation error of
        # the walker's motion moves every static point by the same 3D vector)
        bg3 = self.bg_displacement
        away3, rise3 = fm.away_m, fm.rise_m
        if bg3 is not None and math.isfinite(bg3.away_m):
            away3, rise3 = away3 - bg3.away_m, rise3 - bg3.rise_m
        if (th.evidence_max_speed_mps > 0 and not tr.moving and math.isfinite(away3)
                and math.isfinite(rise3)
                and math.hypot(away3, rise3) / dt > th.evidence_max_speed_mps):
            # The steps' measured 3D motion (relative to the static scene) is faster than
            # any escalator runs (EN 115-1: nominal speed at most 0.75 m/s): the pair's
            # measurement is wrong (the walker's motion removed badly, steps mis-tracked),
            # not an escalator's motion. No evidence for a first verdict; a region already
            # moving keeps its hysteresis on it.
            return False
        if (th.evidence_max_rise_mps > 0 and not tr.moving and math.isfinite(rise3)
                and abs(rise3) / dt > th.evidence_max_rise_mps):
            # Nor does any escalator's step rise or sink faster than v sin(incline): 0.75 m/s
            # at 30 deg (EN 115-1; 0.5 m/s at 35 deg) is 0.375 m/s. The vertical is the 3D
            # component stereo measures best for a camera looking ahead (its depth noise
            # lies along the ray, mostly horizontal); the along-ray component is not
            # bounded here, since it grows with the depth squared.
            return False
        walker = float(np.linalg.norm(motion.tvec)) / dt if motion.rigid else float("nan")
        # the depth change of one disparity step at the steps' depth, per second (the 3D
        # test's resolution, th.motion3d_quantum_px)
        cam = self.camera
        quantum = (fm.depth_m ** 2 * th.motion3d_quantum_px / (cam.fx * cam.baseline_m) / dt
                   if th.motion3d_quantum_px > 0 and cam is not None and cam.baseline_m > 0
                   else float("nan"))
        tr.rates.append((ts, fm.displacement_px / dt / s, flow / dt / s, fm.rise_m / dt,
                         away3 / dt, rise3 / dt, walker, self.bg_sigma_px / dt / s, quantum))
        return True

    def _rotation_dps(self, motion: WalkerMotion, dt: float) -> float:
        """The head's rotation rate of this frame pair, deg/s: the gyro's mean rate (set by
        :meth:`update`), else the rigid walker ``motion``'s rotation over ``dt``; 0 when
        neither is known."""
        rot = self._rot_dps
        if math.isfinite(rot):
            return rot
        if motion.rigid and dt > 0:
            return math.degrees(float(np.linalg.norm(motion.rvec))) / dt
        return 0.0

    def _measure_history(self, tr: RegionTrack, gray: np.ndarray, motion: WalkerMotion | None,
                         ts: int, dt: float, roll_rad: float, K: np.ndarray | None,
                         gyro: np.ndarray | None, depth_m: np.ndarray,
                         gravity_cam: np.ndarray) -> int:
        """Eq. 4 (and the steps' 3D motion) of a region whose flight class came with this
        frame, on this frame pair and on up to ``th.measure_history_pairs`` earlier ones
        (ours; the evidence of Munoz et al. 2016, Sec. 3.2, eq. 4, from the frames before the
        region was a flight): the region's box is moved back pair by pair with each pair's
        walker motion (as ``th.measure_onset`` moves it back one pair) and measured by the
        same :meth:`_measure_pair` as a live pair. This pair's walker ``motion`` is the one
        measured this frame; when none was (no flight to test), it and each earlier pair's
        are fitted on that pair's own static corners (outside this region's corridor) by the
        same :meth:`_walker_motion`, the tracker's walker-motion state (:data:`_PAIR_STATE`)
        being that pair's for the while and restored after: the live frame pairs that follow
        are measured exactly as without history. The measured pairs' rates go to
        ``tr.rates`` oldest first (``tr.rates`` is empty before). Earlier pairs stop where the
        box moved back leaves the image (less than ``min_inside_frac`` of its height) or the
        frames are not consecutive. Without ``th.history_3d`` these pairs count for eq. 4, the
        rise check and the 3D confirmations, but not for the 3D test that calls a region moving
        on its own (:meth:`_motion3d`, ``tr.history_ns``): a verdict from them needs eq. 4.
        Returns the number of pairs that were evidence."""
        th = self.th
        h, w = gray.shape
        s = pixel_scale(w, h)
        min_h = th.min_inside_frac * th.region_h_px * s
        tr.history_measured = True
        box_now = tr.region
        # the pairs to measure, newest first: (previous image, its depth, image, depth,
        # gravity, timestamp, gyro, roll); this frame's first
        frames = list(self._history)  # oldest first; the newest is the previous frame
        pairs = [(self.prev_gray, self.prev_depth, gray, depth_m, gravity_cam, ts, gyro,
                  roll_rad, dt)]
        for j in range(len(frames) - 1, max(0, len(frames) - 1 - th.measure_history_pairs), -1):
            a, b = frames[j - 1], frames[j]
            dt_ab = (b.timestamp_ns - a.timestamp_ns) * 1e-9
            if (dt_ab <= 0 or a.depth_m is None or b.depth_m is None
                    or b.gravity_cam is None):
                break
            pairs.append((a.gray, a.depth_m, b.gray, b.depth_m, b.gravity_cam, b.timestamp_ns,
                          b.gyro, b.roll_rad, dt_ab))
        got: list[tuple] = []  # newest first
        box = box_now
        saved = {k: getattr(self, k) for k in _PAIR_STATE}
        try:
            self.ego_sources = Counter(saved["ego_sources"])  # not counted: restored below
            for i, (g0, d0, g1, d1, grav, t1, gy, roll, dt_p) in enumerate(pairs):
                self.prev_gray, self.prev_depth = g0, d0
                self._now_ns = t1
                self._rot_dps = _rate_dps(gy)
                m = motion if i == 0 else None
                if m is None:
                    # the pair as the live pair: its previous frame, no carried corners, no
                    # translation prior, no odometry (its result is this frame's)
                    self.bg_pts, self.last_t = None, None
                    self._odo_given, self._odo_now = None, None
                    self._odo_why = "an earlier frame pair (measure_history_pairs)"
                    tr.region = box  # the corridor left out of the static corners
                    m = self._walker_motion(g1, [tr], K, gy, dt_p, roll, False, d1, grav)
                    if th.history_pnp_only and m.kind != "pnp":
                        break  # no rigid fit of its own corners: neither evidence nor a box
                box = _moved_back(box, m, w, h, K, d0)
                if box[3] - box[1] < min_h:
                    break  # the box moved back has left the image
                tr.region = box
                if self._measure_pair(tr, g1, m, t1, dt_p, roll, K, d1, grav):
                    got.append(tr.rates.pop())
        finally:
            for k, v in saved.items():
                setattr(self, k, v)
            tr.region = box_now
        tr.rates.extend(reversed(got))
        if got:
            tr.history_ns = got[0][0]
        return len(got)

    def _place_region(self, region: Box, ts: int, reach_px: float, cand_of_track: dict,
                      proposed: set[int], tested: set[int], *, avoid_proposed: bool = False,
                      move_near: bool = True, from_edges: bool = False
                      ) -> tuple[RegionTrack, bool] | None:
        """A box of a region source (motion proposals, edges, drops, tread lines) placed among
        the tracked regions: None when a candidate's region (or, with ``avoid_proposed``,
        another source's this frame) is within ``reach_px`` of its centre; else the nearest
        region without a candidate within reach is moved there (unless it was tested this
        frame; with ``move_near`` False the box is dropped instead), or a new region starts.
        The region is marked seen and ``proposed``. Returns (region, whether it is new)."""
        cu, cv = (region[0] + region[2]) / 2.0, (region[1] + region[3]) / 2.0

        def dist(t: RegionTrack) -> float:
            return math.hypot(cu - t.center[0], cv - t.center[1])

        if any(dist(t) <= reach_px for t in self.tracks if t.track_id in cand_of_track
               or (avoid_proposed and t.track_id in proposed)):
            return None
        near = [t for t in self.tracks if t.track_id not in cand_of_track
                and t.track_id not in proposed and dist(t) <= reach_px]
        if near and not move_near:
            return None
        new = not near
        if near:
            tr = min(near, key=dist)
            if tr.track_id not in tested:
                tr.region = region
        else:
            tr = self._start_region(region, ts, from_edges=from_edges)
        tr.last_seen_ns = ts
        proposed.add(tr.track_id)
        return tr, new

    def _start_region(self, region: Box, ts: int, *, from_edges: bool = False,
                      from_inclines: bool = False) -> RegionTrack:
        """A new tracked region (the next id), appended to :attr:`tracks`."""
        tr = RegionTrack(self._next_id, region, ts, from_edges=from_edges,
                         from_inclines=from_inclines)
        self._next_id += 1
        self.tracks.append(tr)
        return tr

    def _walker_motion(self, gray: np.ndarray, flights: list[RegionTrack],
                       K: np.ndarray | None, gyro: np.ndarray | None, dt: float,
                       roll_rad: float = 0.0, propose: bool = False,
                       depth_m: np.ndarray | None = None,
                       gravity_cam: np.ndarray | None = None):
        """Track the static corners (outside the flights' corridors) from the previous frame
        into ``gray`` and fit the walker's motion to them; keeps the tracked corners for the
        next frame and re-detects them when fewer than half are left. With ``propose``, the
        corners that move against that motion propose regions (``self.proposals``,
        :func:`~assistant.detect.escalator.moving_regions`). With this frame's ``depth_m`` and
        ``gravity_cam``, ``self.bg_displacement`` is the static corners' own 3D displacement
        (:func:`~assistant.detect.escalator.step_displacement` of the corners that follow the
        motion): zero but for the error of the fitted translation, which moves every static
        point alike, the steps' too."""
        self.bg_displacement = None
        self.bg_sigma_px = float("nan")
        th = self.th
        prev = self.prev_gray
        assert prev is not None
        h, w = gray.shape
        s = pixel_scale(w, h)
        # the columns of each tested flight (its region widened, and its step lines' extent)
        exclude = [flight_corridor(t.region, w, h, th.region_h_px * s) for t in flights]
        for t in flights:
            if t.bbox is not None:
                exclude.append(_widen(t.bbox, 0.25, w, h))
        why = self._odo_why
        if self._odo_given is not None:
            if not propose:
                return self._odometry_walker(self._odo_given, exclude, K, roll_rad, depth_m,
                                             gravity_cam)
            why = "motion proposals need the tracker's own corners"
        self.ego_source = f"own ({why})"
        odo = self._odo_now
        if (th.ego_odometry_tracks and th.ego_from_odometry and not propose and odo is not None
                and odo.flow_prev_px is not None and odo.flow_cur_px is not None
                and len(odo.flow_prev_px) > 0):
            # the odometry's pose of this pair is not measured, but its features were tracked
            # into this frame (Lucas-Kanade from its keyframe, forward-backward checked): those
            # outside the flights are the static corners of the tracker's own fit, in place of
            # its own corners and KLT
            f0 = np.asarray(odo.flow_prev_px, np.float32).reshape(-1, 2)
            f1 = np.asarray(odo.flow_cur_px, np.float32).reshape(-1, 2)
            out = _outside(f0, exclude)
            bg, b1 = f0[out], f1[out]
            ok = np.ones(len(bg), bool)
            r0 = r1 = np.zeros((0, 2), np.float32)
            rok = np.zeros(0, bool)
            self.ego_source = f"own on the odometry's tracks ({why})"
        else:
            bg = self.bg_pts
            if bg is not None and len(bg):
                bg = bg[_outside(bg, exclude)]
            if bg is None or len(bg) < th.background_corners // 2:
                bg = static_corners(prev, exclude, th)
            guess = None
            # with proposals, dense probe corners are tracked in the same KLT call (one image
            # pyramid for both sets; escalator.probe_points)
            probe = (probe_points(prev, th, self.prev_depth, exclude)
                     if (propose and th.probe_corners > 0 and K is not None
                         and self.prev_depth is not None) else np.zeros((0, 2), np.float32))
            n_bg = len(bg)
            pts = np.concatenate([bg.astype(np.float32), probe]) if len(probe) else bg
            if gyro is not None and K is not None and dt > 0 and len(pts):
                guess = apply_motion(pts, gyro_homography(K, gyro, dt))
            b1, ok = klt(prev, gray, pts, th, guess=guess, fb=False,
                         levels=None if guess is None else min(2, th.klt_levels))
            r0, r1, rok = pts[n_bg:], b1[n_bg:], ok[n_bg:]
            b1, ok = b1[:n_bg], ok[:n_bg]
        prior = None if self.last_t is None else th.prior_decay * self.last_t
        # the tracked static corners' 3D points, made once for the fit, their static
        # prediction and their own 3D displacement
        X_ok = (backproject(bg[ok], self.prev_depth, K)
                if self.prev_depth is not None and K is not None else None)
        motion = walker_motion(bg[ok], b1[ok], th, K=K, depth_prev=self.prev_depth,
                               gyro_radps=gyro, dt_s=dt, scale=s, t_prior=prior,
                               t_guess=self.last_t, X_prev=X_ok)
        self.last_t = None if not motion.rigid else np.asarray(motion.tvec, float).reshape(3)
        self.prior_only = (motion.kind == "gyro_t"
                           and motion.n_inliers < th.min_background_points)
        if motion.rigid and not self.prior_only:
            self.measured_t_m = float(np.linalg.norm(self.last_t))
            self.measured_ns = self._now_ns
        keep = ok.copy()
        if motion.rigid or motion.kind == "affine":
            # corners that do not follow the walker's motion (on moving steps, or mis-tracked)
            # are not static: drop them from the set carried to the next frame
            pred = static_prediction(bg[ok], motion, K, self.prev_depth, X_prev=X_ok)
            err = np.linalg.norm(pred - b1[ok], axis=1)
            keep[np.flatnonzero(ok)[err > 3.0 * th.ego_reproj_px * s]] = False
            if th.motion_sprt:
                # the noise of eq. 4 on the static corners: only the sequential test reads it
                self.bg_sigma_px = static_sigma_px(pred[keep[ok]], b1[keep], roll_rad)
            if (motion.rigid and depth_m is not None and gravity_cam is not None
                    and self.prev_depth is not None and K is not None):
                self.bg_displacement = step_displacement(
                    bg[keep], b1[keep], motion, K, self.prev_depth, depth_m, gravity_cam,
                    X_prev=None if X_ok is None else X_ok[keep[ok]])
            if propose and motion.rigid:
                q0, q1, qp = bg[ok], b1[ok], pred
                if rok.any():
                    # dense corners for the proposals (the static ones are sparse)
                    rp = static_prediction(r0[rok], motion, K, self.prev_depth)
                    q0, q1, qp = (np.concatenate([q0, r0[rok]]), np.concatenate([q1, r1[rok]]),
                                  np.concatenate([qp, rp]))
                self.proposals = moving_regions(
                    q0, q1, qp, th, w, h, roll_rad=roll_rad, depth_prev=self.prev_depth,
                    max_regions=th.max_regions - len(flights))
        self.bg_pts = b1[keep].astype(np.float32)
        self.last_ego = motion.kind
        self.ego_sources[self.ego_source] += 1
        return motion

    def _odometry_walker(self, given: tuple[WalkerMotion, np.ndarray, np.ndarray],
                         exclude: list[Box], K: np.ndarray | None, roll_rad: float,
                         depth_m: np.ndarray | None, gravity_cam: np.ndarray | None
                         ) -> WalkerMotion:
        """:meth:`_walker_motion` with the odometry's motion and static points
        (:meth:`_odometry_motion`) instead of the tracker's own corners, KLT and PnP: the same
        state is kept (the translation, ``bg_displacement`` and ``bg_sigma_px`` of the static
        points outside the ``exclude`` boxes that follow the motion within
        ``3 th.ego_reproj_px``). Those static points, in this frame, are the corners carried to
        the next frame: a later pair the odometry cannot give (its pose predicted) tracks them
        with the tracker's own KLT and EPnP, as it would its own corners that followed the
        motion (PnP inliers that follow the measured motion are screened static points; fresh
        unscreened corners there gave a noisier fit: cache4 up 14 walking, session 14)."""
        th = self.th
        motion, p0, p1 = given
        assert K is not None and self.prev_depth is not None
        s = pixel_scale(self.prev_depth.shape[1], self.prev_depth.shape[0])
        X = backproject(p0, self.prev_depth, K)
        pred = static_prediction(p0, motion, K, self.prev_depth, X_prev=X)
        err = np.linalg.norm(pred - p1, axis=1)
        keep = np.isfinite(err) & (err <= 3.0 * th.ego_reproj_px * s) & _outside(p0, exclude)
        self.last_t = np.asarray(motion.tvec, float).reshape(3)
        self.prior_only = False
        self.measured_t_m = float(np.linalg.norm(self.last_t))
        self.measured_ns = self._now_ns
        if th.motion_sprt:
            self.bg_sigma_px = static_sigma_px(pred[keep], p1[keep], roll_rad)
        if depth_m is not None and gravity_cam is not None:
            self.bg_displacement = step_displacement(
                p0[keep], p1[keep], motion, K, self.prev_depth, depth_m, gravity_cam,
                X_prev=X[keep])
        self.bg_pts = p1[keep].astype(np.float32)
        self.last_ego = motion.kind
        self.ego_source = "odometry"
        self.ego_sources["odometry"] += 1
        return motion

    def _measure_surface(self, tr: RegionTrack, depth_m: np.ndarray, K: np.ndarray,
                         gravity_cam: np.ndarray, ts: int) -> tuple[float, bool]:
        """Record the incline of the region's surface this frame and, when it is level, whether
        it ends in a drop just beyond (:func:`~assistant.detect.escalator.drop_beyond`)."""
        th = self.th
        h, w = depth_m.shape
        if self._rays_ns != ts:  # one set of rays per frame for all regions
            self._rays = frame_rays(K, gravity_cam, w, h)
            self._rays_ns = ts
        if self._rays is None:
            b = float("nan")  # gravity invalid: as flight_slope
        else:
            b = flight_slope(depth_m, tr.region, K, gravity_cam, rays=self._rays,
                             min_valid=th.slope_min_valid)[0]
        tr.slopes.append((ts, b, slope_class(b, th)))
        if tr.from_motion and th.probe_corners > 0:
            hi, n_low = beyond_heights(depth_m, tr.region, K, gravity_cam, th.drop_m)
            tr.beyond.append((ts, hi, n_low))
        drop = False
        inclined = any(c is not None for _, _, c in tr.slopes)
        # level, or descending less steeply than a flight (the level steps at the top of a
        # down escalator and the first inclined ones beyond: a mixed region)
        if th.drop_flights and not inclined and math.isfinite(b) and \
                -math.tan(math.radians(th.incline_min_deg if th.drop_descending
                                       else th.level_max_deg)) \
                <= b <= math.tan(math.radians(th.level_max_deg)):
            d, dh = drop_beyond(depth_m, tr.region, K, gravity_cam,
                               int(round(th.drop_band_px * pixel_scale(w, h))), th.drop_m,
                               rays=self._rays, gray=self._gray,
                               texture_std=th.drop_texture_std,
                               rise_veto_m=th.drop_rise_veto_m)
            drop = bool(d)
            if drop and th.drop_fall_seen and th.drop_fall_texture_std > 0:
                # the fall itself: missing depth on textured pixels (stereo would match them
                # within range, so they lie beyond it) or valid points lower than a drop;
                # textureless pixels lack depth at any distance (a balustrade panel)
                d_tex, _ = drop_beyond(depth_m, tr.region, K, gravity_cam,
                                       int(round(th.drop_band_px * pixel_scale(w, h))),
                                       th.drop_m, rays=self._rays, gray=self._gray,
                                       texture_std=th.drop_fall_texture_std)
                tr.falls.append((ts, bool(d_tex)))
            if drop and th.drop_handrail_veto and not tr.from_motion:
                # beyond the top of a down flight nothing rises above its handrails; beyond
                # the level entry of an up escalator its incline and balustrades do
                hi, n_low = beyond_heights(depth_m, tr.region, K, gravity_cam, th.drop_m)
                tr.beyond.append((ts, hi, n_low))
            tr.drops.append((ts, drop, drop and d is not None and math.isfinite(dh)))
        if (th.rail_flights and not inclined and not tr.from_motion and math.isfinite(b)
                and -math.tan(math.radians(th.incline_min_deg if th.rail_descending
                                           else th.level_max_deg))
                <= b <= math.tan(math.radians(th.level_max_deg))):
            # a level region (with th.rail_descending, or one descending less steeply than a
            # flight: the level top steps and the edge of the incline beyond in one box): which
            # way its balustrades and steps go beyond it. A region that has a class from it is
            # looked at every frame; one without, every rail_every-th time it is measured
            # (cost: most regions are level floors)
            tr.rail_looks += 1
            if (tr.rails and tr.rails[-1].flight is not None) \
                    or (tr.rail_looks - 1) % th.rail_every == 0:
                if self._grid_ns != ts:  # one height grid per frame for all regions
                    self._grid = height_grid(depth_m, K, gravity_cam, rays=self._rays)
                    self._grid_ns = ts
                flight, seen, n_high = None, True, 0
                if self._grid is not None:
                    rc = rail_class(self._grid, tr.region, th.drop_m, th.handrail_max_m,
                                    th.beyond_min_low, th.rail_entry_m,
                                    hidden_fall=th.rail_hidden_fall,
                                    up_near_side=th.rail_up_near_side,
                                    hidden_lateral=th.rail_hidden_lateral)
                    flight, seen, n_high = rc.flight, rc.fall_seen, rc.n_high
                tr.rails.append(RailLook(ts, flight, seen, n_high))
        return b, drop

    # ------------------------------------------------------------------ verdict
    def _flight_of(self, t: RegionTrack) -> str | None:
        """The region's flight class: from its incline when measured (the majority class of the
        inclined frames, when at least ``flight_share`` of the frames were inclined: a region
        that slides onto the flat steps at an escalator's ends stays the flight it was); else,
        with ``label_flights`` or without any incline measured, the classifier's majority
        up / down label (the flat steps at an escalator's top are not inclined)."""
        if t.moving and t.flight_moving is not None:
            # a flight found moving stays the flight it was while it keeps moving (the region
            # slides onto the flat steps at the escalator's ends)
            return t.flight_moving
        if t.flight_revised is not None:
            # direct evidence revised a missing-depth class (th.direction_correction): no later
            # missing-depth frame brings it back; only the region's own incline overrides it
            inc = self._incline_class(t)
            return inc if inc is not None else t.flight_revised
        if t.from_motion and self.th.probe_corners > 0:
            # a region proposed by its corners' motion lies on moving steps seen level (the
            # top of a down escalator, whose incline falls away out of view; the level entry
            # of an up one): its incline is that of whatever else the box holds (a
            # balustrade, the comb), so only a drop beyond says its class
            th = self.th
            if t.rises_above(th.handrail_max_m):
                return None  # something beyond rises higher than a handrail: not a down top
            n_desc = sum(n_low >= th.beyond_min_low for _, _, n_low in t.beyond)
            if n_desc >= th.motion_min_drops:
                return "down"
            return None
        if t.slopes:
            inc = self._incline_class(t)
            if inc is not None:
                return inc
            if self._drop_flight(t):
                # level steps that end in a drop: the top of a down flight
                return "down"
            rail = self._rail_flight(t)
            if rail is not None:
                return rail
            if not self.th.label_flights:
                return None
        stairs = {k: v for k, v in t.labels.items() if k in ("up", "down")}
        return max(stairs, key=stairs.__getitem__) if stairs else None

    def _drop_flight(self, t: RegionTrack) -> bool:
        """Whether the region's level frames ending in a drop make it a down flight
        (``drop_flights``: at least ``flight_share`` of its kept frames and two, nothing beyond
        higher than a handrail).

        With ``drop_fall_seen`` a kept frame must also have seen the fall itself, not only
        missing depth beyond the region: a band that still ends in a drop with its textureless
        pixels left out (``falls``: textured pixels without depth lie beyond the depth range,
        or its valid points lie lower than a drop), or ``beyond_min_low`` points beyond the
        region lower than a drop (``beyond``). Missing depth on textureless pixels has no
        distance: stereo matching fails there at any range (Hirschmueller 2008, Sec. 3.5).
        Seen at an angle, an up escalator's level entry (its steps moving away, as at a down
        escalator's top) and a down escalator's top both have the near balustrade panel's
        textureless inner face beyond them; only the fall seen tells the down top."""
        th = self.th
        n_drop = sum(bool(d) for _, d, _ in t.drops)
        return bool(th.drop_flights and n_drop >= max(2, th.flight_share * len(t.slopes))
                    and not t.rises_above(th.handrail_max_m)
                    and (not th.drop_fall_seen or any(f for _, f in t.falls)
                         or any(n_low >= th.beyond_min_low for _, _, n_low in t.beyond)))

    def _hidden_fall(self, t: RegionTrack, flight: str | None) -> bool:
        """Whether the region's class "down" rests on rail_class frames alone that did not see
        the fall (``rail_hidden_fall``: nothing beyond rises above a handrail, the balustrades
        beside it, no point lower than a drop seen) and not on its incline or a drop."""
        if flight != "down" or not self.th.rail_hidden_fall or self._inclined_flight(t) \
                or self._drop_flight(t) or t.moving:
            return False
        got = [r for r in t.rails if r.flight is not None]
        return bool(got) and not any(r.fall_seen for r in got)

    def _hidden_vetoed(self, t: RegionTrack) -> bool:
        """A kept rail_class frame of the region saw a point beyond it higher than a handrail
        (an up escalator's incline or balustrade): its hidden-fall "down" frames do not count."""
        return any(r.n_high > 0 for r in t.rails)

    def _rail_flight(self, t: RegionTrack) -> str | None:
        """The class of a level region from the structure beyond it (``th.rail_flights``,
        :func:`~assistant.detect.escalator.rail_class`): the class of its kept frames when at
        least ``rail_min_frames`` gave one and none gave the other ("up" only with
        ``rail_up``); else None."""
        th = self.th
        if not th.rail_flights:
            return None
        # frames that did not see the fall (rail_hidden_fall) count until a kept frame saw a
        # point beyond higher than a handrail
        hidden_ok = th.rail_hidden_fall and not self._hidden_vetoed(t)
        got = Counter(r.flight for r in t.rails
                      if r.flight is not None and (r.fall_seen or hidden_ok))
        if len(got) != 1:
            return None
        cls, n = next(iter(got.items()))
        if n < th.rail_min_frames or (cls == "up" and not th.rail_up
                                      and not (th.rail_up_treads and t.on_treads)):
            # "up" with rail_up_treads: only on tread lines (a floor beside has none)
            return None
        return cls

    def _class_frames(self, t: RegionTrack, flight: str | None) -> int:
        """How many kept frames measured the class ``flight``: inclined frames of that class,
        level frames ending in a drop (a down class), rail looks giving it, and, for a class
        from labels alone, the candidates labelled so."""
        if flight is None:
            return 0
        n = sum(c == flight for _, _, c in t.slopes)
        n += sum(r.flight == flight for r in t.rails)
        if flight == "down":
            n += sum(bool(d) for _, d, _ in t.drops)
        return n if n else int(t.labels[flight])

    def _history_holds(self, t: RegionTrack, flight: str | None) -> bool:
        """Whether a first verdict of ``t`` (class ``flight``) waits because its window holds
        pairs measured on the kept frames when the class came (``th.measure_history_pairs``):
        the verdict could come on the class's first frame, so the class must rest on
        ``th.history_min_class_frames`` kept frames first (a one-frame incline of the level
        entry of an up escalator read "down": fresh seed 1613 walking); and a class that rests
        on missing depth (:meth:`_missing_basis`) gets no head start from those pairs
        (``th.history_missing_waits``): it waits while they are in its window, or with
        ``th.history_missing_live`` n until n live pairs are, so that what is seen later can
        still revise it before it is said."""
        th = self.th
        if not t.holds_history:
            return False
        if self._class_frames(t, flight) < th.history_min_class_frames:
            return True
        if not (th.history_missing_waits and self._missing_basis(t, flight)):
            return False
        return th.history_missing_live <= 0 or len(t.live_rates()) < th.history_missing_live

    def _inclined_flight(self, t: RegionTrack) -> bool:
        """Whether the region's flight class comes from its inclined frames (not from level
        frames ending in a drop, nor from labels)."""
        if not t.slopes:
            return False
        n_incl = sum(c is not None for _, _, c in t.slopes)
        return n_incl > 0 and n_incl >= self.th.flight_share * len(t.slopes)

    def _incline_class(self, t: RegionTrack) -> str | None:
        """The majority class of the region's inclined frames when its class comes from them
        (:meth:`_inclined_flight`), else None."""
        if not self._inclined_flight(t):
            return None
        cls = Counter(c for _, _, c in t.slopes)
        return "up" if cls["up"] >= cls["down"] else "down"

    def _missing_basis(self, t: RegionTrack, flight: str | None) -> bool:
        """Whether the region's class ``flight`` rests on missing depth alone: "down" from
        level frames, not from its incline, either from rail_class frames that did not see the
        fall (:meth:`_hidden_fall`) or from a drop band (:meth:`_drop_flight`) whose valid
        points never measured the fall (the band's missing depth read as the view falling out
        of range) with no ``beyond_min_low`` points beyond lower than a drop. Missing depth on
        textureless pixels has no distance: stereo fails on them at any range (Hirschmueller
        2008, Sec. 3.5), so such a class is weaker than what is measured later."""
        if flight != "down" or t.flight_revised is not None or self._inclined_flight(t) \
                or (t.from_motion and self.th.probe_corners > 0):
            return False
        if self._drop_flight(t):
            return not (any(seen for _, d, seen in t.drops if d)
                        or any(n_low >= self.th.beyond_min_low for _, _, n_low in t.beyond))
        return self._hidden_fall(t, flight)

    def _direct_class(self, t: RegionTrack, flight: str) -> str | None:
        """The class direct evidence now gives a moving region whose class ``flight`` rested
        on missing depth (:meth:`_missing_basis`), when it contradicts it; else None
        (``th.direction_correction``). Direct evidence, in order:

        - the region inclined like a flight (:meth:`_incline_class`), the other class;
        - for "down", a kept frame with a point beyond the region higher than
          ``handrail_max_m`` above it (``beyond``, or a rail_class look's ``n_high``): nothing
          beyond the top of a down escalator rises above its handrails, while beyond the level
          entry of an up one its incline and balustrades do (EN 115-1, 5.6), so the moving
          level steps are an up escalator's foot: "up".

        The steps' rise over the window is no such evidence here: a missing-depth class is one
        of level steps, which move horizontally and neither rise nor sink (as
        ``tread_level_confirm_3d`` says); on fresh2 down 26 walking and down 33 the level top
        steps of down escalators read a rise at t 2.7-2.8 (``rise_min_t`` 2.5), which would
        have revised a right "down" into a wrong "up" (session 15).
        """
        th = self.th
        inc = self._incline_class(t)
        if inc is not None and inc != flight:
            return inc
        if flight == "down" and (t.rises_above(th.handrail_max_m) or self._hidden_vetoed(t)):
            return "up"
        return None

    def _partial(self, t: RegionTrack) -> bool:
        """Whether the region had a frame inclined like a flight or ending in a drop (kept
        frames), whatever its class."""
        return any(c is not None for _, _, c in t.slopes) or any(bool(d) for _, d, _ in t.drops)

    def _support(self, t: RegionTrack) -> int:
        """How strongly the region looks like a flight: inclined frames and level frames ending
        in a drop first (x 1000), then classifier up / down labels."""
        n_incl = sum(c is not None for _, _, c in t.slopes)
        n_drop = sum(bool(d) for _, d, _ in t.drops)
        n_rail = sum(r.flight is not None for r in t.rails)
        return 1000 * (n_incl + n_drop + n_rail) + t.labels["up"] + t.labels["down"]

    def _motion3d(self, t: RegionTrack, flight: str | None) -> tuple[str | None, float]:
        """The 3D test (ours; the depth-aware extension of eq. 4): ("up" / "down", an eq. 4-like
        rate whose sign says away / towards) when the steps' mean velocity along the flight's
        incline (:func:`~assistant.detect.escalator.incline_velocity` of their away and rise
        rates relative to the static background's; the region's median slope, level for a
        flight known from a drop) is at least ``motion3d_min_mps`` (and ``motion3d_walker_rel``
        times the walker's median speed over the window) with a t statistic of
        ``motion3d_min_t`` and the sign agreement ``sign_consistency`` over at least
        ``motion3d_min_frames`` frame pairs; for a region of unknown class (with
        ``motion3d_any_region``) the same on its rise alone (``motion3d_min_rise_mps``: rising
        steps are an up escalator, sinking ones a down one). Else (None, NaN)."""
        th = self.th
        if not th.history_3d and t.holds_history:
            # pairs measured on the kept frames when the class came (th.measure_history_pairs)
            # are the farthest views of the steps, where the 3D residual's error (growing with
            # depth squared) is largest: this test, which calls a region moving on its own,
            # counts the live pairs only
            t = dataclasses.replace(t, rates=t.live_rates(), evidence=None)
        if not th.motion3d or len(t.rates) < max(th.min_window_frames, th.motion3d_min_frames):
            return None, float("nan")
        s_px = th.motion_threshold_px_s  # the returned rate is scaled to pass the eq. 4 test
        # the residual's error grows with the walker's own motion (depth errors times their
        # translation): the threshold grows with their median speed over the window
        ev = _evidence(t, self.th.slip_floor_px_s)
        rel = th.motion3d_walker_rel * ev.walker_mps
        if flight is None:
            if not th.motion3d_any_region:
                return None, float("nan")
            if ev.rise_bg_test is None:
                ev.rise_bg_test = rise_test(ev.rise_bg)
            rt = ev.rise_bg_test
            if (rt.n >= th.motion3d_min_frames and abs(rt.t) >= th.motion3d_min_t
                    and abs(rt.rate_px_s) >= max(th.motion3d_min_rise_mps, rel)
                    and rt.agree >= th.sign_consistency):
                # steps rising are an up escalator, sinking a down one; with the class taken
                # from the rise, "away" (a negative rate) gives that direction
                return ("up" if rt.rate_px_s > 0 else "down"), -2.0 * s_px
            return None, float("nan")
        b = t.slope()
        if not math.isfinite(b) or slope_class(b, th) is None:
            b = 0.0  # level steps (a drop beyond), or an unmeasured incline
        mt = _incline_test(ev, b)
        if (mt.n >= th.motion3d_min_frames and abs(mt.rate_px_s) >= max(th.motion3d_min_mps, rel)
                and abs(mt.t) >= th.motion3d_min_t and mt.agree >= th.sign_consistency):
            rate = -math.copysign(2.0 * s_px, mt.rate_px_s)  # away (v > 0) = negative rate
            return travel_direction(rate, flight)[1], rate
        return None, float("nan")

    def _confirmed_3d(self, t: RegionTrack, drate: float, flight: str | None) -> bool:
        """Whether the steps' own 3D velocity along the flight relative to the static background
        (:func:`~assistant.detect.escalator.incline_velocity` of their away and rise rates; the
        region's median slope, level for a region not inclined like a flight) shows them moving
        the way the eq. 4 rate ``drate`` says (away / towards for ``flight``): at least
        ``motion3d_min_mps`` with a t statistic of ``min_t`` over at least
        ``min_window_frames`` frame pairs. Corners that only seem to move (depth noise at a
        drop edge, a fixed flight's texture) do not."""
        th = self.th
        b = t.slope()
        if not math.isfinite(b) or slope_class(b, th) is None:
            b = 0.0
        v3 = _incline_test(_evidence(t, th.slip_floor_px_s), b)
        away = travel_direction(drate, flight)[0] == "away"
        return bool(v3.n >= th.min_window_frames and abs(v3.t) >= th.min_t
                    and abs(v3.rate_px_s) >= th.motion3d_min_mps
                    and (v3.rate_px_s > 0) == away)

    def _state(self, t: RegionTrack, cand: StairCandidate | None) -> EscalatorState:
        th = self.th
        label = None
        stairs = {k: v for k, v in t.labels.items() if k in ("up", "down")}
        if stairs:
            label = max(stairs, key=stairs.__getitem__)
        flight = self._flight_of(t)
        slope = t.slope()
        n = len(t.rates)
        if n == 0:
            return EscalatorState(t.track_id, t.region, False, None, None, 0.0, float("nan"),
                                  float("nan"), 0, label, cand, flight, slope)
        ev = _evidence(t, self.th.slip_floor_px_s)
        r = ev.rate
        # Eq. 4 per frame pair, accumulated over the window as a sequential test: the mean rate
        # (KLT slips by one step period cut as outliers) must exceed the threshold with a t
        # statistic of at least th.min_t and a consistent sign; once moving, the verdict holds
        # while the mean stays above half the threshold (hysteresis).
        mt = ev.motion
        mean = mt.rate_px_s
        frac = mt.agree
        flow = ev.flow_px_s
        flow_ok = (not th.use_flow or not th.flow_veto or not math.isfinite(flow)
                   or np.sign(flow) == np.sign(mean) or abs(flow) < th.motion_threshold_px_s / 2)
        # Only flights can be escalators (the paper runs the motion test on recognised
        # staircases), and the travel direction needs the flight's class.
        sprt_sign = 0
        if t.moving:
            moving = (flight is not None and math.isfinite(mean)
                      and abs(mean) > th.motion_threshold_px_s / 2 and frac >= 0.5)
        elif th.motion_sprt:
            # Wald's sequential probability ratio test of the same rates against the noise
            # measured on the static corners of the same frame pairs (ours): strong evidence
            # decides after sprt_min_pairs pairs, weak evidence waits
            noise = np.array([x[7] if len(x) > 7 else math.nan for x in t.rates])
            sq = sprt_test(r, noise, th.sprt_rate_px_s,
                           th.sprt_sigma0_px_s, th.sprt_threshold, th.sprt_clip,
                           th.sprt_min_pairs)
            sprt_sign = sq.decision
            moving = flight is not None and sprt_sign != 0 and flow_ok
        else:
            min_t = th.min_t_walking if ev.walker_mps >= th.walking_mps else th.min_t
            thr = max(th.motion_threshold_px_s, th.motion_walker_px_s * ev.walker_mps)
            moving = (flight is not None and mt.n >= th.min_window_frames
                      and abs(mean) > thr and abs(mt.t) >= min_t
                      and frac >= th.sign_consistency and flow_ok)
        rise = ev.rise_test
        corrected_now = False
        if (th.direction_correction and t.moving and t.flight_missing and flight is not None
                and math.isfinite(mean)):
            # the class the region was found moving with rested on missing depth: direct
            # evidence seen since (its incline, a point beyond higher than a handrail)
            # revises it while it moves, and the direction with it (ours)
            new = self._direct_class(t, flight)
            if new is not None and new != flight:
                flight = new
                t.flight_moving = new
                t.flight_revised = new
                t.flight_missing = False
                corrected_now = True
        # Ours (depth-aware extension of eq. 4): the steps' own 3D velocity along the flight's
        # incline is positive evidence too; it does not vanish when they move along the line
        # of sight, where eq. 4 does (a down escalator seen from its top). A region whose
        # class is unknown (not inclined, no drop) may be called moving by its steps' rise
        # alone (th.motion3d_any_region).
        m3, rate3 = self._motion3d(t, flight)
        # the rate whose sign gives away / towards (eq. 4 or its sequential test, or the 3D
        # test's)
        drate = math.copysign(abs(mean), sprt_sign) if moving and sprt_sign else mean
        if (moving and th.motion3d_veto and m3 is not None and flight is not None
                and travel_direction(mean, flight)[1] != m3):
            # eq. 4 and the steps' own 3D velocity along the incline say opposite directions:
            # neither is trusted
            moving = False
            m3 = None
        if m3 is not None and not moving:
            moving, drate, frac = True, rate3, max(frac, th.sign_consistency)
            flight = flight if flight is not None else m3
        if moving and th.rise_check and rise.n >= th.min_window_frames \
                and abs(rise.t) >= th.rise_min_t and abs(rise.rate_px_s) >= th.rise_min_mps:
            # the steps rise (or sink) in the gravity frame: an up (down) escalator whichever
            # end it is seen from; a flight class that says otherwise is not trusted
            d = travel_direction(drate, flight)[1]
            if d is not None and d != ("up" if rise.rate_px_s > 0 else "down"):
                moving = False
        # a region the tread lines started whose class comes from level frames (a drop or
        # rail_class beyond it, not its incline) lies on the flat steps at an escalator's end,
        # which move horizontally and neither rise nor sink: its confirmation is their 3D
        # velocity along the level flight instead of their rise (th.tread_level_confirm_3d)
        level_treads = (t.from_treads and th.tread_rise_confirm and th.tread_level_confirm_3d
                        and not self._inclined_flight(t))
        confirm = ((t.from_edges and th.edge_rise_confirm)
                   or (t.from_treads and th.tread_rise_confirm and not level_treads)
                   or (t.from_inclines and th.incline_rise_confirm
                       and self._inclined_flight(t))
                   or (th.cand_rise_confirm and t.candidate_frames > 0
                       and self._inclined_flight(t)))
        if moving and not t.moving and confirm and not (
                rise.n >= th.min_window_frames and abs(rise.t) >= th.rise_min_t
                and abs(rise.rate_px_s) >= th.rise_min_mps
                and travel_direction(drate, flight)[1] == ("up" if rise.rate_px_s > 0
                                                           else "down")):
            # a region the edges started, or one the depth map's inclines started or refreshed
            # while its flight class comes from its inclines (even once a candidate joins it),
            # must also show the steps rising or sinking the way its direction says
            moving = False
        if (moving and not t.moving and ((t.from_motion and th.probe_corners > 0
                                          and th.motion_confirm_3d) or level_treads
                                         or self._hidden_fall(t, flight))
                and not self._confirmed_3d(t, drate, flight)):
            # a region its corners' motion proposed (ours), or a tread-line region on level
            # steps: its steps' own 3D velocity along the flight must agree with eq. 4
            moving = False
        if moving and not t.moving and self._history_holds(t, flight):
            moving = False
        d_now = travel_direction(drate, flight)[1] if moving else None
        if corrected_now and moving:
            t.direction_moving = d_now  # the revised direction is the one held from now on
        if moving and t.moving and t.direction_moving is not None \
                and d_now != t.direction_moving:
            # a verdict held by the hysteresis ends when its direction turns (the region slid
            # off the steps onto something else): it never becomes the opposite call
            moving = False
        if moving and not t.moving:
            t.flight_moving = flight
            t.direction_moving = d_now
            t.flight_missing = bool(th.direction_correction and self._missing_basis(t, flight))
        elif not moving:
            t.flight_moving = None
            t.direction_moving = None
            t.flight_missing = False
        t.moving = bool(moving)
        strength = 1.0 - math.exp(-abs(drate) / max(th.motion_threshold_px_s, 1e-9))
        coverage = min(1.0, n / max(th.min_window_frames, 1))
        conf = float(strength * frac * coverage) if moving else float(
            (1.0 - strength) * coverage)
        motion, direction = travel_direction(drate, flight) if moving else (None, None)
        corrected = bool(moving and t.flight_revised is not None and flight == t.flight_revised)
        if cand is not None:
            cand = dataclasses.replace(cand, moving=bool(moving), motion=direction,
                                       motion_corrected=corrected)
        return EscalatorState(t.track_id, t.region, bool(moving), direction, motion, conf, mean,
                              flow, n, label, cand, flight, slope, corrected)


def annotate(candidates: Sequence[StairCandidate], states: Sequence[EscalatorState]
             ) -> list[StairCandidate]:
    """This frame's candidates with the escalator verdict of their region (``moving``, and
    ``motion`` = travel direction "up" / "down"); candidates without a region are unchanged."""
    out = []
    for c in candidates:
        match = next((s for s in states if s.candidate is not None
                      and s.candidate.bbox_px == c.bbox_px
                      and np.array_equal(s.candidate.lines_px, c.lines_px)), None)
        out.append(match.candidate if match is not None and match.candidate is not None else c)
    return out
