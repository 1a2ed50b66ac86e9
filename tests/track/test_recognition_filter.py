"""Temporal filter of the classifier's class posteriors (recursive Bayes / HMM forward
recursion, Rabiner 1989 eqs. 19-20): the recursion against a brute-force HMM forward pass, the
stickiness and its switching latency, time gaps, and the pipeline-facing verdict."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assistant.settings import RecognitionFilterThresholds
from assistant.track.recognition_filter import (
    RecognitionFilter,
    filter_step,
    forward_filter,
    switch_frames,
    switch_probability,
    transition_matrix,
)
from assistant.types import StairCandidate


def test_transition_matrix_is_sticky_and_stochastic() -> None:
    a = transition_matrix(3, 0.06)
    assert np.allclose(a.sum(axis=1), 1.0)
    assert np.allclose(np.diag(a), 0.94) and np.allclose(a[0, 1], 0.03)


def test_forward_filter_matches_the_normalised_hmm_forward_pass() -> None:
    rng = np.random.default_rng(3)
    p = rng.dirichlet(np.ones(3), size=25)
    h = 0.1
    a = transition_matrix(3, h)
    alpha = np.full(3, 1 / 3) * p[0]
    ref = [alpha / alpha.sum()]
    for t in range(1, len(p)):
        alpha = (alpha @ a) * p[t]  # unnormalised forward variable, Rabiner eq. 20
        ref.append(alpha / alpha.sum())
    assert np.allclose(forward_filter(p, h), np.array(ref), atol=1e-12)


def test_isolated_wrong_frames_are_outvoted_and_a_real_change_is_followed() -> None:
    up, down = np.array([0.8, 0.1, 0.1]), np.array([0.1, 0.8, 0.1])
    seq = [up] * 10 + [down] + [up] * 5 + [down] * 6
    lab = np.argmax(forward_filter(np.array(seq), 0.05), axis=1)
    assert lab[10] == 0  # one wrong frame does not flip the belief
    # the change at frame 16 is followed within the predicted latency (ratio 8, h = 0.05)
    n = math.ceil(switch_frames(0.05, 8.0))
    assert n <= 3 and lab[16 + n - 1] == 1 and (lab[16 + n:] == 1).all()


def test_switch_probability_grows_with_the_gap() -> None:
    assert switch_probability(0.77, 0.0) == 0.0
    assert abs(switch_probability(0.77, 1 / 15) - 0.05) < 1e-3
    assert switch_probability(0.77, 10.0) > 0.99
    assert math.isinf(switch_frames(0.05, 1.0))


def test_no_observation_relaxes_towards_uniform() -> None:
    b = np.array([0.98, 0.01, 0.01])
    b2 = filter_step(b, None, 0.5)
    assert b2[0] < b[0] and abs(b2.sum() - 1) < 1e-12


def _cand(probs: tuple[float, float, float], label: str) -> StairCandidate:
    return StairCandidate(np.zeros((2, 4)), (0.0, 0.0, 0.0, 1.0), (0, 0, 1, 1), np.ones(4),
                          label=label, score=max(probs), class_probs=probs)


def test_stateful_filter_gaps_resets_and_bad_input() -> None:
    f = RecognitionFilter(RecognitionFilterThresholds(switch_rate_per_s=0.77, reset_after_s=2.0))
    dt = int(1e9 / 15)
    for i in range(8):
        r = f.update(np.array([0.1, 0.8, 0.1]), i * dt)
    assert r is not None and r.label == "down" and r.score > 0.95
    assert f.update(None, 8 * dt) is None and f.belief[1] < r.score  # predicted only
    r = f.update(np.array([0.7, 0.2, 0.1]), 9 * dt)
    assert r is not None and r.label == "down"  # one frame does not overturn it
    # after a long gap the belief starts afresh: one frame decides
    r = f.update(np.array([0.7, 0.2, 0.1]), 9 * dt + int(3e9))
    assert r is not None and r.label == "up"
    # time going backwards (a replay restarted) resets too
    r = f.update(np.array([0.1, 0.1, 0.8]), 0)
    assert r is not None and r.label == "none"
    with pytest.raises(ValueError, match="does not match"):
        f.update(np.array([0.5, 0.5]), dt)


def test_verdict_filters_the_svm_class_and_keeps_seen_motion() -> None:
    f = RecognitionFilter()
    dt = int(1e9 / 15)
    up = _cand((0.8, 0.1, 0.1), "up")
    for i in range(6):
        v = f.verdict({"label": "up", "score": 0.8}, [up], i * dt)
    noisy = _cand((0.2, 0.7, 0.1), "down")
    v = f.verdict({"label": "down", "score": 0.7}, [noisy, _cand((0.3, 0.3, 0.4), "none")],
                  6 * dt)
    assert v is not None and v["label"] == "up" and v["label_frame"] == "down"
    moving = {"label": "none", "score": 0.5, "moving": True, "motion": "up"}
    assert f.verdict(moving, [up], 7 * dt) is moving
    assert f.verdict(None, [], 8 * dt) is None
