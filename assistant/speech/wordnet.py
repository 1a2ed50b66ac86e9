"""A small whole-word neural classifier for the voice commands, with an explicit reject class.

The third opinion of the voice-command recogniser (:mod:`assistant.speech.commands`, next to the
grammar decoder and the template matcher of :mod:`assistant.speech.wordmatch`): a multi-layer
perceptron that maps the time-normalised cepstra of one isolated utterance to a posterior over
the eight commands and *reject* (anything else: other words, pieces of running speech, noise).

- **Input** (:func:`segment_features`): the utterance as the recogniser isolates it (Wiener
  filtered, :mod:`assistant.speech.denoise`; from 0.3 s before the detected onset to 50 ms after
  the offset), MFCCs with speech-gated CMN and deltas (:func:`assistant.speech.wordmatch.mfcc`),
  cut to the word -- the frames from the first to the last whose smoothed energy is within
  ``span_db`` of the loudest -- and resampled to a fixed number of time bins by averaging
  equal-length stretches of the word, plus the log duration of the word. Whole-word, fixed-size,
  time-normalised spectral patterns as the input of a perceptron for isolated words are those of
  Burr (1988), "Experiments on neural net recognition of spoken and written text", IEEE TASSP
  36(7); Lippmann (1989), "Review of neural networks for speech recognition", Neural
  Computation 1(1), reviews the approach (static pattern classifiers of whole words).
- **Network** (:class:`WordNet`): standardised input, ReLU hidden layers, softmax output. A
  softmax network trained by cross-entropy estimates the Bayes posteriors of the classes
  (Richard & Lippmann 1991, "Neural network classifiers estimate Bayesian a posteriori
  probabilities", Neural Computation 3(4), Sec. 2-3), so a threshold on the posterior of the
  winning command is a rejection rule, and the reject class -- trained on the non-command
  utterances that the same front end isolates -- is the "garbage" model of keyword spotting
  (Rose & Paul 1990, "A hidden Markov model based keyword recognition system", ICASSP, Sec. 2).
- **Training** (``benchmarks/train_command_classifier.py``): espeak-ng speech in voices, rates
  and pitches disjoint from the evaluation's, in street noise and babble of their own seeds,
  voices and sentences at several SNRs (multi-condition training, Hirsch & Pearce 2000, "The
  AURORA experimental framework", ISCA ITRW ASR2000, Sec. 4), fed through the recogniser's own
  front end; scikit-learn's ``MLPClassifier`` (Adam, L2 penalty). The weights are stored here as
  NPZ (no pickle) with a JSON card that records the command and the data that made them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistant.errors import RecognizerError
from assistant.speech import wordmatch

#: classes of the network's output, in order; the last is "not a command"
REJECT = "reject"
N_BINS = 16
SPAN_DB = 20.0
DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "models" / "command_wordnet.npz"


def word_span(energy_db: np.ndarray, span_db: float = SPAN_DB, smooth: int = 5
              ) -> tuple[int, int]:
    """First and last frame (inclusive) whose energy (dB, shape (T,)), smoothed over ``smooth``
    frames, is within ``span_db`` of the loudest."""
    e = np.asarray(energy_db, dtype=np.float64)
    if len(e) == 0:
        return 0, -1
    k = max(1, min(int(smooth), len(e)))
    es = np.convolve(e, np.ones(k) / k, mode="same")
    act = np.nonzero(es >= es.max() - span_db)[0]
    return int(act[0]), int(act[-1])


def time_bins(feat: np.ndarray, n_bins: int = N_BINS) -> np.ndarray:
    """``feat`` (T, D) averaged over ``n_bins`` equal stretches of its frames, shape
    (n_bins, D); a stretch shorter than one frame takes the frame it falls in (linear
    interpolation of the frame index)."""
    f = np.asarray(feat, dtype=np.float64)
    t = len(f)
    if t == 0:
        raise ValueError("time_bins: no frames")
    edges = np.linspace(0.0, t, n_bins + 1)
    out = np.empty((n_bins, f.shape[1]))
    for i in range(n_bins):
        a, b = int(np.floor(edges[i])), int(np.ceil(edges[i + 1]))
        b = max(b, a + 1)
        out[i] = f[a:min(b, t)].mean(axis=0)
    return out


def segment_features(query: np.ndarray, n_bins: int = N_BINS, span_db: float = SPAN_DB,
                     mfcc: np.ndarray | None = None) -> np.ndarray:
    """The network input for one isolated utterance, shape (n_bins * 26 + 1,), float32.

    ``query``: int16 or float samples at 16 kHz, already Wiener filtered (module docstring).
    ``mfcc``: ``wordmatch.mfcc(query)`` when the caller has it already (the recogniser's
    template match computes it for the same query).
    """
    x = np.asarray(query, dtype=np.float64).ravel()
    c = wordmatch.mfcc(x) if mfcc is None else mfcc
    e_db = 10.0 * np.log10(wordmatch.power_frames(x).sum(axis=1) + 1.0)
    i0, i1 = word_span(e_db[: len(c)], span_db)
    if i1 < i0:
        i0, i1 = 0, len(c) - 1
    word = c[i0: i1 + 1]
    dur = (i1 - i0 + 1) * wordmatch.HOP / wordmatch.SAMPLE_RATE
    return np.concatenate([time_bins(word, n_bins).ravel(), [np.log(dur)]]).astype(np.float32)


@dataclass
class WordNet:
    """An MLP (standardisation, ReLU hidden layers, softmax) over :func:`segment_features`.

    ``weights[i]`` has shape (n_in_i, n_out_i); ``classes`` names the outputs (the last is
    :data:`REJECT`); ``meta`` is the model card (command, data, validation figures).
    """

    mean: np.ndarray
    scale: np.ndarray
    weights: list[np.ndarray]
    biases: list[np.ndarray]
    classes: list[str]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.weights) != len(self.biases) or not self.weights:
            raise RecognizerError("WordNet: weights and biases do not match")
        if self.weights[-1].shape[1] != len(self.classes):
            raise RecognizerError(f"WordNet: {self.weights[-1].shape[1]} outputs for "
                                  f"{len(self.classes)} classes")
        if self.weights[0].shape[0] != len(self.mean):
            raise RecognizerError(f"WordNet: input size {self.weights[0].shape[0]} but "
                                  f"{len(self.mean)} feature means")

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """Posteriors (N, n_classes) for features (N, n_in) or (n_in,) (then shape (n_classes,))."""
        x = np.asarray(features, dtype=np.float64)
        one = x.ndim == 1
        h = (np.atleast_2d(x) - self.mean) / self.scale
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = np.maximum(h, 0.0)
        h = h - h.max(axis=1, keepdims=True)
        p = np.exp(h)
        p /= p.sum(axis=1, keepdims=True)
        return p[0] if one else p

    def posterior(self, query: np.ndarray, mfcc: np.ndarray | None = None) -> dict[str, float]:
        """Posterior per class of one isolated, Wiener-filtered utterance (``mfcc``: its
        ``wordmatch.mfcc``, if already computed)."""
        p = self.predict_proba(segment_features(query, mfcc=mfcc))
        return {c: float(v) for c, v in zip(self.classes, p, strict=True)}

    def save(self, path: str | Path) -> None:
        """Weights to ``path`` (NPZ) and the model card to ``path`` with suffix ``.json``."""
        p = Path(path)
        arrays: dict[str, np.ndarray] = {"mean": self.mean, "scale": self.scale,
                                         "classes": np.array(self.classes)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        np.savez_compressed(p, **arrays)
        p.with_suffix(".json").write_text(json.dumps(self.meta, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path = DEFAULT_MODEL) -> WordNet:
        p = Path(path)
        try:
            z = np.load(p, allow_pickle=False)
            n = sum(1 for k in z.files if k.startswith("w"))
            net = cls(np.asarray(z["mean"], dtype=np.float64),
                      np.asarray(z["scale"], dtype=np.float64),
                      [np.asarray(z[f"w{i}"], dtype=np.float64) for i in range(n)],
                      [np.asarray(z[f"b{i}"], dtype=np.float64) for i in range(n)],
                      [str(c) for c in z["classes"]])
        except FileNotFoundError as exc:
            raise RecognizerError(f"{p}: command classifier model not found; train it with "
                                  "`.venv/bin/python benchmarks/train_command_classifier.py`"
                                  ) from exc
        except (KeyError, ValueError, OSError) as exc:
            raise RecognizerError(f"{p}: not a command classifier model ({exc}); train it "
                                  "again with benchmarks/train_command_classifier.py") from exc
        card = p.with_suffix(".json")
        if card.exists():
            try:
                net.meta = json.loads(card.read_text())
            except json.JSONDecodeError as exc:
                raise RecognizerError(f"{card}: model card is not valid JSON ({exc})") from exc
        return net
