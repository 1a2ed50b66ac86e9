"""Line map: the width ends of a track (session 4, issue 6: the width was biased high)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from assistant.settings import LineMapThresholds, StairModelThresholds
from assistant.track.line_map import LineMap, width_ends
from assistant.track.stair_model import fit_staircases
from tests.track.test_line_map import _cam_seg
from tests.track.test_stair_model import CAM, camera_pose, make_stair, perfect_tracks

TH = LineMapThresholds()


def _observe_edge(lm: LineMap, n: int, overshoot_every: int, seed: int = 0):
    """One edge from x = -1 to +1, 3 m ahead, detected ``n`` times: each end N(0, 2 cm) about
    the true end and short by |N(0, 3 cm)| (the detector's ends); every ``overshoot_every``-th
    detection runs on 0.25 m past the +x end (a wall's foot, a side face seen obliquely)."""
    rng = np.random.default_rng(seed)
    T = camera_pose(0.0)
    tracks = []
    for f in range(n):
        lo = -1.0 + abs(rng.normal(0, 0.03)) + rng.normal(0, 0.02)
        hi = 1.0 - abs(rng.normal(0, 0.03)) + rng.normal(0, 0.02)
        if overshoot_every and f % overshoot_every == 0:
            hi = 1.25
        tracks = lm.update([_cam_seg(T, (lo, 3.0, 0.17), (hi, 3.0, 0.17))], T, f)
    assert len(tracks) == 1
    return tracks[0]


def test_width_ends_are_a_quantile_not_the_union_extreme() -> None:
    t = _observe_edge(LineMap(TH, CAM), 60, overshoot_every=15)
    seg_hi = max(float(t.segment.p0[0]), float(t.segment.p1[0]))
    assert seg_hi > 1.2  # the union's 2nd most extreme end: one of the overshoots
    w = sorted(float(p[0]) for p in width_ends(t))
    assert w[0] == pytest.approx(-1.0, abs=0.03) and w[1] == pytest.approx(1.0, abs=0.03)
    # width_quantile 0 gives the extent's ends (the session-3 width)
    t0 = _observe_edge(LineMap(dataclasses.replace(TH, width_quantile=0.0), CAM), 60, 15)
    assert sorted(float(p[0]) for p in width_ends(t0)) == pytest.approx(
        sorted([float(t0.segment.p0[0]), float(t0.segment.p1[0])]))


def test_union_of_many_noisy_ends_is_biased_out_and_the_quantile_is_not() -> None:
    # no overshoot at all: with 60 detections the union's 2nd extreme still lies about two
    # standard deviations beyond the true end; the 0.75 quantile does not
    for seed in range(4):
        t = _observe_edge(LineMap(TH, CAM), 60, overshoot_every=0, seed=seed)
        ext = float(t.segment.length_m)
        e0, e1 = width_ends(t)
        w = float(np.linalg.norm(e1 - e0))
        assert ext - 2.0 > 0.03  # +3.8 to +6.4 cm over these seeds
        assert abs(w - 2.0) < 0.02  # -0.4 to -1.8 cm


def test_flight_width_uses_the_width_ends() -> None:
    edges = make_stair(n=4, riser=0.17, tread=0.29, width=1.2, y0=3.0)
    tr = perfect_tracks(edges)
    out = fit_staircases(tr, camera_pose(0.0), StairModelThresholds())
    assert out[0].width_m == pytest.approx(1.2, abs=1e-6)
    # every track overlong by 0.2 m on one side (the union's bias) but its width ends exact
    long = []
    for t in tr:
        p0, p1 = np.asarray(t.segment.p0), np.asarray(t.segment.p1)
        u = (p1 - p0) / np.linalg.norm(p1 - p0)
        seg = dataclasses.replace(t.segment, p1=p1 + 0.2 * u)
        long.append(dataclasses.replace(t, segment=seg, width_trim_m=(0.0, 0.2)))
    out = fit_staircases(long, camera_pose(0.0), StairModelThresholds())
    assert out[0].width_m == pytest.approx(1.2, abs=1e-6)
