"""Stair edges as 3D line segments from a depth image (Harms et al. 2015, Sec. III A-C).

Harms, Rehder, Schwarze, Lauer, "Detection of Ascending Stairs using Stereo Vision", IROS 2015:

- Sec. III A: normals (:mod:`assistant.detect.normals`) and the gravity-aligned orientation
  image I_δ, eq. 1 (:mod:`assistant.detect.orientation`);
- Sec. III B: the matched-filter costs C1 (concave) and C2 (convex), eqs. 2-4
  (:mod:`assistant.detect.matched_filter`), with the flat half of the template foreshortened
  like a tread (beyond the paper, ``EdgeThresholds.foreshortened_window``);
- Sec. III C (this module): each cost image is thresholded with Otsu's method (capped by
  ``max_cost`` so that a scene without any step does not get a threshold inside the noise),
  connected regions are found by border following (Suzuki-Abe, ``cv2.findContours``) and
  regions under the minimum size S_e are dropped. Each region is rotated to its principal axis;
  along that axis the pixel of minimum cost in each column gives one edge point. The point chain
  is split by the iterative end-point fit (Ramer-Douglas-Peucker) and each piece is refined by a
  least-squares (total least squares) line fit. The points of a piece are back-projected with
  their depth and a robust 3D line fit gives the segment, labelled convex or concave, with its
  length, its orientation and its height above the floor in the gravity frame. Beyond the
  paper, the segment is then re-placed where the horizontal and vertical surfaces on its two
  sides meet (:func:`refine_with_planes`), which removes the pixel-quantisation error of the
  column minima on foreshortened treads.

Beyond the paper: drop edges of descending stairs (:mod:`assistant.detect.drops`) go through the
same region / RDP / fit chain and are labelled ``"drop"``.

All functions are stateless; segments are returned in the camera frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from assistant.detect.drops import drop_segments
from assistant.detect.extract import (
    Piece2D,
    estimate_floor_height,
    fit_line_2d,
    fit_line_3d,
    label_regions,
    otsu_threshold,
    pieces_to_segments,
    rdp_indices,
    refine_with_planes,
    region_pieces,
    sample_points,
    unstride,
)
from assistant.detect.matched_filter import matched_filter_costs, window_maps
from assistant.detect.normals import normal_components, points_and_height, sanitize_depth
from assistant.detect.orientation import orientation_from_components, unit_gravity
from assistant.detect.step_support import front_tread_support, trim_to_support
from assistant.sensing.stereo import depth_from_disparity
from assistant.settings import EdgeThresholds
from assistant.types import CameraModel, LineSegment3D

__all__ = [
    "EdgeResult", "Piece2D", "detect_edges", "estimate_floor_height", "fit_line_2d",
    "fit_line_3d", "label_regions", "otsu_threshold", "rdp_indices", "refine_with_planes",
    "region_pieces", "sample_points",
]


@dataclass(frozen=True)
class EdgeResult:
    """Output of :func:`detect_edges`.

    ``segments`` are in the camera frame. ``timings_ms`` has one entry per stage ("normals",
    "orientation", "costs", "extract", "drops", "total"): wall time; ``cpu_ms`` the same stages
    as CPU time of the calling thread (``time.thread_time``; less sensitive to other processes).
    ``debug`` (when asked for) holds the intermediate images: "i_delta", "c1", "c2", "mask1",
    "mask2", "mask_drop", "s_px", "height", "normals".
    """

    segments: tuple[LineSegment3D, ...]
    timings_ms: dict[str, float]
    debug: dict[str, np.ndarray] | None = None
    floor_height_m: float | None = None
    cpu_ms: dict[str, float] = field(default_factory=dict)


def detect_edges(depth_m: np.ndarray, gravity_cam: np.ndarray, camera: CameraModel,
                 th: EdgeThresholds, *, disparity_px: np.ndarray | None = None,
                 floor_height_m: float | None = None, want_debug: bool = False) -> EdgeResult:
    """Convex, concave and drop stair edges of one frame as 3D segments in the camera frame.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Depth in metres, NaN (or <= 0) invalid. May be None-like only if ``disparity_px`` is
        given (then depth = fx b / d).
    gravity_cam : ndarray, shape (3,)
        Gravity direction (pointing down) in the camera frame.
    camera : CameraModel
        Intrinsics of the depth image (``baseline_m`` needed only for disparity input).
    th : EdgeThresholds
    disparity_px : ndarray, shape (H, W), optional
        If given (and the camera has a baseline), the window of eq. 4 is ``s_p = d h_m / b``.
    floor_height_m : float, optional
        Camera height above the floor (m, > 0). If None the floor is estimated from the
        horizontal pixels (:func:`estimate_floor_height`).
    want_debug : bool
        Also return the intermediate images.

    Returns
    -------
    EdgeResult
        Segments with ``kind`` in {"convex", "concave", "drop"}, ``height_m`` above the floor,
        ``uv0``/``uv1`` image end points, ``support`` (3D inlier points) and ``residual`` (RMS
        image-line residual, px).
    """
    t_start = time.perf_counter()
    c_start = time.thread_time()
    cpu: dict[str, float] = {}
    timings: dict[str, float] = {}
    if depth_m is None:
        if disparity_px is None:
            raise ValueError("detect_edges needs depth_m or disparity_px")
        depth_m = depth_from_disparity(disparity_px, camera)
    z = sanitize_depth(depth_m)
    if z.shape != (camera.height, camera.width):
        raise ValueError(f"detect_edges: depth image is {z.shape[1]}x{z.shape[0]} but the camera "
                         f"model is {camera.width}x{camera.height}; scale the camera model")
    g = unit_gravity(gravity_cam)

    # I_δ, the costs and the masks on every ``st``-th column: the normals are already averaged
    # over ``normal_window_u_px`` columns, so this loses nothing and halves the work (st = 2)
    st = max(1, int(th.column_stride))
    t, c = time.perf_counter(), time.thread_time()
    nx, ny, nz = normal_components(z, camera, (th.normal_window_u_px, th.normal_window_px),
                                   th.max_rel_jump, disparity_px=disparity_px, stride=st)
    timings["normals"] = (time.perf_counter() - t) * 1e3
    cpu["normals"] = (time.thread_time() - c) * 1e3
    zs = np.ascontiguousarray(z[:, ::st]) if st > 1 else z
    ds = disparity_px[:, ::st] if (disparity_px is not None and st > 1) else disparity_px

    t, c = time.perf_counter(), time.thread_time()
    i_delta = orientation_from_components(nx, ny, nz, g)
    timings["orientation"] = (time.perf_counter() - t) * 1e3
    cpu["orientation"] = (time.thread_time() - c) * 1e3

    t, c = time.perf_counter(), time.thread_time()
    # eq. 4, with the flat side foreshortened like a tread (beyond eq. 4; at least one normal
    # box long: I_δ cannot resolve a shorter flat run) and the vertical side like a riser seen
    # from above (close to a flight): the three window maps in one pass
    s_px, s_flat, s_vert = window_maps(camera, th.h_m, g, depth_m=zs, disparity_px=ds,
                                       s_min=th.window_min_px, s_max=th.window_max_px,
                                       stride=st,
                                       side_min=max(th.window_min_px, th.normal_window_px),
                                       flat=th.foreshortened_window,
                                       vert=th.foreshortened_riser)
    costs = matched_filter_costs(i_delta, s_px, th.min_valid_fraction, s_flat, s_vert)
    timings["costs"] = (time.perf_counter() - t) * 1e3
    cpu["costs"] = (time.thread_time() - c) * 1e3

    t, c = time.perf_counter(), time.thread_time()
    pts3d, hs = points_and_height(z, camera, g, st)
    if floor_height_m is not None:
        floor_h: float | None = -float(floor_height_m)
    else:
        floor_h = estimate_floor_height(hs, i_delta, zs)
    masks = {}
    segments: list[LineSegment3D] = []
    with np.errstate(invalid="ignore"):
        near = zs <= th.max_depth_m  # edges further than max_depth_m are not extracted
    for name, cost, kind in (("mask1", costs.c1, "concave"), ("mask2", costs.c2, "convex")):
        thr = min(otsu_threshold(cost), th.max_cost)
        with np.errstate(invalid="ignore"):
            mask = (cost < thr) & near
        masks[name] = mask
        labels, n = label_regions(mask, max(1, th.min_region_px // st))
        pieces = unstride(region_pieces(labels, n, cost, th.rdp_epsilon_px, th.min_piece_px,
                                         subpixel=True), st)
        segs = pieces_to_segments(pieces, kind, pts3d, g, floor_h, th,  # type: ignore[arg-type]
                                  camera, s_px, st)
        if th.tread_support:
            # a step edge has a tread in front of it: drop the edges whose tread box is seen
            # to be empty space (shelf boards, book tops; :mod:`assistant.detect.step_support`)
            kept = (trim_to_support(q, front_tread_support(q.p0, q.p1, kind, z, camera, g, th,
                                                           st), th, camera, g) for q in segs)
            segs = [q for q in kept if q is not None]
        segments += segs
    timings["extract"] = (time.perf_counter() - t) * 1e3
    cpu["extract"] = (time.thread_time() - c) * 1e3

    t, c = time.perf_counter(), time.thread_time()
    dsegs, dmask = drop_segments(zs, hs, i_delta, s_px, pts3d, g, floor_h, th, camera, st, near)
    segments += dsegs
    timings["drops"] = (time.perf_counter() - t) * 1e3
    cpu["drops"] = (time.thread_time() - c) * 1e3
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    cpu["total"] = (time.thread_time() - c_start) * 1e3

    debug = None
    if want_debug:
        w = z.shape[1]

        def full(x: np.ndarray) -> np.ndarray:
            return np.repeat(x, st, axis=1)[:, :w] if st > 1 else x

        debug = {"i_delta": full(i_delta), "c1": full(costs.c1), "c2": full(costs.c2),
                 "mask1": full(masks["mask1"]), "mask2": full(masks["mask2"]),
                 "mask_drop": full(dmask), "s_px": full(s_px),
                 "height": -(pts3d @ g.astype(np.float32)),
                 "normals": full(np.stack([nx, ny, nz], axis=-1))}
    floor_out = None if floor_h is None else -floor_h
    return EdgeResult(segments=tuple(segments), timings_ms=timings, debug=debug,
                      floor_height_m=floor_out, cpu_ms=cpu)
