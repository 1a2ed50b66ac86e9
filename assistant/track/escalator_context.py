"""Escalator context: once an escalator is recognised, its footprint stays an escalator.

The stair model (:mod:`assistant.track.stair_model`) decides each staircase's kind from the
escalator evidence its own tracks have gathered (Munoz et al. 2016, Sec. 3.2: the steps' motion
against the static scene). On an escalator that evidence is fragile in exactly the moments that
matter: while the walker boards and rides, the moving steps form new line tracks, so new
staircases appear with no evidence yet and are reported as *fixed* stairs ("careful, stairs
down, 1 metre, 12 steps", then "3 steps left", "end of stairs" during the ride), and the kind of
one escalator flips between "escalator" and "stairs" from frame to frame.

This stage keeps what a walker would keep in mind: *there is an escalator here*. For every
staircase the stair model reports as an escalator it remembers (world frame) the first step's
centre, the horizontal axis into the escalator, its width and its kind. A later staircase whose
first step lies in that footprint -- along the axis from ``before_m`` before its entry (the
nearest step edge seen in it) to ``length_m`` beyond the first step, and within the half width
plus ``lateral_margin_m`` of the axis -- whose axis agrees within ``axis_tol_deg`` and whose
direction is the escalator's own, is the same escalator: it gets the escalator's kind and *its
id*, so the announcement policy's memory (said once, danger once) carries over. A staircase
going the other way is never absorbed: a down flight beside an up escalator is reported as what
it is, and an "escalator" whose kind contradicts its direction (an up escalator whose steps go
down from the walker) is remembered not at all, and outside a remembered escalator it is
reported as a fixed staircase going its own direction (the depth geometry wins over the motion
test). Riding needs evidence of riding (:meth:`EscalatorContext._board`). A walker who comes
within ``board_m`` of the entry is *at* it -- waiting there, or about to board -- and is not
taken as riding for that alone: the escalator stays ahead, said within the policy's limits
(the danger message once, reminders at most every ``repeat_interval_s``). They ride once the
odometry places them on the moving steps -- within ``on_steps_m`` of the entry, which is the
first step edge of the incline: the flat run of steps between the comb plate and the incline is
at least 0.8 m (EN 115-1, 5.7.2.2), so a walker that near it stands past the comb, on the steps,
where nobody waits (``on_steps_m`` < 0.8 m leaves room for odometry and entry errors) -- or
carries them up or down by ``carried_rise_m`` in the escalator's own direction since they came
to the entry (an odometry that follows the ride, as it does on escalator-down seed 1, sees the
walker sink or rise at the ride's vertical speed; nobody changes level standing at an entry).
A third evidence is for an odometry that takes the moving steps filling the view for the static
scene and sees the rider stand still, often before the entry (escalator-up seed 1: it froze
1 m before it while the walker stepped on, then held for the whole ride): the escalator's
steps, seen moving while the walker approached, *stand still relative to them* -- no staircase
of the footprint carries the escalator check's motion evidence (``recognition["moving"]``) for
``frozen_s`` -- while the walker stands within ``before_m`` of the entry: they move with the
steps. A walker waiting at the entry sees the steps come and go (the check keeps finding them
moving). A fourth is for an odometry that follows the moving steps instead: within
``level_ref_m`` of the entry (it carries the walker back too) the walker's height leaves the
level floor they approached on by ``level_change_m`` (either way: escalator-up seed 7, where it
sank 0.9 m at the steps' vertical speed over the last metre to the comb, then froze for the
ride 1 m before the entry it had mapped, and the steps kept being seen moving), and then keeps
them still for ``still_s``: a walker waiting at the comb looking down at the steps can have an
odometry that follows them too, but it drifts for as long as the steps pass under them. Once
riding, a rider whom the odometry sees standing still stays where it last placed them and rides
on. The ride ends when they step back, leave its width or walk off its far end, or
``ride_max_s`` has passed. While riding, the escalator is marked ``on_stairs`` (with no step
countdown), so it is not announced as "ahead" again. A footprint not seen for ``hold_s`` (and
not being ridden) is forgotten.

A single step down the stair model finds *beside* a remembered down escalator -- outside its
footprint but within ``beside_m`` of its side, between its entry and its far end, at the level
of its entry, across the same axis -- is the edge of the upper floor over the lower level the
escalator goes down to (a gallery's end, a storey above the lower level behind a glass rail
the stereo camera does not see), whatever depth the drop detector measured there. (It read
0.10 m for the 3.3 m gallery end of escalator-down seed 1, and "kerb down, 3 metres" was said:
the near floor's stereo noise on 5 of its 496 chain points, the rest unseen. The detector now
gives such an edge no height (:func:`assistant.detect.drops.segment_drop_height`), so the
stair model no longer reports it as a step at all; this rule stays for an edge measured on a
few columns down to something lower.) It is marked ``recognition["beside_escalator"]`` (the
escalator's id) and said as a drop, not a kerb
(:func:`assistant.speech.policy.is_drop`); while the walker rides that escalator
(``recognition["beside_ridden_escalator"]``) it is behind the escalator's balustrade, out of
their reach: said, but no danger message.

State is explicit (:attr:`EscalatorContext.memos`) and the update is a pure function of it,
the staircases, the pose and the time.

The distance said for an escalator is to the nearest escalator step edge ever seen in its
footprint (the entry; an absorbed staircase never moves it), not to the nearest moving edge of
this frame: that one jumps back by a step's length (0.4 m) every time a step leaves the
incline, which made the policy re-announce "2 metres" on every jump.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from assistant.settings import EscalatorContextThresholds
from assistant.types import Staircase, StairDirection, StairKind


@dataclass
class EscalatorMemo:
    """One remembered escalator (world frame, metres)."""

    id: int
    kind: StairKind
    direction: StairDirection
    start_world: np.ndarray  # (3,) first step edge centre when first recognised (footprint)
    axis_world: np.ndarray  # (3,) unit horizontal axis into the escalator
    half_width_m: float
    last_seen_ns: int
    entry_world: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    """(3,) the nearest escalator step edge seen so far (on the axis): its entry."""
    boarded_ns: int | None = None
    """When the walker began to ride it (on evidence of riding), None while they do not."""
    at_entry_z: float | None = None
    """The walker's height (world z, m) when they came within ``board_m`` of its entry, None
    while they are not there (the reference of the carried-up-or-down evidence)."""
    seen_moving: bool = False
    """Its steps were seen moving (``recognition["moving"]``) at least once."""
    frozen_since_ns: int | None = None
    """Since when its staircases, once seen moving, have carried no motion evidence (its steps
    stand still relative to the walker), None while they move or are not seen."""
    approached: bool = False
    """The walker was seen more than ``board_m`` before its entry (only then can they board:
    an escalator first recognised at the walker's feet is still announced)."""
    still_ref: np.ndarray | None = None
    """(3,) where the odometry last placed the walker when they last moved by more than
    ``still_tol_m``; None before the first pose."""
    still_since_ns: int | None = None
    """Since when the odometry has kept the walker within ``still_tol_m`` of ``still_ref``."""
    floor_z: float | None = None
    """The walker's height (world z, m) on the floor before the entry: taken while they are
    more than ``level_ref_m`` before it (or when the escalator is first seen nearer), the
    reference of the level-change evidence."""

    def __post_init__(self) -> None:
        if not np.any(self.entry_world):
            self.entry_world = self.start_world.copy()


def footprint_coords(memo: EscalatorMemo, p_world: np.ndarray) -> tuple[float, float]:
    """(along, lateral) horizontal distances (m) of a world point from a memo's first step:
    ``along`` on the axis into the escalator, ``lateral`` off it (>= 0)."""
    rel = np.asarray(p_world, np.float64)[:2] - memo.start_world[:2]
    ax = memo.axis_world[:2]
    along = float(rel @ ax)
    lateral = float(abs(rel[0] * ax[1] - rel[1] * ax[0]))
    return along, lateral


def entry_along(memo: EscalatorMemo) -> float:
    """Where the escalator's entry (the nearest step edge seen) lies on its axis, m from its
    first recognised step (<= 0: the entry is never beyond that step)."""
    return min(0.0, footprint_coords(memo, memo.entry_world)[0])


#: the walker-relative direction of an escalator they can ride
_RIDE_DIRECTION: dict[str, str] = {"escalator_up": "up", "escalator_down": "down"}


class EscalatorContext:
    """Keeps recognised escalators' footprints and applies them to later staircases."""

    def __init__(self, th: EscalatorContextThresholds | None = None) -> None:
        self.th = th or EscalatorContextThresholds()
        self.memos: list[EscalatorMemo] = []

    def _inside(self, memo: EscalatorMemo, p_world: np.ndarray,
                from_m: float | None = None) -> bool:
        """Whether a world point is in the footprint (along the axis from ``from_m``, default
        ``-before_m``, to ``length_m``; within the half width plus the margin)."""
        along, lateral = footprint_coords(memo, p_world)
        if from_m is None:
            # the footprint starts before_m before its entry: the nearest step edge seen, which
            # comes nearer than the first recognised one as the walker approaches (an edge
            # 0.4 m before the entry of an escalator first recognised 1.3 m further in is the
            # same escalator, not a new one to warn about again)
            lo = entry_along(memo) - self.th.before_m
        else:
            lo = from_m
        return (lo <= along <= self.th.length_m
                and lateral <= memo.half_width_m + self.th.lateral_margin_m)

    def _axis_agrees(self, memo: EscalatorMemo, axis: np.ndarray | None) -> bool:
        if axis is None:
            return True
        a = np.asarray(axis, np.float64)[:2]
        n = float(np.linalg.norm(a))
        if not n > 0:
            return True
        c = float(np.clip(a @ memo.axis_world[:2] / n, -1.0, 1.0))
        return math.degrees(math.acos(c)) <= self.th.axis_tol_deg

    def _memo_for(self, s: Staircase) -> EscalatorMemo | None:
        if s.first_step_world is None:
            return None
        for m in self.memos:
            if (m.direction == s.direction and self._inside(m, s.first_step_world)
                    and self._axis_agrees(m, s.axis_world)):
                return m
        return None

    def _beside(self, s: Staircase) -> EscalatorMemo | None:
        """The remembered down escalator a single fixed step down lies beside (see the module
        docstring), or None."""
        if (s.kind != "fixed" or s.direction != "down" or s.n_steps != 1
                or s.first_step_world is None):
            return None
        for m in self.memos:
            if m.kind != "escalator_down":
                continue
            along, lateral = footprint_coords(m, s.first_step_world)
            a_entry = entry_along(m)
            side = m.half_width_m + self.th.lateral_margin_m
            if (a_entry <= along <= self.th.length_m
                    and side < lateral <= m.half_width_m + self.th.beside_m
                    and abs(float(s.first_step_world[2]) - float(m.entry_world[2]))
                    <= self.th.beside_level_m
                    and self._axis_agrees(m, s.axis_world)):
                return m
        return None

    def _remember(self, s: Staircase, now_ns: int) -> EscalatorMemo | None:
        if s.first_step_world is None or s.axis_world is None:
            return None
        ax = np.asarray(s.axis_world, np.float64).copy()
        ax[2] = 0.0
        n = float(np.linalg.norm(ax))
        if not n > 0:
            return None
        w = s.width_m if math.isfinite(s.width_m) and s.width_m > 0 else self.th.default_width_m
        m = EscalatorMemo(s.id, s.kind, s.direction,
                          np.asarray(s.first_step_world, np.float64).copy(), ax / n,
                          0.5 * float(w), now_ns)
        self.memos.append(m)
        return m

    def _board(self, memo: EscalatorMemo, cam_world: np.ndarray, now_ns: int) -> None:
        """Boarding and riding, from the walker's position (``cam_world``) and the time.

        Only a walker seen further away first can board (an escalator recognised only at the
        walker's feet is announced, not taken as ridden). Within ``board_m`` of the entry,
        inside its width, they are *at* the entry (:attr:`EscalatorMemo.at_entry_z` keeps
        their height then); they *ride* (:attr:`EscalatorMemo.boarded_ns`) only on evidence:

        - on the steps: within ``on_steps_m`` of the entry (the incline's first step edge,
          at least 0.8 m of flat steps beyond the comb plate, EN 115-1, 5.7.2.2), or past
          ``riding_after_m`` from its first recognised step;
        - carried: their height changed by ``carried_rise_m`` in the escalator's direction
          since they came to the entry;
        - moving with the steps: within ``before_m`` of the entry, inside its width, while its
          steps have stood still relative to them for ``frozen_s``
          (:attr:`EscalatorMemo.frozen_since_ns`, kept by :meth:`update`);
        - off the level, then still: within ``level_ref_m`` of the entry, inside its width, their
          height is ``level_change_m`` above or below the floor they approached on
          (:attr:`EscalatorMemo.floor_z`) and the odometry has kept them within
          ``still_tol_m`` for ``still_s``. The landing before an escalator's comb is level, so
          nobody walking or waiting there changes level by that much; an odometry that does
          has taken the moving steps filling the view for the static scene and follows them
          (escalator-up seed 7: it sank 0.9 m, at the steps' vertical speed, over the last
          metre to the comb while the walker stepped on, then froze for the ride with the
          walker 1 m before the entry it had mapped, where neither the on-steps nor the
          carried test can fire). The stillness is what tells them from a walker who waits at
          the comb looking down at the steps: the odometry that follows the steps drifts with
          them as long as they pass under a waiter (4 m down and back in 14 s on a simulated
          wait of escalator-up seed 15), and stops once the walker moves with them.

        From then on they ride, whatever the odometry says next: on the moving steps it may
        see the walker standing still (the steps fill the view, a steady ride gives the IMU
        nothing), so the position stays where it placed them for the whole ride. The ride ends
        when the walker is seen ``before_m`` back from the entry on the level floor (they
        stepped back; off it the odometry follows the steps, back as well as down), outside
        its width or past ``length_m`` (walked off its far end), or ``ride_max_s`` after
        boarding. While riding the escalator is kept (not forgotten after ``hold_s``: the
        steps may leave the view). A walker at the entry without evidence (waiting) keeps it
        ahead.
        """
        th = self.th
        along, lateral = footprint_coords(memo, cam_world)
        a_entry = entry_along(memo)
        width_ok = lateral <= memo.half_width_m + th.lateral_margin_m
        board_from = min(a_entry - th.board_m, th.riding_after_m)
        z = float(cam_world[2])
        frozen = (memo.frozen_since_ns is not None
                  and now_ns - memo.frozen_since_ns >= th.frozen_s * 1e9)
        if memo.boarded_ns is None and (memo.floor_z is None
                                        or along < a_entry - th.level_ref_m):
            memo.floor_z = z  # on the floor, well before the entry
        if (memo.still_ref is None
                or float(np.linalg.norm(cam_world - memo.still_ref)) > th.still_tol_m):
            memo.still_ref = np.asarray(cam_world, np.float64).copy()
            memo.still_since_ns = now_ns
        still = (memo.still_since_ns is not None
                 and now_ns - memo.still_since_ns >= th.still_s * 1e9)
        near = memo.approached and width_ok and a_entry - th.before_m <= along <= th.length_m
        # an odometry that followed the steps off the level carried the walker back as well
        # (escalator-up seed 11: 0.5 m, to 1.6 m before the entry): within level_ref_m
        near_level = (memo.approached and width_ok
                      and a_entry - th.level_ref_m <= along <= th.length_m)
        off_level = memo.floor_z is not None and abs(z - memo.floor_z) >= th.level_change_m
        if memo.boarded_ns is None:
            if (near and frozen) or (near_level and off_level and still):
                # the steps carry them: they stand still on them, or the odometry followed the
                # moving steps off the level floor and now sees them still on the steps
                memo.boarded_ns = now_ns
            elif along < board_from:
                memo.approached = True
                memo.at_entry_z = None
            elif (width_ok and along <= th.length_m
                  and (memo.approached or along >= th.riding_after_m)):
                if memo.at_entry_z is None:
                    memo.at_entry_z = z
                sign = 1.0 if memo.kind == "escalator_up" else -1.0
                on_steps = (along >= min(a_entry - th.on_steps_m, th.riding_after_m))
                carried = sign * (z - memo.at_entry_z) >= th.carried_rise_m
                if on_steps or carried:
                    memo.boarded_ns = now_ns
            else:
                memo.at_entry_z = None
        elif (not width_ok or (along < a_entry - th.before_m and not off_level)
              or along > th.length_m or now_ns - memo.boarded_ns > th.ride_max_s * 1e9):
            # (an odometry that follows the moving steps off the level floor also carries the
            # walker back from the entry: that is no stepping back)
            memo.boarded_ns = None
            memo.at_entry_z = None
        if memo.boarded_ns is not None:
            memo.last_seen_ns = now_ns

    def update(self, staircases: Sequence[Staircase], pose_world_cam: np.ndarray | None,
               timestamp_ns: int) -> tuple[Staircase, ...]:
        """Apply the remembered escalators to this frame's staircases.

        Parameters
        ----------
        staircases : sequence of Staircase
            The stair model's output for this frame (world-frame ``first_step_world`` and
            ``axis_world`` where known).
        pose_world_cam : (4, 4) array or None
            Camera pose ``T_world_cam``; None skips the riding test.
        timestamp_ns : int
            Frame time.

        Returns
        -------
        tuple of Staircase
            The staircases, those inside a remembered escalator relabelled with its kind and
            id (one per escalator: the nearest), marked ``on_stairs`` while the walker rides.
        """
        now = int(timestamp_ns)
        th = self.th
        self.memos = [m for m in self.memos if now - m.last_seen_ns <= th.hold_s * 1e9]
        cam = (None if pose_world_cam is None
               else np.asarray(pose_world_cam, np.float64)[:3, 3])
        out: list[Staircase] = []
        moving_seen: dict[int, bool] = {}  # per memo id: any of its staircases moving now
        for s in staircases:
            memo = self._memo_for(s)
            if memo is not None:
                mv = bool((s.recognition or {}).get("moving"))
                moving_seen[memo.id] = moving_seen.get(memo.id, False) or mv
            if s.kind != "fixed" and s.direction != _RIDE_DIRECTION.get(s.kind):
                # an "up" escalator whose steps go down from the walker (or the reverse) is
                # not one they can ride: the kind is doubtful, remember nothing. Inside a
                # remembered escalator going the staircase's way it is that escalator (riding
                # an up escalator, its moving steps once read as "escalator down, half a
                # metre": a false danger message). Elsewhere the geometry wins over the motion
                # test: it is a fixed staircase going its own direction (mixed-walk seed 1, a
                # kerb down whose drop edge the tracker saw "moving up" was said as "careful,
                # escalator going up, 1 metre")
                if memo is None:
                    rec = dict(s.recognition or {})
                    rec["escalator_contradicted"] = s.kind
                    out.append(dataclasses.replace(s, kind="fixed", recognition=rec))
                    continue
                s = dataclasses.replace(s, kind="fixed")
            if s.kind != "fixed":
                if memo is None or memo.kind != s.kind:
                    if memo is not None:  # the stair model now says another kind: believe it
                        self.memos.remove(memo)
                    memo = self._remember(s, now)
                if memo is None:
                    out.append(s)
                    continue
            elif memo is None:
                side = self._beside(s)
                if side is not None:
                    rec = dict(s.recognition or {})
                    rec["beside_escalator"] = side.id
                    s = dataclasses.replace(s, recognition=rec)
                out.append(s)
                continue
            memo.last_seen_ns = now
            if s.kind != "fixed":  # the nearest escalator step edge seen so far is the entry
                along, _ = footprint_coords(memo, s.first_step_world)
                a_entry, _ = footprint_coords(memo, memo.entry_world)
                if along < a_entry:
                    memo.entry_world = memo.start_world + along * memo.axis_world
            rec = dict(s.recognition or {})
            rec["escalator_context"] = True
            s = dataclasses.replace(s, id=memo.id, kind=memo.kind, recognition=rec)
            if cam is not None:
                # the distance is to the fixed entry, not to whichever moving step edge is
                # nearest now (it jumps by a step's length as the steps move)
                d = float(np.hypot(*(memo.entry_world[:2] - cam[:2])))
                s = dataclasses.replace(s, first_step_distance_m=d,
                                        first_step_world=memo.entry_world.copy())
            out.append(s)
        for memo in self.memos:  # do its steps stand still relative to the walker?
            if memo.id not in moving_seen:
                continue  # not seen this frame: no news
            if moving_seen[memo.id]:
                memo.seen_moving = True
                memo.frozen_since_ns = None
            elif memo.seen_moving and memo.frozen_since_ns is None:
                memo.frozen_since_ns = now
        if cam is not None:
            for memo in self.memos:
                self._board(memo, cam, now)
            ridden = {m.id for m in self.memos if m.boarded_ns is not None}
            for i, s in enumerate(out):
                rec = s.recognition or {}
                if rec.get("beside_escalator") in ridden:  # behind its balustrade: no danger
                    out[i] = dataclasses.replace(s, recognition={**rec,
                                                                 "beside_ridden_escalator": True})
                    continue
                memo = next((m for m in self.memos if m.id == s.id), None)
                if memo is None:
                    continue
                if memo.boarded_ns is not None:
                    out[i] = dataclasses.replace(s, on_stairs=True, steps_ahead=0)
        # one staircase per escalator: the nearest
        best: dict[int, Staircase] = {}
        rest: list[Staircase] = []
        memo_ids = {m.id for m in self.memos}
        for s in out:
            if s.id not in memo_ids:
                rest.append(s)
                continue
            b = best.get(s.id)
            if b is None or s.first_step_distance_m < b.first_step_distance_m:
                best[s.id] = s
        return tuple(rest) + tuple(best.values())
