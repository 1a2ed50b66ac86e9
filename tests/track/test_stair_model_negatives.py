"""Stair model on the edges of things that are not staircases (session 4, issue 6).

Each case is a configuration of tracks that the model chained into a staircase on a real or
simulated negative; each test checks the rejection *and* that the genuine configuration the
rule was written for is still accepted.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from assistant.settings import StairModelThresholds
from assistant.track.line_map import LineTrack
from assistant.track.stair_model import fit_staircases
from assistant.types import LineSegment3D
from tests.track.test_stair_model import camera_pose, make_stair, perfect_tracks, track

TH = StairModelThresholds()


def _seg(p0, p1, kind: str) -> LineSegment3D:
    return LineSegment3D(np.asarray(p0, float), np.asarray(p1, float), kind,  # type: ignore[arg-type]
                         "world", 10)


def _rot(seg: LineSegment3D, deg: float) -> LineSegment3D:
    a = np.radians(deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    m = 0.5 * (np.asarray(seg.p0) + np.asarray(seg.p1))
    return dataclasses.replace(seg, p0=m + Rz @ (seg.p0 - m), p1=m + Rz @ (seg.p1 - m))


def test_two_noisy_nosings_off_by_more_than_do_stair_are_no_flight() -> None:
    # kit-negatives frame 62 (a tunnel): two tracks of 3 detections each, 4.7 m away, 13 deg
    # apart; the orientation gate widened by their orientation error chained them into
    # "stairs up, 2 steps". Two nosings alone keep Harms' Δo_stair.
    edges = make_stair(n=2, riser=0.12, tread=0.39, width=0.8, y0=4.5)
    tr = [track(LineSegment3D(e.p0, e.p1, e.kind, "world", 3), i, n=3)  # type: ignore[arg-type]
          for i, e in enumerate(edges)]
    k = next(i for i, e in enumerate(edges) if e.kind == "convex" and e.step == 1)
    tr[k] = dataclasses.replace(tr[k], segment=_rot(tr[k].segment, 13.0))
    assert fit_staircases(tr, camera_pose(0.0), TH, floor_z=0.0) == []
    # aligned, the same two nosings are a flight (the rule only removes the widening)
    aligned = [track(LineSegment3D(e.p0, e.p1, e.kind, "world", 3), i, n=3)  # type: ignore[arg-type]
               for i, e in enumerate(edges)]
    got = fit_staircases(aligned, camera_pose(0.0), TH, floor_z=0.0)
    assert [sc.n_steps for sc in got] == [2]
    # and with more nosings agreeing, a noisy far one 13 deg off still joins (f900f40)
    five = make_stair(n=5, riser=0.15, tread=0.35, y0=4.5)
    tr5 = perfect_tracks(five)
    k = next(i for i, e in enumerate(five) if e.kind == "convex" and e.step == 3)
    tr5[k] = track(_rot(tr5[k].segment, 13.0), tr5[k].id, n=4)
    assert [sc.n_steps for sc in fit_staircases(tr5, camera_pose(0.0), TH, floor_z=0.0)] == [5]


def _lone_nosing_with_trailing_foot(along_heading: bool) -> list[LineTrack]:
    """A nosing 0.2 m above the floor, its foot (concave) below it, and a concave corner at
    its height 0.55 m beyond: a "flight" of one nosing and a second riser's foot. Along the
    heading: kit-negatives frame 45, a cardboard pile beside a sidewalk with a wall base
    behind it."""
    if along_heading:  # edges run along +y, 1.2 m to the left of the walker, 4-5 m ahead
        nos = _seg((-1.15, 4.0, 0.2), (-1.15, 4.9, 0.2), "convex")
        foot = _seg((-1.13, 4.0, 0.0), (-1.13, 4.9, 0.0), "concave")
        far = _seg((-1.7, 4.0, 0.2), (-1.7, 4.9, 0.2), "concave")
    else:  # the same across the heading, 4 m ahead
        nos = _seg((-0.45, 4.0, 0.2), (0.45, 4.0, 0.2), "convex")
        foot = _seg((-0.45, 3.98, 0.0), (0.45, 3.98, 0.0), "concave")
        far = _seg((-0.45, 4.55, 0.2), (0.45, 4.55, 0.2), "concave")
    return [track(s, i, n=17) for i, s in enumerate((nos, foot, far))]


def test_lone_nosing_along_the_heading_is_no_flight() -> None:
    along = fit_staircases(_lone_nosing_with_trailing_foot(True), camera_pose(0.0), TH,
                           floor_z=0.0)
    assert along == []
    # across the heading it is the foot of a flight whose second nosing is unseen
    across = fit_staircases(_lone_nosing_with_trailing_foot(False), camera_pose(0.0), TH,
                            floor_z=0.0)
    assert [(sc.direction, sc.n_steps) for sc in across] == [("up", 2)]


def _on_last_steps_of_a_flight_down(drop_z: float, drop_h: float) -> list:
    """A flight down of 5 (riser 0.17, tread 0.29, top nosing at y = 0, z = 0; lower floor at
    z = -0.85), the walker on the tread of its 4th nosing (z = -0.51), and a drop edge 4 m
    ahead at height ``drop_z`` whose far side the drop detector measured ``drop_h`` below."""
    edges = make_stair(n=5, riser=0.17, tread=0.29, width=1.2, y0=0.0, direction="down")
    tr = perfect_tracks(edges)
    seg = _seg((-0.6, 5.0, drop_z), (0.6, 5.0, drop_z), "drop")
    drop = dataclasses.replace(track(seg, 99, n=20), drop_height_m=drop_h, n_drop_heights=20)
    return tr + [drop]


def test_edge_beyond_a_flight_is_tested_against_the_floor_at_its_end() -> None:
    # mixed-walk seed 1 at 28 s: from the last steps of a flight down, a bench seat 0.48 m
    # above the lower floor passed the lone-drop test against the step the walker stands on
    # (0.14 m below the seat edge) and was said as "stairs down, 4 metres"
    T = camera_pose(1.0, z=-0.51 + 1.75)
    bench = _on_last_steps_of_a_flight_down(-0.85 + 0.48, 0.48)
    got = fit_staircases(bench, T, TH, floor_z=-0.51)
    assert [sc.n_steps for sc in got] == [5] and got[0].on_stairs
    old = dataclasses.replace(TH, floor_beyond_flight=False)
    assert sorted(sc.n_steps for sc in fit_staircases(bench, T, old, floor_z=-0.51)) == [1, 5]
    # a kerb down at the lower floor beyond the flight is a step the walker will meet
    kerb = _on_last_steps_of_a_flight_down(-0.85, 0.15)
    got = fit_staircases(kerb, T, TH, floor_z=-0.51)
    assert sorted(sc.n_steps for sc in got) == [1, 5]
    lone = next(sc for sc in got if sc.n_steps == 1)
    assert lone.direction == "down" and lone.riser_m == 0.15


def test_a_floor_line_below_the_first_riser_does_not_split_the_flight() -> None:
    # mixed-walk seed 1, flight #9 (6 steps): a long edge 0.24 m below the first nosing and a
    # tread in front of it was the start of the best chain ending at the second nosing; the
    # third could not extend that chain, the dynamic programme dropped the link, and the
    # flight was said as two ("landing, then stairs up")
    edges = make_stair(n=5, riser=0.133, tread=0.366, width=1.5, y0=3.0)
    tr = perfect_tracks(edges)
    line = _seg((-3.3, 2.615, 0.133 - 0.23), (3.5, 2.615, 0.133 - 0.23), "convex")
    tr.append(track(line, 50, n=200))
    got = fit_staircases(tr, camera_pose(0.0), TH, floor_z=0.0)
    assert [sc.n_steps for sc in got] == [5], [sc.n_steps for sc in got]
    assert got[0].riser_m == pytest.approx(0.133, abs=1e-6)
    off = dataclasses.replace(TH, chain_trim=False)
    assert [sc.n_steps for sc in fit_staircases(tr, camera_pose(0.0), off, floor_z=0.0)] != [5]
