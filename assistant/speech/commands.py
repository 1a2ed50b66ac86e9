"""Voice commands: pause, resume, stop, repeat, status, quieter, louder, "how many steps".

The only module that imports :mod:`vosk`, :mod:`pocketsphinx` and :mod:`sounddevice`.

How an utterance becomes a command
----------------------------------
1. **Segmentation** (:class:`EnergySegmenter`): 10 ms frames of pre-emphasised audio (so that
   traffic rumble, most of street noise's power, does not count), log energy smoothed over 50 ms,
   and a noise floor tracked by order statistics of the smoothed power over a 3 s window -- the
   minimum-statistics idea of Martin 2001 ("Noise power spectral density estimation based on
   optimal smoothing and minimum statistics", IEEE TSAP 9(5), Sec. III), with a low percentile
   (40th) instead of the minimum plus bias, which is more stable for fluctuating babble. Speech
   starts ``on_db`` above the floor and ends after ``hang_s`` below ``off_db``. The floor follows
   steady street noise and babble, so a command said over them still stands out.
2. **Isolation**: a command is a short utterance said on its own. Segments shorter than
   ``command_min_s`` or longer than ``command_max_s`` (``SpeechThresholds``) are not commands --
   this rejects running speech, which is what the user says most of the time. Nor is a segment
   that starts less than ``command_quiet_before_s`` after the previous one ended (the
   segmenter's pre-roll was not all quiet): in babble and street noise, running speech is cut
   into word-sized pieces at its weak syllables, and such a piece is not a command said on its
   own. Isolated-word recognition assumes pauses around the word (Rabiner & Juang 1993,
   "Fundamentals of Speech Recognition", Sec. 4.2.5: endpoint detection of isolated words);
   the rule asks for the pause before the word only, which costs no latency.
3. **Recognition with a closed grammar** over the segment:
   - *vosk* (Kaldi) with the grammar ``[commands..., "[unk]"]`` when a vosk model is configured
     (``UserSettings.vosk_model_dir``) or found in the usual place (``~/.cache/vosk``,
     ``/usr/share/vosk``, ``/usr/local/share/vosk``); ``[unk]`` absorbs everything else and the
     word confidences are vosk's lattice posteriors.
   - otherwise *pocketsphinx* (Huggins-Daines et al. 2006, "PocketSphinx: a free, real-time
     continuous speech recognition system for hand-held devices", ICASSP) with its bundled
     en-us model and a JSGF grammar of the commands; confidence is the hypothesis posterior
     from the word lattice, and the command must cover ``command_min_coverage`` of the segment's
     speech (a command word matched on a fraction of a longer utterance is a false alarm).
3b. **Templates, fused with the decoder** (pocketsphinx path; :mod:`assistant.speech.wordmatch`):
   the segment is Wiener-filtered with the noise spectrum of its own lead-in
   (:mod:`assistant.speech.denoise`), cut from 0.3 s before the detected onset (in babble the
   onset is detected up to 0.25 s late; the subsequence DTW finds where the word starts) to
   50 ms after the offset, and matched by MFCC (speech-gated CMN) + subsequence DTW against
   command templates -- built in: espeak-ng voices disjoint from the evaluation's, each made
   clean, in street noise at 10 dB and in three babbles (talkers: the template voices) at 5,
   10 and 15 dB (:func:`espeak_templates`, multi-condition templates).
3c. **Classifier** (:mod:`assistant.speech.wordnet`): a small MLP trained here on
   noise-augmented espeak-ng speech (``benchmarks/train_command_classifier.py``; the model ships
   as ``assistant/models/command_wordnet.npz`` with its model card) gives posteriors over the
   commands and a *reject* class for the same Wiener-filtered query.
   Late fusion (:func:`fuse_decision`): the decoder's word, when its posterior is at least
   ``command_vote_min_confidence``, gets ``command_vote_weight`` off its template distance, and
   every command ``command_classifier_weight * -ln(classifier posterior)`` on; the best command
   fires unless the classifier rejects (reject posterior >= ``command_classifier_max_reject``,
   or its posterior of the command < ``command_classifier_min_posterior``), its template
   distance exceeds ``command_max_distance`` or it leads the next by less than
   ``command_min_margin``. The thresholds were chosen on a training set of voices and noises
   (``benchmarks/eval_commands.py --split train --tune``), never on the test set. Without
   espeak-ng (no templates) the decoder decides alone, with the coverage and confidence rules
   of step 3.
4. **Echo guard**: while the app itself speaks (``speaking()`` true) and ``echo_guard_s`` after,
   audio is ignored; a match of a word the app is saying (``current_text()``) is ignored too.

:class:`CommandListener` runs 1-4 on the microphone (sounddevice, 16 kHz mono int16) in its own
thread; :func:`recognize_file` on a WAV file. :func:`probe` reports engine, model and microphone
to ``assistant doctor``.
"""

from __future__ import annotations

import collections
import hashlib
import inspect
import json
import logging
import math
import queue
import threading
import time
import wave
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from assistant.errors import RecognizerError
from assistant.settings import SpeechThresholds, UserSettings
from assistant.speech import denoise, wordmatch, wordnet

log = logging.getLogger(__name__)

SAMPLE_RATE = 16000
#: spoken phrase -> command name handed to the app
COMMANDS: dict[str, str] = {
    "pause": "pause", "resume": "resume", "stop": "stop", "repeat": "repeat",
    "status": "status", "quieter": "quieter", "louder": "louder",
    "how many steps": "how_many_steps",
}
#: what the engine may return for a command phrase it heard only in part (pocketsphinx gives
#: its best partial path when noise hides the last word; "how many" is unambiguous here)
PARTIAL: dict[str, str] = {"how many": "how_many_steps"}
VOSK_MODEL_DIRS = ("~/.cache/vosk", "/usr/share/vosk", "/usr/local/share/vosk")


@dataclass(frozen=True)
class Recognition:
    """One recognised command.

    ``time_s`` is the end of the utterance in stream time (seconds since the start of the audio);
    ``start_s`` its start; ``confidence`` in [0, 1]; ``text`` what the engine heard.
    """

    command: str
    confidence: float
    time_s: float
    start_s: float
    engine: str
    text: str


@dataclass(frozen=True)
class Rejection:
    """An utterance that was not taken as a command, and why (for ``listen -v`` and eval)."""

    reason: str
    start_s: float
    end_s: float
    text: str = ""
    confidence: float = 0.0


# ------------------------------------------------------------------------------------------
# segmentation
# ------------------------------------------------------------------------------------------


class EnergySegmenter:
    """Streaming utterance segmentation by energy over a minimum-statistics noise floor.

    Parameters
    ----------
    sample_rate : int
        Hz (16000).
    percentile : float
        Noise floor = this percentile of the smoothed frame energies (dB) in the window
        (0 = the minimum, Martin's minimum statistics), plus ``floor_bias_db``.
    preemphasis : float
        First-order pre-emphasis coefficient applied before the energy.
    on_db, off_db : float
        Speech starts when the smoothed frame energy exceeds the floor by ``on_db`` and ends
        ``hang_s`` after it falls below the floor plus ``off_db``.
    window_s : float
        Minimum-statistics window (longer than a command word).
    pad_s : float
        Audio kept after the offset.
    pre_s : float
        Audio kept before the onset. Longer than ``pad_s``: in babble the detected onset is up to
        0.25 s late (a soft first consonant is below the floor), and the template matcher and
        the noise estimate both need the audio before it; it costs no latency.
    start_quiet_s : float
        Listening starts (after the 0.5 s warm-up) once this long in a row was below the off
        level: an utterance already under way when listening starts is not opened mid-way.
    """

    frame_s = 0.01

    def __init__(self, sample_rate: int = SAMPLE_RATE, *, on_db: float = 9.0, off_db: float = 5.0,
                 hang_s: float = 0.25, window_s: float = 3.0, pad_s: float = 0.3,
                 pre_s: float = 0.5,
                 max_s: float = 8.0, floor_bias_db: float = 1.5, abs_floor_db: float = 30.0,
                 smooth_s: float = 0.05, percentile: float = 40.0,
                 preemphasis: float = 0.97, start_quiet_s: float = 0.3) -> None:
        self.sr = int(sample_rate)
        self.n = int(round(self.sr * self.frame_s))
        self.on_db, self.off_db, self.hang = on_db, off_db, int(round(hang_s / self.frame_s))
        self.win = collections.deque(maxlen=int(round(window_s / self.frame_s)))
        self.smooth = collections.deque(maxlen=max(1, int(round(smooth_s / self.frame_s))))
        self.percentile = percentile
        self.pre = collections.deque(maxlen=int(round(pre_s / self.frame_s)))
        self.post = int(round(pad_s / self.frame_s))
        self.max_frames = int(round(max_s / self.frame_s))
        self.bias = floor_bias_db
        self.abs_floor_db = abs_floor_db
        self.preemph = preemphasis
        self.warmup = int(round(0.5 / self.frame_s))  # learn the floor before the first onset
        self._last = 0.0
        self._buf = np.zeros(0, dtype=np.int16)
        self._frame_idx = 0
        self._in = False
        self._seg: list[np.ndarray] = []
        self._seg_start = 0
        self._pre_frames = 0
        self._speech_frames = 0
        self._below = 0
        self._muted_in_seg = False
        # an utterance already under way when the floor is first known is not opened: it
        # started before listening did and cannot be judged (as a cut-off one at the end)
        self._await_quiet = True
        self._quiet_run = 0
        self.start_quiet = int(round(start_quiet_s / self.frame_s))

    def floor_db(self) -> float:
        if not self.win:
            return self.abs_floor_db
        w = np.fromiter(self.win, dtype=np.float64)
        return max(self.abs_floor_db, float(np.percentile(w, self.percentile)) + self.bias)

    def feed(self, pcm: np.ndarray, muted: bool = False
             ) -> list[tuple[float, float, np.ndarray, int, bool, int]]:
        """Add int16 samples; returns finished segments as
        ``(start_s, end_s, samples, speech_frames, muted, pre_frames)`` (``pre_frames``: 10 ms
        frames of audio before the onset at the start of ``samples``)."""
        x = np.asarray(pcm, dtype=np.int16).ravel()
        self._buf = np.concatenate([self._buf, x])
        out = []
        while len(self._buf) >= self.n:
            fr, self._buf = self._buf[: self.n], self._buf[self.n:]
            seg = self._frame(fr, muted)
            if seg is not None:
                out.append(seg)
        return out

    def flush(self) -> list[tuple[float, float, np.ndarray, int, bool, int]]:
        """End of the audio: an utterance that had fallen quiet (>= 50 ms) is finished; one cut
        off mid-speech is dropped -- it cannot be judged a short command said on its own."""
        if self._in and self._seg:
            if self._below >= 5:
                return [self._close()]
            self._close()
        return []

    def _close(self) -> tuple[float, float, np.ndarray, int, bool, int]:
        samples = np.concatenate(self._seg)
        start_s = self._seg_start * self.frame_s
        end_s = (self._frame_idx - self._below) * self.frame_s
        res = (start_s, end_s, samples, self._speech_frames, self._muted_in_seg,
               self._pre_frames)
        self._in = False
        self._seg = []
        self._speech_frames = 0
        self._below = 0
        self._muted_in_seg = False
        return res

    def _frame(self, fr: np.ndarray, muted: bool
               ) -> tuple[float, float, np.ndarray, int, bool, int] | None:
        # pre-emphasis (y[n] = x[n] - 0.97 x[n-1]) keeps the energy measure in the speech band:
        # traffic rumble and hum, most of street noise's power, fall below it
        xf = fr.astype(np.float64)
        y = xf - self.preemph * np.concatenate([[self._last], xf[:-1]])
        self._last = float(xf[-1])
        e = float(np.mean(y ** 2))
        e_db = 10.0 * math.log10(e + 1.0)
        self.smooth.append(e_db)
        s_db = float(np.mean(self.smooth))
        floor = self.floor_db()
        # the floor learns from every non-speech frame but only from every 4th speech frame, so
        # running speech cannot raise it into itself (and chop itself into word-sized pieces)
        # while a lasting change of the noise level is still followed
        if not self._in or self._frame_idx % 4 == 0:
            self.win.append(s_db)
        self._frame_idx += 1
        result = None
        if not self._in:
            self.pre.append(fr)
            if self._await_quiet:
                # listening starts at a pause: `start_quiet` frames in a row below the off
                # level (one quiet frame inside running speech is not a pause), counted from
                # the first frame, the warm-up included
                self._quiet_run = self._quiet_run + 1 if s_db <= floor + self.off_db else 0
                self._await_quiet = (len(self.win) < self.warmup
                                     or self._quiet_run < self.start_quiet)
            elif len(self.win) >= self.warmup and s_db > floor + self.on_db:
                self._in = True
                self._seg = list(self.pre)
                self._pre_frames = len(self.pre) - 1  # the onset frame is the last of them
                self._seg_start = self._frame_idx - len(self.pre)
                self._speech_frames = 1
                self._below = 0
                self._muted_in_seg = muted
        else:
            self._seg.append(fr)
            self._muted_in_seg = self._muted_in_seg or muted
            if s_db > floor + self.off_db:
                self._speech_frames += 1 + self._below
                self._below = 0
            else:
                self._below += 1
            if self._below >= max(self.hang, self.post) or len(self._seg) >= self.max_frames:
                result = self._close()
                self.pre.clear()
        return result


# ------------------------------------------------------------------------------------------
# engines
# ------------------------------------------------------------------------------------------


def find_vosk_model(user: UserSettings) -> tuple[Path | None, str]:
    """The vosk model folder to use and a sentence saying why (or why none)."""
    if user.vosk_model_dir:
        p = Path(user.vosk_model_dir).expanduser()
        if (p / "am").is_dir() or (p / "conf").is_dir() or (p / "final.mdl").exists():
            return p, f"vosk model from the user profile ({p})"
        return None, (f"user profile vosk_model_dir {str(p)!r} is not a vosk model folder "
                      "(no am/ or conf/ inside)")
    looked = []
    for d in VOSK_MODEL_DIRS:
        base = Path(d).expanduser()
        looked.append(str(base))
        if base.is_dir():
            for cand in sorted(base.glob("vosk-model*en*")):
                if (cand / "am").is_dir() or (cand / "conf").is_dir():
                    return cand, f"vosk model found at {cand}"
    return None, f"no English vosk model in {', '.join(looked)}"


class PocketsphinxEngine:
    """pocketsphinx with the bundled en-us acoustic model and a JSGF grammar of the commands."""

    name = "pocketsphinx"

    def __init__(self) -> None:
        try:
            import pocketsphinx
        except ImportError as exc:
            raise RecognizerError("pocketsphinx is not installed: `pip install pocketsphinx`"
                                  ) from exc
        words = " | ".join(COMMANDS)
        grammar = f"#JSGF V1.0;\ngrammar commands;\npublic <command> = {words} ;\n"
        try:
            self.decoder = pocketsphinx.Decoder(lm=None, loglevel="FATAL", samprate=SAMPLE_RATE,
                                                dither=True)
            self.decoder.add_jsgf_string("commands", grammar)
            self.decoder.activate_search("commands")
        except (RuntimeError, ValueError) as exc:
            raise RecognizerError(f"pocketsphinx could not load its en-us model or the command "
                                  f"grammar ({exc}); reinstall pocketsphinx") from exc

    def decode(self, pcm: np.ndarray) -> tuple[str, float, int]:
        """(text, posterior confidence, frames covered by the words) for one utterance."""
        d = self.decoder
        d.start_utt()
        d.process_raw(np.asarray(pcm, dtype=np.int16).tobytes(), no_search=False, full_utt=True)
        d.end_utt()
        h = d.hyp()
        if h is None or not h.hypstr:
            return "", 0.0, 0
        words = [s for s in (d.seg() or []) if not s.word.startswith(("<", "[", "+"))]
        span = (words[-1].end_frame - words[0].start_frame + 1) if words else 0
        return h.hypstr.strip(), float(max(0.0, min(1.0, h.prob))), int(span)


class VoskEngine:
    """vosk (Kaldi) with a restricted grammar: the command phrases plus ``[unk]``."""

    name = "vosk"

    def __init__(self, model_dir: Path) -> None:
        try:
            import vosk
        except ImportError as exc:
            raise RecognizerError("vosk is not installed: `pip install vosk`") from exc
        vosk.SetLogLevel(-1)
        try:
            self.model = vosk.Model(model_path=str(model_dir))
        except Exception as exc:  # noqa: BLE001 - vosk raises a bare Exception
            raise RecognizerError(f"{model_dir}: vosk could not load this model ({exc}); "
                                  "download an English model from the vosk site") from exc
        grammar = json.dumps([*COMMANDS, "[unk]"])
        self.rec = vosk.KaldiRecognizer(self.model, SAMPLE_RATE, grammar)
        self.rec.SetWords(True)

    def decode(self, pcm: np.ndarray) -> tuple[str, float, int]:
        self.rec.Reset()
        self.rec.AcceptWaveform(np.asarray(pcm, dtype=np.int16).tobytes())
        res = json.loads(self.rec.FinalResult())
        text = str(res.get("text", "")).strip()
        words = res.get("result", [])
        if not words or "[unk]" in text:
            return text, 0.0, 0
        conf = min(float(w.get("conf", 0.0)) for w in words)
        span = int(round((words[-1]["end"] - words[0]["start"]) * 100))
        return text, conf, span


def make_engine(user: UserSettings, engine: str | None = None) -> tuple[Any, str]:
    """The recognition engine and the reason it was chosen.

    ``engine`` is ``"vosk"``, ``"pocketsphinx"`` or None (vosk when a model is available, else
    pocketsphinx). Raises RecognizerError when the requested engine cannot run.
    """
    if engine not in (None, "auto", "vosk", "pocketsphinx"):
        raise RecognizerError(f"unknown recognition engine {engine!r}; use vosk or pocketsphinx")
    model_dir, why = find_vosk_model(user)
    if engine == "vosk":
        if model_dir is None:
            raise RecognizerError(f"vosk was asked for but {why}; set vosk_model_dir in the user "
                                  "profile to an unpacked English vosk model")
        return VoskEngine(model_dir), why
    if engine in (None, "auto") and model_dir is not None:
        try:
            return VoskEngine(model_dir), why
        except RecognizerError as exc:
            why = f"{exc}"
    eng = PocketsphinxEngine()
    return eng, f"{why}; using pocketsphinx with its bundled en-us model and a command grammar"


#: espeak-ng voices and rates of the built-in command templates (disjoint from the voices the
#: evaluation tunes on, ``benchmarks/eval_commands.py`` TRAIN_VOICES, and tests on, TEST_VOICES)
TEMPLATE_VOICES = ("en-us+m2", "en-us+f1", "en-gb+m4", "en+f3", "en-gb-x-rp+m6", "en-us+f5")
TEMPLATE_RATES = (150, 185)
#: (noise, SNR dB) of each template copy; every "babble" entry is its own babble recording (seed
#: ``70 + i``, talkers in TEMPLATE_VOICES), so the templates cover several babbles and levels
TEMPLATE_CONDITIONS: tuple[tuple[str, float], ...] = (
    ("clean", 0.0), ("street", 10.0), ("babble", 10.0), ("babble", 10.0), ("babble", 10.0),
    ("babble", 5.0), ("babble", 15.0))
TEMPLATE_CACHE = "~/.cache/assistant"


def active_part(samples: np.ndarray, range_db: float = 35.0) -> np.ndarray:
    """``samples`` cut to the frames within ``range_db`` of the loudest (a template's word)."""
    x = np.asarray(samples, dtype=np.float64)
    e = 10.0 * np.log10(wordmatch.power_frames(x).sum(axis=1) + 1.0)
    act = np.nonzero(e > e.max() - range_db)[0]
    if not len(act):
        return x
    return x[act[0] * wordmatch.HOP: act[-1] * wordmatch.HOP + wordmatch.FRAME]


def espeak_templates(voices: tuple[str, ...] = TEMPLATE_VOICES,
                     rates: tuple[int, ...] = TEMPLATE_RATES,
                     conditions: tuple[tuple[str, float], ...] = TEMPLATE_CONDITIONS,
                     cache_dir: str | Path | None = TEMPLATE_CACHE) -> wordmatch.TemplateMatcher:
    """Command templates spoken by espeak-ng (cached as NPZ in ``cache_dir``).

    ``conditions`` are ``(noise, snr_db)`` pairs (``"clean"``, ``"street"``, ``"babble"``): each
    template is also made in that noise, processed as an utterance is (lead-in noise estimate,
    Wiener filter, cut to the word) -- multi-condition training of the templates (Hirsch & Pearce
    2000, "The AURORA experimental framework", ISCA ITRW ASR2000, Sec. 4). The noise is made with
    its own seed, so it is never the noise of an evaluation. RecognizerError when espeak-ng is
    missing and no cache exists.
    """
    from assistant.speech import synth_audio as sa

    key = (f"{'_'.join(voices)}-{'_'.join(map(str, rates))}-{'_'.join(COMMANDS)}"
           f"-{conditions}-v3")
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    path = (Path(cache_dir).expanduser() / f"command-templates-{digest}.npz"
            if cache_dir is not None else None)
    if path is not None and path.exists():
        return wordmatch.TemplateMatcher.load(path)
    if not sa.have_espeak():
        raise RecognizerError("espeak-ng is not installed, so the built-in command templates "
                              "cannot be made (apt-get install espeak-ng)")
    rng = np.random.default_rng(7)
    for cond, _ in conditions:
        if cond not in ("clean", "street", "babble"):
            raise RecognizerError(f"unknown template noise {cond!r}")
    # one noise recording per condition entry: street from seed 7, babble i from seed 70 + i
    # (talkers are the template voices, never an evaluation voice)
    noise_of: list[np.ndarray | None] = []
    n_babble = 0
    street = sa.street_noise(20.0, rng) if any(c == "street" for c, _ in conditions) else None
    for cond, _ in conditions:
        if cond == "babble":
            noise_of.append(sa.babble(20.0, np.random.default_rng(70 + n_babble),
                                      voices=tuple(voices)))
            n_babble += 1
        else:
            noise_of.append(street if cond == "street" else None)
    lead = int(0.3 * SAMPLE_RATE)
    items, groups = [], []
    for v in voices:
        for r in rates:
            for phrase, cmd in COMMANDS.items():
                x = active_part(sa.espeak(phrase, v, r))
                for (cond, snr_db), nz in zip(conditions, noise_of, strict=True):
                    if nz is None:
                        y = x + rng.normal(0.0, 3.0, len(x))
                    else:
                        padded = np.concatenate([np.zeros(lead), x, np.zeros(lead // 2)])
                        off = int(rng.integers(0, len(nz) - len(padded)))
                        seg = nz[off: off + len(padded)]
                        a = np.sqrt(sa.active_power(x) / (np.mean(seg ** 2) * 10 ** (snr_db / 10)))
                        mixed = np.clip(np.round(padded + a * seg), -32768, 32767)
                        enh = denoise.wiener_enhance(mixed, denoise.noise_spectrum(
                            mixed[: lead - 3 * 160]))
                        y = enh[lead: lead + len(x)].astype(np.float64)
                    items.append((cmd, wordmatch.mfcc(y)))
                    groups.append(cond)
    m = wordmatch.TemplateMatcher(items, groups=groups)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            m.save(path)
        except OSError as exc:
            log.warning("command templates not cached in %s: %s", path, exc)
    return m


# ------------------------------------------------------------------------------------------
# the recogniser (audio in, commands out; no device)
# ------------------------------------------------------------------------------------------


class CommandRecognizer:
    """Streaming command recognition on 16 kHz mono int16 audio (steps 1-4 of the module doc).

    Feed audio with :meth:`feed`; it returns the commands whose utterance ended in that audio.
    Rejected utterances are kept in :attr:`rejections`.
    """

    def __init__(self, user: UserSettings | None = None, th: SpeechThresholds | None = None, *,
                 engine: str | None = None, min_coverage: float = 0.35,
                 matcher: wordmatch.TemplateMatcher | None | str = "auto",
                 enhance: bool = True, query_lead_frames: int = 30, query_tail_frames: int = 5,
                 classifier: wordnet.WordNet | None | str = "auto") -> None:
        self.user = user or UserSettings()
        self.th = th or SpeechThresholds()
        self.engine, self.reason = make_engine(self.user, engine)
        self.engine_name = self.engine.name
        self.min_coverage = float(min_coverage)
        self.segmenter = EnergySegmenter(SAMPLE_RATE)
        # bounded: a listener runs for hours
        self.rejections: collections.deque[Rejection] = collections.deque(maxlen=1000)
        self.decode_s: collections.deque[float] = collections.deque(maxlen=1000)
        self.self_noise_lsb = 3.0
        self._rng = np.random.default_rng(0)
        if matcher == "auto":
            try:
                matcher = espeak_templates()
            except RecognizerError as exc:
                matcher = None
                self.reason += f"; without command templates ({exc})"
                log.warning("voice commands without templates: %s", exc)
        elif isinstance(matcher, str):
            raise RecognizerError(f"CommandRecognizer: matcher must be 'auto', None or a "
                                  f"TemplateMatcher, got {matcher!r}")
        self.matcher = matcher
        if self.matcher is not None:
            self.reason += (f"; fused with {len(self.matcher.templates)} command templates "
                            f"(MFCC + DTW)")
        if classifier == "auto":
            try:
                classifier = wordnet.WordNet.load()
            except RecognizerError as exc:
                classifier = None
                self.reason += f"; without the command classifier ({exc})"
                log.warning("voice commands without the classifier: %s", exc)
        elif isinstance(classifier, str):
            classifier = wordnet.WordNet.load(classifier)
        self.classifier = classifier
        if self.classifier is not None:
            self.reason += "; verified by the command classifier (MLP, reject class)"
        #: per decoded utterance: decoder text/posterior, template distances (for tuning)
        self.trace: collections.deque[dict[str, Any]] = collections.deque(maxlen=1000)
        self.enhance = bool(enhance)
        self.query_lead_frames = int(query_lead_frames)
        #: audio after the detected offset in the query (10 ms frames; the segmenter keeps
        #: 0.3 s). 30 with ``command_min_s`` 0.05 s (to catch weak words whose offset is
        #: detected early in babble) was tried: more babble commands reached the decision
        #: but false triggers could not be held at 0 on the train split
        self.query_tail_frames = int(query_tail_frames)

    def feed(self, pcm: np.ndarray, *, muted: bool = False,
             speaking_text: str | None = None) -> list[Recognition]:
        out = []
        for seg in self.segmenter.feed(pcm, muted=muted):
            r = self._utterance(*seg, speaking_text=speaking_text)
            if r is not None:
                out.append(r)
        return out

    def flush(self) -> list[Recognition]:
        out = []
        for seg in self.segmenter.flush():
            r = self._utterance(*seg)
            if r is not None:
                out.append(r)
        return out

    def isolate(self, start_s: float, end_s: float, samples: np.ndarray, speech_frames: int,
                muted: bool, pre_frames: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Steps 1-2 of the module doc for one segment of :class:`EnergySegmenter`: None (the
        reason recorded in :attr:`rejections`) unless it is a short utterance said on its own;
        else ``(samples, enhanced)``: the segment with the self-noise floor added, and the
        query part of it, Wiener filtered (what the template matcher and the classifier see:
        from ``query_lead_frames`` before the onset to ``query_tail_frames`` after the
        offset)."""
        dur = speech_frames * EnergySegmenter.frame_s
        if muted:
            self.rejections.append(Rejection("app speaking", start_s, end_s))
            return None
        if dur < self.th.command_min_s:
            self.rejections.append(Rejection(f"too short ({dur:.2f} s)", start_s, end_s))
            return None
        if dur > self.th.command_max_s:
            self.rejections.append(Rejection(f"too long for a command ({dur:.2f} s)",
                                             start_s, end_s))
            return None
        quiet_s = pre_frames * EnergySegmenter.frame_s
        if quiet_s < self.th.command_quiet_before_s:
            # speech (or another utterance) ended only ``quiet_s`` before this onset: a piece
            # of running speech, not a command said on its own (step 2 of the module doc)
            self.rejections.append(Rejection(f"speech {quiet_s:.2f} s before: not said on its "
                                             "own", start_s, end_s))
            return None
        # a microphone never delivers digital silence; files (and synthetic audio) may, and
        # exact zeros upset the recogniser's cepstral mean normalisation: add a self-noise floor
        # of a few LSB (about -80 dBFS)
        noisy = samples.astype(np.float64) + self._rng.normal(0.0, self.self_noise_lsb,
                                                              len(samples))
        samples = np.clip(np.round(noisy), -32768, 32767).astype(np.int16)
        # the noise estimate: the pre-roll up to 20 ms before the onset
        lead = samples[: max(pre_frames - 2, 1) * self.segmenter.n]
        clean = (denoise.wiener_enhance(samples, denoise.noise_spectrum(lead)) if self.enhance
                 else samples)
        hop = self.segmenter.n
        on = max(0, pre_frames - self.query_lead_frames) * hop
        off = min(len(clean), int(round((end_s - start_s) / EnergySegmenter.frame_s)
                                  + self.query_tail_frames) * hop)
        return samples, clean[on:off]

    def _utterance(self, start_s: float, end_s: float, samples: np.ndarray, speech_frames: int,
                   muted: bool, pre_frames: int, speaking_text: str | None = None
                   ) -> Recognition | None:
        dur = speech_frames * EnergySegmenter.frame_s
        t0 = time.perf_counter()
        got_iso = self.isolate(start_s, end_s, samples, speech_frames, muted, pre_frames)
        if got_iso is None:
            return None
        samples, query = got_iso
        text, conf, span = self.engine.decode(samples)
        # one MFCC pass serves the template match and the classifier
        use = self.matcher is not None or self.classifier is not None
        feat = wordmatch.mfcc(query) if use else None
        m = self._match(feat)
        post = (self.classifier.posterior(query, mfcc=feat) if self.classifier is not None
                else None)
        self.decode_s.append(time.perf_counter() - t0)
        self.trace.append({"start_s": start_s, "end_s": end_s, "dur": dur, "text": text,
                           "conf": conf, "span": span, "frames": speech_frames,
                           "dtw": m.command if m else None, "dist": m.distance if m else None,
                           "margin": m.margin if m else None,
                           "dists": m.distances if m else None,
                           "near": m.nearest if m else None, "post": post})
        if m is not None:
            got = self._fuse(text, conf, m, post, start_s, end_s)
            if got is None:
                return None
            cmd, conf = got
            engine = f"{self.engine_name}+templates" + ("+classifier" if post else "")
        else:
            cmd = COMMANDS.get(text) or PARTIAL.get(text)
            engine = self.engine_name
            if cmd is None:
                self.rejections.append(Rejection("not a command", start_s, end_s, text, conf))
                return None
            coverage = span / max(1, speech_frames)
            if self.engine_name == "pocketsphinx" and coverage < self.min_coverage:
                self.rejections.append(Rejection(f"word covers {coverage:.0%} of the utterance",
                                                 start_s, end_s, text, conf))
                return None
            if conf < self.th.command_min_confidence:
                self.rejections.append(Rejection(f"low confidence {conf:.2f}", start_s, end_s,
                                                 text, conf))
                return None
        phrase = next(p for p, c in COMMANDS.items() if c == cmd)
        if speaking_text and phrase.split()[0] in speaking_text.lower():
            self.rejections.append(Rejection("matches the app's own speech", start_s, end_s,
                                             phrase, conf))
            return None
        return Recognition(cmd, conf, end_s, start_s, engine, phrase)

    def _fuse(self, text: str, conf: float, m: wordmatch.Match, post: dict[str, float] | None,
              start_s: float, end_s: float) -> tuple[str, float] | None:
        """:func:`fuse_decision` on this utterance; the rejection (if any) is recorded."""
        dist = (wordmatch.k_mean(m.nearest, self.th.command_template_k) if m.nearest
                else m.distances)
        cmd, c, why = fuse_decision(text, conf, dist, post, self.th)
        if cmd is None:
            self.rejections.append(Rejection(why, start_s, end_s, text, conf))
            return None
        return cmd, c

    def _match(self, feat: np.ndarray | None) -> wordmatch.Match | None:
        """Template match of the MFCCs of the segment's query part (:meth:`isolate`): the word
        may start up to ~25 frames after the detected onset (babble), which is
        ``query_lead_frames`` into the query; the subsequence DTW finds where."""
        if self.matcher is None or feat is None:
            return None
        return self.matcher.match(feat, slack=self.query_lead_frames + 25)


def fuse_decision(text: str, conf: float, dist: dict[str, float],
                  post: dict[str, float] | None, th: SpeechThresholds
                  ) -> tuple[str | None, float, str]:
    """Late fusion of the grammar decoder, the template matcher and the classifier (module doc,
    step 3b): ``(command, confidence in [0, 1], "")`` or ``(None, 0, reason)``.

    ``text``/``conf``: the decoder's word and posterior; ``dist``: per command the template
    distance (mean of the k nearest); ``post``: the classifier's posteriors
    (:mod:`assistant.speech.wordnet`, with ``"reject"``) or None. Per command the fused score is
    ``dist - command_vote_weight * [decoder's word, posterior >= command_vote_min_confidence]
    - command_classifier_weight * ln(posterior)``, a log-linear combination of the experts (the
    product-of-experts rule, Kittler et al. 1998, "On combining classifiers", IEEE TPAMI 20(3),
    Sec. 2.1, with weights). The best command fires unless the classifier's reject posterior is
    at least ``command_classifier_max_reject``, its posterior of the command is below
    ``command_classifier_min_posterior``, the voted template distance exceeds
    ``command_max_distance``, or the fused score leads the next command's by less than
    ``command_min_margin``.
    """
    voted = COMMANDS.get(text) or PARTIAL.get(text)
    if conf < th.command_vote_min_confidence:
        voted = None
    if not dist:
        return None, 0.0, "no templates"
    tmpl = {c: d - (th.command_vote_weight if c == voted else 0.0) for c, d in dist.items()}
    fused = dict(tmpl)
    if post is not None:
        w = th.command_classifier_weight
        fused = {c: d - w * math.log(max(post.get(c, 0.0), 1e-4)) for c, d in tmpl.items()}
    order = sorted(fused, key=fused.__getitem__)
    best = order[0]
    margin = fused[order[1]] - fused[best] if len(order) > 1 else math.inf
    if post is not None:
        p_rej = post.get(wordnet.REJECT, 0.0)
        if p_rej >= th.command_classifier_max_reject:
            return None, 0.0, f"classifier: not a command (reject posterior {p_rej:.2f})"
        if post.get(best, 0.0) < th.command_classifier_min_posterior:
            return None, 0.0, (f"classifier: {best} only at posterior "
                               f"{post.get(best, 0.0):.2f}")
    if tmpl[best] > th.command_max_distance:
        return None, 0.0, f"unlike every command (distance {tmpl[best]:.1f})"
    if margin < th.command_min_margin:
        return None, 0.0, f"{best} or {order[1]}? (margin {margin:.2f})"
    if post is not None:
        return best, float(post.get(best, 0.0)), ""
    # a confidence for display: the margin mapped to [0, 1] (1 = twice the required margin)
    return best, float(min(1.0, margin / (2.0 * max(th.command_min_margin, 1e-6)))), ""


def read_wav_16k(path: str | Path) -> np.ndarray:
    """A 16 kHz mono 16-bit WAV file as int16 samples; RecognizerError otherwise."""
    p = Path(path)
    try:
        with wave.open(str(p), "rb") as w:
            rate, ch, width = w.getframerate(), w.getnchannels(), w.getsampwidth()
            data = w.readframes(w.getnframes())
    except FileNotFoundError as exc:
        raise RecognizerError(f"{p}: audio file not found") from exc
    except (wave.Error, EOFError) as exc:
        raise RecognizerError(f"{p}: not a readable WAV file ({exc})") from exc
    if rate != SAMPLE_RATE or ch != 1 or width != 2:
        raise RecognizerError(
            f"{p}: expected 16 kHz mono 16-bit WAV, got {rate} Hz, {ch} channel(s), "
            f"{8 * width}-bit; convert with `sox IN.wav -r 16000 -c 1 -b 16 OUT.wav`")
    return np.frombuffer(data, dtype=np.int16)


def recognize_samples(pcm: np.ndarray, recognizer: CommandRecognizer,
                      chunk_s: float = 0.1) -> list[Recognition]:
    """Feed int16 samples through ``recognizer`` in microphone-sized chunks."""
    n = int(SAMPLE_RATE * chunk_s)
    out: list[Recognition] = []
    for i in range(0, len(pcm), n):
        out += recognizer.feed(pcm[i:i + n])
    out += recognizer.flush()
    return out


def recognize_file(path: str | Path, user: UserSettings | None = None, *,
                   engine: str | None = None, th: SpeechThresholds | None = None
                   ) -> list[tuple[str, float, float]]:
    """Commands in a 16 kHz mono WAV file as ``(command, confidence, time_s)``."""
    rec = CommandRecognizer(user, th, engine=engine)
    return [(r.command, r.confidence, r.time_s) for r in recognize_samples(read_wav_16k(path),
                                                                           rec)]


# ------------------------------------------------------------------------------------------
# the microphone listener
# ------------------------------------------------------------------------------------------


def _arity(fn: Callable[..., Any]) -> int:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return 2
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return 2
    return sum(1 for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD))


class CommandListener:
    """Listens on the microphone in its own thread and calls ``on_command(name, confidence)``.

    Parameters
    ----------
    user : UserSettings
    on_command : callable, optional
        ``on_command(name, confidence)`` (or ``on_command(name)``); may also be given to
        :meth:`start`.
    engine : {"vosk", "pocketsphinx"}, optional
    th : SpeechThresholds, optional
    speaking : callable, optional
        Returns True while the app is speaking (recognition is muted then, plus
        ``echo_guard_s``).
    current_text : callable, optional
        The text being spoken now (matches of it are ignored).
    device : int or str, optional
        sounddevice input device.

    ``engine_name`` and ``reason`` say which engine runs and why. Construction raises
    RecognizerError when no engine can run; :meth:`start` when there is no microphone.
    """

    def __init__(self, user: UserSettings | None = None,
                 on_command: Callable[..., None] | None = None, *, engine: str | None = None,
                 th: SpeechThresholds | None = None, speaking: Callable[[], bool] | None = None,
                 current_text: Callable[[], str | None] | None = None,
                 device: int | str | None = None) -> None:
        self.user = user or UserSettings()
        self.th = th or SpeechThresholds()
        self.recognizer = CommandRecognizer(self.user, self.th, engine=engine)
        self.engine_name = self.recognizer.engine_name
        self.reason = self.recognizer.reason
        self.on_command = on_command
        self.speaking = speaking
        self.current_text = current_text
        self.device = device
        self.recognitions: list[Recognition] = []
        self.effect_latency_s: list[float] = []
        self._audio: queue.Queue[np.ndarray] = queue.Queue(maxsize=200)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stream: Any = None
        self._t0 = 0.0
        self._samples = 0
        self._quiet_until = 0.0
        self.overflows = 0

    def start(self, on_command: Callable[..., None] | None = None) -> None:
        """Open the microphone and start listening; RecognizerError if there is none."""
        if on_command is not None:
            self.on_command = on_command
        if self.on_command is None:
            raise RecognizerError("CommandListener.start: no on_command callback given")
        try:
            import sounddevice as sd
        except (ImportError, OSError) as exc:
            raise RecognizerError(f"microphone unavailable: sounddevice/PortAudio cannot load "
                                  f"({exc}); install libportaudio2") from exc
        try:
            self._stream = sd.InputStream(samplerate=SAMPLE_RATE, channels=1, dtype="int16",
                                          blocksize=int(SAMPLE_RATE * 0.05), device=self.device,
                                          callback=self._callback)
            self._stream.start()
        except Exception as exc:  # noqa: BLE001 - PortAudio raises its own error types
            raise RecognizerError(f"microphone missing or busy ({exc}); plug in the headset "
                                  "and check `assistant doctor`; running without voice "
                                  "commands") from exc
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="voice-commands", daemon=True)
        self._thread.start()
        log.info("voice commands: %s (%s)", self.engine_name, self.reason)

    def _callback(self, indata: Any, frames: int, time_info: Any, status: Any) -> None:
        try:
            self._audio.put_nowait(np.array(indata[:, 0], dtype=np.int16))
        except queue.Full:
            self.overflows += 1

    def _muted(self) -> bool:
        now = time.monotonic()
        if self.speaking is not None and self.speaking():
            self._quiet_until = now + self.th.echo_guard_s
            return True
        return now < self._quiet_until

    def process(self, pcm: np.ndarray) -> list[Recognition]:
        """Run one chunk of audio through the recogniser and dispatch its commands (used by the
        microphone thread; tests and the benchmark call it directly with file audio)."""
        muted = self._muted()
        text = self.current_text() if self.current_text is not None else None
        got = self.recognizer.feed(pcm, muted=muted, speaking_text=text)
        for r in got:
            self._dispatch(r)
        return got

    def _dispatch(self, r: Recognition) -> None:
        self.recognitions.append(r)
        cb = self.on_command
        if cb is None:
            return
        if _arity(cb) >= 2:
            cb(r.command, r.confidence)
        else:
            cb(r.command)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                pcm = self._audio.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self.process(pcm)
            except Exception:  # noqa: BLE001 - a recogniser hiccup must not end voice control
                log.exception("voice command recognition failed on a chunk")

    def stop(self) -> None:
        self._stop.set()
        if self._stream is not None:
            try:
                self._stream.stop()
                self._stream.close()
            except Exception:  # noqa: BLE001 - closing a dead stream
                log.debug("closing the microphone failed", exc_info=True)
            self._stream = None
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    close = stop


def probe(user: UserSettings | None = None) -> list[tuple[str, bool, str]]:
    """Checks for ``assistant doctor``: recognition engine (and why) and microphone."""
    user = user or UserSettings()
    rows: list[tuple[str, bool, str]] = []
    try:
        eng, why = make_engine(user)
        rows.append(("speech recognition", True, f"{eng.name}: {why}"))
    except RecognizerError as exc:
        rows.append(("speech recognition", False, str(exc)))
    try:
        m = espeak_templates()
        rows.append(("command templates", True,
                     f"{len(m.templates)} templates of {len(m.commands)} commands "
                     f"(espeak-ng voices {', '.join(TEMPLATE_VOICES)}), fused with the decoder"))
    except RecognizerError as exc:
        rows.append(("command templates", False, f"{exc}; the grammar decoder decides alone"))
    try:
        net = wordnet.WordNet.load()
        made = net.meta.get("made", "unknown date")
        n_vo = len(net.meta.get("data", {}).get("voices", []))
        rows.append(("command classifier", True,
                     f"{wordnet.DEFAULT_MODEL.name}: MLP {net.meta.get('hidden', '?')} over "
                     f"{len(net.mean)} features, {len(net.classes)} classes (reject included), "
                     f"trained {made} on {n_vo} espeak-ng voices"))
    except RecognizerError as exc:
        rows.append(("command classifier", False, f"{exc}; templates and decoder decide"))
    try:
        import sounddevice as sd

        dev = sd.query_devices(kind="input")
        sd.check_input_settings(samplerate=SAMPLE_RATE, channels=1, dtype="int16")
        rows.append(("microphone", True, f"{dev['name']} at 16 kHz"))
    except (ImportError, OSError) as exc:
        rows.append(("microphone", False, f"sounddevice/PortAudio cannot load: {exc}"))
    except Exception as exc:  # noqa: BLE001 - PortAudioError / ValueError: no input device
        rows.append(("microphone", False, f"no usable microphone ({exc}); voice commands off"))
    return rows
