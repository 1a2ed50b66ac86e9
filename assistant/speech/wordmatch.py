"""Isolated command words by template matching: MFCCs and subsequence dynamic time warping.

The second opinion of the voice-command recogniser (:mod:`assistant.speech.commands`). Each
command has several spoken *templates* (recordings of the word: the built-in ones are espeak-ng
voices, :func:`assistant.speech.commands.espeak_templates`; any recordings can be stored with
:meth:`TemplateMatcher.save`); an utterance is the command whose templates it matches best.

- **Features** (:func:`mfcc`): 25 ms Hamming frames every 10 ms, pre-emphasis 0.97, power
  spectrum, 26 triangular mel filters 100-7000 Hz, log, DCT-II to 13 cepstra, cepstral mean
  subtraction over the utterance, plus deltas (regression over +-2 frames) -- the front end of
  Davis & Mermelstein (1980), "Comparison of parametric representations for monosyllabic word
  recognition", IEEE TASSP 28(4), Sec. II-III; deltas as in Furui (1986), IEEE TASSP 34(1).
- **Noise**: the recogniser hands in audio already Wiener-filtered
  (:mod:`assistant.speech.denoise`); the templates are made in the same noises and filtered the
  same way (multi-condition templates, :func:`assistant.speech.commands.espeak_templates`).
- **Matching** (:func:`subsequence_dtw`): the template may start and end anywhere in the
  utterance (which carries padding and background speech around the word) -- subsequence DTW
  with the symmetric step pattern, Müller (2007), "Information Retrieval for Music and Motion",
  Sec. 4.4 (Eq. 4.18-4.19), cost normalised by the template length; the symmetric local
  constraint of Sakoe & Chiba (1978), IEEE TASSP 26(1), Sec. III.
- **Decision** (:meth:`TemplateMatcher.match`): k-nearest templates per command (Rabiner,
  Levinson, Rosenberg & Wilpon 1979, "Speaker-independent recognition of isolated words using
  clustering techniques", IEEE TASSP 27(4), Sec. IV: several templates per word, the word
  of the smallest average distance of its K best), and the margin to the second-best command
  as the confidence used for rejection.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
from scipy.fft import dct

from assistant.errors import RecognizerError

SAMPLE_RATE = 16000
FRAME = 400  # 25 ms
HOP = 160  # 10 ms
NFFT = 512
N_MEL = 26
N_CEP = 13


def _mel(f: np.ndarray) -> np.ndarray:
    return 2595.0 * np.log10(1.0 + f / 700.0)


def mel_filterbank(sr: int = SAMPLE_RATE, n_fft: int = NFFT, n_mel: int = N_MEL,
                   lo_hz: float = 100.0, hi_hz: float = 7000.0) -> np.ndarray:
    """Triangular mel filters, shape (n_mel, n_fft // 2 + 1)."""
    edges_mel = np.linspace(_mel(np.array(lo_hz)), _mel(np.array(hi_hz)), n_mel + 2)
    edges_hz = 700.0 * (10.0 ** (edges_mel / 2595.0) - 1.0)
    f = np.fft.rfftfreq(n_fft, 1.0 / sr)
    fb = np.zeros((n_mel, len(f)))
    for i in range(n_mel):
        a, b, c = edges_hz[i], edges_hz[i + 1], edges_hz[i + 2]
        up = (f - a) / (b - a)
        down = (c - f) / (c - b)
        fb[i] = np.clip(np.minimum(up, down), 0.0, None)
    return fb


_FB = mel_filterbank()
_WIN = np.hamming(FRAME)


def power_frames(pcm: np.ndarray) -> np.ndarray:
    """Power spectra of 25 ms frames every 10 ms after pre-emphasis, shape (T, NFFT/2+1).

    ``pcm``: int16 or float samples at 16 kHz (at least one frame; shorter input is padded).
    """
    x = np.asarray(pcm, dtype=np.float64).ravel()
    x = np.concatenate([x[:1], x[1:] - 0.97 * x[:-1]]) if len(x) else x
    if len(x) < FRAME:
        x = np.pad(x, (0, FRAME - len(x)))
    n = 1 + (len(x) - FRAME) // HOP
    idx = np.arange(FRAME)[None, :] + HOP * np.arange(n)[:, None]
    spec = np.fft.rfft(x[idx] * _WIN, NFFT)
    return (spec.real ** 2 + spec.imag ** 2)


def deltas(c: np.ndarray, width: int = 2) -> np.ndarray:
    """Regression deltas over +-``width`` frames (Furui 1986), same shape as ``c`` (T, D)."""
    t = len(c)
    pad = np.pad(c, ((width, width), (0, 0)), mode="edge")
    num = sum(k * (pad[width + k: width + k + t] - pad[width - k: width - k + t])
              for k in range(1, width + 1))
    return num / (2.0 * sum(k * k for k in range(1, width + 1)))


def mfcc(pcm: np.ndarray, cmn_range_db: float = 25.0) -> np.ndarray:
    """Mean-normalised MFCCs (c0..c12, c0 the log-energy term) and their deltas, shape (T, 26),
    float32, for int16 or float samples at 16 kHz.

    The cepstral mean is taken over the frames within ``cmn_range_db`` of the loudest frame
    only (speech-gated CMN), so that the silence or noise before a word -- a query carries a
    few hundred ms of it, a template none -- does not shift the mean.
    """
    p = power_frames(pcm)
    logmel = np.log(p @ _FB.T + 1e-3)
    c = dct(logmel, type=2, norm="ortho", axis=1)[:, :N_CEP]
    e_db = 10.0 * np.log10(p.sum(axis=1) + 1.0)
    active = e_db >= e_db.max() - cmn_range_db
    c = c - c[active].mean(axis=0, keepdims=True)
    return np.hstack([c, deltas(c)]).astype(np.float32)


@numba.njit(cache=True)
def _sdtw(a: np.ndarray, b: np.ndarray, slack: int) -> float:
    """Subsequence DTW cost of template ``a`` (n, d) inside query ``b`` (m, d), symmetric
    steps (diagonal weight 2), normalised by n + (path length in b)."""
    n, m = a.shape[0], b.shape[0]
    inf = 1e30
    D = np.full((n + 1, m + 1), inf)
    L = np.zeros((n + 1, m + 1))
    for j in range(min(m, slack) + 1):
        D[0, j] = 0.0  # free start within the first `slack` query frames
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d = 0.0
            for k in range(a.shape[1]):
                diff = a[i - 1, k] - b[j - 1, k]
                d += diff * diff
            d = math.sqrt(d)
            best = D[i - 1, j - 1] + 2.0 * d
            lb = L[i - 1, j - 1] + 2.0
            if D[i - 1, j] + d < best:
                best = D[i - 1, j] + d
                lb = L[i - 1, j] + 1.0
            if D[i, j - 1] + d < best:
                best = D[i, j - 1] + d
                lb = L[i, j - 1] + 1.0
            D[i, j] = best
            L[i, j] = lb
    out = inf
    for j in range(max(1, m - slack), m + 1):  # free end within the last `slack` frames
        if L[n, j] > 0 and D[n, j] / L[n, j] < out:
            out = D[n, j] / L[n, j]
    return out


def subsequence_dtw(template: np.ndarray, query: np.ndarray, slack: int = 30) -> float:
    """Mean local distance along the best alignment of all of ``template`` (n, d) to a part of
    ``query`` (m, d) (Müller 2007, Sec. 4.4); lower is more similar."""
    a = np.ascontiguousarray(template, dtype=np.float64)
    b = np.ascontiguousarray(query, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        raise ValueError(f"subsequence_dtw: shapes {a.shape} and {b.shape} do not match")
    return float(_sdtw(a, b, int(slack)))


def k_mean(nearest: dict[str, list[float]], k: int) -> dict[str, float]:
    """Mean of the ``k`` smallest distances per command (inf for a command without templates)."""
    return {c: float(np.mean(v[:k])) if v else math.inf for c, v in nearest.items()}


@dataclass(frozen=True)
class Match:
    """Best command, its mean distance to its k nearest templates, and the margin to the best
    other command (distance units; larger margin = more certain)."""

    command: str
    distance: float
    margin: float
    second: str
    distances: dict[str, float]
    #: per command, the distances of its nearest templates, ascending (at most ``keep``)
    nearest: dict[str, list[float]] = field(default_factory=dict)


class TemplateMatcher:
    """k-nearest-template command classifier (module docstring).

    Parameters
    ----------
    templates : iterable of (command, mfcc array)
        At least one template per command.
    k : int
        Templates averaged per command.
    """

    def __init__(self, templates: Iterable[tuple[str, np.ndarray]], k: int = 3,
                 groups: Iterable[str] | None = None) -> None:
        self.templates = [(c, np.asarray(f, dtype=np.float32)) for c, f in templates]
        if not self.templates:
            raise RecognizerError("TemplateMatcher: no templates")
        self.groups = (list(groups) if groups is not None
                       else ["clean"] * len(self.templates))
        if len(self.groups) != len(self.templates):
            raise RecognizerError(f"TemplateMatcher: {len(self.groups)} group tags for "
                                  f"{len(self.templates)} templates")
        self.commands = sorted({c for c, _ in self.templates})
        self.k = int(k)

    def nearest(self, query: np.ndarray, groups: Iterable[str] | None = None,
                keep: int = 10, slack: int = 30) -> dict[str, list[float]]:
        """Per command, the ``keep`` smallest DTW distances of ``query`` (T, d) to its templates,
        ascending (only templates whose group is in ``groups``, when given); a template may start
        in the first and end in the last ``slack`` frames of the query."""
        use = set(groups) if groups is not None else None
        per: dict[str, list[float]] = {c: [] for c in self.commands}
        for (c, t), g in zip(self.templates, self.groups, strict=True):
            if use is None or g in use:
                per[c].append(subsequence_dtw(t, query, slack))
        return {c: sorted(v)[:keep] for c, v in per.items()}

    def distances(self, query: np.ndarray, groups: Iterable[str] | None = None
                  ) -> dict[str, float]:
        """Mean distance of ``query`` (T, d) to the k nearest templates of each command (only
        templates whose group is in ``groups``, when given)."""
        return k_mean(self.nearest(query, groups, keep=self.k), self.k)

    def match(self, query: np.ndarray, groups: Iterable[str] | None = None, keep: int = 10,
              slack: int = 30) -> Match:
        near = self.nearest(query, groups, keep=max(keep, self.k), slack=slack)
        d = k_mean(near, self.k)
        order = sorted(d, key=d.get)  # type: ignore[arg-type]
        best, second = order[0], order[1] if len(order) > 1 else order[0]
        return Match(best, d[best], d[second] - d[best], second, d, near)

    def save(self, path: str | Path) -> None:
        """Templates to an NPZ file (``cmd_<i>`` arrays and a ``names`` array)."""
        arrays = {f"t{i}": f for i, (_, f) in enumerate(self.templates)}
        np.savez_compressed(path, names=np.array([c for c, _ in self.templates]),
                            groups=np.array(self.groups), **arrays)

    @classmethod
    def load(cls, path: str | Path, k: int = 3) -> TemplateMatcher:
        p = Path(path)
        try:
            z = np.load(p, allow_pickle=False)
            names = [str(n) for n in z["names"]]
            groups = [str(g) for g in z["groups"]] if "groups" in z else None
            return cls([(n, z[f"t{i}"]) for i, n in enumerate(names)], k=k, groups=groups)
        except FileNotFoundError as exc:
            raise RecognizerError(f"{p}: command template file not found") from exc
        except (KeyError, ValueError, OSError) as exc:
            raise RecognizerError(f"{p}: not a command template file ({exc}); delete it and "
                                  "it is made again") from exc
