"""The one place that wires the stages for a frame.

``Pipeline.process(frame)`` takes one :class:`~assistant.types.FrameBundle` and returns one
:class:`FrameResult`: everything each stage produced, how long each stage took, and a list of
warnings. Replay, record, eval and the live app all call this class; there is one pipeline.

Flow (see ``../shared/ARCHITECTURE.md``)::

    depth (given | from disparity | host BM/SGBM) -> sanitise: NaN for 0 / inf / out of range
    gravity (IMU filter, else ground plane, else the mount prior)
    edges (Harms et al. 2015, Sec. III A-C)        candidates + classifier (Munoz et al. 2016)
    odometry (pose_world_cam) -> escalator check (Munoz et al. 2016, Sec. 3.2; given the
                                 odometry's result: ego_from_odometry)
    line map (Harms et al. 2015, Sec. III D)        stair model (Harms et al. 2015, Sec. III E)
    speech policy -> announcements

Honest degradation
------------------
Every stage is optional at import time: the stages are separate modules written by separate
people, and a stage whose module is not there (or fails to build) is *absent*. An absent stage
produces no output and a warning (``"stage_absent: ..."`` once per pipeline in
:attr:`Pipeline.stage_status`, and a per-frame ``warnings`` entry naming what is missing) --
never made-up output. A stage that raises on one frame is logged with the frame index, its
output for that frame is empty and a ``"stage_failed: ..."`` warning is returned; the next
frame runs normally. Bad input data (NaN or zero depth, missing IMU samples, missing images)
never raises: it becomes a warning with a stable code before the colon:

``depth_missing``, ``depth_invalid``, ``depth_shape``, ``imu_missing``, ``gravity_prior``,
``gray_missing``, ``stage_absent``, ``stage_failed``, ``paused``, ``no_pose``,
``odometry_predicted``.

Host stereo (``stereo="sgbm"``, the historical name of "match the raw pair on the host") uses
:func:`host_stereo`: by default OpenCV's block matcher (Konolige, "Small vision systems:
hardware and implementation", ISRR 1997: SAD window, texture and uniqueness checks, left-right
check), which on the simulator has half the median depth error of SGBM and no pixel locking
(``benchmarks/bench_stereo.py``); ``method="sgbm"`` (``--stereo-method sgbm``) gives OpenCV's
semi-global matching (Hirschmueller, "Stereo Processing by Semiglobal Matching and Mutual
Information", IEEE TPAMI 30(2), 2008, Sec. 3.1-3.5: pixelwise cost, aggregation along 8 paths
with penalties P1 / P2 (eq. 12-13), disparity selection with uniqueness and left-right
consistency check (Sec. 3.3)). Depth Z = f B / d.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import cv2
import numpy as np

from assistant.sensing.stereo import BlockMatcher, SgbmMatcher, depth_from_disparity
from assistant.settings import Settings
from assistant.track.escalator_context import EscalatorContext
from assistant.track.recognition_filter import RecognitionFilter
from assistant.types import (
    Announcement,
    CameraModel,
    FrameBundle,
    GravityEstimate,
    LineSegment3D,
    StairCandidate,
    Staircase,
)

log = logging.getLogger(__name__)

MODELS_DIR = Path(__file__).resolve().parent / "models"

#: Stage name -> module that provides it (for status reports and warnings).
STAGE_MODULES: dict[str, str] = {
    "gravity": "assistant.sensing.gravity",
    "edges": "assistant.detect.edges",
    "candidates": "assistant.detect.hough",
    "classifier": "assistant.detect.classifier",
    "escalator": "assistant.track.escalator_tracker",
    "odometry": "assistant.track.odometry",
    "line_map": "assistant.track.line_map",
    "stair_model": "assistant.track.stair_model",
    "speech_policy": "assistant.speech.policy",
}


#: Runtime events the pipeline accepts (state changes or speech-only news).
RUNTIME_EVENTS = ("pause", "resume", "stop", "camera_lost", "camera_back", "frames_stopped",
                  "reset", "started", "stopping", "imu_missing", "disk_full", "record_failed",
                  "camera_failed", "mic_missing", "repeat", "status", "how_many_steps",
                  "quieter", "louder", "paused", "resumed")
#: Runtime / command names -> the speech policy's event names.
SPEECH_EVENT_NAMES = {"pause": "paused", "resume": "resumed", "stop": "stopping"}


@dataclass(frozen=True)
class FrameResult:
    """Everything the pipeline produced for one frame.

    Attributes
    ----------
    index, timestamp_ns : int
        From the input frame.
    gravity : GravityEstimate or None
        Gravity in the camera frame, or None when nothing could be estimated.
    edges : tuple of LineSegment3D
        3D stair edges in the camera frame (Harms et al. 2015).
    candidates : tuple of StairCandidate
        Image stair candidates with their classifier label / escalator motion (Munoz 2016).
    pose_world_cam : ndarray (4, 4) or None
        Camera pose from odometry; None when odometry is absent or lost.
    staircases : tuple of Staircase
        The stair model's staircases, relative to the walker now.
    announcements : tuple of Announcement
        What the speech policy decided to say on this frame.
    timings_ms : dict
        Wall time per stage in milliseconds (``"total"`` for the whole frame); sub-stage timings
        reported by a stage are prefixed with the stage name (``"edges.normals"``).
    depth_valid_fraction : float
        Fraction of depth pixels that are valid (finite, in range), 0 when there is no depth.
    warnings : tuple of str
        ``"code: message"`` strings, see the module docstring for the codes.
    """

    index: int
    timestamp_ns: int
    gravity: GravityEstimate | None
    edges: tuple[LineSegment3D, ...]
    candidates: tuple[StairCandidate, ...]
    pose_world_cam: np.ndarray | None
    staircases: tuple[Staircase, ...]
    announcements: tuple[Announcement, ...]
    timings_ms: dict[str, float]
    depth_valid_fraction: float
    warnings: tuple[str, ...]

    def warning_codes(self) -> set[str]:
        """The codes (text before the first colon) of this frame's warnings."""
        return {w.split(":", 1)[0] for w in self.warnings}


class _Done:
    """A finished job with the ``result()`` of a future (the sequential path)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def result(self) -> Any:
        return self.value


@dataclass
class _Slot:
    """One built stage: its module, its object (if stateful), and why it is absent."""

    name: str
    module: ModuleType | None = None
    obj: Any = None
    reason: str = ""
    failures: int = 0
    last_error: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def available(self) -> bool:
        return self.module is not None and not self.reason


def _import_stage(modname: str) -> tuple[ModuleType | None, str]:
    """Import a stage module; (None, reason) if it is not there or fails to import."""
    try:
        return importlib.import_module(modname), ""
    except ModuleNotFoundError as exc:
        if exc.name == modname or (exc.name and modname.startswith(exc.name + ".")):
            return None, f"{modname} is not built yet"
        return None, f"{modname} could not be imported: {exc}"
    except Exception as exc:  # noqa: BLE001 - a broken stage module must not stop the app
        log.exception("stage module %s failed to import", modname)
        return None, f"{modname} failed to import: {type(exc).__name__}: {exc}"


def _call(fn: Any, *args: Any, **kwargs: Any) -> Any:
    """Call ``fn`` passing only the keyword arguments its signature accepts.

    Stages are written in parallel; optional keyword arguments (``gyro=``, ``roll_rad=``) that a
    stage does not (yet) take are left out instead of raising TypeError.
    """
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn(*args, **kwargs)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return fn(*args, **kwargs)
    return fn(*args, **{k: v for k, v in kwargs.items() if k in params})


def nominal_gravity_cam(pitch_deg: float) -> np.ndarray:
    """Gravity (unit, pointing down) in the camera frame for a camera pitched down by
    ``pitch_deg`` with no roll: ``(0, cos(pitch), sin(pitch))`` (x right, y down, z forward)."""
    p = math.radians(pitch_deg)
    return np.array([0.0, math.cos(p), math.sin(p)], dtype=np.float64)


def roll_from_gravity(gravity_cam: np.ndarray) -> float:
    """Camera roll (radians) from gravity in the camera frame: the angle of the image-plane
    projection of gravity from the image's +v axis, positive when gravity leans toward +u."""
    g = np.asarray(gravity_cam, dtype=np.float64)
    return float(math.atan2(g[0], g[1]))


def recognition_from(candidates: list[StairCandidate] | tuple[StairCandidate, ...],
                     moving_regions: Any = ()) -> dict | None:
    """The stair model's ``recognition`` verdict from this frame's candidates.

    A candidate the escalator check found moving wins (its steps move against the static
    scene: Munoz et al. 2016, Sec. 3.2), whatever its SVM class, since the SVM often calls an
    escalator's steps "none"; otherwise the best-scoring labelled candidate. The verdict holds
    ``label`` / ``score`` and, where the escalator check ran, ``moving`` / ``motion``. None when
    no candidate is labelled or moving. A moving verdict whose direction revised the opposite
    one (``StairCandidate.motion_corrected``, ``EscalatorState.corrected``) also carries
    ``corrected`` = True.

    ``moving_regions`` are escalator-tracker states found moving on a frame where no Hough
    candidate covers them (the tracker carries a tested region along with the walker's motion):
    with no moving candidate, the most confident of them with a known direction gives the
    verdict (its ``direction`` as the label).
    """
    moving = [c for c in candidates if c.moving is True]
    if moving:
        best = max(moving, key=lambda c: c.score)
        rec = {"label": best.label, "score": float(best.score), "moving": True,
               "motion": best.motion}
        if best.motion_corrected:
            rec["corrected"] = True
        return rec
    free = [st for st in moving_regions if getattr(st, "moving", False)
            and getattr(st, "direction", None) in ("up", "down")]
    if free:
        st = max(free, key=lambda x: float(getattr(x, "confidence", 0.0)))
        rec = {"label": st.direction, "score": float(getattr(st, "confidence", 0.0)),
               "moving": True, "motion": getattr(st, "motion", None)}
        if getattr(st, "corrected", False):
            rec["corrected"] = True
        return rec
    labelled = [c for c in candidates if c.label is not None]
    if not labelled:
        return None
    best = max(labelled, key=lambda c: c.score)
    rec: dict = {"label": best.label, "score": float(best.score)}
    if best.moving is not None:
        rec["moving"] = bool(best.moving)
        rec["motion"] = best.motion
    return rec


def synthetic_floor_depth(cam: CameraModel, height_m: float, pitch_deg: float,
                          step_at_m: float | None = None, riser_m: float = 0.17) -> np.ndarray:
    """Exact depth of a flat floor seen by a level-rolled camera.

    Parameters
    ----------
    cam : CameraModel
        Pinhole intrinsics; the image is ``cam.height`` x ``cam.width``.
    height_m : float
        Camera height above the floor, metres.
    pitch_deg : float
        Downward pitch of the optical axis, degrees (no roll).
    step_at_m : float, optional
        If given, the floor is raised by ``riser_m`` from this horizontal distance on (a step
        up with its riser hidden by the depth jump).
    riser_m : float
        Height of that step, metres.

    Returns
    -------
    (H, W) float32 depth, metres; NaN above the horizon.
    """
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    ry = (v - cam.cy) / cam.fy
    g = nominal_gravity_cam(pitch_deg)
    fwd = np.array([0.0, -g[2], g[1]])  # horizontal forward in the camera frame
    rg = ry * g[1] + g[2]  # r . g with r = (rx, ry, 1); no roll, so rx does not enter
    with np.errstate(divide="ignore", invalid="ignore"):
        t = height_m / rg
        if step_at_m is not None:
            t_top = (height_m - riser_m) / rg
            horiz = t_top * (ry * fwd[1] + fwd[2])
            t = np.where(horiz >= step_at_m, t_top, t)
    z = np.where((rg > 1e-6) & (t > 0), t, np.nan)
    del u
    return z.astype(np.float32)


def sanitize_depth(depth_m: np.ndarray, min_m: float, max_m: float) -> tuple[np.ndarray, float]:
    """Depth as float32 metres with NaN for invalid pixels, and the valid fraction.

    Zero, negative, non-finite and out-of-range ``[min_m, max_m]`` values become NaN.

    Parameters
    ----------
    depth_m : ndarray (H, W)
        Depth in metres, any float or integer dtype.
    min_m, max_m : float
        Valid depth range of the rig, metres.

    Returns
    -------
    depth : ndarray (H, W) float32
    valid_fraction : float in [0, 1]
    """
    d = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(d) & (d >= min_m) & (d <= max_m)
    if not valid.all():
        d = np.where(valid, d, np.float32(np.nan)).astype(np.float32, copy=False)
    frac = float(valid.mean()) if valid.size else 0.0
    return d, frac


def host_stereo(camera: CameraModel, depth_min_m: float, method: str = "bm"
                ) -> SgbmMatcher | BlockMatcher:
    """The pipeline's host stereo matcher, searching down to the rig's nearest depth (at most
    256 disparities, speckle window 50 px / range 2 px, left-right check 1 px).

    ``method="bm"`` (default): block matching (Konolige 1997), 15x15 SAD window -- on the
    simulator's exact depth it has half SGBM's median error and no pixel locking, which keeps
    spurious step edges out of the detector (``benchmarks/bench_stereo.py``); ``"sgbm"``:
    semi-global matching (Hirschmueller 2008), 5x5 blocks, 3-way aggregation, its sub-pixel
    disparity refined by one Lucas-Kanade step over 15x15 windows
    (:func:`assistant.sensing.stereo.refine_disparity_lk`): OpenCV's pixel-locked disparity
    turns a floor into terraces that the edge detector reads as steps (on the bench walk 147
    frames with a staircase against 117 true; the extraction, line map and stair model then cost
    twice as much per frame); refined, 91 frames, and the stages after it need a quarter less
    CPU per frame (stereo and pipeline together 11 % less).
    """
    if method == "bm":
        return BlockMatcher(camera, min_depth_m=max(depth_min_m, 0.1), block_size=15,
                            uniqueness=10, texture_threshold=10, speckle_window=50,
                            speckle_range=2, max_disparities=256)
    if method == "sgbm":
        return SgbmMatcher(camera, min_depth_m=max(depth_min_m, 0.1), block_size=5,
                           uniqueness=10, speckle_window=50, speckle_range=2,
                           mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY, max_disparities=256,
                           refine_window=15, refine_iterations=1)
    raise ValueError(f"host_stereo: method must be 'bm' or 'sgbm', got {method!r}")


class Pipeline:
    """All stages for one frame, each timed, with honest degradation (see module docstring).

    Parameters
    ----------
    settings : Settings
        Rig, user and thresholds.
    stereo : {"auto", "given", "sgbm"}
        Where depth comes from: ``"given"`` uses ``frame.depth_m`` or ``frame.disparity_px``;
        ``"sgbm"`` always matches ``frame.left`` / ``frame.right`` on the host; ``"auto"`` uses
        the given depth and falls back to host matching when only a stereo pair is present.
    classifier_path : path, optional
        Up/down/none SVM model (JSON / NPZ). Default: the classifier module's
        ``DEFAULT_MODEL_PATH``.
    parallel : bool
        Run the edge branch in a worker thread beside the image branch and odometry (same
        results, shorter frame time on two or more cores).
    """

    def __init__(self, settings: Settings, *, stereo: Literal["auto", "given", "sgbm"] = "auto",
                 classifier_path: str | Path | None = None, parallel: bool = True) -> None:
        self.settings = settings
        self.parallel = parallel
        self._pool: Any = None
        self.rig = settings.rig
        self.camera = settings.rig.camera
        self.th = settings.thresholds
        self.stereo_mode = stereo
        self._classifier_path = classifier_path
        self._host_stereo: SgbmMatcher | None = None
        self.paused = False
        self._camera_warned: tuple[int, int] | None = None
        self._last_gravity: GravityEstimate | None = None
        self._last_result: FrameResult | None = None
        self._prior = nominal_gravity_cam(self.rig.mount.pitch_deg)
        self.slots: dict[str, _Slot] = {}
        self._escalator_context = EscalatorContext(self.th.escalator_context)
        self._recognition_filter = self._new_recognition_filter()
        # the previous frame's stair edges, for the escalator check (it runs beside this
        # frame's edge job; edge_candidates.edge_regions)
        self._prev_edges: tuple[LineSegment3D, ...] = ()
        self._build()

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        """(Re)build every stage object; stateful stages start empty."""
        for name, modname in STAGE_MODULES.items():
            mod, reason = _import_stage(modname)
            slot = _Slot(name, mod, reason=reason)
            if mod is not None:
                try:
                    self._construct(slot)
                except Exception as exc:  # noqa: BLE001 - report, run without the stage
                    log.exception("stage %s could not be built", name)
                    slot.reason = f"{modname} could not be built: {type(exc).__name__}: {exc}"
            self.slots[name] = slot
            if slot.reason:
                log.warning("pipeline: stage %s absent: %s", name, slot.reason)

    def _need(self, slot: _Slot, attr: str) -> Any:
        obj = getattr(slot.module, attr, None)
        if obj is None:
            raise AttributeError(f"{STAGE_MODULES[slot.name]} has no {attr!r} yet")
        return obj

    def _construct(self, slot: _Slot) -> None:
        th, cam, rig = self.th, self.camera, self.rig
        name = slot.name
        if name == "gravity":
            imu_cls = getattr(slot.module, "ImuGravityFilter", None)
            gp_cls = getattr(slot.module, "GroundPlaneGravity", None)
            if imu_cls is None and gp_cls is None:
                raise AttributeError("assistant.sensing.gravity has neither ImuGravityFilter "
                                     "nor GroundPlaneGravity yet")
            slot.extra["imu"] = (_call(imu_cls, rig.R_cam_imu, th.gravity, camera=cam)
                                 if imu_cls else None)
            slot.extra["ground"] = (_call(gp_cls, cam, th.gravity, self._prior, prior=self._prior)
                                    if gp_cls else None)
        elif name == "edges":
            slot.obj = self._need(slot, "detect_edges")
        elif name == "candidates":
            slot.obj = self._need(slot, "find_candidates")
        elif name == "classifier":
            cls = self._need(slot, "StairClassifier")
            path = self._classifier_file(slot)
            if path is None:
                raise FileNotFoundError(
                    f"no classifier model in {MODELS_DIR} (stair_classifier.json / .npz); "
                    "train one with `assistant classifier train`")
            slot.obj = cls.load(path)
        elif name == "escalator":
            cls = self._need(slot, "EscalatorTracker")
            slot.obj = _call(cls, th.escalator, cam, fps=rig.fps, candidate_th=th.candidates)
        elif name == "odometry":
            cls = self._need(slot, "VisualOdometry")
            slot.obj = cls(cam, th.odometry)
        elif name == "line_map":
            cls = self._need(slot, "LineMap")
            slot.obj = cls(th.line_map, cam)
        elif name == "stair_model":
            cls = self._need(slot, "StairModel")
            slot.obj = cls(th.stair_model, cam)
        elif name == "speech_policy":
            cls = self._need(slot, "SpeechPolicy")
            self._need(slot, "WorldState")
            slot.obj = cls(self.settings.user, th.speech)

    def _classifier_file(self, slot: _Slot) -> Path | None:
        if self._classifier_path is not None:
            return Path(self._classifier_path)
        default = getattr(slot.module, "DEFAULT_MODEL_PATH", None)
        if default is not None and Path(default).exists():
            return Path(default)
        for ext in ("json", "npz"):
            p = MODELS_DIR / f"stair_classifier.{ext}"
            if p.exists():
                return p
        return None

    def reset_tracking(self) -> None:
        """Forget all tracking state (after a camera outage or a pause: the pose chain broke)."""
        for name in ("odometry", "line_map", "stair_model", "escalator"):
            slot = self.slots[name]
            if slot.module is not None and not slot.reason:
                try:
                    self._construct(slot)
                except Exception as exc:  # noqa: BLE001
                    slot.reason = f"could not be rebuilt: {type(exc).__name__}: {exc}"
        gslot = self.slots["gravity"]
        if gslot.available:
            try:
                self._construct(gslot)
            except Exception as exc:  # noqa: BLE001
                gslot.reason = f"could not be rebuilt: {type(exc).__name__}: {exc}"
        self._last_gravity = None
        self._escalator_context = EscalatorContext(self.th.escalator_context)
        self._recognition_filter = self._new_recognition_filter()
        self._prev_edges = ()

    def _new_recognition_filter(self) -> RecognitionFilter | None:
        """The temporal filter of the SVM class over the stream (None when disabled)."""
        th = self.th.recognition_filter
        return RecognitionFilter(th) if th.enabled else None

    def warm_up(self) -> float:
        """Run every stage once on a synthetic frame, then forget it; returns seconds taken.

        The edge detector's numba kernels compile (or load from their on-disk cache) on the
        first call, holding the GIL for up to tens of seconds on a fresh machine; done inside
        the live loop, that first frame would stall capture and the watchdog would report a
        camera fault. The synthetic frame is a floor at the mount's height and pitch with a
        0.17 m rise 2.5 m ahead (so every kernel, drops included, has work) and a textured
        image. Tracking and announcement state are rebuilt afterwards, so nothing of the
        synthetic frame reaches the walker.
        """
        t0 = time.perf_counter()
        cam = self.camera
        depth = synthetic_floor_depth(cam, self.rig.mount.height_m, self.rig.mount.pitch_deg,
                                      step_at_m=2.5)
        depth[depth > self.rig.depth_max_m] = np.nan
        gray = np.random.default_rng(0).integers(0, 256, (cam.height, cam.width),
                                                 dtype=np.uint8)
        was_paused = self.paused
        self.paused = False
        try:
            for i in range(2):  # the second frame exercises odometry's tracking path
                self.process(FrameBundle(index=-2 + i, timestamp_ns=i * 66_666_667,
                                         depth_m=depth, left=gray))
        finally:
            self.paused = was_paused
            self.reset_tracking()
            sp = self.slots["speech_policy"]
            if sp.available:
                self._construct(sp)
            self._last_result = None
        return time.perf_counter() - t0

    @property
    def stage_status(self) -> dict[str, str]:
        """Stage name -> ``"ok"`` or why it is absent."""
        return {n: ("ok" if s.available else s.reason) for n, s in self.slots.items()}

    # ------------------------------------------------------------------ control
    def pause(self) -> None:
        """Stop detecting and announcing (voice command "pause")."""
        self.paused = True

    def resume(self) -> None:
        """Detect again; tracking restarts from scratch because frames were skipped."""
        if self.paused:
            self.reset_tracking()
        self.paused = False

    def handle_event(self, name: str, timestamp_ns: int | None = None
                     ) -> tuple[Announcement, ...] | None:
        """React to a runtime event or a user command, and let the speech policy answer it.

        State: ``pause`` / ``resume`` stop and restart detection (tracking restarts on resume);
        ``camera_lost``, ``camera_back``, ``frames_stopped`` and ``reset`` forget the tracking
        state (the pose chain broke). Speech: the event is handed to the speech policy as a
        :class:`~assistant.speech.policy.WorldState` event (``pause`` -> ``paused``, ``resume``
        -> ``resumed``, ``stop`` -> ``stopping``; ``camera_lost``, ``imu_missing``, ``repeat``,
        ``status``, ``how_many_steps``, ``quieter``, ``louder``, ... as they are).

        Returns the policy's announcements (possibly empty: rate-limited, paused), or None when
        no policy handled the event (absent, or an event it does not know) -- the caller then
        says it in its own words. Names neither the pipeline nor the runtime know raise
        ValueError (a programming error, not bad data).
        """
        if name == "pause":
            self.pause()
        elif name == "resume":
            self.resume()
        elif name in ("camera_lost", "camera_back", "reset", "frames_stopped"):
            self.reset_tracking()
        elif name not in RUNTIME_EVENTS and name not in self._policy_events():
            raise ValueError(f"Pipeline.handle_event: unknown event {name!r}; use one of "
                             f"{sorted(set(RUNTIME_EVENTS) | self._policy_events())}")
        ev = SPEECH_EVENT_NAMES.get(name, name)
        slot = self.slots["speech_policy"]
        if not slot.available or ev not in self._policy_events():
            return None
        last = self._last_result
        ts = timestamp_ns if timestamp_ns is not None else (
            last.timestamp_ns if last is not None else time.monotonic_ns())
        ws_cls = slot.module.WorldState  # type: ignore[union-attr]
        offered = dict(timestamp_ns=int(ts), staircases=last.staircases if last else (),
                       paused=self.paused, events=(ev,),
                       depth_valid_fraction=last.depth_valid_fraction if last else 1.0)
        names = {f.name for f in dataclasses.fields(ws_cls)}
        try:
            return tuple(slot.obj.decide(ws_cls(**{k: v for k, v in offered.items()
                                                   if k in names})) or ())
        except Exception:  # noqa: BLE001 - the runtime says it itself instead
            log.exception("speech policy failed on event %s", ev)
            return None

    def _policy_events(self) -> set[str]:
        mod = self.slots["speech_policy"].module
        if mod is None:
            return set()
        return set(getattr(mod, "SYSTEM_EVENTS", ())) | set(getattr(mod, "COMMAND_EVENTS", ()))

    @property
    def last_result(self) -> FrameResult | None:
        return self._last_result

    # ------------------------------------------------------------------ processing
    def _run(self, name: str, timings: dict[str, float], warnings: list[str], frame_index: int,
             fn: Any, *args: Any, **kwargs: Any) -> Any:
        """Run one stage, time it, and turn an exception into a logged warning."""
        slot = self.slots.get(name)
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the run
            msg = f"{type(exc).__name__}: {exc}"
            if slot is not None:
                slot.failures += 1
                if msg != slot.last_error:
                    log.exception("stage %s failed on frame %d", name, frame_index)
                slot.last_error = msg
            warnings.append(f"stage_failed: {name} failed on frame {frame_index}: {msg}")
            return None
        finally:
            timings[name] = timings.get(name, 0.0) + (time.perf_counter() - t0) * 1e3

    def _camera_for(self, shape: tuple[int, ...], warnings: list[str]) -> CameraModel:
        h, w = int(shape[0]), int(shape[1])
        cam = self.camera
        if (w, h) == (cam.width, cam.height):
            return cam
        warnings.append(f"depth_shape: frame is {w}x{h} but the rig camera is "
                        f"{cam.width}x{cam.height}; intrinsics scaled to the frame")
        return cam.scaled(w, h)

    def _depth(self, frame: FrameBundle, timings: dict[str, float], warnings: list[str]
               ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(depth_m, disparity_px) for the frame, depth sanitised; None when impossible."""
        disp = frame.disparity_px
        depth = None
        want_sgbm = self.stereo_mode == "sgbm" or (
            self.stereo_mode == "auto" and frame.depth_m is None and disp is None)
        if want_sgbm:
            if frame.left is None or frame.right is None:
                if self.stereo_mode == "sgbm":
                    warnings.append(f"depth_missing: frame {frame.index} has no stereo pair for "
                                    "host matching")
            else:
                t0 = time.perf_counter()
                try:
                    if self._host_stereo is None:
                        self._host_stereo = host_stereo(self.camera, self.rig.depth_min_m)
                    disp = self._host_stereo.disparity(frame.left, frame.right)
                except Exception as exc:  # noqa: BLE001
                    log.exception("host stereo failed on frame %d", frame.index)
                    warnings.append(f"stage_failed: stereo failed on frame {frame.index}: "
                                    f"{type(exc).__name__}: {exc}")
                    disp = None
                timings["stereo"] = (time.perf_counter() - t0) * 1e3
        if self.stereo_mode != "sgbm" and frame.depth_m is not None:
            depth = frame.depth_m
        elif disp is not None:
            if self.camera.baseline_m <= 0:
                warnings.append("depth_missing: disparity given but the rig has no baseline")
            else:
                depth = depth_from_disparity(disp, self.camera)
        if depth is None:
            warnings.append(f"depth_missing: frame {frame.index} has no depth, disparity or "
                            "stereo pair")
            return None, None
        if depth.ndim != 2:
            warnings.append(f"depth_missing: frame {frame.index} depth has shape {depth.shape}, "
                            "expected H x W")
            return None, None
        if disp is not None:
            disp = np.asarray(disp, dtype=np.float32)
            if disp.shape != depth.shape:
                disp = None
        return depth, disp

    def process(self, frame: FrameBundle) -> FrameResult:
        """Run every stage on one frame; never raises for bad input data (see module doc)."""
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        warnings: list[str] = []
        idx, ts = int(frame.index), int(frame.timestamp_ns)
        empty: dict[str, Any] = dict(gravity=None, edges=(), candidates=(), pose_world_cam=None,
                                     staircases=(), announcements=())

        def finish(valid: float, **out: Any) -> FrameResult:
            timings["total"] = (time.perf_counter() - t_start) * 1e3
            vals = {**empty, **out}
            res = FrameResult(index=idx, timestamp_ns=ts, timings_ms=timings,
                              depth_valid_fraction=valid, warnings=tuple(warnings), **vals)
            self._last_result = res
            return res

        if self.paused:
            warnings.append("paused: detection is paused (say 'resume')")
            return finish(0.0)

        # ---- depth
        t0 = time.perf_counter()
        depth_raw, disp = self._depth(frame, timings, warnings)
        depth, valid = None, 0.0
        cam = self.camera
        if depth_raw is not None:
            cam = self._camera_for(depth_raw.shape, warnings)
            depth, valid = sanitize_depth(depth_raw, self.rig.depth_min_m, self.rig.depth_max_m)
            if valid == 0.0:
                warnings.append(f"depth_invalid: frame {idx} has no valid depth pixel")
                depth = None
            elif 1.0 - valid > self.th.speech.invalid_depth_fraction:
                warnings.append(f"depth_invalid: only {valid:.0%} of frame {idx} has valid depth")
        timings["depth"] = (time.perf_counter() - t0) * 1e3 - timings.get("stereo", 0.0)

        gray = frame.left
        if gray is not None and (gray.ndim != 2 or gray.dtype != np.uint8):
            gray = np.asarray(gray)
            if gray.ndim == 3:
                gray = gray[..., :3].mean(axis=2)
            gray = np.clip(gray, 0, 255).astype(np.uint8)
        if gray is None:
            warnings.append(f"gray_missing: frame {idx} has no left image; image stages skipped")

        # ---- gravity
        gravity = self._gravity(frame, depth, cam, timings, warnings)

        # ---- detect. The edge branch (depth only) runs in a worker thread while this thread
        # runs the image branch (candidates, classifier, escalator) and odometry: numpy and
        # OpenCV release the GIL, so on two cores the two overlap.
        es = self.slots["edges"]
        edge_job = None
        if not es.available:
            warnings.append(f"stage_absent: edges ({es.reason})")
        elif depth is not None and gravity is not None:
            args = (depth, gravity, cam, disp, idx)
            if self.parallel:
                if self._pool is None:
                    from concurrent.futures import ThreadPoolExecutor

                    self._pool = ThreadPoolExecutor(max_workers=1,
                                                    thread_name_prefix="pipeline-edges")
                edge_job = self._pool.submit(self._edges_branch, *args)
            else:
                edge_job = _Done(self._edges_branch(*args))

        candidates: list[StairCandidate] = []
        cs = self.slots["candidates"]
        if not cs.available:
            warnings.append(f"stage_absent: candidates ({cs.reason})")
        elif gray is not None and depth is not None:
            roll = roll_from_gravity(gravity.gravity_cam) if gravity is not None else 0.0
            got = self._run("candidates", timings, warnings, idx, _call, cs.obj, gray, depth, cam,
                            self.th.candidates, roll_rad=roll)
            candidates = list(got or [])
        cl = self.slots["classifier"]
        if candidates:
            if not cl.available:
                warnings.append(f"stage_absent: classifier ({cl.reason}); candidates unlabelled")
            else:
                got = self._run("classifier", timings, warnings, idx, self._classify, candidates,
                                cam, None if gravity is None else gravity.gravity_cam)
                if got is not None:
                    candidates = got
        # ---- odometry (before the escalator check: with ego_from_odometry the tracker takes
        # the walker's motion from it instead of fitting its own on the same image)
        pose = None
        odo_result = None
        od = self.slots["odometry"]
        if not od.available:
            warnings.append(f"stage_absent: odometry ({od.reason})")
        elif gray is not None and depth is not None:
            # the gravity's quality sets how hard roll and pitch are held to it (issue 6)
            r = self._run("odometry", timings, warnings, idx, _call, od.obj.update, gray, depth,
                          ts, imu=tuple(frame.imu), R_cam_imu=self.rig.R_cam_imu,
                          gravity_cam=None if gravity is None else gravity.gravity_cam,
                          gravity_quality=None if gravity is None else gravity.quality)
            if r is not None and getattr(r, "ok", True) is False:
                warnings.append(f"odometry_predicted: frame {idx} pose predicted, not measured "
                                f"({getattr(r, 'reason', '')})")
            # an OdometryResult (the stage is imported at run time: duck-typed here)
            odo_result = r if hasattr(r, "T_world_cam") and hasattr(r, "ok") else None
            if r is not None:
                pose = getattr(r, "T_world_cam", getattr(r, "pose_world_cam", r))
                if pose is not None:
                    pose = np.asarray(pose, dtype=np.float64)
                    if pose.shape != (4, 4) or not np.isfinite(pose).all():
                        warnings.append(f"no_pose: odometry returned no usable pose on frame {idx}")
                        pose = None
        esc = self.slots["escalator"]
        free_moving: list[Any] = []
        if not esc.available:
            if candidates:
                warnings.append(f"stage_absent: escalator ({esc.reason})")
        elif gray is not None:
            gyro_cam = (np.asarray([s.gyro_radps for s in frame.imu], dtype=np.float64)
                        @ self.rig.R_cam_imu.T) if frame.imu else None
            roll = roll_from_gravity(gravity.gravity_cam) if gravity is not None else 0.0
            states = self._run("escalator", timings, warnings, idx, _call, esc.obj.update,
                               gray, candidates, ts, gyro_cam, roll_rad=roll, depth_m=depth,
                               gravity_cam=None if gravity is None else gravity.gravity_cam,
                               edge_segments=self._prev_edges, odometry=odo_result)
            if states:
                moved = {tuple(st.candidate.bbox_px): st.candidate for st in states
                         if getattr(st, "candidate", None) is not None}
                candidates = [moved.get(tuple(c.bbox_px), c) for c in candidates]
                free_moving = [st for st in states if getattr(st, "moving", False)
                               and getattr(st, "candidate", None) is None]

        edges: tuple[LineSegment3D, ...] = ()
        if edge_job is not None:
            edges, e_timings, e_warnings = edge_job.result()
            timings.update(e_timings)
            warnings.extend(e_warnings)
        self._prev_edges = edges
        staircases: tuple[Staircase, ...] = ()
        lm, sm = self.slots["line_map"], self.slots["stair_model"]
        if not lm.available:
            warnings.append(f"stage_absent: line_map ({lm.reason})")
        if not sm.available:
            warnings.append(f"stage_absent: stair_model ({sm.reason})")
        if pose is None and od.available and depth is not None:
            warnings.append(f"no_pose: no camera pose on frame {idx}; tracks not updated")
        recognition = recognition_from(candidates, free_moving)
        if self._recognition_filter is not None:
            # the SVM class filtered over the frame stream (track/recognition_filter.py)
            recognition = self._recognition_filter.verdict(recognition, candidates, ts)
        tracks = None
        if lm.available and pose is not None:
            tracks = self._run("line_map", timings, warnings, idx, _call, lm.obj.update, edges,
                               pose, idx)
            if tracks is None:
                tracks = getattr(lm.obj, "tracks", None)
        if sm.available and pose is not None and tracks is not None:
            got = self._run("stair_model", timings, warnings, idx, _call, sm.obj.update,
                            tracks, pose, recognition=recognition,
                            timestamp_ns=ts,
                            floor_z=float(pose[2, 3]) - float(self.rig.mount.height_m))
            if got is not None:
                staircases = tuple(getattr(got, "staircases", got))
        if staircases:
            # a recognised escalator's footprint stays an escalator (boarding, riding)
            staircases = self._run("escalator_context", timings, warnings, idx,
                                   self._escalator_context.update, staircases, pose, ts
                                   ) or staircases

        # ---- speech policy
        announcements: tuple[Announcement, ...] = ()
        sp = self.slots["speech_policy"]
        if not sp.available:
            warnings.append(f"stage_absent: speech_policy ({sp.reason})")
        else:
            got = self._run("speech_policy", timings, warnings, idx, self._decide, ts,
                            staircases, candidates, valid, gravity, pose)
            if got is not None:
                announcements = tuple(got)

        return finish(valid, gravity=gravity, edges=edges, candidates=tuple(candidates),
                      pose_world_cam=pose, staircases=staircases, announcements=announcements)

    def _edges_branch(self, depth: np.ndarray, gravity: GravityEstimate, cam: CameraModel,
                      disp: np.ndarray | None, idx: int
                      ) -> tuple[tuple[LineSegment3D, ...], dict[str, float], list[str]]:
        """Edge detection (Harms et al. 2015, Sec. III A-C) with its own timings and warnings
        (it may run in the worker thread)."""
        timings: dict[str, float] = {}
        warnings: list[str] = []
        er = self._run("edges", timings, warnings, idx, _call, self.slots["edges"].obj, depth,
                       gravity.gravity_cam, cam, self.th.edges, disparity_px=disp,
                       floor_height_m=getattr(gravity, "height_m", None))
        edges: tuple[LineSegment3D, ...] = ()
        if er is not None:
            edges = tuple(getattr(er, "segments", er))
            for k, v in (getattr(er, "timings_ms", None) or {}).items():
                timings[f"edges.{k}"] = float(v)
        return edges, timings, warnings

    def close(self) -> None:
        """Stop the worker thread (also done at interpreter exit)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def _gravity(self, frame: FrameBundle, depth: np.ndarray | None, cam: CameraModel,
                 timings: dict[str, float], warnings: list[str]) -> GravityEstimate | None:
        slot = self.slots["gravity"]
        idx = frame.index
        est: GravityEstimate | None = None
        if not frame.imu and self.rig.has_imu:
            warnings.append(f"imu_missing: no IMU samples for frame {idx}; gravity from the "
                            "ground plane")
        if not slot.available:
            warnings.append(f"stage_absent: gravity ({slot.reason})")
        else:
            imu_f, ground = slot.extra.get("imu"), slot.extra.get("ground")
            if imu_f is not None and frame.imu:
                # the depth lets the filter correct its slow pitch drift from the floor plane
                est = self._run("gravity", timings, warnings, idx, _call, imu_f.update,
                                list(frame.imu), depth_m=depth, camera=cam)
            if est is None and ground is not None and depth is not None:
                est = self._run("gravity", timings, warnings, idx, _call, ground.update, depth,
                                prior=self._last_gravity.gravity_cam if self._last_gravity
                                else self._prior)
        if est is not None and est.source == "prior":
            warnings.append(f"gravity_prior: frame {idx}: no new gravity measurement "
                            f"(IMU or floor); previous estimate kept (quality {est.quality:.2f})")
        if est is not None:
            g = np.asarray(est.gravity_cam, dtype=np.float64)
            n = float(np.linalg.norm(g)) if g.shape == (3,) else 0.0
            if not (n > 0 and np.isfinite(g).all()):
                warnings.append(f"stage_failed: gravity returned an invalid vector on frame {idx}")
                est = None
        if est is None:
            if self._last_gravity is not None:
                return self._last_gravity
            warnings.append(f"gravity_prior: no gravity estimate on frame {idx}; using the "
                            f"mount's nominal pitch ({self.rig.mount.pitch_deg:.0f} deg)")
            return GravityEstimate(self._prior.copy(), 0.1, "prior")
        self._last_gravity = est
        return est

    def _classify(self, candidates: list[StairCandidate], camera: CameraModel,
                  gravity_cam: np.ndarray | None) -> list[StairCandidate]:
        clf = self.slots["classifier"].obj
        out: list[StairCandidate] = []
        for c in candidates:
            r = _call(clf.classify, c, camera, gravity_cam)
            if isinstance(r, StairCandidate):
                out.append(r)
            elif isinstance(r, tuple) and len(r) == 2:
                out.append(dataclasses.replace(c, label=str(r[0]), score=float(r[1])))
            else:
                raise TypeError(f"classifier returned {type(r).__name__}, expected a "
                                "StairCandidate or (label, score)")
        return out

    def _decide(self, ts: int, staircases: tuple[Staircase, ...],
                candidates: list[StairCandidate], valid: float,
                gravity: GravityEstimate | None, pose: np.ndarray | None) -> list[Announcement]:
        slot = self.slots["speech_policy"]
        ws_cls = slot.module.WorldState  # type: ignore[union-attr]
        offered = dict(timestamp_ns=ts, staircases=staircases, candidates=tuple(candidates),
                       depth_valid_fraction=valid, gravity=gravity, pose_world_cam=pose,
                       paused=self.paused)
        names = {f.name for f in dataclasses.fields(ws_cls)} if dataclasses.is_dataclass(
            ws_cls) else set(offered)
        ws = ws_cls(**{k: v for k, v in offered.items() if k in names})
        return list(slot.obj.decide(ws) or [])
