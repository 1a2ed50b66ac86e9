"""Core types shared by every stage: small frozen dataclasses with units in their names.

Conventions (used everywhere in the package)
--------------------------------------------
- Camera frame ("camera", optical): x right, y down, z forward, metres.
- World frame ("world"): gravity aligned, x and y horizontal, **z up**, metres. Gravity in the
  world frame is ``(0, 0, -1)``. The walker's initial heading is +y in simulated walks.
- Poses are 4x4 homogeneous matrices ``T_world_cam`` (maps camera-frame points to the world).
- Images are H x W, row-major. Depth is float32 metres with NaN for invalid pixels inside the
  pipeline (0 / inf / NaN are converted at the edges). Gray images are uint8.
- Time is integer nanoseconds on one clock (``timestamp_ns``).
- Angles are radians internally; degrees only in profiles, speech and reports (``*_deg``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

EdgeKind = Literal["convex", "concave", "drop"]
FrameName = Literal["camera", "world"]
StairDirection = Literal["up", "down"]
StairKind = Literal["fixed", "escalator_up", "escalator_down"]
SceneLabel = Literal["up", "down", "escalator_up", "escalator_down", "none"]
SCENE_LABELS: tuple[str, ...] = ("up", "down", "escalator_up", "escalator_down", "none")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole model of the rectified (left) camera.

    Attributes
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels.
    width, height : int
        Image size in pixels.
    baseline_m : float
        Stereo baseline in metres (0 for a camera without a stereo partner).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    baseline_m: float = 0.0

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - textbook name
        """3x3 intrinsic matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera resampled to another image size."""
        sx, sy = width / self.width, height / self.height
        return CameraModel(
            self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height, self.baseline_m
        )


@dataclass(frozen=True)
class Mount:
    """How the camera is worn.

    Attributes
    ----------
    kind : {"helmet", "chest"}
    height_m : float
        Nominal camera height above the ground while standing, metres.
    pitch_deg : float
        Nominal downward pitch of the optical axis below horizontal, degrees (positive = down).
    """

    kind: Literal["helmet", "chest"]
    height_m: float
    pitch_deg: float


@dataclass(frozen=True)
class Rig:
    """A camera rig: the rectified left camera, its mount, IMU extrinsics and depth range.

    ``imu_to_cam`` is the 3x3 rotation R_cam_imu (row-major tuple of 9 floats) that maps vectors in
    the IMU frame into the camera frame.
    """

    name: str
    camera: CameraModel
    mount: Mount
    imu_to_cam: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    depth_min_m: float = 0.2
    depth_max_m: float = 10.0
    has_rgb: bool = False
    has_imu: bool = False
    imu_rate_hz: float = 200.0
    fps: float = 15.0
    assumed: bool = False
    notes: str = ""

    @property
    def R_cam_imu(self) -> np.ndarray:  # noqa: N802 - textbook name
        return np.asarray(self.imu_to_cam, dtype=np.float64).reshape(3, 3)


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading in the IMU frame.

    ``accel_mps2`` is specific force (reads +9.81 m/s^2 *upwards* at rest), ``gyro_radps`` the
    angular rate, both 3-tuples in the IMU frame.
    """

    timestamp_ns: int
    accel_mps2: tuple[float, float, float]
    gyro_radps: tuple[float, float, float]


@dataclass(frozen=True)
class FrameBundle:
    """Everything the sensor delivered for one frame.

    ``depth_m`` is float32 H x W metres (NaN = invalid) or None; ``disparity_px`` float32 pixels
    (NaN = invalid) or None; ``left`` / ``right`` uint8 rectified gray; ``rgb`` uint8 H x W x 3
    (RGB order) or None; ``imu`` the IMU samples since the previous frame, oldest first.
    """

    index: int
    timestamp_ns: int
    depth_m: np.ndarray | None = None
    disparity_px: np.ndarray | None = None
    left: np.ndarray | None = None
    right: np.ndarray | None = None
    rgb: np.ndarray | None = None
    imu: tuple[ImuSample, ...] = ()


@dataclass(frozen=True)
class GravityEstimate:
    """Unit gravity direction (pointing down) in the camera frame and how much to trust it.

    ``quality`` is in [0, 1]; ``source`` says where it came from.
    """

    gravity_cam: np.ndarray
    quality: float
    source: Literal["imu", "ground_plane", "prior"]


@dataclass(frozen=True)
class LineSegment3D:
    """A stair edge as a 3D line segment.

    Attributes
    ----------
    p0, p1 : ndarray, shape (3,)
        End points in metres, in ``frame``.
    kind : {"convex", "concave", "drop"}
        convex = nosing (in the image: vertical riser below, flat tread above, for an ascending
        flight seen from the front), concave = inner corner where a tread meets the next riser
        (flat below, vertical above), drop = depth discontinuity where the floor
        ends (the top edge of a descending flight, risers hidden).
    frame : {"camera", "world"}
    support : int
        Number of pixels (or detections, for tracks) supporting the segment.
    residual : float
        RMS fit residual (pixels for image fits, metres for 3D fits).
    height_m : float or None
        Height above the floor in the gravity frame, where known.
    uv0, uv1 : tuple or None
        Image end points in pixels (u, v), where the segment came from an image.
    drop_height_m : float or None
        For ``kind == "drop"``: how far (m, > 0) the surface beyond the edge lies below its
        near side, the median over the segment; None where unknown (the far side unseen) and
        for the other kinds.
    """

    p0: np.ndarray
    p1: np.ndarray
    kind: EdgeKind
    frame: FrameName = "camera"
    support: int = 0
    residual: float = 0.0
    height_m: float | None = None
    uv0: tuple[float, float] | None = None
    uv1: tuple[float, float] | None = None
    drop_height_m: float | None = None

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.asarray(self.p1) - np.asarray(self.p0)))

    @property
    def midpoint(self) -> np.ndarray:
        return (np.asarray(self.p0, dtype=np.float64) + np.asarray(self.p1, dtype=np.float64)) / 2.0

    @property
    def direction(self) -> np.ndarray:
        d = np.asarray(self.p1, dtype=np.float64) - np.asarray(self.p0, dtype=np.float64)
        n = np.linalg.norm(d)
        return d / n if n > 0 else d


@dataclass(frozen=True)
class StairCandidate:
    """An image region that may be a staircase (Munoz et al. 2016, Sec. 3.1).

    ``lines_px`` is (N, 4) float (u0, v0, u1, v1) of the parallel step lines; ``midline_px`` the
    (u0, v0, u1, v1) vertical line through their midpoints; ``profile_m`` the depth (metres, NaN
    invalid) sampled along it, top first; ``bbox_px`` (u_min, v_min, u_max, v_max).
    ``label`` is set by the classifier ("up" | "down" | "none"), with ``score`` in [0, 1];
    ``class_probs`` its calibrated posterior over ("up", "down", "none") (for the temporal
    filter, assistant/track/recognition_filter.py).
    ``moving`` / ``motion`` are the escalator check's verdict (travel direction "up" / "down");
    ``motion_corrected`` is True when that direction revised the opposite one the check gave
    the same steps before (``EscalatorState.corrected``).
    """

    lines_px: np.ndarray
    midline_px: tuple[float, float, float, float]
    bbox_px: tuple[int, int, int, int]
    profile_m: np.ndarray
    label: str | None = None
    score: float = 0.0
    moving: bool | None = None
    motion: str | None = None
    class_probs: tuple[float, ...] | None = None
    motion_corrected: bool = False


@dataclass(frozen=True)
class Step:
    """One step of a staircase: riser height, tread depth, width and its edge in the world."""

    riser_m: float
    tread_m: float
    width_m: float
    edge_world: LineSegment3D


@dataclass(frozen=True)
class Staircase:
    """A staircase as the stair model sees it, relative to the walker now.

    ``first_step_distance_m`` is the horizontal distance from the camera to the first step edge,
    ``bearing_deg`` the horizontal angle to its centre (positive = right), ``approach_deg`` the
    angle between the walking direction and the stair axis, ``steps_ahead`` how many steps are
    still to climb / descend. ``confidence`` in [0, 1].
    """

    id: int
    steps: tuple[Step, ...]
    direction: StairDirection
    kind: StairKind
    first_step_distance_m: float
    bearing_deg: float
    approach_deg: float
    steps_ahead: int
    confidence: float
    riser_m: float = float("nan")
    tread_m: float = float("nan")
    width_m: float = float("nan")
    pitch_deg: float = float("nan")
    on_stairs: bool = False
    flight: int = 0
    # added by the stair model (issue 6): per-estimate confidences in [0, 1] (keys "count",
    # "riser", "tread", "width", "pitch", "distance", "direction", "kind", "steps_ahead"), the
    # first step's edge centre and the unit horizontal walking axis into the flight (world frame),
    # the line-track ids of its nosings, and the recognition verdict attached to it.
    confidences: dict[str, float] = field(default_factory=dict)
    first_step_world: np.ndarray | None = None
    axis_world: np.ndarray | None = None
    track_ids: tuple[int, ...] = ()
    recognition: dict | None = None
    # added by the stair model (issue 6, session 5): True when both ends of the flight have
    # been seen -- beyond its first and its last nosing the place of one more step was in the
    # camera's view on enough frames with no edge there -- so ``n_steps`` is the whole count;
    # False: ``n_steps`` is a lower bound ("at least N steps"). Its confidence is
    # ``confidences["count_complete"]``.
    count_complete: bool = False

    @property
    def n_steps(self) -> int:
        return len(self.steps)


@dataclass(frozen=True)
class Announcement:
    """One thing to say. Lower ``priority`` numbers are more urgent (0 = danger)."""

    timestamp_ns: int
    topic: str
    priority: int
    text: str
    interrupt: bool = False


# --------------------------------------------------------------------------------------------
# Ground truth (written by the simulator, or by importers from box labels)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepTruth:
    """True geometry of one step. ``nosing_world`` is the (2, 3) array of the edge end points
    (world frame, metres) of the step's leading top edge; ``corners_world`` the (8, 3) corners of
    its riser (4) and tread (4) rectangles."""

    riser_m: float
    tread_m: float
    width_m: float
    nosing_world: np.ndarray
    corners_world: np.ndarray


@dataclass(frozen=True)
class StaircaseTruth:
    """A true staircase in the world. ``direction`` is relative to the walker's path through it."""

    id: int
    kind: StairKind
    direction: StairDirection
    steps: tuple[StepTruth, ...]
    riser_m: float
    tread_m: float
    width_m: float
    escalator_speed_mps: float = 0.0
    flight: int = 0

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def pitch_deg(self) -> float:
        return float(np.degrees(np.arctan2(self.riser_m, self.tread_m)))


@dataclass(frozen=True)
class LabelBox:
    """A labelled image box (for real sets with box annotations), pixels."""

    label: str
    u_min: float
    v_min: float
    u_max: float
    v_max: float


@dataclass(frozen=True)
class FrameTruth:
    """What was really there at one frame."""

    index: int
    timestamp_ns: int
    pose_world_cam: np.ndarray | None = None
    gravity_cam: np.ndarray | None = None
    in_view: tuple[int, ...] = ()
    in_range: tuple[int, ...] = ()
    first_step_distance_m: dict[int, float] = field(default_factory=dict)
    steps_ahead: dict[int, int] = field(default_factory=dict)
    label: SceneLabel = "none"
    boxes: tuple[LabelBox, ...] = ()


@dataclass(frozen=True)
class LedgeTruth:
    """A drop edge that is no staircase: the open edge of a floor over a lower level (a
    gallery's end beside a down escalator, a slab edge), world frame, metres.

    ``edge_world`` is the (2, 3) array of the top edge's end points; ``drop_m`` the height of
    the drop below it (a storey, not a step); ``guard_height_m`` the height of the balustrade
    along the edge (0 = open) and ``guard_material`` what it is made of (``"glass"`` has no
    texture for a stereo camera: the edge can be seen without its rail). A staircase reported
    there is a real drop, neither a staircase nor a false report (the evaluator counts it
    apart: ``assistant.eval.metrics``). Ids are the walk's own, apart from the staircases'.
    """

    id: int
    edge_world: np.ndarray
    drop_m: float
    guard_height_m: float = 0.0
    guard_material: str = ""


@dataclass(frozen=True)
class WalkTruth:
    """Walk-level ground truth (``ledges``: drop edges that are no staircases)."""

    scenario: str
    seed: int | None
    staircases: tuple[StaircaseTruth, ...] = ()
    negative: bool = False
    notes: str = ""
    ledges: tuple[LedgeTruth, ...] = ()
