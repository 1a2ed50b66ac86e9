"""Line-track map: stair edges tracked in a fixed world frame (Harms et al. 2015, Sec. III D).

Harms, Rehder, Schwarze, Lauer, "Detection of ascending stairs using stereo vision", IROS 2015.
Section III D ("Tracking") keeps a map of 3D line *tracks* in a world frame that is held fixed by
visual odometry:

1. every convex / concave (and, here, drop) segment detected in the current camera frame is moved
   into the world frame with the odometry pose ``T_world_cam``;
2. it is associated with the closest existing track of a compatible kind (distance of the
   segment to the track line below ``associate_max_m`` and direction within
   ``associate_max_deg``);
3. an unassociated segment opens a new track only if it is at least ``d_min`` away from every
   other track of a compatible kind (otherwise it is dropped as a duplicate);
4. a track is *valid* when it got at least ``n_min`` detections within the last ``T_p`` frames;
5. tracks outside the field of view are kept (they are behind or beside the walker: the model
   still needs the steps already passed); tracks in the field of view that were not detected for
   ``T_p`` frames are erased. "In the field of view" means where the detector can see the
   edge: the track centre in the image, inside ``view_margin_px`` of the border and, at the
   bottom, by the image height of ``view_context_m`` (a riser and the filter support) more --
   the detector needs the surface under a nosing too, so a nosing at the bottom border (the
   first steps, when the walker stands at the foot of a flight) is not erased for going
   undetected.

Paper defaults: n_min = 3, T_p = 15, d_min = 0.2 m (``LineMapThresholds``).

Track parameters (a point on the line, its direction, the two extents along it) are filtered.
The paper uses a running average of the associated detections (``filter="mean"``). The
alternative ``filter="kalman"`` runs a filterpy Kalman filter per track on the same parameters
with a measurement noise that grows with depth like stereo triangulation (sigma_z ~ z^2) and a
small process noise for odometry drift; ``benchmarks/eval_tracking.py --compare-filters``
measures which is better and the default follows that measurement.

Two additions over the paper, both for the geometry a walker needs:

- *Kinds.* Convex and drop edges are the same physical thing (a step nosing; the edge detector
  calls it "drop" when the riser below it is hidden, i.e. on descending stairs), so they share
  tracks; concave edges (tread / riser corners) are kept apart, and ``d_min`` only applies within
  a compatible kind -- a nosing and the concave corner below it are only one riser (~0.17 m)
  apart, less than d_min.
- *Extent as the union of the observations.* An edge is rarely detected over its whole length
  in one frame (a part is occluded, out of range, or the detector's test fails along it), so an
  average of the observed end points underestimates the length. A track's extent along its
  direction is the union of its observations: each end is the ``extent_support``-th most
  extreme observed end (2 by default: one observation alone cannot stretch a track), pushed out
  to the outermost *clipped* end (an end at the image border or at the far depth limit is where
  the view ends, not the edge; it may only lengthen the extent). ``extent="median"`` keeps the
  earlier rule (median of the unclipped ends) for comparison.
- *Width ends.* The union's ``extent_support``-th most extreme of up to 64 noisy end
  observations lies about two of their standard deviations beyond the true end (an order
  statistic), further where a detection ran on past the end (a wall's foot, a step's side
  face seen obliquely): flights came out 5-10 cm too wide near (session 3: +5.3 cm pooled,
  +9 cm within 3 m on up flights). :func:`width_ends` gives each end as the
  ``width_quantile`` quantile of the observed ends instead (0.75: an end seen in full on a
  quarter of the frames still counts); the stair model measures widths on them, while the
  extent (association, overlap tests, distances) stays the union.
- *Pieces of one edge.* Collinear tracks of one kind group whose extents are separated by at
  most ``associate_max_gap_m`` (the association gate for a new detection) are one edge seen in
  pieces and are merged.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from assistant.settings import LineMapThresholds
from assistant.types import CameraModel, EdgeKind, LineSegment3D

__all__ = ["LineMap", "LineTrack", "Tracks", "kind_group", "segment_to_world",
           "line_distance_m", "width_ends"]


@numba.njit(cache=True, nogil=True)
def _association(mid: np.ndarray, p0: np.ndarray, p1: np.ndarray, d_obs: np.ndarray,
                 C: np.ndarray, D: np.ndarray, LO: np.ndarray, HI: np.ndarray,
                 G: np.ndarray, group: int, cos_gate: float, max_gap: float,
                 max_dist: float) -> tuple[int, float]:
    """The track a world segment associates with, and its distance to the nearest track.

    Parameters
    ----------
    mid, p0, p1, d_obs : ndarray, shape (3,)
        The segment's midpoint, end points (m) and unit direction.
    C, D : ndarray, shape (n, 3)
        Tracks' line points (m) and unit directions.
    LO, HI : ndarray, shape (n,)
        Tracks' extents along ``D`` from ``C`` (m; inf when unknown).
    G : ndarray, shape (n,)
        Tracks' kind groups (0 nosing, 1 concave); ``group`` is the segment's.
    cos_gate, max_gap, max_dist : float
        The association gates (``associate_max_deg`` as a cosine, ``associate_max_gap_m``,
        ``associate_max_m``).

    Returns
    -------
    (best, min_dist)
        Index of the track of the segment's group with the smallest perpendicular distance
        of the midpoint to its line among those within the gates (-1: none), and
        ``min_dist``, the smallest hypot(perpendicular distance, gap along the line) to any
        track of the group (inf: none) -- the d_min test of a new track.
    """
    best = -1
    best_d = np.inf
    min_dist = np.inf
    for k in range(C.shape[0]):
        if G[k] != group:
            continue
        vx, vy, vz = mid[0] - C[k, 0], mid[1] - C[k, 1], mid[2] - C[k, 2]
        dx, dy, dz = D[k, 0], D[k, 1], D[k, 2]
        along = vx * dx + vy * dy + vz * dz
        dist = math.sqrt(max(vx * vx + vy * vy + vz * vz - along * along, 0.0))
        ta = (p0[0] - C[k, 0]) * dx + (p0[1] - C[k, 1]) * dy + (p0[2] - C[k, 2]) * dz
        tb = (p1[0] - C[k, 0]) * dx + (p1[1] - C[k, 1]) * dy + (p1[2] - C[k, 2]) * dz
        if ta > tb:
            ta, tb = tb, ta
        gap = max(0.0, max(ta - HI[k], LO[k] - tb))
        if not math.isfinite(gap):
            gap = 0.0
        h = math.hypot(dist, gap)
        if h < min_dist:
            min_dist = h
        # several pieces of one edge in one frame all go to its track (hits count once)
        if (abs(dx * d_obs[0] + dy * d_obs[1] + dz * d_obs[2]) >= cos_gate and gap <= max_gap
                and dist < max_dist and dist < best_d):
            best, best_d = k, dist
    return best, min_dist


_MAX_END_OBS = 64  # end observations kept per track end (median of these)
_MAX_EXTREMES = 8  # most extreme end observations kept per track end (union extent)


def _median(x: list) -> float:
    y = sorted(x)
    n = len(y)
    return float(y[n // 2] if n % 2 else 0.5 * (y[n // 2 - 1] + y[n // 2]))


def _quantile(x: list, q: float) -> float:
    """The ``q``-quantile (0..1) of ``x``, linear between order statistics (numpy's default
    rule, without the array overhead for the <= 64 values of one track end)."""
    y = sorted(x)
    h = (len(y) - 1) * q
    k = int(h)
    if k + 1 >= len(y):
        return float(y[-1])
    return float(y[k] + (h - k) * (y[k + 1] - y[k]))


def _keep_extreme(vals: list, v: float, low: bool) -> None:
    """Insert ``v`` into ``vals``, the ``_MAX_EXTREMES`` smallest (``low``, ascending) or
    largest (descending) end observations so far."""
    key = v if low else -v
    k = 0
    while k < len(vals) and (vals[k] if low else -vals[k]) <= key:
        k += 1
    if k < _MAX_EXTREMES:
        vals.insert(k, v)
        if len(vals) > _MAX_EXTREMES:
            vals.pop()


def _add_drop(s: _TrackState, drop_m: float | None) -> None:
    """Accumulate a detection's drop height (``LineSegment3D.drop_height_m``), where given."""
    if drop_m is not None and math.isfinite(drop_m):
        s.drop_sum += float(drop_m)
        s.drop_n += 1


def kind_group(kind: EdgeKind) -> str:
    """The association group of an edge kind: ``"nosing"`` (convex, drop) or ``"concave"``."""
    return "concave" if kind == "concave" else "nosing"


@dataclass(frozen=True)
class LineTrack:
    """One tracked stair edge in the world frame.

    Attributes
    ----------
    id : int
        Stable track id (never reused within one map).
    segment : LineSegment3D
        The filtered edge, ``frame="world"``, ``support`` = number of detections,
        ``residual`` = RMS distance (m) of the associated detections to the track line.
    n_detections : int
        Detections associated over the track's life.
    last_seen_frame : int
        Frame index of the last associated detection.
    valid : bool
        At least ``n_min`` detections within the last ``T_p`` frames.
    hits_recent : int
        Detections within the last ``T_p`` frames.
    first_seen_frame : int
        Frame index of the first detection.
    kind_counts : tuple of (kind, count)
        How often each edge kind was associated (the segment's kind is the majority).
    clipped : tuple of bool
        Whether the (p0, p1) extent is only a lower bound (never seen unclipped).
    in_view : bool
        The track centre projected into the current image within the depth range.
    drop_height_m : float or None
        Mean height (m) of the drop beyond the edge over the detections that carried one
        (``LineSegment3D.drop_height_m``, from the drop detector); None when none did.
    n_drop_heights : int
        How many detections carried a drop height.
    width_trim_m : tuple of float
        How far (m) inside ``segment.p0`` and ``segment.p1`` the edge ends for measuring a
        flight's width (:meth:`_TrackState.width_extent`, ``LineMapThresholds.width_quantile``:
        a quantile of the observed ends instead of the union's extreme ones); see
        :func:`width_ends`.
    """

    id: int
    segment: LineSegment3D
    n_detections: int
    last_seen_frame: int
    valid: bool
    hits_recent: int
    first_seen_frame: int = 0
    kind_counts: tuple[tuple[str, int], ...] = ()
    clipped: tuple[bool, bool] = (False, False)
    in_view: bool = False
    drop_height_m: float | None = None
    n_drop_heights: int = 0
    width_trim_m: tuple[float, float] = (0.0, 0.0)


class Tracks(tuple):
    """What :meth:`LineMap.update` returns: the tracks (a tuple of :class:`LineTrack`, used as
    one) and, as ``detections``, that frame's edge segments in the world frame -- every one
    the map was given and kept as long enough, associated, opening a track or dropped as a
    duplicate alike: ``(p0 (n, 3), p1 (n, 3), concave (n,) bool)``. The stair model's count
    completeness looks for an edge at a next-step place among them, whatever the tracks made
    of it (a track may have absorbed it and lie elsewhere)."""

    detections: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def width_ends(t: LineTrack) -> tuple[np.ndarray, np.ndarray]:
    """World end points (3,) of track ``t`` for measuring a flight's width: its segment's
    ends moved inwards by ``t.width_trim_m`` (at most to its midpoint)."""
    p0 = np.asarray(t.segment.p0, dtype=np.float64)
    p1 = np.asarray(t.segment.p1, dtype=np.float64)
    d = p1 - p0
    L = float(np.sqrt(d @ d))
    if L <= 1e-9 or t.width_trim_m == (0.0, 0.0):
        return p0, p1
    a, b = min(t.width_trim_m[0], 0.5 * L), min(t.width_trim_m[1], 0.5 * L)
    return p0 + d * (a / L), p1 - d * (b / L)


def segment_to_world(seg: LineSegment3D, T_world_cam: np.ndarray) -> LineSegment3D:
    """Move a camera-frame segment into the world frame (a world segment is returned as is)."""
    if seg.frame == "world":
        return seg
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    p0 = R @ np.asarray(seg.p0, dtype=np.float64) + t
    p1 = R @ np.asarray(seg.p1, dtype=np.float64) + t
    return dataclasses.replace(seg, p0=p0, p1=p1, frame="world")


def line_distance_m(c: np.ndarray, d: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Perpendicular distance of points ``p`` (..., 3) to the line through ``c``, unit ``d``."""
    v = np.asarray(p, dtype=np.float64) - c
    along = v @ d
    return np.linalg.norm(v - along[..., None] * d, axis=-1)


@dataclass
class _TrackState:
    """Mutable per-track state (private; published as a frozen :class:`LineTrack`)."""

    id: int
    kind_counts: dict[str, int]
    group: str
    c: np.ndarray  # (3,) point on the line (near the first detection)
    d: np.ndarray  # (3,) unit direction, sign fixed at creation
    first_seen: int
    last_seen: int
    hits: deque = field(default_factory=deque)
    n_det: int = 0
    # running-average sums (paper): weighted sums of line point and direction
    w_sum: float = 0.0
    c_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    d_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kf: Any = None  # filterpy.kalman.KalmanFilter when filter == "kalman"
    # extents along d relative to c: sums of unclipped observations and max of clipped ones
    # extents along d: unclipped end observations (stored + ext_off = current coordinate)
    # and the outermost clipped ones (the edge goes on at least that far)
    lo_vals: list = field(default_factory=list)
    hi_vals: list = field(default_factory=list)
    ext_off: float = 0.0
    lo_clip: float = np.inf
    hi_clip: float = -np.inf
    lo_ext: list = field(default_factory=list)  # smallest unclipped lo ends, ascending
    hi_ext: list = field(default_factory=list)  # largest unclipped hi ends, descending
    drop_sum: float = 0.0  # drop heights beyond the edge (sum, count) where the detector gave one
    drop_n: int = 0
    support: int = 0  # LineMapThresholds.extent_support, 0 for the median rule
    resid_sq: float = 0.0
    missed_in_view: int = 0
    in_view: bool = False
    pub: tuple | None = None  # (n_det, published segment, kind counts) cache
    pub_track: tuple | None = None  # ((n_det, hits, in_view), LineTrack) cache
    ext_cache: tuple | None = None  # extent() cache, cleared whenever the extents change

    @property
    def kind(self) -> str:
        return max(self.kind_counts.items(), key=lambda kv: (kv[1], kv[0] != "drop"))[0]

    def extent(self) -> tuple[float, float, bool, bool]:
        """(lo, hi, lo_clipped, hi_clipped) along ``d`` from ``c``: the union of the
        observations (``support``-th most extreme unclipped end) or, with ``support`` 0, the
        median of the unclipped ends; both pushed out to the outermost clipped end."""
        if self.ext_cache is not None:
            return self.ext_cache
        support = self.support
        lo_clipped = not self.lo_vals
        hi_clipped = not self.hi_vals
        if support > 0:
            lo_u = self.lo_ext[min(support, len(self.lo_ext)) - 1] if self.lo_ext else np.inf
            hi_u = self.hi_ext[min(support, len(self.hi_ext)) - 1] if self.hi_ext else -np.inf
        else:
            lo_u = _median(self.lo_vals) if self.lo_vals else np.inf
            hi_u = _median(self.hi_vals) if self.hi_vals else -np.inf
        lo = self.lo_clip if lo_clipped else min(lo_u + self.ext_off, self.lo_clip)
        hi = self.hi_clip if hi_clipped else max(hi_u + self.ext_off, self.hi_clip)
        self.ext_cache = (float(lo), float(hi), lo_clipped, hi_clipped)
        return self.ext_cache

    def width_extent(self, q: float) -> tuple[float, float]:
        """(lo, hi) along ``d`` from ``c`` for the width: each end the ``q``-quantile of the
        unclipped end observations, outwards, pushed out to the outermost clipped end like
        :meth:`extent`. The union's k-th most extreme of up to 64 noisy ends lies beyond the
        edge by about two of their standard deviations (an order statistic), plus any
        observation that ran on past the end (a wall's foot, a step's side face seen
        obliquely); a quantile is free of both while an end seen in full on a quarter of the
        frames still counts."""
        lo, hi, lo_clipped, hi_clipped = self.extent()
        if q <= 0.0:
            return lo, hi
        if not lo_clipped:
            lo = min(_quantile(self.lo_vals, 1.0 - q) + self.ext_off, self.lo_clip)
        if not hi_clipped:
            hi = max(_quantile(self.hi_vals, q) + self.ext_off, self.hi_clip)
        return float(lo), float(hi)


class LineMap:
    """The map of line tracks (Harms et al. 2015, Sec. III D). State is explicit: call
    :meth:`update` once per frame, in frame order.

    Parameters
    ----------
    th : LineMapThresholds
        n_min, T_p, d_min, association gates, filter choice, field-of-view limits.
    camera : CameraModel
        Used for the field-of-view test (erase rule) and to recognise clipped end points.
    """

    def __init__(self, th: LineMapThresholds, camera: CameraModel) -> None:
        self.th = th
        self.camera = camera
        self._tracks: list[_TrackState] = []
        self._next_id = 0
        self._cos_gate = float(np.cos(np.radians(th.associate_max_deg)))
        self._support = th.extent_support if th.extent == "union" else 0
        self._dir_len = th.filter == "weighted_mean" and th.direction_weight_length
        self.frame_index = -1

    # ----------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every track (e.g. after the odometry was lost)."""
        self._tracks.clear()
        self.frame_index = -1

    @property
    def tracks(self) -> tuple[LineTrack, ...]:
        """The current tracks (valid and not yet valid)."""
        return tuple(self._publish(s) for s in self._tracks)

    # ----------------------------------------------------------------------------------------
    def _meas_sigma_m(self, depth_m: float) -> float:
        """Stereo-like measurement noise of a 3D edge at ``depth_m`` (metres)."""
        th = self.th
        return float(np.hypot(th.meas_sigma0_m, th.meas_sigma_quad * depth_m * depth_m))

    def _clipped_all(self, P: np.ndarray, uvs: list) -> np.ndarray:
        """Per end point (rows of camera-frame ``P``): at the image border or the far depth
        limit. ``uvs`` are the detector's image points (None: projected)."""
        cam, m = self.camera, self.th.clip_margin_px
        if len(P) == 0:
            return np.zeros(0, dtype=bool)
        z = P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.fx * P[:, 0] / z + cam.cx
            v = cam.fy * P[:, 1] / z + cam.cy
        for k, uv in enumerate(uvs):
            if uv is not None:
                u[k], v[k] = uv
        far = z >= self.th.view_max_depth_m - self.th.clip_depth_band_m
        return (far | (z <= 1e-6) | (u < m) | (v < m) | (u > cam.width - 1 - m)
                | (v > cam.height - 1 - m))

    def _in_view_all(self, R_cw: np.ndarray, t_cw: np.ndarray,
                     lines: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        """Track centres inside the image (with margin) within the depth range (bool array).
        ``lines``: the tracks' (C, D, LO, HI) arrays when already made (:meth:`update`)."""
        if not self._tracks:
            return np.zeros(0, dtype=bool)
        if lines is None:
            ext = [s.extent() for s in self._tracks]
            lines = (np.array([s.c for s in self._tracks]), np.array([s.d for s in self._tracks]),
                     np.array([e[0] for e in ext]), np.array([e[1] for e in ext]))
        C, D, LO, HI = lines
        half = 0.5 * (LO + HI)
        mids = C + D * np.where(np.isfinite(LO) & np.isfinite(HI), half, 0.0)[:, None]
        P = mids @ R_cw.T + t_cw
        z = P[:, 2]
        cam, m = self.camera, self.th.view_margin_px
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.fx * P[:, 0] / z + cam.cx
            v = cam.fy * P[:, 1] / z + cam.cy
            # the detector needs the surface below an edge in the image too (the riser under a
            # nosing): an edge closer to the bottom border than that is not expected to be seen
            m_bottom = m + cam.fy * self.th.view_context_m / np.maximum(z, 1e-6)
        return ((z > self.th.view_min_depth_m) & (z < self.th.view_max_depth_m)
                & (u >= m) & (u <= cam.width - 1 - m) & (v >= m)
                & (v <= cam.height - 1 - m_bottom))

    # ----------------------------------------------------------------------------------------
    def _new_track(self, kind: EdgeKind, p0: np.ndarray, p1: np.ndarray, clip0: bool,
                   clip1: bool, w: float, sigma: float, frame: int,
                   drop_m: float | None, wd: float) -> None:
        d = p1 - p0
        d = d / np.linalg.norm(d)
        c = 0.5 * (p0 + p1)
        s = _TrackState(self._next_id, {kind: 1}, kind_group(kind), c.copy(), d.copy(),
                        frame, frame)
        s.support = self._support
        self._next_id += 1
        if self.th.filter == "kalman":
            # imported here: filterpy pulls in scipy.stats, seconds of start-up for the
            # default (running-average) filter that never uses it
            from filterpy.kalman import KalmanFilter

            kf = KalmanFilter(dim_x=6, dim_z=6)
            kf.x = np.concatenate([c, d]).reshape(6, 1)
            kf.F = np.eye(6)
            kf.H = np.eye(6)
            kf.P = np.diag([sigma**2] * 3 + [self._dir_sigma(sigma, p0, p1) ** 2] * 3)
            kf.Q = np.diag([self.th.process_sigma_m**2] * 3
                           + [np.radians(self.th.process_sigma_deg) ** 2] * 3)
            s.kf = kf
        s.w_sum = w
        s.c_sum = w * c
        s.d_sum = wd * d
        self._add_extent(s, float((p0 - s.c) @ s.d), float((p1 - s.c) @ s.d), clip0, clip1)
        s.hits.append(frame)
        s.n_det = 1
        _add_drop(s, drop_m)
        self._tracks.append(s)

    @staticmethod
    def _dir_sigma(sigma: float, p0: np.ndarray, p1: np.ndarray) -> float:
        return float(np.sqrt(2.0) * sigma / max(np.linalg.norm(p1 - p0), 0.05))

    @staticmethod
    def _add_extent(s: _TrackState, t0: float, t1: float, clip0: bool, clip1: bool) -> None:
        s.ext_cache = None
        if t0 > t1:
            t0, t1 = t1, t0
            clip0, clip1 = clip1, clip0
        if clip0:
            s.lo_clip = min(s.lo_clip, t0)
        else:
            s.lo_vals.append(t0 - s.ext_off)
            if len(s.lo_vals) > _MAX_END_OBS:
                del s.lo_vals[0]
            _keep_extreme(s.lo_ext, t0 - s.ext_off, low=True)
        if clip1:
            s.hi_clip = max(s.hi_clip, t1)
        else:
            s.hi_vals.append(t1 - s.ext_off)
            if len(s.hi_vals) > _MAX_END_OBS:
                del s.hi_vals[0]
            _keep_extreme(s.hi_ext, t1 - s.ext_off, low=False)

    def _associate(self, s: _TrackState, kind: EdgeKind, p0: np.ndarray, p1: np.ndarray,
                   clip0: bool, clip1: bool, w: float, sigma: float, frame: int,
                   drop_m: float | None, wd: float) -> None:
        d_obs = p1 - p0
        d_obs = d_obs / np.sqrt(d_obs @ d_obs)
        if d_obs @ s.d < 0:
            d_obs = -d_obs
        # the observed line's point closest to the track point (the running-average sample)
        c_obs = p0 + d_obs * float((s.c - p0) @ d_obs)
        v = 0.5 * (p0 + p1) - s.c
        perp = v - (v @ s.d) * s.d
        s.resid_sq += float(perp @ perp)
        if self.th.filter == "kalman":
            assert s.kf is not None
            s.kf.predict()
            sd = self._dir_sigma(sigma, p0, p1)
            s.kf.R = np.diag([sigma**2] * 3 + [sd**2] * 3)
            s.kf.update(np.concatenate([c_obs, d_obs]).reshape(6, 1))
            x = s.kf.x.ravel()
            new_d = x[3:] / np.linalg.norm(x[3:])
            new_c = x[:3]
        else:
            s.w_sum += w
            s.c_sum += w * c_obs
            s.d_sum += wd * d_obs
            new_c = s.c_sum / s.w_sum
            new_d = s.d_sum / np.sqrt(s.d_sum @ s.d_sum)
        # re-express the extents in the updated line parameters
        shift = float((new_c - s.c) @ new_d)
        s.ext_off -= shift
        s.ext_cache = None
        s.lo_clip -= shift
        s.hi_clip -= shift
        s.c, s.d = new_c, new_d
        self._add_extent(s, float((p0 - s.c) @ s.d), float((p1 - s.c) @ s.d), clip0, clip1)
        s.kind_counts[kind] = s.kind_counts.get(kind, 0) + 1
        _add_drop(s, drop_m)
        if not s.hits or s.hits[-1] != frame:
            s.hits.append(frame)
        s.n_det += 1
        s.last_seen = frame
        s.missed_in_view = 0

    # ----------------------------------------------------------------------------------------
    def update(self, segments_cam: list[LineSegment3D] | tuple[LineSegment3D, ...],
               T_world_cam: np.ndarray, frame_index: int) -> tuple[LineTrack, ...]:
        """Add one frame's detections and return every current track.

        Parameters
        ----------
        segments_cam : sequence of LineSegment3D
            This frame's edges in the camera frame (world-frame segments are accepted as is,
            but then clipped ends cannot be recognised).
        T_world_cam : ndarray, shape (4, 4)
            Odometry pose of the camera for this frame.
        frame_index : int
            Monotonic frame counter (used for T_p).

        Returns
        -------
        Tracks
            All tracks after the update (a tuple of LineTrack), ``valid`` ones first-class for
            the stair model; ``.detections`` holds this frame's segments in the world frame.
        """
        T = np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"frame {frame_index}: T_world_cam must be a finite 4x4 matrix")
        th = self.th
        self.frame_index = frame_index
        R, t = T[:3, :3], T[:3, 3]
        R_cw = R.T
        t_cw = -R.T @ t
        matched: set[int] = set()
        # the tracks as arrays: point, direction, extents, kind group (0 nosing, 1 concave)
        n_tr = len(self._tracks)
        C = np.array([s.c for s in self._tracks]).reshape(n_tr, 3)
        D = np.array([s.d for s in self._tracks]).reshape(n_tr, 3)
        ext = [s.extent() for s in self._tracks]
        LO = np.array([e[0] for e in ext], dtype=np.float64)
        HI = np.array([e[1] for e in ext], dtype=np.float64)
        G = np.array([1 if s.group == "concave" else 0 for s in self._tracks], dtype=np.int64)
        # all segments at once: world end points, depth, clipped ends, noise, weight
        segs = list(segments_cam)
        P0 = np.array([g.p0 for g in segs], dtype=np.float64).reshape(len(segs), 3)
        P1 = np.array([g.p1 for g in segs], dtype=np.float64).reshape(len(segs), 3)
        finite = np.isfinite(P0).all(axis=1) & np.isfinite(P1).all(axis=1)
        if not finite.all():
            segs = [g for g, ok in zip(segs, finite, strict=True) if ok]
            P0, P1 = P0[finite], P1[finite]
        is_cam = np.array([g.frame == "camera" for g in segs], dtype=bool)
        Pc0 = np.where(is_cam[:, None], P0, (P0 - t) @ R)  # camera frame
        Pc1 = np.where(is_cam[:, None], P1, (P1 - t) @ R)
        W0 = np.where(is_cam[:, None], P0 @ R.T + t, P0)  # world frame
        W1 = np.where(is_cam[:, None], P1 @ R.T + t, P1)
        lengths = np.linalg.norm(W1 - W0, axis=1)
        depth = np.where(is_cam, 0.5 * (Pc0[:, 2] + Pc1[:, 2]),
                         np.linalg.norm(0.5 * (Pc0 + Pc1), axis=1))
        sigma_all = np.hypot(th.meas_sigma0_m, th.meas_sigma_quad * depth * depth)
        clip_all = np.stack([self._clipped_all(Pc0, [g.uv0 for g in segs]),
                             self._clipped_all(Pc1, [g.uv1 for g in segs])], axis=1) & is_cam[:,
                                                                                             None]
        # longest (best supported) segments first, as they are the most reliable to associate
        for i in np.argsort(-lengths, kind="stable"):
            seg = segs[i]
            if lengths[i] < th.min_length_m or lengths[i] <= 0:
                continue
            p0, p1 = W0[i], W1[i]
            clip0, clip1 = bool(clip_all[i, 0]), bool(clip_all[i, 1])
            sigma = float(sigma_all[i])
            w = 1.0 if th.filter == "mean" else 1.0 / sigma**2
            # the direction's weight in the running average: with direction_weight_length
            # (weighted_mean only) times the squared length, m^2. A segment's direction error
            # is its end points' noise over its length (_dir_sigma), so a 0.3 m piece of a
            # nosing seen obliquely (+-15 deg) must not turn the track as much as the 1 m
            # detection beside it (session 7: approach-up seed 1, its first two nosing tracks
            # 15 deg apart and not chained until 2.2 m). The paper's mean stays unweighted.
            wd = w * float(lengths[i]) ** 2 if self._dir_len else w
            group = 1 if seg.kind == "concave" else 0
            drop_m = seg.drop_height_m
            mid = 0.5 * (p0 + p1)
            d_obs = (p1 - p0) / lengths[i]
            best_k, min_dist = _association(mid, p0, p1, d_obs, C, D, LO, HI, G, group,
                                            self._cos_gate, th.associate_max_gap_m,
                                            th.associate_max_m)
            if best_k >= 0:
                best = self._tracks[best_k]
                self._associate(best, seg.kind, p0, p1, clip0, clip1, w, sigma, frame_index,
                                drop_m, wd)
                matched.add(best.id)
                C[best_k], D[best_k] = best.c, best.d
                LO[best_k], HI[best_k] = best.extent()[:2]
            elif min_dist >= th.d_min_m:
                self._new_track(seg.kind, p0, p1, clip0, clip1, w, sigma, frame_index, drop_m,
                                wd)
                s_new = self._tracks[-1]
                matched.add(s_new.id)
                lo, hi = s_new.extent()[:2]
                C = np.vstack([C, s_new.c])
                D = np.vstack([D, s_new.d])
                LO, HI = np.append(LO, lo), np.append(HI, hi)
                G = np.append(G, group)
        # book-keeping: T_p window, field of view, erase rule
        keep: list[_TrackState] = []
        in_view = self._in_view_all(R_cw, t_cw, (C, D, LO, HI))
        for s, iv in zip(self._tracks, in_view, strict=True):
            while s.hits and s.hits[0] <= frame_index - th.t_p_frames:
                s.hits.popleft()
            s.in_view = bool(iv)
            if s.id not in matched and s.in_view:
                s.missed_in_view += 1
            if s.missed_in_view >= th.t_p_frames:
                continue  # in view, not detected for T_p frames: erased (Sec. III D)
            if s.n_det < th.n_min and frame_index - s.last_seen >= th.t_p_frames:
                continue  # never confirmed (fewer than n_min detections ever): noise, dropped
            keep.append(s)
        keep = self._merge_converged(keep)
        if th.max_tracks and len(keep) > th.max_tracks:
            keep.sort(key=lambda s: s.last_seen, reverse=True)
            keep = keep[: th.max_tracks]
            keep.sort(key=lambda s: s.id)
        self._tracks = keep
        out = Tracks(self._publish(s) for s in keep)
        used = lengths >= max(th.min_length_m, 1e-12)
        out.detections = (W0[used], W1[used],
                          np.array([g.kind == "concave" for g in segs], dtype=bool)[used])
        return out

    def _merge_converged(self, tracks: list[_TrackState]) -> list[_TrackState]:
        """Merge tracks of one kind group that have converged onto the same line.

        Two tracks may start further apart than d_min (early, noisy detections) and converge
        as their averages improve; once the younger one lies within ``merge_m`` of the older
        (and overlaps it, or is at most ``merge_max_gap_m`` beside it along the line: pieces
        of one edge), it is folded into the older one. Not in the paper; it keeps one track
        per physical edge.
        """
        th = self.th
        if len(tracks) < 2 or th.merge_m <= 0:
            return tracks
        n = len(tracks)
        C = np.array([s.c for s in tracks])
        D = np.array([s.d for s in tracks])
        ext = [s.extent() for s in tracks]
        lo = np.array([e[0] for e in ext])
        hi = np.array([e[1] for e in ext])
        mid = C + D * np.where(np.isfinite(lo + hi), 0.5 * (lo + hi), 0.0)[:, None]
        G = np.array([s.group == "concave" for s in tracks])
        # [i, j]: track j's midpoint within merge_m of track i's line, same group, parallel
        # (every pair at once from the tracks as they were before any fold this frame)
        V = mid[None, :, :] - C[:, None, :]
        along = np.einsum("ijk,ik->ij", V, D)
        dist = np.sqrt(np.maximum(np.einsum("ijk,ijk->ij", V, V) - along**2, 0.0))
        near = ((dist < th.merge_m) & (G[:, None] == G[None, :])
                & (np.abs(D @ D.T) >= self._cos_gate))
        near &= np.triu(np.ones((n, n), dtype=bool), 1)
        if not near.any():
            return tracks
        gone: set[int] = set()
        for i in np.nonzero(near.any(axis=1))[0]:
            if i in gone:
                continue
            for j in np.nonzero(near[i])[0]:
                if j in gone:
                    continue
                a, b = tracks[i], tracks[j]
                older, younger = (a, b) if a.first_seen <= b.first_seen else (b, a)
                lo_o, hi_o = older.extent()[:2]
                lo_y, hi_y = younger.extent()[:2]
                ty = sorted(((younger.c + younger.d * lo_y - older.c) @ older.d,
                             (younger.c + younger.d * hi_y - older.c) @ older.d))
                if np.isfinite(lo_o + hi_o) and (ty[0] > hi_o + th.merge_max_gap_m
                                                 or ty[1] < lo_o - th.merge_max_gap_m):
                    continue  # collinear but apart: not pieces of one edge
                self._fold(older, younger)
                gone.add(j if younger is b else i)
                if i in gone:
                    break
        return [s for k, s in enumerate(tracks) if k not in gone]

    @staticmethod
    def _fold(into: _TrackState, other: _TrackState) -> None:
        """Fold track ``other`` into ``into`` (counts, averages, extents, hits)."""
        sign = 1.0 if other.d @ into.d >= 0 else -1.0
        into.w_sum += other.w_sum
        into.c_sum = into.c_sum + other.c_sum
        into.d_sum = into.d_sum + sign * other.d_sum
        if into.kf is None:
            new_c = into.c_sum / into.w_sum
            new_d = into.d_sum / np.sqrt(into.d_sum @ into.d_sum)
            # re-express the extents of ``into`` in its updated line parameters
            shift = float((new_c - into.c) @ new_d)
            into.ext_off -= shift
            into.lo_clip -= shift
            into.hi_clip -= shift
            into.c, into.d = new_c, new_d
        for vals, off, name in ((other.lo_vals, other.ext_off, "lo"),
                                (other.hi_vals, other.ext_off, "hi")):
            for v in vals:
                p = other.c + other.d * (v + off)
                t = float((p - into.c) @ into.d)
                (into.lo_vals if (name == "lo") == (sign > 0) else into.hi_vals).append(
                    t - into.ext_off)
        for vals, name in ((other.lo_ext, "lo"), (other.hi_ext, "hi")):
            for v in vals:
                p = other.c + other.d * (v + other.ext_off)
                t = float((p - into.c) @ into.d) - into.ext_off
                low = (name == "lo") == (sign > 0)
                _keep_extreme(into.lo_ext if low else into.hi_ext, t, low=low)
        into.drop_sum += other.drop_sum
        into.drop_n += other.drop_n
        for bound, lo_side in ((other.lo_clip, True), (other.hi_clip, False)):
            if np.isfinite(bound):
                t = float((other.c + other.d * bound - into.c) @ into.d)
                if lo_side == (sign > 0):
                    into.lo_clip = min(into.lo_clip, t)
                else:
                    into.hi_clip = max(into.hi_clip, t)
        for k, c in other.kind_counts.items():
            into.kind_counts[k] = into.kind_counts.get(k, 0) + c
        into.hits = deque(sorted(set(into.hits) | set(other.hits)))
        into.n_det += other.n_det
        into.last_seen = max(into.last_seen, other.last_seen)
        into.first_seen = min(into.first_seen, other.first_seen)
        into.resid_sq += other.resid_sq
        into.missed_in_view = min(into.missed_in_view, other.missed_in_view)
        into.pub = None
        into.pub_track = None
        into.ext_cache = None

    # ----------------------------------------------------------------------------------------
    def _publish(self, s: _TrackState) -> LineTrack:
        lo, hi, lo_clipped, hi_clipped = s.extent()
        if s.pub is None or s.pub[0] != s.n_det:
            p0 = s.c + s.d * lo
            p1 = s.c + s.d * hi
            resid = float(np.sqrt(s.resid_sq / max(s.n_det - 1, 1)))
            seg = LineSegment3D(p0, p1, s.kind, "world", s.n_det, resid,  # type: ignore[arg-type]
                                float(0.5 * (p0[2] + p1[2])))
            drop = s.drop_sum / s.drop_n if s.drop_n else None
            if drop is not None:
                seg = dataclasses.replace(seg, drop_height_m=drop)
            wq = self.th.width_quantile
            trim = (0.0, 0.0)
            if wq > 0.0:
                wlo, whi = s.width_extent(wq)
                trim = (max(0.0, wlo - lo), max(0.0, hi - whi))
            s.pub = (s.n_det, seg, tuple(sorted(s.kind_counts.items())), drop, trim)
        hits = len(s.hits)
        key = (s.n_det, hits, s.in_view)
        if s.pub_track is not None and s.pub_track[0] == key:
            return s.pub_track[1]  # nothing it shows has changed since the last frame
        out = LineTrack(s.id, s.pub[1], s.n_det, s.last_seen, hits >= self.th.n_min, hits,
                        s.first_seen, s.pub[2], (lo_clipped, hi_clipped), s.in_view,
                        s.pub[3], s.drop_n, s.pub[4])
        s.pub_track = (key, out)
        return out
