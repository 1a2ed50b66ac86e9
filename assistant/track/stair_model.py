"""Stair model: steps and staircases from line tracks (Harms et al. 2015, Sec. III E).

Harms, Rehder, Schwarze, Lauer, "Detection of ascending stairs using stereo vision", IROS 2015,
Section III E ("Stair model"): a *step* is a convex edge (the nosing, top of a riser) paired
with a concave edge (the corner at the bottom of the riser) whose height difference is below
Δh_step = 0.25 m and whose orientations differ by less than Δo_step = 10°; where several concave
tracks fit, the one giving the best dimensions (smallest horizontal offset, riser closest to the
flight's) is taken. Steps are chained into a *staircase* when consecutive risers differ by less
than Δh_stair = 0.05 m and orientations by less than Δo_stair = 10°.

Implementation notes (where this goes beyond the paper, and why):

- The chain is built on the nosings (convex and drop tracks) with a longest-path dynamic
  programme over the tracks sorted by height: a link needs a rise in (riser_min, Δh_step), a
  horizontal run along the stair axis in (tread_min, landing_min), overlapping extents, an
  orientation difference below Δo_stair, and consistency with the chain's riser (Δh_stair) and
  tread (``tread_tol_m``). Concave tracks are then paired with the nosings (the paper's step
  pairs); they confirm steps and give the first riser of an ascending flight. Descending flights
  are seen from above where the risers (and concave corners) are hidden, so a chain of drop /
  convex edges alone is a staircase too -- that is what keeps down staircases detectable.
- A link whose run exceeds ``landing_min_m`` (but rises by a riser) is a landing: the chain is
  split into flights (``Staircase.flight`` = 0, 1, ... from the walker).
- Geometry: riser and tread of the flight are least-squares slopes of nosing height and
  position against the step index (they average the per-track noise); where local heights
  agree with that riser (``drop_risers``: Harms' step pairs, nosing minus its concave corner,
  on up flights; the drop detector's drop heights on down flights) their median is the riser,
  as they are free of the odometry's tilt along the flight. Each ``Step`` keeps its own
  differences. Width is the lateral extent spanned by the flight's nosings and their corners
  (:func:`_flight_width`: each nosing is usually seen only in part). Pitch = atan(riser /
  tread).
- Walker-relative quantities: direction (the walker is below the lowest nosing along the stair
  axis: up; above the highest: down; on the flight or within ``direction_band_m`` of its ends:
  the side the camera faces), horizontal distance and bearing to the first step's edge (the
  "target point" at its centre; on the flight: the next step still ahead), approach
  angle between the walking direction and the stair axis (the alignment angle stair-climbing
  robots use), steps still ahead, whether the walker is on the flight.
- A kerb or single step (issue 7) is a lone nosing that is no flight: Harms' step pair alone
  (convex nosing + concave corner at the walker's floor, riser in ``kerb_riser_m``), seen now
  and ahead, becomes a one-step Staircase (``n_steps == 1``; the speech policy's topic
  "kerb") with at most half confidence; multi-step flights still need ``min_steps``. A lone
  drop edge at the floor is a step down when the drop detector measured the far side below it
  (``LineTrack.drop_height_m``): a kerb, or the top of a flight whose lower nosings are not
  tracked yet (said as a step down first, as a flight once they chain). Without a height it
  is only used with ``kerb_drop_alone`` (wall bases misdetected as drops would be said too).
  A lone step must lie across the walker's heading (``kerb_max_approach_deg``).
  Evaluation counts a one-step report like any other staircase (on a negative walk it is a
  false staircase), so kerb reports on sidewalk negatives stay visible.
- Session 3 (issue 6): a lone step is held back while young tracks suggest a next step
  beyond it (the bottom of a flight was said as "step up, 4 metres"); runs are signed along
  one normal (a track stored the other way round split a flight in two); the orientation
  gate Δo_stair widens with the tracks' orientation error (far tracks of few detections);
  one unseen nosing between two chains is bridged when a track marks it; young nosings that
  continue a flight exactly are counted at its far end (not measured); the distance to the
  first step is to its edge across the flight's width (a nosing is often tracked in part).
- Session 4 (issue 6): the width is measured on the tracks' width ends (a quantile of their
  observed ends, :class:`~assistant.track.line_map.LineTrack`; the union's extreme ends made
  it 5-10 cm too wide); a flight of two nosings keeps the paper's Δo_stair (the widened gate
  is for a noisy track among agreeing ones); a flight of one nosing and a second riser's foot
  must lie across the walker's heading, like a kerb; on a flight, lone steps and the next
  flight are tested against the floor at its far end (:func:`_floor_beyond`), not against
  the step the walker stands on.
- Session 5 (issue 6): *count complete* (:class:`StairModel` with a camera). A helmet camera
  pitched 30 deg down sees 8-9 steps of a flight up from its foot, and a flight down is hidden
  behind its top nosing until the walker is close, so ``n_steps`` is often a lower bound. The
  count is complete when both ends of the flight have been seen: the place where one more
  step would be, one tread and one riser beyond the last nosing (and before the first), was in
  the camera's view (:func:`place_in_view`: frustum, depth range, enough image rows from the
  end nosing to be told apart from it, and, beyond the far end, not hidden behind that nosing)
  on ``complete_min_frames`` frames with no edge track there (:func:`place_empty`, young
  tracks included); a flight's first step at the walker's floor (one riser above it going up,
  at it going down) stands for the near end. This is negative evidence -- the detector found
  nothing where it could have -- so its confidence is ``1 - complete_p_miss ** frames``
  (``confidences["count_complete"]``), and ``Staircase.count_complete`` tells the speech
  policy to say "N steps" rather than "at least N steps".
- Session 6 (issue 6): the count completeness was claimed one short on mixed-walk seed 1
  (flight #9, 6 steps up, "5 steps"). The detector found every nosing; false drop edges at
  the foot of the first riser shared the first nosing's track (convex and drop edges share
  tracks) and dragged it 0.11 m down, the model dropped it, and the place of one more step
  before the new first step -- the first nosing itself -- had no track within half a riser,
  so the near end looked seen. The negative evidence is now tested against what the detector
  gave on the frame, not only against the map: (1) an edge *detected* at the place on this
  frame (the line map's ``Tracks.detections``) occupies it whatever track it went to; (2) a
  frame counts for an end only when that end's nosing was detected on it (the detector sees
  edges at that depth and incidence now; frames without any detection count for nothing);
  (3) positive geometric evidence for the near end of an approached flight: its first step
  must be where a first step would be from the walker's floor (one riser above it going up,
  at it going down); a first step half a riser or more beyond that means a step before it
  is missing, and the near end is not seen however empty its place looks -- this also holds
  when a nosing was never detected at all (misses of one nosing are correlated frame to
  frame, so ``1 - p^frames`` does not bound them). The floor test is made only while the
  first step is ``complete_floor_min_m`` away: nearer, the walker may already be stepping
  onto an unseen first step, and the floor estimate rises with the head (that set the near
  end as seen on flight #9 in the old rule, and on the up escalator #2 of the same walk).
- Every estimate carries a confidence in ``Staircase.confidences`` and an overall
  ``confidence``; the recognition stage (SVM class, escalator check) attaches through
  :func:`apply_recognition` and disagreements lower the confidence; :class:`StairModel`
  accumulates it per staircase to set ``escalator_up`` / ``escalator_down``, and does not
  report a flight the walker has just left or walks away from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from assistant.settings import StairModelThresholds
from assistant.track.line_map import LineTrack
from assistant.types import (
    CameraModel,
    LineSegment3D,
    StairCandidate,
    Staircase,
    StairDirection,
    StairKind,
    Step,
)

__all__ = ["StairModel", "fit_staircases", "apply_recognition", "recognition_from_candidates",
           "walker_frame", "next_step_place", "place_in_view", "place_empty"]

_UP = np.array([0.0, 0.0, 1.0])


@dataclass
class _Edge:
    track: LineTrack
    mid: np.ndarray  # (3,) world
    d_h: np.ndarray  # (2,) unit horizontal direction of the edge
    p0: np.ndarray
    p1: np.ndarray
    length: float
    z: float
    group: str
    tilt: float = 0.0  # |sin| of the edge's angle to the horizontal


def _as_edge(t: LineTrack) -> _Edge | None:
    p0 = np.asarray(t.segment.p0, dtype=np.float64)
    p1 = np.asarray(t.segment.p1, dtype=np.float64)
    d = p1 - p0
    n = math.sqrt(float(d @ d))
    if n <= 1e-6:
        return None
    d_h = d[:2] / max(math.hypot(float(d[0]), float(d[1])), 1e-9)
    return _Edge(t, 0.5 * (p0 + p1), d_h, p0, p1, n, float(0.5 * (p0[2] + p1[2])),
                 "concave" if t.segment.kind == "concave" else "nosing", abs(float(d[2])) / n)


def _angle_between_lines(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (radians) between two undirected horizontal lines."""
    return math.acos(min(max(abs(float(a[0]) * float(b[0]) + float(a[1]) * float(b[1])), 0.0),
                         1.0))


def walker_frame(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera position (3,), horizontal heading (2,) and horizontal right (2,) in the world.

    The heading is the camera's optical axis projected onto the horizontal plane (its up axis
    when looking straight down); right = heading x up.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    fwd = T[:3, 2].copy()
    fwd[2] = 0.0
    if np.linalg.norm(fwd) < 1e-3:
        fwd = -T[:3, 1].copy()
        fwd[2] = 0.0
    f = fwd[:2] / np.linalg.norm(fwd[:2])
    right = np.array([f[1], -f[0]])
    return T[:3, 3].copy(), f, right


def _point_segment_dist_2d(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    abx, aby = float(b[0] - a[0]), float(b[1] - a[1])
    pax, pay = float(p[0] - a[0]), float(p[1] - a[1])
    t = min(1.0, max(0.0, (pax * abx + pay * aby) / max(abx * abx + aby * aby, 1e-12)))
    return math.hypot(pax - t * abx, pay - t * aby)


def _overlap_m(e: _Edge, f: _Edge) -> float:
    """Overlap (m) of the extents of ``f`` and ``e`` along ``e``'s horizontal direction."""
    a = sorted((float(e.p0[:2] @ e.d_h), float(e.p1[:2] @ e.d_h)))
    b = sorted((float(f.p0[:2] @ e.d_h), float(f.p1[:2] @ e.d_h)))
    return min(a[1], b[1]) - max(a[0], b[0])


def _usable(t: LineTrack, th: StairModelThresholds) -> bool:
    """A track the model may use: valid now, or established and out of view (kept, Sec. III D)."""
    return t.valid or (not t.in_view and t.n_detections >= th.min_track_detections)


def _orient_tol_deg(nos: list[_Edge], cam: np.ndarray | None,
                    th: StairModelThresholds) -> np.ndarray:
    """Per edge: half of the orientation tolerance of a link (degrees). Δo_stair / 2, widened
    by ``orient_noise_k`` times the edge's orientation standard error -- two end points of
    stereo noise sigma(z) = hypot(meas_sigma0, meas_sigma_quad z^2) over its length, averaged
    over its detections, z its distance from the camera -- and capped at
    ``orient_max_deg`` / 2. A far track of a few detections is oriented to several degrees
    only, and a flight seen from 5 m split at such a track (approach-up seed 4)."""
    base = np.full(len(nos), 0.5 * th.do_stair_deg)
    if cam is None or th.orient_noise_k <= 0 or not nos:
        return base
    z = np.array([math.hypot(*(e.mid[:2] - cam[:2])) for e in nos])
    sig_end = np.hypot(th.orient_sigma0_m, th.orient_sigma_quad * z * z)
    n = np.array([max(e.track.n_detections, 1) for e in nos], dtype=np.float64)
    L = np.array([max(e.length, 0.1) for e in nos])
    sig = np.degrees(np.sqrt(2.0) * sig_end / L / np.sqrt(n))
    return np.minimum(base + th.orient_noise_k * sig, 0.5 * th.orient_max_deg)


def _chains(nos: list[_Edge], th: StairModelThresholds, cam: np.ndarray | None = None,
            relaxed: StairModelThresholds | None = None) -> list[list[tuple[int, bool]]]:
    """Longest consistent nosing chains; each item is (edge index, link-before-is-landing).
    ``relaxed``: :func:`relaxed_thresholds` of ``th`` when already made."""
    n = len(nos)
    tol = _orient_tol_deg(nos, cam, th)
    order = sorted(range(n), key=lambda i: nos[i].z)
    rank = {i: r for r, i in enumerate(order)}
    link: dict[tuple[int, int], tuple[float, float, bool, float]] = {}
    dots = cos_ok = None
    if n >= 2:
        # every pair at once: rise, run along i's axis, orientation, lateral overlap
        Z = np.array([e.z for e in nos])
        M = np.array([e.mid[:2] for e in nos])
        Dh = np.array([e.d_h for e in nos])
        P0 = np.array([e.p0[:2] for e in nos])
        P1 = np.array([e.p1[:2] for e in nos])
        L = np.array([e.length for e in nos])
        dz = Z[None, :] - Z[:, None]  # [i, j] = z_j - z_i
        axis = np.stack([-Dh[:, 1], Dh[:, 0]], axis=1)
        ds = np.einsum("ijk,ik->ij", M[None, :, :] - M[:, None, :], axis)
        dots = Dh @ Dh.T
        cos = np.abs(dots)
        # the orientation test of _consistent for every pair at once
        cos_ok = cos > np.cos(np.radians(tol[:, None] + tol[None, :]))
        a0, a1 = np.einsum("ik,ik->i", P0, Dh), np.einsum("ik,ik->i", P1, Dh)
        b0, b1 = Dh @ P0.T, Dh @ P1.T  # [i, j] = end of j along i's direction
        overlap = (np.minimum(np.maximum(a0, a1)[:, None], np.maximum(b0, b1))
                   - np.maximum(np.minimum(a0, a1)[:, None], np.minimum(b0, b1)))
        run = np.abs(ds)
        ok = ((dz >= th.riser_min_m) & (dz <= th.dh_step_m)
              & cos_ok
              & (run >= th.tread_min_m) & (run <= th.landing_max_m)
              & (overlap >= th.min_overlap_m)
              & (overlap >= th.min_overlap_frac * np.minimum(L[:, None], L[None, :])))
        # standard error of each track's position: RMS spread of its detections / sqrt(n)
        sig = np.array([e.track.segment.residual / np.sqrt(max(e.track.n_detections, 1))
                        for e in nos])
        for i, j in zip(*np.nonzero(ok), strict=True):
            link[(int(i), int(j))] = (float(dz[i, j]), float(ds[i, j]),
                                      bool(run[i, j] > th.landing_min_m),
                                      float(sig[i] + sig[j]))
    # DP over edges sorted by height: best chain ending at each edge
    best: dict[int, list[int]] = {}
    for j in order:
        cand = [j]
        for i in order[: rank[j]]:
            if (i, j) not in link or i not in best:
                continue
            chain = best[i] + [j]
            # the best chain ending at i may start at an edge that is no step of j's flight
            # (a floor line below the first riser, one riser and a half down): drop its lowest
            # members until the rest is consistent with j, instead of dropping the link
            # (mixed-walk seed 1, flight #9: said as two flights with a landing between)
            m = 0
            while (th.chain_trim and m < len(chain) - 2 and len(chain) - m > len(cand)
                   and not _consistent(chain[m:], nos, link, th, tol, dots, cos_ok)):
                m += 1
            chain = chain[m:] if th.chain_trim else chain
            if len(chain) > len(cand) and _consistent(chain, nos, link, th, tol, dots, cos_ok):
                cand = chain
        best[j] = cand
    chains: list[list[int]] = []
    used: set[int] = set()
    for chain in sorted(best.values(), key=lambda c: (-len(c), nos[c[0]].z)):
        if any(k in used for k in chain):
            chain = [k for k in chain if k not in used]
            # a chain that lost members must be re-checked link by link
            ok = all((a, b) in link for a, b in zip(chain, chain[1:], strict=False))
            if not chain or not ok or not _consistent(chain, nos, link, th, tol, dots, cos_ok):
                continue
        used.update(chain)
        chains.append(chain)
    # join fragments of one flight that the strict consistency test split (noisy far tracks):
    # the top of one links to the bottom of the other and the whole passes a relaxed test
    if len(chains) > 1 and relaxed is None:
        relaxed = relaxed_thresholds(th)
    joined = True
    while joined and len(chains) > 1:
        joined = False
        chains.sort(key=lambda c: nos[c[0]].z)
        for a in range(len(chains)):
            for b in range(len(chains)):
                if a == b or (chains[a][-1], chains[b][0]) not in link:
                    continue
                cand = chains[a] + chains[b]
                if _consistent(cand, nos, link, relaxed, tol, dots, cos_ok):
                    chains[a] = cand
                    del chains[b]
                    joined = True
                    break
            if joined:
                break
    out: list[list[tuple[int, bool]]] = []
    for chain in sorted(chains, key=lambda c: -len(c)):
        items = [(chain[0], False)]
        items += [(b, link[(a, b)][2]) for a, b in zip(chain, chain[1:], strict=False)]
        out.append(items)
    return out


def relaxed_thresholds(th: StairModelThresholds) -> StairModelThresholds:
    """``th`` with Δh_stair and tread_tol_m widened by ``join_relax`` (the test for joining
    chains across a gap; :class:`StairModel` makes it once)."""
    return dataclasses.replace(th, dh_stair_m=th.dh_stair_m * th.join_relax,
                               tread_tol_m=th.tread_tol_m * th.join_relax)


def _consistent(chain: list[int], nos: list[_Edge], link: dict, th: StairModelThresholds,
                tol: np.ndarray | None = None, dots: np.ndarray | None = None,
                cos_ok: np.ndarray | None = None) -> bool:
    """Risers within Δh_stair of their median, treads within tread_tol_m (both widened by
    ``noise_k`` times the links' standard error), one run direction. ``dots`` (n, n): the
    edges' horizontal direction dot products, and ``cos_ok`` (n, n): the pairs within the
    orientation tolerance ``tol``, when already computed (:func:`_chains`)."""
    if len(chain) < 2:
        return True
    steps = [link[(a, b)] for a, b in zip(chain, chain[1:], strict=False)]
    dz = [s[0] for s in steps]
    # a link's run is signed along its lower edge's normal, and a track's direction sign is
    # arbitrary (fixed at its creation): express every run along the first edge's normal, or
    # a flight with one track the other way round splits in two (seen on descend seed 2)
    ref = nos[chain[0]].d_h
    if dots is not None:
        row = dots[chain[0]]
        ds = [s[1] * (1.0 if row[a] >= 0.0 else -1.0)
              for s, a in zip(steps, chain, strict=False)]
    else:
        ds = [s[1] * (1.0 if float(ref @ nos[a].d_h) >= 0.0 else -1.0)
              for s, a in zip(steps, chain, strict=False)]
    if not (all(x > 0 for x in ds) or all(x < 0 for x in ds)):
        return False
    # tolerances widen with the links' own noise (tracks far away are still uncertain)
    k = th.noise_k
    mz = _median(dz)
    if any(abs(x - mz) > th.dh_stair_m + k * st[3] for x, st in zip(dz, steps, strict=True)):
        return False
    treads = [(abs(st[1]), st[3]) for st in steps if not st[2]]
    if treads:
        mt = _median([t for t, _ in treads])
        if any(abs(t - mt) > th.tread_tol_m + k * sg for t, sg in treads):
            return False
    if tol is None:
        cos_lim = float(np.cos(np.radians(th.do_stair_deg)))
        return all(abs(float(ref @ nos[k].d_h)) > cos_lim for k in chain)
    if cos_ok is not None:
        row_ok = cos_ok[chain[0]]
        return all(row_ok[k] for k in chain)
    t0 = float(tol[chain[0]])
    return all(abs(float(ref @ nos[k].d_h)) > math.cos(math.radians(t0 + float(tol[k])))
               for k in chain)


def _median(x: list[float]) -> float:
    y = sorted(x)
    n = len(y)
    return y[n // 2] if n % 2 else 0.5 * (y[n // 2 - 1] + y[n // 2])


def _pair_concave(nosing: _Edge, axis: np.ndarray, concave: list[_Edge], riser_hint: float,
                  th: StairModelThresholds) -> _Edge | None:
    """The concave track at the bottom of this nosing's riser (Harms Sec. III E step pair)."""
    best, best_cost = None, np.inf
    for c in concave:
        dz = nosing.z - c.z
        if not (th.riser_min_m <= dz <= th.dh_step_m):
            continue
        if _angle_between_lines(nosing.d_h, c.d_h) >= np.radians(th.do_step_deg):
            continue
        off = abs(float((c.mid[:2] - nosing.mid[:2]) @ axis))
        if off > th.pair_max_offset_m or _overlap_m(nosing, c) < th.min_overlap_m:
            continue
        cost = off + (abs(dz - riser_hint) if np.isfinite(riser_hint) else 0.0)
        if cost < best_cost:
            best, best_cost = c, cost
    return best


def _trailing_concave(top: _Edge, axis: np.ndarray, concave: list[_Edge], tread_hint: float,
                      th: StairModelThresholds) -> tuple[_Edge, float] | None:
    """Concave track at the height of nosing ``top``, one tread away along +-``axis``:
    (edge, signed run). The run must fit the flight's tread where that is known."""
    best, best_cost = None, np.inf
    for c in concave:
        if abs(c.z - top.z) > th.dh_stair_m:
            continue
        if _angle_between_lines(top.d_h, c.d_h) >= np.radians(th.do_stair_deg):
            continue
        ds = float((c.mid[:2] - top.mid[:2]) @ axis)
        if not (th.tread_min_m <= abs(ds) <= th.landing_min_m):
            continue
        if np.isfinite(tread_hint) and abs(abs(ds) - tread_hint) > th.tread_tol_m:
            continue
        if _overlap_m(top, c) < th.min_overlap_m:
            continue
        cost = abs(c.z - top.z) + (abs(abs(ds) - tread_hint) if np.isfinite(tread_hint) else 0)
        if cost < best_cost:
            best, best_cost = (c, ds), cost
    return best


def _flight_width(flight: list[_Edge], support: int) -> float:
    """Width (m) of a flight: the lateral extent spanned by its nosings.

    Each nosing is usually seen only in part (occlusion, range, the detector's test failing
    along it), so one nosing's length underestimates the width. All nosings of a flight have
    the same lateral extent; projected onto the first nosing's direction, their union covers
    it. Each side is the ``support``-th most extreme nosing end (at most the number of
    nosings), so that a single overlong track cannot widen the flight. ``support`` 0: the
    median length of the nosings whose ends were seen (session-1 rule).
    """
    if support <= 0:
        unclipped = [e.length for e in flight if not any(e.track.clipped)]
        return float(np.median(unclipped if unclipped else [e.length for e in flight]))
    dx, dy = float(flight[0].d_h[0]), float(flight[0].d_h[1])
    lo, hi = [], []
    for e in flight:
        # each track's width ends (line_map.width_ends): its ends moved inwards along it by
        # width_trim_m, projected onto d (plain floats: this runs for every flight, every frame)
        a = float(e.p0[0]) * dx + float(e.p0[1]) * dy
        b = float(e.p1[0]) * dx + float(e.p1[1]) * dy
        t0, t1 = e.track.width_trim_m
        if (t0 or t1) and e.length > 1e-9:
            ud = (b - a) / e.length
            half = 0.5 * e.length
            a, b = a + min(t0, half) * ud, b - min(t1, half) * ud
        lo.append(min(a, b))
        hi.append(max(a, b))
    lo.sort()
    hi.sort(reverse=True)
    k = min(support, len(flight)) - 1
    return float(hi[k] - lo[k])


def _flight_span(flight: list[_Edge], support: int) -> tuple[float, float]:
    """Lateral extent (lo, hi) of a flight along its first nosing's horizontal direction
    (coordinates of ``p[:2] @ flight[0].d_h``), each side the ``support``-th most extreme
    end of the flight's edges (see :func:`_flight_width`; ``support`` 0 is taken as 1)."""
    d = flight[0].d_h
    lo = sorted(min(float(e.p0[:2] @ d), float(e.p1[:2] @ d)) for e in flight)
    hi = sorted((max(float(e.p0[:2] @ d), float(e.p1[:2] @ d)) for e in flight), reverse=True)
    k = min(max(support, 1), len(flight)) - 1
    return lo[k], hi[k]


def _spanned_edge(e: _Edge, d: np.ndarray, span: tuple[float, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal end points (2,) of edge ``e`` widened to the flight's lateral ``span``
    (along ``d``, the flight's nosing direction): one nosing is usually seen only in part,
    and the distance to the step is that to the whole step edge, not to the part seen."""
    a, b = float(e.p0[:2] @ d), float(e.p1[:2] @ d)
    lo, hi = min(a, b, span[0]), max(a, b, span[1])
    base = e.mid[:2] - d * float(e.mid[:2] @ d)
    return base + d * lo, base + d * hi


def _slope(y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y against 0..n-1 and its standard error (nan-safe)."""
    n = y.size
    if n < 2:
        return float("nan"), float("inf")
    # the normal equations of y = a x + b in closed form (x = 0..n-1, centred)
    x = np.arange(n, dtype=np.float64) - 0.5 * (n - 1)
    sxx = float(x @ x)
    yc = y - float(y.mean())
    slope = float(x @ yc) / sxx
    if n < 3:
        return slope, 0.02
    resid = yc - slope * x
    s2 = float(resid @ resid) / (n - 2)
    return slope, math.sqrt(s2 / sxx)


def _build(flight: list[_Edge], concave: list[_Edge], T_world_cam: np.ndarray,
           th: StairModelThresholds, flight_no: int,
           extended: frozenset[int] = frozenset()) -> Staircase | None:
    """One flight (nosings sorted by height) as a walker-relative Staircase. Young edges
    (tracks not valid yet, added by :func:`_extend_flight` at the flight's ends) count as
    steps but do not enter the flight's riser and tread (``extended``: their track ids)."""
    cam, fwd, right = walker_frame(T_world_cam)
    ref = flight[0].d_h
    axis = np.array([-ref[1], ref[0]])
    s = np.array([float(e.mid[:2] @ axis) for e in flight])
    if len(flight) >= 2 and s[-1] < s[0]:
        axis = -axis
        s = -s
    z = np.array([e.z for e in flight])
    firm = np.array([e.track.id not in extended for e in flight])
    if firm.sum() >= 2 and not firm.all():
        riser, riser_se = _slope(z[firm])  # young edges only at the ends: firm is contiguous
        tread, tread_se = _slope(s[firm])
    else:
        riser, riser_se = _slope(z)
        tread, tread_se = _slope(s)
    pairs = [_pair_concave(e, axis, concave, riser, th) for e in flight]
    # a concave corner at the top nosing's height one tread further on is the foot of one more
    # riser whose nosing is not seen (cut by the image or out of range)
    extra = _trailing_concave(flight[-1], axis, concave, tread, th)
    if extra is not None and len(flight) >= 2 and extra[1] < 0:
        extra = None
    if len(flight) == 1:
        if pairs[0] is None or extra is None:
            return None
        # one nosing and a second riser's foot is a lone step's evidence: like a kerb, it
        # must lie across the walker's heading (kit-negatives: a cardboard pile's edge along
        # a sidewalk, 0.2 m high, a wall base 0.55 m behind it, said as "stairs up, 2 steps")
        across = abs(float(fwd @ np.array([-ref[1], ref[0]])))
        if math.degrees(math.acos(min(1.0, across))) > th.kerb_max_approach_deg:
            return None
        riser, riser_se = flight[0].z - pairs[0].z, 0.02
        if extra[1] < 0:
            axis, s = -axis, -s
        tread, tread_se = abs(extra[1]), 0.02
    s_top = s[-1] + (abs(extra[1]) if extra is not None else 0.0)
    s_cam = float(cam[:2] @ axis)
    margin = th.on_stairs_margin_m
    band = max(th.direction_band_m, margin)
    if s_cam < s[0] - band:
        direction: StairDirection = "up"
    elif s_cam > s_top + band:
        direction = "down"
    else:
        direction = "up" if float(fwd @ axis) >= 0 else "down"
    drops = [e.track.drop_height_m for e in flight if e.track.drop_height_m is not None
             and e.track.n_drop_heights >= th.kerb_min_drop_heights]
    if direction == "down":
        extra = None
        # the drop detector's heights (the far side below each nosing, measured in the camera
        # frame along gravity) are risers free of the odometry's tilt; where they agree with
        # the chain's slope they replace it (a height seeing two steps down does not agree)
        if th.drop_risers and np.isfinite(riser):
            ok = [h for h in drops if abs(h - riser) <= th.dh_stair_m]
            if len(ok) >= 2:
                riser, riser_se = _median(ok), min(riser_se, 0.01)
    elif sum(p is not None for p in pairs) < min(th.up_min_pairs, len(flight)):
        return None  # seen from below, the steps of a real flight show their concave corners
    elif th.drop_risers and np.isfinite(riser) and len(flight) >= 2:
        # Harms' step pairs: nosing minus its concave corner, a local height difference (a
        # few cm apart horizontally), free of the odometry's tilt along the flight
        ok = [e.z - c.z for e, c in zip(flight, pairs, strict=True)
              if c is not None and abs(e.z - c.z - riser) <= th.dh_stair_m]
        if len(ok) >= 2:
            riser, riser_se = _median(ok), min(riser_se, 0.01)

    on_stairs = bool(s[0] - margin <= s_cam <= s[-1] + margin and len(flight) >= 2)
    walk = list(range(len(flight))) if direction == "up" else list(range(len(flight)))[::-1]
    # per-step geometry in walking order
    steps: list[Step] = []
    for k in walk:
        e = flight[k]
        # riser below nosing k, tread behind it (towards the next higher riser); the lowest
        # riser is only known from its concave pair, the highest nosing has the floor behind it
        r = (z[k] - z[k - 1]) if k > 0 else (
            e.z - pairs[k].z if pairs[k] is not None else float("nan"))
        t = (s[k + 1] - s[k]) if k + 1 < len(flight) else float("nan")
        if t != t and k == len(flight) - 1 and extra is not None:
            t = abs(extra[1])
        edge = LineSegment3D(e.p0.copy(), e.p1.copy(), e.track.segment.kind, "world",
                             e.track.n_detections, e.track.segment.residual, e.z)
        steps.append(Step(float(r), float(t), float(e.length), edge))
    if extra is not None:  # the riser whose nosing is unseen: its foot (concave) as its edge
        c = extra[0]
        edge = LineSegment3D(c.p0.copy(), c.p1.copy(), "concave", "world",
                             c.track.n_detections, c.track.segment.residual, c.z)
        steps.append(Step(float("nan"), float("nan"), float(c.length), edge))
    first = flight[walk[0]]
    sign = 1.0 if direction == "up" else -1.0
    # distance and bearing to the first step still ahead (the flight's first while approaching)
    nxt = next((flight[k] for k in walk if sign * (s[k] - s_cam) > th.step_passed_m),
               flight[walk[-1]])
    # the step edge spans the flight's width (its nosing may be tracked only in part)
    support_edges = flight + [p for p in pairs if p is not None]
    if th.distance_full_width:
        span = _flight_span(support_edges, th.width_support)
        a2, b2 = _spanned_edge(nxt, ref, span)
    else:
        a2, b2 = nxt.p0[:2], nxt.p1[:2]
    dist = _point_segment_dist_2d(cam[:2], a2, b2)
    v = 0.5 * (a2 + b2) - cam[:2]
    bearing = float(np.degrees(np.arctan2(float(v @ right), float(v @ fwd))))
    u = axis if direction == "up" else -axis
    approach = float(np.degrees(np.arctan2(float(u @ right), float(u @ fwd))))
    s_steps = list(s) + ([s_top] if extra is not None else [])
    ahead = int(sum(1 for sk in s_steps if sign * (sk - s_cam) > th.step_passed_m))
    unclipped = [e.length for e in flight if not any(e.track.clipped)]
    width = _flight_width(support_edges, th.width_support)
    pitch = float(np.degrees(np.arctan2(riser, tread))) if np.isfinite(tread) else float("nan")
    # confidences
    n = len(flight)
    det = np.array([min(1.0, e.track.n_detections / th.confident_detections) for e in flight])
    c_tracks = float(det.mean())
    c_count = 1.0 - 0.5 ** n
    far = float(max(np.linalg.norm(e.mid[:2] - cam[:2]) for e in flight))
    c_complete = 1.0 if far < th.complete_range_m else 0.6
    c_riser = float(np.exp(-0.5 * (riser_se / th.riser_sigma_ok_m) ** 2))
    c_tread = float(np.exp(-0.5 * (tread_se / th.riser_sigma_ok_m) ** 2)) if n >= 2 else 0.0
    n_paired = sum(p is not None for p in pairs)
    c_pairs = 0.7 + 0.3 * n_paired / n if direction == "up" else 1.0
    c_width = len(unclipped) / n
    c_dist = float(np.exp(-0.5 * (first.track.segment.residual / 0.05) ** 2)) * det[walk[0]]
    conf = float(np.clip(c_count * c_tracks * c_pairs * (0.5 + 0.5 * c_riser), 0.0, 1.0))
    confidences = {
        "count": c_count * c_complete * c_tracks, "riser": c_riser, "tread": c_tread,
        "width": c_width, "pitch": min(c_riser, c_tread), "distance": c_dist,
        "direction": conf, "kind": 0.5, "steps_ahead": c_complete * c_tracks,
    }
    return Staircase(
        id=-1, steps=tuple(steps), direction=direction, kind="fixed",
        first_step_distance_m=float(dist), bearing_deg=bearing, approach_deg=approach,
        steps_ahead=ahead, confidence=conf, riser_m=float(riser), tread_m=float(tread),
        width_m=width, pitch_deg=pitch, on_stairs=on_stairs, flight=flight_no,
        confidences=confidences, first_step_world=first.mid.copy(),
        axis_world=np.array([u[0], u[1], 0.0]),
        track_ids=tuple(e.track.id for e in flight),
    )


def _extend_flight(flight: list[_Edge], young: Sequence[_Edge], up: bool,
                   th: StairModelThresholds) -> list[_Edge]:
    """Extend a flight (nosings sorted by height, >= 2) at its far end -- the top of a flight
    up, the bottom of a flight down, where new steps come into view as the walker nears --
    with nosing tracks not in it (``young``: every track, mostly ones not yet valid, fewer
    than n_min detections within T_p, Sec. III D; a young track may lead on to a valid one the
    chain could not reach past it) that continue the flight exactly: one riser (within
    ``dh_stair_m``) and one tread (within ``tread_tol_m``) beyond its end, orientation within
    Δo_stair, overlapping.

    The flight's own riser and tread fix where the next nosing must be, so a single detection
    there is strong evidence; it saves the n_min frames each new step of a flight otherwise
    waits before it is counted (``young_extend``). The young edges are only counted (steps,
    steps ahead); the flight's riser and tread stay those of its valid tracks.
    """
    if len(flight) < 2 or not young:
        return flight
    out = list(flight)
    ref = flight[0].d_h
    axis = np.array([-ref[1], ref[0]])
    s = [float(e.mid[:2] @ axis) for e in flight]
    if s[-1] < s[0]:
        axis = -axis
    z = np.array([e.z for e in flight])
    riser, _ = _slope(z)
    tread, _ = _slope(np.array([float(e.mid[:2] @ axis) for e in flight]))
    if not (np.isfinite(riser) and np.isfinite(tread)) or tread <= 0:
        return flight
    cos_lim = math.cos(math.radians(th.do_stair_deg))
    used = {e.track.id for e in flight}
    for _ in range(th.young_extend):
        end = out[-1] if up else out[0]
        sign = 1.0 if up else -1.0
        best, best_cost = None, np.inf
        for o in young:
            if o.track.id in used or o.group != "nosing" or abs(float(o.d_h @ ref)) < cos_lim:
                continue
            dz = sign * (o.z - end.z)
            run = sign * float((o.mid[:2] - end.mid[:2]) @ axis)
            if abs(dz - riser) > th.dh_stair_m or abs(run - tread) > th.tread_tol_m:
                continue
            h = o.track.drop_height_m
            if th.young_drop_check and h is not None and h < riser - th.dh_stair_m:
                # the drop detector measured less than a riser below it: no nosing of this
                # flight (descend seed 5: a drop of 0.09 m at the foot of a flight of 0.19 m
                # risers, its position one step beyond in the drifted odometry frame, was
                # counted as a twelfth step of eleven)
                continue
            if _overlap_m(end, o) < min(th.min_overlap_m, th.min_overlap_frac * o.length):
                continue
            cost = abs(dz - riser) / th.dh_stair_m + abs(run - tread) / th.tread_tol_m
            if cost < best_cost:
                best, best_cost = o, cost
        if best is None:
            break
        used.add(best.track.id)
        if up:
            out.append(best)
        else:
            out.insert(0, best)
    return out


def _trim_shallow_foot(flight: list[_Edge], th: StairModelThresholds) -> list[_Edge]:
    """A flight seen from above (nosings sorted by height, > 2) without its lowest nosings
    whose drop detector measured less than a riser below them (``LineTrack.drop_height_m``
    below the flight's riser minus Δh_stair): the last nosing of a flight down has the floor
    one riser below it, so an edge with a shallower drop is none of its steps (descend seed 5:
    a drop of 0.09-0.11 m at the foot of a flight of 0.19 m risers, one step beyond it in the
    drifted odometry frame, chained as a twelfth step of eleven). Kept at two nosings."""
    riser, _ = _slope(np.array([e.z for e in flight]))
    if not np.isfinite(riser):
        return flight
    out = list(flight)
    while len(out) > 2:
        h = out[0].track.drop_height_m
        if h is None or h >= riser - th.dh_stair_m:
            break
        out = out[1:]
    return out


def _more_steps_beyond(e: _Edge, axis: np.ndarray, direction: StairDirection,
                       others: Sequence[_Edge], th: StairModelThresholds) -> bool:
    """Whether any track -- confirmed or not yet -- suggests a next step beyond the lone
    step ``e`` (``axis``: horizontal unit vector across it, away from the walker).

    Up: a nosing one riser higher, or a concave corner at the nosing's height (the foot of a
    second riser), one tread beyond. Down: a nosing one riser lower, one tread beyond. The
    bottom of a flight is seen first: its second riser's edges are young, noisy tracks
    (Sec. III D: not valid before n_min detections) when the first step's track already is.
    Reporting that first step alone as a kerb ("step up, 4 metres") understates the flight;
    while such evidence exists the lone step waits for the flight to chain (or the evidence to
    be erased). Orientation gate ``lone_beyond_deg`` (young tracks are noisy)."""
    cos_lim = math.cos(math.radians(th.lone_beyond_deg))
    for o in others:
        if o.track.id == e.track.id or abs(float(o.d_h @ e.d_h)) < cos_lim:
            continue
        run = float((o.mid[:2] - e.mid[:2]) @ axis)
        if not th.tread_min_m <= run <= th.landing_min_m:
            continue
        if _overlap_m(e, o) <= 0.0:
            continue
        dz = o.z - e.z
        if direction == "up":
            if o.group == "nosing" and th.riser_min_m <= dz <= th.dh_step_m:
                return True
            if o.group == "concave" and abs(dz) <= th.dh_stair_m:
                return True
        elif o.group == "nosing" and th.riser_min_m <= -dz <= th.dh_step_m:
            return True
    return False


def _build_single(e: _Edge, concave: list[_Edge], T_world_cam: np.ndarray,
                  th: StairModelThresholds, floor: float,
                  others: Sequence[_Edge] = ()) -> Staircase | None:
    """A kerb or single step: one edge at the walker's floor, as a one-step Staircase.

    Harms' step (Sec. III E) is a nosing paired with the concave corner at the foot of its
    riser; a lone step has no second riser to chain with, so it is accepted on the step test
    alone, with the walker's floor as the reference:

    - *up*: a convex nosing paired (:func:`_pair_concave`) with a concave corner within
      ``kerb_floor_tol_m`` of the floor, the riser (nosing minus corner height) within
      ``kerb_riser_m``;
    - *down*: a drop edge (the floor ends) within ``kerb_floor_tol_m`` of the floor whose
      track carries the drop detector's height of the far side below it
      (``LineTrack.drop_height_m``, from ``LineSegment3D.drop_height_m``, on at least
      ``kerb_min_drop_heights`` detections) within ``kerb_riser_m`` (a kerb) or up to
      ``drop_flight_max_m`` (the top of a flight whose lower nosings are not tracked yet: a
      step down is said now, the flight when its nosings chain). The riser is that height.
      Without heights a lone drop is used only with ``kerb_drop_alone`` (riser NaN,
      ``confidences["riser"] = 0``): wall bases misdetected as drops would be said too.

    Either way the walker must be heading for the edge: the walking axis across it within
    ``kerb_max_approach_deg`` of the heading (an edge the walker walks along -- a stairwell's
    side, a stringer -- is not a step in their way).

    A lone step is the bottom (or top) of a flight until shown otherwise: it is not reported
    while any track in ``others`` (every track of the map, confirmed or not) looks like a next
    step beyond it (:func:`_more_steps_beyond`), and a lone step *up* only once the floor
    ``landing_min_m`` beyond it is within ``lone_clear_range_m`` of the walker (the detector
    sees the next riser there, if there is one). A step down needs no such range: its far
    side was measured (the drop height); a drop deeper than ``kerb_riser_m`` is said as a
    flight down (the speech policy) and is never held back.

    The tread behind a lone step is unknown (NaN). Confidence is that of a flight of one
    (count term 0.5) times the track's detections and residual, lowered when the riser is not
    measured.
    """
    if e.length < th.kerb_min_length_m or e.track.n_detections < th.kerb_min_detections:
        return None
    cam, fwd, right = walker_frame(T_world_cam)
    dist = _point_segment_dist_2d(cam[:2], e.p0[:2], e.p1[:2])
    if dist > th.kerb_max_distance_m:
        return None
    kind = e.track.segment.kind
    axis = np.array([-e.d_h[1], e.d_h[0]])
    if float(fwd @ axis) < 0:
        axis = -axis  # across the edge, the way the walker faces
    # the edge must be ahead of the walker and seen now: a kerb passed (or behind) is not said,
    # and a drop is only a drop seen from its high side. Close in front (``kerb_keep_m``) the
    # edge leaves the image at its bottom border: a track seen within T_p frames is kept
    # (Sec. III D keeps out-of-view tracks), so the step is not lost just before it is reached
    near = (not e.track.in_view and e.track.hits_recent > 0 and dist <= th.kerb_keep_m)
    if not ((e.track.valid and e.track.in_view) or near):
        return None
    c0, c1 = float((e.p0[:2] - cam[:2]) @ axis), float((e.p1[:2] - cam[:2]) @ axis)
    if min(c0, c1) <= th.step_passed_m:
        return None
    if math.degrees(math.acos(min(1.0, abs(float(fwd @ axis))))) > th.kerb_max_approach_deg:
        return None  # the walker walks along this edge, not onto it
    lo, hi = th.kerb_riser_m
    pair = None
    measured_drop = False
    if kind == "drop":
        if abs(e.z - floor) > th.kerb_floor_tol_m:
            return None
        direction: StairDirection = "down"
        h = e.track.drop_height_m
        if h is not None and e.track.n_drop_heights >= th.kerb_min_drop_heights:
            # the drop detector measured the far side: a kerb, or the top of a flight down
            if not lo <= h <= th.drop_flight_max_m:
                return None
            riser = float(h)
            measured_drop = True
        elif th.kerb_drop_alone:
            # the far side's height is unknown: a lone drop cannot be told from a drop-off of
            # any height (a terrace edge) or a misdetected wall base
            riser = float("nan")
        else:
            return None
    elif kind == "convex":
        pair = _pair_concave(e, axis, concave, float("nan"),
                             dataclasses.replace(th, riser_min_m=lo, dh_step_m=hi))
        if pair is None or abs(pair.z - floor) > th.kerb_floor_tol_m:
            return None
        riser = e.z - pair.z
        if not lo <= riser <= hi:
            return None
        direction = "up"
    else:
        return None
    if th.lone_hold:
        if direction == "up" and dist + th.landing_min_m > th.lone_clear_range_m:
            return None  # the floor beyond it is not seen yet: maybe a flight's first step
        deep = direction == "down" and math.isfinite(riser) and riser > hi
        if not deep and _more_steps_beyond(e, axis, direction, others, th):
            # the first step of a flight whose next steps are not tracked yet (a drop deeper
            # than a kerb is said as a flight down already: it is not held back)
            return None
    det = min(1.0, e.track.n_detections / th.confident_detections)
    c_res = float(np.exp(-0.5 * (e.track.segment.residual / 0.05) ** 2))
    if pair is not None:
        c_riser = 1.0
    elif measured_drop:  # the detector's median drop, over this many detections
        c_riser = min(1.0, e.track.n_drop_heights / th.confident_detections)
    else:
        c_riser = 0.0
    conf = float(np.clip(0.5 * det * c_res * (0.6 + 0.4 * c_riser), 0.0, 1.0))
    v = e.mid[:2] - cam[:2]
    bearing = float(np.degrees(np.arctan2(float(v @ right), float(v @ fwd))))
    approach = float(np.degrees(np.arctan2(float(axis @ right), float(axis @ fwd))))
    ahead = 1
    edge = LineSegment3D(e.p0.copy(), e.p1.copy(), kind, "world", e.track.n_detections,
                         e.track.segment.residual, e.z)
    confidences = {
        "count": conf, "riser": c_riser * det, "tread": 0.0,
        "width": 0.0 if any(e.track.clipped) else 1.0, "pitch": 0.0,
        "distance": c_res * det, "direction": conf, "kind": 0.5, "steps_ahead": det,
    }
    return Staircase(
        id=-1, steps=(Step(float(riser), float("nan"), float(e.length), edge),),
        direction=direction, kind="fixed", first_step_distance_m=float(dist),
        bearing_deg=bearing, approach_deg=approach, steps_ahead=ahead, confidence=conf,
        riser_m=float(riser), tread_m=float("nan"), width_m=float(e.length),
        pitch_deg=float("nan"), on_stairs=False, flight=0, confidences=confidences,
        first_step_world=e.mid.copy(), axis_world=np.array([axis[0], axis[1], 0.0]),
        track_ids=(e.track.id,),
    )


def _match_previous(new: Staircase, previous: Sequence[Staircase], taken: set[int]) -> int | None:
    """Id of the previous staircase sharing nosing tracks (or, failing that, geometry)."""
    best, best_score = None, 0.0
    ids_new = set(new.track_ids)
    for p in previous:
        if p.id in taken:
            continue
        shared = len(ids_new & set(p.track_ids))
        score = shared / max(len(ids_new | set(p.track_ids)), 1)
        if score == 0.0 and p.first_step_world is not None and new.first_step_world is not None:
            near = min(np.linalg.norm(np.asarray(e.edge_world.midpoint) - new.first_step_world)
                       for e in p.steps)
            score = 0.1 if near < 0.3 else 0.0
        if score > best_score:
            best, best_score = p.id, score
    return best


def _bridge_gaps(chains: list[list[tuple[int, bool]]], nos: list[_Edge],
                 evidence: Sequence[_Edge], th: StairModelThresholds
                 ) -> list[list[tuple[int, bool]]]:
    """Join two chains of one flight that one unseen nosing separates.

    A nosing the detector missed (or whose track was erased) breaks a flight in two: the
    link across it rises two risers, beyond Δh_step. Where the top of one chain (>= 2
    nosings) and the bottom of another lie two of its risers (within ``dh_stair_m``) and two
    of its treads (within ``tread_tol_m``) apart, oriented and overlapping like a link, and a
    track of the map -- a young nosing, or the concave corner at the foot of the missing
    riser -- lies where the missing step would be (within ``gap_evidence_m``), the two are one
    flight and the missing nosing is interpolated between its neighbours (a step of no
    detections: it lowers the flight's confidence). Appends the interpolated edges to ``nos``.
    """
    if not th.bridge_gaps or len(chains) < 2:
        return chains
    cos_lim = math.cos(math.radians(th.do_stair_deg))
    joined = True
    while joined:
        joined = False
        for a in chains:
            if len(a) < 2:
                continue
            ea = [nos[k] for k, _ in a]
            ref = ea[0].d_h
            axis = np.array([-ref[1], ref[0]])
            s_a = [float(e.mid[:2] @ axis) for e in ea]
            sgn = 1.0 if s_a[-1] >= s_a[0] else -1.0
            riser = _median([q.z - p.z for p, q in zip(ea, ea[1:], strict=False)])
            tread = _median([sgn * (q - p) for p, q in zip(s_a, s_a[1:], strict=False)])
            top = ea[-1]
            for b in chains:
                if b is a or len(b) < 1:
                    continue
                bot = nos[b[0][0]]
                dz = bot.z - top.z
                run = sgn * float((bot.mid[:2] - top.mid[:2]) @ axis)
                if (abs(dz - 2 * riser) > th.dh_stair_m or abs(run - 2 * tread) > th.tread_tol_m
                        or abs(float(bot.d_h @ ref)) < cos_lim
                        or _overlap_m(top, bot) < th.min_overlap_m):
                    continue
                # the missing nosing, halfway (its direction that of the chain's top)
                sign = 1.0 if float(bot.d_h @ top.d_h) >= 0 else -1.0
                q0 = bot.p0 if sign > 0 else bot.p1
                q1 = bot.p1 if sign > 0 else bot.p0
                p0, p1 = 0.5 * (top.p0 + q0), 0.5 * (top.p1 + q1)
                mid = 0.5 * (p0 + p1)
                foot_z = float(mid[2]) - riser
                seen = any(
                    (o.group == "nosing" and float(np.linalg.norm(o.mid - mid)) <= th.gap_evidence_m
                     or o.group == "concave" and abs(o.z - foot_z) <= th.dh_stair_m
                     and abs(float((o.mid[:2] - mid[:2]) @ axis)) <= th.gap_evidence_m)
                    and _overlap_m(top, o) > 0.0 for o in evidence)
                if not seen:
                    continue
                seg = LineSegment3D(p0, p1, top.track.segment.kind, "world", 0,
                                    max(top.track.segment.residual, bot.track.segment.residual),
                                    float(mid[2]))
                virt = LineTrack(-1 - len(nos), seg, 0, -1, False, 0)
                e = _as_edge(virt)
                if e is None:
                    continue
                nos.append(e)
                merged = a + [(len(nos) - 1, False), (b[0][0], False)] + b[1:]
                chains = [c for c in chains if c is not a and c is not b] + [merged]
                joined = True
                break
            if joined:
                break
    return chains


def _floor_beyond(sc: Staircase) -> float:
    """World height of the floor at the far end of flight ``sc`` in the walking direction: the
    top nosing's height (up; the foot of an unseen top riser plus a riser, where that is the
    last step), or the lowest nosing's height minus a riser (down)."""
    last = sc.steps[-1].edge_world
    z = float(np.asarray(last.midpoint)[2])
    riser = sc.riser_m if math.isfinite(sc.riser_m) else 0.0
    if sc.direction == "up":
        return z + riser if last.kind == "concave" else z
    return z - riser


def _young_edges(tracks: Sequence[LineTrack], max_tilt: float,
                 known: dict[int, _Edge] | None = None) -> list[_Edge]:
    """Every track of the map as an edge, confirmed or not (horizontal ones); ``known``: edges
    already made of some tracks (by track id)."""
    known = known or {}
    return [e for e in (known.get(t.id) or _as_edge(t) for t in tracks) if e is not None
            and e.tilt <= max_tilt]


def fit_staircases(tracks: Sequence[LineTrack], T_world_cam: np.ndarray,
                   th: StairModelThresholds, *, previous: Sequence[Staircase] = (),
                   next_id: int | None = None, floor_z: float | None = None,
                   relaxed: StairModelThresholds | None = None) -> list[Staircase]:
    """Steps and staircases from the current line tracks (Harms et al. 2015, Sec. III E).

    Parameters
    ----------
    tracks : sequence of LineTrack
        The line map's tracks (world frame); valid ones, and established ones kept outside the
        field of view, are used.
    T_world_cam : ndarray, shape (4, 4)
        Current camera pose (world z up); sets the walker-relative quantities.
    th : StairModelThresholds
    previous : sequence of Staircase
        Last frame's staircases: ids are carried over where nosing tracks are shared.
    next_id : int, optional
        First id for new staircases (default: one above the largest previous id).
    floor_z : float, optional
        World height of the walker's floor (e.g. from the edge detector's floor estimate);
        default: camera height minus ``th.camera_height_m``. A flight whose first step is not
        within ``th.first_step_window_m`` of it (a shelf, a table) is rejected while the walker
        approaches it (on the flight the gate does not apply; later flights are not gated).
    relaxed : StairModelThresholds, optional
        :func:`relaxed_thresholds` of ``th``, when already made (saves remaking it per frame).

    Returns
    -------
    list of Staircase
        Sorted by distance to the first step, nearest first. Each flight is its own Staircase
        (``flight`` counts from the walker); ids are stable across frames.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    cam = T[:3, 3]
    max_tilt = np.sin(np.radians(th.max_edge_tilt_deg))
    edges: list[_Edge] = []
    known: dict[int, _Edge] = {}  # edges made so far, by track id (for _young_edges)
    for t in tracks:
        if not _usable(t, th):
            continue
        e = _as_edge(t)
        if e is None:
            continue
        known[t.id] = e
        if e.length < th.min_edge_length_m:
            continue
        if e.tilt > max_tilt:
            continue
        if _point_segment_dist_2d(cam[:2], e.p0[:2], e.p1[:2]) > th.max_range_m:
            continue
        edges.append(e)
    nos = [e for e in edges if e.group == "nosing"]
    concave = [e for e in edges if e.group == "concave"]
    young: list[_Edge] | None = None  # every track, confirmed or not (lone-step test), lazily
    floor = float(cam[2] - th.camera_height_m) if floor_z is None else float(floor_z)
    out: list[Staircase] = []
    lone: list[_Edge] = []  # lone nosings: kerbs or single steps, tested after the flights
    pending: list[list[Staircase]] = []  # each chain's flights, nearest first
    chains = _chains(nos, th, cam, relaxed)
    if th.bridge_gaps and len(chains) >= 2:
        young = _young_edges(tracks, max_tilt, known)
        chains = _bridge_gaps(chains, nos, young, th)
    # tracks in some chain: not taken again by another flight's far-end extension
    chained = frozenset(nos[k].track.id for chain in chains for k, _ in chain)
    for chain in chains:
        flights: list[list[_Edge]] = [[]]
        for k, landing in chain:
            if landing and flights[-1]:
                flights.append([])
            flights[-1].append(nos[k])
        in_chain = frozenset(e.track.id for f in flights for e in f)
        if th.young_extend and (len(flights[0]) >= 2 or len(flights[-1]) >= 2):
            if young is None:
                young = _young_edges(tracks, max_tilt, known)
            free = [e for e in young if e.track.id not in chained]
            # new steps come into view at the far end: the top of a flight up (the walker
            # below its lowest nosing), the bottom of a flight down (above its highest)
            if th.young_extend and len(flights[-1]) >= 2 and floor < flights[-1][0].z - 0.05:
                flights[-1] = _extend_flight(flights[-1], free, True, th)
            if th.young_extend and len(flights[0]) >= 2 and floor > flights[0][-1].z - 0.05:
                flights[0] = _extend_flight(flights[0], free, False, th)
        if th.young_drop_check:
            # flights the walker looks down (above their foot, facing it): not a drop too
            # shallow for a riser as their lowest step
            fwd = walker_frame(T)[1]
            flights = [_trim_shallow_foot(f, th) if len(f) > 2 and floor > f[0].z + 0.05
                       and float(fwd @ (f[0].mid[:2] - f[-1].mid[:2])) > 0.0 else f
                       for f in flights]
        built: list[Staircase] = []
        for f in flights:
            if (len(f) == 2 and _angle_between_lines(f[0].d_h, f[1].d_h)
                    >= math.radians(th.do_stair_deg)):
                # the widened orientation gate (``orient_noise_k``) joins a noisy far track to
                # a flight the rest of whose nosings agree; two nosings alone are no such
                # evidence and keep the paper's Δo_stair (kit-negatives: two young tracks on
                # a tunnel's wall base, 13 deg apart, chained into "stairs up")
                continue
            sc = _build(f, concave, T, th, 0, frozenset(e.track.id for e in f) - in_chain)
            if sc is not None and sc.n_steps >= th.min_steps:
                built.append(sc)
        if not built and len(chain) == 1 and th.kerbs:
            lone.append(nos[chain[0][0]])  # a kerb or single step? (below, once the floor
            continue  # ahead is known)
        built.sort(key=lambda sc: sc.first_step_distance_m)
        pending.append(built)
    # the floor the walker will step onto: on a flight, the floor at its far end (the step the
    # walker stands on is no reference for what lies beyond the flight: mixed-walk seed 1, a
    # bench seat 0.48 m above the lower floor, seen from the last steps of a flight down,
    # passed as a drop "at the walker's floor" and was said as "stairs down, 4 metres")
    ahead_floor = floor
    on = [sc for b in pending for sc in b if sc.on_stairs and sc.n_steps >= 2]
    if on and th.floor_beyond_flight:
        ahead_floor = _floor_beyond(min(on, key=lambda sc: sc.steps_ahead))
    for built in pending:
        # the nearest flight must start at the walker's floor (shelves, tables, benches do not)
        if built and not built[0].on_stairs and built[0].steps_ahead == built[0].n_steps:
            z_first = float(np.asarray(built[0].steps[0].edge_world.midpoint)[2])
            lo, hi = th.first_step_window_m
            if not lo <= z_first - ahead_floor <= hi:
                continue
        out.extend(dataclasses.replace(sc, flight=i) for i, sc in enumerate(built))
    for e in lone:
        if young is None:
            young = _young_edges(tracks, max_tilt, known)
        one = _build_single(e, concave, T, th, ahead_floor, young)
        if one is not None:
            out.append(one)
    out.sort(key=lambda sc: sc.first_step_distance_m)
    nid = next_id if next_id is not None else max((p.id for p in previous), default=-1) + 1
    taken: set[int] = set()
    result: list[Staircase] = []
    for sc in out:
        pid = _match_previous(sc, previous, taken)
        if pid is None:
            pid = nid
            nid += 1
        taken.add(pid)
        result.append(dataclasses.replace(sc, id=pid))
    return result


_PLACE_MIN_DEPTH_M = 0.4  # nearest depth the detector sees (the line map's view_min_depth_m)
_PLACE_CONTEXT_M = 0.3  # an edge needs this much surface below it in the image (view_context_m)
_PLACE_MARGIN_PX = 10.0  # image border margin (the line map's view_margin_px)


def next_step_place(sc: Staircase, far: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Where one more step of flight ``sc`` would have its nosing: beyond its last step in the
    walking direction (``far``) or before its first (not ``far``).

    Parameters
    ----------
    sc : Staircase
        A flight of >= 2 steps with finite riser and tread and ``axis_world`` set.
    far : bool

    Returns
    -------
    (p0, p1, end) or None
        World end points (3,) of the place -- the end step's nosing edge moved one tread along
        the walking axis and one riser up (flight up) or down (flight down), or back by the same
        before the first step -- and the end nosing's midpoint (3,). None when the flight has
        fewer than two steps, no finite riser / tread, or its end step is the foot of a riser
        whose nosing is unseen (a concave edge: that end is not seen).
    """
    if (sc.n_steps < 2 or sc.axis_world is None or not math.isfinite(sc.riser_m)
            or not math.isfinite(sc.tread_m)):
        return None
    edge = sc.steps[-1 if far else 0].edge_world
    if edge.kind == "concave":
        return None
    u = np.asarray(sc.axis_world, dtype=np.float64)
    up = 1.0 if sc.direction == "up" else -1.0
    sgn = 1.0 if far else -1.0
    shift = sgn * (u * sc.tread_m + np.array([0.0, 0.0, up * sc.riser_m]))
    p0 = np.asarray(edge.p0, dtype=np.float64)
    p1 = np.asarray(edge.p1, dtype=np.float64)
    return p0 + shift, p1 + shift, 0.5 * (p0 + p1)


def place_in_view(p0: np.ndarray, p1: np.ndarray, end: np.ndarray, T_world_cam: np.ndarray,
                  camera: CameraModel, th: StairModelThresholds, *, occluded_by_end: bool
                  ) -> bool:
    """Whether the edge detector could see an edge at the world segment ``p0``-``p1`` now.

    The segment's middle must lie at a depth of ``complete_min_depth_m`` ..
    ``complete_max_depth_m`` (where the detector finds >= 80 % of the nosings in view on a
    frame: measured on the tuning walks, see the settings); the segment is clipped to the image
    (``_PLACE_MARGIN_PX`` from the border; at the bottom also the image height of
    ``_PLACE_CONTEXT_M``, the surface a nosing needs below it) and to depths
    ``_PLACE_MIN_DEPTH_M`` .. ``complete_max_depth_m``; at least ``complete_min_len_m`` must
    remain. Its midpoint must lie ``complete_min_rows`` image rows or more from the end
    nosing's midpoint ``end`` (two nosings closer than that are not separated by the detector).
    With ``occluded_by_end`` (the place beyond a flight's far end) the sight line to the
    place's midpoint must pass above ``end`` (a flight down seen from above hides its lower
    steps behind its top nosing until the walker is close).

    Parameters
    ----------
    p0, p1, end : ndarray, shape (3,)
        World points (m).
    T_world_cam : ndarray, shape (4, 4)
    camera : CameraModel
    th : StairModelThresholds
    occluded_by_end : bool
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    a = R.T @ (np.asarray(p0, dtype=np.float64) - t)
    b = R.T @ (np.asarray(p1, dtype=np.float64) - t)
    mid = 0.5 * (a + b)
    if not th.complete_min_depth_m <= mid[2] <= th.complete_max_depth_m:
        return False  # the place's middle where the detector finds most nosings in view
    m = _PLACE_MARGIN_PX
    m_bot = m + camera.fy * _PLACE_CONTEXT_M / float(mid[2])
    u0, u1 = (m - camera.cx) / camera.fx, (camera.width - 1 - m - camera.cx) / camera.fx
    v0, v1 = (m - camera.cy) / camera.fy, (camera.height - 1 - m_bot - camera.cy) / camera.fy
    # half-spaces n . p + off >= 0 in the camera frame
    planes = ((1.0, 0.0, -u0, 0.0), (-1.0, 0.0, u1, 0.0), (0.0, 1.0, -v0, 0.0),
              (0.0, -1.0, v1, 0.0), (0.0, 0.0, 1.0, -_PLACE_MIN_DEPTH_M),
              (0.0, 0.0, -1.0, th.complete_max_depth_m))
    d = b - a
    t0, t1 = 0.0, 1.0
    for nx, ny, nz, off in planes:
        fa = nx * a[0] + ny * a[1] + nz * a[2] + off
        fd = nx * d[0] + ny * d[1] + nz * d[2]
        if abs(fd) < 1e-12:
            if fa < 0:
                return False
            continue
        tt = -fa / fd
        if fd > 0:
            t0 = max(t0, tt)
        else:
            t1 = min(t1, tt)
        if t1 <= t0:
            return False
    if (t1 - t0) * float(np.linalg.norm(d)) < th.complete_min_len_m:
        return False
    e = R.T @ (np.asarray(end, dtype=np.float64) - t)
    if e[2] <= 1e-6:
        return False
    if abs(camera.fy * (mid[1] / mid[2] - e[1] / e[2])) < th.complete_min_rows:
        return False
    if occluded_by_end:
        # in the vertical plane through the camera and the place: the sight line to the place
        # at the end nosing's horizontal distance must pass above the end nosing
        pw = 0.5 * (np.asarray(p0, dtype=np.float64) + np.asarray(p1, dtype=np.float64))
        ew = np.asarray(end, dtype=np.float64)
        r_p = math.hypot(float(pw[0] - t[0]), float(pw[1] - t[1]))
        r_e = math.hypot(float(ew[0] - t[0]), float(ew[1] - t[1]))
        if r_p <= r_e:
            return True
        z_ray = float(t[2]) + (float(pw[2]) - float(t[2])) * r_e / r_p
        if z_ray <= float(ew[2]) + 0.01:
            return False
    return True


def place_empty(p0: np.ndarray, p1: np.ndarray, sc: Staircase, tracks: Sequence[LineTrack],
                far: bool, arrays: tuple[np.ndarray, ...] | None = None,
                detections: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> bool:
    """No edge track -- valid or young (a single detection counts) -- and no edge detected on
    this frame marks a step at the place ``p0``-``p1`` (from :func:`next_step_place`): no
    nosing edge (a track of another flight or none: not in ``sc.track_ids``; or a detection)
    within half a riser in height and half a tread along the walking axis of the place's
    midpoint, overlapping it laterally; beyond the top of a flight up, no concave corner
    there either at the top nosing's height (the foot of one more riser).

    ``detections``: this frame's segments in the world frame (``Tracks.detections`` of the
    line map: p0 (n, 3), p1 (n, 3), concave (n,)). An edge detected at the place makes it
    occupied whatever the map made of it: on mixed-walk seed 1 (flight #9) the first
    nosing was detected on every frame, but false drop edges at the foot of its riser shared
    its track (convex and drop edges share tracks) and dragged it 0.11 m down, so no track
    lay at the place of one more step before the model's first step -- the first nosing
    itself -- and the count was claimed complete one short. ``arrays``:
    :func:`_track_arrays` of ``tracks``, when already made this frame.
    """
    u = np.asarray(sc.axis_world, dtype=np.float64)[:2]
    mid = 0.5 * (np.asarray(p0, dtype=np.float64) + np.asarray(p1, dtype=np.float64))
    dvec = (np.asarray(p1, dtype=np.float64) - np.asarray(p0, dtype=np.float64))[:2]
    L = float(np.linalg.norm(dvec))
    if L <= 1e-9:
        return False
    dvec = dvec / L
    lo, hi = sorted((float(np.asarray(p0)[:2] @ dvec), float(np.asarray(p1)[:2] @ dvec)))
    z_tol, s_tol = 0.5 * abs(sc.riser_m), 0.5 * abs(sc.tread_m)
    foot = far and sc.direction == "up"

    def marked(Q0: np.ndarray, Q1: np.ndarray, concave: np.ndarray) -> np.ndarray:
        QM = 0.5 * (Q0 + Q1)
        # a concave corner marks the place only beyond the top of a flight up, a riser lower
        dz = QM[:, 2] - (float(mid[2]) - np.where(concave, sc.riser_m, 0.0))
        a, b = Q0[:, :2] @ dvec, Q1[:, :2] @ dvec
        return ((foot | ~concave) & (np.abs(dz) <= z_tol)
                & (np.abs((QM[:, :2] - mid[:2]) @ u) <= s_tol)
                & (np.minimum(hi, np.maximum(a, b)) - np.maximum(lo, np.minimum(a, b)) > 0.0))

    ids, Q0, Q1, concave = arrays if arrays is not None else _track_arrays(tracks)
    if ids.size:
        own = (ids[:, None] == np.asarray(sc.track_ids, dtype=np.int64)[None, :]).any(axis=1)
        if bool((marked(Q0, Q1, concave) & ~own).any()):
            return False
    if detections is not None and len(detections[0]):
        if bool(marked(*detections).any()):
            return False
    return True


def _track_arrays(tracks: Sequence[LineTrack]) -> tuple[np.ndarray, ...]:
    """(ids (n,), p0 (n, 3), p1 (n, 3), concave (n,) bool) of the tracks, for
    :func:`place_empty`."""
    n = len(tracks)
    ids = np.array([t.id for t in tracks], dtype=np.int64)
    Q0 = np.array([t.segment.p0 for t in tracks], dtype=np.float64).reshape(n, 3)
    Q1 = np.array([t.segment.p1 for t in tracks], dtype=np.float64).reshape(n, 3)
    concave = np.array([t.segment.kind == "concave" for t in tracks], dtype=bool)
    return ids, Q0, Q1, concave


@dataclass
class _EndEvidence:
    """Count-completeness evidence of one staircase id over frames: for each end, the key of
    the end (its track id and the step count) and the frames its next-step place was seen
    empty since; whether the first step was found at the walker's floor."""

    far_key: tuple = ()
    far_frames: int = 0
    near_key: tuple = ()
    near_frames: int = 0
    floor_ok: bool = False
    floor_contra: bool = False  # the first step lay a riser or more beyond the floor's first


def apply_recognition(sc: Staircase, recognition: dict) -> Staircase:
    """Attach the recognition stage's verdict to a staircase; disagreement lowers confidence.

    Parameters
    ----------
    sc : Staircase
    recognition : dict
        ``label``: one of ``"up" | "down" | "escalator_up" | "escalator_down" | "none"`` (the
        SVM class, Munoz et al. 2016), ``score`` in [0, 1] (default 1), and optionally the
        escalator check: ``moving`` (bool or None) and ``motion`` (``"up" | "down"`` or None).

    Returns
    -------
    Staircase
        With ``kind`` set from the escalator check, ``recognition`` recorded, and
        ``confidence`` / ``confidences["direction"]`` / ``confidences["kind"]`` raised when the
        classes agree and lowered when they disagree.
    """
    label = recognition.get("label")
    score = float(np.clip(float(recognition.get("score", 1.0)), 0.0, 1.0))
    moving = recognition.get("moving")
    motion = recognition.get("motion")
    conf = dict(sc.confidences)
    overall = sc.confidence
    kind: StairKind = sc.kind
    agree: bool | None = None
    if label in ("up", "down"):
        agree = label == sc.direction
    elif label in ("escalator_up", "escalator_down"):
        kind = label  # type: ignore[assignment]
        conf["kind"] = 0.5 + 0.5 * score
    elif label == "none":
        agree = False
    if moving is True and motion in ("up", "down"):
        new_kind: StairKind = "escalator_up" if motion == "up" else "escalator_down"
        if label in ("escalator_up", "escalator_down") and label != new_kind:
            conf["kind"] = 0.5 * conf.get("kind", 0.5)
            overall *= 1.0 - 0.3 * score
        kind = new_kind
        conf["kind"] = max(conf.get("kind", 0.5), 0.8)
    elif moving is False:
        if label in ("escalator_up", "escalator_down"):
            conf["kind"] = 0.5 * conf.get("kind", 0.5)
        else:
            conf["kind"] = max(conf.get("kind", 0.5), 0.8)
    if agree is True:
        overall = overall + (1.0 - overall) * 0.3 * score
        conf["direction"] = conf.get("direction", overall) + (
            1.0 - conf.get("direction", overall)) * 0.3 * score
    elif agree is False:
        overall *= 1.0 - 0.5 * score
        conf["direction"] = conf.get("direction", overall) * (1.0 - 0.5 * score)
    return dataclasses.replace(sc, kind=kind, confidence=float(np.clip(overall, 0.0, 1.0)),
                               confidences=conf, recognition=dict(recognition))


def recognition_from_candidates(candidates: Sequence[StairCandidate]) -> dict | None:
    """The recognition verdict of the best-scoring classified candidate (None if none)."""
    labelled = [c for c in candidates if c.label is not None]
    if not labelled:
        return None
    c = max(labelled, key=lambda c: c.score)
    return {"label": c.label, "score": float(c.score), "moving": c.moving, "motion": c.motion}


@dataclass
class _KindEvidence:
    """Escalator evidence gathered for one staircase over frames (weights, decaying)."""

    fixed: float = 0.0
    escalator_up: float = 0.0
    escalator_down: float = 0.0
    label_votes: float = 0.0  # the SVM said escalator (no motion seen)

    def add(self, recognition: dict, decay: float) -> None:
        for k in ("fixed", "escalator_up", "escalator_down", "label_votes"):
            setattr(self, k, getattr(self, k) * decay)
        score = float(np.clip(float(recognition.get("score", 1.0)), 0.0, 1.0))
        moving, motion = recognition.get("moving"), recognition.get("motion")
        label = recognition.get("label")
        if moving is True and motion in ("up", "down"):
            if recognition.get("corrected"):
                # the escalator check revised the direction it gave before (that one rested on
                # missing depth, EscalatorState.corrected): its earlier verdicts saw the steps
                # move, in the direction now revised, so their weight goes to the new one
                if motion == "up":
                    self.escalator_up += self.escalator_down
                    self.escalator_down = 0.0
                else:
                    self.escalator_down += self.escalator_up
                    self.escalator_up = 0.0
            if motion == "up":
                self.escalator_up += 1.0
            else:
                self.escalator_down += 1.0
        elif moving is False:
            self.fixed += 1.0
        if label in ("escalator_up", "escalator_down"):
            self.label_votes += score
            if moving is None:  # the class alone, weaker than seen motion
                if label == "escalator_up":
                    self.escalator_up += 0.5 * score
                else:
                    self.escalator_down += 0.5 * score

    def verdict(self, min_evidence: float) -> tuple[StairKind, float] | None:
        """(kind, confidence) once the evidence is strong enough, else None."""
        esc = max(("escalator_up", "escalator_down"), key=lambda k: getattr(self, k))
        w_esc = getattr(self, esc)
        other = getattr(self, "escalator_down" if esc == "escalator_up" else "escalator_up")
        total = self.fixed + self.escalator_up + self.escalator_down
        if total < min_evidence:
            return None
        if w_esc > self.fixed and w_esc >= min_evidence:
            # disagreement (the other direction, or frames without motion) lowers confidence
            return esc, float(np.clip((w_esc - other) / (total + 1.0), 0.0, 1.0))  # type: ignore[return-value]
        return "fixed", float(np.clip(self.fixed / (total + 1.0), 0.0, 1.0))


class StairModel:
    """Stateful stair model: stable staircase ids and steps-ahead while climbing.

    Each :meth:`update` refits the staircases from the line map's tracks
    (:func:`fit_staircases`), carries ids over from the previous frame and attaches the
    recognition verdict. Steps already passed while climbing stay in the model because the line
    map keeps tracks outside the field of view, so ``steps_ahead`` counts down.

    State kept across frames (beyond Harms et al., for what a walker is told):

    - *Recognition evidence per staircase.* The recognition stage (the SVM class and the
      escalator motion check, Munoz et al. 2016) speaks on some frames only. Its verdicts are
      accumulated per staircase id with decay ``kind_decay`` per verdict; once the evidence
      reaches ``kind_min_evidence`` and moving-escalator evidence outweighs "not moving", the
      staircase is reported as ``escalator_up`` / ``escalator_down``, with
      ``confidences["kind"]`` from the balance of the evidence (the other direction and
      frames without motion lower it). A verdict the escalator check marks ``corrected`` (it
      revised the direction it gave the same steps before) moves the evidence of the other
      direction to its own. The SVM direction (up / down / none) still adjusts
      the direction confidence frame by frame (:func:`apply_recognition`).
    - *Flights left behind.* A flight the walker was on and has left at its end (its steps
      all passed, or its direction flipped: the one just climbed now lies "down" behind them)
      is not reported until the walker faces into it again with steps ahead
      (``left_face_deg``: turned round to go back), or is ``left_forget_m`` away. Flights
      the walker walks away from (``|approach_deg| > behind_deg``) are not reported either.

    - *Count completeness* (session 5, needs ``camera``). Per staircase id and per end of the
      flight, the frames on which the place of one more step beyond that end
      (:func:`next_step_place`) was in view (:func:`place_in_view`) and empty
      (:func:`place_empty`, tracks and this frame's detections) on a frame that detected
      that end's nosing; a track or detection there resets them, and so does a new end
      (another end track or step count); an approached flight whose first step lies a riser
      beyond the walker's floor has no near end seen (session 6). ``count_complete`` is
      set once both ends reach ``complete_min_frames`` (the near end also counts as seen
      when, on an approach, the first step was at the walker's floor), with
      ``confidences["count_complete"]`` = ``1 - complete_p_miss ** frames`` (the fewer of
      the two ends' frames). Without a camera the count is never claimed complete.

    Parameters
    ----------
    th : StairModelThresholds
    camera : CameraModel, optional
        The camera the edges come from (for the count completeness); None: never complete.
    """

    def __init__(self, th: StairModelThresholds, camera: CameraModel | None = None) -> None:
        self.th = th
        self.camera = camera
        self._relaxed = relaxed_thresholds(th)
        self._ends: dict[int, _EndEvidence] = {}
        self.staircases: list[Staircase] = []
        self._fitted: list[Staircase] = []  # every staircase found (published or not)
        self._next_id = 0
        self.timestamp_ns: int | None = None
        self._on: dict[int, StairDirection] = {}  # flights the walker is / was on
        self._left: set[int] = set()  # flights the walker left at their end
        self._kinds: dict[int, _KindEvidence] = {}
        self._newest_frame: int | None = None  # newest detection frame seen (count complete)

    def reset(self) -> None:
        self.staircases = []
        self._fitted = []
        self._on.clear()
        self._left.clear()
        self._kinds.clear()
        self._ends.clear()
        self._newest_frame = None

    def _completeness(self, sc: Staircase, tracks: Sequence[LineTrack], T: np.ndarray,
                      floor: float, by_id: dict[int, LineTrack], frame: int | None,
                      arrays: tuple[np.ndarray, ...],
                      detections: tuple[np.ndarray, np.ndarray, np.ndarray] | None
                      ) -> Staircase:
        """``sc`` with ``count_complete`` and ``confidences["count_complete"]`` from the end
        evidence gathered for its id (updated with this frame). ``by_id``: the tracks by id;
        ``frame``: the newest detection's frame index if a detection arrived with this update
        (None: nothing was detected, no frame counts); ``detections``: this frame's world
        segments (``Tracks.detections``; None: the tracks alone)."""
        th = self.th
        ev = self._ends.setdefault(sc.id, _EndEvidence())
        if sc.n_steps < 2 or not sc.track_ids:
            ev.far_key, ev.far_frames, ev.near_key, ev.near_frames = (), 0, (), 0
            conf = dict(sc.confidences)
            conf["count_complete"] = 0.0
            return dataclasses.replace(sc, count_complete=False, confidences=conf)
        up = sc.direction == "up"
        ids = sc.track_ids
        approach = sc.flight == 0 and not sc.on_stairs and sc.steps_ahead == sc.n_steps
        for far in (True, False):
            # an end is its end track (and, far, the step count: a step found in between
            # may be a step found beyond); a new end starts afresh
            end_id = ids[-1] if up == far else ids[0]
            key = (end_id, sc.n_steps if far else 0)
            if (ev.far_key if far else ev.near_key) != key:
                if far:
                    ev.far_key, ev.far_frames = key, 0
                else:
                    ev.near_key, ev.near_frames, ev.floor_ok = key, 0, False
                    ev.floor_contra = False
            place = next_step_place(sc, far)
            if place is None:
                n = 0
            else:
                n = ev.far_frames if far else ev.near_frames
                end_tr = by_id.get(end_id)
                # the frame counts only when the detector found the end nosing on it: it sees
                # edges at that depth and incidence now (no frame without detections counts)
                seen_now = (not th.complete_end_detected
                            or (frame is not None and end_tr is not None
                                and end_tr.last_seen_frame == frame))
                if not place_empty(place[0], place[1], sc, tracks, far, arrays, detections):
                    n = 0
                elif seen_now and place_in_view(place[0], place[1], place[2], T, self.camera,
                                                th, occluded_by_end=far):
                    n += 1
            if far:
                ev.far_frames = n
            else:
                ev.near_frames = n
        if approach and sc.first_step_distance_m >= th.complete_floor_min_m:
            # (nearer, the walker may be stepping onto a first step the model has not got:
            # the floor estimate rises with the head, mixed-walk seed 1 flight #9)
            z_first = float(np.asarray(sc.steps[0].edge_world.midpoint)[2])
            want = floor + (sc.riser_m if up else 0.0)
            # how far the first step lies beyond where a first step would be, in the flight's
            # direction (up: above, down: below), in risers
            beyond = (z_first - want if up else want - z_first) / max(abs(sc.riser_m), 1e-3)
            if abs(beyond) <= 0.5:
                ev.floor_ok, ev.floor_contra = True, False
            elif beyond > 0.5 and th.complete_floor_check:
                # a step before it is missing, whatever the place before it showed (mixed-walk
                # seed 1 flight #9: its first nosing's track was dragged to the floor by false
                # drop edges and the place looked empty; a nosing never detected at all would
                # look the same)
                ev.floor_ok, ev.floor_contra, ev.near_frames = False, True, 0
        need = th.complete_min_frames
        if ev.floor_contra:
            near = 0
        else:
            near = max(ev.near_frames, need) if ev.floor_ok else ev.near_frames
        frames = min(ev.far_frames, near)
        complete = frames >= need
        conf = dict(sc.confidences)
        conf["count_complete"] = float(1.0 - th.complete_p_miss ** frames) if frames else 0.0
        return dataclasses.replace(sc, count_complete=complete, confidences=conf)

    def update(self, tracks: Sequence[LineTrack], T_world_cam: np.ndarray, *,
               recognition: dict | Sequence[StairCandidate] | None = None,
               timestamp_ns: int | None = None, floor_z: float | None = None
               ) -> list[Staircase]:
        """Refit the model for this frame.

        Parameters
        ----------
        tracks : sequence of LineTrack
            From :meth:`assistant.track.line_map.LineMap.update`.
        T_world_cam : ndarray, shape (4, 4)
        recognition : dict or sequence of StairCandidate, optional
            See :func:`apply_recognition`; an optional ``staircase_id`` key targets one
            staircase, otherwise the verdict goes to the nearest one reported. Classified
            candidates (``label`` set) are accepted too: the best-scoring one is used.
        timestamp_ns : int, optional
            Frame time (kept as ``self.timestamp_ns``; the model itself is time-free).
        floor_z : float, optional
            World height of the walker's floor (see :func:`fit_staircases`).

        Returns
        -------
        list of Staircase
            Nearest first; flights left behind and flights walked away from are not included.
        """
        th = self.th
        self.timestamp_ns = timestamp_ns
        found = fit_staircases(tracks, T_world_cam, th, previous=self._fitted,
                               next_id=self._next_id, floor_z=floor_z, relaxed=self._relaxed)
        if found:
            self._next_id = max(self._next_id, max(sc.id for sc in found) + 1)
        if self.camera is not None:
            T = np.asarray(T_world_cam, dtype=np.float64)
            floor = (float(T[2, 3]) - th.camera_height_m if floor_z is None
                     else float(floor_z))
            by_id = {t.id: t for t in tracks}
            newest = max((t.last_seen_frame for t in tracks), default=None)
            frame = newest if newest is not None and newest != self._newest_frame else None
            self._newest_frame = newest
            arrays = _track_arrays(tracks) if found else ()
            detections = getattr(tracks, "detections", None)
            found = [self._completeness(sc, tracks, T, floor, by_id, frame, arrays, detections)
                     for sc in found]
        self._fitted = list(found)
        out: list[Staircase] = []
        present = {sc.id for sc in found}
        for sc in found:
            if sc.on_stairs:
                self._on[sc.id] = sc.direction
                self._left.discard(sc.id)
            elif sc.id in self._on and (sc.direction != self._on[sc.id]
                                        or sc.steps_ahead == 0):
                self._left.add(sc.id)  # walked off its end
                del self._on[sc.id]
            if sc.id in self._left:
                if sc.steps_ahead > 0 and abs(sc.approach_deg) <= th.left_face_deg:
                    self._left.discard(sc.id)  # turned to face it, steps ahead: said again
                elif sc.first_step_distance_m > th.left_forget_m:
                    self._left.discard(sc.id)
                    continue
                else:
                    continue
            if not sc.on_stairs and abs(sc.approach_deg) > th.behind_deg:
                continue  # the walker walks away from it
            out.append(sc)
        for d in (self._on, self._kinds, self._ends):
            for k in [k for k in d if k not in present]:
                del d[k]  # type: ignore[attr-defined]
        self._left &= present
        if recognition is not None and not isinstance(recognition, dict):
            recognition = recognition_from_candidates(recognition)
        target_idx = None
        if recognition:
            target = recognition.get("staircase_id")
            target_idx = next((i for i, sc in enumerate(out) if sc.id == target),
                              0 if out else None)
            if target_idx is not None:
                ev = self._kinds.setdefault(out[target_idx].id, _KindEvidence())
                ev.add(recognition, th.kind_decay)
        for i, sc in enumerate(out):
            if i == target_idx:
                sc = apply_recognition(sc, recognition)  # type: ignore[arg-type]
            ev = self._kinds.get(sc.id)
            v = ev.verdict(th.kind_min_evidence) if ev is not None else None
            if v is not None:
                conf = dict(sc.confidences)
                conf["kind"] = v[1]
                sc = dataclasses.replace(sc, kind=v[0], confidences=conf)
            elif sc.kind != "fixed":
                # one frame's verdict is not enough to call it an escalator
                sc = dataclasses.replace(sc, kind="fixed")
            out[i] = sc
        self.staircases = out
        return out
