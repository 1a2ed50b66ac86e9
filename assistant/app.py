"""The threaded runtime: capture -> processing -> speech, with commands, recording and a watchdog.

``App(settings, source, sink).run()`` is what ``assistant run``, ``replay`` and ``record`` call;
they differ only in the source (camera or walk), the pacing and the sink.

Threads and queues (all bounded)
--------------------------------
- **capture** iterates the source. Each frame goes into a one-slot mailbox
  (:class:`LatestSlot`): with a *live* source (camera, realtime replay) a new frame replaces
  one that was not yet taken -- the latest frame wins and a slow frame is dropped (counted),
  never queued. With a non-live source (``replay --fast``) capture waits for the slot, so nothing
  is dropped. The frame is also offered to the recorder's queue without blocking: when the disk
  cannot keep up the frame is dropped from the recording and counted in its metadata.
- **stereo** (only with ``stereo="sgbm"``: host matching of the raw rectified pair) matches
  frame n+1 while processing runs frame n (OpenCV releases the GIL, so on two cores the two
  overlap), through a second one-slot mailbox with the same latest-wins rule; the pipeline then
  receives the disparity as if the camera had sent it (exactly what its own host matching would
  compute, :func:`assistant.pipeline.host_stereo`).
- **processing** takes the newest frame, runs :meth:`Pipeline.process` and hands the
  announcements to speech. Voice commands and runtime events reach the pipeline through a queue
  drained by this thread only (the pipeline is single-threaded). An exception on one frame is
  logged with the frame index and the run continues.
- **speech** takes announcements (priority queue, newest per topic) to the sink.
- **recorder** (when recording) writes frames with :class:`~assistant.sensing.walk.WalkWriter`;
  on a full disk (``OSError``) it stops recording, says so, and the app keeps assisting.
- **commands**: the voice command listener calls :meth:`App.command`.
- **watchdog** notices when frames stop arriving for ``frame_timeout_s`` (says so once per
  outage), a processing step that hangs, and samples the resident set size (memory curve).

Shutdown (Ctrl-C, the "stop" command, the end of a walk) sets one event; every loop waits with a
timeout of at most 0.1 s, the source and the listener are closed, the recorder commits its last
complete frame and closes the walk, and threads are joined within ``shutdown_timeout_s``.

Faults are collected in :attr:`App.faults` (time, frame, kind, detail) and announced on the
``system`` topic: camera lost / back, frames stopped, IMU missing (once per outage), recording
stopped (disk full), processing errors (logged, not spoken), corrupt recorded frames (logged).

Memory stays fixed however long the app runs (a device on for hours): per-stage timings and
frame latencies are kept as :class:`Reservoir` summaries -- exact count, mean and maximum, and
percentiles from a uniform random sample of at most ``RESERVOIR_SIZE`` values per stage, drawn
with reservoir sampling (J. S. Vitter, "Random Sampling with a Reservoir", ACM Trans. Math.
Software 11(1), 1985, Sec. 2, Algorithm R), preallocated when the stage first reports; the
fault and announcement logs keep their most recent ``MAX_FAULTS`` / ``MAX_ANNOUNCEMENTS``
entries (fault *counts* stay exact); the memory curve keeps every other sample once it holds
``MAX_RSS_SAMPLES``.
"""

from __future__ import annotations

import heapq
import importlib
import itertools
import logging
import math
import queue
import random
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from assistant.errors import AssistantError
from assistant.pipeline import FrameResult, Pipeline
from assistant.sensing.sources import FrameSource, SourceFault
from assistant.settings import Settings
from assistant.types import Announcement, FrameBundle

log = logging.getLogger(__name__)

#: Spoken texts of the runtime's own system messages (kind -> text, priority, interrupt).
SYSTEM_MESSAGES: dict[str, tuple[str, int, bool]] = {
    "started": ("assistant started", 3, False),
    "stopping": ("assistant stopping", 3, False),
    "paused": ("paused", 2, True),
    "resumed": ("resumed", 2, True),
    "camera_lost": ("camera lost", 0, True),
    "camera_back": ("camera back", 1, True),
    "camera_failed": ("camera failed, assistance stopped", 0, True),
    "frames_stopped": ("no camera images", 0, True),
    "imu_missing": ("motion sensor missing, using the ground", 2, False),
    "disk_full": ("recording stopped, disk full", 2, False),
    "record_failed": ("recording stopped", 2, False),
    "mic_missing": ("microphone missing, voice commands off", 3, False),
}


#: Values sampled per stage timing / for the latency (:class:`Reservoir`; 64 KB each).
RESERVOIR_SIZE = 8192
#: Fault records and announcements kept in memory (the older half is discarded beyond this;
#: fault counts stay exact). About 0.5 KB per fault record.
MAX_FAULTS = 10_000
MAX_ANNOUNCEMENTS = 10_000
#: Memory-curve samples kept (every other one is dropped beyond this: the whole run, coarser).
MAX_RSS_SAMPLES = 2048


class Reservoir:
    """Fixed-memory summary of a stream of values (a stage's milliseconds per frame).

    The count, sum and maximum are exact; percentiles come from a uniform random sample of at
    most ``capacity`` of the values, kept by reservoir sampling (Vitter 1985, Sec. 2, Algorithm
    R: the first ``capacity`` values fill the reservoir; value number ``t > capacity`` replaces
    a random slot with probability ``capacity / t``). Up to ``capacity`` values the percentiles
    are therefore exact. The buffer is allocated once, so memory does not grow with the run.

    Parameters
    ----------
    capacity : int
        Values kept (8 bytes each).
    seed : int
        Of the replacement choices (reproducible reports).
    """

    __slots__ = ("_buf", "_max", "_rng", "_sum", "capacity", "n")

    def __init__(self, capacity: int = RESERVOIR_SIZE, seed: int = 0) -> None:
        if capacity < 1:
            raise ValueError(f"Reservoir: capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self._buf = np.zeros(self.capacity, np.float64)
        self._rng = random.Random(seed)
        self.n = 0
        self._sum = 0.0
        self._max = -math.inf

    def add(self, value: float) -> None:
        """Count ``value`` (not thread-safe: one writer)."""
        v = float(value)
        n = self.n
        if n < self.capacity:
            self._buf[n] = v
        else:
            j = self._rng.randrange(n + 1)  # Algorithm R: uniform over the n + 1 values seen
            if j < self.capacity:
                self._buf[j] = v
        self.n = n + 1
        self._sum += v
        if v > self._max:
            self._max = v

    def __len__(self) -> int:
        return self.n

    @property
    def sample(self) -> np.ndarray:
        """The values kept (all of them while ``n <= capacity``), a copy."""
        return self._buf[: min(self.n, self.capacity)].copy()

    def summary(self, ps: tuple[float, ...] = (50, 95, 99)) -> dict[str, float]:
        """Like :func:`percentiles`, with the exact ``max`` and ``mean`` of every value."""
        out = percentiles(self.sample, ps)
        if self.n:
            out["max"] = self._max
            out["mean"] = self._sum / self.n
        return out


def _append_bounded(items: list, item: Any, cap: int) -> None:
    """Append, discarding the older half first when ``cap`` items are kept."""
    if len(items) >= cap:
        del items[: cap // 2]
    items.append(item)


def system_text(kind: str, language: str = "en") -> str:
    """The words for a system event: the speech templates' phrase when
    ``assistant/speech/templates.py`` has one for ``kind`` in ``language``, else the runtime's
    English text in :data:`SYSTEM_MESSAGES`."""
    try:
        from assistant.speech import templates
    except ImportError:
        return SYSTEM_MESSAGES[kind][0]
    try:
        return templates.phrase(language, kind)
    except (KeyError, IndexError, AttributeError):
        return SYSTEM_MESSAGES[kind][0]
    except AssistantError:  # no table for the language: say it in English rather than not
        return SYSTEM_MESSAGES[kind][0]


def system_announcement(kind: str, timestamp_ns: int, language: str = "en") -> Announcement:
    """The runtime's own announcement for a system event (topic ``system``)."""
    _text, prio, interrupt = SYSTEM_MESSAGES[kind]
    return Announcement(timestamp_ns=timestamp_ns, topic="system", priority=prio,
                        text=system_text(kind, language), interrupt=interrupt)


# ------------------------------------------------------------------------------------------
# small thread-safe building blocks
# ------------------------------------------------------------------------------------------


class LatestSlot:
    """A one-item mailbox. ``put(x)`` replaces an untaken item (counted in ``dropped``);
    ``put(x, wait=True)`` waits until the slot is empty instead (or ``stop`` is set)."""

    def __init__(self, stop: threading.Event) -> None:
        self._cv = threading.Condition()
        self._item: Any = None
        self._has = False
        self._stop = stop
        self.dropped = 0

    def put(self, item: Any, *, wait: bool = False) -> bool:
        with self._cv:
            if wait:
                while self._has and not self._stop.is_set():
                    self._cv.wait(0.1)
                if self._stop.is_set():
                    return False
            elif self._has:
                self.dropped += 1
            self._item, self._has = item, True
            self._cv.notify_all()
            return True

    def get(self, timeout: float) -> tuple[bool, Any]:
        with self._cv:
            if not self._has:
                self._cv.wait(timeout)
            if not self._has:
                return False, None
            item, self._item, self._has = self._item, None, False
            self._cv.notify_all()
            return True, item

    def pending(self) -> bool:
        with self._cv:
            return self._has


class AnnouncementQueue:
    """Priority queue for speech: lowest ``priority`` first (oldest first among equals), only the
    newest item per topic is kept (routine updates never queue up behind each other), bounded."""

    def __init__(self, maxsize: int = 16) -> None:
        self._cv = threading.Condition()
        self._by_topic: dict[str, tuple[int, int, Announcement]] = {}
        self._seq = itertools.count()
        self.maxsize = maxsize
        self.replaced = 0

    @staticmethod
    def key(a: Announcement) -> str:
        """Routine topics keep their newest message; each distinct system message (camera lost,
        camera back, ...) is its own slot so none replaces another."""
        return f"system:{a.text}" if a.topic == "system" else a.topic

    def put(self, a: Announcement) -> None:
        k = self.key(a)
        with self._cv:
            if k in self._by_topic:
                self.replaced += 1
            self._by_topic[k] = (a.priority, next(self._seq), a)
            while len(self._by_topic) > self.maxsize:
                worst = max(self._by_topic.items(), key=lambda kv: (kv[1][0], -kv[1][1]))
                del self._by_topic[worst[0]]
                self.replaced += 1
            self._cv.notify_all()

    def get(self, timeout: float) -> Announcement | None:
        with self._cv:
            if not self._by_topic:
                self._cv.wait(timeout)
            if not self._by_topic:
                return None
            topic = heapq.nsmallest(1, self._by_topic, key=lambda t: self._by_topic[t][:2])[0]
            return self._by_topic.pop(topic)[2]

    def __len__(self) -> int:
        with self._cv:
            return len(self._by_topic)


class PrintSink:
    """Announcements as lines ``[t s] (priority) topic: text`` (t: wall time since the sink
    was made) -- the fallback used only while ``assistant/speech/sinks.py`` is not there."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stdout
        self.t0 = time.monotonic()
        self.said: list[Announcement] = []

    def say(self, a: Announcement) -> None:
        self.said.append(a)
        t = time.monotonic() - self.t0
        print(f"[{t:8.2f} s] ({a.priority}) {a.topic}: {a.text}", file=self.stream, flush=True)

    def close(self) -> None:
        self.stream.flush()


def _sink_say(sink: Any) -> Callable[[Announcement], None]:
    for name in ("say", "speak", "emit", "put", "__call__"):
        fn = getattr(sink, name, None)
        if callable(fn):
            return fn
    raise TypeError(f"speech sink {type(sink).__name__} has no say()/speak()/emit() method")


# ------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------


def percentiles(values: Any, ps: tuple[float, ...] = (50, 95, 99)) -> dict[str, float]:
    """``{"p50": ..., "p95": ..., "p99": ..., "max": ..., "mean": ...}`` (NaN when empty)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {**{f"p{int(p)}": math.nan for p in ps}, "max": math.nan, "mean": math.nan}
    out = {f"p{int(p)}": float(np.percentile(v, p)) for p in ps}
    out["max"] = float(v.max())
    out["mean"] = float(v.mean())
    return out


@dataclass
class RunReport:
    """What happened during a run (printed by replay, written by the benchmarks)."""

    frames_in: int = 0
    frames_processed: int = 0
    frames_dropped: int = 0
    record_frames: int = 0
    record_dropped: int = 0
    record_path: str | None = None
    record_stopped: str | None = None
    wall_s: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)
    stage_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    faults: list[dict] = field(default_factory=list)
    fault_counts: dict[str, int] = field(default_factory=dict)
    announcements: list[tuple[float, int, str, str]] = field(default_factory=list)
    rss_mb: list[tuple[float, float]] = field(default_factory=list)
    stage_status: dict[str, str] = field(default_factory=dict)
    stopped_by: str = ""
    live: bool = True

    @property
    def fps(self) -> float:
        return self.frames_processed / self.wall_s if self.wall_s > 0 else 0.0

    def format(self) -> str:
        """A human-readable summary with the per-stage timing table."""
        lines = [f"frames: {self.frames_in} in, {self.frames_processed} processed, "
                 f"{self.frames_dropped} dropped (slow), {self.wall_s:.1f} s wall, "
                 f"{self.fps:.1f} frames/s; stopped by {self.stopped_by or 'end of input'}"]
        lat = self.latency_ms
        if lat:
            what = ("frame arrival -> decision" if self.live else
                    "frame taken on demand -> decision (--fast: no waiting for the sensor)")
            lines.append(f"latency ({what}) ms: p50 {lat['p50']:.1f}  "
                         f"p95 {lat['p95']:.1f}  p99 {lat['p99']:.1f}  max {lat['max']:.1f}")
        if self.stage_ms:
            lines.append(f"{'stage':<24}{'n':>7}{'p50 ms':>9}{'p95 ms':>9}{'max ms':>9}"
                         f"{'mean ms':>9}")
            for name, st in sorted(self.stage_ms.items(), key=lambda kv: kv[0] != "total"):
                lines.append(f"{name:<24}{int(st['n']):>7}{st['p50']:>9.1f}{st['p95']:>9.1f}"
                             f"{st['max']:>9.1f}{st['mean']:>9.1f}")
        absent = {k: v for k, v in self.stage_status.items() if v != "ok"}
        if absent:
            lines.append("stages absent: " + "; ".join(f"{k} ({v})" for k, v in absent.items()))
        if self.record_path:
            lines.append(f"recording {self.record_path}: {self.record_frames} frames written, "
                         f"{self.record_dropped} dropped"
                         + (f"; stopped: {self.record_stopped}" if self.record_stopped else ""))
        if self.fault_counts:
            lines.append("faults: " + ", ".join(f"{k} x{v}" for k, v in
                                                 sorted(self.fault_counts.items())))
        if self.rss_mb:
            lines.append(f"memory (RSS MB): start {self.rss_mb[0][1]:.0f}, "
                         f"max {max(r for _, r in self.rss_mb):.0f}, end {self.rss_mb[-1][1]:.0f}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {
            "frames_in": self.frames_in, "frames_processed": self.frames_processed,
            "frames_dropped": self.frames_dropped, "wall_s": self.wall_s, "fps": self.fps,
            "latency_ms": self.latency_ms, "stage_ms": self.stage_ms,
            "fault_counts": self.fault_counts, "faults": self.faults[:500],
            "n_faults": len(self.faults), "record_path": self.record_path,
            "record_frames": self.record_frames, "record_dropped": self.record_dropped,
            "record_stopped": self.record_stopped, "rss_mb": self.rss_mb,
            "stage_status": self.stage_status, "stopped_by": self.stopped_by,
            "live": self.live, "n_announcements": len(self.announcements),
            "announcements": self.announcements[:500],
        }


def _rss_mb() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except Exception:  # noqa: BLE001 - memory sampling is optional
        return math.nan


# ------------------------------------------------------------------------------------------
# recorder
# ------------------------------------------------------------------------------------------


class Recorder:
    """Writes frames in its own thread from a bounded queue; never blocks the caller.

    Parameters
    ----------
    writer_factory : callable () -> WalkWriter-like
        Object with ``add_frame(frame)``, ``count_dropped(n)``, ``close()``.
    path : str or Path
        For messages.
    on_stop : callable (kind, detail)
        Called (from the recorder thread) when recording stops because of an error
        (``disk_full`` for ENOSPC / EDQUOT, else ``record_failed``).
    maxsize : int
        Frames buffered before new ones are dropped (about 4 s at 15 fps by default).
    """

    def __init__(self, writer_factory: Callable[[], Any], path: str | Path,
                 on_stop: Callable[[str, str], None], maxsize: int = 64) -> None:
        self.path = str(path)
        self._writer = writer_factory()
        self._q: queue.Queue[FrameBundle | None] = queue.Queue(maxsize=maxsize)
        self._on_stop = on_stop
        self._lock = threading.Lock()
        self._dropped_pending = 0
        self.dropped = 0
        self.written = 0
        self.stopped: str | None = None
        self._active = True
        self._abort = False
        self._writer_closed = False
        self._thread = threading.Thread(target=self._loop, name="recorder", daemon=True)
        self._thread.start()

    @property
    def active(self) -> bool:
        return self._active

    def _count_drop(self, n: int = 1) -> None:
        with self._lock:
            self._dropped_pending += n
            self.dropped += n

    def offer(self, frame: FrameBundle) -> None:
        """Queue a frame for writing, or drop (and count) it when the queue is full."""
        if not self._active:
            return
        try:
            self._q.put_nowait(frame)
        except queue.Full:
            self._count_drop()

    def _flush_dropped(self) -> None:
        with self._lock:
            n, self._dropped_pending = self._dropped_pending, 0
        if n:
            self._writer.count_dropped(n)

    def _loop(self) -> None:
        from assistant.errors import WalkFormatError

        while True:
            item = self._q.get()
            if item is None:
                return
            if not self._active:
                continue
            if self._abort:
                self._count_drop()
                continue
            try:
                self._flush_dropped()
                self._writer.add_frame(item)
                self.written += 1
            except OSError as exc:
                full = getattr(exc, "errno", None) in (28, 122)  # ENOSPC, EDQUOT
                self._stop_recording("disk_full" if full else "record_failed",
                                     f"{self.path}: frame {item.index}: {exc}")
            except WalkFormatError as exc:
                # this frame lacks a declared stream or has the wrong size: skip it, keep going
                log.warning("recording: frame %d not written: %s", item.index, exc)
                self._count_drop()

    def _stop_recording(self, kind: str, detail: str) -> None:
        self._active = False
        self.stopped = detail
        try:
            self._writer.close()
        except Exception:  # noqa: BLE001 - e.g. the disk is full; committed frames stay valid
            log.warning("closing the recording after %s failed; the frames written so far "
                        "remain readable", kind, exc_info=True)
        self._writer_closed = True
        self._on_stop(kind, detail)

    def close(self, timeout: float = 1.0) -> None:
        """Stop taking frames, write what is queued within ``timeout`` (the rest is dropped and
        counted), and close the walk so it opens cleanly."""
        deadline = time.monotonic() + timeout
        if self._thread.is_alive():
            try:
                self._q.put(None, timeout=max(0.0, deadline - time.monotonic()) * 0.7)
            except queue.Full:
                self._abort = True
                self._q.put(None)
            self._thread.join(max(0.0, deadline - time.monotonic()))
            if self._thread.is_alive():
                self._abort = True
                self._thread.join(0.5)
        if self._thread.is_alive():
            log.warning("%s: the recorder is stuck writing a frame; the walk is left unclosed "
                        "(it replays up to its last complete frame)", self.path)
            return
        self._active = False
        if not self._writer_closed:
            try:
                self._flush_dropped()
                self._writer.close()
            except Exception:  # noqa: BLE001
                log.exception("closing the recording %s failed", self.path)
            self._writer_closed = True


# ------------------------------------------------------------------------------------------
# the app
# ------------------------------------------------------------------------------------------


def default_sink(spec: str = "console", settings: Settings | None = None) -> Any:
    """A speech sink from a spec: ``console``, ``file:PATH`` or ``tts``.

    ``console`` / ``file:`` are :mod:`assistant.speech.sinks` (``FileSink`` records what a
    speaker at the profile's rate would have said, and when); ``tts`` is
    :class:`assistant.speech.tts.TtsSpeaker` with the profile's voice. While ``sinks.py`` is not
    built, ``console`` / ``file:`` fall back to :class:`PrintSink` (and log that they do).
    """
    kind, _, arg = spec.partition(":")
    user = settings.user if settings is not None else None
    sth = settings.thresholds.speech if settings is not None else None
    rate = float(user.speech_rate_wpm) if user is not None else 175.0
    if kind == "tts":
        tts = importlib.import_module("assistant.speech.tts")
        cls = getattr(tts, "TtsSpeaker", None)
        if cls is None:
            raise ImportError("assistant.speech.tts has no TtsSpeaker")
        return cls(user, sth)
    try:
        sinks = importlib.import_module("assistant.speech.sinks")
    except ModuleNotFoundError as exc:
        if exc.name not in ("assistant.speech.sinks", "assistant.speech"):
            raise
        sinks = None
    if kind == "console":
        cls = getattr(sinks, "ConsoleSink", None) if sinks else None
        if cls is not None:
            return cls()
        log.warning("assistant/speech/sinks.py is not built: printing announcements")
        return PrintSink(sys.stdout)
    if kind == "file":
        if not arg:
            raise ValueError("speech sink 'file:' needs a path, e.g. file:out/said.jsonl")
        cls = getattr(sinks, "FileSink", None) if sinks else None
        if cls is not None:
            return cls(arg, rate_wpm=rate)
        log.warning("assistant/speech/sinks.py is not built: writing announcements as text")
        return PrintSink(open(arg, "w", encoding="utf-8"))  # noqa: SIM115 - closed by sink
    raise ValueError(f"unknown speech sink {spec!r}; use console, file:PATH or tts")


class App:
    """The runtime. Build it, call :meth:`run` (blocks until done), read the report.

    Parameters
    ----------
    settings : Settings
    source : FrameSource
    sink : object
        Speech sink with ``say(Announcement)`` (or ``speak`` / ``emit``), optional ``close()``.
    pipeline : Pipeline, optional
        Default: ``Pipeline(settings, stereo=stereo)``.
    record_to : path, optional
        Record a walk there while assisting (see :class:`Recorder`).
    record_streams : tuple of str
        Streams to record.
    commands : object, optional
        Voice command listener with ``start(callback)`` and ``stop()``; the callback gets the
        command name (``pause``, ``resume``, ``stop``, ``repeat``, ``status``, ...).
    assist : bool
        False runs capture and recording only (``assistant record --no-assist``).
    visualize : callable, optional
        Called from its own thread with (frame, result) of the latest processed frame.
    stereo : {"auto", "given", "sgbm"}
        Depth source of the pipeline the app builds; ``"sgbm"`` runs host stereo matching in
        the app's own stereo thread, pipelined with processing.
    stereo_method : {"bm", "sgbm"}
        Matcher of that stereo thread (:func:`assistant.pipeline.host_stereo`).
    """

    def __init__(self, settings: Settings, source: FrameSource, sink: Any, *,
                 pipeline: Pipeline | None = None, stereo: str = "auto",
                 record_to: str | Path | None = None,
                 record_streams: tuple[str, ...] = ("depth", "left"),
                 record_overwrite: bool = False,
                 writer_factory: Callable[[], Any] | None = None,
                 commands: Any = None, assist: bool = True,
                 visualize: Callable[[FrameBundle, FrameResult], None] | None = None,
                 on_result: Callable[[FrameBundle, FrameResult], None] | None = None,
                 settings_from_source: bool = False,
                 rss_every_s: float = 10.0, stereo_method: str = "bm") -> None:
        self.settings = settings
        self.rt = settings.thresholds.runtime
        self.source = source
        self.sink = sink
        self._say = _sink_say(sink)
        self.assist = assist
        # host stereo pipelined with processing: the app's own stereo thread matches the pair
        # and the pipeline takes the disparity as given
        self._stereo_ahead = assist and pipeline is None and stereo == "sgbm"
        if stereo_method not in ("bm", "sgbm"):
            raise ValueError(f"stereo_method must be 'bm' or 'sgbm', got {stereo_method!r}")
        self._stereo_method = stereo_method
        self._matcher: Any = None
        self.pipeline = pipeline if pipeline is not None or not assist else Pipeline(
            settings, stereo="given" if self._stereo_ahead else stereo)  # type: ignore[arg-type]
        self.commands = commands
        self.visualize = visualize
        self.on_result = on_result
        self.rss_every_s = rss_every_s
        self.settings_from_source = settings_from_source
        self._stereo = stereo
        self._record_to = record_to
        self._record_streams = record_streams
        self._record_overwrite = record_overwrite
        self._writer_factory = writer_factory
        self.recorder: Recorder | None = None
        self._rec_failed = False

        self.stop_event = threading.Event()
        self._capture_done = threading.Event()
        self._feed_done = threading.Event()  # no more frames will reach the processing slot
        self.slot = LatestSlot(self.stop_event)
        self._stereo_slot = LatestSlot(self.stop_event) if self._stereo_ahead else None
        self._vis_slot = LatestSlot(self.stop_event)
        self.speech_q = AnnouncementQueue()
        self._events: queue.Queue[tuple[str, str, bool]] = queue.Queue(maxsize=256)
        self._proc_thread: threading.Thread | None = None
        self._proc_running = False  # the processing thread will take queued events
        self._lock = threading.Lock()
        self.faults: list[dict] = []
        self.fault_counts: dict[str, int] = {}
        self._logged: set[str] = set()
        self._t0 = time.monotonic()
        self._last_frame_wall = time.monotonic()
        self._capture_blocked = False
        self._frames_stopped = False
        self._processing_since: float | None = None
        self._imu_missing_said = False
        self._imu_ok_run = 0
        self._last_announcement: Announcement | None = None
        self._last_ts_ns = 0
        self.frames_in = 0
        self.frames_processed = 0
        self._latency = Reservoir(seed=99)
        self._stage: dict[str, Reservoir] = {"stereo": Reservoir()} if self._stereo_ahead else {}
        self._rss: list[tuple[float, float]] = []
        self.announcements: list[tuple[float, int, str, str]] = []
        self.stopped_by = ""
        self._threads: list[threading.Thread] = []

    # -------------------------------------------------------------- public control
    def command(self, name: str) -> None:
        """A voice (or keyboard) command; thread-safe. ``stop`` shuts down."""
        name = name.strip().lower().replace(" ", "_")
        log.info("command: %s", name)
        if name in ("stop", "quit", "exit"):
            self._announce(self._system("stopping"))
            self.request_stop("stop command")
            return
        try:
            self._events.put_nowait(("command", name, True))
        except queue.Full:
            log.warning("command %s dropped: event queue full", name)

    def request_stop(self, why: str = "") -> None:
        """Ask every thread to finish (thread-safe, idempotent)."""
        if not self.stop_event.is_set():
            self.stopped_by = self.stopped_by or why
            self.stop_event.set()
            try:
                self.source.close()
            except Exception:  # noqa: BLE001 - we are shutting down anyway
                log.debug("closing the source failed", exc_info=True)

    # -------------------------------------------------------------- helpers
    def _now_ns(self) -> int:
        # before the first frame, a replayed walk's own clock (so that "started" and the
        # walk's announcements share one time line), else the host's monotonic clock
        return (self._last_ts_ns or getattr(self.source, "clock_start_ns", None)
                or time.monotonic_ns())

    def _fault(self, kind: str, detail: str, frame_index: int | None = None,
               say: bool = False) -> None:
        rec = {"t_s": round(time.monotonic() - self._t0, 3), "frame": frame_index, "kind": kind,
               "detail": detail}
        with self._lock:
            _append_bounded(self.faults, rec, MAX_FAULTS)  # hours of running: the recent ones
            self.fault_counts[kind] = self.fault_counts.get(kind, 0) + 1
        level = {"stage_failed": logging.ERROR, "processing_error": logging.ERROR,
                 "depth_invalid": logging.INFO, "depth_missing": logging.INFO}.get(
                     kind, logging.WARNING)
        key = f"{kind}:{''.join(c for c in detail if not c.isdigit())}"
        if key in self._logged:  # the same fault again (next frame): counted, logged quietly
            level = logging.DEBUG
        elif len(self._logged) < 1000:
            self._logged.add(key)
        log.log(level, "fault %s (frame %s): %s", kind, frame_index, detail)
        if say:
            self._say_event(kind)

    def _say_event(self, kind: str, state: bool = False) -> None:
        """Have a system event said: through the speech policy in the processing thread (which
        owns the pipeline) when that runs, else directly in the runtime's own words.
        ``state`` also passes it to the pipeline's state (camera lost -> reset tracking)."""
        if self.pipeline is not None and self._proc_running and not self.stop_event.is_set():
            try:
                self._events.put_nowait(("event", kind, True))
                return
            except queue.Full:
                log.warning("event queue full: %s said directly", kind)
        if kind in SYSTEM_MESSAGES:
            self._announce(self._system(kind))

    def _system(self, kind: str, ts: int | None = None) -> Announcement:
        return system_announcement(kind, self._now_ns() if ts is None else ts,
                                   self.settings.user.language)

    def _announce(self, a: Announcement) -> None:
        self.speech_q.put(a)

    def _on_record_stop(self, kind: str, detail: str) -> None:
        self._fault(kind, detail, say=True)

    # -------------------------------------------------------------- threads
    def _capture_loop(self) -> None:
        wait = not getattr(self.source, "live", True)
        try:
            for item in self.source:
                if self.stop_event.is_set():
                    break
                now = time.monotonic()
                self._last_frame_wall = now
                if isinstance(item, SourceFault):
                    self._event_from_source(item)
                    continue
                if not isinstance(item, FrameBundle):
                    log.warning("source yielded %r, not a frame; ignored", type(item).__name__)
                    continue
                self.frames_in += 1
                self._last_ts_ns = item.timestamp_ns
                if self._record_to is not None and self.recorder is None and not self._rec_failed:
                    self._start_recording()
                if self.recorder is not None:
                    self.recorder.offer(item)
                if self.assist:
                    self._capture_blocked = wait
                    (self._stereo_slot or self.slot).put((item, now), wait=wait)
                    self._capture_blocked = False
                    self._last_frame_wall = time.monotonic()
        except Exception as exc:  # noqa: BLE001 - the source died: report and shut down cleanly
            log.exception("the frame source failed")
            self._fault("source_failed", f"{type(exc).__name__}: {exc}", say=False)
            self.stopped_by = self.stopped_by or f"source failed: {exc}"
        finally:
            self._capture_done.set()
            if self._stereo_slot is None:
                self._feed_done.set()

    def _stereo_loop(self) -> None:
        """Host stereo for the newest captured frame while processing runs the previous one."""
        assert self._stereo_slot is not None
        wait = not getattr(self.source, "live", True)
        try:
            while True:
                got, item = self._stereo_slot.get(0.05)
                if not got:
                    if self.stop_event.is_set() or (self._capture_done.is_set()
                                                    and not self._stereo_slot.pending()):
                        break
                    continue
                frame, t_arrival = item
                frame = self._match(frame)
                if not self.slot.put((frame, t_arrival), wait=wait):
                    break
        finally:
            self._feed_done.set()

    def _match(self, frame: FrameBundle) -> FrameBundle:
        """The frame with the host-matched disparity of its pair in place of any given depth
        (``depth_missing`` from the pipeline when there is no pair; a matcher error is a
        ``stage_failed`` fault and the frame goes on without depth)."""
        import dataclasses

        from assistant.pipeline import host_stereo

        if frame.left is None or frame.right is None:
            return dataclasses.replace(frame, depth_m=None, disparity_px=None)
        t0 = time.perf_counter()
        try:
            rig = self.settings.rig
            if self._matcher is None or self._matcher.camera is not rig.camera:
                self._matcher = host_stereo(rig.camera, rig.depth_min_m, self._stereo_method)
            disp = self._matcher.disparity(frame.left, frame.right)
        except Exception as exc:  # noqa: BLE001 - one frame must not stop the run
            log.exception("host stereo failed on frame %d", frame.index)
            self._fault("stage_failed", f"stereo failed on frame {frame.index}: "
                        f"{type(exc).__name__}: {exc}", frame.index)
            disp = None
        self._stage["stereo"].add((time.perf_counter() - t0) * 1e3)
        return dataclasses.replace(frame, depth_m=None, disparity_px=disp)

    def _event_from_source(self, f: SourceFault) -> None:
        say = f.kind in ("camera_lost", "camera_back", "camera_failed")
        self._fault(f.kind, f.detail, f.frame_index, say=say)
        if f.kind == "camera_back":
            self._frames_stopped = False

    def _handle_events(self) -> None:
        """Runtime events and commands, in the processing thread: the pipeline changes state
        and its speech policy phrases the answer; what no policy answers (absent, or an event
        it does not know) is said in the runtime's own words."""
        while True:
            try:
                kind, name, say = self._events.get_nowait()
            except queue.Empty:
                return
            p = self.pipeline
            ts = self._now_ns()
            anns = None
            if p is not None:
                try:
                    anns = p.handle_event(name, ts)
                except ValueError:
                    log.warning("unknown %s %r ignored", kind, name)
                    continue
            if name in ("quieter", "louder"):
                self._change_volume(name)
            if not say:
                continue
            if anns is not None:
                for a in anns:
                    self._announce(a)
                continue
            # no speech policy answered: the runtime's own words
            if name in SYSTEM_MESSAGES:
                self._announce(self._system(name))
            elif name in ("pause", "resume"):
                self._announce(self._system("paused" if name == "pause" else "resumed"))
            elif name == "repeat":
                if self._last_announcement is not None:
                    a = self._last_announcement
                    self._announce(Announcement(ts, a.topic, a.priority, a.text, True))
            elif name in ("status", "how_many_steps"):
                self._announce(self._status_announcement(name, ts))

    def _change_volume(self, name: str) -> None:
        fn = getattr(self.sink, name, None)
        if callable(fn):
            fn()
            return
        fn = getattr(self.sink, "change_volume", None)
        if callable(fn):
            fn(-0.1 if name == "quieter" else 0.1)
        else:
            log.warning("command %s: the speech sink has no volume control", name)

    def _status_announcement(self, name: str, ts: int) -> Announcement:
        res = self.pipeline.last_result if self.pipeline is not None else None
        policy = None
        if self.pipeline is not None:
            slot = self.pipeline.slots.get("speech_policy")
            policy = slot.obj if slot is not None and slot.available else None
        fn = getattr(policy, "status", None)
        if callable(fn) and res is not None:
            try:
                a = fn(res.staircases, ts, request=name,
                       depth_valid_fraction=res.depth_valid_fraction)
                if isinstance(a, Announcement):
                    return a
            except Exception:  # noqa: BLE001 - fall back to the plain status below
                log.exception("speech policy status() failed")
        if res is None or not res.staircases:
            text = "no stairs ahead"
        else:
            s = min(res.staircases, key=lambda s: s.first_step_distance_m)
            least = "" if s.count_complete else "at least "
            text = (f"{least}{s.steps_ahead} steps {s.direction}" if name == "how_many_steps"
                    else f"stairs {s.direction}, {s.first_step_distance_m:.0f} metres, "
                    f"{least}{s.n_steps} steps")
        return Announcement(ts, "status", 1, text, True)

    def _processing_loop(self) -> None:
        p = self.pipeline
        live = getattr(self.source, "live", True)
        t_free = time.monotonic()
        while True:
            try:
                self._handle_events()
            except Exception as exc:  # noqa: BLE001 - a bad event must not stop assistance
                log.exception("handling a runtime event failed")
                self._fault("processing_error", f"event handling: {type(exc).__name__}: {exc}")
            got, item = self.slot.get(0.05)
            if not got:
                if self.stop_event.is_set() or (self._feed_done.is_set()
                                                and not self.slot.pending()):
                    break
                continue
            frame, t_arrival = item
            if not live:  # frames on demand: latency counts from when processing was ready
                t_arrival = max(t_arrival, t_free)
            if self.settings_from_source and p is not None and p.rig is not self.source.rig:
                p = self._rebuild_pipeline()
            self._processing_since = time.monotonic()
            try:
                result = p.process(frame)  # type: ignore[union-attr]
            except Exception as exc:  # noqa: BLE001 - one frame must not stop the run
                log.exception("processing frame %d failed", frame.index)
                self._fault("processing_error", f"{type(exc).__name__}: {exc}", frame.index)
                self._processing_since = None
                t_free = time.monotonic()
                continue
            t_done = t_free = time.monotonic()
            self._processing_since = None
            self.frames_processed += 1
            self._latency.add((t_done - t_arrival) * 1e3)
            for k, v in result.timings_ms.items():
                res = self._stage.get(k)
                if res is None:
                    res = self._stage[k] = Reservoir(seed=len(self._stage))
                res.add(v)
            self._warnings(frame, result)
            for a in result.announcements:
                self._announce(a)
            if self.on_result is not None:
                self.on_result(frame, result)
            if self.visualize is not None:
                self._vis_slot.put((frame, result))
        self._proc_running = False  # later events are said directly
        try:
            self._handle_events()  # what came in with the last frames
        except Exception:  # noqa: BLE001
            log.exception("handling the last runtime events failed")
        self.stop_event.set() if self._capture_done.is_set() else None

    def _rebuild_pipeline(self) -> Pipeline:
        """The camera's own calibration replaced the profile's: rebuild the pipeline on it."""
        import dataclasses

        rig = self.source.rig
        log.info("using the device calibration: %s", rig.notes)
        self.settings = dataclasses.replace(self.settings, rig=rig)
        mode = "given" if self._stereo_ahead else self._stereo
        self.pipeline = Pipeline(self.settings, stereo=mode)  # type: ignore[arg-type]
        return self.pipeline

    def _warnings(self, frame: FrameBundle, result: FrameResult) -> None:
        codes = result.warning_codes()
        if "imu_missing" in codes:
            self._imu_ok_run = 0
            if not self._imu_missing_said:
                self._imu_missing_said = True
                self._fault("imu_missing", next(w for w in result.warnings
                                                if w.startswith("imu_missing")),
                            frame.index, say=True)
            else:
                with self._lock:
                    self.fault_counts["imu_missing"] = self.fault_counts.get("imu_missing", 0) + 1
        elif self._imu_missing_said:
            self._imu_ok_run += 1
            if self._imu_ok_run >= 30:  # IMU back for 2 s: a later outage is said again
                self._imu_missing_said = False
        for w in result.warnings:
            code = w.split(":", 1)[0]
            if code in ("stage_failed", "depth_invalid", "depth_missing"):
                self._fault(code, w, frame.index)

    def _speech_loop(self) -> None:
        while True:
            a = self.speech_q.get(0.05)
            if a is None:
                if self.stop_event.is_set() and len(self.speech_q) == 0:
                    return
                continue
            try:
                self._say(a)
            except Exception:  # noqa: BLE001 - speech failing must not stop assistance
                log.exception("speech sink failed on %r", a.text)
            if a.topic not in ("system", "status"):
                self._last_announcement = a
            _append_bounded(self.announcements, (round(time.monotonic() - self._t0, 3),
                                                 a.priority, a.topic, a.text), MAX_ANNOUNCEMENTS)

    def _watchdog_loop(self) -> None:
        next_rss = time.monotonic()
        timeout = self.rt.frame_timeout_s
        while not self.stop_event.wait(0.05):
            now = time.monotonic()
            if now >= next_rss:
                self._rss_sample(now)
                next_rss = now + self.rss_every_s
            if self._capture_done.is_set() or self.frames_in == 0:
                continue  # frames cannot "stop" before the first one (a camera booting)
            idle = now - self._last_frame_wall
            if not self._capture_blocked and idle > timeout and not self._frames_stopped:
                self._frames_stopped = True
                self._fault("frames_stopped", f"no frame for {idle:.1f} s", say=True)
            elif idle <= timeout and self._frames_stopped:
                self._frames_stopped = False
                log.info("frames arriving again")
            since = self._processing_since
            if since is not None and now - since > 5.0:
                self._fault("processing_stalled", f"one frame has been processing for "
                            f"{now - since:.1f} s")
                self._processing_since = None

    def _rss_sample(self, now: float) -> None:
        """Add (seconds since start, RSS MB) to the memory curve, thinning it to every other
        sample (the first kept) once it holds ``MAX_RSS_SAMPLES``."""
        with self._lock:
            if len(self._rss) >= MAX_RSS_SAMPLES:
                self._rss[:] = self._rss[::2]
            self._rss.append((round(now - self._t0, 1), _rss_mb()))

    def _vis_loop(self) -> None:
        while not self.stop_event.is_set():
            got, item = self._vis_slot.get(0.1)
            if got and self.visualize is not None:
                try:
                    self.visualize(*item)
                except Exception:  # noqa: BLE001 - visualisation is optional
                    log.exception("visualisation failed; switched off")
                    self.visualize = None

    # -------------------------------------------------------------- run
    def _start_recording(self) -> None:
        """Open the recording at the first frame (a camera's rig is known only by then)."""
        if self._record_to is None:
            return
        if self._writer_factory is None:
            from assistant.sensing.walk import WalkWriter

            rig, streams, path = self.source.rig, self._record_streams, self._record_to
            overwrite = self._record_overwrite

            def factory() -> Any:
                return WalkWriter(path, rig, source=getattr(self.source, "name", "oakd"),
                                  streams=streams, overwrite=overwrite)
        else:
            factory = self._writer_factory
        try:
            self.recorder = Recorder(factory, self._record_to, self._on_record_stop)
        except Exception as exc:  # noqa: BLE001 - cannot record: say so, keep assisting
            self._rec_failed = True
            full = getattr(exc, "errno", None) in (28, 122)
            self._fault("disk_full" if full else "record_failed",
                        f"{self._record_to}: cannot start recording: {type(exc).__name__}: {exc}",
                        say=True)

    def run(self) -> RunReport:
        """Run until the source ends, "stop", Ctrl-C (KeyboardInterrupt) or request_stop()."""
        warm = getattr(self.pipeline, "warm_up", None) if self.assist else None
        if callable(warm):
            # before any thread starts: a first-frame kernel compile must not look like a
            # stalled camera to the watchdog
            try:
                log.info("pipeline warmed up in %.1f s", warm())
            except Exception as exc:  # noqa: BLE001 - the live frames will report it again
                self._fault("warm_up_failed", f"the pipeline failed on its synthetic warm-up "
                                              f"frame: {type(exc).__name__}: {exc}")
        self._t0 = time.monotonic()
        self._last_frame_wall = time.monotonic()
        targets: list[tuple[str, Callable[[], None]]] = [
            ("capture", self._capture_loop), ("speech", self._speech_loop),
            ("watchdog", self._watchdog_loop)]
        if self.assist:
            targets.insert(1, ("processing", self._processing_loop))
        if self._stereo_slot is not None:
            targets.insert(1, ("stereo", self._stereo_loop))
        if self.visualize is not None:
            targets.append(("visualize", self._vis_loop))
        self._threads = [threading.Thread(target=fn, name=name, daemon=True)
                         for name, fn in targets]
        self._proc_thread = next((t for t in self._threads if t.name == "processing"), None)
        if self._proc_thread is not None:
            self._proc_running = True
            self._events.put(("event", "started", True))
        else:
            self._announce(self._system("started", time.monotonic_ns()))
        for t in self._threads:
            t.start()
        if self.commands is not None:
            try:
                self.commands.start(self.command)
            except Exception as exc:  # noqa: BLE001 - the app runs without voice control
                self._fault("commands_unavailable", f"{type(exc).__name__}: {exc}")
                self._say_event("mic_missing")
        proc = next((t for t in self._threads if t.name == "processing"), None)
        try:
            while not self.stop_event.is_set():
                if self._capture_done.is_set() and (proc is None or not proc.is_alive()):
                    break
                if proc is not None and not proc.is_alive():  # must not happen: say so, stop
                    self._fault("processing_died", "the processing thread ended unexpectedly")
                    self.stopped_by = "processing thread died"
                    break
                self.stop_event.wait(0.05)
        except KeyboardInterrupt:
            self.stopped_by = "Ctrl-C"
        finally:
            self._shutdown()
        return self.report()

    def _shutdown(self) -> None:
        t_end = time.monotonic()
        budget = self.rt.shutdown_timeout_s
        self.request_stop(self.stopped_by or "end of input")
        if self.commands is not None:
            try:
                self.commands.stop()
            except Exception:  # noqa: BLE001
                log.debug("stopping the command listener failed", exc_info=True)
        if self.recorder is not None:
            self.recorder.close(timeout=budget * 0.5)
        for t in self._threads:
            t.join(max(0.0, budget * 0.9 - (time.monotonic() - t_end)))
            if t.is_alive():
                log.warning("thread %s did not finish within %.1f s", t.name, budget)
        closer = getattr(self.sink, "close", None)
        if callable(closer):
            left = max(0.1, budget - (time.monotonic() - t_end))
            try:
                try:
                    closer(timeout_s=left)  # a real speaker finishes its sentence, within budget
                except TypeError:
                    closer()
            except Exception:  # noqa: BLE001
                log.debug("closing the speech sink failed", exc_info=True)
        self._wall = time.monotonic() - self._t0
        self._rss_sample(self._t0 + self._wall)

    def snapshot(self) -> dict:
        """A cheap progress snapshot while running (thread-safe): frame counts, fault counts,
        the memory curve so far, wall seconds."""
        with self._lock:
            counts = dict(self.fault_counts)
            n_faults = len(self.faults)
            rss = list(self._rss)
        return {"wall_s": round(time.monotonic() - self._t0, 1), "frames_in": self.frames_in,
                "frames_processed": self.frames_processed,
                "frames_dropped": self.slot.dropped + (self._stereo_slot.dropped
                                                       if self._stereo_slot is not None else 0),
                "record_frames": self.recorder.written if self.recorder else 0,
                "record_dropped": self.recorder.dropped if self.recorder else 0,
                "fault_counts": counts, "n_faults": n_faults, "rss_mb": rss}

    def _rss_copy(self) -> list[tuple[float, float]]:
        with self._lock:
            return list(self._rss)

    def report(self) -> RunReport:
        stage = {k: {"n": float(v.n), **v.summary()} for k, v in self._stage.items()}
        rec = self.recorder
        return RunReport(
            frames_in=self.frames_in, frames_processed=self.frames_processed,
            frames_dropped=self.slot.dropped + (self._stereo_slot.dropped
                                                if self._stereo_slot is not None else 0),
            record_frames=rec.written if rec else 0,
            record_dropped=rec.dropped if rec else 0, record_path=rec.path if rec else None,
            record_stopped=rec.stopped if rec else None,
            wall_s=getattr(self, "_wall", time.monotonic() - self._t0),
            latency_ms=self._latency.summary() if self._latency.n else {},
            stage_ms=stage, faults=list(self.faults), fault_counts=dict(self.fault_counts),
            announcements=list(self.announcements), rss_mb=self._rss_copy(),
            stage_status=self.pipeline.stage_status if self.pipeline is not None else {},
            stopped_by=self.stopped_by, live=bool(getattr(self.source, "live", True)),
        )
