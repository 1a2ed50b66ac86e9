"""The escalator check's sequential test (Wald's SPRT on eq. 4, Munoz et al. 2016 Sec. 3.2), its
noise level from the static corners, and the measurement of a region from the frame its class
comes (session 9, issue 5)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from assistant.detect.escalator import motion_test, sprt_test, static_sigma_px
from assistant.settings import EscalatorThresholds
from assistant.track.escalator_tracker import EscalatorTracker
from tests.detect.test_escalator import CAM, candidate, frame

TH = EscalatorThresholds()
SPRT = dict(mu1_px_s=TH.sprt_rate_px_s, sigma0_px_s=TH.sprt_sigma0_px_s,
            threshold=TH.sprt_threshold, clip=TH.sprt_clip, min_pairs=TH.sprt_min_pairs)


def test_sprt_decides_a_running_escalator_after_its_minimum_pairs_with_its_sign() -> None:
    noise = np.full(10, 2.5)
    for sign in (-1.0, 1.0):
        rates = sign * np.array([30.0, 34.0, 28.0, 31.0, 35.0, 29.0, 33.0, 30.0, 32.0, 31.0])
        first = next(n for n in range(1, 11)
                     if sprt_test(rates[:n], noise[:n], **SPRT).decision != 0)
        assert first == TH.sprt_min_pairs
        assert sprt_test(rates, noise, **SPRT).decision == int(sign)
        # fewer pairs than the minimum never decide, however strong
        assert sprt_test(rates[:TH.sprt_min_pairs - 1], noise[:TH.sprt_min_pairs - 1],
                         **SPRT).decision == 0


def test_sprt_rarely_calls_fixed_steps_whose_noise_the_static_corners_measure() -> None:
    rng = np.random.default_rng(0)
    calls = 0
    for _ in range(400):
        sigma = rng.uniform(1.5, 4.0)
        rates = rng.normal(0.0, sigma, 15)
        calls += sprt_test(rates, np.full(15, sigma), **SPRT).decision != 0
    assert calls <= 2  # alpha = exp(-threshold) per test, about 0.1 %


def test_sprt_slow_steps_need_more_pairs_than_fast_ones() -> None:
    noise = np.full(15, 3.0)
    rng = np.random.default_rng(1)

    def first(rate: float) -> int:
        r = rate + rng.normal(0.0, 3.0, 15)
        return next((n for n in range(1, 16) if sprt_test(r[:n], noise[:n], **SPRT).decision),
                    99)

    assert first(-40.0) < first(-10.0) < 99


def test_sprt_one_klt_slip_or_rates_that_scatter_do_not_decide() -> None:
    noise = np.full(6, 2.0)
    slip = np.array([0.5, -1.0, 300.0, 0.2, -0.5, 1.0])  # one slip by a step period
    assert sprt_test(slip, noise, **SPRT).decision == 0
    # a region on a depth edge: rates of tens of px/s of either sign (their scatter is the
    # noise level, not the static corners')
    edge = np.array([65.0, 41.0, -93.0, -72.0, 33.0, 67.0, 99.0])
    assert sprt_test(edge, np.full(7, 1.3), **SPRT).decision == 0


def test_sprt_restarts_so_motion_after_a_long_still_stretch_is_found_soon() -> None:
    still = np.zeros(12)
    moving = np.full(4, -30.0)
    r = np.r_[still, moving]
    q = np.full(r.size, 2.0)
    st = sprt_test(r, q, **SPRT)
    assert st.decision == -1 and st.n_down == 4 and st.llr_up == 0.0


def test_static_sigma_is_the_robust_scatter_of_the_vertical_residuals() -> None:
    rng = np.random.default_rng(2)
    pred = rng.uniform(0, 400, (200, 2))
    res = np.c_[rng.normal(0, 5.0, 200), rng.normal(0, 0.8, 200)]
    res[:10, 1] += 50.0  # a few mis-tracked corners do not count
    assert static_sigma_px(pred, pred + res) == pytest.approx(0.8, rel=0.2)
    # rolled 90 degrees, gravity-vertical is the image's horizontal
    assert static_sigma_px(pred, pred + res, roll_rad=math.pi / 2) == pytest.approx(5.0, rel=0.2)
    few = static_sigma_px(pred[:3], pred[:3] + 1.0)
    assert math.isnan(few)


def _start_late(th: EscalatorThresholds, start: int = 5, n: int = 12) -> list:
    """Steps scrolling up the image at 30 px/s; the candidate appears only at frame ``start``."""
    tr = EscalatorTracker(th, CAM)
    out = []
    for k in range(n):
        t = k / 15
        cands = [candidate("up")] if k >= start else []
        out.append(tr.update(frame(-30.0 * t), cands, int(t * 1e9)))
    return out


def test_a_region_is_measured_from_the_frame_its_class_comes() -> None:
    on = _start_late(dataclasses.replace(TH, measure_onset=True))
    off = _start_late(dataclasses.replace(TH, measure_onset=False))
    assert on[5][0].n_pairs == 1 and off[5][0].n_pairs == 0
    first_on = next(k for k, st in enumerate(on) if st and st[0].moving)
    first_off = next(k for k, st in enumerate(off) if st and st[0].moving)
    assert first_on == first_off - 1
    assert on[first_on][0].direction == "up"


def test_tracker_with_the_sprt_calls_the_escalator_sooner_and_fixed_steps_never() -> None:
    th = dataclasses.replace(TH, measure_onset=True, motion_sprt=True)
    run = _start_late(th)
    first = next(k for k, st in enumerate(run) if st and st[0].moving)
    assert first == 5 + th.sprt_min_pairs - 1 and run[first][0].direction == "up"
    tr = EscalatorTracker(th, CAM)
    for k in range(20):
        st = tr.update(frame(0.0, ego=(2.0 * math.sin(k), 0.0)), [candidate("up")],
                       int(k / 15 * 1e9))
        assert not st[0].moving


def _flight_with_rates(rates_px_s: list[float], walker_mps: float):
    """A region inclined like an up flight with the given eq. 4 rates (one per frame pair)."""
    from collections import deque

    from assistant.track.escalator_tracker import RegionTrack

    tr = EscalatorTracker(TH, CAM, 15.0)
    t = RegionTrack(0, (200, 100, 300, 150), 0)
    dt = int(1e9 / 15)
    t.slopes = deque((k * dt, 0.6, "up") for k in range(len(rates_px_s)))
    t.rates = deque((k * dt, r, math.nan, 0.0, 0.0, 0.0, walker_mps, math.nan)
                    for k, r in enumerate(rates_px_s))
    return tr, t


def test_a_walking_walker_needs_the_stronger_t_statistic_of_min_t_walking() -> None:
    # mean -7.7 px/s with t -3.9: above min_t, below min_t_walking
    rates = [2.0, -15.0, -4.0, -12.0, -1.0, -16.0, -6.0, -13.0, -3.0, -9.0]
    mt = motion_test(np.array(rates))
    assert TH.min_t < abs(mt.t) < TH.min_t_walking
    assert abs(mt.rate_px_s) > TH.motion_threshold_px_s and mt.agree >= TH.sign_consistency
    tr, t = _flight_with_rates(rates, walker_mps=0.1)
    standing = tr._state(t, None)
    tr, t = _flight_with_rates(rates, walker_mps=1.2)
    walking = tr._state(t, None)
    assert standing.moving and standing.direction == "up"
    assert not walking.moving
    # a strong rate is called moving while walking too
    tr, t = _flight_with_rates([r - 20.0 for r in rates], walker_mps=1.2)
    assert tr._state(t, None).moving


def test_the_eq4_threshold_grows_with_the_walkers_speed() -> None:
    # a steady 5 px/s (t large): moving for a standing walker, not for one walking at 1.2 m/s
    rates = [-5.0, -5.4, -4.8, -5.2, -5.1, -4.9, -5.3, -5.0]
    assert TH.motion_threshold_px_s < 5.0 < TH.motion_walker_px_s * 1.2
    tr, t = _flight_with_rates(rates, walker_mps=0.2)
    assert tr._state(t, None).moving
    tr, t = _flight_with_rates(rates, walker_mps=1.2)
    assert not tr._state(t, None).moving
    # an escalator's steps at 12 px/s are called moving while walking
    tr, t = _flight_with_rates([r * 2.4 for r in rates], walker_mps=1.2)
    assert tr._state(t, None).moving
