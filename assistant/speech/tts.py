"""Speech output: pyttsx3 (espeak-ng on Linux) in its own thread, so the pipeline never waits.

The only module that imports :mod:`pyttsx3`. :class:`TtsSpeaker` implements the
:class:`~assistant.speech.sinks.Speaker` protocol: :meth:`~TtsSpeaker.say` puts the announcement
in an :class:`~assistant.speech.queue.AnnouncementQueue` and returns at once; one worker thread
owns the pyttsx3 engine (pyttsx3 engines are not thread safe), synthesises each message to a WAV
file and plays it with an external player (``play`` from sox, else ``aplay``) in a child process,
which is what makes interruption possible: a danger message terminates the player mid-word.
pyttsx3's own espeak playback shells out to ``aplay`` without a way to cut it, so it is not used.

With ``wav_dir`` the speaker writes every message to ``wav_dir/NNNN.wav`` (and plays only if
``play=True``) -- the benchmark's "real engine writing to a file". Every spoken message is logged
in :attr:`TtsSpeaker.spoken` with monotonic timestamps (handed over, synthesis started, audio
ready, playback ended) for the latency benchmark and for the voice-command echo guard.

If the engine is missing or fails, the speaker says so once on stderr, prints each message on
the console instead, and the program keeps running; :func:`probe` reports it to ``doctor``.
"""

from __future__ import annotations

import dataclasses
import logging
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import wave
from pathlib import Path
from typing import Any

from assistant.errors import SpeechError
from assistant.settings import SpeechThresholds, UserSettings
from assistant.speech.queue import AnnouncementQueue
from assistant.types import Announcement

log = logging.getLogger(__name__)

PLAYERS = (("play", ["play", "-q"]), ("aplay", ["aplay", "-q"]))


@dataclasses.dataclass
class Spoken:
    """One message as the engine handled it (monotonic ``time.perf_counter_ns`` clock)."""

    text: str
    priority: int
    topic: str
    handed_ns: int
    synth_start_ns: int = 0
    audio_ready_ns: int = 0
    end_ns: int = 0
    wav: str | None = None
    cut: bool = False
    error: str | None = None


def _driver_name() -> str | None:
    return "espeak" if platform.system() == "Linux" else None


def make_engine(user: UserSettings) -> Any:
    """A configured pyttsx3 engine (rate, volume, voice from the profile).

    Raises SpeechError naming what is missing when pyttsx3 or espeak-ng cannot be used.
    """
    try:
        import pyttsx3
    except ImportError as exc:
        raise SpeechError("pyttsx3 is not installed: `pip install pyttsx3` (and on Linux "
                          "`apt-get install espeak-ng`)") from exc
    try:
        engine = pyttsx3.init(_driver_name())
    except Exception as exc:  # noqa: BLE001 - pyttsx3 raises anything from its drivers
        raise SpeechError(f"the speech engine failed to start ({type(exc).__name__}: {exc}); "
                          "on Linux install espeak-ng (`apt-get install espeak-ng`)") from exc
    if _driver_name() == "espeak":
        # the espeak driver print()s "Audio saved to ..." for every file: route it to the log
        import pyttsx3.drivers.espeak as _drv

        _drv.print = lambda *a, **k: log.debug(" ".join(str(x) for x in a))  # type: ignore
    engine.setProperty("rate", int(user.speech_rate_wpm))
    engine.setProperty("volume", float(user.volume))
    if user.voice:
        try:
            engine.setProperty("voice", user.voice)
        except (ValueError, KeyError) as exc:
            raise SpeechError(f"user profile: voice {user.voice!r} is not known to the speech "
                              f"engine ({exc}); run `espeak-ng --voices` for the names") from exc
    return engine


#: pyttsx3.init() hands every caller the same engine per driver (a process-wide cache), and
#: engines are not thread safe: every synthesis in the process goes through this lock
_ENGINE_LOCK = threading.Lock()


def synthesize(engine: Any, text: str, path: str | Path) -> None:
    """Write ``text`` spoken by ``engine`` to the WAV file ``path`` (blocks until written)."""
    with _ENGINE_LOCK:
        _synthesize(engine, text, Path(path))


def _synthesize(engine: Any, text: str, path: Path) -> None:
    for _attempt in range(2):  # pyttsx3's espeak driver now and then ends a run with no file
        if path.exists():
            path.unlink()
        engine.save_to_file(text, str(path))
        engine.runAndWait()
        if path.exists() and path.stat().st_size > 44:
            return
        log.warning("the speech engine wrote no audio for %r; trying once more", text)
    raise SpeechError(f"the speech engine wrote no audio to {path} for {text!r}")


def find_player() -> list[str] | None:
    """The command line of an audio player for WAV files (sox ``play`` or ``aplay``)."""
    for exe, cmd in PLAYERS:
        if shutil.which(exe):
            return list(cmd)
    return None


def wav_duration_s(path: str | Path) -> float:
    with wave.open(str(path), "rb") as w:
        return w.getnframes() / float(w.getframerate())


class TtsSpeaker:
    """The real speaker (see the module docstring).

    Parameters
    ----------
    user : UserSettings, optional
        Voice, rate and volume (defaults if omitted).
    th : SpeechThresholds, optional
        ``stale_after_s`` and ``volume_step``.
    wav_dir : path, optional
        Keep every message as ``wav_dir/NNNN.wav``.
    play : bool
        Play messages through the audio player (default True; False with ``wav_dir`` only
        writes files).
    """

    def __init__(self, user: UserSettings | None = None, th: SpeechThresholds | None = None, *,
                 wav_dir: str | Path | None = None, play: bool = True) -> None:
        self.user = user or UserSettings()
        self.th = th or SpeechThresholds()
        self.queue = AnnouncementQueue(self.th.stale_after_s)
        self.wav_dir = Path(wav_dir) if wav_dir is not None else None
        if self.wav_dir is not None:
            self.wav_dir.mkdir(parents=True, exist_ok=True)
        self.play = play
        self.volume = float(self.user.volume)
        self.spoken: list[Spoken] = []
        self.engine_error: str | None = None
        self.player_error: str | None = None
        self.speaking = threading.Event()
        self.last_end_ns = 0
        self.warmup_ms = 0.0
        self._current: Spoken | None = None
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._volume_dirty = False
        self._lock = threading.Lock()
        self._tmp = tempfile.TemporaryDirectory(prefix="assistant-tts-")
        self._n = 0
        self._thread = threading.Thread(target=self._run, name="tts", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)

    # --- the Speaker protocol ------------------------------------------------------------------

    def say(self, a: Announcement) -> None:
        """Queue ``a``; an interrupting message cuts a less urgent one being spoken."""
        interrupt = self.queue.put(a)
        cur = self._current
        if interrupt and cur is not None and cur.priority > a.priority:
            self._cut.set()

    def interrupt(self) -> None:
        self.queue.clear()
        if self._current is not None:
            self._cut.set()

    def close(self, timeout_s: float = 5.0) -> None:
        """Finish the message being spoken (and what is queued, up to ``timeout_s``), then stop."""
        deadline = time.monotonic() + timeout_s
        while (len(self.queue) or self._current is not None) and time.monotonic() < deadline \
                and self._thread.is_alive():
            time.sleep(0.02)
        self._stop.set()
        self._thread.join(max(0.1, deadline - time.monotonic()))
        self._tmp.cleanup()

    # --- volume -----------------------------------------------------------------------------

    def set_volume(self, volume: float) -> float:
        with self._lock:
            self.volume = min(1.0, max(0.0, float(volume)))
            self._volume_dirty = True
        return self.volume

    def change_volume(self, delta: float) -> float:
        return self.set_volume(self.volume + delta)

    def quieter(self) -> float:
        return self.change_volume(-self.th.volume_step)

    def louder(self) -> float:
        return self.change_volume(self.th.volume_step)

    def is_speaking(self) -> bool:
        """True while a message is being synthesised or played (for the echo guard)."""
        return self.speaking.is_set()

    def current_text(self) -> str | None:
        """The text being spoken now (for the voice-command echo guard), or None."""
        cur = self._current
        return cur.text if cur is not None else None

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until nothing is queued or being spoken (tests, ``assistant say``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not len(self.queue) and self._current is None:
                return True
            time.sleep(0.01)
        return False

    # --- the worker -------------------------------------------------------------------------

    def _run(self) -> None:
        engine = None
        try:
            engine = make_engine(self.user)
        except SpeechError as exc:
            self.engine_error = str(exc)
            print(f"speech output unavailable: {exc}. Announcements are printed here instead.",
                  file=sys.stderr, flush=True)
        if engine is not None:
            # pre-warm: the first synthesis loads the voice and phoneme tables (~100-170 ms);
            # pay it now, not on the first staircase
            t0 = time.perf_counter_ns()
            try:
                synthesize(engine, "ready", Path(self._tmp.name) / "warm.wav")
            except SpeechError as exc:
                log.warning("speech engine pre-warm failed: %s", exc)
            self.warmup_ms = (time.perf_counter_ns() - t0) / 1e6
        self._ready.set()
        player = find_player() if self.play else None
        if self.play and player is None:
            self.player_error = "no audio player found (install sox or alsa-utils)"
            print(f"speech output: {self.player_error}; messages are synthesised but not played",
                  file=sys.stderr, flush=True)
        while not self._stop.is_set():
            a = self.queue.get(0.05, now_ns=None)
            if a is None:
                continue
            rec = Spoken(a.text, a.priority, a.topic, time.perf_counter_ns())
            self._current = rec
            self._cut.clear()
            self.speaking.set()
            try:
                if engine is None:
                    rec.synth_start_ns = rec.audio_ready_ns = time.perf_counter_ns()
                    print(f"(say) {a.text}", flush=True)
                else:
                    self._speak(engine, a, rec, player)
            except Exception as exc:  # noqa: BLE001 - the engine failing must not stop the app
                rec.error = f"{type(exc).__name__}: {exc}"
                if self.engine_error is None:
                    self.engine_error = rec.error
                    print(f"speech output failed ({rec.error}); printing instead: {a.text}",
                          file=sys.stderr, flush=True)
                else:
                    print(f"(say) {a.text}", flush=True)
            finally:
                rec.end_ns = time.perf_counter_ns()
                self.last_end_ns = rec.end_ns
                self.spoken.append(rec)
                self._current = None
                self.speaking.clear()

    def _speak(self, engine: Any, a: Announcement, rec: Spoken,
               player: list[str] | None) -> None:
        with self._lock:
            if self._volume_dirty:
                engine.setProperty("volume", self.volume)
                self._volume_dirty = False
        self._n += 1
        if self.wav_dir is not None:
            path = self.wav_dir / f"{self._n:04d}.wav"
        else:
            path = Path(self._tmp.name) / f"{self._n % 4}.wav"
        rec.synth_start_ns = time.perf_counter_ns()
        synthesize(engine, a.text, path)
        rec.audio_ready_ns = time.perf_counter_ns()
        rec.wav = str(path) if self.wav_dir is not None else None
        if player is None or self._cut.is_set():
            rec.cut = self._cut.is_set()
            return
        try:
            proc = subprocess.Popen([*player, str(path)], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        except OSError as exc:
            self.player_error = f"{player[0]} failed to start: {exc}"
            print(f"speech output: {self.player_error}", file=sys.stderr, flush=True)
            return
        while proc.poll() is None:
            if self._cut.wait(0.01):
                proc.terminate()
                rec.cut = True
                proc.wait(2.0)
                break
        if proc.returncode not in (0, None) and not rec.cut and self.player_error is None:
            err = (proc.stderr.read() if proc.stderr else b"").decode(errors="replace").strip()
            last = err.splitlines()[-1] if err else ""
            self.player_error = f"{player[0]} exited {proc.returncode}: {last}"
            print(f"speech output: cannot play audio ({self.player_error}); "
                  "check the headset / sound device", file=sys.stderr, flush=True)
        if proc.stderr:
            proc.stderr.close()


#: the name the runtime (assistant/app.py) looks for
TtsSink = TtsSpeaker


def say_once(text: str, user: UserSettings | None = None, to: str | Path | None = None) -> float:
    """Speak ``text`` once (or write it to the WAV file ``to``); returns its duration, seconds.

    Raises SpeechError when the engine is missing or the audio cannot be played.
    """
    user = user or UserSettings()
    engine = make_engine(user)
    if to is not None:
        out = Path(to)
        if out.parent and not out.parent.exists():
            raise SpeechError(f"{out.parent}: folder does not exist")
        synthesize(engine, text, out)
        return wav_duration_s(out)
    player = find_player()
    if player is None:
        raise SpeechError("no audio player found: install sox (`play`) or alsa-utils "
                          "(`aplay`), or write to a file with --to OUT.wav")
    with tempfile.TemporaryDirectory(prefix="assistant-say-") as tmp:
        path = Path(tmp) / "say.wav"
        synthesize(engine, text, path)
        res = subprocess.run([*player, str(path)], capture_output=True, timeout=120)
        if res.returncode != 0:
            raise SpeechError(f"{player[0]} could not play the audio (exit {res.returncode}: "
                              f"{res.stderr.decode(errors='replace').strip()[-200:]}); check the "
                              "headset / sound device, or use --to OUT.wav")
        return wav_duration_s(path)


def probe(user: UserSettings | None = None) -> list[tuple[str, bool, str]]:
    """Checks for ``assistant doctor``: engine, synthesis, audio player and device."""
    user = user or UserSettings()
    rows: list[tuple[str, bool, str]] = []
    try:
        engine = make_engine(user)
    except SpeechError as exc:
        return [("speech engine", False, str(exc))]
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        version = _version("pyttsx3")
    except PackageNotFoundError:  # pragma: no cover - make_engine imported it
        version = "?"
    voice = engine.getProperty("voice")
    rows.append(("speech engine", True, f"pyttsx3 {version}, driver {_driver_name() or 'default'}"
                 f", voice {voice}, {user.speech_rate_wpm} wpm"))
    with tempfile.TemporaryDirectory(prefix="assistant-probe-") as tmp:
        path = Path(tmp) / "probe.wav"
        t0 = time.perf_counter()
        try:
            synthesize(engine, "stairs down", path)
            ms = (time.perf_counter() - t0) * 1e3
            rows.append(("speech synthesis", True,
                         f"'stairs down' in {ms:.0f} ms ({wav_duration_s(path):.2f} s of audio)"))
        except SpeechError as exc:
            rows.append(("speech synthesis", False, str(exc)))
    player = find_player()
    if player is None:
        rows.append(("audio playback", False, "no audio player: install sox or alsa-utils"))
    else:
        try:
            res = subprocess.run([player[0], "-q", "-n", "synth", "0.05", "sine", "440", "vol",
                                  "0"] if player[0] == "play" else [*player, "/dev/null"],
                                 capture_output=True, timeout=5)
            ok = res.returncode == 0
            detail = (f"{player[0]} plays on the default sound device" if ok else
                      f"{player[0]} cannot open a sound device: "
                      f"{(res.stderr.decode(errors='replace').strip().splitlines() or [''])[-1]}")
        except (subprocess.TimeoutExpired, OSError) as exc:
            ok, detail = False, f"{player[0]} failed: {exc}"
        rows.append(("audio playback", ok, detail))
    return rows
