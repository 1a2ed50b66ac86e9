"""Causal temporal filter of the stair classifier's per-frame class probabilities.

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired" (ICME Workshops 2016) classify every frame's candidate on its own (Sec. 3.4: one RBF
SVM decision per depth profile). The assistant sees a *stream*: consecutive frames look at the
same scene, and the class of what lies ahead (up stairs, down stairs, not stairs) changes only
when the walker turns or reaches something new. This module combines the frames with the
standard recursive Bayes (HMM forward) filter over the class (Rabiner, "A tutorial on hidden
Markov models and selected applications in speech recognition", Proc. IEEE 77(2), 1989,
Sec. III-A, eqs. 19-20, the forward variable normalised at every frame):

    prediction   p(c_t = k | z_1..t-1) = sum_j A_jk(dt) p(c_t-1 = j | z_1..t-1)
    update       p(c_t = k | z_1..t)  ∝  p(z_t | c_t = k) p(c_t = k | z_1..t-1)

with a *sticky* transition matrix: the class stays with probability ``1 - h(dt)`` and switches
to each other class with ``h(dt) / (K - 1)``, where ``h(dt) = 1 - exp(-rate * dt)`` for a
constant switching rate (a continuous-time Markov chain; a long gap with no candidate relaxes
the belief towards uniform). The frame likelihood ``p(z_t | c)`` is the classifier's calibrated
posterior divided by the class prior it was trained for (the "scaled likelihood" of hybrid
HMM recognisers, Bourlard and Morgan 1994, Sec. 7.3); the SVM is trained with balanced class
weights, so that prior is uniform and the posterior itself is used. The calibration (a softmax
temperature over the one-vs-rest decision values, fitted on out-of-fold decisions) is part of
the model, :meth:`assistant.detect.classifier.StairClassifier.predict_proba`.

The switching rate bounds how long a confident opposite belief takes to give way: after
a long stretch in class ``j``, the prior of a new class ``k`` is about ``h / (K - 1)``, so with
frames whose likelihood ratio is ``r`` the posterior turns after about
``log((1 - h) (K - 1) / h) / log(r)`` frames (:func:`switch_frames`). The default rate, 0.77 per
second (``h = 0.05`` per frame at 15 fps), was fixed before any filtered figure was measured:
two to three confident frames (0.13-0.2 s at 15 fps) turn a settled belief.

State is explicit (:class:`RecognitionFilter` holds the belief and the last time, filterpy
style); :func:`forward_filter` runs the same recursion over a whole array for evaluation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from assistant.settings import RecognitionFilterThresholds
from assistant.types import StairCandidate

#: Smallest likelihood a frame may give a class (keeps one overconfident frame from zeroing it).
MIN_LIKELIHOOD = 1e-6


def switch_probability(rate_per_s: float, dt_s: float) -> float:
    """Probability ``h = 1 - exp(-rate * dt)`` that the class changes within ``dt_s`` seconds."""
    return float(-math.expm1(-max(rate_per_s, 0.0) * max(dt_s, 0.0)))


def transition_matrix(n_classes: int, switch_prob: float) -> np.ndarray:
    """Sticky (n, n) transition matrix: ``1 - h`` on the diagonal, ``h / (n - 1)`` elsewhere.

    Rows are the previous class, columns the next one; every row sums to 1.
    """
    h = float(np.clip(switch_prob, 0.0, 1.0))
    a = np.full((n_classes, n_classes), h / max(n_classes - 1, 1))
    np.fill_diagonal(a, 1.0 - h)
    return a


def switch_frames(switch_prob: float, likelihood_ratio: float, n_classes: int = 3) -> float:
    """Frames of constant likelihood ratio ``r`` (new class / old) after which a settled belief
    in the old class turns: ``log((1 - h) (n - 1) / h) / log(r)`` (``inf`` for ``r <= 1``)."""
    if likelihood_ratio <= 1.0 or switch_prob <= 0.0:
        return math.inf
    return math.log((1.0 - switch_prob) * (n_classes - 1) / switch_prob) / math.log(
        likelihood_ratio)


def filter_step(belief: np.ndarray, likelihood: np.ndarray | None,
                switch_prob: float) -> np.ndarray:
    """One prediction + update of the forward recursion (Rabiner 1989, eqs. 19-20).

    Parameters
    ----------
    belief : ndarray (K,)
        Posterior over the classes after the previous frame (sums to 1).
    likelihood : ndarray (K,) or None
        This frame's likelihood of each class (any positive scale); None = no observation
        (prediction only).
    switch_prob : float
        ``h`` of :func:`transition_matrix` for the time since the previous frame.

    Returns
    -------
    ndarray (K,)
        The new posterior.
    """
    b = np.asarray(belief, dtype=np.float64)
    k = b.size
    h = float(np.clip(switch_prob, 0.0, 1.0))
    # A^T b for the sticky matrix without forming it: (1 - h) b + h / (K-1) (1 - b)
    prior = (1.0 - h) * b + (h / max(k - 1, 1)) * (1.0 - b)
    if likelihood is None:
        return prior / prior.sum()
    lik = np.maximum(np.asarray(likelihood, dtype=np.float64), MIN_LIKELIHOOD)
    post = prior * lik
    s = post.sum()
    if not np.isfinite(s) or s <= 0.0:
        return prior / prior.sum()
    return post / s


def forward_filter(probs: np.ndarray, switch_prob: float,
                   initial: np.ndarray | None = None) -> np.ndarray:
    """Filtered posteriors (T, K) of a sequence of per-frame class posteriors ``probs`` (T, K),
    frames equally spaced with switch probability ``switch_prob`` between neighbours; the
    belief starts at ``initial`` (default uniform) before the first frame. Causal: row t uses
    frames 0..t only."""
    p = np.asarray(probs, dtype=np.float64)
    t_n, k = p.shape
    b = (np.full(k, 1.0 / k) if initial is None
         else np.asarray(initial, dtype=np.float64) / np.sum(initial))
    out = np.empty_like(p)
    for t in range(t_n):
        b = filter_step(b, p[t], switch_prob if t > 0 else 0.0)
        out[t] = b
    return out


@dataclass(frozen=True)
class FilteredRecognition:
    """The filter's verdict after one frame: the most probable class, its posterior, and the
    whole posterior (in the order of ``labels``)."""

    label: str
    score: float
    posterior: tuple[float, ...]
    labels: tuple[str, ...]


class RecognitionFilter:
    """Recursive Bayes filter over the stair class of the candidate stream (see module doc).

    Parameters
    ----------
    th : RecognitionFilterThresholds
        ``switch_rate_per_s`` (the class switching rate) and ``reset_after_s`` (a gap with no
        observation this long restarts from the uniform belief).
    labels : tuple of str
        Class names, in the order of the probability vectors given to :meth:`update`.

    Attributes
    ----------
    belief : ndarray (K,)
        The current posterior (uniform before the first observation).
    last_ns : int or None
        Timestamp of the last update.
    """

    def __init__(self, th: RecognitionFilterThresholds | None = None,
                 labels: tuple[str, ...] = ("up", "down", "none")) -> None:
        self.th = th if th is not None else RecognitionFilterThresholds()
        self.labels = tuple(labels)
        self.belief = np.full(len(self.labels), 1.0 / len(self.labels))
        self.last_ns: int | None = None

    def reset(self) -> None:
        """Forget everything: uniform belief, no last time."""
        self.belief = np.full(len(self.labels), 1.0 / len(self.labels))
        self.last_ns = None

    def update(self, probs: np.ndarray | None, timestamp_ns: int) -> FilteredRecognition | None:
        """Advance the belief to ``timestamp_ns`` and fold in this frame's class posterior.

        Parameters
        ----------
        probs : ndarray (K,) or None
            The calibrated class posterior of this frame's candidate, in ``labels`` order;
            None when the frame has no classified candidate (prediction only).
        timestamp_ns : int
            Frame time. A time earlier than the last update (a replay restarted) resets.

        Returns
        -------
        FilteredRecognition or None
            None when there is no observation on this frame (the belief is still advanced).
        """
        ts = int(timestamp_ns)
        if self.last_ns is not None and (ts < self.last_ns or (
                ts - self.last_ns) * 1e-9 > self.th.reset_after_s):
            self.reset()
        dt = 0.0 if self.last_ns is None else (ts - self.last_ns) * 1e-9
        h = switch_probability(self.th.switch_rate_per_s, dt)
        if probs is None:
            if self.last_ns is not None:
                self.belief = filter_step(self.belief, None, h)
                self.last_ns = ts
            return None
        p = np.asarray(probs, dtype=np.float64)
        if p.shape != self.belief.shape or not np.all(np.isfinite(p)):
            raise ValueError(f"class posterior {p.tolist()} does not match labels "
                             f"{self.labels} (finite, one value per class)")
        self.belief = filter_step(self.belief, p, h)
        self.last_ns = ts
        k = int(np.argmax(self.belief))
        return FilteredRecognition(self.labels[k], float(self.belief[k]),
                                   tuple(float(v) for v in self.belief), self.labels)

    def verdict(self, recognition: dict | None, candidates: Sequence[StairCandidate],
                timestamp_ns: int) -> dict | None:
        """The stair model's recognition verdict with the SVM class filtered over the stream.

        ``recognition`` is this frame's unfiltered verdict (``pipeline.recognition_from``:
        a moving escalator region wins, else the best-scoring labelled candidate). The filter
        is fed the posterior (``class_probs``) of the best-scoring classified candidate, or
        nothing on a frame without one. A verdict from the escalator check (``moving`` True)
        is returned unchanged: seen motion outranks the class. Otherwise the verdict's
        ``label`` / ``score`` become the filter's, and ``label_frame`` / ``score_frame`` keep
        this frame's own; a frame with no candidate gives None, as before.
        """
        with_probs = [c for c in candidates if c.class_probs is not None]
        best = max(with_probs, key=lambda c: c.score) if with_probs else None
        got = self.update(None if best is None else np.asarray(best.class_probs),
                          timestamp_ns)
        if recognition is None or recognition.get("moving") is True or got is None:
            return recognition
        out = dict(recognition)
        out["label_frame"], out["score_frame"] = recognition.get("label"), recognition.get(
            "score")
        out["label"], out["score"] = got.label, got.score
        return out
