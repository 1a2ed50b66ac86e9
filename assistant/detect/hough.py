"""Staircase candidates from sets of concurrent parallel lines (Munoz et al. 2016, Sec. 3.1).

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016, Sec. 3.1: the RGB frame is histogram-equalised, edges are found
with the Sobel operator, and line segments with the probabilistic Hough transform. A staircase
candidate is a set of *concurrent parallel lines*: near-horizontal lines whose lengths lie in a
range, whose midpoints lie in a band around the set's average midpoint, whose vertical spacing
changes smoothly (each gap at most ``alpha`` times the previous gap plus ``beta``: perspective
makes nearer steps look taller, so the limit is dynamic) and whose depths differ by less than a
limit between neighbours (steps are contiguous in depth). The depth profile along the vertical
line through the midpoints is the feature of the recogniser (Sec. 3.3, ``profile.py``).

Two changes to the paper:

* "Horizontal" and "vertical" are measured in the gravity frame: the image is analysed in
  coordinates rotated by the camera roll (from the gravity estimate), so a tilted head or a
  chest camera on a leaning body still sees stair edges as horizontal and the midpoint line
  follows gravity.
* Every pixel threshold is given for a 640x480 image and scaled with the image size
  (:func:`pixel_scale`), instead of being hard-coded for 640x480.

All functions are pure (no state between frames, no file access).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.settings import CandidateThresholds
from assistant.types import CameraModel, StairCandidate

REFERENCE_SIZE = (640, 480)


def pixel_scale(width: int, height: int) -> float:
    """Factor that maps 640x480 pixel thresholds to a ``width`` x ``height`` image (ratio of the
    image diagonals)."""
    return math.hypot(width, height) / math.hypot(*REFERENCE_SIZE)


def edge_map(gray: np.ndarray, th: CandidateThresholds, roll_rad: float = 0.0) -> np.ndarray:
    """Histogram equalisation and Sobel edges (Sec. 3.1), thinned across the edge.

    The Sobel gradient is projected on the gravity-vertical image direction (rotated by
    ``roll_rad``), so the map keeps edges that are horizontal in the gravity frame; pixels are
    kept where that response exceeds ``th.sobel_threshold`` and is a local maximum along the
    gravity-vertical direction (non-maximum suppression, one pixel wide lines for Hough).

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    th : CandidateThresholds
    roll_rad : float
        Camera roll (positive: gravity leans toward +u in the image).

    Returns
    -------
    ndarray (H, W) uint8, 255 on edge pixels.
    """
    if gray.ndim != 2:
        raise ValueError(f"gray image must be 2-D (H, W), got shape {gray.shape}")
    g8 = gray if gray.dtype == np.uint8 else np.clip(gray, 0, 255).astype(np.uint8)
    eq = cv2.equalizeHist(g8)
    if th.blur_px > 0:
        k = 2 * int(th.blur_px) + 1
        eq = cv2.GaussianBlur(eq, (k, k), 0)
    gx = cv2.Sobel(eq, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(eq, cv2.CV_32F, 0, 1, ksize=3)
    # Gravity-vertical unit vector in the image (u, v): (sin roll, cos roll).
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    resp = np.abs(gx * s + gy * c)
    # Non-maximum suppression along the (nearest axis to the) gravity-vertical direction.
    if abs(c) >= abs(s):
        prev = np.roll(resp, 1, axis=0)
        nxt = np.roll(resp, -1, axis=0)
    else:
        prev = np.roll(resp, 1, axis=1)
        nxt = np.roll(resp, -1, axis=1)
    keep = (resp >= th.sobel_threshold) & (resp >= prev) & (resp > nxt)
    keep[0, :] = keep[-1, :] = False
    keep[:, 0] = keep[:, -1] = False
    return keep.astype(np.uint8) * 255


def hough_lines(edges: np.ndarray, th: CandidateThresholds) -> np.ndarray:
    """Probabilistic Hough transform (cv2.HoughLinesP); (N, 4) float (u0, v0, u1, v1)."""
    s = pixel_scale(edges.shape[1], edges.shape[0])
    lines = cv2.HoughLinesP(edges, 1, np.pi / 180.0, int(max(1, round(th.hough_threshold * s))),
                            minLineLength=th.min_line_length_px * s,
                            maxLineGap=th.max_line_gap_px * s)
    if lines is None:
        return np.zeros((0, 4))
    return lines.reshape(-1, 4).astype(np.float64)


def _rotate(pts_uv: np.ndarray, center: tuple[float, float], roll_rad: float) -> np.ndarray:
    """Image points into the gravity-aligned frame (rotate by -roll about ``center``)."""
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    d = pts_uv - np.asarray(center)
    # The gravity-vertical image direction (s, c) maps to (0, 1).
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)


def _unrotate(pts: np.ndarray, center: tuple[float, float], roll_rad: float) -> np.ndarray:
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    u = c * pts[:, 0] + s * pts[:, 1]
    v = -s * pts[:, 0] + c * pts[:, 1]
    return np.stack([u, v], axis=1) + np.asarray(center)


@dataclass(frozen=True)
class _Line:
    uv: np.ndarray  # (4,) image end points
    a: np.ndarray  # (2,) gravity-frame end point with smaller x
    b: np.ndarray  # (2,) other end point
    mid: np.ndarray  # (2,) gravity-frame midpoint
    length: float
    depth_m: float


def filter_lines(lines: np.ndarray, th: CandidateThresholds, width: int, height: int,
                 roll_rad: float = 0.0) -> np.ndarray:
    """Keep lines whose length is within the range and whose angle from gravity-horizontal is
    at most ``th.max_angle_deg``. Returns a boolean mask (N,)."""
    if len(lines) == 0:
        return np.zeros(0, dtype=bool)
    s = pixel_scale(width, height)
    d = lines[:, 2:4] - lines[:, 0:2]
    length = np.hypot(d[:, 0], d[:, 1])
    ang = np.arctan2(d[:, 1], d[:, 0]) - (-roll_rad)  # line angle in the gravity frame
    # A horizontal (gravity) line in the image has direction (cos roll, -sin roll).
    ang = (ang + np.pi / 2) % np.pi - np.pi / 2
    return ((length >= th.min_line_length_px * s) & (length <= th.max_line_length_px * s)
            & (np.abs(ang) <= math.radians(th.max_angle_deg)))


def depths_at(depth_m: np.ndarray | None, u: np.ndarray, v: np.ndarray, r: int) -> np.ndarray:
    """The depth (metres) at many image points at once: the median of the valid depth (finite,
    > 0) in the ``(2 r + 1)`` x ``(2 r + 1)`` window around each ``(int(u), int(v))``, clipped
    to the image; NaN where the window holds no valid pixel, or without depth. ``u``, ``v``
    (N,) pixels; returns (N,) float, point by point ``np.median`` of the window's valid values
    (:func:`row_medians`; one vectorised pass instead of a median call per line)."""
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if depth_m is None or len(u) == 0:
        return np.full(len(u), np.nan)
    h, w = depth_m.shape
    off = np.arange(-r, r + 1)
    uu = u.astype(np.int64)[:, None, None] + off[None, None, :]  # int() truncates toward 0
    vv = v.astype(np.int64)[:, None, None] + off[None, :, None]
    inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
    vals = depth_m[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)]
    with np.errstate(invalid="ignore"):
        ok = inside & np.isfinite(vals) & (vals > 0)
    return row_medians(np.where(ok, vals, np.nan).reshape(len(u), -1))


def row_medians(vals: np.ndarray) -> np.ndarray:
    """The median of each row's non-NaN values, NaN for a row without any: (N, k) float in,
    (N,) out in the same dtype. The values ``np.median`` / ``np.nanmedian`` give row by row
    (the middle sorted value, or the sum of the two middle ones halved, in the array's own
    dtype), without their per-row overhead."""
    vals = np.asarray(vals)
    n = np.sum(~np.isnan(vals), axis=1)
    srt = np.sort(vals, axis=1)  # NaN last
    have = n > 0
    i_hi = np.where(have, n // 2, 0)
    i_lo = np.where(have, (n - 1) // 2, 0)
    rows = np.arange(len(vals))
    lo, hi = srt[rows, i_lo], srt[rows, i_hi]
    med = np.where(i_lo == i_hi, lo, (lo + hi) / srt.dtype.type(2))
    return np.where(have, med, srt.dtype.type(np.nan))


def _merge_duplicates(lines: list[_Line], merge_px: float) -> list[_Line]:
    """Merge lines closer than ``merge_px`` vertically whose horizontal spans overlap (one step
    edge gives several Hough segments); the longer one is kept and extended to the union."""
    out: list[_Line] = []
    # the kept lines' a[0], b[0] and mid[1] as floats (the same values; the loop compares them
    # for every pair)
    oa: list[float] = []
    ob: list[float] = []
    om: list[float] = []
    for ln in sorted(lines, key=lambda x: -x.length):
        la, lb, lm = float(ln.a[0]), float(ln.b[0]), float(ln.mid[1])
        for i, o in enumerate(out):
            overlap = min(lb, ob[i]) - max(la, oa[i])
            if abs(lm - om[i]) <= merge_px and overlap > -merge_px:
                a = o.a if oa[i] <= la else np.array([ln.a[0], o.a[1]])
                b = o.b if ob[i] >= lb else np.array([ln.b[0], o.b[1]])
                mid = (a + b) / 2
                dep = o.depth_m if np.isfinite(o.depth_m) else ln.depth_m
                out[i] = _Line(o.uv, a, b, mid, float(np.hypot(*(b - a))), dep)
                oa[i], ob[i], om[i] = float(a[0]), float(b[0]), float(mid[1])
                break
        else:
            out.append(ln)
            oa.append(la)
            ob.append(lb)
            om.append(lm)
    return out


def group_lines(lines: list[_Line], th: CandidateThresholds, scale: float) -> list[list[_Line]]:
    """Sets of concurrent parallel lines (Sec. 3.1), greedily from the top of the image.

    A line joins the set being grown when (1) its midpoint is within ``midpoint_band_px`` of the
    set's average midpoint (horizontally, gravity frame), it is within ``max_parallel_deg`` of the
    last line's direction and its horizontal span overlaps the last line's by at least
    ``min_overlap`` of the shorter one (concurrent parallel lines), (2) its gap below the last
    line is at least ``min_spacing_px`` and at most ``alpha * previous_gap + beta`` (the first
    gap: at most ``max_first_spacing_px``), and (3) its depth differs from the last line's by at
    most ``max_depth_jump_m`` (skipped where depth is unknown). Sets of at least ``min_lines`` lines
    are returned; each line is used once.
    """
    band = th.midpoint_band_px * scale
    max_par = math.radians(th.max_parallel_deg)
    beta = th.spacing_beta * scale
    min_gap = th.min_spacing_px * scale
    first_gap = th.max_first_spacing_px * scale
    remaining = sorted(lines, key=lambda x: x.mid[1])
    # per line, as floats (the same values; the loop below reads them for every pair): the
    # midpoint, the span along x, the direction and the depth
    m0 = [float(ln.mid[0]) for ln in remaining]
    m1 = [float(ln.mid[1]) for ln in remaining]
    xa = [float(ln.a[0]) for ln in remaining]
    xb = [float(ln.b[0]) for ln in remaining]
    ang = [math.atan2(ln.b[1] - ln.a[1], ln.b[0] - ln.a[0]) for ln in remaining]
    dep = [float(ln.depth_m) for ln in remaining]
    sets: list[list[_Line]] = []
    used = [False] * len(remaining)
    for i in range(len(remaining)):
        if used[i]:
            continue
        chain = [i]
        mids_u = [remaining[i].mid[0]]
        mean_u = m0[i]  # the set's average midpoint (np.mean of one value is that value)
        prev_gap: float | None = None
        for j in range(i + 1, len(remaining)):
            if used[j]:
                continue
            k = chain[-1]  # the last line of the set
            gap = m1[j] - m1[k]
            if gap < min_gap:
                continue
            limit = first_gap if prev_gap is None else th.spacing_alpha * prev_gap + beta
            if gap > limit:
                break  # sorted by v: every later line is further still
            if abs(m0[j] - mean_u) > band:
                continue
            # Concurrent parallel lines: nearly the same direction as the previous line and
            # stacked over it (their horizontal spans overlap).
            if abs((ang[j] - ang[k] + math.pi / 2) % math.pi - math.pi / 2) > max_par:
                continue
            overlap = min(xb[j], xb[k]) - max(xa[j], xa[k])
            if overlap < th.min_overlap * min(xb[j] - xa[j], xb[k] - xa[k]):
                continue
            if (math.isfinite(dep[j]) and math.isfinite(dep[k])
                    and abs(dep[j] - dep[k]) > th.max_depth_jump_m):
                continue
            chain.append(j)
            mids_u.append(remaining[j].mid[0])
            mean_u = float(np.mean(mids_u))
            prev_gap = gap
        if len(chain) >= th.min_lines:
            for k in chain:
                used[k] = True
            sets.append([remaining[k] for k in chain])
    return sets


def profile_pixels(p0: np.ndarray, p1: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The nearest pixels (u, v), each (n,) float, of ``n`` points evenly spaced from image
    point ``p0`` to ``p1``: where :func:`sample_profile` reads the depth."""
    t = np.linspace(0.0, 1.0, n)
    return np.rint(p0[0] + t * (p1[0] - p0[0])), np.rint(p0[1] + t * (p1[1] - p0[1]))


def sample_profile(depth_m: np.ndarray, p0: np.ndarray, p1: np.ndarray, n: int) -> np.ndarray:
    """Depth (metres, NaN invalid) at ``n`` points from image point ``p0`` to ``p1`` (nearest
    pixel; 0 / inf / out-of-image read as NaN)."""
    uf, vf = profile_pixels(p0, p1, n)
    u, v = uf.astype(int), vf.astype(int)
    h, w = depth_m.shape
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.full(n, np.nan, dtype=np.float64)
    vals = depth_m[v[inside], u[inside]].astype(np.float64)
    vals[~np.isfinite(vals) | (vals <= 0)] = np.nan
    out[inside] = vals
    return out


def _midline(center: tuple[float, float], roll: float, x_mid: float, width: int,
             height: int) -> tuple[np.ndarray, np.ndarray]:
    """End points (image) of the gravity-vertical line at gravity-frame x = ``x_mid`` clipped
    to the image, top first."""
    big = 2.0 * (width + height)
    ends = _unrotate(np.array([[x_mid, -big], [x_mid, big]]), center, roll)
    p0, p1 = ends
    d = p1 - p0
    ts = [0.0, 1.0]
    lo, hi = 0.0, 1.0
    for k, limit in ((0, width - 1.0), (1, height - 1.0)):
        if abs(d[k]) < 1e-12:
            if not 0.0 <= p0[k] <= limit:
                return p0, p0
            continue
        t0, t1 = (0.0 - p0[k]) / d[k], (limit - p0[k]) / d[k]
        lo, hi = max(lo, min(t0, t1)), min(hi, max(t0, t1))
    ts = [lo, hi]
    return p0 + ts[0] * d, p0 + ts[1] * d


def find_candidates(gray: np.ndarray, depth_m: np.ndarray | None, camera: CameraModel,
                    th: CandidateThresholds, *, roll_rad: float = 0.0) -> list[StairCandidate]:
    """Staircase candidates of one frame (Munoz et al. 2016, Sec. 3.1).

    Parameters
    ----------
    gray : ndarray (H, W) uint8
        Rectified gray image.
    depth_m : ndarray (H, W) float32 or None
        Depth in metres registered to ``gray`` (NaN / 0 / inf invalid). Without depth the depth
        limit is not applied and the profiles are empty (image-only stage).
    camera : CameraModel
        The camera of ``gray`` (its size must match).
    th : CandidateThresholds
        Thresholds; pixel values for 640x480, scaled here.
    roll_rad : float
        Camera roll from the gravity estimate (see ``assistant.pipeline.roll_from_gravity``).

    Returns
    -------
    list of StairCandidate, largest set first. ``lines_px`` (N, 4) image end points of the set's
    lines top to bottom, ``midline_px`` the gravity-vertical line through their average midpoint
    across the whole image (top first), ``profile_m`` the depth along it (``th.profile_length``
    samples; empty without depth), ``bbox_px`` the bounding box of the lines.
    """
    h, w = gray.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise ValueError(f"gray image is {w}x{h} but the camera model is "
                         f"{camera.width}x{camera.height}; scale the camera with "
                         "CameraModel.scaled()")
    if depth_m is not None and depth_m.shape[:2] != (h, w):
        raise ValueError(f"depth map {depth_m.shape} does not match the image {(h, w)}")
    # Edges and Hough run at a working resolution of at most th.work_width_px columns (the
    # thresholds scale with it); the lines are mapped back to full resolution.
    shrink = min(1.0, th.work_width_px / w)
    small = gray if shrink >= 1.0 else cv2.resize(
        gray, (max(1, round(w * shrink)), max(1, round(h * shrink))), interpolation=cv2.INTER_AREA)
    edges = edge_map(small, th, roll_rad)
    raw = hough_lines(edges, th)
    if len(raw) == 0:
        return []
    raw = raw[filter_lines(raw, th, small.shape[1], small.shape[0], roll_rad)]
    raw = raw * np.array([w / small.shape[1], h / small.shape[0]] * 2)
    return line_sets(raw, depth_m, camera, th, roll_rad=roll_rad)


def _line_groups(lines_px: np.ndarray, depth_m: np.ndarray | None, camera: CameraModel,
                 th: CandidateThresholds, roll_rad: float) -> list[list[_Line]]:
    """The grouping of :func:`line_sets`: the segments in the gravity frame with their
    midpoint depths, merged (:func:`_merge_duplicates`) and grouped (:func:`group_lines`), in
    the order the grouping finds the sets."""
    scale = pixel_scale(camera.width, camera.height)
    raw = np.asarray(lines_px, dtype=np.float64).reshape(-1, 4)
    center = (camera.cx, camera.cy)
    r = max(1, int(round(2 * scale)))
    # every line at once (the same values as line by line): its end points in the gravity
    # frame, the one with the smaller x first, and the depth at its image midpoint
    p0 = _rotate(raw[:, 0:2], center, roll_rad)
    p1 = _rotate(raw[:, 2:4], center, roll_rad)
    first = (p0[:, 0] <= p1[:, 0])[:, None]
    ends_a, ends_b = np.where(first, p0, p1), np.where(first, p1, p0)
    mids = (ends_a + ends_b) / 2
    d_ab = ends_b - ends_a
    lengths = np.hypot(d_ab[:, 0], d_ab[:, 1])
    mid_img = (raw[:, 0:2] + raw[:, 2:4]) / 2
    deps = depths_at(depth_m, mid_img[:, 0], mid_img[:, 1], r)
    lines = [_Line(raw[i], ends_a[i], ends_b[i], mids[i], float(lengths[i]), float(deps[i]))
             for i in range(len(raw))]
    lines = _merge_duplicates(lines, th.merge_px * scale)
    return group_lines(lines, th, scale)


def _group_segments(group: list[_Line], center: tuple[float, float], roll_rad: float
                    ) -> np.ndarray:
    """A set's lines back in the image: (k, 4) segments (a candidate's ``lines_px``)."""
    return _unrotate(np.concatenate([np.stack([g.a, g.b]) for g in group]), center,
                     roll_rad).reshape(-1, 4)


def set_lines(lines_px: np.ndarray, depth_m: np.ndarray | None, camera: CameraModel,
              th: CandidateThresholds, *, roll_rad: float = 0.0) -> list[np.ndarray]:
    """The ``lines_px`` of :func:`line_sets`' candidates, (k, 4) image segments per set, largest
    set first, without the midline, depth profile and box a candidate carries (the tread-line
    regions' boxes come from the lines alone). Parameters as :func:`line_sets`."""
    center = (camera.cx, camera.cy)
    segs = [_group_segments(group, center, roll_rad)
            for group in _line_groups(lines_px, depth_m, camera, th, roll_rad)]
    segs.sort(key=lambda seg: -len(seg))
    return segs


def line_sets(lines_px: np.ndarray, depth_m: np.ndarray | None, camera: CameraModel,
              th: CandidateThresholds, *, roll_rad: float = 0.0) -> list[StairCandidate]:
    """Staircase candidates from image line segments (the grouping of Sec. 3.1).

    The segments (already filtered for length and angle) are put into the gravity frame, given
    the depth at their midpoints, merged where one step edge gave several
    (:func:`_merge_duplicates`) and grouped into sets of concurrent parallel lines
    (:func:`group_lines`); each set becomes a candidate with its midpoint line and the depth
    profile along it. :func:`find_candidates` calls it on its Hough lines,
    :func:`assistant.detect.tread_lines.tread_candidates` on its full-resolution tread lines.

    Parameters
    ----------
    lines_px : (N, 4) float
        Segments (u0, v0, u1, v1) in full-resolution image pixels.
    depth_m : (H, W) float32 or None
        Depth in metres registered to the image (NaN / 0 / inf invalid); None: no depth limit,
        empty profiles.
    camera : CameraModel
        The camera of the image (its size and principal point).
    th : CandidateThresholds
        The grouping thresholds (640x480 pixels, scaled with the image).
    roll_rad : float
        Camera roll from the gravity estimate.

    Returns
    -------
    list of StairCandidate, largest set first (see :func:`find_candidates`); :func:`set_lines`
    gives their ``lines_px`` alone.
    """
    w, h = camera.width, camera.height
    center = (camera.cx, camera.cy)
    out: list[StairCandidate] = []
    for group in _line_groups(lines_px, depth_m, camera, th, roll_rad):
        x_mid = float(np.mean([g.mid[0] for g in group]))
        seg = _group_segments(group, center, roll_rad)
        p0, p1 = _midline(center, roll_rad, x_mid, w, h)
        prof = (sample_profile(depth_m, p0, p1, th.profile_length) if depth_m is not None
                else np.zeros(0))
        uu, vv = seg[:, [0, 2]].ravel(), seg[:, [1, 3]].ravel()
        bbox = (int(max(0, np.floor(uu.min()))), int(max(0, np.floor(vv.min()))),
                int(min(w - 1, np.ceil(uu.max()))), int(min(h - 1, np.ceil(vv.max()))))
        out.append(StairCandidate(lines_px=seg, midline_px=(float(p0[0]), float(p0[1]),
                                                            float(p1[0]), float(p1[1])),
                                  bbox_px=bbox, profile_m=prof))
    out.sort(key=lambda c: -len(c.lines_px))
    return out
