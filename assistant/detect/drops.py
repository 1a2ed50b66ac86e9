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
into a ramp): along each column, the mean height over the s_p / 2 rows below p exceeds the mean
height over the s_p / 2 rows above p by at least ``min_step_m``, both sides are horizontal
(tests 3-4 on I_δ), p's own height lies half-way (within a quarter of the step; so a sharp
discontinuity, handled exactly above, never fires here) and the difference is the largest within
±s_p / 2 rows (non-maximum suppression). A 6° ramp changes the height over such a window by
only 2-4 cm at 3-5 m, a kerb or step by its full height.

Everything is vectorised: running maxima for q, cumulative sums evaluated only at the candidates
of tests 1-2, and column cumulative sums with per-pixel windows for the smoothed steps.
"""

from __future__ import annotations

import cv2
import numpy as np

from assistant.detect.extract import label_regions, pieces_to_segments, region_pieces, unstride
from assistant.settings import EdgeThresholds
from assistant.types import CameraModel, LineSegment3D


def _column_cumsum(x: np.ndarray) -> np.ndarray:
    h, w = x.shape
    cs = np.zeros((h + 1, w), dtype=np.float32)
    np.cumsum(x, axis=0, out=cs[1:])
    return cs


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
        ``height_p - height_q`` where ``mask`` is set (NaN for unseen drops), NaN elsewhere.
    """
    z = np.asarray(depth_m, dtype=np.float32)
    hgt = np.asarray(height_m, dtype=np.float32)
    h, w = z.shape
    valid = np.isfinite(z) & np.isfinite(hgt)
    dvalid = np.isfinite(i_delta)
    rows = np.arange(h, dtype=np.int32)[:, None]
    cols = np.arange(w, dtype=np.int32)[None, :]
    # last valid row at or above each row (-1 if none), then q for every row v >= span_px
    last_valid = np.where(valid, rows, np.int32(-1)).astype(np.int32)
    np.maximum.accumulate(last_valid, axis=0, out=last_valid)
    mask = np.zeros((h, w), dtype=bool)
    drop_out = np.full((h, w), np.nan, dtype=np.float32)
    if h <= span_px:
        return mask, drop_out
    # one stacked column cumulative sum (leading zero row) serves every window mean below:
    # channels I_δ sum, I_δ count, height sum, depth count
    cs = _stacked_cumsum(i_delta, dvalid, hgt, valid)
    q = last_valid[:-span_px]  # q for rows span_px .. h-1
    zp = z[span_px:]
    hp = hgt[span_px:]
    qi = (np.maximum(q, 0) * w + cols).ravel()
    zq = np.take(z.ravel(), qi).reshape(q.shape)
    hq = np.take(hgt.ravel(), qi).reshape(q.shape)
    rr = rows[span_px:]
    with np.errstate(invalid="ignore"):
        jump_lim = np.maximum(np.maximum(np.float32(rel_jump) * zp, np.float32(min_jump_m)),
                              np.float32(jump_z2) * zp * zp)
        cand = ((q >= 0) & ((rr - q) <= max_gap_px + span_px)
                & (zq - zp > jump_lim) & (hp - hq >= min_step_m))
        if unseen_max_depth_m > 0:
            # the floor ends and nothing is seen beyond although the floor's continuation would
            # be well inside the sensor range: a drop whose far side is unseen
            # (up to 10 % of the max_gap_px rows above may hold stray stereo speckles)
            cnv = cs[3]
            lo = np.maximum(rr - max_gap_px, 0)
            n_above = cnv[rr, cols] - cnv[lo, cols]
            unseen = (np.isfinite(zp) & (n_above <= 0.1 * max_gap_px)
                      & (rr > max_gap_px + span_px) & (zp <= unseen_max_depth_m))
            cand |= unseen
        else:
            unseen = np.zeros_like(cand)
    cv, cu = np.nonzero(cand)
    # flatness tests only at the (few) candidates
    cunseen = unseen[cv, cu]
    cq = np.where(cunseen, 0, q[cv, cu])
    pv = cv + span_px
    s = np.maximum(np.asarray(s_px, dtype=np.int32), 2) // 2
    sp = s[pv, cu]
    b1 = np.minimum(pv + 1 + sp, h)
    below = cs[:, b1, cu] - cs[:, pv + 1, cu]  # (4, n) sums over rows pv+1 .. pv+sp
    sq = s[cq, cu]
    a0 = np.maximum(cq - sq, 0)
    above = cs[:, cq, cu] - cs[:, a0, cu]  # (4, n) sums over rows cq-sq .. cq-1
    nb, na = below[1], above[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_below = below[0] / nb
        mean_above_q = above[0] / na
        far_ok = (na >= 0.5 * sq) & (mean_above_q < far_flat_max)
        if far_unmeasured:
            # test 4': the far side has depth but no usable orientation (a stack of tread
            # slivers, each a depth discontinuity); accept it if it keeps falling away
            nh = above[3]
            mean_h_above = above[2] / nh
            far_ok |= ((na < 0.5 * sq) & (nh >= 0.5 * sq)
                       & (mean_h_above <= hgt[cq, cu] - 0.5 * min_step_m))
        # near side measured over half its window; at the bottom of the image (the walker's
        # next step) over half of the rows that are left, and at least 3
        avail = b1 - pv - 1
        near_ok = (nb >= 0.5 * avail) & (nb >= np.minimum(sp, 3))
        ok = near_ok & (mean_below < flat_max) & (cunseen | far_ok)
    cond = np.zeros((h, w), dtype=bool)
    cond[pv[ok], cu[ok]] = True
    if smooth_step:
        cond |= _height_steps(cs, hgt, valid, s, min_step_m, flat_max, far_flat_max)
    mask[0] = cond[0]
    mask[1:] = cond[1:] & ~cond[:-1]
    # the bottom of a run longer than one discontinuity's (span_px + 1 rows): seen from the top
    # of a steep flight the nosings below project a few rows apart, every row of the stack is
    # "behind and lower" than the one below it, and the top of the run is the far-most nosing;
    # the nearest one -- the first drop the walker meets -- is the bottom of the run
    long_run = cond.copy()
    for k in range(1, span_px + 2):
        long_run[k:] &= cond[:-k]
        long_run[:k] = False
    mask[:-1] |= long_run[:-1] & ~cond[1:]
    mask[-1] |= long_run[-1]
    mv, mu = np.nonzero(mask)
    known = ~unseen[mv - span_px, mu]
    drop_out[mv[known], mu[known]] = hgt[mv[known], mu[known]] - hq[mv[known] - span_px,
                                                                      mu[known]]
    return mask, drop_out


def _stacked_cumsum(i_delta: np.ndarray, dvalid: np.ndarray, hgt: np.ndarray,
                    valid: np.ndarray) -> np.ndarray:
    """(4, H + 1, W) float32 column cumulative sums with a leading zero row of I_δ, its valid
    count, the height and the depth-valid count (invalid values count as 0)."""
    h, w = hgt.shape
    cs = np.zeros((4, h + 1, w), dtype=np.float32)
    x = np.where(dvalid, i_delta, np.float32(0.0))
    np.cumsum(x, axis=0, out=cs[0, 1:])
    np.cumsum(dvalid, axis=0, out=cs[1, 1:], dtype=np.float32)
    np.copyto(x, hgt, casting="unsafe")
    x[~valid] = 0.0
    np.cumsum(x, axis=0, out=cs[2, 1:])
    np.cumsum(valid, axis=0, out=cs[3, 1:], dtype=np.float32)
    return cs


def _height_steps(cs: np.ndarray, hgt: np.ndarray, valid: np.ndarray, half: np.ndarray,
                  min_step_m: float, flat_max: float, far_flat_max: float) -> np.ndarray:
    """Steps down in the column height profile (mean below - mean above >= min_step_m).

    ``cs`` is the stacked cumulative sum of :func:`_stacked_cumsum`. The window means are
    evaluated only where the height range over the largest window (±max k rows) reaches
    ``min_step_m``, a necessary condition (a mean difference never exceeds the range), which
    leaves out the floor and every other flat surface."""
    h, w = hgt.shape
    k_img = np.maximum(half, 2)
    kmax = int(k_img.max()) if k_img.size else 2
    hi = np.where(valid, hgt, np.float32(-np.inf)).astype(np.float32)
    lo = np.where(valid, hgt, np.float32(np.inf)).astype(np.float32)
    ker = np.ones((2 * kmax + 1, 1), np.uint8)
    rng = cv2.dilate(hi, ker, borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
    rng -= cv2.erode(lo, ker, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    with np.errstate(invalid="ignore"):
        pv, pu = np.nonzero(valid & (rng >= min_step_m))
    out = np.zeros((h, w), dtype=bool)
    if pv.size == 0:
        return out
    k = k_img[pv, pu]
    a0 = np.maximum(pv - k, 0)
    b1 = np.minimum(pv + 1 + k, h)
    above = cs[:, pv, pu] - cs[:, a0, pu]
    below = cs[:, b1, pu] - cs[:, pv + 1, pu]
    ia_, ina, ha, na = above
    ib_, inb, hb, nb = below
    with np.errstate(divide="ignore", invalid="ignore"):
        mb, ma = hb / nb, ha / na
        diff = mb - ma
        # p itself must lie on the ramp (half-way in height): at a sharp discontinuity no pixel
        # does, and the discontinuity tests above locate that edge exactly
        ok = ((na >= 0.5 * k) & (nb >= 0.5 * k) & (inb >= 0.5 * k) & (ina >= 0.5 * k)
              & (ib_ / inb < flat_max) & (ia_ / ina < far_flat_max) & (diff >= min_step_m)
              & (np.abs(hgt[pv, pu] - 0.5 * (ma + mb)) <= 0.25 * diff))
    if not ok.any():
        return out
    d = np.full((h, w), -np.inf, dtype=np.float32)
    d[pv[ok], pu[ok]] = diff[ok]
    out[pv[ok], pu[ok]] = True
    from scipy.ndimage import maximum_filter1d

    kk = int(max(3, 2 * int(np.median(k[ok])) + 1))
    return out & (d >= maximum_filter1d(d, size=kk, axis=0, mode="nearest"))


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
    dm = cv2.dilate(dmask.astype(np.uint8), np.ones((1, kw), np.uint8)).astype(bool)
    labels, n = label_regions(dm, max(1, th.min_region_px // (2 * st)))
    labels[~dmask] = 0
    dcost = np.where(dmask, 1.0 / (1.0 + np.nan_to_num(dstep, nan=0.0)), np.nan)
    pieces = unstride(region_pieces(labels, n, dcost, th.rdp_epsilon_px, th.min_piece_px,
                                    subpixel=False), st)
    segments = pieces_to_segments(pieces, "drop", points3d, gravity_unit, floor_h, th, camera,
                                  s_px, st)
    return segments, dmask
