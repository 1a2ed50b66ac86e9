"""Is there a tread in front of a step edge? A free-space test on the range image.

Beyond Harms et al. 2015: Sec. III B-C find convex and concave edges from the local profile of
I_δ alone, and a bookcase's shelf boards and book tops give the same local profile as a nosing
or the foot of a riser. What a step has, and a shelf front has not, is a *tread in front of
it*:

- the foot of a riser (concave edge) stands at the back of a tread (or the floor): a horizontal
  surface at the edge's own height that reaches at least a tread depth T_min (~0.2 m) towards
  the walker. The board in front of a row of books is 2-5 cm deep; beyond it the rays look down
  into the shelf below;
- the riser below a nosing (convex edge) reaches down by one riser height (0.06-0.30 m) to the
  previous tread, which again reaches T_min towards the walker. A row of books, a shelf front
  or a cabinet door continues down past every such height with open space in front of it.

Both are tested with the free-space constraint of range data: a pixel that measures depth Z
along its ray says that the ray is empty up to Z (Curless and Levoy 1996, "A volumetric method
for building complex models from range images", SIGGRAPH, Sec. 3: the space between the sensor
and the range surface is carved as empty). The hypothesised tread is a horizontal rectangle R
in the edge's gravity frame: along the whole edge, from ``support_tread_m`` to
``support_near_m`` in front of the edge's vertical plane (towards the camera), at the tread's
height (the edge's own height for a concave edge; for a convex one each height from
``support_riser_min_m`` to ``support_riser_max_m`` below it, in ``support_riser_step_m``
steps). Every pixel whose ray meets the plane inside R (the slab method, Kay and Kajiya 1986,
"Ray tracing complex scenes", SIGGRAPH, Sec. 4, with a slab of zero thickness) predicts the
depth t at which it would see the tread; its measured depth Z gives the *excess* Z - t:

- about 0 (within the stereo noise) where the tread is there;
- negative where something nearer hides it (no evidence against the tread);
- positive, by the distance to whatever the ray meets behind the plane, where R is empty.

A plane with at least ``support_min_rays`` rays whose median excess is more than
``support_excess_m + support_excess_rel Z^2`` (Z: the rays' median depth; stereo depth noise
grows with Z^2) is *empty*. The tread in front is missing when every tread plane it may lie in
is seen and empty; a plane unseen (outside the image, no valid depth, too few rays) or not
empty is no evidence against it.

Second, a riser ends: a step's riser is at most ``support_riser_max_m`` high, so its own
vertical plane beyond that (above the foot of a riser, below a nosing, over
``support_continue_m``) is not a surface: above a riser's foot the rays go on to the tread
behind (large positive excess), below a nosing they stop on the lower steps in front (large
negative excess). On a wall, a shelf front or a hedge the same rectangle lies on the surface
itself. *The riser goes on* in a bin when

- the median excess of all the bin's rays is within the allowance either way (a surface on
  the plane over most of the bin), and
- none of its ``support_continue_parts`` parts is seen *off* the plane: a part whose median
  excess is beyond ``support_off_plane_m`` (in front or behind) shows open air or the steps in
  front over that part.

The second clause is the clutter test for rough surfaces. A hedge or a bush is a vertical
surface with a relief of +-0.1 m (leaves, twigs): its parts scatter about the plane by up to
that much, one in front, one behind (a yawed or bumpy surface), while the bin as a whole
lies on it; it goes on. The end face of a side wall or a handrail post at a flight's side
covers part of a bin, and the part beside it is open to the tread behind, 0.2-0.5 m beyond
the plane (for a ray descending at alpha the excess is about (y - r) / sin(alpha) at a
height y above the riser's foot, r the riser; y - r >= 0.13 m here): it does not go on, and
the riser foot beside it is kept. (``support_continue_parts`` = 1: the first clause alone.)

Both tests are made in bins of ``support_bin_m`` along the edge. A bin where the tread in front
is missing or the riser goes on is not part of a step; the edge keeps its longest run of
other bins (:func:`trim_to_support`), and is dropped when there is none. The tests remove edges
only on evidence of that kind; an edge whose planes are unseen is kept.

All functions are stateless.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

from assistant.settings import EdgeThresholds
from assistant.types import CameraModel, LineSegment3D


@dataclass(frozen=True)
class TreadSupport:
    """The planes tested at one edge (:func:`front_tread_support`), in bins along the edge.

    Attributes
    ----------
    bin_edges_m : ndarray, shape (B + 1,)
        Bin limits along the edge's horizontal direction, metres from its midpoint.
    heights_m : ndarray, shape (P,)
        The tread heights tested in front of the edge, relative to it (negative = below).
    n_rays : ndarray, shape (P, B), int
        Rays with a valid depth through tread plane p inside bin b.
    median_excess_m, median_depth_m : ndarray, shape (P, B), float
        Their median excess (measured minus predicted depth) and median depth; NaN without
        rays.
    riser_n_rays, riser_median_excess_m, riser_median_depth_m : ndarray, shape (B, K)
        The same for the riser's own vertical plane beyond the highest riser (above a concave
        edge, below a convex one), each bin split into K equal parts.
    riser_bin_n_rays, riser_bin_median_excess_m, riser_bin_median_depth_m : ndarray, shape (B,)
        The same rays per bin (all K parts together); None: taken from the parts (K = 1).
    """

    bin_edges_m: np.ndarray
    heights_m: np.ndarray
    n_rays: np.ndarray
    median_excess_m: np.ndarray
    median_depth_m: np.ndarray
    riser_n_rays: np.ndarray
    riser_median_excess_m: np.ndarray
    riser_median_depth_m: np.ndarray
    riser_bin_n_rays: np.ndarray | None = None
    riser_bin_median_excess_m: np.ndarray | None = None
    riser_bin_median_depth_m: np.ndarray | None = None

    @staticmethod
    def _allowance(z: np.ndarray, th: EdgeThresholds) -> np.ndarray:
        z = np.nan_to_num(z, nan=0.0)
        return th.support_excess_m + th.support_excess_rel * z * z

    def front_empty(self, th: EdgeThresholds) -> np.ndarray:
        """(B,) bool: in bin b every tread plane is seen (``support_min_rays``) and empty (its
        median excess above ``support_excess_m + support_excess_rel Z^2``)."""
        if self.n_rays.size == 0:
            return np.zeros(len(self.bin_edges_m) - 1, dtype=bool)
        allow = self._allowance(self.median_depth_m, th)
        with np.errstate(invalid="ignore"):
            empty = (self.n_rays >= th.support_min_rays) & (self.median_excess_m > allow)
        return np.all(empty, axis=0)

    def riser_continues(self, th: EdgeThresholds) -> np.ndarray:
        """(B,) bool: in bin b the riser's vertical plane beyond the highest riser is seen
        (``support_min_rays``) and a surface is on it (the median excess of the bin's rays
        within the allowance either way), and no part of the bin that is seen has its median
        excess beyond ``support_off_plane_m`` either way. A wall, a shelf front or a hedge
        (relief +-0.1 m) spans the bin; the end face of a side wall or a handrail post
        beside a flight leaves a part open to the tread behind."""
        if self.riser_n_rays.size == 0:
            return np.zeros(len(self.bin_edges_m) - 1, dtype=bool)
        if self.riser_bin_n_rays is None:
            n_b, e_b, z_b = (self.riser_n_rays[:, 0], self.riser_median_excess_m[:, 0],
                             self.riser_median_depth_m[:, 0])
        else:
            n_b, e_b, z_b = (self.riser_bin_n_rays, self.riser_bin_median_excess_m,
                             self.riser_bin_median_depth_m)
        allow = self._allowance(z_b, th)
        with np.errstate(invalid="ignore"):
            on = (n_b >= th.support_min_rays) & (np.abs(e_b) <= allow)
            off = ((self.riser_n_rays >= th.support_min_rays)
                   & (np.abs(self.riser_median_excess_m) > th.support_off_plane_m))
        return on & ~np.any(off, axis=1)

    def contradicted_bins(self, th: EdgeThresholds) -> np.ndarray:
        """(B,) bool: not a step edge in bin b (the tread in front is empty, or the riser goes
        on past any riser height)."""
        out = self.front_empty(th)
        if self.riser_n_rays.size:
            out = out | self.riser_continues(th)
        return out

    def contradicted(self, th: EdgeThresholds) -> bool:
        """Not a step edge anywhere along the edge."""
        e = self.contradicted_bins(th)
        return bool(e.size) and bool(np.all(e))

    def kept_span(self, th: EdgeThresholds) -> tuple[float, float] | None:
        """(from, to) metres from the midpoint: the longest run of bins not contradicted (a
        step seen, or not enough seen to tell); None when every bin is contradicted.

        The same rules as :meth:`contradicted_bins`, in one compiled call
        (:func:`_kept_bins`)."""
        has_bins = self.riser_bin_n_rays is not None
        empty_i = np.zeros(0, dtype=np.int64)
        empty_f = np.zeros(0)
        found, i0, i1 = _kept_bins(
            len(self.bin_edges_m) - 1, self.n_rays, self.median_excess_m, self.median_depth_m,
            np.ascontiguousarray(self.riser_n_rays), np.ascontiguousarray(
                self.riser_median_excess_m), np.ascontiguousarray(self.riser_median_depth_m),
            self.riser_bin_n_rays if has_bins else empty_i,
            self.riser_bin_median_excess_m if has_bins else empty_f,
            self.riser_bin_median_depth_m if has_bins else empty_f, has_bins,
            int(th.support_min_rays), float(th.support_excess_m), float(th.support_excess_rel),
            float(th.support_off_plane_m))
        if not found:
            return None
        return float(self.bin_edges_m[i0]), float(self.bin_edges_m[i1 + 1])


@numba.njit(cache=True, nogil=True)
def _kept_bins(nb: int, n_rays: np.ndarray, med_e: np.ndarray, med_z: np.ndarray,
               rn: np.ndarray, re: np.ndarray, rz: np.ndarray, bn: np.ndarray,
               be: np.ndarray, bz: np.ndarray, has_bins: bool, min_rays: int,
               excess_m: float, excess_rel: float, off_plane_m: float
               ) -> tuple[bool, int, int]:
    """:meth:`TreadSupport.contradicted_bins` and the longest run of the other bins, compiled.

    ``n_rays``/``med_e``/``med_z`` (P, B): the tread planes; ``rn``/``re``/``rz`` (B, K): the
    riser's parts; ``bn``/``be``/``bz`` (B,): its bins (``has_bins``; else part 0). A bin is
    contradicted when every tread plane is seen and empty (median excess above
    ``excess_m + excess_rel Z^2``, NaN depth as 0), or the riser goes on (the bin seen, its
    median excess within that allowance either way, and no seen part beyond
    ``off_plane_m``). Returns (found, first, last) of the first longest run of bins not
    contradicted.
    """
    bad = np.zeros(nb, dtype=np.bool_)
    p = n_rays.shape[0]
    if n_rays.size > 0:
        for b in range(nb):
            all_empty = True
            for i in range(p):
                z = med_z[i, b]
                if np.isnan(z):
                    z = 0.0
                allow = excess_m + excess_rel * z * z
                if not (n_rays[i, b] >= min_rays and med_e[i, b] > allow):
                    all_empty = False
                    break
            bad[b] = all_empty
    if rn.size > 0:
        k = rn.shape[1]
        for b in range(nb):
            if has_bins:
                n_b, e_b, z_b = bn[b], be[b], bz[b]
            else:
                n_b, e_b, z_b = rn[b, 0], re[b, 0], rz[b, 0]
            if np.isnan(z_b):
                z_b = 0.0
            allow = excess_m + excess_rel * z_b * z_b
            on = n_b >= min_rays and abs(e_b) <= allow
            off = False
            for j in range(k):
                if rn[b, j] >= min_rays and abs(re[b, j]) > off_plane_m:
                    off = True
            if on and not off:
                bad[b] = True
    best0 = -1
    best1 = -1
    i = 0
    while i < nb:
        if bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < nb and not bad[j + 1]:
            j += 1
        if best0 < 0 or j - i > best1 - best0:
            best0, best1 = i, j
        i = j + 1
    return best0 >= 0, best0, best1


@numba.njit(cache=True, nogil=True, inline="always")
def _ray_hit(rx: float, ry: float, axes: np.ndarray, c0: np.ndarray, axis: int, other: int,
             value: float, s_half: float, lo: float, hi: float) -> tuple[float, float]:
    """Where the ray of normalised image point (rx, ry) meets the rectangle of
    :func:`_plane_rays` (``c0``: the centre in the rectangle's coordinates): (t, c_0), the
    ray's depth and the position along the edge; t = -1 when it misses (parallel to the plane,
    behind the camera, or outside the rectangle)."""
    # coordinate k of the ray point at depth t: t * rd_k - c0[k]
    rdn = rx * axes[axis, 0] + ry * axes[axis, 1] + axes[axis, 2]
    if abs(rdn) < 1e-12:
        return -1.0, 0.0
    t = (value + c0[axis]) / rdn
    if t <= 0.0:
        return -1.0, 0.0
    cs = t * (rx * axes[0, 0] + ry * axes[0, 1] + axes[0, 2]) - c0[0]
    co = t * (rx * axes[other, 0] + ry * axes[other, 1] + axes[other, 2]) - c0[other]
    if abs(cs) > s_half or co < lo or co > hi:
        return -1.0, 0.0
    return t, cs


@numba.njit(cache=True, nogil=True)
def _plane_rays(depth: np.ndarray, stride: int, fx: float, fy: float, cx: float, cy: float,
                centre: np.ndarray, axes: np.ndarray, s_half: float, axis: int, value: float,
                lo: float, hi: float, u0: int, u1: int, v0: int, v1: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Excess, depth and position along the edge of the rays of pixels u0..u1 (every
    ``stride``-th column) x v0..v1 that meet a rectangle of the frame
    ``X = centre + sum_k c_k axes[k]`` (camera frame, metres; ``axes`` rows orthonormal):
    ``c_axis = value`` (``axis`` 2: a horizontal plane at that height; 1: a vertical plane
    along the edge at that offset), ``lo <= c_other <= hi`` for the other of c_1, c_2, and
    ``|c_0| <= s_half``.

    Returns (excess, depth, along), (N,) float64: ``Z - t`` with t the ray's depth at the
    rectangle and Z the measured depth; Z; and ``c_0`` where the ray meets the rectangle, for
    the N rays with a finite depth.

    The detector uses :func:`_rect_rays` (the same rays, scanned inside the rectangle's image
    outline only); this whole-box scan is its reference in the tests.
    """
    h, w = depth.shape
    other = 3 - axis
    c0 = np.empty(3)
    for k in range(3):
        c0[k] = centre[0] * axes[k, 0] + centre[1] * axes[k, 1] + centre[2] * axes[k, 2]
    ua = ((max(u0, 0) + stride - 1) // stride) * stride
    ub = min(u1, w - 1)
    va, vb = max(v0, 0), min(v1, h - 1)
    n_max = max((ub - ua) // stride + 1, 0) * max(vb - va + 1, 0)
    excess = np.empty(n_max, dtype=np.float64)
    zs = np.empty(n_max, dtype=np.float64)
    along = np.empty(n_max, dtype=np.float64)
    m = 0
    for u in range(ua, ub + 1, stride):
        rx = (u - cx) / fx
        for v in range(va, vb + 1):
            z = depth[v, u]
            if not np.isfinite(z):
                continue
            ry = (v - cy) / fy
            t, cs = _ray_hit(rx, ry, axes, c0, axis, other, value, s_half, lo, hi)
            if t <= 0.0:
                continue
            excess[m] = z - t
            zs[m] = z
            along[m] = cs
            m += 1
    return excess[:m], zs[:m], along[:m]


def _bin_limits(s_half: float, n: int) -> np.ndarray:
    """``np.linspace(-s_half, s_half, n + 1)`` (the same arithmetic, without its overhead)."""
    y = np.arange(n + 1, dtype=np.float64) * ((s_half - -s_half) / n) + -s_half
    y[-1] = s_half
    return y


def edge_frame(p0: np.ndarray, p1: np.ndarray, g: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Gravity frame of an edge: (midpoint, axes, half length).

    ``axes`` (3, 3) rows: the edge's horizontal direction, the horizontal normal pointing away
    from the camera (the camera is at the origin), and up (-g). None for a vertical segment.
    """
    a, b = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    up = -np.asarray(g, np.float64)
    up = up / np.linalg.norm(up)
    d = b - a
    d_h = d - (d @ up) * up
    nrm = float(np.linalg.norm(d_h))
    if nrm < 1e-9:
        return None
    d_h /= nrm
    n_a = np.array([up[1] * d_h[2] - up[2] * d_h[1], up[2] * d_h[0] - up[0] * d_h[2],
                    up[0] * d_h[1] - up[1] * d_h[0]])  # up x d_h
    centre = 0.5 * (a + b)
    if float(n_a @ centre) < 0:
        n_a = -n_a
    return centre, np.stack([d_h, n_a, up]), 0.5 * nrm


def tread_heights(kind: str, th: EdgeThresholds) -> np.ndarray:
    """Heights (m, relative to the edge) where the tread in front of an edge of ``kind`` may
    be: 0 for a concave edge; one riser below a convex edge, every ``support_riser_step_m``
    from ``support_riser_min_m`` to ``support_riser_max_m``."""
    if kind == "concave":
        return np.zeros(1)
    if kind == "convex":
        r = np.arange(th.support_riser_min_m, th.support_riser_max_m + 1e-9,
                      th.support_riser_step_m)
        return -r
    raise ValueError(f"tread_heights: kind must be convex or concave, not {kind!r}")


@numba.njit(cache=True, nogil=True)
def _bin_medians(along: np.ndarray, excess: np.ndarray, depth: np.ndarray, edges: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Count, median excess and median depth of the rays in each bin ``edges[b] <= along <
    edges[b + 1]`` (the last bin closed); NaN medians for empty bins. (Reference of
    :func:`_bin_medians_sorted`, which the detector uses.)"""
    nb = edges.size - 1
    counts = np.zeros(nb, dtype=np.int64)
    med_e = np.full(nb, np.nan)
    med_z = np.full(nb, np.nan)
    idx = np.empty(along.size, dtype=np.int64)
    for i in range(along.size):
        k = np.searchsorted(edges, along[i], side="right") - 1
        if k == nb and along[i] <= edges[nb]:
            k = nb - 1
        idx[i] = k
        if 0 <= k < nb:
            counts[k] += 1
    for b in range(nb):
        if counts[b] == 0:
            continue
        ex = np.empty(counts[b])
        zz = np.empty(counts[b])
        m = 0
        for i in range(along.size):
            if idx[i] == b:
                ex[m] = excess[i]
                zz[m] = depth[i]
                m += 1
        med_e[b] = np.median(ex)
        med_z[b] = np.median(zz)
    return counts, med_e, med_z


@numba.njit(cache=True, nogil=True)
def _rect_rays(depth: np.ndarray, stride: int, fx: float, fy: float, cx: float, cy: float,
               centre: np.ndarray, axes: np.ndarray, s_half: float, axis: int, value: float,
               lo: float, hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rays of :func:`_plane_rays` for one whole rectangle, scanned row by row inside its
    image outline only.

    The rectangle's four corners are projected; none may be within 0.05 m of the camera plane
    (else no rays: the rectangle is (partly) behind the camera). A planar rectangle in front
    of the camera projects to a convex quadrilateral, so in each image row the pixels whose
    ray meets it form one run of columns: the run is found from the quadrilateral's edges
    (with a margin of two pixels) and only its pixels get the exact ray-rectangle test of
    :func:`_plane_rays`. Same rays as :func:`_plane_rays` over the corners' bounding box, in
    row-major order (the medians taken from them do not depend on the order).

    Returns (excess, depth, along), (N,) float64, as :func:`_plane_rays`.
    """
    h, w = depth.shape
    other = 3 - axis
    cu = np.empty(4)
    cv = np.empty(4)
    # corners in cyclic order: (-s, lo), (-s, hi), (s, hi), (s, lo)
    sa = (-s_half, -s_half, s_half, s_half)
    sb = (lo, hi, hi, lo)
    for i in range(4):
        cc = np.zeros(3)
        cc[axis] = value
        cc[other] = sb[i]
        cc[0] = sa[i]
        x = cc[0] * axes[0, 0] + cc[1] * axes[1, 0] + cc[2] * axes[2, 0] + centre[0]
        y = cc[0] * axes[0, 1] + cc[1] * axes[1, 1] + cc[2] * axes[2, 1] + centre[1]
        z = cc[0] * axes[0, 2] + cc[1] * axes[1, 2] + cc[2] * axes[2, 2] + centre[2]
        if z <= 0.05:
            return np.empty(0), np.empty(0), np.empty(0)
        cu[i] = fx * x / z + cx
        cv[i] = fy * y / z + cy
    u0, u1 = int(np.floor(cu.min())), int(np.ceil(cu.max()))
    v0, v1 = int(np.floor(cv.min())), int(np.ceil(cv.max()))
    if u1 < 0 or v1 < 0 or u0 >= w or v0 >= h:
        return np.empty(0), np.empty(0), np.empty(0)
    c0 = np.empty(3)
    for k in range(3):
        c0[k] = centre[0] * axes[k, 0] + centre[1] * axes[k, 1] + centre[2] * axes[k, 2]
    ua = ((max(u0, 0) + stride - 1) // stride) * stride
    ub = min(u1, w - 1)
    va, vb = max(v0, 0), min(v1, h - 1)
    n_max = max((ub - ua) // stride + 1, 0) * max(vb - va + 1, 0)
    excess = np.empty(n_max, dtype=np.float64)
    zs = np.empty(n_max, dtype=np.float64)
    along = np.empty(n_max, dtype=np.float64)
    vmin, vmax = cv.min(), cv.max()
    m = 0
    for v in range(va, vb + 1):
        # the run of columns of this row inside the quadrilateral (row clamped to its span)
        vq = min(max(float(v), vmin), vmax)
        qa = np.inf
        qb = -np.inf
        for i in range(4):
            j = (i + 1) % 4
            pa, pb = cv[i], cv[j]
            if (pa <= vq <= pb) or (pb <= vq <= pa):
                if pb == pa:
                    xa, xb = cu[i], cu[j]
                else:
                    xa = cu[i] + (vq - pa) * (cu[j] - cu[i]) / (pb - pa)
                    xb = xa
                qa = min(qa, xa, xb)
                qb = max(qb, xa, xb)
        if qa > qb:
            continue
        ra = max(ua, ((max(int(np.floor(qa)) - 2, 0) + stride - 1) // stride) * stride)
        rb = min(ub, int(np.ceil(qb)) + 2)
        ry = (v - cy) / fy
        for u in range(ra, rb + 1, stride):
            z = depth[v, u]
            if not np.isfinite(z):
                continue
            rx = (u - cx) / fx
            t, cs = _ray_hit(rx, ry, axes, c0, axis, other, value, s_half, lo, hi)
            if t <= 0.0:
                continue
            excess[m] = z - t
            zs[m] = z
            along[m] = cs
            m += 1
    return excess[:m], zs[:m], along[:m]


@numba.njit(cache=True, nogil=True)
def _bin_medians_sorted(along: np.ndarray, excess: np.ndarray, depth: np.ndarray,
                        edges: np.ndarray, counts: np.ndarray, med_e: np.ndarray,
                        med_z: np.ndarray) -> None:
    """:func:`_bin_medians` into the given output arrays (``counts`` zeros, medians NaN on
    entry), in one counting sort of the rays by bin instead of one pass per bin."""
    nb = edges.size - 1
    idx = np.empty(along.size, dtype=np.int64)
    for i in range(along.size):
        k = np.searchsorted(edges, along[i], side="right") - 1
        if k == nb and along[i] <= edges[nb]:
            k = nb - 1
        idx[i] = k
        if 0 <= k < nb:
            counts[k] += 1
    start = np.zeros(nb + 1, dtype=np.int64)
    for b in range(nb):
        start[b + 1] = start[b] + counts[b]
    pos = start[:-1].copy()
    ex = np.empty(start[nb])
    zz = np.empty(start[nb])
    for i in range(along.size):
        k = idx[i]
        if 0 <= k < nb:
            ex[pos[k]] = excess[i]
            zz[pos[k]] = depth[i]
            pos[k] += 1
    for b in range(nb):
        if counts[b] > 0:
            med_e[b] = np.median(ex[start[b]:start[b + 1]])
            med_z[b] = np.median(zz[start[b]:start[b + 1]])


@numba.njit(cache=True, nogil=True)
def _support_kernel(depth: np.ndarray, stride: int, fx: float, fy: float, cx: float,
                    cy: float, centre: np.ndarray, axes: np.ndarray, s_half: float,
                    heights: np.ndarray, o_lo: float, o_hi: float, edges: np.ndarray,
                    h_lo: float, h_hi: float, fine: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every rectangle of :func:`front_tread_support` in one compiled call.

    The tread planes (horizontal, at each of ``heights``, from ``o_lo`` to ``o_hi`` along the
    edge's horizontal normal) binned by ``edges``; the riser's own vertical plane (offset 0,
    from ``h_lo`` to ``h_hi`` in height) binned by ``fine`` (its K parts per bin) and by
    ``edges``. Returns (n_rays, median_excess, median_depth) of the tread planes, (P, B), then
    the same of the riser's parts, (B K,), then of its bins, (B,).
    """
    nb = edges.size - 1
    p = heights.size
    n_rays = np.zeros((p, nb), dtype=np.int64)
    med_e = np.full((p, nb), np.nan)
    med_z = np.full((p, nb), np.nan)
    for i in range(p):
        ex, zs, al = _rect_rays(depth, stride, fx, fy, cx, cy, centre, axes, s_half, 2,
                                heights[i], o_lo, o_hi)
        _bin_medians_sorted(al, ex, zs, edges, n_rays[i], med_e[i], med_z[i])
    nf = fine.size - 1
    rn = np.zeros(nf, dtype=np.int64)
    re = np.full(nf, np.nan)
    rz = np.full(nf, np.nan)
    bn = np.zeros(nb, dtype=np.int64)
    be = np.full(nb, np.nan)
    bz = np.full(nb, np.nan)
    ex, zs, al = _rect_rays(depth, stride, fx, fy, cx, cy, centre, axes, s_half, 1, 0.0,
                            h_lo, h_hi)
    _bin_medians_sorted(al, ex, zs, fine, rn, re, rz)
    _bin_medians_sorted(al, ex, zs, edges, bn, be, bz)
    return n_rays, med_e, med_z, rn, re, rz, bn, be, bz


def front_tread_support(p0: np.ndarray, p1: np.ndarray, kind: str, depth_m: np.ndarray,
                        camera: CameraModel, g: np.ndarray, th: EdgeThresholds,
                        stride: int = 1) -> TreadSupport:
    """The tread planes in front of one edge and its riser's plane beyond the highest riser,
    with the excess of the rays through them, in bins of about ``support_bin_m`` along the
    edge.

    Parameters
    ----------
    p0, p1 : ndarray, shape (3,)
        The edge's end points, camera frame, metres.
    kind : {"convex", "concave"}
    depth_m : ndarray, shape (H, W), float
        Depth (m), NaN invalid: the image the edge was found in.
    camera : CameraModel
    g : ndarray, shape (3,)
        Gravity (down), camera frame.
    th : EdgeThresholds
        The ``support_*`` fields.
    stride : int
        Rays are cast on every ``stride``-th column.

    Returns
    -------
    TreadSupport
        No bins for a vertical segment; a plane behind the camera or outside the image has no
        rays.
    """
    heights = tread_heights(kind, th)
    fr = edge_frame(p0, p1, g)
    if fr is None:
        e = np.zeros((len(heights), 0))
        r = np.zeros((0, 1))
        return TreadSupport(np.zeros(1), heights, e.astype(np.int64), e, e,
                            r.astype(np.int64), r, r)
    centre, axes, s_half = fr
    n_bins = max(1, int(2.0 * s_half / th.support_bin_m))
    edges = _bin_limits(s_half, n_bins)
    o_lo, o_hi = -float(th.support_tread_m), -float(th.support_near_m)
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    # the riser's own plane (offset 0) from the highest riser on, upwards (concave) or
    # downwards (convex), in K parts per bin
    r0, r1 = th.support_riser_max_m, th.support_riser_max_m + th.support_continue_m
    h_lo, h_hi = (r0, r1) if kind == "concave" else (-r1, -r0)
    k = max(1, int(th.support_continue_parts))
    fine = edges if k == 1 else _bin_limits(s_half, n_bins * k)
    n_rays, med_e, med_z, rn, re, rz, bn, be, bz = _support_kernel(
        depth, max(1, int(stride)), float(camera.fx), float(camera.fy), float(camera.cx),
        float(camera.cy), np.ascontiguousarray(centre, dtype=np.float64),
        np.ascontiguousarray(axes, dtype=np.float64), float(s_half),
        np.ascontiguousarray(heights, dtype=np.float64), o_lo, o_hi, edges, float(h_lo),
        float(h_hi), fine)
    if k == 1:
        return TreadSupport(edges, heights, n_rays, med_e, med_z, rn.reshape(n_bins, 1),
                            re.reshape(n_bins, 1), rz.reshape(n_bins, 1))
    return TreadSupport(edges, heights, n_rays, med_e, med_z, rn.reshape(n_bins, k),
                        re.reshape(n_bins, k), rz.reshape(n_bins, k), bn, be, bz)


def trim_to_support(seg: LineSegment3D, support: TreadSupport, th: EdgeThresholds,
                    camera: CameraModel, g: np.ndarray) -> LineSegment3D | None:
    """The segment cut to the longest stretch along it where a tread is not seen to be
    missing (:meth:`TreadSupport.kept_span`); None when there is none, or when it is shorter
    than ``min_segment_length_m``. A segment along the front of a terrace, say, keeps the
    stretch where the flight's top tread lies in front of it. ``uv0``/``uv1`` are the new end
    points' projections, ``height_m`` moves with the midpoint."""
    span = support.kept_span(th)
    if span is None:
        return None
    lo, hi = support.bin_edges_m[0], support.bin_edges_m[-1]
    if span[0] <= lo and span[1] >= hi:
        return seg
    p0, p1 = np.asarray(seg.p0, np.float64), np.asarray(seg.p1, np.float64)
    # the bin limits are horizontal positions from the midpoint, linear along p0 -> p1
    t0, t1 = ((np.array(span) - lo) / (hi - lo))
    q0, q1 = p0 + t0 * (p1 - p0), p0 + t1 * (p1 - p0)
    if float(np.linalg.norm(q1 - q0)) < th.min_segment_length_m:
        return None
    height = seg.height_m
    if height is not None:
        up = -np.asarray(g, np.float64) / np.linalg.norm(g)
        height = float(height + (0.5 * (q0 + q1) - 0.5 * (p0 + p1)) @ up)

    def uv(p: np.ndarray) -> tuple[float, float]:
        return (float(camera.fx * p[0] / p[2] + camera.cx),
                float(camera.fy * p[1] / p[2] + camera.cy))

    return replace(seg, p0=q0, p1=q1, height_m=height, uv0=uv(q0), uv1=uv(q1))
