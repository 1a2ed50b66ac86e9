"""The announcement policy on scripted stair-model sequences."""

from __future__ import annotations

import dataclasses

import pytest

from assistant.settings import ANNOUNCEMENT_TOPICS, SpeechThresholds, UserSettings
from assistant.speech.policy import DANGER, REPLY, ROUTINE, WARNING, SpeechPolicy, WorldState
from assistant.speech.policy import timeline as fmt_timeline
from assistant.types import Announcement, Staircase

S = 1_000_000_000  # ns per second


def stair(d: float, *, n: int = 12, direction: str = "down", kind: str = "fixed",
          on: bool = False, ahead: int | None = None, bearing: float = 0.0, sid: int = 1,
          conf: float = 0.9, flight: int = 0, complete: bool = True) -> Staircase:
    # n_steps is len(steps); the policy only counts them. ``complete``: the stair model has
    # seen both ends of the flight (Staircase.count_complete)
    return Staircase(id=sid, steps=tuple([None] * n), direction=direction,  # type: ignore[arg-type]
                     kind=kind, first_step_distance_m=d, bearing_deg=bearing, approach_deg=0.0,
                     steps_ahead=n if ahead is None else ahead, confidence=conf,
                     on_stairs=on, flight=flight, count_complete=complete)


def policy(**user_kw: object) -> SpeechPolicy:
    th_kw = {k: user_kw.pop(k) for k in list(user_kw) if hasattr(SpeechThresholds, k)}
    return SpeechPolicy(UserSettings(**user_kw),  # type: ignore[arg-type]
                        dataclasses.replace(SpeechThresholds(), **th_kw))


def run(p: SpeechPolicy, frames: list[tuple[float, tuple[Staircase, ...]]], **kw: object
        ) -> list[Announcement]:
    out: list[Announcement] = []
    for t, sc in frames:
        out += p.decide(WorldState(int(t * S), sc, **kw))  # type: ignore[arg-type]
    return out


def approach(d0: float, d1: float, speed: float = 0.8, fps: float = 10.0, **st_kw: object
             ) -> list[tuple[float, tuple[Staircase, ...]]]:
    frames, t, d = [], 0.0, d0
    while d >= d1:
        frames.append((t, (stair(d, **st_kw),)))  # type: ignore[arg-type]
        t += 1.0 / fps
        d -= speed / fps
    return frames


def test_approach_down_stairs_marks_and_danger() -> None:
    out = run(policy(), approach(4.4, 0.6))
    texts = [a.text for a in out]
    assert texts == [
        "stairs down, 4 metres, 12 steps",   # first seen
        "stairs down, 3 metres, 12 steps",   # crossed 3 m
        "stairs down, 2 metres, 12 steps",   # crossed 2 m
        "careful, stairs down, 1 metre, 12 steps",  # within 1.5 m: danger
    ]
    danger = out[-1]
    assert danger.priority == DANGER and danger.interrupt
    assert all(a.priority == ROUTINE and not a.interrupt for a in out[:-1])
    # the danger comes at the first frame within 1.5 m
    t_danger = danger.timestamp_ns / S
    assert 3.6 <= t_danger <= 3.9


def test_up_stairs_are_never_danger() -> None:
    out = run(policy(), approach(4.4, 0.3, direction="up"))
    assert all(a.priority == ROUTINE for a in out)
    # 1 m is crossed 1.25 s after 2 m: the rate limit defers it to the current distance
    assert [a.text for a in out][-1] == "stairs up, half a metre, 12 steps"


def test_escalator_entrance_interrupts() -> None:
    out = run(policy(), approach(3.4, 0.8, kind="escalator_up", direction="up"))
    assert out[0].text == "escalator going up, 3 metres"
    assert out[-1].priority == DANGER and out[-1].interrupt
    assert out[-1].text.startswith("careful, escalator going up")


def test_jitter_around_a_mark_is_not_repeated() -> None:
    p = policy()
    frames = [(0.1 * i, (stair(2.05 if i % 2 else 1.95),)) for i in range(60)]
    out = run(p, frames)
    assert [a.text for a in out] == ["stairs down, 2 metres, 12 steps"]


def test_walking_away_and_back_reannounces_the_mark() -> None:
    p = policy()
    ds = [2.4, 1.9, 2.4, 2.3, 1.9]
    out = run(p, [(2.0 * i, (stair(d),)) for i, d in enumerate(ds)])
    assert [a.text for a in out] == ["stairs down, 2 metres, 12 steps",
                                     "stairs down, 2 metres, 12 steps",
                                     "stairs down, 2 metres, 12 steps"]
    assert [a.timestamp_ns // S for a in out] == [0, 2, 8]


def test_step_count_change_is_meaningful_but_rate_limited() -> None:
    p = policy()
    frames = [(0.0, (stair(3.5, n=8),)), (0.5, (stair(3.5, n=10),)),
              (1.0, (stair(3.5, n=10),)), (1.6, (stair(3.5, n=10),))]
    out = run(p, frames)
    assert [(a.timestamp_ns / S, a.text) for a in out] == [
        (0.0, "stairs down, 4 metres, 8 steps"), (1.6, "stairs down, 4 metres, 10 steps")]


def test_reminder_after_repeat_interval_only() -> None:
    p = policy(repeat_interval_s=5.0)
    frames = [(0.5 * i, (stair(3.6),)) for i in range(25)]
    out = run(p, frames)
    assert [a.timestamp_ns / S for a in out] == [0.0, 5.0, 10.0]
    out_min = run(policy(verbosity="minimal", repeat_interval_s=5.0), frames)
    assert len(out_min) == 1


def test_verbosity_and_units() -> None:
    s = (stair(2.0, bearing=-20.0),)
    assert run(policy(), [(0.0, s)])[0].text == "stairs down, 2 metres, 12 steps, slightly left"
    assert run(policy(verbosity="minimal"), [(0.0, s)])[0].text == "stairs down, 2 metres"
    assert (run(policy(units="imperial"), [(0.0, s)])[0].text
            == "stairs down, 7 feet, 12 steps, slightly left")
    assert run(policy(language="de"), [(0.0, s)])[0].text == (
        "Treppe abwärts, 2 Meter, 12 Stufen, leicht links")


def test_topic_switch_off_but_danger_still_said() -> None:
    ann = {t: True for t in ANNOUNCEMENT_TOPICS} | {"stairs": False}
    out = run(policy(announcements=ann), approach(4.4, 0.6))
    assert len(out) == 1 and out[0].priority == DANGER


def test_kerb() -> None:
    out = run(policy(), [(0.0, (stair(2.0, n=1),)), (3.0, (stair(0.9, n=1),))])
    assert [a.text for a in out] == ["kerb down, 2 metres", "kerb down, 1 metre"]
    assert {a.topic for a in out} == {"kerb"} and all(a.priority == ROUTINE for a in out)


def test_single_step_up_and_escalator_down() -> None:
    out = run(policy(), [(0.0, (stair(2.0, n=1, direction="up"),))])
    assert [(a.topic, a.text) for a in out] == [("kerb", "step up, 2 metres")]
    out = run(policy(), approach(3.4, 0.8, kind="escalator_down", direction="down"))
    assert out[0].text == "escalator going down, 3 metres" and out[0].topic == "escalator"
    assert out[-1].priority == DANGER and out[-1].interrupt
    assert out[-1].text.startswith("careful, escalator going down")


def test_a_flight_just_left_is_not_announced_again() -> None:
    p = policy(left_flight_guard_s=10.0)
    frames = [(1.0 * i, (stair(0.0, n=4, on=True, ahead=4 - i),)) for i in range(4)]
    # off the bottom: the stair model still reports the flight (now behind, 'up', 1 m away)
    frames += [(4.0 + 0.1 * i, (stair(1.0 + 0.05 * i, n=4, direction="up"),)) for i in range(30)]
    out = run(p, frames)
    assert [a.text for a in out] == ["3 steps left", "2 steps left", "last step",
                                     "end of stairs"]
    # after the guard it is news again (the walker turned round towards it)
    later = run(p, [(15.0, (stair(2.5, n=4, direction="up"),))])
    assert [a.text for a in later] == ["stairs up, 3 metres, 4 steps"]
    # the same for a down flight left at the top: no danger message for it
    p2 = policy()
    frames = [(1.0 * i, (stair(0.0, n=4, direction="up", on=True, ahead=2 - i),))
              for i in range(2)]
    frames += [(2.0 + 0.1 * i, (stair(0.8, n=4, direction="down"),)) for i in range(20)]
    assert all(a.priority != DANGER for a in run(p2, frames))


def test_on_stairs_steps_left_last_step_end() -> None:
    p = policy()
    frames = [(1.0 * i, (stair(0.0, n=8, on=True, ahead=8 - i),)) for i in range(8)]
    frames.append((9.0, ()))
    out = run(p, frames)
    assert [a.text for a in out] == ["5 steps left", "3 steps left", "2 steps left",
                                     "last step", "end of stairs"]
    assert out[3].priority == WARNING
    detailed = run(policy(verbosity="detailed"), frames)
    assert [a.text for a in detailed][:2] == ["8 steps left", "7 steps left"]
    minimal = run(policy(verbosity="minimal"), frames)
    assert [a.text for a in minimal] == ["last step", "end of stairs"]


def test_landing_then_next_flight() -> None:
    p = policy()
    frames = [(0.0, (stair(0.0, n=6, on=True, ahead=2),)),
              (1.0, (stair(0.0, n=6, on=True, ahead=1),)),
              (2.0, (stair(1.8, n=8, direction="up", sid=2, flight=1),))]
    out = run(p, frames)
    assert [a.text for a in out] == ["2 steps left", "last step",
                                     "landing, then stairs up, 8 steps"]
    # the next flight is not announced again right after
    more = run(p, [(2.5 + 0.5 * i, (stair(1.7, n=8, direction="up", sid=2),)) for i in range(4)])
    assert more == []


def test_depth_unreliable_needs_hold_and_repeats() -> None:
    p = policy(uncertainty_hold_s=0.5, repeat_interval_s=4.0)
    out = []
    for i in range(100):
        f = 0.1 if i >= 10 else 0.9
        out += p.decide(WorldState(int(0.1 * i * S), (), depth_valid_fraction=f))
    ts = [round(a.timestamp_ns / S, 1) for a in out]
    assert [a.text for a in out] == ["depth unreliable, slow down"] * 3
    assert ts == [1.5, 5.5, 9.5] and all(a.priority == WARNING for a in out)
    # a single bad frame is not said
    p2 = policy()
    assert p2.decide(WorldState(0, (), depth_valid_fraction=0.05)) == []
    assert p2.decide(WorldState(S // 10, (), depth_valid_fraction=0.9)) == []


def test_depth_unreliable_while_riding_an_escalator_only_when_the_steps_are_lost() -> None:
    """Riding an escalator the balustrades beside the walker give no stereo depth (26-31 % of
    the image valid on simulated escalator-up seed 7) while the steps ahead are measured:
    'depth unreliable, slow down' is said only below the riding limit (the camera covered),
    also while boarding (the escalator within the danger distance). The same depth with the
    escalator further ahead, or on a fixed flight, is said."""
    ride = stair(0.2, kind="escalator_up", direction="up", on=True, ahead=0)
    p = policy()
    out = []
    for i in range(100):
        out += p.decide(WorldState(int(0.1 * i * S), (ride,), depth_valid_fraction=0.28))
    assert not [a for a in out if "depth" in a.text], out
    out = []
    for i in range(100, 120):
        out += p.decide(WorldState(int(0.1 * i * S), (ride,), depth_valid_fraction=0.05))
    assert [a.text for a in out if "depth" in a.text] == ["depth unreliable, slow down"]
    p3 = policy()
    board = dataclasses.replace(ride, on_stairs=False, first_step_distance_m=0.4)
    for i in range(20):
        out = p3.decide(WorldState(int(0.1 * i * S), (board,), depth_valid_fraction=0.28))
        assert not [a for a in out if "depth" in a.text], out
    for s in (dataclasses.replace(ride, on_stairs=False, first_step_distance_m=3.0),
              stair(0.2, on=True, ahead=5)):
        p2 = policy()
        out = []
        for i in range(20):
            out += p2.decide(WorldState(int(0.1 * i * S), (s,), depth_valid_fraction=0.28))
        assert [a.text for a in out if "depth" in a.text] == ["depth unreliable, slow down"]


def test_paused_says_only_confirmations_and_resume_reannounces() -> None:
    p = policy()
    s = (stair(2.5),)
    out = p.decide(WorldState(0, s))
    assert len(out) == 1
    out = p.decide(WorldState(S, s, events=("paused",)))
    assert [(a.topic, a.text, a.interrupt) for a in out] == [(REPLY, "paused", True)]
    for i in range(2, 6):
        assert p.decide(WorldState(i * S, (stair(1.0),), depth_valid_fraction=0.0,
                                   events=("camera_lost",))) == []
    out = p.decide(WorldState(6 * S, (stair(1.2),), events=("status",)))
    assert [a.text for a in out] == ["paused, say resume to continue"]
    out = p.decide(WorldState(7 * S, (stair(1.2),), events=("resumed",)))
    assert [a.text for a in out] == ["careful, stairs down, 1 metre, 12 steps", "resumed"]


def test_replies_repeat_status_how_many() -> None:
    p = policy()
    assert p.decide(WorldState(0, (), events=("repeat",)))[0].text == "nothing said yet"
    p.decide(WorldState(S, (stair(2.5),)))
    out = p.decide(WorldState(2 * S, (stair(2.4),), events=("repeat", "how_many_steps")))
    assert [a.text for a in out] == ["stairs down, 3 metres, 12 steps", "12 steps"]
    assert all(a.topic == REPLY for a in out)
    out = p.decide(WorldState(3 * S, (stair(0.0, on=True, ahead=4),), events=("status",)))
    assert out[0].text == "on stairs down, 4 steps left"
    assert p.status((), 4 * S).text == "no stairs ahead"


def test_system_events() -> None:
    p = policy()
    out = p.decide(WorldState(0, (), events=("started", "mic_missing", "camera_lost")))
    assert [a.text for a in out] == ["camera lost, stop and wait", "assistant started",
                                     "microphone missing, voice commands off"]
    assert out[0].interrupt and out[0].priority == WARNING
    with pytest.raises(ValueError, match="unknown speech event"):
        p.decide(WorldState(S, (), events=("bogus",)))


def test_low_confidence_and_nan_distance_ignored() -> None:
    p = policy(min_confidence=0.5)
    assert p.decide(WorldState(0, (stair(2.0, conf=0.2), stair(float("nan"), sid=2)))) == []


def test_nearest_staircase_is_the_one_described() -> None:
    p = policy()
    out = p.decide(WorldState(0, (stair(5.0, sid=1, direction="up"), stair(2.4, sid=2))))
    assert [a.text for a in out] == ["stairs down, 2 metres, 12 steps"]


def test_timeline_format() -> None:
    out = run(policy(), approach(2.4, 1.4))
    text = fmt_timeline(out)
    assert text.splitlines()[0].split()[:3] == ["0.00", "s", "P2"]
    assert "careful, stairs down" in text.splitlines()[-1]
    assert fmt_timeline([]) == "(nothing said)"


def test_a_deep_single_drop_is_a_drop_not_a_kerb_nor_stairs() -> None:
    """A lone drop of 0.9 m (the top of a flight whose lower nosings are not separated yet, or
    a ledge: a gallery's end a storey above the lower level) must not be understated as "kerb
    down", nor called a flight that may not be there: it is a "drop", no step count, danger
    within reach; the stairs switch governs it. Once its nosings chain into a flight (same id)
    the flight is news and is said with its count."""
    deep = dataclasses.replace(stair(3.0, n=1), riser_m=0.93)
    out = run(policy(), [(0.0, (deep,))])
    assert [(a.topic, a.text) for a in out] == [("drop", "drop, 3 metres")]
    storey = dataclasses.replace(stair(3.0, n=1, bearing=-20.0), riser_m=3.3)
    assert [a.text for a in run(policy(), [(0.0, (storey,))])] == ["drop, 3 metres, slightly left"]
    kerb = dataclasses.replace(stair(3.0, n=1), riser_m=0.15)
    assert [a.text for a in run(policy(), [(0.0, (kerb,))])] == ["kerb down, 3 metres"]
    near = dataclasses.replace(stair(1.0, n=1), riser_m=0.93)
    out = run(policy(), [(0.0, (near,))])
    assert out[-1].priority == DANGER and out[-1].text == "careful, drop, 1 metre"
    # the stairs switch off: the routine drop message goes with it, the danger never does
    off = {t: t != "stairs" for t in ANNOUNCEMENT_TOPICS}
    assert run(policy(announcements=off), [(0.0, (deep,))]) == []
    assert run(policy(announcements=off), [(0.0, (near,))])[-1].priority == DANGER
    # the top of a flight: the drop first, then the flight when its nosings chain
    flight = dataclasses.replace(stair(2.6, n=5, complete=False), riser_m=0.18)
    out = run(policy(), [(0.0, (deep,)), (2.0, (flight,))])
    assert [a.text for a in out] == ["drop, 3 metres", "stairs down, 3 metres, at least 5 steps"]


def test_an_incomplete_count_is_said_as_a_lower_bound() -> None:
    """While the stair model has not seen the far end of a flight, its count is a lower bound:
    "at least 8 steps"; the countdown never says "last step" (a walker would step out expecting
    the floor); completing the count is news and is said once."""
    p = policy()
    out = run(p, [(0.0, (stair(3.5, n=8, direction="up", complete=False),)),
                  (1.0, (stair(3.4, n=8, direction="up", complete=False),)),
                  (20.0, (stair(3.3, n=12, direction="up", complete=True),)),
                  (21.0, (stair(3.2, n=12, direction="up", complete=True),))])
    assert [a.text for a in out] == ["stairs up, 4 metres, at least 8 steps",
                                     "stairs up, 3 metres, 12 steps"]
    q = policy()
    frames = [(1.0 * i, (stair(0.0, n=8, on=True, ahead=8 - i, complete=False),))
              for i in range(8)]
    texts = [a.text for a in run(q, frames)]
    assert "last step" not in texts
    assert texts[-1] == "at least 1 step left"
    assert "at least 5 steps left" in texts
    r = policy()
    r.decide(WorldState(0, (stair(2.5, n=6, complete=False),)))
    reply = r.decide(WorldState(S, (stair(2.4, n=6, complete=False),),
                                events=("how_many_steps",)))
    assert reply[0].text == "at least 6 steps"


def test_an_incomplete_count_growing_step_by_step_is_not_a_flood() -> None:
    """'at least 4' -> 5 -> 6 as the walker nears is one message per two steps of growth; a count
    falling back to incomplete at the same N is not news; a complete count that changes is."""
    p = policy(repeat_interval_s=60.0)
    seq = [(4, False), (5, False), (6, False), (6, True), (6, False), (7, True)]
    frames = [(3.0 * i, (stair(3.5, n=n, direction="up", complete=c),))
              for i, (n, c) in enumerate(seq)]
    assert [a.text for a in run(p, frames)] == [
        "stairs up, 4 metres, at least 4 steps", "stairs up, 4 metres, at least 6 steps",
        "stairs up, 4 metres, 6 steps", "stairs up, 4 metres, 7 steps"]


def test_an_escalator_danger_is_not_repeated_within_the_repeat_interval() -> None:
    """At an escalator's comb an odometry that follows the moving steps drifts the walker
    back from the entry and the entry with them, across the danger hysteresis (simulated
    escalator-up seed 15: "careful, escalator going up, 1 metre" 8 times in 5 s). An
    escalator's danger message is re-armed only after repeat_interval_s; a fixed flight's as
    before, on backing off."""
    th = SpeechThresholds()
    for kind, direction, want in (("escalator_up", "up", 2), ("fixed", "down", 8)):
        p = policy()
        said = []
        for i in range(16):  # 0.65 s per frame, 1.45 m / 1.85 m from the entry in turn
            d = 1.45 if i % 2 == 0 else 1.85
            s = stair(d, kind=kind, direction=direction)
            said += [a for a in p.decide(WorldState(int(0.65 * i * S), (s,)))
                     if a.priority == DANGER]
        assert len(said) == want, (kind, [a.text for a in said])
        if kind != "fixed":
            ts = [a.timestamp_ns / S for a in said]
            gaps = [b - a for a, b in zip(ts[:-1], ts[1:], strict=True)]
            assert all(g >= th.repeat_interval_s for g in gaps), gaps


def test_a_corrected_escalator_direction_is_said_at_once() -> None:
    """An escalator said to go down that is now reported going up (the escalator check revised
    a direction that rested on missing depth) is said again at once as a correction, at
    danger priority and interrupting, inside the rate and repeat intervals; the same
    escalator still going the way it was said is not repeated, and a fixed flight that
    becomes an escalator is no correction."""
    p = policy()
    frames = [(0.0, (stair(4.2, kind="escalator_down", direction="up"),)),
              (0.3, (stair(4.0, kind="escalator_down", direction="up"),)),
              (0.6, (stair(3.8, kind="escalator_up", direction="up"),)),
              (0.9, (stair(3.6, kind="escalator_up", direction="up"),))]
    out = run(p, frames)
    assert [a.text for a in out] == ["escalator going down, 4 metres",
                                     "correction: escalator going up, 4 metres"]
    fix = out[1]
    assert fix.priority == DANGER and fix.interrupt and fix.timestamp_ns == int(0.6 * S)
    # a correction within the danger distance also stands for the danger message
    p = policy()
    out = run(p, [(0.0, (stair(1.2, kind="escalator_down", direction="up"),)),
                  (0.2, (stair(1.1, kind="escalator_up", direction="up"),)),
                  (0.4, (stair(1.0, kind="escalator_up", direction="up"),))])
    assert [a.text for a in out] == ["careful, escalator going down, 1 metre",
                                     "correction: escalator going up, 1 metre"]
    # fixed stairs later recognised as an escalator: no "correction"
    out = run(policy(), [(0.0, (stair(4.2, kind="fixed", direction="up"),)),
                         (0.3, (stair(4.0, kind="escalator_up", direction="up"),))])
    assert not any(a.text.startswith("correction") for a in out)
    # German has the words too
    out = run(policy(language="de"), frames)
    assert out[-1].text.startswith("Korrektur: Rolltreppe aufwärts")
