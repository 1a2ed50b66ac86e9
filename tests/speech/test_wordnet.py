"""The command classifier (assistant/speech/wordnet.py): features, network, model file, fusion."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from assistant.errors import RecognizerError
from assistant.settings import SpeechThresholds
from assistant.speech import synth_audio as sa
from assistant.speech import wordnet
from assistant.speech.commands import COMMANDS, fuse_decision


def test_time_bins_average_equal_stretches() -> None:
    f = np.arange(32, dtype=np.float64)[:, None] * np.ones((1, 3))
    b = wordnet.time_bins(f, 4)
    assert b.shape == (4, 3)
    np.testing.assert_allclose(b[:, 0], [3.5, 11.5, 19.5, 27.5])
    # fewer frames than bins: each bin takes the frame it falls in
    short = wordnet.time_bins(np.array([[1.0], [5.0]]), 4)
    np.testing.assert_allclose(short[:, 0], [1.0, 1.0, 5.0, 5.0])
    with pytest.raises(ValueError):
        wordnet.time_bins(np.zeros((0, 3)), 4)


def test_word_span_finds_the_loud_part() -> None:
    e = np.full(100, 20.0)
    e[40:60] = 70.0
    i0, i1 = wordnet.word_span(e, span_db=20.0, smooth=1)
    assert (i0, i1) == (40, 59)


def test_features_have_fixed_size_for_any_length() -> None:
    rng = np.random.default_rng(0)
    for n in (800, 8000, 24000):
        x = rng.normal(0, 1000, n)
        f = wordnet.segment_features(x)
        assert f.shape == (wordnet.N_BINS * 26 + 1,)
        assert np.all(np.isfinite(f))


def _tiny_net(n_in: int) -> wordnet.WordNet:
    rng = np.random.default_rng(1)
    classes = [*COMMANDS.values(), wordnet.REJECT]
    return wordnet.WordNet(np.zeros(n_in), np.ones(n_in),
                           [rng.normal(size=(n_in, 5)), rng.normal(size=(5, len(classes)))],
                           [rng.normal(size=5), rng.normal(size=len(classes))], classes,
                           {"command": "test"})


def test_forward_pass_is_a_relu_mlp_with_softmax() -> None:
    net = _tiny_net(4)
    x = np.array([0.5, -1.0, 2.0, 0.0])
    h = np.maximum(x @ net.weights[0] + net.biases[0], 0.0)
    z = h @ net.weights[1] + net.biases[1]
    want = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
    p = net.predict_proba(x)
    np.testing.assert_allclose(p, want, rtol=1e-12)
    assert net.predict_proba(np.stack([x, x])).shape == (2, 9)


def test_save_load_round_trip_without_pickle(tmp_path) -> None:  # noqa: ANN001
    net = _tiny_net(4)
    path = tmp_path / "m.npz"
    net.save(path)
    back = wordnet.WordNet.load(path)
    assert back.classes == net.classes and back.meta == {"command": "test"}
    x = np.array([0.1, 0.2, -0.3, 0.4])
    np.testing.assert_allclose(back.predict_proba(x), net.predict_proba(x), atol=1e-5)
    with np.load(path, allow_pickle=False) as z:  # loads without pickle
        assert "w0" in z.files


def test_bad_model_files_are_explained(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(RecognizerError, match="not found"):
        wordnet.WordNet.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(RecognizerError, match="not a command classifier"):
        wordnet.WordNet.load(bad)
    with pytest.raises(RecognizerError, match="outputs"):
        wordnet.WordNet(np.zeros(2), np.ones(2), [np.zeros((2, 3))], [np.zeros(3)], ["a", "b"])


def test_shipped_model_is_small_and_documented() -> None:
    path = wordnet.DEFAULT_MODEL
    assert path.stat().st_size < 2_000_000
    net = wordnet.WordNet.load()
    assert net.classes == [*COMMANDS.values(), wordnet.REJECT]
    card = json.loads(path.with_suffix(".json").read_text())
    assert "train_command_classifier.py" in card["command"]
    # no evaluated voice (nor its variant) was trained on
    variants = {v.split("+")[1] for v in card["data"]["voices"]}
    assert not variants & {"m1", "m3", "f2", "f4", "m2", "m5", "m7", "f3"}


@pytest.mark.skipif(not sa.have_espeak(), reason="espeak-ng is not installed")
def test_shipped_model_knows_commands_and_rejects_other_words() -> None:
    """Voice en+m7 at 175 wpm is from the evaluation's train split (never trained on)."""
    net = wordnet.WordNet.load()
    lead = np.random.default_rng(2).normal(0, 3, 4800)
    right = 0
    for phrase, cmd in COMMANDS.items():
        x = np.concatenate([lead, sa.espeak(phrase, "en+m7", 175), lead[:800]])
        p = net.posterior(x)
        right += max(p, key=p.__getitem__) == cmd
    assert right >= 7
    rejected = 0
    for word in ("table", "yellow", "morning", "banana"):
        x = np.concatenate([lead, sa.espeak(word, "en+m7", 175), lead[:800]])
        p = net.posterior(x)
        rejected += max(p, key=p.__getitem__) == wordnet.REJECT
    assert rejected >= 3


def test_fusion_without_classifier_is_the_template_rule() -> None:
    th = SpeechThresholds()
    dist = {c: 12.0 for c in COMMANDS.values()}
    dist["pause"] = 8.0
    assert fuse_decision("", 0.0, dist, None, th)[0] == "pause"
    dist["stop"] = 8.3  # within the margin
    assert fuse_decision("", 0.0, dist, None, th)[0] is None
    # the decoder's vote breaks the tie
    assert fuse_decision("stop", 0.9, dist, None, th)[0] == "stop"


def test_fusion_with_classifier_votes_and_rejects() -> None:
    th = dataclasses.replace(SpeechThresholds(), command_classifier_weight=2.0,
                             command_classifier_min_posterior=0.3,
                             command_classifier_max_reject=0.5)
    dist = {c: 12.0 for c in COMMANDS.values()}
    dist["pause"], dist["stop"] = 8.0, 8.5
    post = {c: 0.01 for c in [*COMMANDS.values(), wordnet.REJECT]}
    post["stop"] = 0.9
    cmd, conf, _ = fuse_decision("", 0.0, dist, post, th)
    assert cmd == "stop" and conf == pytest.approx(0.9)
    post["stop"], post[wordnet.REJECT] = 0.3, 0.6
    cmd, _, why = fuse_decision("", 0.0, dist, post, th)
    assert cmd is None and "not a command" in why
    post["stop"], post[wordnet.REJECT] = 0.2, 0.1
    cmd, _, why = fuse_decision("", 0.0, dist, post, th)
    assert cmd is None and "posterior" in why
