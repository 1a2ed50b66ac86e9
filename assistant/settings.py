"""One validated ``Settings`` object: rig + user + every threshold, built from TOML profiles.

All detector and tracker thresholds live here, once, with the published defaults (the paper and
equation each comes from is named beside it). A profile may override any of them in a
``[thresholds.<section>]`` table. Loading validates every value: wrong type, unknown key or
impossible value raises :class:`~assistant.errors.ProfileError` naming the file, the key and what
is allowed.

Profiles live in ``profiles/rigs/<name>.toml`` and ``profiles/users/<name>.toml`` (see
``profiles/README.md``); a path to any TOML file works too.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from assistant.errors import ProfileError
from assistant.types import CameraModel, Mount, Rig

PROFILES_DIR = Path(__file__).resolve().parent.parent / "profiles"


def _c(default: Any, *, lo: float | None = None, hi: float | None = None, doc: str = "",
       lo_open: bool = False) -> Any:
    """A field with a default and validation bounds kept in its metadata."""
    meta = {"lo": lo, "hi": hi, "doc": doc, "lo_open": lo_open}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------------------------
# Threshold sections (one per stage). Owners of a stage may add fields to their section.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GravityThresholds:
    """Gravity estimation (assistant/sensing/gravity.py)."""

    complementary_tau_s: float = _c(2.0, lo=0.01, hi=100.0,
                                    doc="time constant of the accel/gyro complementary filter")
    accel_gate_mps2: float = _c(1.5, lo=0.0, hi=20.0,
                                doc="accelerometer trusted when | |a| - g | is below this")
    ransac_iterations: int = _c(60, lo=1, hi=10000, doc="ground-plane RANSAC iterations")
    ransac_inlier_m: float = _c(0.03, lo=0.001, hi=1.0, doc="ground-plane inlier distance")
    max_prior_deviation_deg: float = _c(25.0, lo=0.0, hi=90.0,
                                        doc="ground plane normal must stay within this of prior")
    accel_angle_gate_deg: float = _c(8.0, lo=0.0, hi=180.0,
                                     doc="accelerometer ignored if it disagrees more than this")
    ground_smoothing: float = _c(0.5, lo=0.0, hi=1.0,
                                 doc="weight of the new ground-plane normal per frame")
    ransac_stride_px: int = _c(4, lo=1, hi=64, doc="pixel stride of ground-plane candidates")
    ransac_max_points: int = _c(4000, lo=50, hi=1000000, doc="ground-plane candidate cap")
    ground_max_depth_m: float = _c(6.0, lo=0.5, hi=100.0, doc="ground points nearer than this")
    gyro_bias_gain: float = _c(0.1, lo=0.0, hi=10.0,
                               doc="integral gain k_I of the gyro-bias estimate (Mahony 2008)")
    floor_tau_s: float = _c(1.0, lo=0.0, hi=100.0,
                            doc="time constant of the floor-plane correction of the IMU filter "
                                "(0: off)")
    floor_agree_deg: float = _c(3.0, lo=0.0, hi=45.0,
                                doc="floor normal used only within this of the IMU gravity")
    floor_ransac_deviation_deg: float = _c(10.0, lo=0.0, hi=90.0,
                                           doc="floor RANSAC hypotheses within this of the IMU")
    floor_stride_px: int = _c(8, lo=1, hi=64, doc="pixel stride of the floor-term points")
    floor_max_depth_m: float = _c(4.0, lo=0.5, hi=100.0, doc="floor-term points nearer than this")
    floor_iterations: int = _c(30, lo=1, hi=10000, doc="floor-term RANSAC iterations")
    floor_min_inliers: int = _c(40, lo=3, hi=1000000, doc="floor-term minimum RANSAC inliers")
    floor_bias_gain: float = _c(0.0, lo=0.0, hi=10.0,
                                doc="gyro-bias gain of the floor term (like gyro_bias_gain)")
    floor_accel_tau_s: float = _c(8.0, lo=0.01, hi=1000.0,
                                  doc="accelerometer time constant while the floor is used")
    floor_hold_s: float = _c(2.0, lo=0.0, hi=10.0,
                             doc="the floor counts as seen for this long after its last use "
                                 "(the gyro carries the floor's correction; the walker's "
                                 "stop at the stairs, 1-2 s, tilts the accelerometer)")
    floor_min_spread_m: float = _c(0.2, lo=0.0, hi=10.0,
                                   doc="floor fit used only if its inliers' spread (std) along "
                                       "the narrower in-plane direction is at least this (a "
                                       "stair tread is ~0.08 m; 0: no test)")
    floor_acc_agree_deg: float = _c(3.0, lo=0.0, hi=45.0,
                                    doc="floor normal used only within this of the "
                                        "accelerometer-only gravity as well (a parallel state "
                                        "the floor never corrects; 0: no such test)")
    quality_floor_deg: float = _c(0.27, lo=0.01, hi=90.0,
                                  doc="IMU filter quality: rms gravity error on a frame whose "
                                      "floor corrected it (quality 1)")
    quality_accel_deg: float = _c(0.8, lo=0.01, hi=90.0,
                                  doc="IMU filter quality: rms gravity error without the floor "
                                      "(accelerometer only; quality floor/accel)")
    quality_tau_s: float = _c(0.7, lo=0.0, hi=100.0,
                              doc="IMU filter quality: the expected error rises from the floor's "
                                  "to the accelerometer's with this time constant after the "
                                  "floor's last use")


@dataclass(frozen=True)
class EdgeThresholds:
    """Harms et al. 2015, Sec. III A-C (assistant/detect/)."""

    normal_window_px: int = _c(7, lo=3, hi=51, doc="box height (along v) for the gradients")
    h_m: float = _c(0.2, lo=0.01, hi=1.0, lo_open=True,
                    doc="matched-filter metric half window h_m (eq. 4)")
    min_region_px: int = _c(60, lo=1, hi=100000, doc="minimum region size S_e")
    rdp_epsilon_px: float = _c(2.0, lo=0.1, hi=50.0, doc="Ramer-Douglas-Peucker tolerance")
    min_segment_length_m: float = _c(0.25, lo=0.0, hi=10.0, doc="shortest 3D edge kept")
    max_depth_m: float = _c(5.0, lo=0.5, hi=50.0, doc="edges further than this are ignored")
    drop_min_step_m: float = _c(0.08, lo=0.01, hi=2.0,
                                doc="minimum depth-step height for a drop edge")
    max_rel_jump: float = _c(0.02, lo=0.001, hi=1.0,
                             doc="depth difference / depth above which a gradient is a jump")
    window_min_px: int = _c(2, lo=1, hi=500, doc="smallest matched-filter half window s_p")
    window_max_px: int = _c(120, lo=1, hi=2000, doc="largest matched-filter half window s_p")
    min_valid_fraction: float = _c(0.5, lo=0.0, hi=1.0,
                                   doc="valid share of each matched-filter half window")
    max_cost: float = _c(0.2, lo=0.0, hi=1.0,
                         doc="cap on the Otsu threshold of C1/C2 (eqs. 2-3 costs in [0, 1])")
    min_piece_px: int = _c(8, lo=2, hi=10000, doc="fewest column minima in one line piece")
    max_tilt_deg: float = _c(15.0, lo=0.0, hi=90.0,
                             doc="edges tilted more than this from horizontal are dropped")
    flat_max: float = _c(0.25, lo=0.0, hi=1.0, doc="I_δ below this counts as horizontal")
    drop_min_jump_m: float = _c(0.05, lo=0.0, hi=10.0, doc="minimum depth jump of a drop edge")
    drop_rel_jump: float = _c(0.03, lo=0.0, hi=1.0,
                              doc="minimum depth jump of a drop edge as a fraction of depth")
    drop_span_px: int = _c(2, lo=1, hi=100, doc="rows between the two sides of a drop test")
    drop_max_gap_px: int = _c(40, lo=0, hi=1000,
                              doc="invalid rows allowed between the two sides of a drop")
    max_line_residual_m: float = _c(0.03, lo=0.001, hi=1.0,
                                    doc="median distance of a segment's 3D points from its line")
    normal_window_u_px: int = _c(21, lo=1, hi=101, doc="box width (along u) for the gradients")
    max_line_residual_rel: float = _c(0.003, lo=0.0, hi=1.0,
                                      doc="extra allowed 3D line residual per m^2 of depth")
    refine_with_planes: bool = True
    drop_smooth_step: bool = True
    column_stride: int = _c(2, lo=1, hi=8,
                            doc="I_δ, costs and masks on every n-th column (normals are "
                                "averaged over normal_window_u_px columns)")
    drop_near_flat_max: float = _c(0.3, lo=0.0, hi=1.0, doc="I_δ limit of a drop's near side")
    drop_far_flat_max: float = _c(0.6, lo=0.0, hi=1.0, doc="I_δ limit of a drop's far side")
    drop_jump_z2: float = _c(0.012, lo=0.0, hi=1.0,
                             doc="depth jump of a drop must exceed this * Z^2 (stereo noise)")
    drop_unseen_max_depth_m: float = _c(6.0, lo=0.0, hi=50.0,
                                        doc="floor ending in no data nearer than this is a drop "
                                            "(0 = off)")
    drop_split_across_px: float = _c(1.5, lo=0.0, hi=50.0,
                                     doc="drop pixels further than this across their line "
                                         "belong to another edge (0 = plain regions)")
    drop_group_radius_px: int = _c(6, lo=1, hi=100, doc="drop pixels this close (px) form one "
                                   "region before it is split into lines")
    drop_line_reach_px: float = _c(12.0, lo=1.0, hi=200.0,
                                   doc="largest gap (px) along one drop-edge line")
    drop_on_near_plane: bool = _c(True, doc="fit drop edges to points on their near side's "
                                  "plane (off: the boundary pixels' own depth)")
    drop_unseen_min_m: float = _c(0.3, lo=0.0, hi=10.0,
                                  doc="a drop edge whose far side is unseen on most of its "
                                      "chain is at least this deep: lower heights measured on "
                                      "the rest are not its drop (a kerb's far side is seen)")
    foreshortened_window: bool = _c(True, doc="flat side of the matched filter foreshortened "
                                    "like a tread (off: eq. 4 on both sides)")
    foreshortened_riser: bool = _c(True, doc="vertical side of the matched filter "
                                   "foreshortened like a riser seen from above, close to a "
                                   "flight (off: eq. 4 on that side)")
    tread_support: bool = _c(True, doc="drop convex/concave edges whose tread in front is seen "
                             "to be empty space (detect/step_support.py; off: keep all)")
    support_tread_m: float = _c(0.2, lo=0.02, hi=2.0, doc="shortest tread: the tested part of "
                                "the tread reaches this far in front of the edge (m)")
    support_near_m: float = _c(0.08, lo=0.0, hi=2.0, doc="the tested part of the tread starts "
                               "this far in front of the edge's vertical plane (m)")
    support_riser_min_m: float = _c(0.06, lo=0.0, hi=2.0, doc="lowest riser below a nosing (m)")
    support_riser_max_m: float = _c(0.30, lo=0.01, hi=2.0, doc="highest riser below a nosing (m)")
    support_riser_step_m: float = _c(0.02, lo=0.001, hi=1.0, doc="riser heights tried below a "
                                     "nosing, this far apart (m)")
    support_excess_m: float = _c(0.02, lo=0.0, hi=1.0, doc="a tread plane is empty when the "
                                 "median ray depth is beyond it by more than this (m) ...")
    support_excess_rel: float = _c(0.0016, lo=0.0, hi=1.0, doc="... plus this * Z^2 (stereo "
                                   "depth noise grows with Z^2)")
    support_min_rays: int = _c(20, lo=1, hi=100000, doc="fewest rays through a tread plane to "
                               "judge it (in one bin along the edge)")
    support_continue_m: float = _c(0.15, lo=0.01, hi=2.0, doc="the riser's plane is tested "
                                   "this far beyond the highest riser: a surface there (a wall, "
                                   "a shelf front) means no step (m)")
    support_continue_parts: int = _c(3, lo=1, hi=20, doc="the riser goes on in a bin where "
                                     "a surface is on its plane over the bin (median) and none "
                                     "of this many parts of it is seen off the plane by more "
                                     "than support_off_plane_m (1: the median alone, session 4; "
                                     "it drops the first-riser foot beside a side wall's end "
                                     "face, climb-up seed 2)")
    support_off_plane_m: float = _c(0.15, lo=0.0, hi=2.0, doc="a part of a bin whose median ray "
                                    "ends further than this in front of or behind the riser's "
                                    "plane is open there: the riser does not go on in that bin "
                                    "(a hedge's relief is +-0.1 m; open air beside a side "
                                    "wall's end face is 0.2-0.5 m behind the plane) (m)")
    support_bin_m: float = _c(0.3, lo=0.05, hi=10.0, doc="the tread is judged in bins about "
                              "this long along the edge; the edge keeps its longest stretch "
                              "of bins not seen empty")


@dataclass(frozen=True)
class CandidateThresholds:
    """Munoz et al. 2016, Sec. 3.1 (assistant/detect/hough.py): concurrent parallel lines.

    Pixel values are for a 640x480 image (the paper's Kinect frames) and are scaled with the image
    diagonal (``hough.pixel_scale``). The paper names its constraints (line length range,
    near-horizontal angle, band around the average midpoint, dynamic vertical spacing with
    alpha and beta, depth distance limit) but the text available to us does not give their
    numbers: the defaults below were set on the stair photos and rendered stairs (issue 5) and
    are marked "tuned" where they are ours.
    """

    work_width_px: int = _c(320, lo=32, hi=10000,
                            doc="edges + Hough run on the image shrunk to at most this width")
    sobel_threshold: float = _c(80.0, lo=0.0, hi=5000.0,
                                doc="Sobel response (gravity-vertical) for an edge pixel; tuned")
    blur_px: int = _c(2, lo=0, hi=10, doc="Gaussian pre-blur half size after equalisation; tuned")
    hough_threshold: int = _c(16, lo=1, hi=10000, doc="HoughLinesP accumulator votes; tuned")
    min_line_length_px: float = _c(30.0, lo=1.0, hi=5000.0,
                                   doc="shortest line kept (length range, Sec. 3.1); tuned")
    max_line_length_px: float = _c(640.0, lo=1.0, hi=10000.0,
                                   doc="longest line kept (length range, Sec. 3.1)")
    max_line_gap_px: float = _c(6.0, lo=0.0, hi=1000.0, doc="HoughLinesP maxLineGap; tuned")
    max_angle_deg: float = _c(25.0, lo=0.0, hi=90.0,
                              doc="max angle from horizontal, measured in the gravity frame "
                                  "(25: flights seen up to ~40 deg off-axis); tuned")
    merge_px: float = _c(4.0, lo=0.0, hi=100.0,
                         doc="lines closer than this vertically with overlapping spans merge")
    midpoint_band_px: float = _c(100.0, lo=1.0, hi=5000.0,
                                 doc="max horizontal offset of a midpoint from the set average")
    max_parallel_deg: float = _c(4.0, lo=0.0, hi=90.0,
                                 doc="max angle between neighbouring lines of a set; tuned")
    min_overlap: float = _c(0.5, lo=0.0, hi=1.0,
                            doc="horizontal overlap of neighbouring lines / shorter length")
    min_spacing_px: float = _c(6.0, lo=0.0, hi=1000.0, doc="smallest vertical gap between lines")
    max_first_spacing_px: float = _c(80.0, lo=1.0, hi=5000.0,
                                     doc="largest gap between the first two lines of a set")
    spacing_alpha: float = _c(1.5, lo=0.0, hi=100.0,
                              doc="dynamic vertical spacing: gap <= alpha * previous gap + beta")
    spacing_beta: float = _c(10.0, lo=0.0, hi=1000.0, doc="dynamic vertical spacing offset, px")
    min_lines: int = _c(3, lo=2, hi=100, doc="lines in a set of concurrent parallel lines")
    max_depth_jump_m: float = _c(0.6, lo=0.0, hi=10.0,
                                 doc="depth distance limit between neighbouring lines")
    profile_length: int = _c(376, lo=8, hi=4096,
                             doc="samples of the depth profile along the midpoint line")


@dataclass(frozen=True)
class EscalatorThresholds:
    """Munoz et al. 2016, Sec. 3.2 (assistant/detect/escalator.py, track/escalator_tracker.py).

    The region size (150x50 px at 640x480) is the paper's; pixel values scale with the image
    diagonal. The paper's eq. 4 threshold is not given in the text available to us: the rate
    threshold and the window below were set on simulated escalators and fixed stairs (issue 5).
    """

    region_w_px: int = _c(150, lo=8, hi=4000, doc="steps region width (paper: 150 px)")
    region_h_px: int = _c(50, lo=8, hi=4000, doc="steps region height (paper: 50 px)")
    max_corners: int = _c(30, lo=4, hi=5000, doc="Shi-Tomasi corners per region")
    corner_quality: float = _c(0.01, lo=1e-4, hi=1.0, doc="Shi-Tomasi quality level")
    corner_min_dist_px: float = _c(4.0, lo=1.0, hi=100.0, doc="min distance between corners")
    klt_window_px: int = _c(11, lo=5, hi=101, doc="pyramidal LK window")
    klt_levels: int = _c(3, lo=0, hi=8, doc="pyramidal LK levels (background)")
    fb_max_px: float = _c(1.0, lo=0.05, hi=20.0, doc="forward-backward KLT error limit")
    ego_reproj_px: float = _c(1.0, lo=0.05, hi=20.0,
                              doc="RANSAC inlier distance of the background motion")
    min_background_points: int = _c(8, lo=3, hi=1000,
                                    doc="background inliers needed for the affine ego-motion")
    min_step_points: int = _c(5, lo=1, hi=1000, doc="step features needed for eq. 4")
    motion_threshold_px_s: float = _c(4.0, lo=0.0, hi=1000.0,
                                      doc="|mean vertical rate| of the steps (eq. 4 / dt) above "
                                          "which they move")
    window_s: float = _c(1.0, lo=0.1, hi=10.0, doc="window the rate is averaged over")
    min_window_frames: int = _c(4, lo=2, hi=1000, doc="frame pairs needed before a decision "
                                "(3 with flight_share 0.2: tuning 26/32, but held out 24/40 "
                                "with 3/20 fixed flights called moving, issue 5)")
    sign_consistency: float = _c(0.7, lo=0.5, hi=1.0,
                                 doc="fraction of frame pairs that must agree in sign")
    keep_s: float = _c(1.0, lo=0.0, hi=30.0, doc="a region survives this long without detection")
    match_px: float = _c(80.0, lo=1.0, hi=5000.0,
                         doc="candidate-to-track association distance (region centres)")
    use_flow: bool = _c(False, doc="the Farneback second opinion (Sec. 3.2, "
                        "escalator.midline_flow_residual) is computed for regions called moving "
                        "(every tested region with flow_veto) and reported as flow_px_s. Off by "
                        "default since session 12: without flow_veto it changes no verdict, "
                        "nothing reads the number, and it cost about 0.7 ms per moving region "
                        "and frame")
    max_regions: int = _c(2, lo=1, hi=100,
                          doc="regions tested per frame (steadiest flights first)")
    incline_min_deg: float = _c(18.0, lo=0.0, hi=89.0,
                                doc="region surface (gravity frame) at least this steep is a "
                                    "flight that may move; tuned")
    incline_max_deg: float = _c(50.0, lo=1.0, hi=90.0,
                                doc="and at most this steep (escalators 27-35 deg); tuned")
    background_corners: int = _c(80, lo=8, hi=5000,
                                 doc="static corners tracked over the frame for the walker's "
                                     "motion (re-detected when half are lost)")
    background_min_dist_px: float = _c(24.0, lo=1.0, hi=500.0,
                                       doc="min distance between static corners")
    max_step_px: float = _c(12.0, lo=1.0, hi=200.0,
                            doc="largest own motion of the steps per frame (KLT crop margin)")
    min_pnp_inliers: int = _c(16, lo=4, hi=1000,
                              doc="PnP inliers needed; fewer: gyro rotation + fitted translation")
    ego_gyro_guided: bool = _c(False, doc="the walker's 6-DoF motion guided by the gyro "
                               "rotation and the previous translation, two Gauss-Newton steps "
                               "(escalator.ego_gyro_guided) before RANSAC EPnP. fresh2, 1249 "
                               "frame pairs against the true pose: rotation error 0.035 deg "
                               "median (EPnP 0.052), translation 2.1 mm (3.9), max 27 mm (80), "
                               "0.26 ms (0.80). With all.toml: tuning sets 203/232 (202), but "
                               "cache4 approach-down 11 newly called once (session 11)")
    ego_from_odometry: bool = _c(False, doc="the walker's motion of a frame pair is the visual "
                                 "odometry's (the pipeline runs it first on the same gray image "
                                 "and depth; EscalatorTracker.update(odometry=)): the relative "
                                 "pose of its two measured poses, the static points its PnP "
                                 "inliers, instead of the tracker's own static corners, KLT and "
                                 "RANSAC EPnP. A pair whose odometry pose was predicted "
                                 "(OdometryResult.ok False, on either frame), with fewer than "
                                 "min_pnp_inliers inliers, or with motion_proposals falls back "
                                 "to the tracker's own fit (EscalatorTracker.ego_source says "
                                 "why). Off: session 13 (esc-odo), cache4, 1657 pairs with both "
                                 "poses measured: translation error against the truth 0.85 mm "
                                 "median (own fit 3.77), rotation 0.013 deg (0.050), the "
                                 "tracker's own static corners' residual 0.25 px (0.28); but on "
                                 "the tuning sets 210/232 (211: cache4 up14 walking 1.47 -> "
                                 "1.53 s), fixed 1/116 (cache4 approach-down 11) and fixd2 "
                                 "1/80 (approach-up 976), 0 wrong; 15-22 percent of the "
                                 "measured pairs fall back (standing at an escalator the "
                                 "odometry's PnP is gated out); bench_escalator CPU median B/A "
                                 "0.85 quiet (7.73 -> 6.59 ms), 0.90-1.00 under load, busy "
                                 "frames 0.83-0.92 (odometry excluded); bench_pipeline, quiet: "
                                 "escalator stage p50 8.2 -> 5.1 ms, odometry 13.0 -> 12.8, "
                                 "0/150 dropped on both. Session 14 (esc-speed), on with "
                                 "motion3d_quantum_px 0.125 and the odometry's static points "
                                 "carried as the tracker's corners: tuning sets 210/232 (the "
                                 "one left: cache4 up14 walking 1.47 -> 1.53 s, the eq. 4 "
                                 "rate of an own-fit pair where the odometry lost its "
                                 "keyframe's features cut as a slip), fixed 0/116, fixd 0/80, "
                                 "fixd2 0/80, 0 wrong; stays off. Session 15 (esc-speed2): "
                                 "ON, with motion3d_quantum_px 0.125, since the odometry's "
                                 "pairwise_rescue measures that pair (its keyframe track had "
                                 "lost 229 of 247 features on the near speckled floor): tuning "
                                 "sets 211/232 with every window's outcome as with it off "
                                 "(c4 63/72, f1 38, f2 37, b7 33, b8 40), fixed 0/116, fixd / "
                                 "fixd2 0/80, 0 wrong; bench_escalator --ab f13bbe3 (load "
                                 "2.5): CPU median 8.57 -> 7.46 ms (0.87), busy 9.14 -> 7.89 "
                                 "(96 of 178 measured pairs from the odometry, 82 own fits: "
                                 "its pose predicted); bench_pipeline approach-up 1, 150 "
                                 "frames, loaded: escalator stage p50 14.9 -> 9.7 ms, "
                                 "odometry 29.2 / 31.4 (the same code, load). Switched OFF "
                                 "again by the lead (session 15) on the blind sets: on main "
                                 "8e8ec11, 12 of 16 sets, 422 -> 424/480 but a NEW wrong "
                                 "direction, blind16 escalator-down 363 standing called 'up' "
                                 "at 0.27 s (right at 1.07 s): head sway in the first four "
                                 "pairs leaves the down flight's steps +25..+41 px/s and a 3D "
                                 "rise of 0.7 m/s with either walker motion, and with the "
                                 "odometry's (lower walker-speed floor) the tests pass; and "
                                 "check_escalator_walks' fixed descend walk 22 -> 28 moving "
                                 "frames (esc-speed2); esc-latch's fixed approach-up 1353 "
                                 "walking called moving. Off, that blind16 window has its "
                                 "session-start outcome (no wrong call)")
    ego_odometry_tracks: bool = _c(True, doc="with ego_from_odometry, a frame pair whose "
                                   "odometry pose was predicted (its PnP gated out, e.g. "
                                   "standing before a running escalator) fits the tracker's own "
                                   "walker motion (RANSAC EPnP) to the odometry's features "
                                   "tracked into this frame, outside the flights, instead of "
                                   "its own static corners and KLT. Session 15 (esc-speed2), on "
                                   "main 8e8ec11: tuning sets 211/232 with every window's "
                                   "outcome as without it (12 first verdicts move, mean 0.475 "
                                   "-> 0.482 s), fixed 0/116, fixd / fixd2 0/80, 0 wrong; "
                                   "bench_escalator --ab 8e8ec11 (load 2.0): CPU median 8.01 "
                                   "-> 7.60 ms (0.95), busy 8.59 -> 7.63 (0.89); all 82 of the "
                                   "own fits there run on the odometry's tracks")
    translation_prior_m: float = _c(0.02, lo=1e-4, hi=1.0,
                                    doc="prior sigma of the walker's translation per frame "
                                        "around the previous one (gyro_t)")
    prior_decay: float = _c(0.7, lo=0.0, hi=1.0,
                            doc="the translation prior is the previous translation times this "
                                "(without enough static points the walker is slowing down)")
    slope_window_s: float = _c(3.0, lo=0.1, hi=30.0,
                               doc="a region's inclines are remembered this long")
    flight_share: float = _c(0.3, lo=0.0, hi=1.0,
                             doc="share of those frames that must be inclined (or level ending "
                                 "in a drop) for a flight")
    label_flights: bool = _c(False, doc="regions not inclined but labelled up / down by the "
                             "classifier are tested too (on: 23/32 escalator windows but wrong "
                             "directions on 5 down escalators, issue 5)")
    slip_floor_px_s: float = _c(1.0, lo=0.0, hi=1000.0,
                                doc="eq. 4's outlier cut (a KLT slip by one step period: "
                                    "escalator.motion_test) drops a rate more than 3 MAD + "
                                    "this from the window's median, px/s. A slip's rate error "
                                    "is a step's image period per frame interval (a riser of "
                                    "0.2 m, EN 115-1 5.3.2, at 8 m: > 100 px/s at 15 fps); the "
                                    "old floor, 1.0, cut rates a few px/s off a steady belt's "
                                    "near-equal rates (MAD near 0) and held verdicts back for "
                                    "want of min_window_frames pairs. 4.0 = "
                                    "motion_threshold_px_s: a deviation below it is no slip. "
                                    "Session 13 (esc-recog) against 1.0: every window's outcome "
                                    "the same on the five tuning sets (0/116 fixed) and on "
                                    "seeds 1150-1169 (74/80, 0/40 fixed), verdicts one or two "
                                    "frames earlier in 13 + 6 windows, one later (blind7 up61w "
                                    "0.33 -> 0.40 s); fixd / fixd2 0/80 and 0/80, 0 wrong. "
                                    "The lead's blind sets (seeds 90-99, 300-369): 4.0 makes a "
                                    "new wrong direction, blind16 down 363 standing called 'up' "
                                    "at 0.27 s on 4 pairs (eq. 4 +31 px/s, t 9.1; with 1.0 the "
                                    "stray rate is cut and the first verdict is the right one at "
                                    "0.93 s), and blind13 down 333 walking 1.33 -> 1.53 s: back "
                                    "to 1.0 (issue 5)")
    min_t: float = _c(3.0, lo=0.0, hi=100.0,
                      doc="t statistic of the window's mean rate needed to call steps moving")
    min_t_walking: float = _c(4.5, lo=0.0, hi=100.0,
                              doc="min_t while the walker walks (median speed over the window at "
                                  "least walking_mps): the errors of removing a walking walker's "
                                  "motion (depth errors times their translation) are correlated "
                                  "from frame pair to frame pair, so the t statistic of their mean "
                                  "overstates the evidence. 4.5 (session 12): the fixed flights "
                                  "called moving while walked towards had t 3.0-4.4, the "
                                  "escalators' first verdicts while walking t >= 4.9 (5th "
                                  "percentile); on the five tuning sets every window as with 3.0 "
                                  "but cache4 approach-up 10 no longer called moving, and 2 "
                                  "instead of 5 of 80 fixed windows (seeds 900-939)")
    motion_walker_px_s: float = _c(5.0, lo=0.0, hi=1000.0,
                                   doc="the eq. 4 threshold grows with the walker's median speed "
                                       "over the window: at least this many px/s per m/s "
                                       "(0: motion_threshold_px_s alone). The residual of "
                                       "removing a walker's motion grows with their translation "
                                       "(depth errors times it), as motion3d_walker_rel says for "
                                       "the 3D test. 5 (session 12): the fixed flights called "
                                       "moving while walked towards (about 1.0-1.3 m/s) had "
                                       "rates of 4.0-5.8 px/s, the escalators' first verdicts "
                                       "while walking at least 6.8; on the five tuning sets every "
                                       "window's outcome as with 0, and 0 instead of 5 of 160 "
                                       "fixed windows (seeds 900-979) called moving; the "
                                       "lead's six blind sets: fixed 4 -> 2 of 120, every "
                                       "escalator window as before")
    walking_mps: float = _c(0.5, lo=0.0, hi=10.0, doc="median walker speed over the window from "
                            "which min_t_walking applies, m/s")
    flow_veto: bool = _c(False, doc="the Farneback second opinion may veto a moving verdict "
                         "(off: on repetitive step texture it is unreliable, see issue 5)")
    propagate_regions: bool = _c(True, doc="a tested region moves with the walker's motion "
                                 "and stays alive while its surface is inclined (issue 5)")
    min_inside_frac: float = _c(0.25, lo=0.0, hi=1.0,
                                doc="a region the walker's motion carried (no candidate or "
                                "region source gave its box this frame) is forgotten once "
                                "less than this share of region_h_px of it lies inside the "
                                "image (0: never, the session-9 behaviour). A region carried "
                                "across the image border keeps its clipped box: a sliver a "
                                "few pixels tall, thinner than the KLT window, whose incline "
                                "and eq. 4 rates are those of whatever lies around it. The "
                                "fixed flights called escalators on fresh2 were such slivers "
                                "(approach-up 34 at 1.80 s, 3 px tall; with treads + rails "
                                "also 35 at 1.87 s, 7 px). 0.25 on cache4 / fresh / fresh2 / "
                                "blind7 / blind8 (session 10): every verdict time the same as "
                                "with 0, shipped and with treads + rails; fixed flights "
                                "called fresh2 1/20 -> 0/20 (treads + rails 2/20 -> 0/20); "
                                "fewer moving frames after the verdict on 13 escalator "
                                "windows; neighbour walks: climb-up-s1 11 -> 0 moving "
                                "frames, shelving-s1 0 -> 1 (its last frame), the others the "
                                "same but mixed-walk-s1: moving on fixed stairs 29 -> 0 frames, "
                                "on no stairs 110 -> 65, on escalators 368 -> 363 right and "
                                "12 -> 5 wrong direction")
    drop_flights: bool = _c(True, doc="a level region whose surface ends in a drop just "
                            "beyond it (the level steps at the top of a down escalator) is a "
                            "down flight and tested (issue 5)")
    slope_min_valid: float = _c(0.4, lo=0.0, hi=1.0,
                                doc="a region's incline is measured only when at least this "
                                "share of its sampled central pixels has valid depth; else the "
                                "frame's incline is undetermined (escalator.flight_slope); "
                                "0 = off. Session 13: a box slid onto an up escalator's "
                                "textureless balustrade measured -0.5 from 20-32 of ~100 points "
                                "and called the escalator 'down' (blind17 up 377 standing); 0.4 "
                                "removes that wrong call and changes no window of the tuning "
                                "sets (c4 f1 f2 b7 b8: 211/232), seeds 850-889 (45/60) and "
                                "1012-1049 (78/84), fixed 0/160 on seeds 900-979 (issue 5)")
    level_max_deg: float = _c(12.0, lo=0.0, hi=45.0,
                              doc="a region at most this inclined is level (drop test); tuned")
    drop_band_px: int = _c(50, lo=4, hi=2000,
                           doc="rows above a level region examined for the drop; tuned")
    drop_m: float = _c(0.4, lo=0.0, hi=10.0,
                       doc="the band beyond at least this much lower is a drop; tuned")
    drop_texture_std: float = _c(0.0, lo=0.0, hi=255.0,
                                 doc="band pixels without valid depth whose gray image has a "
                                 "local standard deviation (7x7) under this many gray levels "
                                 "are textureless (a balustrade panel, a plain wall): stereo "
                                 "cannot match them at any distance, so they are not a view "
                                 "falling out of range (escalator.drop_beyond); 0 = off. "
                                 "Session 13, 3.0: removes blind17 up 373 walking's wrong "
                                 "'down' (its level entry's band is the left panel's "
                                 "textureless face) but loses fresh down25 s+w, esc-down seed "
                                 "866w and 1019w and gains 863w: -3 windows, off (issue 5)")
    drop_rise_veto_m: float = _c(0.0, lo=0.0, hi=10.0,
                                 doc="a drop band with too little valid depth is undetermined, "
                                 "not a drop, when its valid points (>= 8) lie at a median "
                                 "height more than this above the level region: what is seen "
                                 "beyond rises (escalator.drop_beyond); 0 = off. Session 13, "
                                 "0.1: removes blind17 up 373 walking's wrong 'down' (the "
                                 "band's few valid points 0.1-0.3 m higher) but loses cache4 "
                                 "down 9 walking; no other window of c4 f1 f2 b7 b8, seeds "
                                 "850-889, 1012-1049 changes: off (issue 5)")
    drop_fall_seen: bool = _c(False, doc="a level region ending in a drop is a down flight "
                              "only once a kept frame saw the fall itself, not only missing "
                              "depth beyond it: the drop band still a drop with its "
                              "textureless pixels left out (drop_fall_texture_std: textured "
                              "pixels without depth lie beyond the range, textureless ones "
                              "have no depth at any distance), or beyond_min_low points "
                              "beyond it lower than drop_m (escalator.beyond_heights, with "
                              "drop_handrail_veto) (issue 5). Off. Session 14 (esc-dir): "
                              "removes the wrong 'down' of fresh seed escalator-up 1388 "
                              "walking (approached at 23 deg past the left glass panel, whose "
                              "textureless inner face fills the band: 'down' at 0.33 s, now "
                              "the first call is 'up' at 1.93 s); no window of c4 f1 f2 b7 b8 "
                              "changes (211/232), fixd / fixd2 0/80 and 0/80, esc-down seeds "
                              "850-889 45 -> 46/60 (+863w), esc-up seeds 1012-1049 78/84 and "
                              "esc-dir's angled seeds 1390-1448 69/92 unchanged, but esc-dir's "
                              "seeds 1350-1389 141 -> 135/160: down 1354w, 1366 s+w, 1370w, "
                              "1378 s+w lost (late or none): a down escalator's top seen from "
                              "4-6 m has the same textureless band without depth (the far "
                              "hall beyond the range, dark and plain) and no point lower "
                              "than a drop, so the band alone cannot tell it from the panel "
                              "(escalator_s14_escdir_fall_seen.json). The lead's fourteen "
                              "blind sets (seeds 90-99, 300-429): both wrong directions "
                              "gone (blind17 up373w 'up' at 1.40 s, blind22 up428w at "
                              "1.33 s), but 508 -> 503 of 560: walking up 119 -> 121, "
                              "walking down 120 -> 116, standing down 134 -> 131 "
                              "(escalator_s14_lead_fall_seen_b*.json)")
    drop_fall_texture_std: float = _c(3.0, lo=0.0, hi=255.0,
                                      doc="with drop_fall_seen, band pixels whose gray image "
                                      "has a local standard deviation (7x7) under this many "
                                      "gray levels are textureless (as drop_texture_std); "
                                      "0 = only the points lower than a drop count")
    drop_descending: bool = _c(True, doc="the drop test also takes regions descending less "
                               "steeply than a flight (level top steps and the first inclined "
                               "ones beyond in one region; issue 5)")
    motion_proposals: bool = _c(False, doc="regions are also proposed where tracked corners "
                                "move against the walker's motion (steps the Hough stage misses; "
                                "session 6: off, no gain with the static corners alone; session "
                                "8: with probe_corners and the beyond test +6 of 192 windows on "
                                "the tuning sets but 30/40 against 32/40 on the blind seeds "
                                "80-89, and the tracker's per-frame median 1.4 -> 6.9 ms CPU: "
                                "off, issue 5)")
    proposal_every: int = _c(1, lo=1, hi=100,
                             doc="without a flight to test, the walker's motion is measured for "
                                 "proposals on every n-th frame only (cost; session 8: 2 gave a "
                                 "wrong direction on fresh down24w and a fixed flight called "
                                 "moving on cache4 approach-down 11, 1 neither)")
    proposal_min_px: float = _c(0.4, lo=0.0, hi=100.0,
                                doc="a corner moves when its gravity-vertical residual per frame "
                                    "is at least this (640x480 px); tuned")
    proposal_rel: float = _c(0.15, lo=0.0, hi=10.0,
                             doc="and at least this share of its predicted static motion "
                                 "(parallax x depth noise); tuned")
    probe_corners: int = _c(150, lo=0, hi=5000, doc="with motion_proposals, this many extra "
                            "dense corners (escalator.probe_points, tracked in the static "
                            "corners' KLT call) are tested against the walker's motion for the "
                            "proposals; 0 = only the static corners (sessions 4-7)")
    probe_min_dist_px: float = _c(10.0, lo=1.0, hi=500.0,
                                  doc="min distance between those corners (640x480 pixels)")
    motion_min_drops: int = _c(1, lo=1, hi=1000, doc="with probe_corners, a region proposed "
                               "by motion (until a candidate joins it) is a down flight after this "
                               "many frames with beyond_min_low points lower than a drop beyond "
                               "it (escalator.beyond_heights), none with a point higher than "
                               "handrail_max_m; its incline does not count")
    drop_handrail_veto: bool = _c(True, doc="a level region ending in a drop is no down flight "
                                  "while a point beyond it rises higher than handrail_max_m "
                                  "(escalator.beyond_heights: the foot of an up escalator)")
    beyond_min_low: int = _c(8, lo=1, hi=100000, doc="points beyond such a region lower than "
                             "drop_m below it that show the incline falling away")
    handrail_max_m: float = _c(1.15, lo=0.0, hi=10.0, doc="a point beyond such a region higher "
                               "than this above it (the rising incline or balustrade of an up "
                               "escalator's foot; handrails are about 1 m) says it is no down top")
    rail_flights: bool = _c(True, doc="a level region (no incline, no drop class) gets its "
                            "flight class from the structure beside and beyond it "
                            "(escalator.rail_class): balustrades beside it up to handrail_max_m, "
                            "its level ending within rail_entry_m, level with the walker's "
                            "floor, and beyond it beyond_min_low points lower than drop_m and "
                            "none higher than handrail_max_m (the top of a down escalator), or "
                            "the reverse (the foot of an up one, with rail_up)")
    rail_up: bool = _c(False, doc="with rail_flights, the \"up\" class too (else down only; "
                       "session 11, on top of the shipped switches: every window of the five "
                       "tuning sets unchanged, the balustrade test fails at the up entries "
                       "missed)")
    rail_up_treads: bool = _c(False, doc="with rail_flights but without rail_up, the \"up\" "
                              "class is given to regions on tread lines only (a tread-line box "
                              "was placed on the region: lines of a belt's length, "
                              "tread_belt_min_m..tread_belt_max_m, EN 115-1 5.3.1 step width "
                              "0.58-1.1 m); a floor beside the escalator, whose tile joints are "
                              "longer, gets no \"up\" from the balustrade beside it and the "
                              "incline beyond (rail_up's loss, escalator_s12_up_misses.txt). "
                              "Off: session 13 (esc-recog), with rail_up_near_side, against "
                              "main 4ff61a5: tuning sets 211 -> 213 of 232 (fresh2 up31 "
                              "standing and walking at 0.60 s; fresh2 up33 s+w 0.53 -> 1.00 s), "
                              "fixed 0/116; seeds 1150-1169 74/80 both; esc-up's seeds "
                              "1016-1049 78 -> 77 of 84 (up1016w 1.27 -> 1.53 s, up1021w "
                              "0.87 -> 1.40 s; on up1016w a static tread-line region gets \"up\" "
                              "at 0.07 s and is tested on every frame with eq. 4 near 0, and "
                              "the steps' own region starts 0.27 s later, 1.33 s, likely "
                              "because the static region within match_px takes in their "
                              "tread-line boxes; not fixed); 0 wrong everywhere")
    rail_up_near_side: bool = _c(False, doc="with rail_up, the \"up\" class looks for the "
                                 "balustrades beside the region at the near half of its "
                                 "horizontal distances only (escalator.rail_class "
                                 "up_near_side: seen at an angle, the balustrade rising with "
                                 "the incline just beyond an up entry lies at the distances of "
                                 "the region's far part, higher than a handrail; EN 115-1 "
                                 "5.6). Off: session 12 (esc-up), with rail_up, against main "
                                 "b349c78: tuning sets 211 -> 213 of 232 (fresh2 up31 standing "
                                 "and walking, missed -> 0.60 s; cache4 / fresh / blind7 / "
                                 "blind8 every outcome the same), 0 wrong, fixed 0/116 both; "
                                 "but verdicts later where a floor region beside the steps "
                                 "gets \"up\" and its corridor takes the walker's static "
                                 "corners (blind8 up86 walking 0.33 -> 1.33 s, fresh2 up33 "
                                 "0.53 -> 1.00 s, as with rail_up alone); CPU median the same "
                                 "(bench_escalator A/B 5.22 / 5.22 ms). Seeds never tuned on: "
                                 "1000-1015 47/56 both; up 1016-1049 78 -> 76 of 84 (up1016w, "
                                 "up1048w lost), as with rail_up alone: floor regions before "
                                 "the escalator get \"up\" and take the max_regions test slots "
                                 "from the steps' region (escalator_s12_up_misses.txt)")
    rail_hidden_fall: bool = _c(True, doc="with rail_flights, a level region level with "
                                "the walker's floor, with balustrades on both sides, nothing "
                                "beyond it higher than handrail_max_m and the view reaching "
                                "rail_entry_m past it is a down flight even when no point lower "
                                "than a drop is seen (escalator.rail_class hidden_fall: a down "
                                "top at 4.8-5.4 m seen at an angle, the fall hidden by the "
                                "glass and beyond the depth range); dropped once a kept frame "
                                "saw a point beyond higher than a handrail; called moving only "
                                "when its steps' 3D velocity along the level flight confirms "
                                "eq. 4. Session 12 (esc-down), on top of the defaults: tuning "
                                "sets 202 -> 211 of 232 (cache4 59 -> 63, fresh2 35 -> 37 with "
                                "down34w lost, 1.47 -> 1.60 s, blind7 30 -> 33, fresh and "
                                "blind8 unchanged), walking down 43 -> 49 of 56, 0 wrong, "
                                "fixed flights unchanged; seeds 850-889 never tuned on: 45 -> "
                                "47 of 60, wrong directions 2 -> 1 (both sides' wrong calls "
                                "are the defaults'), fixed 1/20 both; suite walks: negatives "
                                "unchanged or fewer moving frames; tracker CPU median +0.1 to "
                                "+0.6 ms (bench_escalator A/B, load 4.4-4.9). On main "
                                "ba39472 (min_t_walking): the same 211/232; seeds 850-889 43 "
                                "-> 45 of 60, wrong 1 -> 0, fixed 0/20. fresh2 loses a window. "
                                "On by default since session 12 (the lead, after the six "
                                "blind sets, seeds 90-99 and 300-349, on top of "
                                "motion_walker_px_s): 199 -> 213 of 240, walking down 38 -> 49 "
                                "of 60, standing down 53 -> 56, blind11 down314w lost (1.33 -> "
                                "1.53 s), 0 wrong, fixed "
                                "2/120 both (issue 5)")
    rail_hidden_lateral: bool = _c(False, doc="with rail_hidden_fall, the hidden-fall "
                                   "\"down\" also needs the region's own lateral band "
                                   "(straight on beyond the entry, where an up escalator's "
                                   "incline would rise) seen rail_entry_m past its far edge; "
                                   "the view reaching that far beside it (the floor beside "
                                   "the escalator) is not enough (ours, session 14). Off: "
                                   "it removes the wrong \"down\" on blind22 up 428 walking "
                                   "(an up escalator's foot at 5 m whose incline beyond gives "
                                   "almost no depth: hidden-fall \"down\" at 0.80 s, never "
                                   "corrected; with it \"up\" at 1.53 s), but on the fourteen "
                                   "blind sets 508 -> 505 of 560 (blind9 down93w, blind11 "
                                   "down311 s+w and blind16 down363w lost; blind17 "
                                   "down372w gained), "
                                   "walking down 120 -> 118 of 140; the five tuning sets "
                                   "unchanged (211/232, four walking-down first verdicts move "
                                   "0.07-0.27 s either way), fixed flights unchanged")
    rail_min_frames: int = _c(1, lo=1, hi=1000, doc="kept frames of one rail class (and none "
                              "of the other) that give it")
    rail_every: int = _c(1, lo=1, hi=1000, doc="a level region without a rail class is "
                         "looked at every n-th time it is measured (cost; 3: cache4 50 against "
                         "52 of 72 windows with every frame)")
    rail_entry_m: float = _c(1.6, lo=0.0, hi=20.0, doc="the region's level must end within this "
                             "beyond it (an escalator's flat entry steps: at most 1.6 m, EN "
                             "115-1; a floor region before a flight goes on); not tuned")
    rail_descending: bool = _c(True, doc="with rail_flights, a region descending less "
                               "steeply than a flight (incline_min_deg) is looked at too, as the "
                               "drop test does with drop_descending: a box over the level top "
                               "steps of a down escalator and the edge of its incline measures "
                               "12-14 deg. Session 10, with tread_candidates, rail_flights and "
                               "tread_level_confirm_3d on: cache4 58 -> 59 of 72 (down0w 1.53 "
                               "-> 0.67 s), the other tuning sets unchanged, 0 wrong; all three "
                               "on, fresh seeds 450-479 (never tuned on): 35 against 34 of 40 "
                               "with treads + rails alone, 0 wrong, 0/20 fixed (issue 5)")
    motion_confirm_3d: bool = _c(True, doc="with probe_corners, such a region is first called "
                                 "moving only when its steps' 3D velocity along the flight "
                                 "agrees with eq. 4 (motion3d_min_mps, min_t)")
    proposal_min_corners: int = _c(3, lo=1, hi=1000,
                                   doc="moving corners of one sign that make a proposal; tuned")
    rise_check: bool = _c(True, doc="a moving verdict whose flight class disagrees with the "
                          "steps' own rise / sinking in the gravity frame is withdrawn (issue 5)")
    rise_min_t: float = _c(2.5, lo=0.0, hi=100.0,
                           doc="t statistic of the steps' mean rise for that check; tuned")
    rise_min_mps: float = _c(0.05, lo=0.0, hi=10.0,
                             doc="and at least this mean rise or sinking, m/s; tuned")
    proposal_depth_rel: float = _c(0.05, lo=0.0, hi=10.0,
                                   doc="a moving corner's 5x5 depth spread / depth at most this "
                                       "(not on a depth edge)")
    edge_candidates: bool = _c(False, doc="regions are also started on the edge detector's "
                               "stair edges (assistant/detect/edge_candidates.py: the steps of a "
                               "down escalator seen from above, where Hough finds none; off: "
                               "+1 escalator window but +1 wrong direction on the 46-window dev "
                               "set, issue 5)")
    edge_kinds: list[str] = _c(["convex", "drop"], doc="edge kinds that start regions")
    edge_min_len_px: float = _c(10.0, lo=0.0, hi=4000.0,
                                doc="shortest edge (image length, 640x480 px) that starts one")
    edge_max_depth_m: float = _c(8.0, lo=0.1, hi=100.0, doc="and at most this far (mean depth)")
    edge_max_tilt_deg: float = _c(20.0, lo=0.0, hi=90.0,
                                  doc="and within this of the horizontal plane (gravity frame)")
    edge_max_regions: int = _c(3, lo=0, hi=100, doc="regions from edges per frame")
    edge_clip_span: bool = _c(False, doc="an edge region is clipped to its edges' extent")
    edge_rise_confirm: bool = _c(True, doc="a region the edges started is called moving only "
                                 "when the steps' rise (rise_min_t, rise_min_mps) agrees with "
                                 "the direction (without: 3 wrong directions on the dev set)")
    drop_candidates: bool = _c(False, doc="regions are also started where a level surface "
                               "ends in a drop in the depth map (edge_candidates.drop_regions: "
                               "the top of a down escalator; off: -2 escalator windows on the "
                               "dev set, many drops where the simulated floor ends, issue 5)")
    drop_level_m: float = _c(0.05, lo=0.0, hi=1.0,
                             doc="height spread of the level surface before such a drop")
    drop_min_below_m: float = _c(0.5, lo=0.0, hi=10.0,
                                 doc="the level surface at least this far below the camera")
    drop_min_width_px: float = _c(24.0, lo=1.0, hi=4000.0,
                                  doc="narrowest drop run (640x480 px) that starts a region")
    drop_max_depth_m: float = _c(6.5, lo=0.1, hi=100.0,
                                 doc="the level surface before such a drop at most this far")
    motion3d: bool = _c(True, doc="the steps' own 3D velocity along the flight's incline "
                        "(depth of both frames, walker's motion removed) is positive evidence "
                        "besides eq. 4 (escalator.step_displacement; issue 5)")
    motion3d_min_mps: float = _c(0.15, lo=0.0, hi=10.0,
                                 doc="|mean velocity along the incline| needed, m/s; tuned")
    motion3d_min_t: float = _c(5.0, lo=0.0, hi=100.0,
                               doc="and its t statistic over the window (fixed flights walked "
                                   "towards reached 3.4 and 4.6 on the tuning seeds); tuned")
    motion3d_walker_rel: float = _c(0.5, lo=0.0, hi=10.0,
                                    doc="and at least this share of the walker's own speed (a "
                                        "fixed flight walked towards read 0.3-0.4 m/s at 1.2 m/s)"
                                        "; tuned")
    motion3d_min_frames: int = _c(8, lo=2, hi=1000,
                                  doc="frame pairs the 3D test needs (fixed flights walked "
                                      "towards gave |t| > 4 on their first 4 pairs); tuned")
    motion3d_quantum_px: float = _c(0.0, lo=0.0, hi=4.0,
                                    doc="the stereo's disparity step, px (the OAK-D's subpixel "
                                        "mode: 3 bits, 0.125; 0 = off). With it the 3D test's "
                                        "outlier cut (escalator.motion_test's floor, 1 m/s "
                                        "without it) is at least one disparity step's depth "
                                        "change per frame pair, z^2 step / (fx B) / dt at the "
                                        "steps' median depth z (Chang et al. 1991): at 6 m 2.1 "
                                        "m/s. A fixed flight walked towards at that range reads "
                                        "its steps' away rate as the walker's speed when their "
                                        "depth stays on one disparity step and the negative "
                                        "remainder when it moves to the next: two modes, and a "
                                        "3 MAD cut around the larger one kept it alone, a "
                                        "strong false 'moving away' (fixd2 approach-up 976 "
                                        "walking with ego_from_odometry, session 14). With "
                                        "ego_from_odometry on it removes that call and every "
                                        "other window's outcome is as without it (tuning sets "
                                        "210/232, fixed 0/116, fixd / fixd2 0/80). Alone (the "
                                        "tracker's own walker motion): every first verdict on "
                                        "the five tuning sets identical, fixd / fixd2 0/80. "
                                        "On for part of session 15 with ego_from_odometry; "
                                        "off again (0.0) with it (lead): alone, at 0.125, "
                                        "on 16 blind sets 574 -> 572/640, blind13 "
                                        "escalator-down 338 standing and walking 0.87 -> "
                                        "1.73 s (traced: 0.0 gives 0.87 s), no wrong "
                                        "direction, fixed 2 -> 1/320 (blind14 approach-up "
                                        "345 walking no longer called)")
    measure_unknown: bool = _c(False, doc="regions of unknown class (not inclined, no drop) are "
                               "measured too (their rates are there when their class comes; "
                               "tuning seeds 23 -> 26 of 32 escalator windows, extra seeds "
                               "27 -> 27 of 36, held out 24 -> 26 of 40, fresh 31 -> 34, fresh2 "
                               "23 -> 25; off: the KLT update's median CPU 1.95 -> 7.93 ms, "
                               "bench_escalator A/B, loaded; issue 5)")
    motion3d_any_region: bool = _c(False, doc="such regions may also be called moving by their "
                                   "steps' 3D rise alone (direction: its sign)")
    motion3d_min_rise_mps: float = _c(0.1, lo=0.0, hi=10.0,
                                      doc="|mean rise| that calls such a region moving, m/s")
    prior_evidence_max_m: float = _c(0.01, lo=0.0, hi=10.0, doc="a frame pair whose walker "
                                     "translation is the prior alone (fewer static corners "
                                     "than min_background_points) is evidence only when the "
                                     "last measured translation was at most this, m/frame (a "
                                     "kerb walked towards was called moving on the decaying "
                                     "prior, issue 5); 10 = always")
    prior_evidence_max_age_s: float = _c(1.0, lo=0.0, hi=1e9, doc="and only when that "
                                         "measurement is at most this old, s (the pipeline "
                                         "never resets the tracker: the last measured "
                                         "translation may be from long before)")
    prior_evidence_unmeasured: bool = _c(False, doc="a prior-alone frame pair is evidence "
                                         "also when the walker's translation was never "
                                         "measured since the tracker's reset (or not within "
                                         "prior_evidence_max_age_s): the walker taken as "
                                         "standing. Until session 15 it was (the last measured "
                                         "translation started at 0): blind25 approach-down 450 "
                                         "walking, a fixed down flight whose candidates' step "
                                         "lines spanned the image so that no static corner was "
                                         "left outside the flights' corridors, was called "
                                         "'escalator going up' at 1.80 s on four prior-alone "
                                         "pairs of zero translation while the walker walked on "
                                         "(session 16). Off (with max age 1 s): that window "
                                         "not called; every other window of the 17 blind sets "
                                         "(1020), the 5 tuning sets (348) and fixd / fixd2 "
                                         "(0/80, 0/80) identical (first verdict, wrong call, "
                                         "moving frames)")
    evidence_max_speed_mps: float = _c(0.0, lo=0.0, hi=100.0,
                                       doc="a frame pair whose steps' measured 3D speed "
                                           "(away and rise, relative to the static corners' "
                                           "own displacement) is above this is no evidence "
                                           "for a region not yet moving (0 = off; ours, "
                                           "session 16, issue 5): no escalator runs faster "
                                           "than 0.75 m/s (EN 115-1), so such a pair's "
                                           "measurement is wrong. blind16 escalator-down 363 "
                                           "standing with ego_from_odometry: the pairs that "
                                           "called it 'up' at 0.27 s measured the down "
                                           "flight's steps coming up towards the walker at "
                                           "1.42 and 1.76 m/s (head sway of 9-33 deg/s, under "
                                           "evidence_max_rotation_dps 60)")
    evidence_max_rise_mps: float = _c(0.0, lo=0.0, hi=100.0,
                                      doc="a frame pair whose steps' measured rise or sink "
                                          "(relative to the static corners) is faster than "
                                          "this, m/s, is no evidence for a region not yet "
                                          "moving (0 = off; ours, session 16, issue 5): an "
                                          "escalator's steps rise at most 0.75 sin 30 deg = "
                                          "0.375 m/s (EN 115-1), plus the 3D test's noise "
                                          "(motion3d_min_mps 0.15). evidence_max_speed_mps "
                                          "1.25 with ego_from_odometry lost down escalators "
                                          "seen far (blind8 down 89, blind13 down 337 / 338: "
                                          "the along-ray speed of far steps is noise)")
    evidence_max_rotation_dps: float = _c(0.0, lo=0.0, hi=10000.0,
                                          doc="a frame pair whose head rotation rate (the "
                                              "gyro's, deg/s; else the walker's motion's) is "
                                              "above this is no evidence for a region not yet "
                                              "moving (0 = off; ours, session 16, issue 5). "
                                              "The residual of removing the walker's motion "
                                              "grows with the rotation removed (fx |w| dt px "
                                              "per frame): on seeds 1700-1744, 3029 pairs with "
                                              "ego_from_odometry, eq. 4 minus eq. 4 with the "
                                              "true motion, median 0.63 px/s below 10 deg/s, "
                                              "2.4 above 90, and the share of pairs whose "
                                              "error exceeds motion_threshold_px_s 9 percent "
                                              "below 20 deg/s, 15-38 percent above 40 (3D: "
                                              "error over motion3d_min_mps 7-11 -> 15-27 "
                                              "percent). 60 with ego_from_odometry (session "
                                              "16, esc-ego): tuning sets 211/232 with every "
                                              "window's outcome as shipped, 0 wrong, fixed "
                                              "0/116, fixd 0/80, fixd2 1/80 (approach-up 976 "
                                              "walking: ego_from_odometry's known disparity-"
                                              "mode call, not a turn); seeds 1700-1744 63/70 "
                                              "as with ego_from_odometry alone (shipped 65), "
                                              "seeds 1745-1786 68/82 as with it alone (shipped "
                                              "66), 0 wrong on both; standing first verdicts "
                                              "0.1-0.4 s later in 21 of 72 windows (mean 0.45 "
                                              "-> 0.55 s), walking unchanged; with "
                                              "motion3d_quantum_px 0.125 too: fixd2 0/80, the "
                                              "fresh seeds the same; suite walks descend 22 -> "
                                              "28 moving frames (as with ego_from_odometry "
                                              "alone); bench_escalator CPU median against "
                                              "ego_from_odometry alone 1.00 (load 4), against "
                                              "main 0.83-0.87 (escalator_s16_ego_*.json)")
    motion3d_veto: bool = _c(False, doc="a region eq. 4 calls moving one way and the 3D "
                             "test the other is not moving (issue 5)")
    direction_correction: bool = _c(True, doc="a moving region whose flight class rested on "
                                    "missing depth (a hidden fall: rail_class frames that did "
                                    "not see the fall; a level region whose drop band had too "
                                    "little valid depth, no fall measured) has its class, and "
                                    "so its direction, revised while it moves when direct "
                                    "evidence seen later contradicts it: a point beyond higher "
                                    "than handrail_max_m (an up escalator's incline or "
                                    "balustrade rising beyond its level entry) or the region "
                                    "inclined like the other flight (not the steps' rise: level "
                                    "steps neither rise nor sink, and it revised right 'down' "
                                    "calls on fresh2 down26w / down33 s+w into 'up'). A "
                                    "class from direct evidence is never revised; the revised "
                                    "one is kept (EscalatorState.corrected, said at once as a "
                                    "correction: 'correction: escalator going up') (ours, "
                                    "session 15, issue 5). On: it changes no window's first "
                                    "verdict on c4 f1 f2 b7 b8 (211/232) nor fixd / fixd2 "
                                    "(0/80, 0/80), corrects no right direction anywhere, and "
                                    "ends both wrong calls of the never-tuned seeds right: "
                                    "esc-dir's up 1388 walking (the blind17 geometry, drop "
                                    "band without depth: 'down' at 0.33 s, 'up' at 1.53 s, a "
                                    "point beyond higher than a handrail) and up 1451 walking "
                                    "(drop band: 'down' at 0.40 s, 'up' at 1.87 s, the "
                                    "region's incline); seeds 1350-1448 and 1450-1469 "
                                    "otherwise unchanged. Measured on f13bbe3's defaults and "
                                    "again on 8e8ec11's (ego_from_odometry on: the same, up "
                                    "1388w corrected at 1.53 s) and on f3d3e62 "
                                    "(escalator_s15_latch_*.json)")
    measure_onset: bool = _c(False, doc="a region whose flight class comes with this frame is "
                             "measured on this frame pair too (its first evidence is not a frame "
                             "later). Off (session 9): alone, +4 of 232 windows on the five "
                             "tuning sets and +1 of 40 on the blind seeds 90-99, but a new "
                             "fixed flight called an escalator on cache4 (approach-down 11: "
                             "2/36, over the 5 % bound); issue 5. Session 13 (esc-recog), "
                             "on main 4ff61a5: still no window gained on the five tuning sets "
                             "(211/232), 19 verdicts a frame or two earlier, 5 later, and "
                             "cache4 approach-down 11 called 'up' again (1/36)")
    measure_history_pairs: int = _c(3, lo=0, hi=14, doc="a region whose flight class comes "
                                    "with this frame and that has no rates yet has this frame "
                                    "pair and up to this many earlier ones measured at once "
                                    "(the last frames kept; its box moved back with each "
                                    "pair's walker motion, fitted on that pair's own static "
                                    "corners), so that its eq. 4 / 3D evidence is there when "
                                    "its class comes; every verdict gate unchanged (the 3D "
                                    "test alone counts live pairs, history_3d; the class must "
                                    "rest on history_min_class_frames frames). 0 = off. At "
                                    "3 (session 16, on bd3292c's defaults): tuning sets 211 -> "
                                    "213/232 (c4 up 6 walking 1.53 -> 1.33 s, down 14 walking "
                                    "1.67 -> 1.07 s), 63 first verdicts earlier, 3 later (f2, "
                                    "one frame), 0 wrong, fixed 0/116; fixd / fixd2 0/80, "
                                    "0/80; never-tuned seeds 1600-1664 91 -> 96/100, 0 wrong, "
                                    "fixed 0/30 (escalator_s16_early_history_pairs.json). "
                                    "bench_escalator CPU median +0.15-0.23 ms (5.48 -> 5.71, "
                                    "load 5): the onset frames pay 2-4 extra walker fits "
                                    "(issue 5). ON since session 16 (lead), with "
                                    "history_missing_waits: the 18 blind sets b9-b26 (720 "
                                    "escalator windows) 646 -> 656 = 91.1 %, wrong directions "
                                    "3 -> 1 (blind17 up 373 walking's 'down' now comes after "
                                    "the right 'up'), fixed 2/360 -> 2/360 (blind13 approach-up "
                                    "336 no longer, blind24 approach-up 448 walking newly "
                                    "called 'down' at 0.60 s), blind11 down 319 s+w 1.40 -> "
                                    "1.93 s; tuning sets 211 -> 211/232 (c4 up 6 walking "
                                    "gained, c4 down 9 walking 0.47 -> 1.73 s lost: "
                                    "history_missing_waits), 0 wrong, fixed 0/116; fixd / "
                                    "fixd2 0/80, 0/80. 5 (session 17, lead): 20 blind sets "
                                    "723 -> 725/800, 34 first right calls earlier and 6 later, "
                                    "wrong 1, fixed 2/400, tuning sets 211/232, but fixd "
                                    "approach-down 917 walking (a fixed down flight walked "
                                    "towards with head sway) called 'escalator going up' at "
                                    "1.67 s: kept at 3 (escalator_s17_lead_history_pairs5.json)")
    history_min_class_frames: int = _c(2, lo=1, hi=100, doc="while a region's window holds "
                                       "pairs measure_history_pairs measured, its first verdict "
                                       "needs its flight class measured on at least this many "
                                       "kept frames (inclined frames of the class, drops, rail "
                                       "looks; labels for a class from labels alone): with 1, "
                                       "a one-frame incline of an up escalator's level entry "
                                       "read 'down' was called a down escalator on the frame "
                                       "its class came (fresh seed 1613 walking, session 16)")
    history_missing_waits: bool = _c(True, doc="with measure_history_pairs, a region whose "
                                     "class rests on missing depth (a hidden fall, a drop "
                                     "band that never measured the fall: the weak classes "
                                     "direction_correction revises) gets no verdict while "
                                     "its window holds history pairs: it waits for live "
                                     "pairs as without them. Without it (lead, session 16, "
                                     "blind22 up 424 walking): the level entry of an up "
                                     "escalator called 'down' at 0.27 s, corrected at 0.33 s")
    history_missing_live: int = _c(0, lo=0, hi=100, doc="with history_missing_waits, how "
                                   "long a region whose class rests on missing depth waits: "
                                   "0 = while its window holds history pairs; n > 0 = until "
                                   "n live pairs (measured after the history) are in its "
                                   "window, as many as a first verdict without history needs "
                                   "at n = min_window_frames. Off (session 17, lead): at 4 "
                                   "on cache4 and blind11 / 17 / 22 / 26, 207 -> 208/232 (cache4 "
                                   "down 9 and 14 walking, blind11 down 319 s+w gained) but "
                                   "wrong directions 1 -> 3: blind17 up 373 walking 'down' at "
                                   "0.87 s before any right call, blind22 up 428 and blind26 "
                                   "up 466 walking 'down' at 0.73 / 0.87 s before their right "
                                   "'up' (down escalators there: 10 first verdicts 0.07-0.73 s "
                                   "earlier; escalator_s17_lead_history_missing_live4.json)")
    history_pnp_only: bool = _c(False, doc="with measure_history_pairs, an earlier frame pair "
                                "(one whose walker motion the history fits itself) is measured "
                                "only when that motion is a PnP fit (kind 'pnp'); a pair whose "
                                "fit fell back to the gyro rotation with a translation fitted on "
                                "its few corners ('gyro_t': no carried corners and no translation "
                                "prior there) ends the history. Off (session 17, lead): on the 18 "
                                "blind sets b9-b26 656 -> 654/720 (blind20 up 401 and blind22 up "
                                "420 walking later than 1.5 s), first right calls 54 later and 9 "
                                "earlier on all 24 sets, fixed 2/360 -> 1/360 (blind24 "
                                "approach-up 448 walking, called 'down' at 0.60 s, no longer), "
                                "tuning sets 211 -> 211/232, blind27 32 -> 32/40, fixd / fixd2 "
                                "0/80, 0/80: the gyro_t history pairs carry an escalator's "
                                "evidence far more often than a false one "
                                "(escalator_s17_lead_history_pnp_only.json)")
    history_3d: bool = _c(False, doc="the pairs measure_history_pairs measures count for "
                          "the 3D test that calls a region moving on its own (motion3d) too; "
                          "off: for eq. 4, the rise check and the 3D confirmations only, the "
                          "3D test counting the live pairs (on, a fixed flight 6.5 m away "
                          "walked towards at 1.2 m/s, fixd2 approach-up 942 walking, was "
                          "called an up escalator by the 3D test alone, eq. 4 0.4 px/s; "
                          "session 16)")
    measure_partial: bool = _c(False, doc="regions not yet a flight but with a kept frame "
                               "inclined like one or ending in a drop are measured too (after "
                               "the flights; their evidence is there when their class comes). "
                               "Off: with motion_sprt +8 of 232 windows on the tuning sets, but "
                               "53 % of bench_escalator's frames then test a region and the "
                               "tracker's per-frame median CPU is 6.0-6.8 ms (> 5), issue 5, "
                               "session 9")
    motion_sprt: bool = _c(False, doc="a region is first called moving by Wald's sequential "
                           "probability ratio test of its eq. 4 rates against the noise of the "
                           "static corners of the same frame pairs (escalator.sprt_test) instead "
                           "of min_window_frames / motion_threshold_px_s / min_t / "
                           "sign_consistency. Off (session 9): with measure_onset, tuning sets "
                           "164 against 159 of 232 windows and fixed flights called 0 against "
                           "2 of 108, but on the blind seeds 90-99 a wrong direction (a down "
                           "escalator, standing, called 'up' 0.2 s in) and a fixed flight "
                           "called an escalator (approach-up 94); issue 5")
    sprt_rate_px_s: float = _c(16.0, lo=0.1, hi=1000.0, doc="H1's rate: the image rate of the "
                               "slowest escalator (0.3 m/s) seen from 5 m, px/s at 640x480")
    sprt_sigma0_px_s: float = _c(3.0, lo=0.0, hi=1000.0, doc="noise floor added to the static "
                                 "corners' scatter (errors of the region's own depth), px/s")
    sprt_threshold: float = _c(6.9, lo=0.1, hi=100.0, doc="log-likelihood ratio that accepts "
                               "H1 (Wald: log(1 / alpha), alpha = 0.001)")
    sprt_clip: float = _c(1.5, lo=0.1, hi=100.0, doc="a pair's rate is clipped at H1's rate + "
                          "this many sigma (Huber's robust test)")
    sprt_min_pairs: int = _c(3, lo=1, hi=1000, doc="frame pairs since the test's last restart "
                             "needed to decide")
    incline_candidates: bool = _c(False, doc="regions are also started where the depth map "
                                  "shows a surface inclined like a flight "
                                  "(edge_candidates.incline_regions). Off: on the blind seeds "
                                  "60-69 it gains 1 of 40 escalator windows (26 -> 27), gives a "
                                  "wrong direction on fresh down23w and false 'up' calls on "
                                  "kerb-s1 and approach-down-s1, and the tracker's update "
                                  "costs 2-3x the CPU (issue 5, session 7)")
    incline_stride_px: int = _c(8, lo=1, hi=100, doc="grid step of the incline map (640x480 "
                                "px, scaled)")
    incline_block: int = _c(4, lo=2, hi=100, doc="block of grid pixels (rows and columns) whose "
                            "points give one incline")
    incline_min_share: float = _c(0.25, lo=0.0, hi=1.0, doc="valid share of such a block")
    incline_max_resid_m: float = _c(0.1, lo=0.0, hi=10.0, doc="RMS distance of its points "
                                    "from the fitted incline (along the rays) at most this plus")
    incline_resid_rel: float = _c(0.004, lo=0.0, hi=10.0, doc="this times its depth squared "
                                  "(stereo noise), m / m^2")
    incline_max_depth_m: float = _c(8.5, lo=0.1, hi=100.0, doc="its mean depth at most this")
    incline_min_cells: int = _c(3, lo=1, hi=100000,
                                doc="grid pixels of inclined blocks that make a region")
    incline_max_regions: int = _c(2, lo=0, hi=100, doc="regions from inclines per frame")
    incline_cover: float = _c(0.5, lo=0.0, hi=1.0, doc="an inclined region covering this "
                              "share of a region already there (of the smaller) is that region")
    incline_rise_confirm: bool = _c(True, doc="a region the inclines started (even once a "
                                    "candidate joins it) is called moving only when the steps' "
                                    "rise agrees with its direction, while its flight class "
                                    "comes from its inclines (as edge_rise_confirm; without: "
                                    "fresh2 1 wrong direction, 1 fixed flight; ended by a "
                                    "candidate joining: a false call on crossing-s1)")
    cand_rise_confirm: bool = _c(False, doc="a candidate's region whose flight class comes "
                                 "from its inclines is called moving only when the steps' "
                                 "rise agrees with its direction (as incline_rise_confirm for "
                                 "the regions the inclines start): the steps of an escalator "
                                 "running along its incline rise or sink at v sin(incline)"
                                 ". Off (session 17, lead): on the 22 blind sets b9-b30 every "
                                 "fixed-flight call is gone (3 -> 0/440; blind14, blind24, "
                                 "blind30) but 790 -> 777/880 recognised and 193 first right "
                                 "calls later, none earlier (the rise needs its own t over "
                                 "the window); tuning sets 211 -> 208/232 "
                                 "(escalator_s17_lead_cand_rise_confirm.json)")
    tread_candidates: bool = _c(True, doc="regions are also started on sets of tread lines "
                                "found at full resolution with a metric length limit "
                                "(assistant/detect/tread_lines.py: an escalator seen from 4-6 m, "
                                "whose short, tightly stacked tread lines the Hough candidates "
                                "lose; issue 5). On since session 11 with rail_flights, "
                                "rail_descending and tread_level_confirm_3d: on the blind sets "
                                "(seeds 90-99, 300-329, never tuned on; 160 escalator windows) "
                                "100 -> 128 recognised within 1.5 s, 0 wrong directions, fixed "
                                "flights called escalators 0 -> 1 of 80; the tracker's update "
                                "costs more than issue 5's 5 ms median then (docs/status.md)")
    tread_belt_min_m: float = _c(0.3, lo=0.05, hi=5.0, doc="a tread line is at least this long "
                                 "at its depth (half the narrowest belt, 0.6 m: the bright tread "
                                 "lines of a 0.6 m belt measured 0.30-0.49 m at 5-6 m; 0.4 "
                                 "found one of the nine no-region windows of fresh2, 0.3 five)")
    tread_belt_max_m: float = _c(1.2, lo=0.1, hi=20.0, doc="and at most this long (the widest "
                                 "belt, 1.0 m, and its edges: a floor's tile joints are longer)")
    tread_max_depth_m: float = _c(8.0, lo=0.5, hi=100.0, doc="tread lines at most this far "
                                  "(median depth along the line; with tread_belt_min_m it sets "
                                  "the shortest line in pixels)")
    tread_min_depth_m: float = _c(3.5, lo=0.0, hi=100.0, doc="and at least this far (nearer, "
                                  "the Hough candidates see the steps; 0: cache4 got two new "
                                  "fixed flights called moving, approach-up 11 and "
                                  "approach-down 8; tuned)")
    tread_noise_sigmas: float = _c(5.0, lo=0.5, hi=100.0, doc="a tread edge's Sobel response "
                                   "is at least this many robust noise sigmas of the image")
    tread_max_regions: int = _c(2, lo=0, hi=100, doc="regions from tread lines per frame")
    tread_rise_confirm: bool = _c(True, doc="a region the tread lines started (until a "
                                  "candidate joins it) is called moving only when the steps' "
                                  "rise agrees with its direction (as edge_rise_confirm; without: "
                                  "a wrong direction on fresh2 down30w and a fixed flight called "
                                  "moving, approach-up 35)")
    tread_every: int = _c(3, lo=1, hi=100, doc="tread lines are looked for on every n-th frame "
                          "(with tread_carry: every n-th frame that tests a region). Session 12, "
                          "with tread_carry, 2 and 3: cache4 / fresh / fresh2 / blind7 / blind8 "
                          "every window's outcome as with 1 (3-4 verdict times moved by one or "
                          "two frames); 2 without tread_carry lost 5 windows")
    tread_carry: bool = _c(True, doc="with tread_every > 1, only frames on which the walker's "
                           "motion was measured (a region tested) count for tread_every: on "
                           "the others (the tracker's cheap frames) tread lines are looked for "
                           "every frame; on a frame between looks the last look's regions are "
                           "placed again, moved with the walker's motion (as a static flight's "
                           "tread lines move)")
    tread_level_confirm_3d: bool = _c(True, doc="with tread_rise_confirm, a tread-line region "
                                      "whose class comes from level frames (a drop or "
                                      "rail_class beyond it, not its incline) is confirmed by "
                                      "its steps' 3D velocity along the level flight "
                                      "(motion3d_min_mps, min_t, as motion_confirm_3d) instead "
                                      "of their rise: the flat steps at a down escalator's top "
                                      "move horizontally and do not sink. Session 10, with "
                                      "tread_candidates and rail_flights on: fresh2 32 -> 35, "
                                      "fresh 36 -> 38, blind7 29 -> 30, blind8 39 -> 40 of 40, "
                                      "0 wrong, fixed flights unchanged; on with them since "
                                      "session 11 (issue 5)")


@dataclass(frozen=True)
class OdometryThresholds:
    """Visual odometry (assistant/track/odometry.py)."""

    max_features: int = _c(400, lo=10, hi=10000, doc="Shi-Tomasi corners per keyframe")
    min_features: int = _c(40, lo=4, hi=10000, doc="fewer tracked features: pose not measured")
    ransac_reproj_px: float = _c(1.0, lo=0.1, hi=50.0, doc="PnP RANSAC inlier reprojection")
    ransac_iterations: int = _c(100, lo=1, hi=10000, doc="PnP RANSAC iterations")
    max_depth_m: float = _c(8.0, lo=0.5, hi=100.0, doc="features further than this are unused")
    min_depth_m: float = _c(0.3, lo=0.0, hi=10.0, doc="features nearer than this are unused")
    smooth_rel: float = _c(0.03, lo=0.0, hi=1.0,
                           doc="5x5 depth spread / depth above which a corner is on an edge")
    corner_quality: float = _c(0.01, lo=1e-5, hi=1.0, doc="Shi-Tomasi quality level")
    min_corner_distance_px: float = _c(8.0, lo=1.0, hi=200.0, doc="Shi-Tomasi min distance")
    lk_window_px: int = _c(11, lo=5, hi=101, doc="Lucas-Kanade window")
    lk_levels: int = _c(3, lo=0, hi=8, doc="Lucas-Kanade pyramid levels")
    fb_max_px: float = _c(0.3, lo=0.01, hi=50.0, doc="forward-backward LK error limit")
    min_inliers: int = _c(15, lo=4, hi=10000, doc="PnP inliers needed for a measured pose")
    gyro_gate_deg: float = _c(0.5, lo=0.0, hi=180.0,
                              doc="PnP rotation rejected this far from the gyro prediction")
    translation_gate_m: float = _c(0.15, lo=0.0, hi=100.0,
                                   doc="PnP position rejected this far from the constant-"
                                       "velocity prediction (plus translation_gate_mps * t)")
    translation_gate_mps: float = _c(2.0, lo=0.0, hi=100.0,
                                     doc="the motion gate widens by this per second since the "
                                         "last measured pose")
    gravity_sigma_deg: float = _c(0.3, lo=0.0, hi=90.0,
                                  doc="attitude filter: noise of one frame's gravity estimate "
                                      "of quality 1, divided by the quality (0: gravity unused)")
    gyro_noise_dps_rthz: float = _c(0.02, lo=0.0, hi=10.0,
                                    doc="attitude filter: gyro rate noise density, deg/s/sqrt(Hz)"
                                        " (BMI270: 0.008)")
    gyro_bias_sigma_dps: float = _c(0.3, lo=0.0, hi=100.0,
                                    doc="attitude filter: initial gyro bias uncertainty, deg/s")
    gyro_bias_walk_dps_rts: float = _c(0.005, lo=0.0, hi=10.0,
                                       doc="attitude filter: gyro bias random walk, "
                                           "deg/s/sqrt(s)")
    no_gyro_rate_dps: float = _c(30.0, lo=0.0, hi=1000.0,
                                 doc="attitude filter: rotation rate assumed without a gyro")
    initial_attitude_sigma_deg: float = _c(1.0, lo=0.0, hi=180.0,
                                           doc="attitude filter: first frame's attitude noise")
    pnp_rot_sigma_deg: float = _c(0.05, lo=1e-4, hi=10.0,
                                  doc="attitude filter: PnP rotation noise at zero baseline")
    pnp_rot_sigma_deg_per_m: float = _c(0.5, lo=0.0, hi=100.0,
                                        doc="attitude filter: PnP rotation noise growth per "
                                            "metre from the keyframe")
    photometric_gain: bool = _c(True, doc="scale each image to the keyframe's mean gray level "
                                          "before Lucas-Kanade (auto-exposure changes)")
    pairwise_rescue: bool = _c(True, doc="a frame whose keyframe-to-frame Lucas-Kanade track "
                               "leaves fewer than min_features tracks the lost ones from the "
                               "previous frame instead (same window, levels, forward-backward "
                               "limit). Session 15 (esc-speed2): on cache4 escalator-up 14 "
                               "walking the keyframe track lost 229 of 247 features in one "
                               "frame (the near speckled floor deformed over two frames) while "
                               "a frame-to-frame track kept them; with it that pose is measured, "
                               "cache4's 3132 frame pairs have 2741 instead of 2725 measured "
                               "(keyframes 1613 / 1622), relative-pose error against the truth "
                               "unchanged (median 0.83 mm, p90 1.69 mm, 0.013 deg); "
                               "eval_vo on 8 walks: translation 0.54 % mean both, heading 0.14 "
                               "deg/10 m both (rescuing every lost track instead: heading 0.24, "
                               "climb-up 1 0.01 -> 0.64)")
    gravity_max_deg: float = _c(10.0, lo=0.0, hi=180.0,
                                doc="gravity disagreeing more than this is ignored")
    accel_velocity_gain: float = _c(0.5, lo=0.0, hi=1.0,
                                    doc="velocity: accelerometer-propagated, pulled toward the "
                                        "measured velocity by this gain per measured frame (0: "
                                        "no accelerometer; smoothed measured velocity and the "
                                        "walking model)")
    gravity_min_quality: float = _c(0.5, lo=0.0, hi=1.0,
                                    doc="attitude filter: a gravity estimate of lower quality is "
                                        "not used (its noise is gravity_sigma_deg / quality)")
    gravity_default_quality: float = _c(0.3, lo=0.001, hi=1.0,
                                        doc="attitude filter: the quality assumed when the "
                                            "caller passes none (0.3 with gravity_sigma_deg 0.3: "
                                            "1 deg, the weighting of sessions 4-5)")
    keyframe_keep: float = _c(0.5, lo=0.0, hi=1.0,
                              doc="new keyframe when fewer than this share of features remain")
    keyframe_max_m: float = _c(1.0, lo=0.01, hi=100.0, doc="new keyframe after this motion")
    keyframe_max_deg: float = _c(20.0, lo=0.1, hi=180.0, doc="new keyframe after this rotation")
    keyframe_depth_window_px: int = _c(7, lo=1, hi=31,
                                       doc="keyframe depth averaged in 1/Z over this window")
    keyframe_retry_frames: int = _c(3, lo=0, hi=1000,
                                    doc="a frame whose pose is not measured keeps the keyframe "
                                        "(while its features are tracked) for up to this many "
                                        "frames in a row (0: new keyframe at once)")
    bob_min_hz: float = _c(1.2, lo=0.1, hi=10.0,
                           doc="walking model: lowest step frequency of the head bob fitted")
    bob_max_hz: float = _c(2.6, lo=0.1, hi=10.0,
                           doc="walking model: highest step frequency of the head bob fitted")
    vertical_window_s: float = _c(1.2, lo=0.0, hi=10.0,
                                  doc="walking model: the predicted vertical velocity is the "
                                      "slope of the measured heights over this window (the head "
                                      "bob averages out; 0: constant velocity)")


@dataclass(frozen=True)
class LineMapThresholds:
    """Harms et al. 2015, Sec. III D (assistant/track/line_map.py)."""

    n_min: int = _c(3, lo=1, hi=1000, doc="detections needed within T_p frames")
    t_p_frames: int = _c(15, lo=1, hi=10000, doc="T_p")
    d_min_m: float = _c(0.2, lo=0.0, hi=10.0, doc="min distance of a new track to the others")
    associate_max_m: float = _c(0.15, lo=0.0, hi=10.0,
                                doc="max distance of a detection to the track line")
    associate_max_deg: float = _c(10.0, lo=0.0, hi=90.0,
                                  doc="max angle between a detection and the track")
    associate_max_gap_m: float = _c(0.5, lo=0.0, hi=10.0,
                                    doc="max gap along the line between detection and track")
    filter: Literal["mean", "weighted_mean", "kalman"] = _c(
        "weighted_mean", doc="track parameter filter: the paper's running average, the same "
        "weighted by stereo depth noise, or a filterpy Kalman filter")
    min_length_m: float = _c(0.1, lo=0.0, hi=10.0, doc="shorter detections are ignored")
    meas_sigma0_m: float = _c(0.01, lo=1e-4, hi=1.0, doc="edge noise at zero depth")
    meas_sigma_quad: float = _c(0.004, lo=0.0, hi=1.0,
                                doc="edge noise growth sigma = k * depth^2 (1/m)")
    process_sigma_m: float = _c(0.002, lo=0.0, hi=1.0, doc="Kalman: per-frame position drift")
    process_sigma_deg: float = _c(0.05, lo=0.0, hi=10.0, doc="Kalman: per-frame direction drift")
    clip_margin_px: float = _c(15.0, lo=0.0, hi=500.0,
                               doc="end points this close to the border are clipped by the view")
    clip_depth_band_m: float = _c(0.3, lo=0.0, hi=10.0,
                                  doc="end points this close to view_max_depth_m are clipped")
    view_min_depth_m: float = _c(0.4, lo=0.0, hi=10.0, doc="field of view: nearest depth")
    view_max_depth_m: float = _c(6.0, lo=0.5, hi=50.0,
                                 doc="field of view: furthest depth (the edge detector's range)")
    view_margin_px: float = _c(10.0, lo=0.0, hi=500.0, doc="field of view: border margin")
    view_context_m: float = _c(0.3, lo=0.0, hi=5.0,
                               doc="field of view: an edge needs this much below it in the "
                                   "image (a riser and the filter support) to be seen")
    max_tracks: int = _c(200, lo=0, hi=100000, doc="oldest tracks dropped above this (0 = no cap)")
    merge_m: float = _c(0.1, lo=0.0, hi=10.0,
                        doc="tracks that converge closer than this are merged (0 = never)")
    merge_max_gap_m: float = _c(0.5, lo=0.0, hi=10.0,
                                doc="collinear tracks this close along the line are merged")
    extent: Literal["union", "median"] = _c(
        "union", doc="track extent: union of the observed ends, or their median (session 1)")
    extent_support: int = _c(2, lo=1, hi=8,
                             doc="union: an end is the k-th most extreme observed end")
    width_quantile: float = _c(0.75, lo=0.0, hi=1.0,
                               doc="LineTrack.width_ends: each end this quantile of the track's "
                                   "observed ends, outwards (the stair model's width; 0: the "
                                   "extent's ends)")
    direction_weight_length: bool = _c(
        True, doc="weighted_mean: each detection's direction weighted by its squared length too "
                  "(a line's direction error grows as noise / length; session 7)")


@dataclass(frozen=True)
class StairModelThresholds:
    """Harms et al. 2015, Sec. III E (assistant/track/stair_model.py)."""

    dh_step_m: float = _c(0.25, lo=0.0, hi=2.0, doc="Δh_step")
    do_step_deg: float = _c(10.0, lo=0.0, hi=90.0, doc="Δo_step")
    dh_stair_m: float = _c(0.05, lo=0.0, hi=2.0, doc="Δh_stair")
    do_stair_deg: float = _c(10.0, lo=0.0, hi=90.0, doc="Δo_stair")
    min_steps: int = _c(2, lo=1, hi=100, doc="steps needed to report a staircase")
    max_range_m: float = _c(8.0, lo=0.5, hi=50.0)
    landing_min_m: float = _c(0.6, lo=0.1, hi=10.0, doc="tread longer than this is a landing")
    landing_max_m: float = _c(3.0, lo=0.1, hi=20.0, doc="longest landing joining two flights")
    riser_min_m: float = _c(0.10, lo=0.0, hi=1.0,
                            doc="smallest riser of a step (building codes: 0.10-0.22 m)")
    tread_min_m: float = _c(0.15, lo=0.0, hi=2.0, doc="shortest tread of a step")
    tread_tol_m: float = _c(0.06, lo=0.0, hi=2.0, doc="tread deviation allowed within a flight")
    min_overlap_m: float = _c(0.2, lo=0.0, hi=10.0, doc="lateral overlap of consecutive edges")
    pair_max_offset_m: float = _c(0.08, lo=0.0, hi=1.0,
                                  doc="horizontal offset of a concave edge below its nosing")
    max_edge_tilt_deg: float = _c(10.0, lo=0.0, hi=90.0, doc="edges must be this horizontal")
    min_edge_length_m: float = _c(0.25, lo=0.0, hi=10.0, doc="shorter tracks are ignored")
    min_track_detections: int = _c(3, lo=1, hi=1000,
                                   doc="an out-of-view track is used with this many detections")
    on_stairs_margin_m: float = _c(0.1, lo=0.0, hi=2.0, doc="walker on the flight beyond this")
    direction_band_m: float = _c(0.6, lo=0.0, hi=5.0,
                                 doc="near the flight's ends, direction from the facing side")
    step_passed_m: float = _c(0.0, lo=-1.0, hi=1.0,
                              doc="a step is passed once the camera is this far beyond its edge")
    confident_detections: int = _c(8, lo=1, hi=1000, doc="detections for full track confidence")
    complete_range_m: float = _c(5.0, lo=0.5, hi=50.0,
                                 doc="flights reaching further may have more steps unseen")
    riser_sigma_ok_m: float = _c(0.01, lo=1e-4, hi=1.0, doc="riser std error of half confidence")
    join_relax: float = _c(1.3, lo=1.0, hi=10.0,
                           doc="tolerance factor when joining fragments of one flight")
    noise_k: float = _c(2.0, lo=0.0, hi=10.0,
                        doc="flight tolerances widen by this times the tracks' standard error")
    min_overlap_frac: float = _c(0.5, lo=0.0, hi=1.0,
                                 doc="lateral overlap of consecutive edges / shorter length")
    up_min_pairs: int = _c(1, lo=0, hi=100,
                           doc="nosing + concave pairs (Harms' steps) an up flight needs")
    camera_height_m: float = _c(1.6, lo=0.1, hi=3.0,
                                doc="camera above the walker's floor, when no floor is given")
    first_step_window_m: list = _c([-0.4, 0.8],
                                   doc="first step height above the floor estimate (min, max)")
    kerbs: bool = _c(True, doc="report a lone step at the floor (kerb) as a one-step staircase")
    kerb_riser_m: list = _c([0.08, 0.25], doc="riser of a kerb / single step up (min, max)")
    kerb_floor_tol_m: float = _c(0.2, lo=0.0, hi=2.0,
                                 doc="a kerb's floor-side edge within this of the floor")
    kerb_min_length_m: float = _c(0.8, lo=0.0, hi=100.0, doc="shortest edge taken as a kerb")
    kerb_min_detections: int = _c(8, lo=1, hi=1000, doc="detections a kerb's edge track needs")
    kerb_max_distance_m: float = _c(6.0, lo=0.5, hi=50.0, doc="kerbs further away are not said")
    width_support: int = _c(2, lo=0, hi=100, doc="width: lateral extent spanned by the nosings, "
                            "each side the k-th most extreme end (0: median nosing length)")
    kerb_max_approach_deg: float = _c(45.0, lo=0.0, hi=90.0,
                                      doc="a lone step must be this square to the heading")
    kerb_min_drop_heights: int = _c(3, lo=1, hi=1000,
                                    doc="detections with a drop height a lone drop needs")
    drop_flight_max_m: float = _c(3.0, lo=0.0, hi=10.0,
                                  doc="a lone drop up to this deep is a step down (a kerb, "
                                      "the top of a flight seen to its foot)")
    behind_deg: float = _c(110.0, lo=0.0, hi=180.0,
                           doc="flights whose walking axis is further than this from the "
                               "heading are behind the walker and not reported")
    left_face_deg: float = _c(45.0, lo=0.0, hi=180.0,
                              doc="a flight just left is reported again once faced this well")
    left_forget_m: float = _c(4.0, lo=0.0, hi=50.0,
                              doc="a flight just left is forgotten this far away")
    kind_decay: float = _c(0.9, lo=0.0, hi=1.0,
                           doc="escalator evidence decays by this per recognition verdict")
    kind_min_evidence: float = _c(1.5, lo=0.0, hi=100.0,
                                  doc="recognition evidence needed to set a staircase's kind")
    drop_risers: bool = _c(True, doc="riser from local heights where they agree with the chain: "
                           "drop heights (down), nosing-corner pairs (up)")
    kerb_drop_alone: bool = _c(False, doc="a lone drop edge at the floor is a kerb down (the "
                               "drop height is not measured: false reports at wall bases)")
    lone_hold: bool = _c(True, doc="a lone step is not said while tracks suggest a next step "
                         "beyond it, nor a lone step up before the floor beyond it is in range")
    lone_beyond_deg: float = _c(20.0, lo=0.0, hi=90.0,
                                doc="orientation gate of the next-step evidence (young tracks)")
    lone_clear_range_m: float = _c(5.0, lo=0.0, hi=50.0,
                                   doc="a lone step up is said once the floor landing_min_m "
                                       "beyond it is this close (the detector sees it)")
    young_extend: int = _c(2, lo=0, hi=20, doc="at most this many not-yet-valid nosing tracks "
                           "continuing a flight exactly (one riser, one tread) extend its count "
                           "at its far end (0: valid tracks only)")
    kerb_keep_m: float = _c(1.5, lo=0.0, hi=10.0, doc="a lone step this close, out of view "
                            "at the image bottom but seen within T_p frames, is still said")
    orient_noise_k: float = _c(2.0, lo=0.0, hi=10.0, doc="Δo_stair widens by this times the "
                               "two tracks' orientation standard errors (0: Δo_stair only)")
    orient_sigma0_m: float = _c(0.01, lo=0.0, hi=1.0, doc="orientation error model: end-point "
                                "noise at zero distance (the line map's meas_sigma0_m)")
    orient_sigma_quad: float = _c(0.004, lo=0.0, hi=1.0, doc="orientation error model: end-"
                                  "point noise growth k z^2 (the line map's meas_sigma_quad)")
    orient_max_deg: float = _c(20.0, lo=0.0, hi=90.0,
                               doc="widest orientation difference a link may have")
    bridge_gaps: bool = _c(True, doc="two chains one unseen nosing apart (two risers, two "
                           "treads) are one flight when a track marks the missing step")
    gap_evidence_m: float = _c(0.12, lo=0.0, hi=1.0,
                               doc="that track within this of the missing nosing (or its foot)")
    distance_full_width: bool = _c(True, doc="distance and bearing to the first step's edge "
                                   "widened to the flight's lateral extent (False: to the part "
                                   "of its nosing tracked)")
    floor_beyond_flight: bool = _c(True, doc="on a flight, lone steps and the next flight are "
                                   "tested against the floor at its far end (False: against "
                                   "the step the walker stands on)")
    chain_trim: bool = _c(True, doc="a chain that does not fit a next nosing is trimmed from "
                          "its lowest edge until it does (False: the link is dropped)")
    young_drop_check: bool = _c(True, doc="a nosing whose measured drop height is less than "
                                "the flight's riser minus Δh_stair neither extends a flight down "
                                "(young tracks) nor stays its lowest step")
    complete_min_frames: int = _c(6, lo=1, hi=1000, doc="count complete: frames the places of "
                                  "a next step beyond each end of a flight must have been in "
                                  "view with no track there (StairModel, camera given)")
    complete_min_depth_m: float = _c(1.5, lo=0.0, hi=50.0,
                                     doc="count complete: such a place counts as seen this far "
                                         "(depth; nearer, at the image bottom, the detector finds "
                                         "38-79 % of the nosings in view)")
    complete_max_depth_m: float = _c(4.5, lo=0.5, hi=50.0,
                                     doc="count complete: and this near (beyond 4.5 m the "
                                         "detector finds 60 % (down) - 80 % (up) of the nosings "
                                         "in view per frame, beyond 5 m 37-58 %)")
    complete_min_rows: float = _c(6.0, lo=0.0, hi=100.0, doc="count complete: image rows "
                                  "between an end nosing and the next-step place (the detector "
                                  "needs the tread between two nosings to separate them)")
    complete_min_len_m: float = _c(0.3, lo=0.0, hi=10.0,
                                   doc="count complete: visible length of the next-step place")
    complete_p_miss: float = _c(0.5, lo=0.0, hi=1.0, doc="count complete: chance the detector "
                                "misses a nosing in view on one frame (confidence 1 - p^frames)")
    complete_end_detected: bool = _c(True, doc="count complete: a frame counts for an end only "
                                     "when that end's nosing was detected on it")
    complete_floor_check: bool = _c(True, doc="count complete: approaching a flight from its "
                                    "floor, the near end is seen only when the first step is at "
                                    "that floor (one riser above it going up, at it going down)")
    complete_floor_min_m: float = _c(0.8, lo=0.0, hi=10.0, doc="count complete: that floor "
                                     "test only while the first step is this far (nearer, the "
                                     "walker may be stepping onto an unseen first step)")


@dataclass(frozen=True)
class EscalatorContextThresholds:
    """Escalator footprints kept across frames (assistant/track/escalator_context.py)."""

    hold_s: float = _c(20.0, lo=0.0, hi=600.0,
                       doc="a recognised escalator unseen this long is forgotten")
    length_m: float = _c(14.0, lo=0.5, hi=100.0,
                         doc="footprint length along the axis beyond the first step")
    before_m: float = _c(1.5, lo=0.0, hi=10.0,
                         doc="footprint length before the first step (entry comb, flat steps)")
    lateral_margin_m: float = _c(0.75, lo=0.0, hi=10.0,
                                 doc="footprint half width beyond the escalator's own")
    axis_tol_deg: float = _c(30.0, lo=0.0, hi=180.0,
                             doc="a staircase's axis must agree this well to be absorbed")
    default_width_m: float = _c(1.0, lo=0.1, hi=10.0, doc="width when the model has none")
    riding_after_m: float = _c(-0.6, lo=-10.0, hi=10.0,
                               doc="the walker past this (along the axis from the first step) "
                                   "is riding")
    board_m: float = _c(0.8, lo=0.0, hi=10.0,
                        doc="the walker this near the entry is at it (waiting or boarding; "
                            "rides only on evidence: on_steps_m, carried_rise_m)")
    on_steps_m: float = _c(0.6, lo=0.0, hi=10.0,
                           doc="the walker this near the entry (the incline's first step edge) "
                               "stands on the moving steps: riding (the flat steps beyond the "
                               "comb run >= 0.8 m, EN 115-1)")
    carried_rise_m: float = _c(0.1, lo=0.0, hi=10.0,
                               doc="the walker at the entry whose height changed this much in "
                                   "the escalator's direction is carried: riding")
    frozen_s: float = _c(2.0, lo=0.0, hi=600.0,
                         doc="the walker within before_m of the entry while the escalator's "
                             "steps carry no motion evidence this long moves with them: riding")
    level_change_m: float = _c(0.3, lo=0.0, hi=10.0,
                               doc="the walker within before_m of the entry whose height is "
                                   "this far off the floor they approached on (the odometry "
                                   "follows the moving steps): riding")
    level_ref_m: float = _c(2.5, lo=0.0, hi=50.0,
                            doc="the floor's height is taken while the walker is further than "
                                "this before the entry")
    still_s: float = _c(1.0, lo=0.0, hi=60.0,
                        doc="the walker off the level (level_change_m) rides once the odometry "
                            "keeps them still this long (a waiter's odometry that follows the "
                            "steps keeps drifting)")
    still_tol_m: float = _c(0.1, lo=0.0, hi=10.0, doc="still: within this of where it was")
    beside_m: float = _c(4.0, lo=0.0, hi=50.0,
                         doc="a single step down outside a down escalator's footprint, this "
                             "far from its axis beyond its half width, is the upper floor's "
                             "edge beside it: said as a drop")
    beside_level_m: float = _c(0.5, lo=0.0, hi=10.0,
                               doc="... when it lies this near the level of the entry")
    ride_max_s: float = _c(60.0, lo=0.0, hi=3600.0,
                           doc="a ride ends this long after boarding (the odometry sees a rider "
                               "standing still)")


@dataclass(frozen=True)
class SpeechThresholds:
    """Announcement policy (assistant/speech/policy.py)."""

    danger_distance_m: float = _c(1.5, lo=0.0, hi=20.0)
    distance_marks_m: list = _c([3.0, 2.0, 1.0], doc="distances whose crossing is re-announced")
    repeat_interval_s: float = _c(8.0, lo=0.0, hi=600.0)
    min_gap_s: float = _c(1.5, lo=0.0, hi=60.0)
    invalid_depth_fraction: float = _c(0.7, lo=0.0, hi=1.0,
                                       doc="above this, say 'depth unreliable'")
    riding_invalid_depth_fraction: float = _c(0.9, lo=0.0, hi=1.0,
                                              doc="... while riding an escalator (its "
                                                  "balustrades give no depth)")
    depth_hysteresis: float = _c(0.1, lo=0.0, hi=1.0,
                                 doc="valid fraction must recover this much to clear the warning")
    uncertainty_hold_s: float = _c(0.5, lo=0.0, hi=60.0,
                                   doc="depth must stay unreliable this long before it is said")
    distance_hysteresis_m: float = _c(0.25, lo=0.0, hi=5.0,
                                      doc="back-off past a mark needed before it is said again")
    bearing_slight_deg: float = _c(10.0, lo=0.0, hi=90.0, doc="from here: 'slightly left'")
    bearing_side_deg: float = _c(35.0, lo=0.0, hi=180.0, doc="from here: 'on your left'")
    steps_left_marks: list = _c([5, 3, 2], doc="steps left that are said (normal verbosity)")
    min_confidence: float = _c(0.0, lo=0.0, hi=1.0, doc="staircases below this are not said")
    left_flight_guard_s: float = _c(10.0, lo=0.0, hi=600.0,
                                    doc="a flight the walker just left is not announced again "
                                        "for this long")
    landing_lookahead_m: float = _c(4.0, lo=0.0, hi=20.0,
                                    doc="a next flight this close makes the end a landing")
    forget_after_s: float = _c(5.0, lo=0.0, hi=600.0,
                               doc="a staircase unseen this long is announced afresh")
    stale_after_s: float = _c(3.0, lo=0.1, hi=60.0,
                              doc="routine messages waiting longer than this are dropped")
    command_min_s: float = _c(0.15, lo=0.0, hi=5.0, doc="shortest utterance taken as a command")
    command_max_s: float = _c(2.0, lo=0.1, hi=10.0, doc="longest utterance taken as a command")
    command_quiet_before_s: float = _c(0.45, lo=0.0, hi=0.49,
                                       doc="quiet needed before a command's onset (at most the "
                                           "segmenter's 0.5 s pre-roll)")
    command_vote_weight: float = _c(1.0, lo=0.0, hi=50.0,
                                    doc="template distance bonus of the decoder's word (fusion)")
    command_vote_min_confidence: float = _c(0.3, lo=0.0, hi=1.0,
                                            doc="decoder posterior needed for its vote to count")
    command_max_distance: float = _c(11.0, lo=0.0, hi=1000.0,
                                     doc="fused template distance above which nothing fires")
    command_min_margin: float = _c(0.5, lo=0.0, hi=100.0,
                                   doc="fused distance lead over the next command needed to fire")
    command_template_k: int = _c(1, lo=1, hi=10,
                                 doc="nearest templates averaged per command (template matcher)")
    command_classifier_weight: float = _c(2.0, lo=0.0, hi=50.0,
                                          doc="weight of the classifier's -ln(posterior) in "
                                              "the fused command score")
    command_classifier_min_posterior: float = _c(0.0, lo=0.0, hi=1.0,
                                                 doc="classifier posterior a command needs to "
                                                     "fire")
    command_classifier_max_reject: float = _c(0.99, lo=0.0, hi=1.01,
                                              doc="classifier reject posterior from which "
                                                  "nothing fires (above 1: never)")
    command_min_confidence: float = _c(0.4, lo=0.0, hi=1.0,
                                       doc="recogniser posterior needed to act on a command")
    echo_guard_s: float = _c(0.4, lo=0.0, hi=5.0,
                             doc="recognition stays muted this long after the app's own speech")
    volume_step: float = _c(0.15, lo=0.01, hi=1.0, doc="change of volume per quieter/louder")


@dataclass(frozen=True)
class RuntimeThresholds:
    """Threaded runtime (assistant/app.py)."""

    frame_timeout_s: float = _c(1.0, lo=0.05, hi=60.0)
    reconnect_backoff_s: list = _c([0.5, 1.0, 2.0, 4.0])
    shutdown_timeout_s: float = _c(2.0, lo=0.1, hi=60.0)


@dataclass(frozen=True)
class RecognitionFilterThresholds:
    """Temporal filter of the stair classifier's class posteriors
    (assistant/track/recognition_filter.py; HMM forward recursion, Rabiner 1989, eqs. 19-20)."""

    enabled: bool = _c(True, doc="filter the classifier's verdict over the frame stream")
    switch_rate_per_s: float = _c(0.77, lo=0.0, hi=1000.0, lo_open=True,
                                  doc="rate at which the class ahead changes (h = 1 - "
                                      "exp(-rate dt); 0.77/s is h = 0.05 per frame at 15 fps)")
    reset_after_s: float = _c(2.0, lo=0.0, hi=600.0,
                              doc="a gap with no classified candidate this long restarts the "
                                  "filter from the uniform belief")


@dataclass(frozen=True)
class Thresholds:
    gravity: GravityThresholds = field(default_factory=GravityThresholds)
    edges: EdgeThresholds = field(default_factory=EdgeThresholds)
    candidates: CandidateThresholds = field(default_factory=CandidateThresholds)
    escalator: EscalatorThresholds = field(default_factory=EscalatorThresholds)
    odometry: OdometryThresholds = field(default_factory=OdometryThresholds)
    line_map: LineMapThresholds = field(default_factory=LineMapThresholds)
    stair_model: StairModelThresholds = field(default_factory=StairModelThresholds)
    escalator_context: EscalatorContextThresholds = field(
        default_factory=EscalatorContextThresholds)
    speech: SpeechThresholds = field(default_factory=SpeechThresholds)
    runtime: RuntimeThresholds = field(default_factory=RuntimeThresholds)
    recognition_filter: RecognitionFilterThresholds = field(
        default_factory=RecognitionFilterThresholds)


# --------------------------------------------------------------------------------------------
# User profile
# --------------------------------------------------------------------------------------------

ANNOUNCEMENT_TOPICS = (
    "stairs", "escalator", "kerb", "steps_left", "landing", "end_of_stairs", "uncertainty",
    "system",
)


@dataclass(frozen=True)
class UserSettings:
    """What a user can change about how the assistant talks to them."""

    name: str = "default"
    units: Literal["metric", "imperial"] = "metric"
    language: str = "en"
    verbosity: Literal["minimal", "normal", "detailed"] = "normal"
    speech_rate_wpm: int = _c(175, lo=60, hi=450)
    volume: float = _c(0.9, lo=0.0, hi=1.0)
    voice: str = ""
    announcements: dict = _c({t: True for t in ANNOUNCEMENT_TOPICS})
    vosk_model_dir: str = ""
    voice_commands: bool = True


@dataclass(frozen=True)
class Settings:
    rig: Rig
    user: UserSettings = field(default_factory=UserSettings)
    thresholds: Thresholds = field(default_factory=Thresholds)
    sources: tuple[str, ...] = ()


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_value(value: Any, tp: Any, meta: dict, where: str) -> Any:
    """Validate one scalar value against a type annotation and bounds; return it converted."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ProfileError(f"{where}: {value!r} is not allowed; use one of {list(allowed)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ProfileError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProfileError(f"{where}: expected a whole number, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProfileError(f"{where}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ProfileError(f"{where}: expected a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ProfileError(f"{where}: expected a text string, got {value!r}")
        return value
    elif tp is list or origin is list:
        if not isinstance(value, list):
            raise ProfileError(f"{where}: expected a list, got {value!r}")
        return value
    elif tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ProfileError(f"{where}: expected a table, got {value!r}")
        return value
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("lo_open") and value <= lo)):
        op = ">" if meta.get("lo_open") else ">="
        raise ProfileError(f"{where}: {value!r} is out of range; must be {op} {lo}"
                           + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and value > hi:
        raise ProfileError(f"{where}: {value!r} is out of range; must be <= {hi}"
                           + (f" and >= {lo}" if lo is not None else ""))
    return value


def build_dataclass(cls: type, data: dict, where: str, base: Any = None) -> Any:
    """Build (or update ``base`` of) dataclass ``cls`` from a TOML table, validating each key.

    Unknown keys, wrong types and out-of-range values raise ProfileError naming ``where.key``.
    """
    if not isinstance(data, dict):
        raise ProfileError(f"{where}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, raw in data.items():
        if key not in fields:
            raise ProfileError(
                f"{where}: unknown key {key!r}; allowed keys are {sorted(fields)}")
        f = fields[key]
        tp = hints[key]
        if dataclasses.is_dataclass(tp):
            sub_base = getattr(base, key) if base is not None else None
            values[key] = build_dataclass(tp, raw, f"{where}.{key}", sub_base)
        else:
            values[key] = _check_value(raw, tp, dict(f.metadata), f"{where}.{key}")
    if base is not None:
        return dataclasses.replace(base, **values)
    try:
        return cls(**values)
    except TypeError as exc:
        missing = [n for n, f in fields.items() if n not in values
                   and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING]
        raise ProfileError(f"{where}: missing required keys {missing}") from exc


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ProfileError(f"{path}: profile file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML ({exc}); fix the syntax") from exc


def resolve_profile(name_or_path: str | Path, kind: Literal["rigs", "users"]) -> Path:
    """A profile name (``oakd-helmet``) or a path to a TOML file, as a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    cand = PROFILES_DIR / kind / f"{name_or_path}.toml"
    if not cand.exists():
        names = sorted(x.stem for x in (PROFILES_DIR / kind).glob("*.toml"))
        raise ProfileError(f"no {kind[:-1]} profile named {name_or_path!r}; available: {names}")
    return cand


_RIG_KEYS = {"name", "notes", "assumed", "camera", "mount", "imu", "depth", "rgb", "fps",
             "thresholds"}


def rig_from_dict(data: dict, where: str) -> Rig:
    """Build a Rig from a rig-profile table (see profiles/README.md for the layout)."""
    unknown = set(data) - _RIG_KEYS
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {sorted(unknown)}; "
                           f"allowed: {sorted(_RIG_KEYS)}")
    for key in ("name", "camera", "mount"):
        if key not in data:
            raise ProfileError(f"{where}: missing required key {key!r}")
    cam = data["camera"]
    if not isinstance(cam, dict):
        raise ProfileError(f"{where}.camera: expected a table")
    allowed_cam = {"fx", "fy", "cx", "cy", "width", "height", "baseline_m"}
    unknown = set(cam) - allowed_cam
    if unknown:
        raise ProfileError(f"{where}.camera: unknown key(s) {sorted(unknown)}; "
                           f"allowed: {sorted(allowed_cam)}")
    for key in ("fx", "fy", "cx", "cy", "width", "height"):
        if key not in cam:
            raise ProfileError(f"{where}.camera: missing required key {key!r}")
    width = _check_value(cam["width"], int, {"lo": 16, "hi": 10000}, f"{where}.camera.width")
    height = _check_value(cam["height"], int, {"lo": 16, "hi": 10000}, f"{where}.camera.height")
    fx = _check_value(cam["fx"], float, {"lo": 0.0, "lo_open": True, "hi": 1e5},
                      f"{where}.camera.fx")
    fy = _check_value(cam["fy"], float, {"lo": 0.0, "lo_open": True, "hi": 1e5},
                      f"{where}.camera.fy")
    cx = _check_value(cam["cx"], float, {"lo": 0.0, "hi": float(width)}, f"{where}.camera.cx")
    cy = _check_value(cam["cy"], float, {"lo": 0.0, "hi": float(height)}, f"{where}.camera.cy")
    baseline = _check_value(cam.get("baseline_m", 0.0), float, {"lo": 0.0, "hi": 5.0},
                            f"{where}.camera.baseline_m")
    mount = data["mount"]
    if not isinstance(mount, dict):
        raise ProfileError(f"{where}.mount: expected a table")
    unknown = set(mount) - {"kind", "height_m", "pitch_deg"}
    if unknown:
        raise ProfileError(f"{where}.mount: unknown key(s) {sorted(unknown)}; "
                           "allowed: ['height_m', 'kind', 'pitch_deg']")
    kind = _check_value(mount.get("kind", "helmet"), Literal["helmet", "chest"], {},
                        f"{where}.mount.kind")
    height_m = _check_value(mount.get("height_m", 1.7), float,
                            {"lo": 0.1, "hi": 3.0}, f"{where}.mount.height_m")
    pitch = _check_value(mount.get("pitch_deg", 20.0), float, {"lo": -90.0, "hi": 90.0},
                         f"{where}.mount.pitch_deg")
    imu = data.get("imu", {})
    if not isinstance(imu, dict):
        raise ProfileError(f"{where}.imu: expected a table")
    unknown = set(imu) - {"present", "rate_hz", "imu_to_cam"}
    if unknown:
        raise ProfileError(f"{where}.imu: unknown key(s) {sorted(unknown)}; "
                           "allowed: ['imu_to_cam', 'present', 'rate_hz']")
    has_imu = _check_value(imu.get("present", False), bool, {}, f"{where}.imu.present")
    rate = _check_value(imu.get("rate_hz", 200.0), float, {"lo": 1.0, "hi": 5000.0},
                        f"{where}.imu.rate_hz")
    r = imu.get("imu_to_cam", [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    if (not isinstance(r, list) or len(r) != 9
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)):
        raise ProfileError(f"{where}.imu.imu_to_cam: expected a list of 9 numbers "
                           "(a row-major 3x3 rotation)")
    import numpy as np

    rm = np.asarray(r, dtype=np.float64).reshape(3, 3)
    if (not np.allclose(rm @ rm.T, np.eye(3), atol=1e-3)
            or not np.isclose(np.linalg.det(rm), 1.0, atol=1e-3)):
        raise ProfileError(f"{where}.imu.imu_to_cam: not a rotation matrix "
                           "(must be orthonormal with determinant +1)")
    depth = data.get("depth", {})
    if not isinstance(depth, dict):
        raise ProfileError(f"{where}.depth: expected a table")
    unknown = set(depth) - {"min_m", "max_m"}
    if unknown:
        raise ProfileError(f"{where}.depth: unknown key(s) {sorted(unknown)}; "
                           "allowed: ['max_m', 'min_m']")
    dmin = _check_value(depth.get("min_m", 0.2), float, {"lo": 0.0, "hi": 100.0},
                        f"{where}.depth.min_m")
    dmax = _check_value(depth.get("max_m", 10.0), float, {"lo": 0.0, "lo_open": True,
                                                         "hi": 200.0}, f"{where}.depth.max_m")
    if dmax <= dmin:
        raise ProfileError(f"{where}.depth: max_m ({dmax}) must be greater than min_m ({dmin})")
    rgb = data.get("rgb", {})
    if not isinstance(rgb, dict) or set(rgb) - {"present"}:
        raise ProfileError(f"{where}.rgb: expected a table with only the key 'present'")
    has_rgb = _check_value(rgb.get("present", False), bool, {}, f"{where}.rgb.present")
    fps = _check_value(data.get("fps", 15.0), float, {"lo": 0.5, "hi": 1000.0}, f"{where}.fps")
    name = _check_value(data["name"], str, {}, f"{where}.name")
    return Rig(
        name=name,
        camera=CameraModel(fx, fy, cx, cy, width, height, baseline),
        mount=Mount(kind, height_m, pitch),
        imu_to_cam=tuple(float(v) for v in r),
        depth_min_m=dmin,
        depth_max_m=dmax,
        has_rgb=has_rgb,
        has_imu=has_imu,
        imu_rate_hz=rate,
        fps=fps,
        assumed=_check_value(data.get("assumed", False), bool, {}, f"{where}.assumed"),
        notes=_check_value(data.get("notes", ""), str, {}, f"{where}.notes"),
    )


def rig_to_dict(rig: Rig) -> dict:
    """The inverse of :func:`rig_from_dict` (used to embed a rig in walk metadata)."""
    c = rig.camera
    return {
        "name": rig.name,
        "notes": rig.notes,
        "assumed": rig.assumed,
        "fps": rig.fps,
        "camera": {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width,
                   "height": c.height, "baseline_m": c.baseline_m},
        "mount": {"kind": rig.mount.kind, "height_m": rig.mount.height_m,
                  "pitch_deg": rig.mount.pitch_deg},
        "imu": {"present": rig.has_imu, "rate_hz": rig.imu_rate_hz,
                "imu_to_cam": list(rig.imu_to_cam)},
        "depth": {"min_m": rig.depth_min_m, "max_m": rig.depth_max_m},
        "rgb": {"present": rig.has_rgb},
    }


def load_rig(name_or_path: str | Path) -> Rig:
    path = resolve_profile(name_or_path, "rigs")
    data = _read_toml(path)
    return rig_from_dict(data, str(path))


def load_settings(
    rig: str | Path | Rig = "oakd-helmet",
    user: str | Path | None = "default",
    overrides: list[str | Path] | None = None,
) -> Settings:
    """Build the validated Settings from a rig profile, a user profile and override files.

    Any of the files may hold a ``[thresholds.<section>]`` table; later files win.
    """
    sources: list[str] = []
    thresholds = Thresholds()
    if isinstance(rig, Rig):
        rig_obj = rig
    else:
        rpath = resolve_profile(rig, "rigs")
        rdata = _read_toml(rpath)
        rig_obj = rig_from_dict(rdata, str(rpath))
        if "thresholds" in rdata:
            thresholds = build_dataclass(Thresholds, rdata["thresholds"],
                                         f"{rpath}: thresholds", thresholds)
        sources.append(str(rpath))
    user_obj = UserSettings()
    if user is not None:
        upath = resolve_profile(user, "users")
        udata = _read_toml(upath)
        th = udata.pop("thresholds", None)
        user_obj = build_dataclass(UserSettings, udata, str(upath), user_obj)
        bad = set(user_obj.announcements) - set(ANNOUNCEMENT_TOPICS)
        if bad:
            raise ProfileError(f"{upath}: announcements: unknown topic(s) {sorted(bad)}; "
                               f"allowed: {list(ANNOUNCEMENT_TOPICS)}")
        for k, v in user_obj.announcements.items():
            if not isinstance(v, bool):
                raise ProfileError(f"{upath}: announcements.{k}: expected true or false")
        merged = {t: True for t in ANNOUNCEMENT_TOPICS} | dict(user_obj.announcements)
        user_obj = dataclasses.replace(user_obj, announcements=merged)
        if th is not None:
            thresholds = build_dataclass(Thresholds, th, f"{upath}: thresholds", thresholds)
        sources.append(str(upath))
    for extra in overrides or []:
        epath = Path(extra)
        edata = _read_toml(epath)
        unknown = set(edata) - {"thresholds"}
        if unknown:
            raise ProfileError(f"{epath}: an override file may only hold [thresholds.*] tables; "
                               f"found {sorted(unknown)}")
        thresholds = build_dataclass(Thresholds, edata.get("thresholds", {}),
                                     f"{epath}: thresholds", thresholds)
        sources.append(str(epath))
    return Settings(rig=rig_obj, user=user_obj, thresholds=thresholds, sources=tuple(sources))
