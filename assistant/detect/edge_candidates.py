"""Escalator test regions from the 3D stair edges (ours; complements Munoz et al. 2016, Sec. 3.1).

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016: the escalator check of Sec. 3.2 tracks Shi-Tomasi corners in a
150x50 px region around a staircase *candidate*, and the candidates of Sec. 3.1 are sets of
concurrent parallel image lines (probabilistic Hough transform). Seen from above while walking
towards it, a down escalator gives the Hough stage almost nothing: its level steps are narrow,
flat and of low contrast, and the incline falls away out of view (issue 5: 14 of 27 missed
escalator windows had no candidate on the escalator at all, although the motion test, given
the escalator's true image box, found them moving within 0.27-0.6 s).

The depth-based edge detector (Harms et al. 2015, Sec. III A-C, :mod:`assistant.detect.edges`)
sees the same scene differently: the nosings of the steps and the comb plate are convex edges,
and the end of the level part, where the incline drops away, is a drop edge. This module turns
those 3D segments into test regions of the paper's size for the escalator tracker:

1. keep the segments of the wanted kinds (``edge_kinds``) that came from the image (``uv0`` /
   ``uv1``), are at least ``edge_min_len_px`` long (640x480 pixels, scaled with the image),
   lie within ``edge_max_depth_m``, and are near horizontal in the gravity frame (3D direction
   within ``edge_max_tilt_deg`` of the horizontal plane);
2. group them greedily, longest first, with every segment whose image midpoint lies within half
   a region width horizontally and one region height vertically of the group's first (the
   stacked edges of one flight);
3. each group gives one region ``region_w_px`` x ``region_h_px`` (the paper's 150x50, scaled)
   centred on the median midpoint of its segments, clipped to the image and, with
   ``edge_clip_span``, horizontally to the segments' median extent (like
   :func:`assistant.detect.escalator.steps_region`; the edges found on an escalator are short
   pieces, and a region clipped to them sees only the level steps beside them).

The tracker then measures each region's surface (incline or level ending in a drop) exactly as
for a Hough candidate's region, and only flights are tested for motion, so a region on a floor
edge, a kerb or a shelf costs one surface measurement and is then forgotten.

Two more sources work on the depth map alone: :func:`drop_regions` (a level surface ending in a
drop) and, since session 7, :func:`incline_regions` (ours): the incline of the surface around
every grid pixel (:func:`incline_map`, the depth-profile idea of the paper's Sec. 3.3 applied as
a map, fitted so that stereo noise along the rays does not tilt a floor) and the connected
areas inclined like a flight (the tracker's own ``incline_min_deg`` .. ``incline_max_deg``)
give regions of the paper's size on the flight's steps, where the Hough lines of a tiled floor
took the candidates (issue 5).

Pure functions: no state, no file access.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from assistant.detect.hough import pixel_scale
from assistant.settings import EscalatorThresholds
from assistant.types import LineSegment3D

Box = tuple[int, int, int, int]  # u0, v0, u1, v1 (inclusive-exclusive)


def usable_edges(segments: Sequence[LineSegment3D], th: EscalatorThresholds, width: int,
                 height: int, gravity_cam: np.ndarray | None = None) -> list[LineSegment3D]:
    """The segments that may mark a flight's steps (step 1 of the module doc).

    Parameters
    ----------
    segments : sequence of LineSegment3D
        Edge detector output of one frame, camera frame (metres), with image end points.
    th : EscalatorThresholds
        ``edge_kinds``, ``edge_min_len_px``, ``edge_max_depth_m``, ``edge_max_tilt_deg``.
    width, height : int
        Image size, pixels (the pixel length threshold scales with it).
    gravity_cam : (3,) array, optional
        Gravity (down) in the camera frame; without it the tilt test is skipped.

    Returns
    -------
    list of LineSegment3D, in input order.
    """
    s = pixel_scale(width, height)
    kinds = set(th.edge_kinds)
    g = None
    if gravity_cam is not None:
        g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
        n = float(np.linalg.norm(g))
        g = g / n if n > 0 and math.isfinite(n) else None
    max_sin = math.sin(math.radians(th.edge_max_tilt_deg))
    out = []
    for sg in segments:
        if sg.kind not in kinds or sg.uv0 is None or sg.uv1 is None:
            continue
        if math.hypot(sg.uv1[0] - sg.uv0[0], sg.uv1[1] - sg.uv0[1]) < th.edge_min_len_px * s:
            continue
        p0, p1 = np.asarray(sg.p0, np.float64), np.asarray(sg.p1, np.float64)
        if not (np.isfinite(p0).all() and np.isfinite(p1).all()):
            continue
        if 0.5 * (p0[2] + p1[2]) > th.edge_max_depth_m:
            continue
        if g is not None:
            d = p1 - p0
            nd = float(np.linalg.norm(d))
            if not nd > 0 or abs(float(d @ g)) / nd > max_sin:
                continue
        out.append(sg)
    return out


def edge_regions(segments: Sequence[LineSegment3D], th: EscalatorThresholds, width: int,
                 height: int, gravity_cam: np.ndarray | None = None,
                 max_regions: int | None = None) -> list[Box]:
    """Escalator test regions from one frame's 3D stair edges (module doc, steps 1-3).

    Parameters
    ----------
    segments : sequence of LineSegment3D
        Edge detector output (camera frame, with ``uv0`` / ``uv1`` image end points).
    th : EscalatorThresholds
        Region size (``region_w_px`` x ``region_h_px``, 640x480 pixels, scaled) and the edge
        filters of :func:`usable_edges`.
    width, height : int
        Image size, pixels.
    gravity_cam : (3,) array, optional
        Gravity (down) in the camera frame (tilt test).
    max_regions : int, optional
        Keep at most this many regions (largest total edge length first); default
        ``th.edge_max_regions``.

    Returns
    -------
    list of (u0, v0, u1, v1) boxes, clipped to the image, largest groups first.
    """
    keep = usable_edges(segments, th, width, height, gravity_cam)
    if not keep:
        return []
    s = pixel_scale(width, height)
    hw, hh = th.region_w_px * s / 2.0, th.region_h_px * s / 2.0
    uv = np.array([[sg.uv0[0], sg.uv0[1], sg.uv1[0], sg.uv1[1]] for sg in keep],
                  dtype=np.float64)
    mid = 0.5 * (uv[:, :2] + uv[:, 2:])
    length = np.hypot(uv[:, 2] - uv[:, 0], uv[:, 3] - uv[:, 1])
    order = np.argsort(-length, kind="stable")
    free = np.ones(len(keep), bool)
    groups: list[tuple[float, Box]] = []
    for i in order:
        if not free[i]:
            continue
        member = free & (np.abs(mid[:, 0] - mid[i, 0]) <= hw) & (np.abs(mid[:, 1] - mid[i, 1])
                                                                   <= 2.0 * hh)
        free &= ~member
        uc = float(np.median(mid[member, 0]))
        vc = float(np.median(mid[member, 1]))
        u0, u1 = uc - hw, uc + hw
        if th.edge_clip_span:
            lo = float(np.median(np.minimum(uv[member, 0], uv[member, 2])))
            hi = float(np.median(np.maximum(uv[member, 0], uv[member, 2])))
            u0, u1 = max(uc - hw, lo), min(uc + hw, hi)
            if u1 - u0 < th.region_w_px * s / 6.0:  # a short edge: a sixth of the width
                half = th.region_w_px * s / 12.0
                u0, u1 = uc - half, uc + half
        box = (int(max(0, math.floor(u0))), int(max(0, math.floor(vc - hh))),
               int(min(width, math.ceil(u1))), int(min(height, math.ceil(vc + hh))))
        if box[2] - box[0] >= 8 and box[3] - box[1] >= 8:
            groups.append((float(length[member].sum()), box))
    groups.sort(key=lambda x: -x[0])
    n = th.edge_max_regions if max_regions is None else int(max_regions)
    return [b for _, b in groups[:n]]


def drop_regions(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray,
                 th: EscalatorThresholds, *, stride_px: int = 4,
                 max_regions: int | None = None) -> list[Box]:
    """Test regions where a level surface ends in a drop, found directly in the depth map.

    The drop edges of the edge detector need the surface beyond the edge to be seen; at the
    top of a down escalator it mostly is not (the incline falls away below the line of sight
    and the floor far below is out of range), so this is the same test as
    :func:`assistant.detect.escalator.drop_beyond`, run on a grid of the whole image instead
    of above one region. On every ``stride_px``-th row and column, a pixel is the near side of
    a drop when

    * it and the next two grid pixels below it (nearer along the surface) are valid and within
      ``drop_level_m`` of its height (gravity frame): a level surface, at least
      ``drop_min_below_m`` below the camera, at most ``drop_max_depth_m`` away (further, the
      simulated and the real stereo depth thin out, and a floor that goes on reads as a drop);
    * the three grid pixels above it are each either more than ``drop_m`` lower, or invalid
      although the level surface, continued, would be seen there within 1.3 times its depth
      (not merely beyond the depth range or above the horizon).

    Such pixels are grouped into connected runs (8-neighbourhood on the grid, after joining
    gaps of one column); a run at least ``drop_min_width_px`` wide (640x480 pixels, scaled)
    gives a region ``region_h_px`` high whose top quarter lies beyond the edge (the level
    steps just before the drop, with the drop above them for the tracker's
    :func:`~assistant.detect.escalator.drop_beyond` test), as wide as the run (at most
    ``region_w_px``), centred on its median column.

    Parameters
    ----------
    depth_m : (H, W) float depth, metres, NaN / <= 0 invalid
    K : (3, 3) camera matrix
    gravity_cam : (3,) gravity (down) in the camera frame
    th : EscalatorThresholds
    stride_px : grid step, pixels
    max_regions : keep at most this many (widest first); default ``th.edge_max_regions``

    Returns
    -------
    list of (u0, v0, u1, v1) boxes clipped to the image, widest runs first.
    """
    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    ng = float(np.linalg.norm(g))
    if not math.isfinite(ng) or ng <= 0:
        return []
    g = g / ng
    h_img, w_img = depth_m.shape
    st = int(stride_px)
    us = np.arange(st // 2, w_img, st)
    vs = np.arange(st // 2, h_img, st)
    z = depth_m[np.ix_(vs, us)].astype(np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    xn = (us - K[0, 2]) / K[0, 0]
    yn = (vs - K[1, 2]) / K[1, 1]
    # height of each ray per unit depth (gravity frame, + = up): -(ray . g)
    rise = -(xn[None, :] * g[0] + yn[:, None] * g[1] + g[2])
    hgt = rise * z
    n_r = len(vs)
    if n_r < 6:
        return []
    c = hgt[3:-2]  # candidate rows 3 .. n-3
    zc = z[3:-2]
    level = (np.isfinite(c) & (c <= -th.drop_min_below_m) & (zc <= th.drop_max_depth_m))
    for k in (1, 2):
        below = hgt[3 + k:n_r - 2 + k]
        with np.errstate(invalid="ignore"):
            level &= np.isfinite(below) & (np.abs(below - c) <= th.drop_level_m)
    for k in (1, 2, 3):
        above_h = hgt[3 - k:n_r - 2 - k]
        above_rise = rise[3 - k:n_r - 2 - k]
        with np.errstate(invalid="ignore", divide="ignore"):
            # depth at which the level surface, continued, would be seen on that row
            z_exp = np.where(above_rise < -1e-6, c / above_rise, np.inf)
            lower = np.isfinite(above_h) & (above_h < c - th.drop_m)
            unseen = ~np.isfinite(above_h) & (z_exp <= 1.3 * zc)
        level &= lower | unseen
    if not level.any():
        return []
    import cv2  # local: only needed here

    mask = level.astype(np.uint8)
    mask = cv2.dilate(mask, np.ones((1, 3), np.uint8))
    n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    s = pixel_scale(w_img, h_img)
    hw, hh = th.region_w_px * s / 2.0, th.region_h_px * s
    out: list[tuple[float, Box]] = []
    for i in range(1, n_lab):
        if stats[i, cv2.CC_STAT_WIDTH] * st < th.drop_min_width_px * s:
            continue
        rr, cc = np.nonzero((lab == i) & level)
        if len(cc) == 0:
            continue
        u_lo, u_hi = float(us[cc.min()]), float(us[cc.max()])
        width = u_hi - u_lo + st
        if width < th.drop_min_width_px * s:
            continue
        uc = float(np.median(us[cc]))
        v_edge = float(np.median(vs[rr + 3]))
        half = min(hw, max(width / 2.0, th.region_w_px * s / 12.0))
        box = (int(max(0, math.floor(uc - half))), int(max(0, math.floor(v_edge - hh / 4))),
               int(min(w_img, math.ceil(uc + half))),
               int(min(h_img, math.ceil(v_edge + 3 * hh / 4))))
        if box[2] - box[0] >= 8 and box[3] - box[1] >= 8:
            out.append((width, box))
    out.sort(key=lambda x: -x[0])
    n = th.edge_max_regions if max_regions is None else int(max_regions)
    return [b for _, b in out[:n]]


def incline_map(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray, *,
                stride_px: int = 4, block: tuple[int, int] = (8, 8)
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Incline of the surface around every grid pixel, from the depth map alone.

    The points of a block of ``block`` = (rows, columns) grid pixels (every ``stride_px``-th
    row and column) are expressed, as in :func:`assistant.detect.escalator.flight_slope`, by
    their horizontal distance along the viewing direction ``d = X . f_h`` and their height
    ``h = -X . g`` in the gravity frame. Stereo depth noise (and the disparity quantisation,
    which makes terraces of a floor) moves a point along its viewing ray only, so in a
    block's frame (``a`` along the block's mean ray in the (d, h) plane, ``p`` across it) the
    noise is in ``a`` alone, and the regression of ``a`` on ``p`` is unbiased by it (errors in
    the dependent variable only). The fitted direction, turned back into (d, h), is the
    surface's slope: a floor gives ~0 however obliquely it is seen, a flight its incline (a
    block spans a few steps, treads and risers alike), a wall facing the walker a very large
    value. The sums of d, h, d^2, d h, h^2 and of the rays over the valid points are
    box-filtered over the grid, so every block costs the same few operations.

    Parameters
    ----------
    depth_m : (H, W) float depth, metres, NaN / <= 0 invalid
    K : (3, 3) camera matrix
    gravity_cam : (3,) gravity (down) in the camera frame, any length > 0
    stride_px : grid step, pixels
    block : (rows, columns) of grid pixels in one block

    Returns
    -------
    slope : (Hg, Wg) float32
        Height over horizontal distance of the block's surface, NaN where undetermined (fewer
        than 8 valid points).
    share : (Hg, Wg) float32
        Valid share of the block's points.
    mean_z : (Hg, Wg) float32
        Mean depth of its valid points, metres.
    resid : (Hg, Wg) float32
        RMS distance of its points from the fitted line along the rays, metres (a flight:
        its steps' sawtooth and the noise; a depth edge in the block: much more).
    grid : (2, max(Hg, Wg)) int64
        Image columns (row 0) and rows (row 1) of the grid pixels, padded with -1:
        ``arange(stride_px // 2, W, stride_px)`` and the same for the rows.
    """
    import cv2  # local: only needed here

    g = np.asarray(gravity_cam, dtype=np.float64).reshape(3)
    ng = float(np.linalg.norm(g))
    h_img, w_img = depth_m.shape
    st = int(stride_px)
    us = np.arange(st // 2, w_img, st)
    vs = np.arange(st // 2, h_img, st)
    shape = (len(vs), len(us))
    grid = np.full((2, max(shape)), -1, np.int64)
    grid[0, :len(us)] = us
    grid[1, :len(vs)] = vs
    nan = np.full(shape, np.nan)
    if not math.isfinite(ng) or ng <= 0:
        return nan, np.zeros(shape), nan, nan, grid
    g = g / ng
    fh = np.array([0.0, 0.0, 1.0]) - g[2] * g
    nf = float(np.linalg.norm(fh))
    if nf < 1e-6:
        return nan, np.zeros(shape), nan, nan, grid
    fh /= nf
    z = np.array(depth_m[st // 2::st, st // 2::st], dtype=np.float32)
    ok = np.isfinite(z) & (z > 0)
    z[~ok] = 0.0
    m = ok.astype(np.float32)
    xn = ((us - K[0, 2]) / K[0, 0]).astype(np.float32)
    yn = ((vs - K[1, 2]) / K[1, 1]).astype(np.float32)
    # per unit depth: height (-ray . g) and horizontal distance (ray . f_h)
    hr = -(xn[None, :] * np.float32(g[0]) + yn[:, None] * np.float32(g[1]) + np.float32(g[2]))
    dr = xn[None, :] * np.float32(fh[0]) + yn[:, None] * np.float32(fh[1]) + np.float32(fh[2])
    h = hr * z
    d = dr * z
    kb = (int(block[1]), int(block[0]))  # cv2 ksize is (width, height)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(a, cv2.CV_32F, kb, normalize=True, borderType=cv2.BORDER_CONSTANT)

    # block means (over all its grid pixels; divided by the valid share below)
    share = box(m)
    md, mh, mz = box(d), box(h), box(z)
    mdd, mdh, mhh = box(d * d), box(d * h), box(h * h)
    cr, sr = box(dr * m), box(hr * m)  # the block's mean ray in the (d, h) plane
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.maximum(share, np.float32(1e-6))
        md, mh, mz = md / q, mh / q, mz / q
        var_d = mdd / q - md * md
        var_h = mhh / q - mh * mh
        cov = mdh / q - md * mh
        nr = np.hypot(cr, sr)
        c, s = cr / nr, sr / nr
        # a = c d + s h (along the ray), p = -s d + c h (across it)
        cs = c * s
        var_p = s * s * var_d - 2 * cs * cov + c * c * var_h
        var_a = c * c * var_d + 2 * cs * cov + s * s * var_h
        cov_ap = cs * (var_h - var_d) + (c * c - s * s) * cov
        beta = cov_ap / var_p
        good = (share * np.float32(block[0] * block[1]) >= 7.5) & (var_p > 1e-8)
        slope = np.where(good, (s * beta + c) / (c * beta - s), np.nan)
        resid = np.where(good, np.sqrt(np.maximum(var_a - beta * cov_ap, 0.0)), np.nan)
        mean_z = np.where(share > 0, mz, np.nan)
    return slope, share, mean_z, resid, grid


def incline_regions(depth_m: np.ndarray, K: np.ndarray, gravity_cam: np.ndarray,
                    th: EscalatorThresholds, *, max_regions: int | None = None
                    ) -> list[tuple[Box, int]]:
    """Test regions where the depth map shows a surface inclined like a flight.

    Hough lines are where the image has contrast, and on a floor with tiles or a texture that
    is everywhere; the escalator's steps give few of them, seen from afar or from its top
    (issue 5: in the missed windows no test region lay on the escalator). The depth map shows
    the flight's incline directly. :func:`incline_map` gives the slope around every grid pixel;
    those whose slope lies in the flight range of ``th`` (``incline_min_deg`` ..
    ``incline_max_deg``, the test the tracker applies to a region's surface), with at least
    ``incline_min_share`` of the block valid and within ``incline_max_depth_m``, are grouped
    into connected components (8-neighbourhood). A component of at least
    ``incline_min_cells`` grid pixels gives a region ``region_w_px`` x ``region_h_px`` (the
    paper's 150x50 at 640x480, scaled) centred on its centroid, clipped horizontally to the
    component's columns (the steps between an escalator's balustrades are narrower than the
    region) and to the image; its class is the sign of the median slope.

    Parameters
    ----------
    depth_m : (H, W) float depth, metres, NaN / <= 0 invalid
    K : (3, 3) camera matrix
    gravity_cam : (3,) gravity (down) in the camera frame
    th : EscalatorThresholds
    max_regions : keep at most this many (largest components first); default
        ``th.incline_max_regions``

    Returns
    -------
    list of ((u0, v0, u1, v1) box clipped to the image, component size in grid pixels),
    largest first.
    """
    import cv2  # local: only needed here

    stride_px = max(1, int(round(th.incline_stride_px * pixel_scale(*depth_m.shape[::-1]))))
    slope, share, mean_z, resid, _ = incline_map(
        depth_m, K, gravity_cam, stride_px=stride_px, block=(th.incline_block, th.incline_block))
    lo = math.tan(math.radians(th.incline_min_deg))
    hi = math.tan(math.radians(th.incline_max_deg))
    with np.errstate(invalid="ignore"):
        a = np.abs(slope)
        mask = ((a >= lo) & (a <= hi) & (share >= th.incline_min_share)
                & (mean_z <= th.incline_max_depth_m)
                & (resid <= th.incline_max_resid_m + th.incline_resid_rel * mean_z ** 2))
    if not mask.any():
        return []
    h_img, w_img = depth_m.shape
    n_lab, _, stats, cent = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                             connectivity=8)
    s = pixel_scale(w_img, h_img)
    hw, hh = th.region_w_px * s / 2.0, th.region_h_px * s / 2.0
    st = int(stride_px)
    n = th.incline_max_regions if max_regions is None else int(max_regions)
    area = stats[1:, cv2.CC_STAT_AREA]
    out: list[tuple[Box, int]] = []
    for i in 1 + np.argsort(-area, kind="stable"):
        size = int(stats[i, cv2.CC_STAT_AREA])
        if size < th.incline_min_cells or len(out) >= n:
            break
        # grid index -> pixel: u = st // 2 + st * j
        uc = st // 2 + st * float(cent[i, 0])
        vc = st // 2 + st * float(cent[i, 1])
        left = int(stats[i, cv2.CC_STAT_LEFT])
        u_lo = st // 2 + st * left - st / 2.0
        u_hi = st // 2 + st * (left + int(stats[i, cv2.CC_STAT_WIDTH]) - 1) + st / 2.0
        u0, u1 = max(uc - hw, u_lo), min(uc + hw, u_hi)
        if u1 - u0 < 8:
            u0, u1 = uc - 4, uc + 4
        box = (int(max(0, math.floor(u0))), int(max(0, math.floor(vc - hh))),
               int(min(w_img, math.ceil(u1))), int(min(h_img, math.ceil(vc + hh))))
        if box[2] - box[0] >= 8 and box[3] - box[1] >= 8:
            out.append((box, size))
    return out
