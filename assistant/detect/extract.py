"""Sec. III C building blocks of the edge detector (Harms et al. 2015): regions to 3D segments.

Harms, Rehder, Schwarze, Lauer, "Detection of Ascending Stairs using Stereo Vision", IROS 2015,
Sec. III C: each cost image is thresholded with Otsu's method, connected regions are found by
border following (Suzuki-Abe, ``cv2.findContours``) and regions under the minimum size S_e are
dropped. Each region is rotated to its principal axis; along that axis the pixel of minimum
cost in each column gives one edge point. The point chain is split by the iterative end-point
fit (Ramer-Douglas-Peucker) and each piece is refined by a least-squares line fit. The points
of a piece are back-projected with their depth and a robust 3D line fit gives the segment, with
its length, orientation and height above the floor in the gravity frame
(:func:`pieces_to_segments`). Beyond the paper, :func:`refine_with_planes` re-places a segment
where the horizontal and vertical surfaces on its two sides meet.

Used by :mod:`assistant.detect.edges` (convex / concave) and :mod:`assistant.detect.drops`
(drop edges). All functions are stateless. The per-pixel passes (the histogram of Otsu's
method, the region sizes and relabelling after border following, the grouping of region pixels)
are compiled (numba) loops that give the same results as the array expressions they replaced.
So are the per-region chain (principal axis, column minima, sub-pixel parabola, RDP, piece
merging and least-squares lines: :func:`_pieces_kernel`) and the per-piece back-projection
(sampling, robust 3D line, its tests, the plane refinement: :func:`_piece_segment_nb`), one
compiled call per frame and per piece instead of some fifty small array operations each; on
simulated and real frames they give the same segments as the array code to 1e-14 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from assistant.settings import EdgeThresholds
from assistant.types import CameraModel, EdgeKind, LineSegment3D


@dataclass(frozen=True)
class Piece2D:
    """One straight piece of an edge chain in the image.

    ``points_uv`` (N, 2) float: the column-minimum points (u, v) of the piece; ``uv0``/``uv1``
    the end points of the least-squares line; ``residual_px`` its RMS orthogonal residual.
    """

    points_uv: np.ndarray
    uv0: tuple[float, float]
    uv1: tuple[float, float]
    residual_px: float


# --------------------------------------------------------------------------------------------
# Sec. III C building blocks
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _histogram(values: np.ndarray, lo: float, span: float, scale: float,
               n_bins: int) -> np.ndarray:
    """Counts of the finite ``values`` (1-D) in ``n_bins`` bins: bin ``int((v - lo) / span *
    scale)`` clipped to [0, n_bins - 1], computed in the dtype of ``values``."""
    hist = np.zeros(n_bins, dtype=np.int64)
    for i in range(values.size):
        v = values[i]
        if not np.isfinite(v):
            continue
        k = int((v - lo) / span * scale)
        if k < 0:
            k = 0
        elif k > n_bins - 1:
            k = n_bins - 1
        hist[k] += 1
    return hist


def otsu_threshold(values: np.ndarray, n_bins: int = 256, lo: float = 0.0,
                   hi: float = 1.0) -> float:
    """Otsu's threshold (maximum between-class variance) of the finite values in ``values``.

    Returns the threshold in the units of ``values`` (between bin centres); ``lo`` if there are
    fewer than two distinct populated bins.
    """
    vals = np.ascontiguousarray(values)
    if vals.dtype not in (np.float32, np.float64):
        vals = vals.astype(np.float64)
    t = vals.dtype.type
    hist_i = _histogram(vals.reshape(-1), t(lo), t(hi - lo), t(n_bins), n_bins)
    if hist_i.sum() == 0:
        return lo
    hist = hist_i.astype(np.float64)
    p = hist / hist.sum()
    centres = lo + (np.arange(n_bins) + 0.5) * (hi - lo) / n_bins
    w0 = np.cumsum(p)
    m0 = np.cumsum(p * centres)
    mt = m0[-1]
    w1 = 1.0 - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 - m0) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    k = int(np.argmax(between))
    if between[k] <= 0:
        return lo
    return float(lo + (k + 1) * (hi - lo) / n_bins)


@numba.njit(cache=True, nogil=True)
def _mask_and_relabel(labels: np.ndarray, mask: np.ndarray, n: int, min_region_px: int,
                      r0: int, r1: int, c0: int, c1: int) -> int:
    """In place: 0 outside ``mask``, regions under ``min_region_px`` pixels to 0, the others
    renumbered 1..k in label order. ``labels`` (H, W) int32 holds 0..n, all of its non-zero
    labels inside the rows ``r0:r1`` and columns ``c0:c1`` (only that box is visited).
    Returns k."""
    counts = np.zeros(n + 1, dtype=np.int64)
    for v in range(r0, r1):
        for u in range(c0, c1):
            if not mask[v, u]:
                labels[v, u] = 0
            else:
                counts[labels[v, u]] += 1
    remap = np.zeros(n + 1, dtype=np.int32)
    k = 0
    for r in range(1, n + 1):
        if counts[r] >= min_region_px:
            k += 1
            remap[r] = k
    for v in range(r0, r1):
        for u in range(c0, c1):
            labels[v, u] = remap[labels[v, u]]
    return k


def label_regions(mask: np.ndarray, min_region_px: int) -> tuple[np.ndarray, int]:
    """Connected regions of a binary mask by border following (``cv2.findContours``).

    Each outer contour is filled (holes are then cut out again by the mask) and regions with
    fewer than ``min_region_px`` pixels (S_e) are removed.

    Returns
    -------
    labels : ndarray, shape (H, W), int32
        0 = background, 1..n = regions.
    n : int
    """
    m8 = mask.astype(np.uint8)
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    labels = np.zeros(mask.shape, dtype=np.int32)
    n = 0
    x0, y0, x1, y1 = mask.shape[1], mask.shape[0], 0, 0
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_region_px and max(w, h) * 2 < min_region_px:
            continue
        n += 1
        cv2.drawContours(labels, [c], -1, n, thickness=cv2.FILLED)
        x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x + w), max(y1, y + h)
    if n == 0:
        return labels, 0
    # only the filled contours' bounding box holds labels: mask and relabel inside it
    n_kept = _mask_and_relabel(labels, np.ascontiguousarray(mask, dtype=np.bool_), n,
                               min_region_px, y0, y1, x0, x1)
    return labels, n_kept


@numba.njit(cache=True, nogil=True)
def _rdp_keep(points: np.ndarray, epsilon: float) -> np.ndarray:
    """Boolean mask of the vertices kept by the iterative end-point fit (compiled)."""
    n = points.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    stack = [(0, n - 1)]
    while len(stack) > 0:
        i0, i1 = stack.pop()
        if i1 - i0 < 2:
            continue
        ax, ay = points[i0, 0], points[i0, 1]
        dx, dy = points[i1, 0] - ax, points[i1, 1] - ay
        nrm = np.hypot(dx, dy)
        best = -1.0
        k = -1
        for m in range(i0 + 1, i1):
            sx, sy = points[m, 0] - ax, points[m, 1] - ay
            if nrm < 1e-12:
                dist = np.hypot(sx, sy)
            else:
                dist = np.abs(dx * sy - dy * sx) / nrm
            if dist > best:  # first maximum, as np.argmax
                best = dist
                k = m
        if best > epsilon:
            keep[k] = True
            stack.append((i0, k))
            stack.append((k, i1))
    return keep


def rdp_indices(points: np.ndarray, epsilon: float) -> list[int]:
    """Iterative end-point fit (Ramer-Douglas-Peucker) of an open polyline.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
    epsilon : float
        Maximum orthogonal distance (same units as ``points``) of a point from its chord.

    Returns
    -------
    list of int
        Sorted indices of the kept vertices (always including 0 and N - 1).
    """
    n = len(points)
    if n <= 2:
        return list(range(n))
    keep = _rdp_keep(np.ascontiguousarray(points, dtype=np.float64), float(epsilon))
    return [int(i) for i in np.flatnonzero(keep)]


def fit_line_2d(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Total-least-squares line through 2D points: (centre, unit direction, RMS residual)."""
    c = points.mean(axis=0)
    x = points - c
    cov = x.T @ x
    evals, evecs = np.linalg.eigh(cov)
    d = evecs[:, 1]
    resid = float(np.sqrt(max(evals[0], 0.0) / len(points)))
    return c, d, resid


@numba.njit(cache=True, nogil=True)
def _group_in_box(labels: np.ndarray, n_regions: int, cost: np.ndarray, r0: int, r1: int,
                  c0: int, c1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_group_by_label` of the rows ``r0:r1`` and columns ``c0:c1`` only (every label
    lies inside that box); image coordinates, the same raster order."""
    counts = np.zeros(n_regions + 1, dtype=np.int64)
    for v in range(r0, r1):
        for u in range(c0, c1):
            counts[labels[v, u]] += 1
    bounds = np.zeros(n_regions + 1, dtype=np.int64)
    for r in range(1, n_regions + 1):
        bounds[r] = bounds[r - 1] + counts[r]
    pos = bounds[:-1].copy()
    total = bounds[n_regions]
    vv = np.empty(total, dtype=np.int64)
    uu = np.empty(total, dtype=np.int64)
    cst = np.empty(total, dtype=np.float64)
    for v in range(r0, r1):
        for u in range(c0, c1):
            r = labels[v, u]
            if r > 0:
                k = pos[r - 1]
                vv[k] = v
                uu[k] = u
                c = cost[v, u]
                cst[k] = np.inf if np.isnan(c) else c
                pos[r - 1] = k + 1
    return vv, uu, cst, bounds


@numba.njit(cache=True, nogil=True)
def _group_by_label(labels: np.ndarray, n_regions: int, cost: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of regions 1..n grouped by label, raster order within a region (counting sort).

    Returns rows, columns (int64), cost (float64, NaN as +inf) of the labelled pixels and
    ``bounds`` (n + 1,): region r (1-based) is ``bounds[r - 1]:bounds[r]``.
    """
    h, w = labels.shape
    return _group_in_box(labels, n_regions, cost, 0, h, 0, w)


def _neighbour_costs(cost: np.ndarray, v: np.ndarray, u: np.ndarray,
                     axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cost at (v, u) and its two neighbours along v (``axis`` 1) or u (0), the border pixel
    repeated outside the image, NaN as 1."""
    h, w = cost.shape
    if axis == 1:
        rows = (np.maximum(v - 1, 0), v, np.minimum(v + 1, h - 1))
        vals = [cost[r, u] for r in rows]
    else:
        cols = (np.maximum(u - 1, 0), u, np.minimum(u + 1, w - 1))
        vals = [cost[v, c] for c in cols]
    one = vals[0].dtype.type(1.0)
    cm, c0, cp = (np.where(np.isnan(x), one, x) for x in vals)
    return cm, c0, cp


@numba.njit(cache=True, nogil=True)
def _running_median5(t: np.ndarray) -> np.ndarray:
    """Median of each 5-sample window of ``t`` (N,), centred, the end samples repeated."""
    n = t.shape[0]
    out = np.empty(n, dtype=np.float64)
    win = np.empty(5, dtype=np.float64)
    for i in range(n):
        for k in range(5):
            j = min(max(i + k - 2, 0), n - 1)
            win[k] = t[j]
        win.sort()
        out[i] = win[2]
    return out


@numba.njit(cache=True, nogil=True)
def _axis_minima(pts: np.ndarray, cost: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """One point per whole-pixel step along a region's principal axis: its minimum cost.

    Parameters
    ----------
    pts : ndarray, shape (N, 2), float64
        Region pixels (u, v).
    cost : ndarray, shape (N,), float64
        Their cost (+inf for invalid).
    c, d : ndarray, shape (2,)
        Centre and unit direction of the principal axis.

    Returns
    -------
    ndarray of int64
        Indices into ``pts`` ordered by ``rint((p - c) · d)``: in each such bin the point of
        least cost (ties: the first), bins whose least cost is not finite left out.
    """
    n = pts.shape[0]
    sb = np.empty(n, dtype=np.int64)
    for i in range(n):
        sb[i] = np.int64(np.rint((pts[i, 0] - c[0]) * d[0] + (pts[i, 1] - c[1]) * d[1]))
    lo = sb.min()
    best = np.full(sb.max() - lo + 1, -1, dtype=np.int64)
    for i in range(n):
        k = sb[i] - lo
        j = best[k]
        if j < 0 or cost[i] < cost[j]:
            best[k] = i
    out = np.empty(best.size, dtype=np.int64)
    m = 0
    for k in range(best.size):
        j = best[k]
        if j >= 0 and np.isfinite(cost[j]):
            out[m] = j
            m += 1
    return out[:m]


@numba.njit(cache=True, nogil=True)
def _on_chain(chain: np.ndarray, c: np.ndarray, d: np.ndarray, outlier_px: float) -> np.ndarray:
    """Mask of the chain points (N, 2) whose offset across the axis (centre ``c``, direction
    ``d``) is within ``outlier_px`` of the running median of 5 offsets."""
    n = chain.shape[0]
    tt = np.empty(n, dtype=np.float64)
    for i in range(n):
        tt[i] = (chain[i, 0] - c[0]) * -d[1] + (chain[i, 1] - c[1]) * d[0]
    med = _running_median5(tt)
    return np.abs(tt - med) <= outlier_px


@numba.njit(cache=True, nogil=True)
def _fit_line_2d_nb(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`fit_line_2d` compiled: (centre, unit direction, RMS residual) of (N, 2) points,
    the same eigen-decomposition (LAPACK ``syevd``) of the 2x2 scatter matrix."""
    n = points.shape[0]
    c = np.zeros(2)
    for i in range(n):
        c[0] += points[i, 0]
        c[1] += points[i, 1]
    c /= n
    cov = np.zeros((2, 2))
    for i in range(n):
        x0 = points[i, 0] - c[0]
        x1 = points[i, 1] - c[1]
        cov[0, 0] += x0 * x0
        cov[0, 1] += x0 * x1
        cov[1, 1] += x1 * x1
    cov[1, 0] = cov[0, 1]
    evals, evecs = np.linalg.eigh(cov)
    d = evecs[:, 1].copy()
    return c, d, np.sqrt(max(evals[0], 0.0) / n)


@numba.njit(cache=True, nogil=True)
def _pieces_kernel(vv: np.ndarray, uu: np.ndarray, cst: np.ndarray, bounds: np.ndarray,
                   cost: np.ndarray, rdp_epsilon_px: float, min_piece_px: int,
                   subpixel: bool, outlier_px: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The per-region loop of :func:`region_pieces` (Sec. III C) compiled.

    ``vv``, ``uu``, ``cst``, ``bounds``: the region pixels from :func:`_group_by_label`;
    ``cost`` (H, W) float32 the cost image (NaN invalid). For each region: principal axis
    (:func:`_fit_line_2d_nb`), the least-cost pixel per whole-pixel step along it
    (:func:`_axis_minima`), the sub-pixel parabola across the edge (in float32, as the cost),
    the outlier test (:func:`_on_chain`), RDP (:func:`_rdp_keep`), the merge of neighbouring
    pieces that are still one line, and the least-squares line of each piece.

    Returns
    -------
    points : ndarray, shape (M, 2), float64
        The chain points (u, v) of all pieces, piece after piece.
    starts : ndarray, shape (K + 1,), int64
        Piece k is ``points[starts[k]:starts[k + 1]]``.
    ends : ndarray, shape (K, 4), float64
        The end points (u0, v0, u1, v1) of each piece's least-squares line.
    residual : ndarray, shape (K,), float64
        RMS orthogonal residual of each piece's line (px).
    """
    h, w = cost.shape
    total = bounds[bounds.size - 1]
    # neighbouring pieces of a chain share their RDP vertex, so a point can be output twice:
    # a thin region whose every pixel is on its chain gives more points than it has pixels
    out_pts = np.empty((2 * total, 2))
    starts = np.zeros(total + 1, dtype=np.int64)
    ends = np.empty((total, 4))
    resid = np.empty(total)
    n_pieces = 0
    m = 0
    one = np.float32(1.0)
    two = np.float32(2.0)
    half = np.float32(0.5)
    n_regions = bounds.size - 1
    for r in range(n_regions):
        a, b = bounds[r], bounds[r + 1]
        if b - a < min_piece_px:
            continue
        pu = uu[a:b]
        pv = vv[a:b]
        if max(pu.max() - pu.min(), pv.max() - pv.min()) + 1 < min_piece_px:
            continue
        pts = np.empty((b - a, 2))
        for i in range(b - a):
            pts[i, 0] = pu[i]
            pts[i, 1] = pv[i]
        c, d, _ = _fit_line_2d_nb(pts)
        # rotate to the principal axis: s along the axis, t across it
        sel = _axis_minima(pts, cst[a:b], c, d)
        if sel.size < min_piece_px:
            continue
        chain = np.empty((sel.size, 2))
        for i in range(sel.size):
            chain[i, 0] = pts[sel[i], 0]
            chain[i, 1] = pts[sel[i], 1]
        if subpixel:
            axis = 1 if abs(d[0]) >= abs(d[1]) else 0  # closer to horizontal: refine along v
            for i in range(sel.size):
                cu, cv = pu[sel[i]], pv[sel[i]]
                if axis == 1:
                    cm = cost[max(cv - 1, 0), cu]
                    c0 = cost[cv, cu]
                    cp = cost[min(cv + 1, h - 1), cu]
                else:
                    cm = cost[cv, max(cu - 1, 0)]
                    c0 = cost[cv, cu]
                    cp = cost[cv, min(cu + 1, w - 1)]
                if np.isnan(cm):
                    cm = one
                if np.isnan(c0):
                    c0 = one
                if np.isnan(cp):
                    cp = one
                den = cm - two * c0 + cp
                off = half * (cm - cp) / den if den > np.float32(1e-9) else np.float32(0.0)
                off = min(max(off, -half), half)
                chain[i, axis] += off
        # drop isolated minima that leave the chain (noise), then split with RDP
        if chain.shape[0] >= 5:
            chain = chain[_on_chain(chain, c, d, outlier_px)]
        n = chain.shape[0]
        if n < min_piece_px:
            continue
        if n <= 2:
            verts = np.arange(n)
        else:
            verts = np.flatnonzero(_rdp_keep(chain, rdp_epsilon_px))
        # RDP splits at single noisy points too: merge neighbouring pieces again while their
        # union is still one line (RMS residual within half the RDP tolerance)
        span0 = np.empty(verts.size, dtype=np.int64)
        span1 = np.empty(verts.size, dtype=np.int64)
        ns = 0
        for q in range(verts.size - 1):
            i0, i1 = verts[q], verts[q + 1]
            if ns > 0 and _fit_line_2d_nb(chain[span0[ns - 1]:i1 + 1])[2] <= \
                    0.5 * rdp_epsilon_px:
                span1[ns - 1] = i1
            else:
                span0[ns] = i0
                span1[ns] = i1
                ns += 1
        for q in range(ns):
            seg = chain[span0[q]:span1[q] + 1]
            k = seg.shape[0]
            if k < min_piece_px:
                continue
            lc, ld, res = _fit_line_2d_nb(seg)
            t_lo = np.inf
            t_hi = -np.inf
            for i in range(k):
                tt = (seg[i, 0] - lc[0]) * ld[0] + (seg[i, 1] - lc[1]) * ld[1]
                t_lo = min(t_lo, tt)
                t_hi = max(t_hi, tt)
            out_pts[m:m + k] = seg
            m += k
            ends[n_pieces, 0] = lc[0] + ld[0] * t_lo
            ends[n_pieces, 1] = lc[1] + ld[1] * t_lo
            ends[n_pieces, 2] = lc[0] + ld[0] * t_hi
            ends[n_pieces, 3] = lc[1] + ld[1] * t_hi
            resid[n_pieces] = res
            n_pieces += 1
            starts[n_pieces] = m
    return out_pts[:m], starts[:n_pieces + 1], ends[:n_pieces], resid[:n_pieces]


def region_pieces(labels: np.ndarray, n_regions: int, cost: np.ndarray, rdp_epsilon_px: float,
                  min_piece_px: int, subpixel: bool = True,
                  outlier_px: float = 1.5) -> list[Piece2D]:
    """Column-wise minima along each region's principal axis, split by RDP, refined by LSQ.

    Parameters
    ----------
    labels : ndarray, shape (H, W), int
        Region labels from :func:`label_regions`.
    n_regions : int
    cost : ndarray, shape (H, W)
        Cost image (lower = better edge evidence); NaN counts as +inf.
    rdp_epsilon_px : float
    min_piece_px : int
        Pieces with fewer points are dropped.
    subpixel : bool
        Refine each minimum by a parabola through the costs of its two neighbours across the
        edge (along v for edges closer to horizontal, along u otherwise).
    outlier_px : float
        Chain points further than this from the running median (5 points) of their offset
        across the axis are dropped before RDP (isolated noisy minima would split the chain).

    The loop over the regions is one compiled call (:func:`_pieces_kernel`).
    """
    if n_regions == 0:
        return []
    cost_c = np.ascontiguousarray(cost)
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    # group the pixels inside the labels' bounding box only (same raster order)
    rows = np.flatnonzero(lab.any(axis=1))
    cols = np.flatnonzero(lab.any(axis=0))
    if rows.size == 0:
        return []
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    vv, uu, cst, bounds = _group_in_box(lab, n_regions, cost_c, r0, r1, c0, c1)
    pts, starts, ends, resid = _pieces_kernel(vv, uu, cst, bounds, cost_c,
                                              float(rdp_epsilon_px), int(min_piece_px),
                                              bool(subpixel), float(outlier_px))
    ends_l = ends.tolist()
    res_l = resid.tolist()
    st_l = starts.tolist()
    return [Piece2D(points_uv=pts[st_l[k]:st_l[k + 1]], uv0=(e[0], e[1]), uv1=(e[2], e[3]),
                    residual_px=res_l[k]) for k, e in enumerate(ends_l)]


def _median(x: np.ndarray) -> float:
    """``np.median`` of a finite 1-D array (same value; a partition without its overhead)."""
    n = len(x)
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    q = np.partition(x, (k - 1, k))
    return float((q[k - 1] + q[k]) / 2.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (..., 3) vectors (same formula), without its axis handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of (N, 3), as ``np.linalg.norm(x, axis=1)``."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def sample_points(points3d: np.ndarray, uv: np.ndarray, interpolate: bool = True) -> np.ndarray:
    """3D points at sub-pixel image positions (N, 2) (u, v): linear interpolation along v
    between the two nearest rows (a convex or concave edge is continuous in depth), the nearest
    valid row if one of them is invalid; nearest pixel if ``interpolate`` is False."""
    h, w = points3d.shape[:2]
    u = np.minimum(np.maximum(np.rint(uv[:, 0]).astype(np.int64), 0), w - 1)
    if not interpolate:
        v = np.minimum(np.maximum(np.rint(uv[:, 1]).astype(np.int64), 0), h - 1)
        return points3d[v, u].astype(np.float64)
    vf = np.minimum(np.maximum(uv[:, 1], 0), h - 1)
    v0 = np.floor(vf).astype(np.int64)
    v1 = np.minimum(v0 + 1, h - 1)
    f = (vf - v0)[:, None]
    p0 = points3d[v0, u].astype(np.float64)
    p1 = points3d[v1, u].astype(np.float64)
    out = (1.0 - f) * p0 + f * p1
    bad0 = ~np.all(np.isfinite(p0), axis=1)
    bad1 = ~np.all(np.isfinite(p1), axis=1)
    out[bad0] = p1[bad0]
    out[bad1 & ~bad0] = p0[bad1 & ~bad0]
    return out


def fit_line_3d(points: np.ndarray, inlier_m: float = 0.03) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray] | None:
    """Robust 3D line fit: PCA, drop points further than max(3 median, inlier_m), refit.

    Returns (p0, p1, inlier mask) with p0/p1 the extreme inlier projections, or None if fewer
    than 3 points survive.
    """
    if len(points) < 3:
        return None
    keep = np.ones(len(points), dtype=bool)
    for _ in range(2):
        q = points[keep]
        if len(q) < 3:
            return None
        c = q.mean(axis=0)
        y = q - c
        _, evecs = np.linalg.eigh(y.T @ y)  # principal direction of the 3x3 scatter matrix
        d = evecs[:, 2]
        x = points - c
        t = x @ d
        r = x - np.outer(t, d)
        dist = np.sqrt(np.einsum("ij,ij->i", r, r))
        dk = dist[keep]
        med = float(np.partition(dk, len(dk) // 2)[len(dk) // 2])
        keep = dist <= max(3.0 * med, inlier_m)
    if keep.sum() < 3:
        return None
    t_in = t[keep]
    return c + d * t_in.min(), c + d * t_in.max(), keep


@numba.njit(cache=True, nogil=True)
def _floor_near_values(height_m: np.ndarray, i_delta: np.ndarray, depth_m: np.ndarray,
                       flat_max: np.float32, max_depth_m: np.float32, bin_m: float,
                       stride: int, min_count: int) -> np.ndarray:
    """The heights of :func:`estimate_floor_height` within ±2 bins of its densest bin.

    On every ``stride``-th row and column: the finite negative heights of the horizontal
    pixels (I_δ below ``flat_max``) nearer than ``max_depth_m``, in raster order; their 2 cm
    bins from the lowest one (``int((h - lo) / bin_m)``, float32 as the array code); the
    values within ``2 bin_m`` of the first fullest bin's centre. Empty when fewer than
    ``min_count`` values qualify.
    """
    h, w = height_m.shape
    vals = np.empty(((h + stride - 1) // stride) * ((w + stride - 1) // stride),
                    dtype=np.float32)
    n = 0
    for v in range(0, h, stride):
        for u in range(0, w, stride):
            x = height_m[v, u]
            if i_delta[v, u] < flat_max and depth_m[v, u] < max_depth_m and np.isfinite(x) \
                    and x < 0:
                vals[n] = x
                n += 1
    if n < min_count:
        return vals[:0]
    vals = vals[:n]
    lo = vals.min()
    b32 = np.float32(bin_m)
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = np.int64((vals[i] - lo) / b32)
    counts = np.bincount(idx)
    k = int(np.argmax(counts))
    centre = np.float32(np.float64(lo) + (k + 0.5) * bin_m)
    lim = np.float32(2 * bin_m)
    m = 0
    near = np.empty(n, dtype=np.float32)
    for i in range(n):
        if abs(vals[i] - centre) <= lim:
            near[m] = vals[i]
            m += 1
    return near[:m]


def estimate_floor_height(height_m: np.ndarray, i_delta: np.ndarray, depth_m: np.ndarray,
                          flat_max: float = 0.15, max_depth_m: float = 5.0,
                          bin_m: float = 0.02, stride: int = 2) -> float | None:
    """Height of the floor relative to the camera along gravity (negative = below), metres.

    The floor is taken as the most populated 2 cm height bin among horizontal pixels (I_δ below
    ``flat_max``) nearer than ``max_depth_m``, refined by the mean within ±2 bins. None if there
    are too few horizontal pixels. One compiled pass (:func:`_floor_near_values`) and numpy's
    mean of the values kept.
    """
    near = _floor_near_values(np.ascontiguousarray(height_m, dtype=np.float32),
                              np.ascontiguousarray(i_delta, dtype=np.float32),
                              np.ascontiguousarray(depth_m, dtype=np.float32),
                              np.float32(flat_max), np.float32(max_depth_m), float(bin_m),
                              max(1, int(stride)), 50)
    if near.size == 0:
        return None
    return float(near.mean())


# --------------------------------------------------------------------------------------------
# The whole chain
# --------------------------------------------------------------------------------------------


def unstride(pieces: list[Piece2D], st: int) -> list[Piece2D]:
    """Pieces found on every ``st``-th column, in full-resolution pixel coordinates."""
    if st == 1:
        return pieces
    out = []
    for p in pieces:
        pts = p.points_uv.copy()
        pts[:, 0] *= st
        out.append(Piece2D(points_uv=pts, uv0=(p.uv0[0] * st, p.uv0[1]),
                           uv1=(p.uv1[0] * st, p.uv1[1]), residual_px=p.residual_px))
    return out


def _band_points(points3d: np.ndarray, uv: np.ndarray, normal_uv: np.ndarray, t0: float,
                 t1: float, ref_z: np.ndarray | None = None, max_rel: float = 0.05,
                 step: float = 1.0) -> np.ndarray:
    """Valid 3D points at image offsets t0..t1 px along ``normal_uv`` from the points ``uv``.

    With ``ref_z`` (depth at each of the points ``uv``), only band points whose depth is within
    ``max_rel`` of their origin's depth are kept (the band must not jump to another surface).
    """
    offs = np.arange(t0, t1 + 1e-9, step, dtype=np.float64)
    uvf = np.ascontiguousarray(uv, dtype=np.float64)
    nrm = np.asarray(normal_uv, dtype=np.float64)
    if ref_z is None:
        return _band_kernel(points3d, uvf, nrm[0], nrm[1], offs, np.empty(0), False, max_rel)
    return _band_kernel(points3d, uvf, nrm[0], nrm[1], offs,
                        np.ascontiguousarray(ref_z, dtype=np.float64), True, float(max_rel))


@numba.njit(cache=True, nogil=True)
def _band_kernel(points3d: np.ndarray, uv: np.ndarray, nu: float, nv: float, offs: np.ndarray,
                 ref_z: np.ndarray, use_ref: bool, max_rel: float) -> np.ndarray:
    """The loop of :func:`_band_points`: offset-major order, (M, 3) float64 valid points."""
    h, w = points3d.shape[0], points3d.shape[1]
    n = uv.shape[0]
    out = np.empty((offs.size * n, 3), dtype=np.float64)
    m = 0
    for k in range(offs.size):
        o = offs[k]
        for i in range(n):
            qu = np.int64(np.rint(uv[i, 0] + o * nu))
            qv = np.int64(np.rint(uv[i, 1] + o * nv))
            if qu < 0 or qu >= w or qv < 0 or qv >= h:
                continue
            x = np.float64(points3d[qv, qu, 0])
            y = np.float64(points3d[qv, qu, 1])
            z = np.float64(points3d[qv, qu, 2])
            if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
                continue
            if use_ref and not (abs(z - ref_z[i]) <= max_rel * ref_z[i]):
                continue
            out[m, 0] = x
            out[m, 1] = y
            out[m, 2] = z
            m += 1
    return out[:m]


def refine_with_planes(p0: np.ndarray, p1: np.ndarray, kind: str, piece: Piece2D,
                       points3d: np.ndarray, g: np.ndarray, camera: CameraModel,
                       band_px: tuple[float, float], *, piece_points3d: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """Re-place a 3D edge where its horizontal and vertical sides meet (gravity frame).

    A step edge is the intersection of a horizontal surface (tread, floor) and a vertical one
    (riser). The column-minimum points only locate the edge to about a pixel, which on a
    foreshortened tread at 3-4 m is several centimetres; the surfaces on both sides are measured
    by many more pixels. In bands ``band_px`` = (from, to) pixels away from the image line on both
    sides, the horizontal side gives the edge height (median of -g · X) and the vertical side
    its horizontal offset (median of n_r · X, n_r the horizontal normal of the edge). Which side
    is which follows from the kind: convex = tread above / riser below in the image, concave =
    riser above / tread below. A drop has only its near (lower in the image) side: the edge is
    where the ray half a pixel beyond the boundary meets that side's plane.

    ``piece_points3d`` (N, 3), if given, are the points of ``piece.points_uv`` already sampled by
    :func:`sample_points` (saves sampling them again).

    Returns the new end points, or None if a side has too few points (the fit is then kept).
    """
    d = p1 - p0
    d_h = d - (d @ g) * g
    nrm = float(np.linalg.norm(d_h))
    if nrm < 1e-9:
        return None
    d_h /= nrm
    n_r = _cross(g, d_h)
    (u0, v0), (u1, v1) = piece.uv0, piece.uv1
    tu = np.array([u1 - u0, v1 - v0])
    tn = float(np.linalg.norm(tu))
    if tn < 1e-9:
        return None
    up = np.array([tu[1], -tu[0]]) / tn  # image normal of the line ...
    if up[1] > 0:
        up = -up  # ... pointing up in the image (towards smaller v)
    uv = piece.points_uv
    if piece_points3d is None:
        piece_points3d = sample_points(points3d, uv, interpolate=kind != "drop")
    ref_z = piece_points3d[:, 2]
    if kind == "drop":
        # only the near side, right at the boundary: a short tread sliver may lie below it
        below = _band_points(points3d, uv, -up, 1.0, band_px[1] - 1.0, ref_z, 0.04)
        if len(below) < 10:
            return None
        h = _median(-(below @ g))
        # rays half a pixel beyond the boundary pixels, cut with the plane -g . X = h
        q = uv + 0.5 * up[None, :]
        rays = np.stack([(q[:, 0] - camera.cx) / camera.fx, (q[:, 1] - camera.cy) / camera.fy,
                         np.ones(len(q))], axis=1)
        den = -(rays @ g)
        ok = den < -1e-6  # rays going down
        if ok.sum() < 3:
            return None
        x = rays[ok] * (h / den[ok])[:, None]
        c = x.mean(axis=0)
        _, _, vt = np.linalg.svd(x - c, full_matrices=False)
        dd = vt[0] - (vt[0] @ g) * g
        dd /= np.linalg.norm(dd)
        t = (x - c) @ dd
        return c + dd * t.min(), c + dd * t.max()
    if kind == "convex":
        # tread above; the vertical side only right below the edge: with a nosing overhang
        # the riser is recessed and the walker's edge is the overhang's front face
        horiz = _band_points(points3d, uv, up, *band_px, ref_z=ref_z, max_rel=0.06)
        vert = _band_points(points3d, uv, -up, 1.0, 3.0, ref_z=ref_z, max_rel=0.06)
    else:
        horiz = _band_points(points3d, uv, -up, *band_px, ref_z=ref_z, max_rel=0.06)
        vert = _band_points(points3d, uv, up, *band_px, ref_z=ref_z, max_rel=0.06)
    if len(horiz) < 10 or len(vert) < 10:
        return None
    h = _median(-(horiz @ g))
    c = _median(vert @ n_r)
    mid = 0.5 * (p0 + p1)
    x0 = mid + (h - float(-(mid @ g))) * (-g)
    x0 = x0 + (c - float(x0 @ n_r)) * n_r
    return x0 + d_h * float((p0 - x0) @ d_h), x0 + d_h * float((p1 - x0) @ d_h)


@numba.njit(cache=True, nogil=True)
def _sample_points_nb(points3d: np.ndarray, uv: np.ndarray, interpolate: bool) -> np.ndarray:
    """:func:`sample_points` compiled: (N, 3) float64 points at the positions ``uv`` (N, 2)."""
    h, w = points3d.shape[0], points3d.shape[1]
    n = uv.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        u = min(max(np.int64(np.rint(uv[i, 0])), 0), w - 1)
        if not interpolate:
            v = min(max(np.int64(np.rint(uv[i, 1])), 0), h - 1)
            for k in range(3):
                out[i, k] = np.float64(points3d[v, u, k])
            continue
        vf = min(max(uv[i, 1], 0.0), h - 1.0)
        v0 = np.int64(np.floor(vf))
        v1 = min(v0 + 1, h - 1)
        f = vf - v0
        ok0 = True
        ok1 = True
        for k in range(3):
            ok0 = ok0 and np.isfinite(points3d[v0, u, k])
            ok1 = ok1 and np.isfinite(points3d[v1, u, k])
        for k in range(3):
            a = np.float64(points3d[v0, u, k])
            b = np.float64(points3d[v1, u, k])
            if not ok0:
                out[i, k] = b
            elif not ok1:
                out[i, k] = a
            else:
                out[i, k] = (1.0 - f) * a + f * b
    return out


@numba.njit(cache=True, nogil=True)
def _fit_line_3d_nb(points: np.ndarray, inlier_m: float
                    ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_line_3d` compiled: (ok, p0, p1, inlier mask); the same two rounds of PCA
    (LAPACK ``syevd`` of the 3x3 scatter matrix) and the same inlier rule."""
    n = points.shape[0]
    keep = np.ones(n, dtype=np.bool_)
    c = np.zeros(3)
    d = np.zeros(3)
    t = np.zeros(n)
    if n < 3:
        return False, c, c, keep
    dist = np.empty(n)
    for _ in range(2):
        nk = 0
        c[:] = 0.0
        for i in range(n):
            if keep[i]:
                nk += 1
                for k in range(3):
                    c[k] += points[i, k]
        if nk < 3:
            return False, c, c, keep
        c /= nk
        cov = np.zeros((3, 3))
        for i in range(n):
            if keep[i]:
                for j in range(3):
                    yj = points[i, j] - c[j]
                    for k in range(j, 3):
                        cov[j, k] += yj * (points[i, k] - c[k])
        for j in range(3):
            for k in range(j):
                cov[j, k] = cov[k, j]
        _, evecs = np.linalg.eigh(cov)  # principal direction of the 3x3 scatter matrix
        for k in range(3):
            d[k] = evecs[k, 2]
        dk = np.empty(nk)
        m = 0
        for i in range(n):
            x0 = points[i, 0] - c[0]
            x1 = points[i, 1] - c[1]
            x2 = points[i, 2] - c[2]
            ti = x0 * d[0] + x1 * d[1] + x2 * d[2]
            t[i] = ti
            r0, r1, r2 = x0 - ti * d[0], x1 - ti * d[1], x2 - ti * d[2]
            dist[i] = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if keep[i]:
                dk[m] = dist[i]
                m += 1
        med = np.sort(dk)[nk // 2]
        lim = max(3.0 * med, inlier_m)
        for i in range(n):
            keep[i] = dist[i] <= lim
    t_lo = np.inf
    t_hi = -np.inf
    nk = 0
    for i in range(n):
        if keep[i]:
            nk += 1
            t_lo = min(t_lo, t[i])
            t_hi = max(t_hi, t[i])
    if nk < 3:
        return False, c, c, keep
    return True, c + d * t_lo, c + d * t_hi, keep


@numba.njit(cache=True, nogil=True)
def _refine_nb(p0: np.ndarray, p1: np.ndarray, kind: int, uv: np.ndarray, uv_ends: np.ndarray,
               points3d: np.ndarray, g: np.ndarray, fx: float, fy: float, cx: float,
               cy: float, band0: float, band1: float, piece_points3d: np.ndarray
               ) -> tuple[bool, np.ndarray, np.ndarray]:
    """:func:`refine_with_planes` compiled (``kind`` 0 convex, 1 concave, 2 drop;
    ``uv_ends`` = (u0, v0, u1, v1) of the piece's image line). Returns (ok, p0, p1)."""
    d = p1 - p0
    d_h = d - (d @ g) * g
    nrm = np.sqrt(d_h @ d_h)
    if nrm < 1e-9:
        return False, p0, p1
    d_h = d_h / nrm
    n_r = np.array([g[1] * d_h[2] - g[2] * d_h[1], g[2] * d_h[0] - g[0] * d_h[2],
                    g[0] * d_h[1] - g[1] * d_h[0]])
    tu0, tu1 = uv_ends[2] - uv_ends[0], uv_ends[3] - uv_ends[1]
    tn = np.sqrt(tu0 * tu0 + tu1 * tu1)
    if tn < 1e-9:
        return False, p0, p1
    up0, up1 = tu1 / tn, -tu0 / tn  # image normal of the line ...
    if up1 > 0:
        up0, up1 = -up0, -up1  # ... pointing up in the image (towards smaller v)
    ref_z = np.ascontiguousarray(piece_points3d[:, 2])
    if kind == 2:
        # only the near side, right at the boundary: a short tread sliver may lie below it
        below = _band_kernel(points3d, uv, -up0, -up1, np.arange(1.0, band1 - 1.0 + 1e-9, 1.0),
                             ref_z, True, 0.04)
        if below.shape[0] < 10:
            return False, p0, p1
        h = np.median(-(below @ g))
        # rays half a pixel beyond the boundary pixels, cut with the plane -g . X = h
        n = uv.shape[0]
        x = np.empty((n, 3))
        m = 0
        for i in range(n):
            r0 = (uv[i, 0] + 0.5 * up0 - cx) / fx
            r1 = (uv[i, 1] + 0.5 * up1 - cy) / fy
            den = -(r0 * g[0] + r1 * g[1] + g[2])
            if den < -1e-6:  # rays going down
                s = h / den
                x[m, 0] = r0 * s
                x[m, 1] = r1 * s
                x[m, 2] = s
                m += 1
        if m < 3:
            return False, p0, p1
        x = x[:m]
        c = np.zeros(3)
        for i in range(m):
            c += x[i]
        c /= m
        y = x - c
        _, _, vt = np.linalg.svd(y, full_matrices=False)
        v0 = np.ascontiguousarray(vt[0])
        dd = v0 - (v0 @ g) * g
        dd = dd / np.sqrt(dd @ dd)
        t = y @ dd
        return True, c + dd * t.min(), c + dd * t.max()
    offs = np.arange(band0, band1 + 1e-9, 1.0)
    if kind == 0:
        # tread above; the vertical side only right below the edge: with a nosing overhang
        # the riser is recessed and the walker's edge is the overhang's front face
        horiz = _band_kernel(points3d, uv, up0, up1, offs, ref_z, True, 0.06)
        vert = _band_kernel(points3d, uv, -up0, -up1, np.arange(1.0, 3.0 + 1e-9, 1.0), ref_z,
                            True, 0.06)
    else:
        horiz = _band_kernel(points3d, uv, -up0, -up1, offs, ref_z, True, 0.06)
        vert = _band_kernel(points3d, uv, up0, up1, offs, ref_z, True, 0.06)
    if horiz.shape[0] < 10 or vert.shape[0] < 10:
        return False, p0, p1
    h = np.median(-(horiz @ g))
    c = np.median(vert @ n_r)
    mid = 0.5 * (p0 + p1)
    x0 = mid + (h - (-(mid @ g))) * (-g)
    x0 = x0 + (c - (x0 @ n_r)) * n_r
    return True, x0 + d_h * ((p0 - x0) @ d_h), x0 + d_h * ((p1 - x0) @ d_h)


@numba.njit(cache=True, nogil=True)
def _piece_segment_nb(uv: np.ndarray, uv_ends: np.ndarray, kind: int, points3d: np.ndarray,
                      g: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                      s_px: np.ndarray, stride: int, min_piece_px: int, min_length_m: float,
                      max_res_m: float, max_res_rel: float, sin_tilt: float, refine: bool,
                      max_depth_m: float) -> tuple[bool, np.ndarray, np.ndarray, int, float]:
    """One piece of :func:`pieces_to_segments` compiled (``kind`` 0 convex, 1 concave,
    2 drop): back-projection, the robust 3D line, its tests and the plane refinement.

    Returns (ok, p0, p1, support, h_cam): the end points (camera frame, m), the inliers of
    the 3D fit and the midpoint's height along -g.
    """
    z3 = np.zeros(3)
    n = uv.shape[0]
    # cheap early test on the end points: far too short pieces never reach the 3D fits
    ne = min(3, n)
    ends_uv = np.concatenate((uv[:ne], uv[n - ne:]))
    ends = _sample_points_nb(points3d, ends_uv, False)
    m0 = np.zeros(3)
    m1 = np.zeros(3)
    k0 = 0
    k1 = 0
    for i in range(2 * ne):
        if np.isfinite(ends[i, 0]) and np.isfinite(ends[i, 1]) and np.isfinite(ends[i, 2]):
            if i < ne:
                m0 += ends[i]
                k0 += 1
            else:
                m1 += ends[i]
                k1 += 1
    if k0 and k1:
        dm = m1 / k1 - m0 / k0
        if np.sqrt(dm @ dm) < 0.6 * min_length_m:
            return False, z3, z3, 0, 0.0
    p_all = _sample_points_nb(points3d, uv, kind != 2)
    fin = np.empty(n, dtype=np.bool_)
    nf = 0
    for i in range(n):
        fin[i] = (np.isfinite(p_all[i, 0]) and np.isfinite(p_all[i, 1])
                  and np.isfinite(p_all[i, 2]))
        nf += fin[i]
    if nf < min_piece_px:
        return False, z3, z3, 0, 0.0
    p = p_all[fin]
    ok, p0, p1, keep = _fit_line_3d_nb(p, 0.03)
    if not ok:
        return False, z3, z3, 0, 0.0
    nk = int(keep.sum())
    if nk < max(min_piece_px, 0.6 * nf):
        return False, z3, z3, 0, 0.0  # the image line is not one straight line in 3D
    e = p1 - p0
    le = max(np.sqrt(e @ e), 1e-9)
    d_in = np.empty(nk)
    zk = np.empty(nk)
    m = 0
    for i in range(nf):
        if keep[i]:
            a = p[i] - p0
            c0 = a[1] * e[2] - a[2] * e[1]
            c1 = a[2] * e[0] - a[0] * e[2]
            c2 = a[0] * e[1] - a[1] * e[0]
            d_in[m] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / le
            zk[m] = p[i, 2]
            m += 1
    zmid = np.median(zk)
    if np.median(d_in) > max_res_m + max_res_rel * zmid ** 2:
        return False, z3, z3, 0, 0.0  # more spread than stereo depth noise (grows with Z^2)
    length = np.sqrt(e @ e)
    if length < min_length_m:
        return False, z3, z3, 0, 0.0
    if abs((e / length) @ g) > sin_tilt:
        return False, z3, z3, 0, 0.0  # stair edges are horizontal in the gravity frame
    if refine:
        vi = int(min(max(np.rint(np.median(uv[:, 1])), 0), s_px.shape[0] - 1))
        ui = int(min(max(np.rint(np.median(uv[:, 0]) / stride), 0), s_px.shape[1] - 1))
        b1 = min(max(s_px[vi, ui] / 4.0, 3.0), 10.0)
        ok, q0, q1 = _refine_nb(p0, p1, kind, uv, uv_ends, points3d, g, fx, fy, cx, cy, 2.0,
                                2.0 + b1, p_all)
        if ok:
            p0, p1 = q0, q1
    mid = 0.5 * (p0 + p1)
    if mid[2] > max_depth_m:
        return False, z3, z3, 0, 0.0
    return True, p0, p1, nk, -(mid @ g)


_KIND_CODE = {"convex": 0, "concave": 1, "drop": 2}


def pieces_to_segments(pieces: list[Piece2D], kind: EdgeKind, points3d: np.ndarray,
                       g: np.ndarray, floor_h: float | None, th: EdgeThresholds,
                       camera: CameraModel, s_px: np.ndarray,
                       stride: int = 1) -> list[LineSegment3D]:
    """3D segments of the image pieces (Sec. III C, back-projection), one compiled call per
    piece (:func:`_piece_segment_nb`).

    Each piece's points are sampled from ``points3d`` (H, W, 3) (:func:`sample_points`), a
    robust 3D line is fitted (:func:`fit_line_3d`); the piece is dropped when fewer than 60 %
    of its points are inliers, when the inliers spread more than ``max_line_residual_m +
    max_line_residual_rel Z^2`` about the line, when the line is shorter than
    ``min_segment_length_m`` or tilted more than ``max_tilt_deg`` from horizontal. With
    ``refine_with_planes`` the segment is then re-placed where its two sides' surfaces meet
    (:func:`refine_with_planes`, bands ``(2, 2 + clip(s_p / 4, 3, 10))`` px), and it is
    dropped when its midpoint is further than ``max_depth_m``.
    """
    out: list[LineSegment3D] = []
    if not pieces:
        return out
    sin_tilt = float(np.sin(np.radians(th.max_tilt_deg)))
    code = _KIND_CODE[kind]
    gg = np.ascontiguousarray(g, dtype=np.float64)
    sp = np.ascontiguousarray(s_px)
    for pc in pieces:
        uv = np.ascontiguousarray(pc.points_uv, dtype=np.float64)
        ends = np.array([pc.uv0[0], pc.uv0[1], pc.uv1[0], pc.uv1[1]], dtype=np.float64)
        ok, p0, p1, support, h_cam = _piece_segment_nb(
            uv, ends, code, points3d, gg, float(camera.fx), float(camera.fy),
            float(camera.cx), float(camera.cy), sp, int(stride), int(th.min_piece_px),
            float(th.min_segment_length_m), float(th.max_line_residual_m),
            float(th.max_line_residual_rel), sin_tilt, bool(th.refine_with_planes),
            float(th.max_depth_m))
        if not ok:
            continue
        height = None if floor_h is None else h_cam - floor_h
        out.append(LineSegment3D(p0=p0, p1=p1, kind=kind, frame="camera", support=support,
                                 residual=pc.residual_px, height_m=height, uv0=pc.uv0,
                                 uv1=pc.uv1))
    return out
