"""MFCC features, subsequence DTW and the k-nearest-template command matcher."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.errors import RecognizerError
from assistant.speech import synth_audio as sa
from assistant.speech import wordmatch as wm


def test_mfcc_shape_and_mean_normalisation() -> None:
    x = np.random.default_rng(0).normal(0, 1000, 16000)
    f = wm.mfcc(x)
    assert f.shape == (1 + (16000 - wm.FRAME) // wm.HOP, 2 * wm.N_CEP) and f.dtype == np.float32
    assert np.allclose(f[:, : wm.N_CEP].mean(axis=0), 0.0, atol=1e-3)
    assert wm.mfcc(np.zeros(10)).shape == (1, 2 * wm.N_CEP)  # shorter than a frame: padded


def test_dtw_is_zero_on_itself_and_tolerates_time_warps_and_padding() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 6))
    assert wm.subsequence_dtw(a, a) == pytest.approx(0.0, abs=1e-9)
    slow = np.repeat(a, 2, axis=0)  # the same word said twice as slowly
    other = rng.normal(size=(80, 6))
    assert wm.subsequence_dtw(a, slow) < 0.5 * wm.subsequence_dtw(a, other)
    padded = np.vstack([rng.normal(size=(10, 6)), a, rng.normal(size=(10, 6))])
    assert wm.subsequence_dtw(a, padded, slack=15) < 0.3 * wm.subsequence_dtw(a, other)
    with pytest.raises(ValueError, match="do not match"):
        wm.subsequence_dtw(a, rng.normal(size=(10, 5)))


def _toy(rng: np.random.Generator) -> wm.TemplateMatcher:
    base = {"up": rng.normal(size=(30, 4)), "down": rng.normal(size=(30, 4))}
    items = [(c, b + rng.normal(0, 0.1, b.shape)) for c, b in base.items() for _ in range(3)]
    return wm.TemplateMatcher(items, k=2), base  # type: ignore[return-value]


def test_matcher_picks_the_nearest_command_and_round_trips(tmp_path) -> None:  # noqa: ANN001
    rng = np.random.default_rng(2)
    m, base = _toy(rng)
    got = m.match(base["down"] + rng.normal(0, 0.1, base["down"].shape))
    assert got.command == "down" and got.second == "up" and got.margin > 0
    assert set(got.distances) == {"up", "down"}
    m.save(tmp_path / "t.npz")
    m2 = wm.TemplateMatcher.load(tmp_path / "t.npz", k=2)
    assert m2.match(base["up"]).command == "up" and m2.groups == m.groups
    with pytest.raises(RecognizerError, match="not found"):
        wm.TemplateMatcher.load(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not an npz")
    with pytest.raises(RecognizerError, match="not a command template file"):
        wm.TemplateMatcher.load(tmp_path / "bad.npz")
    with pytest.raises(RecognizerError, match="no templates"):
        wm.TemplateMatcher([])


@pytest.mark.skipif(not sa.have_espeak(), reason="espeak-ng is not installed")
def test_words_of_one_voice_match_templates_of_others() -> None:
    from assistant.speech.commands import active_part

    def feats(w: str, v: str, r: int) -> np.ndarray:  # the word only, as the templates are
        return wm.mfcc(active_part(sa.espeak(w, v, r)))

    words = ("pause", "resume", "louder")
    voices = ("en-us+m2", "en+f3", "en-us+f1", "en-gb+m4")
    m = wm.TemplateMatcher([(w, feats(w, v, r)) for w in words for v in voices for r in (150, 185)],
                           k=3)
    assert [m.match(feats(w, "en-us+m6", 170)).command for w in words] == list(words)


def test_cmn_ignores_leading_silence() -> None:
    """Speech-gated CMN: a query's silent lead-in does not shift the word's cepstra."""
    rng = np.random.default_rng(3)
    t = np.arange(8000) / 16000
    word = (4000 * np.sin(2 * np.pi * (300 + 400 * t) * t) * np.hanning(8000)
            + rng.normal(0, 50, 8000))
    lead = rng.normal(0, 3, 30 * wm.HOP)  # 0.3 s of a quiet room (~-80 dBFS)
    a = wm.mfcc(word)
    b = wm.mfcc(np.concatenate([lead, word]))
    assert b.shape[0] == a.shape[0] + 30
    ceps = slice(0, wm.N_CEP)
    assert np.max(np.abs(b[32:-2, ceps] - a[2:-2, ceps])) < 0.3
    # without the gate the mean would include the silent frames and shift every cepstrum
    assert np.max(np.abs(wm.mfcc(np.concatenate([lead, word]), cmn_range_db=200.0)[32:-2, ceps]
                         - a[2:-2, ceps])) > 1.0
