"""Drop edges: where a walkable horizontal surface ends above a lower one (descending stairs).

Beyond Harms et al. 2015 (their stated future work). Seen from above, a descending flight shows
no risers: the nosing of each step is an occlusion boundary in the depth image, with the step's
tread (near, flat) below it in the image and the next, lower tread (far, flat) above it. The
matched filter of Sec. III B (which looks for flat/vertical transitions) cannot see these, so
they are found as depth discontinuities with a geometric test in the gravity frame. A pixel
p = (u, v) is a drop pixel when, with q the first valid pixel at least ``span_px`` rows above p
in the same column (gaps of invalid depth up to ``max_gap_px`` allowed):

1. depth jump: ``Z_q - Z_p > max(min_jump_m, rel_jump * Z_p, jump_z2 * Z_p²)`` (the far side is
   behind; the Z² term follows stereo depth noise, σ_Z = Z² σ_d / (f b), so that noise on a far
   floor does not look like a step),
2. height drop: ``height_p - height_q >= min_step_m`` in the gravity frame (the far side is lower;
   height = -g · P with P the camera-frame point),
3. the near side is horizontal: mean I_δ over the s_p / 2 rows below p is under ``flat_max``
   (at least half of those rows valid; near the bottom of the image, half of the rows left and
   at least 3: the drop right in front of the walker's feet must not be lost to the border),
4. the far side is not a wall: mean I_δ over the s_q / 2 rows above q is under ``far_flat_max``
   (rejects a shelf or table in front of a wall; looser than test 3 because the far side of a
   descending step is often a thin, noisy tread sliver next to a riser seen from the side),

and p is the top-most pixel of its run of such pixels in the column (the last near pixel at the
boundary). A run longer than ``span_px + 1`` rows is a stack of drops (the nosings of a steep
flight seen from its top, a few rows apart); its bottom pixel -- the nearest drop -- is marked
as well.

4'. When the far side has depth but fewer than half of its s_q / 2 rows hold a valid I_δ (seen
   from the top of a steep flight, the lower treads are a stack of sub-pixel slivers, each a
   depth discontinuity where no normal is computed), test 4 cannot be evaluated. The far side is
   then accepted if the mean height of its valid pixels over those rows is at least
   ``min_step_m / 2`` below q's: the surface keeps falling away, as the treads of a descending
   flight do, whereas a wall behind a shelf rises above q.

A second kind of drop has no far side at all: when a stair is steeper than the viewing ray the
lower treads are hidden and the rays beyond the nosing find nothing within range (or only
invalid stereo). Then p is a drop pixel when test 3 holds, the ``max_gap_px`` rows above it are
invalid (up to 10 % stray speckles allowed) and its depth is below ``unseen_max_depth_m`` (well
inside the sensor range, where the floor, had it continued, would have been measured). Its drop
height is unknown (NaN).

A third kind is for heavily smoothed depth (block-matching maps that blur the discontinuity
into a ramp): along each column, the mean height over the k = max(s_p / 2, 2) rows below p
exceeds the mean height over the k rows above p by at least ``min_step_m``, both sides are
horizontal (tests 3-4 on I_δ, each window at least half valid), p's own height lies half-way
(within a quarter of the step; so a sharp discontinuity, handled exactly above, never fires
here) and the difference is the largest within ±median(k) rows of the column (non-maximum
suppression). A 6° ramp changes the height over such a window by only 2-4 cm at 3-5 m, a kerb
or step by its full height.

Drop height. Each drop pixel carries the height by which the far side lies below it:
``height_p - height_q`` for the first kind, the difference of the two window means for the
smoothed kind, unknown (NaN) for the unseen kind. A segment's ``drop_height_m`` is the mode of
these values at its chain points: the median of the densest 6 cm wide interval
(:func:`segment_drop_height`). Along a nosing most pixels measure one riser, but where the far
side is a stack of tread slivers some measure down to the tread after the next, which would
pull a plain median up. An edge whose far side is unseen on most of its chain is at least
``drop_unseen_min_m`` deep: lower values measured along it are the near floor's noise, not its
drop (a kerb's lower side would be seen).

From pixels to segments. Seen obliquely from the top of a flight, the nosings are parallel
image lines only a few rows apart; connected regions of the mask (the chain of Sec. III C) join
neighbouring nosings, and the column minima of such a region zig-zag between them. The mask is
therefore first grouped into coarse regions (dilated by ±1 row and ±``drop_group_radius_px``
pixels along u, then border following), and each region is split into lines: the line direction
θ is the one whose projection profile -- the histogram of t = -x sin θ + y cos θ in 1 px bins,
θ in 0.5° steps over ±85° -- is most peaked (largest sum of squared bin counts: the
projection-profile criterion of Baird 1987, "The skew angle of printed documents", for document
skew). Each pixel climbs the 3-bin smoothed profile to its local maximum; the pixels within
``drop_split_across_px`` + 0.5 px of the centre of that maximum's bin form one line, cut where
consecutive pixels along the line are more than ``drop_line_reach_px`` apart. The pixels left
over are split again with their own dominant direction (up to three directions per region).
Every line with at least S_e / (2 stride) pixels of the column-strided mask then goes through
the Sec. III C chain (column minima of 1 / (1 + drop), RDP, least-squares and 3D fits) like the
convex and concave edges, with one change: the 3D point of each drop pixel is the ray through
it cut with the horizontal plane of its near side (the mean height of the up to max(s_p / 2, 3)
valid rows below it, stopping at the next drop pixel below or at a height more than
``min_step_m / 2`` from the running mean), not the pixel's own depth, which at a discontinuity
is the noisiest of the image (``drop_on_near_plane``).

Implementation: the per-pixel tests run in compiled loops (numba) over stacked column
cumulative sums of I_δ, its valid count, the height and the depth-valid count, so that every
window mean is one difference of two sums (O(1) per pixel for any s_p); the arithmetic is
float32 in the order of the vectorised numpy expressions they replaced, and the two give
identical masks and heights (``tests/detect/test_drops.py`` keeps the numpy version as the
reference).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numba
import numpy as np

from assistant.detect.extract import label_regions, pieces_to_segments, region_pieces, unstride
from assistant.settings import EdgeThresholds
from assistant.types import CameraModel, LineSegment3D


def drop_mask(depth_m: np.ndarray, height_m: np.ndarray, i_delta: np.ndarray,
              s_px: np.ndarray, *, min_step_m: float = 0.08, min_jump_m: float = 0.05,
              rel_jump: float = 0.03, flat_max: float = 0.25, far_flat_max: float = 0.6,
              jump_z2: float = 0.0, span_px: int = 2,
              max_gap_px: int = 40, unseen_max_depth_m: float = 0.0,
              smooth_step: bool = False,
              far_unmeasured: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Binary mask of drop-edge pixels and their drop height.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W)
        Depth in metres, NaN invalid.
    height_m : ndarray, shape (H, W)
        Height of each pixel's 3D point along the gravity axis relative to the camera, metres
        (``-g · P``; negative below the camera), NaN invalid.
    i_delta : ndarray, shape (H, W)
        Orientation image (0 flat, 1 vertical), NaN invalid.
    s_px : ndarray, shape (H, W), int
        Depth-adaptive half window of eq. 4 (pixels).
    min_step_m, min_jump_m, rel_jump, flat_max, far_flat_max, jump_z2, span_px, max_gap_px
        Thresholds of tests 1-4 in the module docstring.
    unseen_max_depth_m : float
        If > 0, also mark "unseen" drops (see the module docstring) nearer than this.
    smooth_step : bool
        Also mark steps in the height profile of smoothed depth (see the module docstring).
    far_unmeasured : bool
        Accept a far side without usable orientation when its heights keep falling (test 4').

    Returns
    -------
    mask : ndarray, shape (H, W), bool
        Drop pixels (at most one per run, on the near side of the boundary).
    drop_m : ndarray, shape (H, W), float32
        The drop height (m) where ``mask`` is set: ``height_p - height_q`` for a depth
        discontinuity, the difference of the two window means for a smoothed step, NaN for an
        unseen far side; NaN elsewhere.
    """
    z = np.ascontiguousarray(depth_m, dtype=np.float32)
    hgt = np.where(np.isfinite(z), np.asarray(height_m, dtype=np.float32), np.float32(np.nan))
    idl = np.ascontiguousarray(i_delta, dtype=np.float32)
    h, w = z.shape
    mask = np.zeros((h, w), dtype=bool)
    drop_out = np.full((h, w), np.nan, dtype=np.float32)
    if h <= span_px:
        return mask, drop_out
    half = (np.maximum(np.asarray(s_px, dtype=np.int32), 2) // 2).astype(np.int32)
    f32 = np.float32
    cond, unseen, dq, cs = _discontinuities(
        z, hgt, idl, half, f32(min_step_m), f32(min_jump_m), f32(rel_jump), f32(flat_max),
        f32(far_flat_max), f32(jump_z2), int(span_px), int(max_gap_px),
        f32(unseen_max_depth_m), bool(far_unmeasured))
    smooth = np.zeros((h, w), dtype=bool)
    diff = np.full((h, w), -np.inf, dtype=np.float32)
    if smooth_step:
        smooth, diff = _height_steps(cs, hgt, half, min_step_m, flat_max, far_flat_max)
    _runs(cond, smooth, unseen, dq, diff, int(span_px), mask, drop_out)
    return mask, drop_out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _discontinuities(z: np.ndarray, hgt: np.ndarray, idl: np.ndarray, half: np.ndarray,
                     min_step: np.float32, min_jump: np.float32, rel_jump: np.float32,
                     flat_max: np.float32, far_flat_max: np.float32, jump_z2: np.float32,
                     span: int, max_gap: int, unseen_max: np.float32,
                     far_unmeasured: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    np.ndarray]:
    """Tests 1-4, 4' and the unseen kind at every pixel p (row v >= span).

    Returns ``cond`` (bool, the pixel passes), ``unseen`` (bool, it passes as an unseen drop),
    ``drop`` (float32, ``height_p - height_q`` where q exists, else NaN) and the stacked
    column cumulative sums ``cs`` (4, H + 1, W) float32 with a leading zero row: I_δ, its valid
    count, the height and the depth-valid count (invalid values count as 0). All arithmetic is
    float32, as in the array expressions of the method."""
    h, w = z.shape
    cs = np.zeros((4, h + 1, w), dtype=np.float32)
    last = np.full(w, -1, dtype=np.int64)
    qrow = np.full((h, w), -1, dtype=np.int64)  # last valid row at or above each row
    for v in range(h):
        for u in range(w):
            x = idl[v, u]
            dv = np.isfinite(x)
            zz = z[v, u]
            hh = hgt[v, u]
            ok = np.isfinite(zz) and np.isfinite(hh)
            cs[0, v + 1, u] = cs[0, v, u] + (x if dv else np.float32(0.0))
            cs[1, v + 1, u] = cs[1, v, u] + (np.float32(1.0) if dv else np.float32(0.0))
            cs[2, v + 1, u] = cs[2, v, u] + (hh if ok else np.float32(0.0))
            cs[3, v + 1, u] = cs[3, v, u] + (np.float32(1.0) if ok else np.float32(0.0))
            if ok:
                last[u] = v
            qrow[v, u] = last[u]
    cond = np.zeros((h, w), dtype=np.bool_)
    unseen = np.zeros((h, w), dtype=np.bool_)
    drop = np.full((h, w), np.nan, dtype=np.float32)
    half_step = np.float32(0.5) * min_step
    for p in range(span, h):
        for u in range(w):
            zp = z[p, u]
            hp = hgt[p, u]
            q = qrow[p - span, u]
            cand = False
            if q >= 0:
                drop[p, u] = hp - hgt[q, u]
                zq = z[q, u]
                lim = max(max(rel_jump * zp, min_jump), jump_z2 * zp * zp)
                cand = ((p - q) <= max_gap + span and zq - zp > lim
                        and hp - hgt[q, u] >= min_step)
            is_unseen = False
            if unseen_max > 0:
                lo = max(p - max_gap, 0)
                n_above = cs[3, p, u] - cs[3, lo, u]
                is_unseen = (np.isfinite(zp) and n_above <= 0.1 * max_gap
                             and p > max_gap + span and zp <= unseen_max)
            if not (cand or is_unseen):
                continue
            cq = 0 if is_unseen else q
            sp = half[p, u]
            b1 = min(p + 1 + sp, h)
            nb = cs[1, b1, u] - cs[1, p + 1, u]
            mean_below = (cs[0, b1, u] - cs[0, p + 1, u]) / nb
            sq = half[cq, u]
            a0 = max(cq - sq, 0)
            na = cs[1, cq, u] - cs[1, a0, u]
            mean_above = (cs[0, cq, u] - cs[0, a0, u]) / na
            far_ok = na >= 0.5 * sq and mean_above < far_flat_max
            if far_unmeasured and not far_ok:
                nh = cs[3, cq, u] - cs[3, a0, u]
                mean_h = (cs[2, cq, u] - cs[2, a0, u]) / nh
                far_ok = (na < 0.5 * sq and nh >= 0.5 * sq
                          and mean_h <= hgt[cq, u] - half_step)
            avail = b1 - p - 1
            near_ok = nb >= 0.5 * avail and nb >= min(sp, 3)
            if near_ok and mean_below < flat_max and (is_unseen or far_ok):
                cond[p, u] = True
                unseen[p, u] = is_unseen
    return cond, unseen, drop, cs


def _height_steps(cs: np.ndarray, hgt: np.ndarray, half: np.ndarray, min_step_m: float,
                  flat_max: float, far_flat_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Steps down in the column height profile (mean below - mean above >= min_step_m).

    ``cs`` is the stacked cumulative sum of :func:`_discontinuities`; each window mean is one
    difference of two of its rows, O(1) per pixel. Returns the step pixels after non-maximum
    suppression along the column (a pixel is kept if no pixel within ±``kk // 2`` rows has a
    larger difference, ``kk = 2 median(k) + 1``) and the mean difference (-inf elsewhere)."""
    k_img = np.maximum(half, 2)
    f32 = np.float32
    out, d, ks, n = _smooth_kernel(cs, hgt, k_img, f32(min_step_m), f32(flat_max),
                                   f32(far_flat_max))
    if n == 0:
        return out, d
    kk = int(max(3, 2 * int(np.median(ks[:n])) + 1))
    _column_nms(out, d, kk // 2)
    return out, d


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _column_nms(out: np.ndarray, d: np.ndarray, r: int) -> None:
    """Clear the pixels of ``out`` whose ``d`` is below the maximum of ``d`` over rows
    v - r .. v + r of their column (in place)."""
    h, w = out.shape
    for v in range(h):
        for u in range(w):
            if out[v, u]:
                x = d[v, u]
                for vv in range(max(v - r, 0), min(v + r + 1, h)):
                    if d[vv, u] > x:
                        out[v, u] = False
                        break


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _smooth_kernel(cs: np.ndarray, hgt: np.ndarray, k_img: np.ndarray,
                   min_step: np.float32, flat_max: np.float32,
                   far_flat_max: np.float32) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The window tests of the smoothed-step kind at every valid pixel (float32). Returns
    the passing pixels, their mean difference (-inf elsewhere), the window half sizes of the
    passing pixels (first ``n``) and ``n``."""
    h, w = hgt.shape
    out = np.zeros((h, w), dtype=np.bool_)
    d = np.full((h, w), -np.inf, dtype=np.float32)
    ks = np.empty(h * w, dtype=np.int64)
    n = 0
    for p in range(h):
        for u in range(w):
            hp = hgt[p, u]
            if not np.isfinite(hp):
                continue
            k = k_img[p, u]
            a0 = max(p - k, 0)
            b1 = min(p + 1 + k, h)
            ia = cs[0, p, u] - cs[0, a0, u]
            ina = cs[1, p, u] - cs[1, a0, u]
            ha = cs[2, p, u] - cs[2, a0, u]
            na = cs[3, p, u] - cs[3, a0, u]
            ib = cs[0, b1, u] - cs[0, p + 1, u]
            inb = cs[1, b1, u] - cs[1, p + 1, u]
            hb = cs[2, b1, u] - cs[2, p + 1, u]
            nb = cs[3, b1, u] - cs[3, p + 1, u]
            if not (na >= 0.5 * k and nb >= 0.5 * k and inb >= 0.5 * k and ina >= 0.5 * k):
                continue
            mb = hb / nb
            ma = ha / na
            diff = mb - ma
            if (ib / inb < flat_max and ia / ina < far_flat_max and diff >= min_step
                    and abs(hp - np.float32(0.5) * (ma + mb)) <= np.float32(0.25) * diff):
                out[p, u] = True
                d[p, u] = diff
                ks[n] = k
                n += 1
    return out, d, ks, n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _runs(cond: np.ndarray, smooth: np.ndarray, unseen: np.ndarray, dq: np.ndarray,
          diff: np.ndarray, span: int, mask: np.ndarray, drop_out: np.ndarray) -> None:
    """Top pixel of every run of ``cond | smooth`` in a column, and the bottom pixel of a run
    longer than ``span + 1`` rows (in place), with their drop heights."""
    h, w = cond.shape
    for u in range(w):
        run = 0
        for v in range(h):
            c = cond[v, u] or smooth[v, u]
            if not c:
                run = 0
                continue
            run += 1
            last = v == h - 1 or not (cond[v + 1, u] or smooth[v + 1, u])
            if run == 1 or (last and run > span + 1):
                mask[v, u] = True
                if cond[v, u]:
                    if not unseen[v, u]:
                        drop_out[v, u] = dq[v, u]
                else:
                    drop_out[v, u] = diff[v, u]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _line_chains(x: np.ndarray, y: np.ndarray, reach_px: float, across_px: float, min_px: int,
                 angle_step_deg: float, out: np.ndarray) -> int:
    """Label the points (x, y) of one region by the parallel lines they lie on (in place).

    The direction of the lines is the one whose projection profile across it -- the histogram
    of t = -x sin θ + y cos θ in 1 px bins -- is the most peaked (largest sum of squared bin
    counts; the projection-profile criterion of document skew estimation). Each point climbs
    the 3-bin smoothed profile to its local maximum; points within ``across_px`` of that
    maximum form one line, which is cut where consecutive points along it are more than
    ``reach_px`` apart. Chains with at least ``min_px`` points get labels 1, 2, ... in
    ``out``; the others stay 0. Returns the number of chains."""
    k = x.shape[0]
    best_score = -1.0
    best_th = 0.0
    n_ang = int(170.0 / angle_step_deg) + 1
    tmin0 = 1e18
    for i in range(k):
        tmin0 = min(tmin0, x[i])
    for ia in range(n_ang):
        th = np.deg2rad(-85.0 + ia * angle_step_deg)
        sn, cs = np.sin(th), np.cos(th)
        tmin = 1e18
        tmax = -1e18
        for i in range(k):
            t = -x[i] * sn + y[i] * cs
            tmin = min(tmin, t)
            tmax = max(tmax, t)
        nb = int(tmax - tmin) + 1
        hist = np.zeros(nb, dtype=np.int64)
        for i in range(k):
            hist[int(-x[i] * sn + y[i] * cs - tmin)] += 1
        score = 0.0
        for j in range(nb):
            score += float(hist[j]) * float(hist[j])
        if score > best_score:
            best_score = score
            best_th = th
    sn, cs = np.sin(best_th), np.cos(best_th)
    t = -x * sn + y * cs
    s = x * cs + y * sn
    tmin = t.min()
    nb = int(t.max() - tmin) + 1
    hist = np.zeros(nb + 2, dtype=np.int64)
    for i in range(k):
        hist[int(t[i] - tmin) + 1] += 1
    sm = np.zeros(nb + 2, dtype=np.int64)
    for j in range(1, nb + 1):
        sm[j] = hist[j - 1] + hist[j] + hist[j + 1]
    peak = np.empty(k, dtype=np.int64)
    for i in range(k):
        j = int(t[i] - tmin) + 1
        while True:
            if sm[j + 1] > sm[j]:
                j += 1
            elif sm[j - 1] > sm[j]:
                j -= 1
            else:
                break
        peak[i] = j
    n = 0
    order = np.argsort(s)
    # per peak, the points in order along the line, cut at gaps
    last_s = np.full(nb + 2, -1e18)
    cur = np.zeros(nb + 2, dtype=np.int64)
    tmp = np.zeros(k, dtype=np.int64)
    nchain = 0
    for idx in range(k):
        i = order[idx]
        j = peak[i]
        # centre of the peak: the mean t of its 3 bins
        c = tmin + (j - 1) + 0.5
        if abs(t[i] - c) > across_px + 0.5:
            continue
        if s[i] - last_s[j] > reach_px or cur[j] == 0:
            nchain += 1
            cur[j] = nchain
        last_s[j] = s[i]
        tmp[i] = cur[j]
    size = np.zeros(nchain + 1, dtype=np.int64)
    for i in range(k):
        size[tmp[i]] += 1
    ids = np.zeros(nchain + 1, dtype=np.int64)
    for i in range(k):
        c = tmp[i]
        if c > 0 and size[c] >= min_px:
            if ids[c] == 0:
                n += 1
                ids[c] = n
            out[i] = ids[c]
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _split_lines(labels: np.ndarray, n: int, stride: int, reach_px: float, across_px: float,
                 min_px: int, angle_step_deg: float, passes: int) -> tuple[np.ndarray, int]:
    """Split every region of ``labels`` into the line chains of :func:`_line_chains`, in
    full-resolution pixel coordinates (columns ``stride`` apart). Returns int32 labels and
    their count (renumbered in order of the old labels)."""
    h, w = labels.shape
    cnt = np.zeros(n + 2, dtype=np.int64)
    for v in range(h):
        for u in range(w):
            cnt[labels[v, u] + 1] += 1
    start = np.zeros(n + 2, dtype=np.int64)
    for r in range(1, n + 1):
        start[r + 1] = start[r] + cnt[r + 1]
    m = start[n + 1]
    pv = np.empty(m, dtype=np.int64)
    pu = np.empty(m, dtype=np.int64)
    fill = start.copy()
    for v in range(h):
        for u in range(w):
            r = labels[v, u]
            if r > 0:
                pv[fill[r]] = v
                pu[fill[r]] = u
                fill[r] += 1
    out = np.zeros((h, w), dtype=np.int32)
    n_out = 0
    for r in range(1, n + 1):
        a, b = start[r], start[r + 1]
        if b - a < min_px:
            continue
        # the lines of the dominant direction first, then those of the next one among the
        # pixels left over, up to ``passes`` directions per region
        left = np.arange(a, b)
        for _ in range(passes):
            if left.size < min_px:
                break
            x = pu[left].astype(np.float64) * stride
            y = pv[left].astype(np.float64)
            lab = np.zeros(left.size, dtype=np.int64)
            nc = _line_chains(x, y, reach_px, across_px, min_px, angle_step_deg, lab)
            if nc == 0:
                break
            for i in range(left.size):
                if lab[i] > 0:
                    out[pv[left[i]], pu[left[i]]] = n_out + lab[i]
            n_out += nc
            left = left[lab == 0]
    return out, n_out


def drop_segments(depth_m: np.ndarray, height_m: np.ndarray, i_delta: np.ndarray,
                  s_px: np.ndarray, points3d: np.ndarray, gravity_unit: np.ndarray,
                  floor_h: float | None, th: EdgeThresholds, camera: CameraModel, stride: int,
                  near: np.ndarray) -> tuple[list[LineSegment3D], np.ndarray]:
    """Drop edges of one frame as 3D segments (camera frame), through the Sec. III C chain.

    Parameters
    ----------
    depth_m, height_m, i_delta, s_px : ndarray, shape (H, W / stride)
        Depth (m), height along -gravity (m), orientation image I_δ and window s_p (px), on
        every ``stride``-th column.
    points3d : ndarray, shape (H, W, 3)
        Full-resolution back-projected points (m, camera frame).
    gravity_unit : ndarray, shape (3,)
        Unit gravity (down) in the camera frame.
    floor_h : float or None
        Floor height along -gravity (m, negative below the camera), if known.
    th : EdgeThresholds
    camera : CameraModel
    stride : int
        Column stride of the strided images.
    near : ndarray of bool, shape (H, W / stride)
        Pixels within ``th.max_depth_m``.

    Returns
    -------
    segments : list of LineSegment3D
        Segments with ``kind == "drop"``.
    mask : ndarray of bool, shape (H, W / stride)
        The drop-pixel mask (for the debug view).
    """
    st = stride
    dmask, dstep = drop_mask(depth_m, height_m, i_delta, s_px, min_step_m=th.drop_min_step_m,
                             min_jump_m=th.drop_min_jump_m, rel_jump=th.drop_rel_jump,
                             flat_max=th.drop_near_flat_max,
                             far_flat_max=th.drop_far_flat_max, jump_z2=th.drop_jump_z2,
                             span_px=th.drop_span_px,
                             max_gap_px=th.drop_max_gap_px,
                             unseen_max_depth_m=th.drop_unseen_max_depth_m,
                             smooth_step=th.drop_smooth_step)
    # connect the one-pixel boundary across small breaks (up to 6 px along u; not along v,
    # where the nosings of a flight seen from above lie only a few rows apart)
    # before following borders
    dmask &= near
    kw = max(3, 7 // st)
    min_px = max(1, th.min_region_px // (2 * st))
    if th.drop_split_across_px > 0:
        r = max(1, int(th.drop_group_radius_px) // st)
        dm = cv2.dilate(dmask.astype(np.uint8), np.ones((3, 2 * r + 1), np.uint8)).astype(bool)
        labels, n = label_regions(dm, min_px)
        labels[~dmask] = 0
        if n:
            labels, n = _split_lines(labels, n, st, float(th.drop_line_reach_px),
                                     float(th.drop_split_across_px), min_px, 0.5, 3)
    else:
        dm = cv2.dilate(dmask.astype(np.uint8), np.ones((1, kw), np.uint8)).astype(bool)
        labels, n = label_regions(dm, min_px)
        labels[~dmask] = 0
    dcost = np.where(dmask, 1.0 / (1.0 + np.nan_to_num(dstep, nan=0.0)), np.nan)
    pieces = unstride(region_pieces(labels, n, dcost, th.rdp_epsilon_px, th.min_piece_px,
                                    subpixel=False), st)
    if th.drop_on_near_plane and pieces:
        # each drop pixel's 3D point on its near side's plane: the ray through the pixel cut
        # with the horizontal plane at the mean height of the rows below it up to the next
        # nosing (the flat near side of test 3), instead of the pixel's own depth, which at a
        # discontinuity is the noisiest of the image
        points3d = _points_on_near_plane(points3d, dmask, height_m, s_px, gravity_unit,
                                         camera, st, th.drop_min_step_m)
    segments = pieces_to_segments(pieces, "drop", points3d, gravity_unit, floor_h, th, camera,
                                  s_px, st)
    by_ends = {(pc.uv0, pc.uv1): pc for pc in pieces}
    out = []
    for seg in segments:
        pc = by_ends.get((seg.uv0, seg.uv1))
        out.append(replace(seg, drop_height_m=None if pc is None else
                           segment_drop_height(pc.points_uv, dstep, st,
                                               unseen_min_m=th.drop_unseen_min_m)))
    return out, dmask


def _points_on_near_plane(points3d: np.ndarray, mask: np.ndarray, height_m: np.ndarray,
                          s_px: np.ndarray, g: np.ndarray, camera: CameraModel,
                          stride: int, min_step_m: float) -> np.ndarray:
    """A copy of ``points3d`` (H, W, 3) in which the point of every ``mask`` pixel (strided
    (H, W / stride) images) lies on the horizontal plane of its near side (m, camera frame).

    The plane height is the mean of the valid heights over the max(s_p, 2) // 2 rows below
    the pixel (at least 3 rows), stopping early at the next mask pixel below (the next
    nosing) or where a height departs from the running mean by more than ``min_step_m / 2``;
    pixels without a valid row or whose ray does not go down keep their point."""
    out = points3d.copy()
    _near_plane_kernel(out, mask, np.ascontiguousarray(height_m, dtype=np.float32),
                       np.ascontiguousarray(s_px, dtype=np.int32), np.asarray(g, np.float64),
                       float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy),
                       int(stride), 0.5 * float(min_step_m))
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _near_plane_kernel(out: np.ndarray, mask: np.ndarray, hgt: np.ndarray, s_px: np.ndarray,
                       g: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                       stride: int, tol_m: float) -> None:
    """In-place core of :func:`_points_on_near_plane`."""
    h, w = mask.shape
    for v in range(h):
        for u in range(w):
            if not mask[v, u]:
                continue
            k = max(max(s_px[v, u], 2) // 2, 3)
            acc = 0.0
            n = 0
            for vv in range(v + 1, min(v + 1 + k, h)):
                if mask[vv, u]:
                    break  # the next nosing: its tread is not this one's near side
                x = hgt[vv, u]
                if np.isfinite(x):
                    if n >= 2 and abs(x - acc / n) > tol_m:
                        break  # a step in the heights (a nosing the mask missed)
                    acc += x
                    n += 1
            if n == 0:
                continue
            hn = acc / n
            uf = u * stride
            rx = (uf - cx) / fx
            ry = (v - cy) / fy
            den = -(g[0] * rx + g[1] * ry + g[2])
            if den > -1e-6 or hn >= 0.0:
                continue
            t = hn / den
            out[v, uf, 0] = rx * t
            out[v, uf, 1] = ry * t
            out[v, uf, 2] = t


def segment_drop_height(points_uv: np.ndarray, drop_m: np.ndarray, stride: int,
                        window_m: float = 0.06, unseen_min_m: float = 0.0) -> float | None:
    """Drop height (m) of one drop segment: the mode of the heights at its chain points.

    The per-pixel heights along a nosing are mostly one riser, but where the far side is a
    stack of tread slivers (a steep flight seen from its top) some pixels measure down to the
    tread after the next. The estimate is therefore the median of the densest ``window_m``-wide
    interval of the values (a shorth-style mode), which equals the median for the unimodal
    heights of a kerb.

    Where the far side is unseen (NaN: the unseen kind) on most of the chain, the edge is at
    least ``unseen_min_m`` deep and lower values are not its drop: the lower side of a kerb or
    a step lies well within the sensor's range just beyond it and would be seen along most of
    the edge. Such values come from the near floor's stereo noise next to the unseen boundary,
    passing the discontinuity or smoothed-step test on a few columns (the simulated 3.3 m
    gallery end of escalator-down seed 1, behind a glass rail over a lower level out of range:
    5 of 496 chain points at 4 m, all 0.09 m, two 1/8 px disparity steps of the floor, had
    made it a 0.10 m "kerb"). Deeper values on such a chain are kept: at the top of a
    descending flight a few columns see down to a lower tread (1-1.5 m).

    Parameters
    ----------
    points_uv : ndarray, shape (N, 2)
        Chain points (u, v) in full-resolution pixels (the mask pixels the segment was fitted
        to).
    drop_m : ndarray, shape (H, W / stride)
        Per-pixel drop height from :func:`drop_mask` (NaN where unknown).
    stride : int
        Column stride of ``drop_m``.
    window_m : float
        Width of the densest interval (m).
    unseen_min_m : float
        Least depth (m) of an edge whose far side is unseen on more than half its chain points
        (0: no such bound).

    Returns
    -------
    float or None
        The estimate (m, > 0); None if no chain point has a finite, positive height (a drop
        whose far side is unseen), counting on a mostly unseen chain only heights of at least
        ``unseen_min_m``.
    """
    h, w = drop_m.shape
    v = np.clip(np.rint(points_uv[:, 1]).astype(np.int64), 0, h - 1)
    u = np.clip(np.rint(points_uv[:, 0] / stride).astype(np.int64), 0, w - 1)
    d = drop_m[v, u]
    unseen = int(np.count_nonzero(np.isnan(d)))
    d = np.sort(d[np.isfinite(d) & (d > 0)])
    if 2 * unseen > unseen + d.size:  # the far side unseen on most of the chain
        d = d[d >= unseen_min_m]
    if d.size == 0:
        return None
    # for each value, how many values lie in [d_i, d_i + window_m]; the first densest interval
    end = np.searchsorted(d, d + window_m, side="right")
    i = int(np.argmax(end - np.arange(d.size)))
    return float(np.median(d[i:end[i]]))
