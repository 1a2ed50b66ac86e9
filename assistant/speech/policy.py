"""The announcement policy: (world state, what was said, now) -> what to say.

Pure decision logic, no audio and no clocks: :meth:`SpeechPolicy.decide` takes one
:class:`WorldState` (the stair model's output for a frame plus system events) and returns the
:class:`~assistant.types.Announcement` objects to hand to a speaker. The only state is the
explicit :class:`SpeechMemory` of what was said (``policy.memory``, filterpy style), so a test can
script a sequence of world states and check every decision.

Rules (the issue's design; phrasing in :mod:`assistant.speech.templates`)
------------------------------------------------------------------------
Priorities, lower is more urgent: ``DANGER`` (0) interrupts whatever is being said; ``WARNING``
(1) for "last step", "depth unreliable", "camera lost" and replies to the user's own commands;
``ROUTINE`` (2) for stairs ahead, steps left, landings, end of stairs, kerbs; ``INFO`` (3) for
system news.

- Words: a flight is "stairs up / down", a single step no higher than a kerb "kerb down" /
  "step up", a single step *down* measured deeper than any kerb or step a "drop" (topic
  ``drop``, switched with ``stairs``): the top of a flight whose lower nosings are not seen yet,
  or a ledge -- a gallery's end over the lower level, a storey down behind a glass rail the
  camera does not see. "Kerb down" would invite a step down a storey, "stairs" a flight that is
  not there; "drop" says what the camera measured and nothing more.
- Danger: a descending fixed staircase (>= 2 steps, or a drop) or any escalator whose first
  step is within ``danger_distance_m`` -> ``"careful, stairs down, 1 metre, 12 steps"`` with
  ``interrupt=True``,
  once per staircase (re-armed when the walker backs off beyond the distance plus
  ``distance_hysteresis_m``; an escalator's only ``repeat_interval_s`` after it was said).
  Danger messages ignore the per-topic switches: a user cannot switch off the warning that
  prevents a fall.
- Correction: an escalator said to go one way (``escalator_up`` / ``escalator_down``) that is
  now reported going the other (the escalator check revised a direction that rested on missing
  depth, ``EscalatorState.corrected``) is said again at once as a correction --
  ``"correction: escalator going up, 3 metres"`` -- at danger priority with ``interrupt=True``,
  inside any repeat or rate interval: a walker told the wrong direction of moving steps may
  step onto them the wrong way (ours, session 15).
- Meaningful change: a staircase is announced when first seen, again when its distance crosses a
  mark of ``distance_marks_m`` (3 / 2 / 1 m) towards the walker (with hysteresis so jitter around
  a mark does not repeat it), again when its step count changes (not in minimal verbosity), and as
  a reminder after ``repeat_interval_s`` (not in minimal verbosity). Nothing else repeats it.
- Rate: a routine topic speaks at most once per ``min_gap_s``; a deferred change is said on the
  first frame after the gap (the memory is updated only when something is said). The steps-left
  countdown is exempt (it is said only at its marks, and the queue keeps only the newest).
- On a fixed flight (never on an escalator: its steps are ridden, not counted): steps left at
  the marks of ``steps_left_marks`` (every step up to 10 in detailed verbosity), ``"last step"``
  (WARNING) at one, then ``"end of stairs"`` -- or ``"landing, then stairs up, 8 steps"`` when
  another flight starts within ``landing_lookahead_m``.
- A flight the walker has just left (landing or end of stairs said) is not announced again for
  ``left_flight_guard_s``: it is behind them. Going back onto it, or the guard running out (the
  walker turned round), re-arms it.
- Depth unreliable: when the valid-depth fraction stays below ``1 - invalid_depth_fraction`` for
  ``uncertainty_hold_s``; repeated every ``repeat_interval_s`` while it lasts. While the walker
  rides an escalator or boards it (one is reported ``on_stairs``, or within
  ``danger_distance_m``) the limit is ``riding_invalid_depth_fraction``: the balustrades beside
  a rider fill most of the view and give no stereo depth (glass, smooth panels; 26-31 % of the
  image valid on simulated escalator-up seed 7, from the comb on), while the moving steps
  ahead, the part that matters, are measured; and "slow down" is no advice to someone the
  steps carry. Only depth lost on the steps too (a covered or blinded camera) is said. (The
  riding evidence comes up to 3 s after the walker stepped onto the flat steps before the
  incline: escalator-up seed 7 was told "depth unreliable, slow down" there.)
- Paused: nothing is announced except the confirmation and replies to commands; resuming forgets
  every staircase, so what is ahead is announced afresh.
- Verbosity ``minimal`` drops step counts, reminders and small bearings; ``detailed`` adds every
  step count while on the stairs and "depth back". Per-topic switches come from
  ``UserSettings.announcements``; units from ``UserSettings.units``.

References: the danger-first ordering and brevity follow Giudice & Legge (2008), "Blind navigation
and the role of technology", Sec. 25.3.4; the distance marks and step counts are the information
the stair-detection systems of Harms et al. (2015), Sec. IV, and Munoz et al. (2016), Sec. 4,
convey to their users.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from assistant.settings import SpeechThresholds, UserSettings
from assistant.speech import templates as tpl
from assistant.types import Announcement, Staircase

log = logging.getLogger(__name__)

DANGER = 0
WARNING = 1
ROUTINE = 2
INFO = 3

#: topic of replies to the user's own commands (never switched off)
REPLY = "reply"

#: events a WorldState may carry; command names are the user's requests
SYSTEM_EVENTS = ("started", "paused", "resumed", "stopping", "camera_lost", "camera_back",
                 "mic_missing", "imu_missing", "speech_engine_failed")
COMMAND_EVENTS = ("repeat", "status", "how_many_steps", "quieter", "louder")
_EVENT_PRIORITY = {
    "started": INFO, "paused": WARNING, "resumed": WARNING, "stopping": WARNING,
    "camera_lost": WARNING, "camera_back": INFO, "mic_missing": INFO, "imu_missing": INFO,
    "speech_engine_failed": INFO,
}
#: confirmations of the user's own actions: always said, and they cut the current message
_CONFIRMATIONS = ("paused", "resumed", "stopping")
#: topics said at every change: a countdown is only said at its marks, and the queue keeps only
#: the newest pending one, so a rate limit would only lose steps
_UNGAPPED = ("steps_left",)
#: the kinds of an escalator, by direction: a change from one to the other is a correction
_ESCALATOR_KINDS = ("escalator_up", "escalator_down")


@dataclass(frozen=True)
class WorldState:
    """What the speech policy sees at one frame.

    Attributes
    ----------
    timestamp_ns : int
        Frame time (ns, the pipeline clock).
    staircases : tuple of Staircase
        The stair model's valid staircases, relative to the walker now.
    paused : bool
        True while the user has paused the assistant.
    depth_valid_fraction : float
        Fraction of the depth image that is valid, in [0, 1] (NaN = unknown, treated as 0).
    events : tuple of str
        System events since the last frame (:data:`SYSTEM_EVENTS`) and user requests
        (:data:`COMMAND_EVENTS`), in order.
    """

    timestamp_ns: int
    staircases: tuple[Staircase, ...] = ()
    paused: bool = False
    depth_valid_fraction: float = 1.0
    events: tuple[str, ...] = ()


@dataclass
class StairMemory:
    """What was said about one staircase (by its track id)."""

    announced: bool = False
    band: int = 0
    n_steps: int = -1
    count_complete: bool = False
    danger_said: bool = False
    danger_ns: int | None = None
    last_said_ns: int | None = None
    last_seen_ns: int = 0
    on_stairs: bool = False
    steps_left_said: int | None = None
    left_ns: int | None = None
    kind_said: str | None = None  # the kind the last description gave (escalator direction)

    def said(self, s: Staircase, now_ns: int) -> None:
        """Record that ``s`` was just described: when, the count (and its completeness) and
        the kind the description gave."""
        self.announced, self.last_said_ns = True, now_ns
        self.n_steps, self.count_complete = s.n_steps, s.count_complete
        self.kind_said = s.kind


@dataclass
class SpeechMemory:
    """The policy's whole state: what was said, and when."""

    stairs: dict[int, StairMemory] = field(default_factory=dict)
    topic_last_ns: dict[str, int] = field(default_factory=dict)
    last_text: str | None = None
    paused: bool = False
    depth_bad_since_ns: int | None = None
    depth_warned: bool = False
    depth_last_said_ns: int | None = None


def distance_band(distance_m: float, marks_m: Sequence[float]) -> int:
    """How many distance marks the walker is inside (0 = beyond the largest mark)."""
    return sum(1 for m in marks_m if distance_m < m)


def is_danger(s: Staircase, danger_distance_m: float) -> bool:
    """A descending flight (>= 2 steps, or one drop deeper than a kerb) or an escalator whose
    first step is within reach (not a drop beside the escalator the walker rides: it is behind
    the escalator's balustrade, ``recognition["beside_ridden_escalator"]``)."""
    if s.on_stairs or not math.isfinite(s.first_step_distance_m):
        return False
    if (s.recognition or {}).get("beside_ridden_escalator"):
        return False
    if s.first_step_distance_m > danger_distance_m:
        return False
    if s.kind != "fixed":
        return True
    return s.direction == "down" and (s.n_steps >= 2 or not is_kerb(s))


KERB_MAX_RISER_M = 0.3
"""A single step higher than this is not called a kerb: a lone drop of 0.9 m is the top of a
flight (or a ledge) seen before its lower nosings separate, and "kerb down" would understate it."""


def is_kerb(s: Staircase) -> bool:
    """One fixed step no higher than :data:`KERB_MAX_RISER_M` (or of unknown height), and no
    drop (:func:`is_drop`)."""
    if s.kind != "fixed" or s.n_steps != 1 or is_drop(s):
        return False
    return not (math.isfinite(s.riser_m) and s.riser_m > KERB_MAX_RISER_M)


INCOMPLETE_COUNT_GROWTH = 2
"""An incomplete count ("at least N steps") is said again only when it has grown by this many:
while the walker nears a flight its lower bound grows step by step from frame to frame."""


def count_is_news(s: Staircase, m: StairMemory) -> bool:
    """Whether the step count of ``s`` is worth saying again, given what was said (``m``).

    A count that completes, or a complete count that changes, is news; so is any change of a
    count that was said as complete. An incomplete count ("at least N") is news only when it
    grows by :data:`INCOMPLETE_COUNT_GROWTH`; a count falling back to incomplete at the same N
    is not.
    """
    if s.count_complete:
        return not m.count_complete or s.n_steps != m.n_steps
    if m.count_complete:
        return s.n_steps != m.n_steps
    return s.n_steps >= m.n_steps + INCOMPLETE_COUNT_GROWTH


def is_drop(s: Staircase) -> bool:
    """One fixed step down measured deeper than :data:`KERB_MAX_RISER_M`, or lying beside a
    down escalator (``recognition["beside_escalator"]``: the upper floor's edge over the lower
    level, whatever depth was measured; :mod:`assistant.track.escalator_context`): a drop, no
    kerb and (yet) no flight."""
    if s.kind != "fixed" or s.n_steps != 1 or s.direction != "down":
        return False
    if (s.recognition or {}).get("beside_escalator") is not None:
        return True
    return math.isfinite(s.riser_m) and s.riser_m > KERB_MAX_RISER_M


def stair_topic(s: Staircase) -> str:
    """The announcement topic of a staircase: ``escalator``, ``kerb`` (one step no higher than
    a kerb), ``drop`` (one step down deeper than any kerb: :func:`is_drop`) or ``stairs`` (a
    flight, or a single step up too high for a kerb)."""
    if s.kind != "fixed":
        return "escalator"
    if is_kerb(s):
        return "kerb"
    return "drop" if is_drop(s) else "stairs"


#: the user's switch (``UserSettings.announcements``) a topic answers to, where it has none of
#: its own: a drop was said as "stairs down" before it had its own words
_SWITCH: dict[str, str] = {"drop": "stairs"}


class SpeechPolicy:
    """Decides what to say, frame by frame. See the module docstring for the rules."""

    def __init__(self, user: UserSettings, th: SpeechThresholds) -> None:
        tpl.table(user.language)  # fail early on a language without templates
        self.user = user
        self.th = th
        self.marks_m = sorted((float(m) for m in th.distance_marks_m), reverse=True)
        self.memory = SpeechMemory()

    # ----------------------------------------------------------------------------------------
    # phrasing
    # ----------------------------------------------------------------------------------------

    def _lang(self) -> str:
        return self.user.language

    def describe(self, s: Staircase, *, with_distance: bool = True) -> str:
        """The spoken description of a staircase ahead: "stairs down, 2 metres, 12 steps"."""
        lang = self._lang()
        topic = stair_topic(s)
        if topic == "escalator":
            d = "up" if s.kind == "escalator_up" else "down"
            head = tpl.phrase(lang, "escalator", direction=tpl.phrase(lang, d))
        elif topic == "kerb":
            head = tpl.phrase(lang, "kerb_down" if s.direction == "down" else "kerb_up")
        elif topic == "drop":
            head = tpl.phrase(lang, "drop")
        else:
            head = tpl.phrase(lang, "stairs", direction=tpl.phrase(lang, s.direction))
        parts = [head]
        if with_distance:
            parts.append(tpl.distance(lang, s.first_step_distance_m, self.user.units))
        # a single deep drop: its steps are not resolved yet, so no count is said
        if topic == "stairs" and self.user.verbosity != "minimal" and s.n_steps > 1:
            parts.append(self._count_text(s))
        slight = (self.th.bearing_side_deg if self.user.verbosity == "minimal"
                  else self.th.bearing_slight_deg)
        parts.append(tpl.bearing(lang, s.bearing_deg, slight, self.th.bearing_side_deg))
        return tpl.join(lang, parts)

    def _count_text(self, s: Staircase) -> str:
        """"12 steps" when the stair model has seen both ends of the flight
        (``count_complete``), else the honest lower bound "at least 8 steps"."""
        key = "steps" if s.count_complete else "steps_at_least"
        return tpl.plural(self._lang(), key, s.n_steps)

    def _steps_left_text(self, n: int, complete: bool = True) -> str:
        """"5 steps left" / "last step"; with the flight's end not yet seen, "at least 5 steps
        left" and never "last step" (a walker told "last step" on a longer flight steps out
        expecting the floor)."""
        if not complete:
            return tpl.plural(self._lang(), "steps_left_at_least", n)
        if n == 1:
            return tpl.phrase(self._lang(), "last_step")
        return tpl.plural(self._lang(), "steps_left", n)

    # ----------------------------------------------------------------------------------------
    # emitting
    # ----------------------------------------------------------------------------------------

    def _enabled(self, topic: str) -> bool:
        return bool(self.user.announcements.get(_SWITCH.get(topic, topic), True))

    def _may_say(self, topic: str, priority: int, now_ns: int) -> bool:
        """Switch and rate checks (danger, warnings and replies are never rate limited)."""
        if topic != REPLY and priority > DANGER and not self._enabled(topic):
            return False
        if priority < ROUTINE or topic in _UNGAPPED:
            return True
        last = self.memory.topic_last_ns.get(topic)
        return last is None or (now_ns - last) >= self.th.min_gap_s * 1e9

    def _emit(self, out: list[Announcement], now_ns: int, topic: str, priority: int, text: str,
              interrupt: bool = False) -> None:
        out.append(Announcement(now_ns, topic, priority, text, interrupt))
        self.memory.topic_last_ns[topic] = now_ns
        if topic != REPLY:
            self.memory.last_text = text

    # ----------------------------------------------------------------------------------------
    # the decision
    # ----------------------------------------------------------------------------------------

    def decide(self, world: WorldState) -> list[Announcement]:
        """What to say now, most urgent first. Updates :attr:`memory`."""
        now = int(world.timestamp_ns)
        out: list[Announcement] = []
        visible = [s for s in world.staircases if s.confidence >= self.th.min_confidence
                   and math.isfinite(s.first_step_distance_m)]
        for ev in world.events:
            self._event(ev, world, visible, now, out)
        if self.memory.paused or world.paused:
            return self._ordered(out)
        self._uncertainty(world, now, out)
        self._stairs(visible, now, out)
        return self._ordered(out)

    def status(self, staircases: Sequence[Staircase], timestamp_ns: int,
               request: str = "status", depth_valid_fraction: float = 1.0) -> Announcement:
        """The reply to "status" (or ``request="how_many_steps"``) for these staircases, without
        changing what the policy remembers having said."""
        if request not in ("status", "how_many_steps"):
            raise ValueError(f"status(): request must be 'status' or 'how_many_steps', "
                             f"got {request!r}")
        world = WorldState(int(timestamp_ns), tuple(staircases),
                           depth_valid_fraction=depth_valid_fraction)
        visible = [s for s in world.staircases if s.confidence >= self.th.min_confidence
                   and math.isfinite(s.first_step_distance_m)]
        return Announcement(int(timestamp_ns), REPLY, WARNING,
                            self._reply(request, visible, world), True)

    @staticmethod
    def _ordered(out: list[Announcement]) -> list[Announcement]:
        return sorted(out, key=lambda a: a.priority)

    def _event(self, ev: str, world: WorldState, visible: list[Staircase], now: int,
               out: list[Announcement]) -> None:
        lang = self._lang()
        mem = self.memory
        if ev not in SYSTEM_EVENTS and ev not in COMMAND_EVENTS:
            raise ValueError(f"unknown speech event {ev!r}; known: "
                             f"{list(SYSTEM_EVENTS) + list(COMMAND_EVENTS)}")
        if ev == "paused":
            mem.paused = True
        elif ev == "resumed":
            mem.paused = False
            mem.stairs.clear()
            mem.depth_bad_since_ns = None
            mem.depth_warned = False
        if ev in _CONFIRMATIONS:
            self._emit(out, now, REPLY, WARNING, tpl.phrase(lang, ev), interrupt=True)
            return
        if ev in COMMAND_EVENTS:
            self._emit(out, now, REPLY, WARNING, self._reply(ev, visible, world))
            return
        if mem.paused or world.paused:
            return
        pr = _EVENT_PRIORITY[ev]
        # an event happens once: never rate limited (it would be lost), only switchable
        if self._enabled("system"):
            self._emit(out, now, "system", pr, tpl.phrase(lang, ev), interrupt=ev == "camera_lost")

    def _reply(self, ev: str, visible: list[Staircase], world: WorldState) -> str:
        lang = self._lang()
        if ev == "repeat":
            return self.memory.last_text or tpl.phrase(lang, "nothing_to_repeat")
        if ev in ("quieter", "louder"):
            return tpl.phrase(lang, ev)
        if self.memory.paused or world.paused:
            return tpl.phrase(lang, "paused_status")
        on = [s for s in visible if s.on_stairs and s.steps_ahead > 0]
        ahead = sorted((s for s in visible if not s.on_stairs),
                       key=lambda s: s.first_step_distance_m)
        if ev == "how_many_steps":
            if on:
                return self._steps_left_text(on[0].steps_ahead, on[0].count_complete)
            if ahead:
                return self._count_text(ahead[0])
            return tpl.phrase(lang, "no_stairs")
        # status
        parts: list[str] = []
        if on:
            s = on[0]
            parts += [tpl.phrase(lang, "on_stairs", direction=tpl.phrase(lang, s.direction)),
                      self._steps_left_text(s.steps_ahead, s.count_complete)]
        elif ahead:
            parts.append(self.describe(ahead[0]))
        else:
            parts.append(tpl.phrase(lang, "no_stairs"))
        if self._depth_bad(world):
            parts.append(tpl.phrase(lang, "depth_unreliable"))
        return tpl.join(lang, parts)

    def _invalid_limit(self, world: WorldState) -> float:
        """The invalid-depth fraction above which depth is unreliable: looser while the walker
        rides an escalator or boards it (see the module docstring)."""
        riding = any(s.kind != "fixed" and (s.on_stairs or s.first_step_distance_m
                                            <= self.th.danger_distance_m)
                     for s in world.staircases)
        return (max(self.th.invalid_depth_fraction, self.th.riding_invalid_depth_fraction)
                if riding else self.th.invalid_depth_fraction)

    def _depth_bad(self, world: WorldState) -> bool:
        f = world.depth_valid_fraction
        return not math.isfinite(f) or f < 1.0 - self._invalid_limit(world)

    def _uncertainty(self, world: WorldState, now: int, out: list[Announcement]) -> None:
        mem = self.memory
        lang = self._lang()
        f = world.depth_valid_fraction
        if self._depth_bad(world):
            if mem.depth_bad_since_ns is None:
                mem.depth_bad_since_ns = now
            held = now - mem.depth_bad_since_ns >= self.th.uncertainty_hold_s * 1e9
            due = (not mem.depth_warned or mem.depth_last_said_ns is None
                   or now - mem.depth_last_said_ns >= self.th.repeat_interval_s * 1e9)
            if held and due and self._may_say("uncertainty", WARNING, now):
                self._emit(out, now, "uncertainty", WARNING, tpl.phrase(lang, "depth_unreliable"))
                mem.depth_warned = True
                mem.depth_last_said_ns = now
        elif f >= 1.0 - self._invalid_limit(world) + self.th.depth_hysteresis:
            mem.depth_bad_since_ns = None
            if mem.depth_warned:
                mem.depth_warned = False
                if self.user.verbosity == "detailed" and self._may_say("uncertainty", INFO, now):
                    self._emit(out, now, "uncertainty", INFO, tpl.phrase(lang, "depth_back"))

    def _just_left(self, m: StairMemory, now: int) -> bool:
        return (m.left_ns is not None
                and now - m.left_ns < self.th.left_flight_guard_s * 1e9)

    def _stairs(self, visible: list[Staircase], now: int, out: list[Announcement]) -> None:
        mem = self.memory
        th = self.th
        lang = self._lang()
        seen = {s.id for s in visible}
        for s in visible:
            mem.stairs.setdefault(s.id, StairMemory()).last_seen_ns = now

        # 1. flights the walker was on and has left: landing or end of stairs
        ahead = sorted((s for s in visible if not s.on_stairs),
                       key=lambda s: s.first_step_distance_m)
        by_id = {s.id: s for s in visible}
        for sid, m in list(mem.stairs.items()):
            if not m.on_stairs:
                continue
            s_now = by_id.get(sid)
            if s_now is not None and s_now.on_stairs and s_now.steps_ahead > 0:
                continue
            nxt = [a for a in ahead if a.id != sid
                   and a.first_step_distance_m <= th.landing_lookahead_m]
            if nxt and self._may_say("landing", ROUTINE, now):
                a = nxt[0]
                text = tpl.phrase(lang, "landing_then", what=self.describe(a, with_distance=False))
                self._emit(out, now, "landing", ROUTINE, text)
                am = mem.stairs[a.id]
                am.said(a, now)
                am.band = distance_band(a.first_step_distance_m, self.marks_m)
                m.on_stairs, m.left_ns = False, now
            elif not nxt and self._may_say("end_of_stairs", ROUTINE, now):
                self._emit(out, now, "end_of_stairs", ROUTINE, tpl.phrase(lang, "end_of_stairs"))
                m.on_stairs, m.left_ns = False, now
            elif not (self._enabled("landing") or self._enabled("end_of_stairs")):
                m.on_stairs, m.left_ns = False, now

        # 2. the flight the walker is on: steps left (an escalator's moving steps are not
        # counted down: the walker rides them)
        on = [s for s in visible if s.on_stairs and s.steps_ahead > 0 and s.kind == "fixed"]
        if on:
            s = min(on, key=lambda x: x.steps_ahead)
            m = mem.stairs[s.id]
            m.on_stairs = True
            m.announced = True
            m.left_ns = None
            n = s.steps_ahead
            if n != m.steps_left_said:
                v = self.user.verbosity
                wanted = (n == 1 or (v == "normal" and n in th.steps_left_marks)
                          or (v == "detailed" and (n <= 10 or n in th.steps_left_marks)))
                pr = WARNING if n == 1 else ROUTINE
                if wanted and self._may_say("steps_left", pr, now):
                    self._emit(out, now, "steps_left", pr,
                               self._steps_left_text(n, s.count_complete))
                    m.steps_left_said = n
                elif not wanted:
                    m.steps_left_said = n

        # a flight the walker has just left is behind them, not ahead: never announced again
        # within left_flight_guard_s (the walker turning back to it after that is news)
        ahead = [s for s in ahead if not self._just_left(mem.stairs[s.id], now)]

        # 3. corrections: an escalator said to go one way now goes the other (the escalator
        # check revised a direction that rested on missing depth): said at once, whatever was
        # said when, at danger priority (a walker may step onto moving steps the wrong way)
        for s in ahead:
            m = mem.stairs[s.id]
            if (s.kind in _ESCALATOR_KINDS and m.kind_said in _ESCALATOR_KINDS
                    and s.kind != m.kind_said):
                text = tpl.phrase(lang, "correction", what=self.describe(s))
                self._emit(out, now, "escalator", DANGER, text, interrupt=True)
                m.said(s, now)
                if is_danger(s, th.danger_distance_m):
                    m.danger_said, m.danger_ns = True, now
                m.band = max(m.band, distance_band(s.first_step_distance_m, self.marks_m))

        # 4. danger: any descending flight or escalator within reach
        for s in ahead:
            m = mem.stairs[s.id]
            d = s.first_step_distance_m
            if (m.danger_said and d > th.danger_distance_m + th.distance_hysteresis_m
                    and (s.kind == "fixed" or m.danger_ns is None
                         or now - m.danger_ns >= th.repeat_interval_s * 1e9)):
                # an escalator's danger is re-armed only after repeat_interval_s as well: at
                # its comb an odometry that follows the moving steps drifts the walker back
                # and the entry with them, across the hysteresis (a simulated waiter at
                # escalator-up seed 15 was told "careful, escalator going up" 8 times in 5 s)
                m.danger_said = False
            if is_danger(s, th.danger_distance_m) and not m.danger_said:
                text = tpl.phrase(lang, "danger", what=self.describe(s))
                self._emit(out, now, stair_topic(s), DANGER, text, interrupt=True)
                m.danger_said = True
                m.danger_ns = now
                m.said(s, now)
                m.band = max(m.band, distance_band(d, self.marks_m))

        # 5. the nearest staircase ahead (when not on a flight): meaningful changes only
        if ahead and not on:
            s = ahead[0]
            m = mem.stairs[s.id]
            d = s.first_step_distance_m
            band = distance_band(d, self.marks_m)
            band_out = distance_band(d - th.distance_hysteresis_m, self.marks_m)
            if band_out < m.band:
                m.band = band_out  # walked away past a mark: it may be announced again
            reason = None
            if not m.announced:
                reason = "new"
            elif band > m.band:
                reason = "closer"
            elif (self.user.verbosity != "minimal" and stair_topic(s) == "stairs"
                  and count_is_news(s, m)):  # only a flight's count is said
                reason = "steps"
            elif (self.user.verbosity != "minimal" and m.last_said_ns is not None
                  and now - m.last_said_ns >= th.repeat_interval_s * 1e9):
                reason = "reminder"
            topic = stair_topic(s)
            if reason is not None and self._may_say(topic, ROUTINE, now):
                self._emit(out, now, topic, ROUTINE, self.describe(s))
                m.said(s, now)
                m.band = max(m.band, band)

        # 6. forget what has not been seen for a while
        for sid in [k for k, m in mem.stairs.items()
                    if k not in seen and not m.on_stairs
                    and now - m.last_seen_ns > th.forget_after_s * 1e9]:
            del mem.stairs[sid]


def timeline(items: Iterable[Announcement | dict], t0_ns: int | None = None) -> str:
    """Format announcements (or sink records) as one ``time  priority  text`` line each.

    ``t0_ns`` is the time origin (default: the first item's time). Sink records (dicts from
    :mod:`assistant.speech.sinks`) use their ``start_ns`` (when speech would start).
    """
    rows: list[tuple[int, int, str, str]] = []
    for it in items:
        if isinstance(it, Announcement):
            rows.append((it.timestamp_ns, it.priority, it.topic, it.text))
        else:
            rows.append((int(it.get("start_ns", it.get("timestamp_ns", 0))), int(it["priority"]),
                         str(it["topic"]), str(it["text"])))
    if not rows:
        return "(nothing said)"
    base = rows[0][0] if t0_ns is None else t0_ns
    lines = [f"{(t - base) / 1e9:8.2f} s  P{p}  {topic:<14s} {text}" for t, p, topic, text in rows]
    return "\n".join(lines)
