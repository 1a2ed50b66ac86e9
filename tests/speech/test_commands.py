"""Voice commands on espeak-ng speech in noise; engine choice; echo guard; the listen command.

The audio is synthesised once per session (espeak-ng, two voices, 16 clips) and mixed with
synthetic street noise; the full evaluation (4 voices x 3 rates, babble, 60 s of non-command
speech) is ``benchmarks/eval_commands.py``.
"""

from __future__ import annotations

import dataclasses
import wave

import numpy as np
import pytest

from assistant.errors import RecognizerError
from assistant.settings import SpeechThresholds, UserSettings
from assistant.speech import synth_audio as sa
from assistant.speech.commands import (
    COMMANDS,
    CommandListener,
    CommandRecognizer,
    EnergySegmenter,
    active_part,
    find_vosk_model,
    make_engine,
    read_wav_16k,
    recognize_file,
    recognize_samples,
)

pytestmark = pytest.mark.skipif(not sa.have_espeak(),
                                reason="espeak-ng is not installed (apt-get install espeak-ng)")


@pytest.fixture(scope="session")
def clips() -> list[tuple[str, np.ndarray]]:
    return [(c, sa.espeak(sa.command_phrase(c), v, r))
            for v, r in (("en-us+m3", 160), ("en+f2", 130)) for c in COMMANDS.values()]


@pytest.fixture(scope="session")
def street() -> np.ndarray:
    return sa.street_noise(20.0, np.random.default_rng(3))


def rate(got, truth) -> float:  # noqa: ANN001
    ok = 0
    for name, s0, s1 in truth:
        m = [g for g in got if g.start_s < s1 + 0.3 and g.time_s > s0 - 0.3]
        ok += len(m) == 1 and m[0].command == name
    return ok / len(truth)


def test_commands_in_street_noise_at_10db(clips, street) -> None:  # noqa: ANN001
    x, truth = sa.command_stream(clips, street, 10.0)
    rec = CommandRecognizer()
    got = recognize_samples(x, rec)
    assert rec.engine_name == "pocketsphinx"  # no English vosk model can be installed here
    assert rate(got, truth) >= 0.95
    assert len(got) <= len(truth)


def test_commands_in_a_quiet_room(clips) -> None:  # noqa: ANN001
    x, truth = sa.command_stream(clips, None, 0.0)
    x = sa.mix_at_snr(x, np.random.default_rng(0).standard_normal(len(x)), 40.0)
    assert rate(recognize_samples(x, CommandRecognizer()), truth) >= 0.95


@pytest.mark.slow
def test_commands_in_babble_regression_guard(clips) -> None:  # noqa: ANN001
    """Espeak babble at 10 dB SNR is the hard case: about 80 % with the fused recogniser, 65 %
    with the grammar decoder alone (the issue's 95 % target is not reached, see
    benchmarks/eval_commands.py); this guards against getting worse."""
    x, truth = sa.command_stream(clips, sa.babble(20.0, np.random.default_rng(4)), 10.0)
    r = rate(recognize_samples(x, CommandRecognizer()), truth)
    print(f"babble rate {r:.3f}")
    assert r >= 0.7


def test_grammar_decoder_alone_still_works(clips) -> None:  # noqa: ANN001
    """Without templates (no espeak-ng to make them) the grammar decoder decides alone."""
    x, truth = sa.command_stream(clips, None, 0.0)
    x = sa.mix_at_snr(x, np.random.default_rng(0).standard_normal(len(x)), 40.0)
    rec = CommandRecognizer(matcher=None)
    got = recognize_samples(x, rec)
    assert rec.matcher is None and rate(got, truth) >= 0.85
    assert {g.engine for g in got} == {"pocketsphinx"}
    # the engine each recogniser reports: three commands are enough (the quiet-room test
    # measures the fused recogniser on the whole stream)
    few, few_truth = sa.command_stream(clips[:3], None, 0.0)
    few = sa.mix_at_snr(few, np.random.default_rng(0).standard_normal(len(few)), 40.0)
    fused = recognize_samples(few, CommandRecognizer(classifier=None))
    assert len(fused) == len(few_truth)
    assert {g.engine for g in fused} == {"pocketsphinx+templates"}
    fused = recognize_samples(few, CommandRecognizer())
    assert len(fused) == len(few_truth)
    assert {g.engine for g in fused} == {"pocketsphinx+templates+classifier"}


def test_running_speech_never_fires(street) -> None:  # noqa: ANN001
    long = [s for s in sa.SENTENCES if len(s.split()) >= 9][:6]
    speech = np.concatenate([np.concatenate([sa.espeak(s, "en-us+m3", 170).astype(float),
                                             np.zeros(8000)]) for s in long])
    y = sa.mix_at_snr(speech, street, 10.0)
    rec = CommandRecognizer()
    assert recognize_samples(y, rec) == []
    assert any("too long" in r.reason for r in rec.rejections)


def test_noise_alone_never_fires(street) -> None:  # noqa: ANN001
    y = np.round(street / np.std(street) * 2000).astype(np.int16)
    assert recognize_samples(y, CommandRecognizer()) == []


def test_echo_guard_mutes_while_speaking(clips) -> None:  # noqa: ANN001
    name, x = clips[0]
    pad = np.zeros(8000, dtype=np.int16)
    audio = np.concatenate([pad, x, pad, pad])
    speaking = {"on": True}
    heard: list[str] = []
    lst = CommandListener(UserSettings(), heard.append, speaking=lambda: speaking["on"],
                          th=dataclasses.replace(SpeechThresholds(), echo_guard_s=0.0))
    for i in range(0, len(audio), 1600):
        lst.process(audio[i:i + 1600])
    assert heard == [] and any(r.reason == "app speaking" for r in lst.recognizer.rejections)
    speaking["on"] = False
    for i in range(0, len(audio), 1600):
        lst.process(audio[i:i + 1600])
    assert heard == [name]


def test_own_words_are_ignored(clips) -> None:  # noqa: ANN001
    name, x = next(c for c in clips if c[0] == "pause")
    rec = CommandRecognizer()
    audio = np.concatenate([np.zeros(8000, np.int16), x, np.zeros(16000, np.int16)])
    got = []
    for i in range(0, len(audio), 1600):
        got += rec.feed(audio[i:i + 1600], speaking_text="paused")
    assert got == [] and any("own speech" in r.reason for r in rec.rejections)


def test_listener_callback_with_confidence(clips) -> None:  # noqa: ANN001
    got: list[tuple[str, float]] = []
    lst = CommandListener(UserSettings(), lambda n, c: got.append((n, c)))
    name, x = clips[1]
    audio = np.concatenate([np.zeros(8000, np.int16), x, np.zeros(16000, np.int16)])
    for i in range(0, len(audio), 800):
        lst.process(audio[i:i + 800])
    assert [g[0] for g in got] == [name] and 0.0 < got[0][1] <= 1.0


def test_vosk_model_missing_is_explained(tmp_path) -> None:  # noqa: ANN001
    user = UserSettings(vosk_model_dir=str(tmp_path / "nope"))
    path, why = find_vosk_model(user)
    assert path is None and "is not a vosk model folder" in why
    with pytest.raises(RecognizerError, match="vosk was asked for"):
        make_engine(user, "vosk")
    eng, why = make_engine(user)
    assert eng.name == "pocketsphinx" and "using pocketsphinx" in why


def test_segmenter_finds_each_command(clips, street) -> None:  # noqa: ANN001
    x, truth = sa.command_stream(clips[:8], street, 10.0)
    seg = EnergySegmenter()
    segs = []
    for i in range(0, len(x), 1600):
        segs += seg.feed(x[i:i + 1600])
    segs += seg.flush()
    for _name, s0, s1 in truth:
        assert sum(1 for s in segs if s[0] < s1 and s[1] > s0) == 1


def test_wav_file_and_listen_command(tmp_path, clips, capsys) -> None:  # noqa: ANN001
    x, truth = sa.command_stream(clips[:4], None, 0.0)
    path = tmp_path / "cmds.wav"
    sa.write_wav(str(path), x)
    got = recognize_file(path, UserSettings())
    assert [g[0] for g in got] == [t[0] for t in truth]
    from assistant.cli import main

    assert main(["listen", "--file", str(path)]) == 0
    out = capsys.readouterr().out
    assert "engine: pocketsphinx" in out and "pause" in out and "confidence=" in out
    # the shipped classifier is loaded and takes part in the decision
    assert "command classifier" in out and "engine=pocketsphinx+templates+classifier" in out


def test_wrong_wav_format_is_explained(tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "cd.wav"
    with wave.open(str(path), "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(2)
        w.setframerate(44100)
        w.writeframes(b"\0" * 400)
    with pytest.raises(RecognizerError, match="expected 16 kHz mono"):
        read_wav_16k(path)
    with pytest.raises(RecognizerError, match="not found"):
        read_wav_16k(tmp_path / "missing.wav")



def test_segmenter_keeps_half_a_second_before_the_onset(clips) -> None:  # noqa: ANN001
    word = clips[0][1]
    gap = np.zeros(int(2.0 * sa.SAMPLE_RATE), dtype=np.int16)
    x = np.concatenate([gap, word, gap]).astype(np.int16)
    seg = EnergySegmenter()
    segs = []
    for i in range(0, len(x), 1600):
        segs += seg.feed(x[i:i + 1600])
    segs += seg.flush()
    onset = 2.0 + int(np.argmax(np.abs(word) > 300)) / sa.SAMPLE_RATE
    # 0.5 s of audio before the onset (the template matcher needs it in babble), and it is
    # reported with the segment
    assert len(segs) == 1 and segs[0][5] == 49
    assert abs(segs[0][0] + 0.49 - onset) < 0.1


def _feed(rec: CommandRecognizer, x: np.ndarray) -> list:
    got = []
    for i in range(0, len(x), 1600):
        got += rec.feed(x[i:i + 1600])
    return got + rec.flush()


def test_a_word_right_after_speech_is_not_a_command(clips) -> None:  # noqa: ANN001
    """Isolation (module doc, step 2): the pre-roll before a command must be quiet."""
    word = active_part(next(x for c, x in clips if c == "status"))
    talk = active_part(sa.espeak("Yes, that sounds fine to me.", "en-us+m3", 170))
    quiet = np.zeros(16000)

    def stream(gap_s: float) -> np.ndarray:
        x = np.concatenate([quiet, talk, np.zeros(int(gap_s * 16000)), word, quiet])
        return sa.mix_at_snr(x, np.random.default_rng(5).standard_normal(len(x)), 40.0)

    rec = CommandRecognizer()
    assert _feed(rec, stream(0.5)) == []
    assert any("not said on its own" in r.reason for r in rec.rejections)
    assert [g.command for g in _feed(CommandRecognizer(), stream(1.5))] == ["status"]


def test_listening_starts_at_a_pause(clips) -> None:  # noqa: ANN001
    """Audio that starts in the middle of speech: nothing is opened before the first pause."""
    talk = sa.espeak("The weather today is rather cloudy with a chance of rain.", "en+f2",
                     170).astype(np.float64)
    word = clips[0][1].astype(np.float64)
    x = np.concatenate([talk, np.zeros(16000), word, np.zeros(16000)])
    x = sa.mix_at_snr(x, np.random.default_rng(6).standard_normal(len(x)), 30.0)
    seg = EnergySegmenter()
    segs = []
    for i in range(0, len(x), 1600):
        segs += seg.feed(x[i:i + 1600])
    segs += seg.flush()
    t_word = (len(talk) + 16000) / sa.SAMPLE_RATE
    onsets = [s[0] + 0.01 * s[5] for s in segs]
    # not opened in the first word (after the 0.5 s warm-up, at least 0.3 s of quiet is needed
    # first), and the command after the sentence is found
    assert min(onsets) >= 0.8 and any(abs(o - t_word) < 0.2 for o in onsets)
