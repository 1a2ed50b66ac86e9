"""Escalator context: a recognised escalator's footprint keeps its kind and id."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.settings import EscalatorContextThresholds, SpeechThresholds, UserSettings
from assistant.speech.policy import SpeechPolicy, WorldState
from assistant.track.escalator_context import EscalatorContext
from assistant.types import Staircase

S = 1_000_000_000


def stairs(sid: int, kind: str = "fixed", direction: str = "down", y: float = 5.0,
           x: float = 0.0, axis=(0.0, 1.0, 0.0), walker_y: float = 0.0, n: int = 6,
           on_stairs: bool = False, steps_ahead: int = 0) -> Staircase:
    """A staircase whose first step is at (x, y) in the world, seen from (0, walker_y)."""
    return Staircase(id=sid, steps=(), direction=direction, kind=kind,  # type: ignore[arg-type]
                     first_step_distance_m=float(np.hypot(x, y - walker_y)), bearing_deg=0.0,
                     approach_deg=0.0, steps_ahead=steps_ahead, confidence=0.8, width_m=1.0,
                     first_step_world=np.array([x, y, 0.0]), axis_world=np.array(axis),
                     on_stairs=on_stairs)


def pose(y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (0.0, y, 1.7)
    return T


def test_a_fixed_staircase_inside_a_recognised_escalator_becomes_it() -> None:
    ctx = EscalatorContext()
    out = ctx.update([stairs(3, "escalator_down")], pose(0.0), 0)
    assert [(s.id, s.kind) for s in out] == [(3, "escalator_down")]
    # the walker boards: a new track forms a new "fixed" staircase 2 m further in
    out = ctx.update([stairs(9, "fixed", y=7.0)], pose(1.0), 2 * S)
    assert [(s.id, s.kind) for s in out] == [(3, "escalator_down")]
    assert out[0].recognition and out[0].recognition["escalator_context"]


def test_other_direction_and_outside_are_never_absorbed() -> None:
    """A down flight beside or beyond an up escalator is reported as what it is."""
    ctx = EscalatorContext()
    ctx.update([stairs(3, "escalator_up", direction="up")], pose(0.0), 0)
    out = ctx.update([stairs(7, direction="down", y=6.0),           # inside, other way
                      stairs(8, direction="up", y=5.0, x=3.0),       # beside, same way
                      stairs(10, direction="up", y=5.0 + 14.0 + 2.0),  # beyond its end
                      stairs(11, direction="up", y=6.0, axis=(1.0, 0.0, 0.0))],  # across it
                     pose(0.0), S)
    assert sorted((s.id, s.kind) for s in out) == [(7, "fixed"), (8, "fixed"), (10, "fixed"),
                                                   (11, "fixed")]


def test_riding_marks_on_stairs_and_the_policy_stays_quiet() -> None:
    ctx = EscalatorContext()
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said: list[str] = []
    walker = np.concatenate([np.linspace(0.0, 3.4, 18), np.linspace(3.5, 9.0, 30)])
    for k, wy in enumerate(walker):
        t = k * S // 3
        # the stair model: first the escalator, then (boarding, riding) fresh fixed tracks of
        # the moving steps with no escalator evidence yet, some with a step countdown
        if wy < 3.0:
            model = [stairs(3, "escalator_down", walker_y=wy)]
        else:
            model = [stairs(20 + k % 4, "fixed", y=wy + 0.6, walker_y=wy, on_stairs=k % 2 == 0,
                            steps_ahead=5 if k % 2 == 0 else 0)]
        out = ctx.update(model, pose(wy), t)
        said += [a.text for a in pol.decide(WorldState(t, out))]
        if wy > 5.0:
            assert all(s.on_stairs and s.kind == "escalator_down" for s in out)
    assert any("escalator going down" in x for x in said)
    assert not any("stairs" in x or "steps left" in x or "last step" in x for x in said), said
    assert sum("careful" in x for x in said) == 1, said


def test_forgotten_after_hold() -> None:
    th = EscalatorContextThresholds(hold_s=5.0)
    ctx = EscalatorContext(th)
    ctx.update([stairs(3, "escalator_down")], pose(0.0), 0)
    out = ctx.update([stairs(9, y=6.0)], pose(0.0), 6 * S)
    assert [(s.id, s.kind) for s in out] == [(9, "fixed")]
    assert ctx.memos == []


def test_the_stair_model_changing_its_mind_is_believed() -> None:
    ctx = EscalatorContext()
    ctx.update([stairs(3, "escalator_down")], pose(0.0), 0)
    out = ctx.update([stairs(3, "escalator_up", direction="up")], pose(0.0), S)
    assert [s.kind for s in out] == ["escalator_up"]
    assert "escalator_up" in [m.kind for m in ctx.memos]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 12), st.sampled_from(["fixed", "escalator_down"]),
                          st.floats(0.0, 25.0), st.floats(-4.0, 4.0)), max_size=6))
def test_one_staircase_per_id_and_never_a_changed_direction(items) -> None:
    ctx = EscalatorContext()
    ctx.update([stairs(99, "escalator_down")], pose(0.0), 0)
    model = [stairs(i, k, y=y, x=x) for i, k, y, x in items]
    ids = [s.id for s in model]
    model = [s for j, s in enumerate(model) if s.id not in ids[:j]]  # the model's ids are unique
    out = ctx.update(model, pose(0.0), S)
    assert len({s.id for s in out}) == len(out)
    assert all(s.direction == "down" for s in out)
    assert len(out) <= len(model)
    # every input staircase either survives with its own id or was merged into an escalator
    kept = {s.id for s in out}
    memo_ids = {m.id for m in ctx.memos}
    assert all(s.id in kept or kept & memo_ids for s in model)


@pytest.mark.parametrize("bad", [None, np.array([0.0, 0.0, 0.0])])
def test_missing_geometry_is_passed_through(bad) -> None:
    ctx = EscalatorContext()
    s = stairs(4, "escalator_down")
    s = Staircase(**{**s.__dict__, "axis_world": bad})
    assert ctx.update([s], pose(0.0), 0) == (s,)


def test_the_policy_never_counts_down_an_escalator() -> None:
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said = []
    for k, n in enumerate((5, 3, 2, 1, 0)):
        s = stairs(3, "escalator_up", direction="up", on_stairs=n > 0, steps_ahead=n)
        said += [a.text for a in pol.decide(WorldState(k * 2 * S, (s,)))]
    assert not any("left" in x or "last step" in x or "end of stairs" in x for x in said), said


def test_escalator_distance_is_to_its_entry_not_the_moving_edge() -> None:
    ctx = EscalatorContext()
    ctx.update([stairs(3, "escalator_down", y=5.0)], pose(0.0), 0)
    # the moving steps: the nearest edge now is 0.4 m further in (one step has left)
    out = ctx.update([stairs(3, "escalator_down", y=5.4)], pose(1.0), S)
    assert out[0].first_step_distance_m == pytest.approx(4.0)
    out = ctx.update([stairs(3, "escalator_down", y=4.9)], pose(1.0), 2 * S)
    assert out[0].first_step_distance_m == pytest.approx(3.9)
    np.testing.assert_allclose(ctx.memos[0].entry_world[:2], [0.0, 4.9])
    # an absorbed fixed staircase nearer still does not move the entry
    out = ctx.update([stairs(8, "fixed", y=4.0)], pose(1.0), 3 * S)
    assert out[0].id == 3 and out[0].first_step_distance_m == pytest.approx(3.9)


def test_a_changed_count_repeats_only_what_says_a_count() -> None:
    """An escalator's (or kerb's) description has no step count: a count change must not make
    the policy say the same words again."""
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said = []
    for k, n in enumerate((6, 8, 7, 9)):
        s = dataclasses.replace(stairs(3, "escalator_down", y=4.5), steps=(None,) * n)
        said += [a.text for a in pol.decide(WorldState(k * 2 * S, (s,)))]
    assert len(said) == 1 and said[0].startswith("escalator going down"), said


def test_a_contradictory_escalator_is_not_remembered() -> None:
    """An 'up escalator' whose steps go down from the walker (seen on a fixed flight the walker
    was descending) must not turn the next down staircase into an escalator."""
    ctx = EscalatorContext()
    out = ctx.update([stairs(1, "escalator_up", direction="down")], pose(0.0), 0)
    assert (out[0].kind, out[0].direction) == ("fixed", "down") and ctx.memos == []
    assert out[0].recognition["escalator_contradicted"] == "escalator_up"
    out = ctx.update([stairs(5, "fixed", direction="down", y=6.0)], pose(0.0), S)
    assert [(s.id, s.kind) for s in out] == [(5, "fixed")]


@pytest.mark.parametrize(("kind", "direction", "n", "expected"),
                         [("escalator_up", "down", 1, "kerb down"),
                          ("escalator_down", "up", 6, "stairs up")])
def test_a_contradictory_escalator_is_said_as_its_geometry(kind: str, direction: str, n: int,
                                                           expected: str) -> None:
    """Mixed-walk seed 1, 107.4 s: the escalator tracker saw a kerb's drop edge 'moving up' and
    the stair model called the kerb down an up escalator; it was said as 'careful, escalator
    going up, 1 metre'. Outside any remembered escalator the geometry's direction is said."""
    ctx = EscalatorContext()
    policy = SpeechPolicy(UserSettings(), SpeechThresholds())
    s = dataclasses.replace(stairs(17, kind, direction=direction, y=1.0), steps=(None,) * n)
    out = ctx.update([s], pose(0.0), 0)
    said = [a.text for a in policy.decide(WorldState(0, out))]
    assert any(expected in x for x in said), said
    assert not any("escalator" in x for x in said), said


def test_the_footprint_starts_before_the_nearest_entry_seen() -> None:
    """An escalator first recognised on a step edge 1.3 m in: as the walker nears, its entry
    comes nearer; a staircase found 0.4 m before that entry (1.7 m before the first edge) is the
    same escalator, keeps its id, and its danger message is not said twice (mixed-walk seed 1)."""
    ctx = EscalatorContext()
    policy = SpeechPolicy(UserSettings(), SpeechThresholds())
    said = []
    ctx.update([stairs(5, "escalator_up", direction="up", y=5.0)], pose(2.9), 0)
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=3.7)], pose(2.3), S)
    said += policy.decide(WorldState(S, out))
    out = ctx.update([stairs(8, "escalator_up", direction="up", y=3.3)], pose(2.4), 2 * S)
    assert [s.id for s in out] == [5]
    said += policy.decide(WorldState(2 * S, out))
    assert sum(a.priority == 0 for a in said) == 1


def test_a_contradictory_kind_inside_a_remembered_escalator_is_that_escalator() -> None:
    """Riding an up escalator, the stair model once called its moving steps (going up from the
    walker) an 'escalator down': inside the up escalator's footprint that doubtful kind is the
    remembered escalator, and no false 'careful, escalator going down' is said."""
    ctx = EscalatorContext()
    policy = SpeechPolicy(UserSettings(), SpeechThresholds())
    ctx.update([stairs(5, "escalator_up", direction="up", y=5.0)], pose(0.0), 0)
    out = ctx.update([stairs(10, "escalator_down", direction="up", y=5.5)], pose(4.6), S)
    assert [(s.id, s.kind) for s in out] == [(5, "escalator_up")]
    said = policy.decide(WorldState(S, out))
    assert not any("going down" in a.text for a in said)


def test_a_rider_the_odometry_sees_standing_still_hears_no_ahead_reminders() -> None:
    """Riding, the odometry sees the walker standing half a metre before the entry (the moving
    steps fill the view; mixed-walk seed 1, 56.7 s and 64.7 s): once they reached the entry
    they have boarded, and 'escalator going up, half a metre' is not said again as a reminder
    while the stair model keeps reporting the steps ahead."""
    ctx = EscalatorContext()
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said: list[tuple[float, str]] = []
    t = 0
    # approach: first recognised on a step edge 1.3 m in (y = 6.3), the entry seen at 5.0
    for wy in np.linspace(0.0, 4.5, 28):
        y = 6.3 if wy < 2.0 else 5.0
        out = ctx.update([stairs(5, "escalator_up", direction="up", y=y, walker_y=wy)],
                         pose(wy), t)
        said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    boarded_at = t / S
    # riding for 30 s: the pose stays at 4.5, the steps are seen moving 0.5-0.9 m ahead
    for k in range(90):
        y = 5.0 + 0.1 * (k % 5)
        out = ctx.update([stairs(5 if k % 3 else 11, "escalator_up", direction="up", y=y,
                                 walker_y=4.5)], pose(4.5), t)
        assert all(s.on_stairs and s.steps_ahead == 0 for s in out), out
        said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    assert any("escalator going up" in x for _, x in said), said
    assert not [x for ts, x in said if ts > boarded_at + 1.0], said
    # stepping back off the comb ends the ride: the escalator is ahead again
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0, walker_y=3.0)],
                     pose(3.0), t)
    assert not any(s.on_stairs for s in out)


def test_an_escalator_first_recognised_at_the_walkers_feet_is_not_taken_as_boarded() -> None:
    """Recognised only 0.7 m before the entry (within board_m), the escalator is still announced
    as ahead (with its danger message), not silenced as a ride."""
    ctx = EscalatorContext()
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    out = ctx.update([stairs(5, "escalator_down", y=5.0, walker_y=4.3)], pose(4.3), 0)
    assert not any(s.on_stairs for s in out)
    said = [a.text for a in pol.decide(WorldState(0, out))]
    assert any("careful" in x and "escalator going down" in x for x in said), said


def test_a_ride_ends_after_ride_max_s() -> None:
    th = EscalatorContextThresholds(ride_max_s=10.0)
    ctx = EscalatorContext(th)
    ctx.update([stairs(5, "escalator_up", direction="up", y=5.0)], pose(0.0), 0)
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0)], pose(4.5), S)
    assert out[0].on_stairs
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0)], pose(4.5), 12 * S)
    assert not out[0].on_stairs


def pose_z(y: float, z: float) -> np.ndarray:
    T = pose(y)
    T[2, 3] = z
    return T


def test_a_walker_waiting_at_the_entry_is_not_taken_as_riding() -> None:
    """A walker who stops 0.75 m before an up escalator's entry (within board_m, before the
    comb plate: the flat steps beyond the comb run >= 0.8 m) and waits there 30 s has not
    boarded: the escalator stays ahead, the danger message is said once and the reminders keep
    to the policy's limits (one per repeat_interval_s, never two within min_gap_s)."""
    ctx = EscalatorContext()
    th = SpeechThresholds()
    pol = SpeechPolicy(UserSettings(), th)
    said: list[tuple[float, int, str]] = []
    t = 0
    for wy in np.linspace(0.0, 4.25, 26):  # the entry (the first riser) at y = 5.0
        out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0, walker_y=wy)],
                         pose(wy), t)
        said += [(t / S, a.priority, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    arrived = t / S
    for k in range(90):  # waiting: the steps come out of the comb and move away (the
        # escalator check sees them moving on most frames)
        y = 5.0 + 0.1 * (k % 5)
        s = dataclasses.replace(stairs(5, "escalator_up", direction="up", y=y, walker_y=4.25),
                                recognition={"moving": k % 4 != 3, "motion": "away"})
        out = ctx.update([s], pose(4.25), t)
        assert out and not any(s.on_stairs for s in out), out
        said += [(t / S, a.priority, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    assert sum("careful, escalator going up" in x for _, _, x in said) == 1, said
    waiting = [(ts, x) for ts, _, x in said if ts > arrived]
    assert waiting and all("escalator going up" in x for _, x in waiting), said
    n_max = int(30.0 / th.repeat_interval_s) + 1
    assert 2 <= len(waiting) <= n_max, waiting
    gaps = np.diff([ts for ts, _ in waiting])
    assert np.all(gaps >= th.repeat_interval_s - 1e-6), waiting


def test_boarding_rides_on_evidence_carried_or_on_the_steps() -> None:
    """From the same place 0.75 m before the entry the walker boards: an odometry that follows
    the ride sees them carried up (height +0.1 m) and forward; they ride (the escalator on
    the stairs, nothing said of it as ahead) until they walk off its far end. A walker the
    odometry places on the moving steps (within on_steps_m of the entry) rides too, even
    seen standing still there."""
    ctx = EscalatorContext()
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said: list[tuple[float, str]] = []
    t = 0
    for wy in np.linspace(0.0, 4.25, 26):
        out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0, walker_y=wy)],
                         pose(wy), t)
        said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0, walker_y=4.25)],
                     pose(4.25), t)
    assert not any(s.on_stairs for s in out)  # at the entry, not yet riding
    # carried: the odometry rises 0.09 m per frame pair (0.27 m/s) but moves along only
    # 0.02 m (it partly takes the moving steps for the static scene)
    riding_from = None
    for k in range(1, 40):
        t += S // 3
        wy, z = 4.25 + 0.02 * k, 1.7 + 0.09 * k
        out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0 + 0.1 * (k % 4),
                                 walker_y=wy)], pose_z(wy, z), t)
        if riding_from is None and all(s.on_stairs for s in out):
            riding_from = k
        said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
    assert riding_from == 2, riding_from  # 0.18 m up: carried (0.09 m is not yet evidence)
    assert all(s.on_stairs and s.steps_ahead == 0 for s in out)
    assert not [x for ts, x in said if ts > t / S - 12.0], said
    # walked off the far end (length_m beyond the first step): the ride is over
    out = ctx.update([stairs(5, "escalator_up", direction="up", y=5.0, walker_y=20.0)],
                     pose_z(20.0, 5.0), t + S)
    assert not any(s.on_stairs for s in out)
    # on the steps: 0.5 m before the entry, seen standing still there
    ctx2 = EscalatorContext()
    ctx2.update([stairs(5, "escalator_down", y=5.0)], pose(0.0), 0)
    out = ctx2.update([stairs(5, "escalator_down", y=5.0, walker_y=4.5)], pose(4.5), S)
    assert out[0].on_stairs
    # carried the wrong way (rising 0.2 m at a down escalator) is no evidence (a rise of
    # level_change_m off the floor would be: the odometry following the steps)
    ctx3 = EscalatorContext()
    ctx3.update([stairs(5, "escalator_down", y=5.0)], pose(0.0), 0)
    ctx3.update([stairs(5, "escalator_down", y=5.0, walker_y=4.25)], pose(4.25), S)
    out = ctx3.update([stairs(5, "escalator_down", y=5.0, walker_y=4.25)],
                      pose_z(4.25, 1.9), 2 * S)
    assert not out[0].on_stairs
    out = ctx3.update([stairs(5, "escalator_down", y=5.0, walker_y=4.25)],
                      pose_z(4.25, 1.55), 3 * S)
    assert out[0].on_stairs


def test_a_kerb_beside_a_down_escalator_is_said_as_a_drop() -> None:
    """Escalator-down seed 1: beside the down escalator the gallery ends 2.5 m past its entry,
    2 m off its axis, a storey above the lower level behind a glass rail; the drop detector
    measured 0.10 m there and "kerb down, 3 metres, slightly left" was said once the walker
    boarded. Beside a remembered down escalator, at its entry's level, across its axis, such a
    step is the upper floor's edge: a drop (no danger message while the walker rides the
    escalator: it is behind the balustrade). Elsewhere a kerb stays a kerb."""
    def kerb(sid: int, x: float, y: float, walker_y: float, z: float = 0.0) -> Staircase:
        s = stairs(sid, "fixed", "down", y=y, x=x, walker_y=walker_y, n=1)
        return dataclasses.replace(s, steps=(None,), riser_m=0.10,  # type: ignore[arg-type]
                                   bearing_deg=float(np.degrees(np.arctan2(x, y - walker_y))),
                                   first_step_world=np.array([x, y, z]))

    ctx = EscalatorContext()
    pol = SpeechPolicy(UserSettings(), SpeechThresholds())
    said: list[str] = []
    t = 0
    for wy in np.linspace(0.0, 4.5, 28):  # approach, board (within on_steps_m)
        out = ctx.update([stairs(1, "escalator_down", y=5.0, walker_y=wy)], pose(wy), t)
        said += [a.text for a in pol.decide(WorldState(t, out))]
        t += S // 3
    assert all(s.on_stairs for s in out)
    rode: list[tuple[int, str]] = []
    for k in range(12):  # riding; the gallery's end at (-2.0, 7.5) comes nearer
        wy = 4.5 + 0.35 * k
        out = ctx.update([stairs(1, "escalator_down", y=5.0, walker_y=wy),
                          kerb(8, -2.0, 7.5, wy)], pose(wy), t)
        k8 = next(s for s in out if s.id == 8)
        assert k8.recognition["beside_escalator"] == 1
        assert k8.recognition["beside_ridden_escalator"]
        rode += [(a.priority, a.text) for a in pol.decide(WorldState(t, out))]
        t += S // 3
    assert rode and rode[0][1] == "drop, 4 metres, slightly left", rode
    assert not any("kerb" in x for _, x in rode) and all(p > 0 for p, _ in rode), rode
    # not beside it: too far off its axis, at another level, or before its entry -- a kerb
    for far in (kerb(9, -6.0, 7.5, 4.5), kerb(9, -2.0, 7.5, 4.5, z=-3.0),
                kerb(9, -2.0, 3.5, 4.5)):
        o = ctx.update([stairs(1, "escalator_down", y=5.0, walker_y=4.5), far], pose(4.5), t)
        assert "beside_escalator" not in (next(s for s in o if s.id == 9).recognition or {})
    fresh = SpeechPolicy(UserSettings(), SpeechThresholds())
    assert [a.text for a in fresh.decide(WorldState(0, (kerb(9, -2.0, 7.5, 4.5),)))] == [
        "kerb down, 4 metres, slightly left"]
    # beside an up escalator nothing changes
    ctx2 = EscalatorContext()
    ctx2.update([stairs(1, "escalator_up", direction="up", y=5.0)], pose(0.0), 0)
    o = ctx2.update([stairs(1, "escalator_up", direction="up", y=5.0, walker_y=3.0),
                     kerb(8, -2.0, 7.5, 3.0)], pose(3.0), S)
    assert "beside_escalator" not in (next(s for s in o if s.id == 8).recognition or {})


def test_a_rider_the_odometry_freezes_before_the_entry_rides_when_the_steps_stand_still() -> None:
    """Escalator-up seed 1: the odometry took the moving steps for the static scene and froze
    0.97 m before the entry while the walker stepped on (outside board_m), then held for the
    whole ride, and 'escalator going up, 1 metre' was said again 8 s later. The steps, moving
    while the walker approached, then stand still relative to them (the escalator check finds
    no motion): after frozen_s they ride. A walker standing at the same place while the steps
    keep moving does not."""
    def seen(k: int, moving: bool | None) -> Staircase:
        s = stairs(5, "escalator_up", direction="up", y=5.0, walker_y=4.03)
        return dataclasses.replace(s, recognition=None if moving is None else {"moving": moving})

    th = EscalatorContextThresholds()
    for still in (True, False):
        ctx = EscalatorContext()
        pol = SpeechPolicy(UserSettings(), SpeechThresholds())
        said: list[tuple[float, str]] = []
        t = 0
        for wy in np.linspace(0.0, 4.03, 25):
            out = ctx.update([dataclasses.replace(
                stairs(5, "escalator_up", direction="up", y=5.0, walker_y=wy),
                recognition={"moving": True})], pose(wy), t)
            said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
            t += S // 3
        rode_at = None
        for k in range(60):  # 20 s at 0.97 m before the entry
            out = ctx.update([seen(k, None if still else True)], pose(4.03), t)
            if rode_at is None and all(s.on_stairs for s in out):
                rode_at = k / 3
            said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
            t += S // 3
        if still:
            assert rode_at is not None and th.frozen_s <= rode_at <= th.frozen_s + 0.4, rode_at
            assert not [x for ts, x in said if ts > 8.3 + th.frozen_s + 1.0], said
        else:
            assert rode_at is None
            assert [x for ts, x in said if ts > 8.3 + th.frozen_s + 1.0], said


def test_a_walker_the_odometry_carries_off_the_level_floor_then_holds_rides() -> None:
    """Escalator-up seed 7: over the last metre to the comb the odometry took the moving steps
    for the static scene and followed them, sinking 0.9 m (and drifting back) at the steps'
    vertical speed, then froze for the ride 1 m before the entry it had mapped, with the steps
    still seen moving (neither on the steps nor carried up, nor frozen): 'escalator going up,
    1 metre' was said again 8 s into the ride. Off the level floor by level_change_m within
    before_m of the entry, then held still for still_s, they ride; stepping back while still
    off it (the odometry's drift) does not end the ride. A walker waiting at the comb whose
    odometry follows the steps passing under them keeps drifting down and back (simulated
    escalator-up seed 15, 4 m in 14 s): never riding, the reminders go on. A walker who waits
    on the level does not ride either, and a change of level far before the entry (a ramp)
    is no evidence."""
    th = EscalatorContextThresholds()

    def moving(wy: float) -> Staircase:
        return dataclasses.replace(stairs(5, "escalator_up", direction="up", y=5.0,
                                          walker_y=wy), recognition={"moving": True})

    for case in ("sink_then_hold", "drift", "level"):
        ctx = EscalatorContext()
        pol = SpeechPolicy(UserSettings(), SpeechThresholds())
        said: list[tuple[float, str]] = []
        t = 0
        for wy in np.linspace(0.0, 3.9, 24):  # stops 1.1 m before the entry
            out = ctx.update([moving(wy)], pose(wy), t)
            said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
            t += S // 3
        rode_at = None
        for k in range(60):  # 20 s; sinking at 0.27 m/s (3 s, or all along), drifting back
            n = min(k, 10) if case == "sink_then_hold" else (k if case == "drift" else 0)
            z, wy = 1.7 - 0.09 * n, 3.9 - 0.03 * n
            out = ctx.update([moving(wy)], pose_z(wy, z), t)
            if rode_at is None and out[0].on_stairs:
                rode_at = k
            if rode_at is not None:
                assert out[0].on_stairs, k  # the drift back does not end the ride
            said += [(t / S, a.text) for a in pol.decide(WorldState(t, out))]
            t += S // 3
        if case == "sink_then_hold":
            assert rode_at is not None and 10 + 3 * th.still_s <= rode_at <= 10 + 3 * th.still_s + 2
            assert not [x for ts, x in said if ts > 8.0 + 6.0], said
        else:
            assert rode_at is None, (case, rode_at)
            assert [x for ts, x in said if ts > 8.0 + 6.0], said
    # a change of level far before the entry (a ramp down to it) is no evidence
    ctx = EscalatorContext()
    ctx.update([moving(0.0)], pose(0.0), 0)
    out = ctx.update([moving(1.0)], pose_z(1.0, 1.2), S)
    assert not out[0].on_stairs
