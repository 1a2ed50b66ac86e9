"""Escalator test regions from the tread lines of its steps (Munoz et al. 2016, Sec. 3.1-3.2).

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016: a staircase candidate (Sec. 3.1) is a set of concurrent
parallel lines found with Sobel edges and the probabilistic Hough transform, and the escalator
check (Sec. 3.2) tracks corners in a region around such a candidate. The candidate stage
(:func:`assistant.detect.hough.find_candidates`, which feeds the SVM) works on a half-size,
5x5-blurred image with a pixel minimum on the line length; an escalator seen from 4-6 m has
tread-edge lines only 30-80 px long (a 0.6-1.0 m belt at 640x400), tightly stacked between its
balustrades, and that stage loses them (issue 5: in a third of the missed escalator windows no
test region ever lay on the steps).

This module finds the same sets of lines at full resolution, with the paper's grouping but a
*metric* length limit:

1. The gray image is turned by the camera roll so that the gravity-horizontal runs along the
   rows (issue 5's gravity frame; not when the roll moves a line by less than half a pixel
   over the average below), and only the rows whose depth lies within ``tread_min_depth_m`` ..
   ``tread_max_depth_m`` are kept (nearer, the Hough candidates see the steps). It is averaged
   along the rows only, over half the shortest line the depth range allows
   (``tread_belt_min_m`` at ``tread_max_depth_m``, in pixels), and every 2nd column of the
   average is kept: a matched filter for a horizontal edge that keeps the full vertical
   resolution which a 5x5 blur loses between tightly stacked tread lines. Its vertical Sobel
   response, thinned to its local maxima along the column, is an edge where it exceeds
   ``tread_noise_sigmas`` times the image's robust noise level (1.4826 times the median
   response): no absolute contrast is tuned. Rising and falling edges are kept apart (a
   bright tread line gives one of each).
2. Line segments: in place of the paper's probabilistic Hough transform, which at full
   resolution costs several ms per frame and breaks the short, slightly stepped chains of a
   far tread line into pieces, the 8-connected chains of each edge map (gaps of an eighth of
   the shortest line bridged) are fitted by least squares (:func:`chain_segments`); a chain at
   least the shortest line long, within 1 px RMS of its line and near-horizontal in the
   gravity frame (``CandidateThresholds.max_angle_deg``) is a segment.
3. A segment is a step edge when its length at its depth (the median valid depth along it,
   within the depth range) lies between ``tread_belt_min_m`` and ``tread_belt_max_m``: a
   far, narrow escalator qualifies, a short texture stroke near the walker and the long
   joints of a tiled floor do not.
4. The lines are grouped by the paper's rules (:func:`assistant.detect.hough.line_sets`, the
   grouping :func:`~assistant.detect.hough.find_candidates` uses: concurrent, parallel, the
   dynamic spacing limit with alpha and beta, the depth limit,
   ``CandidateThresholds.min_lines`` lines; lines without any possible neighbour are dropped
   first, :func:`stacked`), and each set gives the paper's region around it
   (:func:`assistant.detect.escalator.steps_region`, clipped to the span of its lines: the
   belt between the balustrades).

The tracker (:mod:`assistant.track.escalator_tracker`, ``tread_candidates``) measures each
region's surface like a Hough candidate's and tests only flights for motion, so a set of lines
on a floor costs one surface measurement.

Pure functions: no state, no file access.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from assistant.detect.escalator import Box, lines_region
from assistant.detect.hough import line_sets, pixel_scale, row_medians, set_lines
from assistant.settings import CandidateThresholds, EscalatorThresholds
from assistant.types import CameraModel, StairCandidate


def shortest_line_px(camera: CameraModel, th: EscalatorThresholds) -> float:
    """Image length (pixels) of a belt-wide line (``tread_belt_min_m``) at the far end of the
    depth range (``tread_max_depth_m``): no tread line of interest is shorter."""
    return th.tread_belt_min_m * min(camera.fx, camera.fy) / th.tread_max_depth_m


def _roll_matrix(camera: CameraModel, roll_rad: float) -> np.ndarray:
    """2x3 affine map of image pixels into the gravity-aligned image (turned by -roll about the
    principal point, as :func:`assistant.detect.hough._rotate`)."""
    s, c = math.sin(roll_rad), math.cos(roll_rad)
    r = np.array([[c, -s], [s, c]])
    ctr = np.array([camera.cx, camera.cy])
    return np.hstack([r, (ctr - r @ ctr)[:, None]])


def _int_median(a: np.ndarray) -> float:
    """``np.median`` of a non-empty array of non-negative integers (the middle value, or the
    two middle ones' mean), from their histogram: one pass instead of a copy and a partition."""
    c = np.cumsum(np.bincount(a.ravel()))
    n = int(c[-1])
    lo = int(np.searchsorted(c, (n - 1) // 2, side="right"))
    hi = int(np.searchsorted(c, n // 2, side="right"))
    return (lo + hi) / 2


def tread_edge_maps(gray: np.ndarray, smooth_px: int, noise_sigmas: float,
                    col_step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Edges of gravity-horizontal lines in a gravity-aligned gray image (module doc, step 1).

    Parameters
    ----------
    gray : (H, W) uint8
        Gray image whose rows are gravity-horizontal.
    smooth_px : int
        Length of the average along the rows, pixels (odd; 1 = none).
    noise_sigmas : float
        An edge's vertical Sobel response is at least this many robust noise sigmas
        (1.4826 x the median response over the image).
    col_step : int
        Keep every ``col_step``-th column of the averaged image (the average along the rows
        already smooths it there; the rows keep their full resolution).

    Returns
    -------
    (rising, falling) : two (H, ceil(W / col_step)) bool maps, one pixel thick along the
    columns: edges where the image gets brighter downwards, and darker (a bright tread line
    gives one of each, two pixels apart; kept apart so that they are two lines, merged later).
    """
    if gray.ndim != 2:
        raise ValueError(f"gray image must be 2-D (H, W), got shape {gray.shape}")
    g = gray if gray.dtype == np.uint8 else np.clip(gray, 0, 255).astype(np.uint8)
    k = max(1, int(smooth_px) | 1)
    f = cv2.blur(g, (k, 1)) if k > 1 else g
    if col_step > 1:
        f = np.ascontiguousarray(f[:, ::col_step])
    gy = cv2.Sobel(f, cv2.CV_16S, 0, 1, ksize=3)
    a = np.abs(gy)
    sigma = 1.4826 * _int_median(a[::4, ::4])
    thr = max(1.0, noise_sigmas * sigma)
    peak = cv2.dilate(a, np.ones((3, 1), np.uint8))  # max over the column neighbours
    keep = (a >= thr) & (a >= peak)
    keep[0, :] = keep[-1, :] = False
    return keep & (gy > 0), keep & (gy < 0)


def chain_segments(edges: np.ndarray, min_px: float, max_slope: float,
                   gap_px: int) -> np.ndarray:
    """Near-horizontal line segments from a thin edge map: its 8-connected chains (after
    bridging gaps of up to ``gap_px`` along the rows), each fitted by least squares
    (``v = a + b u``) and kept when it spans at least ``min_px`` columns, its slope ``|b|`` is
    at most ``max_slope`` and its pixels lie within 1 px RMS of the fit.

    Parameters
    ----------
    edges : (H, W) bool
    min_px : float
        Shortest segment, pixels (its extent along the rows).
    max_slope : float
        Rows per column.
    gap_px : int

    Returns
    -------
    (N, 4) float segments (u0, v0, u1, v1), u0 < u1.
    """
    m = edges.astype(np.uint8)
    joined = cv2.dilate(m, np.ones((1, 2 * int(gap_px) + 1), np.uint8)) if gap_px > 0 else m
    # the chains' labels, and each one's column extent from its own pixels (the edge maps are
    # sparse: a pass over their pixel lists costs a fraction of OpenCV's statistics pass over
    # the whole map; the same LEFT / WIDTH values)
    n_lab, lab = cv2.connectedComponents(joined, connectivity=8)
    if n_lab <= 1:
        return np.zeros((0, 4))
    pj = cv2.findNonZero(joined).reshape(-1, 2)
    # the pixels sorted by (label, column): each label's first and last are its extent
    key = np.sort(lab[pj[:, 1], pj[:, 0]].astype(np.int64) * joined.shape[1] + pj[:, 0])
    lk = key // joined.shape[1]
    first = np.flatnonzero(np.r_[True, lk[1:] != lk[:-1]])
    last = np.r_[first[1:] - 1, len(key) - 1]
    left = np.zeros(n_lab, np.int64)
    width = np.zeros(n_lab, np.int64)
    left[lk[first]] = key[first] % joined.shape[1]
    width[lk[first]] = key[last] % joined.shape[1] - left[lk[first]] + 1
    wide = width >= min_px + 2 * max(0, int(gap_px))
    wide[0] = False
    if not wide.any():
        return np.zeros((0, 4))
    pm = cv2.findNonZero(m).reshape(-1, 2)  # row-major, as np.nonzero
    vs, us = pm[:, 1], pm[:, 0]
    ids = lab[vs, us]
    sel = wide[ids]
    vs, us, ids = vs[sel].astype(np.float64), us[sel].astype(np.float64), ids[sel]
    n = np.bincount(ids, minlength=n_lab).astype(np.float64)
    su, sv = np.bincount(ids, us, n_lab), np.bincount(ids, vs, n_lab)
    suu, suv, svv = (np.bincount(ids, us * us, n_lab), np.bincount(ids, us * vs, n_lab),
                     np.bincount(ids, vs * vs, n_lab))
    i = np.flatnonzero(wide & (n >= 2))
    n, su, sv, suu, suv, svv = n[i], su[i], sv[i], suu[i], suv[i], svv[i]
    mu, mv = su / n, sv / n
    cuu = suu / n - mu * mu
    cuv = suv / n - mu * mv
    cvv = svv / n - mv * mv
    with np.errstate(invalid="ignore", divide="ignore"):
        b = cuv / cuu
        rms = np.sqrt(np.maximum(cvv - b * cuv, 0.0))
    # the bridging widened every chain by gap_px at both ends (but at the image border)
    g = max(0, int(gap_px))
    u0 = np.maximum(0.0, left[i] + g).astype(np.float64)
    u1 = np.minimum(edges.shape[1] - 1.0, left[i] + width[i] - 1 - g)
    ok = ((cuu > 0) & (np.abs(b) <= max_slope) & (rms <= 1.0)
          & (u1 - u0 + 1.0 >= min_px))
    mu, mv, b, u0, u1 = mu[ok], mv[ok], b[ok], u0[ok], u1[ok]
    return np.stack([u0, mv + b * (u0 - mu), u1, mv + b * (u1 - mu)], axis=1)


def line_depths(lines_px: np.ndarray, depth_m: np.ndarray, n: int = 16) -> np.ndarray:
    """Median valid depth (metres) at ``n`` points along each segment; NaN when fewer than a
    quarter of them are valid. ``lines_px`` (N, 4) image pixels; returns (N,)."""
    lines = np.asarray(lines_px, dtype=np.float64).reshape(-1, 4)
    if len(lines) == 0:
        return np.zeros(0)
    h, w = depth_m.shape
    t = np.linspace(0.0, 1.0, n)
    u = np.rint(lines[:, 0:1] + t * (lines[:, 2:3] - lines[:, 0:1])).astype(int)
    v = np.rint(lines[:, 1:2] + t * (lines[:, 3:4] - lines[:, 1:2])).astype(int)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    z = np.full(u.shape, np.nan)
    z[inside] = depth_m[v[inside], u[inside]]
    z[~(np.isfinite(z) & (z > 0))] = np.nan
    ok = np.isfinite(z).sum(axis=1) >= max(1, n // 4)
    out = np.full(len(lines), np.nan)
    if ok.any():
        out[ok] = row_medians(z[ok])  # np.nanmedian's values, row by row
    return out


def tread_lines(gray: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                th_cand: CandidateThresholds, th: EscalatorThresholds, *,
                roll_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step-edge lines of one frame at full resolution (module doc, steps 1-3).

    Parameters
    ----------
    gray : (H, W) uint8
        Rectified gray image.
    depth_m : (H, W) float
        Depth registered to ``gray``, metres (NaN / <= 0 invalid).
    camera : CameraModel
        The camera of ``gray`` (its size must match).
    th_cand : CandidateThresholds
        ``max_angle_deg`` (near-horizontal in the gravity frame).
    th : EscalatorThresholds
        ``tread_belt_min_m``, ``tread_max_depth_m``, ``tread_noise_sigmas``.
    roll_rad : float
        Camera roll from the gravity estimate.

    Returns
    -------
    lines : (N, 4) float
        Segments (u0, v0, u1, v1), image pixels.
    depth : (N,) float
        Median depth along each, metres.
    length : (N,) float
        Each one's length at that depth, metres (>= ``tread_belt_min_m``).
    """
    h, w = gray.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise ValueError(f"gray image is {w}x{h} but the camera model is "
                         f"{camera.width}x{camera.height}; scale the camera with "
                         "CameraModel.scaled()")
    if depth_m.shape[:2] != (h, w):
        raise ValueError(f"depth map {depth_m.shape} does not match the image {(h, w)}")
    min_px = shortest_line_px(camera, th)
    m = _roll_matrix(camera, roll_rad)
    smooth = int(min_px // 2)
    # the image is turned by the roll unless that moves a line by less than half a pixel over
    # the average along the rows
    turned = abs(math.tan(roll_rad)) * smooth >= 0.5
    with np.errstate(invalid="ignore"):
        inrange = ((depth_m >= th.tread_min_depth_m)
                   & (depth_m <= th.tread_max_depth_m)).astype(np.uint8)
    img = gray
    if turned:
        img = cv2.warpAffine(gray, m, (w, h), flags=cv2.INTER_LINEAR)
        inrange = cv2.warpAffine(inrange, m, (w, h), flags=cv2.INTER_NEAREST)
    # only the rows with depth in range can hold a tread line (a margin of 2 rows for the
    # vertical Sobel and the thinning)
    rows = np.flatnonzero(inrange.any(axis=1))
    if len(rows) == 0:
        return np.zeros((0, 4)), np.zeros(0), np.zeros(0)
    r0, r1 = max(0, int(rows[0]) - 2), min(h, int(rows[-1]) + 3)
    # the average along the rows spans half the shortest line; every 2nd column of it is kept
    # when that is at least 4 columns (the columns are 2 px apart, the rows 1 px)
    step = 2 if smooth >= 4 else 1
    rising, falling = tread_edge_maps(img[r0:r1], smooth, th.tread_noise_sigmas, col_step=step)
    near = cv2.dilate(inrange[r0:r1, ::step], np.ones((5, 1), np.uint8)).astype(bool)
    gap = max(1, int(round(min_px / (8 * step))))
    max_slope = step * math.tan(math.radians(th_cand.max_angle_deg))  # rows per map column
    raw = np.concatenate([chain_segments(e & near, min_px / step, max_slope, gap)
                          for e in (rising, falling)])
    raw[:, [0, 2]] *= step
    raw[:, [1, 3]] += r0
    if turned and len(raw):
        inv = cv2.invertAffineTransform(m)
        pts = raw.reshape(-1, 2) @ inv[:, :2].T + inv[:, 2]
        raw = pts.reshape(-1, 4)
    z = line_depths(raw, depth_m)
    with np.errstate(invalid="ignore"):
        length = z * np.hypot((raw[:, 2] - raw[:, 0]) / camera.fx,
                              (raw[:, 3] - raw[:, 1]) / camera.fy)
        ok = ((z <= th.tread_max_depth_m) & (z >= th.tread_min_depth_m)
              & (length >= th.tread_belt_min_m)
              & (length <= th.tread_belt_max_m))
    return raw[ok], z[ok], length[ok]


def tread_candidates(gray: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                     th_cand: CandidateThresholds, th: EscalatorThresholds, *,
                     roll_rad: float = 0.0) -> list[StairCandidate]:
    """Sets of concurrent parallel tread lines of one frame (module doc, steps 1-4), as
    unlabelled staircase candidates (largest set first); see :func:`tread_lines` for the
    parameters."""
    lines = _stacked_tread_lines(gray, depth_m, camera, th_cand, th, roll_rad)
    if lines is None:
        return []
    return line_sets(lines, depth_m, camera, th_cand, roll_rad=roll_rad)


def _stacked_tread_lines(gray: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                         th_cand: CandidateThresholds, th: EscalatorThresholds,
                         roll_rad: float) -> np.ndarray | None:
    """The frame's tread lines (:func:`tread_lines`) that have a possible neighbour
    (:func:`stacked`), (N, 4); None when fewer than ``th_cand.min_lines`` are left."""
    lines, z, _ = tread_lines(gray, depth_m, camera, th_cand, th, roll_rad=roll_rad)
    lines = lines[stacked(lines, z, th_cand, camera)]
    return None if len(lines) < th_cand.min_lines else lines


def stacked(lines_px: np.ndarray, depth_m: np.ndarray, th_cand: CandidateThresholds,
            camera: CameraModel) -> np.ndarray:
    """Which lines have a neighbour a set of concurrent parallel lines could join them with
    (a vectorised prefilter for :func:`assistant.detect.hough.group_lines`, which loops over
    every pair, while most lines of a frame are alone): another line at least
    ``min_spacing_px`` and at most ``max_first_spacing_px`` (the limit of a set's first gap;
    later gaps may be larger, and a set whose lines are all that far apart is lost) above or
    below it, whose
    column span overlaps its own by ``min_overlap`` of the shorter and whose depth differs
    by at most ``max_depth_jump_m``. Lines left without such a neighbour are dropped and the
    test repeated until none is. (N, 4) lines, (N,) depths; returns an (N,) bool mask."""
    n = len(lines_px)
    keep = np.ones(n, bool)
    if n == 0:
        return keep
    s = pixel_scale(camera.width, camera.height)
    lo, hi = np.minimum(lines_px[:, 0], lines_px[:, 2]), np.maximum(lines_px[:, 0], lines_px[:, 2])
    v = 0.5 * (lines_px[:, 1] + lines_px[:, 3])
    dv = np.abs(v[:, None] - v[None, :])
    overlap = np.minimum(hi[:, None], hi[None, :]) - np.maximum(lo[:, None], lo[None, :])
    short = np.minimum((hi - lo)[:, None], (hi - lo)[None, :])
    with np.errstate(invalid="ignore"):
        dz = np.abs(depth_m[:, None] - depth_m[None, :])
    pair = ((dv >= th_cand.min_spacing_px * s) & (dv <= th_cand.max_first_spacing_px * s)
            & (overlap >= th_cand.min_overlap * short) & ~(dz > th_cand.max_depth_jump_m))
    while True:
        alone = keep & ~(pair & keep[None, :]).any(axis=1)
        if not alone.any():
            return keep
        keep &= ~alone


def tread_regions(gray: np.ndarray, depth_m: np.ndarray, camera: CameraModel,
                  th_cand: CandidateThresholds, th: EscalatorThresholds, *,
                  roll_rad: float = 0.0, max_regions: int | None = None) -> list[Box]:
    """Escalator test regions on sets of tread lines (the module doc): the paper's region
    (:func:`~assistant.detect.escalator.steps_region`) around each of the largest
    ``max_regions`` sets (default ``th.tread_max_regions``); (u0, v0, u1, v1) boxes clipped to
    the image. Parameters as :func:`tread_lines`."""
    lines = _stacked_tread_lines(gray, depth_m, camera, th_cand, th, roll_rad)
    if lines is None:
        return []
    # tread_candidates' sets' lines (largest first), without the depth profiles and boxes
    sets = set_lines(lines, depth_m, camera, th_cand, roll_rad=roll_rad)
    n = th.tread_max_regions if max_regions is None else int(max_regions)
    w, h = camera.width, camera.height
    return [lines_region(seg, th, w, h) for seg in sets[:n]]
