"""``assistant run``: assist live with the OAK-D camera (what a user starts in the morning).

Also holds what ``replay`` and ``record`` share: the common options, the speech sink choice,
the voice-command listener, and the optional live view (``--view``: an OpenCV window or a
rerun.io stream, and ``--view-dir`` PNG files; :mod:`assistant.view`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from assistant.app import App, RunReport, default_sink
from assistant.errors import SpeechError
from assistant.pipeline import FrameResult
from assistant.settings import Settings, load_settings
from assistant.types import Announcement, CameraModel, FrameBundle

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------
# shared options
# ------------------------------------------------------------------------------------------


def add_common_args(p: argparse.ArgumentParser, *, profile_default: str | None,
                    voice_default: str = "auto") -> None:
    """Options shared by run / replay / record."""
    p.add_argument("--profile", default=profile_default,
                   help="rig profile name or TOML path"
                   + (" (default: the walk's own calibration)" if profile_default is None
                      else f" (default {profile_default})"))
    p.add_argument("--user", default="default", help="user profile name or TOML path")
    p.add_argument("--override", action="append", default=[], metavar="TOML",
                   help="threshold override file ([thresholds.*] tables); repeatable")
    p.add_argument("--speech", default="console", metavar="SINK",
                   help="console | file:PATH | tts | auto (tts when an engine is present, "
                   "always also printed); default console")
    p.add_argument("--stereo", choices=("auto", "given", "sgbm"), default="auto",
                   help="depth source: given depth/disparity, host stereo matching of the "
                   "rectified pair ('sgbm': in its own thread, pipelined with processing), "
                   "or auto (given, else host matching)")
    p.add_argument("--stereo-method", choices=("bm", "sgbm"), default="bm",
                   help="host matcher for --stereo sgbm: bm = StereoBM (default; more accurate "
                   "and faster on the benchmarks), sgbm = StereoSGBM 3-way")
    p.add_argument("--voice-commands", choices=("auto", "on", "off"), default=voice_default,
                   help="listen for voice commands on the microphone (auto: when the user "
                   f"profile enables them; default {voice_default})")
    p.add_argument("--stdin-commands", action="store_true",
                   help="read commands (pause, resume, stop, repeat, status...) from stdin lines")
    p.add_argument("--view", nargs="?", const="auto", default=None,
                   choices=("auto", "window", "rerun"),
                   help="live view for sighted helpers (depth, edges, stair model): an OpenCV "
                   "window or a rerun.io stream (when the rerun package is installed); "
                   "auto = rerun if installed, else a window; off by default")
    p.add_argument("--show", action="store_true", help="same as --view window")
    p.add_argument("--view-dir", metavar="DIR", default=None,
                   help="write the view of every 15th frame as PNG into DIR")
    p.add_argument("--json", metavar="PATH", default=None,
                   help="write the run report (timings, faults, memory) as JSON")


def settings_from_args(args: argparse.Namespace, rig: Any = None) -> Settings:
    return load_settings(rig if rig is not None else args.profile, args.user,
                         list(args.override))


class TeeSink:
    """Say every announcement to several sinks (e.g. print and speak)."""

    def __init__(self, sinks: list[Any]) -> None:
        from assistant.app import _sink_say

        self.sinks = sinks
        self._says = [_sink_say(s) for s in sinks]

    def say(self, a: Announcement) -> None:
        for fn in self._says:
            try:
                fn(a)
            except Exception:  # noqa: BLE001 - one failing sink must not silence the others
                log.exception("speech sink failed")

    def close(self, timeout_s: float = 2.0) -> None:
        for s in self.sinks:
            c = getattr(s, "close", None)
            if callable(c):
                try:
                    c(timeout_s=timeout_s)
                except TypeError:
                    c()

    def is_speaking(self) -> bool:
        return any(callable(getattr(s, "is_speaking", None)) and s.is_speaking()
                   for s in self.sinks)

    def current_text(self) -> str | None:
        for s in self.sinks:
            fn = getattr(s, "current_text", None)
            if callable(fn) and fn() is not None:
                return fn()
        return None

    def quieter(self) -> None:
        for s in self.sinks:
            if callable(getattr(s, "quieter", None)):
                s.quieter()

    def louder(self) -> None:
        for s in self.sinks:
            if callable(getattr(s, "louder", None)):
                s.louder()


def make_sink(spec: str, settings: Settings | None = None) -> Any:
    """The speech sink for ``--speech``; ``auto`` prints and, where an engine works, speaks."""
    if spec == "auto":
        sinks = [default_sink("console", settings)]
        try:
            sinks.append(default_sink("tts", settings))
        except (ImportError, SpeechError, RuntimeError, OSError) as exc:
            print(f"speech: no speech engine ({exc}); announcements are printed only",
                  file=sys.stderr)
        return TeeSink(sinks) if len(sinks) > 1 else sinks[0]
    if spec == "tts":
        try:
            return default_sink("tts", settings)
        except ImportError as exc:
            raise SpeechError(f"speech engine unavailable: {exc}; use --speech console") from exc
    return default_sink(spec, settings)


class StdinCommands:
    """Commands typed on stdin, one per line (a developer's stand-in for the microphone)."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stdin
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self, callback: Callable[[str], None]) -> None:
        def loop() -> None:
            for line in self.stream:
                if self._stop.is_set():
                    return
                if line.strip():
                    callback(line.strip())

        self._thread = threading.Thread(target=loop, name="stdin-commands", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()


class VoiceCommands:
    """``assistant.speech.commands.CommandListener`` behind the App's ``start(callback)`` /
    ``stop()`` interface, muted while the speaker talks (so the app's own speech never
    triggers a command)."""

    def __init__(self, settings: Settings, sink: Any = None) -> None:
        mod = importlib.import_module("assistant.speech.commands")
        speaking = getattr(sink, "is_speaking", None)
        current = getattr(sink, "current_text", None)
        self.listener = mod.CommandListener(
            settings.user, th=settings.thresholds.speech,
            speaking=speaking if callable(speaking) else None,
            current_text=current if callable(current) else None)
        print(f"voice commands: {self.listener.engine_name} ({self.listener.reason})",
              file=sys.stderr)

    def start(self, callback: Callable[[str], None]) -> None:
        self.listener.start(callback)

    def stop(self) -> None:
        self.listener.stop()


def make_commands(args: argparse.Namespace, settings: Settings, sink: Any = None) -> Any:
    if getattr(args, "stdin_commands", False):
        return StdinCommands()
    mode = getattr(args, "voice_commands", "off")
    if mode == "off" or (mode == "auto" and not settings.user.voice_commands):
        return None
    try:
        return VoiceCommands(settings, sink)
    except Exception as exc:  # noqa: BLE001 - the app runs without voice control, and says so
        msg = f"voice commands unavailable ({type(exc).__name__}: {exc}); running without them"
        print(msg, file=sys.stderr)
        log.warning(msg)
        return None


# ------------------------------------------------------------------------------------------
# developer view (assistant/view.py)
# ------------------------------------------------------------------------------------------


def make_viewer(args: argparse.Namespace, camera: CameraModel
                ) -> Callable[[FrameBundle, FrameResult], None] | None:
    """The live view the options ask for (``--view``, ``--show``, ``--view-dir``), or None."""
    from assistant.view import make_view

    kind = getattr(args, "view", None)
    if getattr(args, "show", False) and kind is None:
        kind = "window"
    return make_view(kind, camera, out_dir=getattr(args, "view_dir", None))


# ------------------------------------------------------------------------------------------
# running an App from a command
# ------------------------------------------------------------------------------------------


def run_app(app: App, args: argparse.Namespace, *, print_report: bool = True) -> RunReport:
    """Run the app with SIGTERM handled like Ctrl-C; print and optionally save the report."""
    old = None
    if threading.current_thread() is threading.main_thread():
        def on_term(signum: int, _frame: object) -> None:
            app.request_stop(f"signal {signum}")
        old = signal.signal(signal.SIGTERM, on_term)
    try:
        report = app.run()
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    if print_report:
        print(report.format(), file=sys.stderr)
    if getattr(args, "json", None):
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report.to_json(), indent=1, default=str) + "\n")
    return report


def configure(p: argparse.ArgumentParser) -> None:
    add_common_args(p, profile_default="oakd-helmet")
    p.add_argument("--record", metavar="OUT", default=None,
                   help="also record the walk into directory OUT while assisting")
    p.add_argument("--record-streams", default="depth,left,imu", metavar="LIST",
                   help="streams to record: depth,disparity,left,right,rgb (default depth,left)")


def parse_streams(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip() and s.strip() != "imu")


def run(args: argparse.Namespace) -> int:
    from assistant.sensing.sources import OakdSource

    settings = settings_from_args(args)
    streams = parse_streams(args.record_streams) if args.record else ("depth", "left")
    src = OakdSource(settings.rig, backoff_s=settings.thresholds.runtime.reconnect_backoff_s,
                     right="right" in streams or args.stereo == "sgbm",
                     rgb="rgb" in streams or settings.rig.has_rgb)
    sink = make_sink(args.speech, settings)
    app = App(settings, src, sink, stereo=args.stereo, stereo_method=args.stereo_method,
              record_to=args.record,
              record_streams=streams, commands=make_commands(args, settings, sink),
              visualize=make_viewer(args, settings.rig.camera), settings_from_source=True)
    report = run_app(app, args)
    return 1 if report.fault_counts.get("camera_failed") else 0
