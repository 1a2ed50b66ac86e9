"""The threaded runtime with fake sources (no device): latest frame wins, faults are reported and
survived, recording never blocks and stays valid, shutdown is quick."""

from __future__ import annotations

import _thread
import dataclasses
import errno
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from assistant.app import (
    AnnouncementQueue,
    App,
    LatestSlot,
    PrintSink,
    Recorder,
    Reservoir,
    percentiles,
    system_announcement,
    system_text,
)
from assistant.errors import DeviceError
from assistant.pipeline import FrameResult
from assistant.sensing.sources import IterableSource, ReconnectingSource, SourceFault, WalkSource
from assistant.settings import Settings, load_settings
from assistant.types import Announcement, FrameBundle

PERIOD_NS = 66_666_667


def T(kind: str) -> str:  # noqa: N802 - short for the spoken text of a system event
    return system_text(kind, "en")


@pytest.fixture(scope="module")
def settings() -> Settings:
    s = load_settings("oakd-helmet", "default")
    rt = dataclasses.replace(s.thresholds.runtime, frame_timeout_s=0.3,
                             reconnect_backoff_s=[0.05, 0.1])
    return dataclasses.replace(s, thresholds=dataclasses.replace(s.thresholds, runtime=rt))


def small_frame(i: int, h: int = 40, w: int = 64, imu: bool = True) -> FrameBundle:
    from assistant.types import ImuSample

    ts = 1_000_000_000 + i * PERIOD_NS
    samples = (ImuSample(ts - 1000, (0.0, 9.81, 0.0), (0.0, 0.0, 0.0)),) if imu else ()
    return FrameBundle(i, ts, depth_m=np.full((h, w), 2.0, np.float32),
                       left=np.full((h, w), i % 255, np.uint8), imu=samples)


class FakePipeline:
    """Stands in for Pipeline: sleeps ``work_s`` per frame, raises on ``fail_on`` frames, and
    records the events and frames it saw."""

    def __init__(self, work_s: float = 0.0, fail_on: tuple[int, ...] = (),
                 warn: dict[int, str] | None = None, say_on: tuple[int, ...] = ()) -> None:
        self.work_s = work_s
        self.fail_on = fail_on
        self.warn = warn or {}
        self.say_on = say_on
        self.seen: list[int] = []
        self.events: list[str] = []
        self.paused = False
        self.slots: dict = {}
        self.stage_status = {"fake": "ok"}
        self.last_result: FrameResult | None = None
        self.rig = None

    def handle_event(self, name: str, timestamp_ns: int | None = None) -> None:
        self.events.append(name)
        if name in ("pause", "resume"):
            self.paused = name == "pause"
        return None  # no speech policy: the runtime says events in its own words

    def process(self, frame: FrameBundle) -> FrameResult:
        if self.work_s:
            time.sleep(self.work_s)
        if frame.index in self.fail_on:
            raise RuntimeError(f"bug on frame {frame.index}")
        self.seen.append(frame.index)
        warns = tuple(w for i, w in self.warn.items() if i == frame.index)
        ann = (Announcement(frame.timestamp_ns, "stairs", 1, f"stairs at frame {frame.index}"),
               ) if frame.index in self.say_on and not self.paused else ()
        res = FrameResult(frame.index, frame.timestamp_ns, None, (), (), None, (), ann,
                          {"total": self.work_s * 1e3, "fake": self.work_s * 1e3}, 1.0, warns)
        self.last_result = res
        return res


class ListSink:
    def __init__(self) -> None:
        self.said: list[Announcement] = []

    def say(self, a: Announcement) -> None:
        self.said.append(a)

    def texts(self) -> list[str]:
        return [a.text for a in self.said]


def endless(period_s: float, stop: threading.Event):
    i = 0
    while not stop.is_set():
        yield small_frame(i)
        i += 1
        time.sleep(period_s)


# ---------------------------------------------------------------------------------- blocks


def test_latest_slot_keeps_only_the_newest() -> None:
    stop = threading.Event()
    s = LatestSlot(stop)
    for i in range(5):
        s.put(i)
    assert s.dropped == 4
    assert s.get(0.01) == (True, 4)
    assert s.get(0.01) == (False, None)
    s.put("a")
    t = threading.Thread(target=lambda: s.put("b", wait=True))
    t.start()
    time.sleep(0.05)
    assert t.is_alive()  # waits instead of replacing
    assert s.get(0.1) == (True, "a")
    t.join(1)
    assert s.get(0.1) == (True, "b") and s.dropped == 4


def test_announcement_queue_priority_and_newest_per_topic() -> None:
    q = AnnouncementQueue()
    q.put(Announcement(1, "stairs", 2, "stairs ahead 3 m"))
    q.put(Announcement(2, "stairs", 2, "stairs ahead 2 m"))
    q.put(Announcement(3, "system", 0, T("camera_lost")))
    assert len(q) == 2
    assert q.get(0.01).text == T("camera_lost")
    assert q.get(0.01).text == "stairs ahead 2 m"
    assert q.get(0.01) is None
    q.put(system_announcement("camera_lost", 1))
    q.put(system_announcement("frames_stopped", 2))  # a system message never replaces another
    assert [q.get(0.01).text, q.get(0.01).text] == [T("camera_lost"), T("frames_stopped")]


def test_percentiles() -> None:
    p = percentiles(np.arange(101.0))
    assert p["p50"] == 50 and p["p99"] == pytest.approx(99) and p["max"] == 100
    assert np.isnan(percentiles([])["p50"])


def test_reservoir_exact_while_it_holds_every_value() -> None:
    r = Reservoir(capacity=200)
    vals = np.random.default_rng(1).gamma(2.0, 10.0, 150)
    for v in vals:
        r.add(v)
    got, want = r.summary(), percentiles(vals)
    assert r.n == len(r) == 150
    for k in want:
        assert got[k] == pytest.approx(want[k])
    assert np.isnan(Reservoir(4).summary()["p50"])


def test_reservoir_memory_fixed_and_sample_uniform() -> None:
    """Beyond its capacity the reservoir keeps a uniform sample of *every* value seen (a buffer
    of the first or the last values would fail the median), with exact count, mean and max,
    and never grows."""
    r = Reservoir(capacity=2000, seed=3)
    nbytes = r._buf.nbytes
    n = 100_000
    for v in range(n):  # a trend: the first half small, the second large
        r.add(float(v))
    assert r._buf.nbytes == nbytes and r.sample.size == 2000
    s = r.summary()
    assert r.n == n and s["max"] == n - 1 and s["mean"] == pytest.approx((n - 1) / 2)
    # order statistics of a uniform sample of 2000: p50 within ~3 standard errors (1.1 %)
    assert s["p50"] == pytest.approx(n / 2, rel=0.035)
    assert s["p95"] == pytest.approx(0.95 * n, rel=0.01)
    with pytest.raises(ValueError):
        Reservoir(0)


def test_app_statistics_and_logs_are_bounded(settings: Settings, monkeypatch) -> None:
    """Hours of faults, timings and memory samples: every store keeps a fixed size while the
    fault counts stay exact."""
    import assistant.app as app_mod

    monkeypatch.setattr(app_mod, "MAX_FAULTS", 100)
    monkeypatch.setattr(app_mod, "MAX_RSS_SAMPLES", 64)
    app = App(settings, IterableSource([], settings.rig), ListSink(), pipeline=FakePipeline())
    for i in range(1000):
        app._fault("depth_invalid", f"frame {i} has no valid depth", i)
        app._rss_sample(app._t0 + i)
    assert len(app.faults) <= 100 and app.faults[-1]["frame"] == 999
    assert app.fault_counts["depth_invalid"] == 1000
    assert len(app._rss) <= 64 and app._rss[0][0] == 0.0 and app._rss[-1][0] == 999.0
    ts = [t for t, _ in app._rss]
    assert ts == sorted(ts) and ts[-2] >= 900  # the whole run, thinned evenly


# ---------------------------------------------------------------------------------- runtime


def test_fast_replay_processes_every_frame(settings: Settings) -> None:
    fp = FakePipeline(work_s=0.002)
    sink = ListSink()
    app = App(settings, IterableSource((small_frame(i) for i in range(40)), settings.rig),
              sink, pipeline=fp)
    rep = app.run()
    assert fp.seen == list(range(40))
    assert rep.frames_in == rep.frames_processed == 40 and rep.frames_dropped == 0
    assert rep.stage_ms["fake"]["n"] == 40
    assert rep.latency_ms["p50"] < 200
    assert T("started") in sink.texts()


def test_live_source_latest_frame_wins_slow_frames_dropped(settings: Settings) -> None:
    """Frames every 10 ms, processing 50 ms: most frames are dropped, the processed ones are
    always recent (latency stays about one processing time, never a growing queue)."""
    fp = FakePipeline(work_s=0.05)
    src = IterableSource((small_frame(i) for i in range(60)), settings.rig, live=True,
                         period_s=0.01)
    rep = App(settings, src, ListSink(), pipeline=fp).run()
    assert rep.frames_in == 60
    assert rep.frames_dropped > 20
    assert rep.frames_processed + rep.frames_dropped == 60
    assert fp.seen == sorted(fp.seen)
    # bounded by a few processing times (50 ms each; a busy shared machine stretches them),
    # not by the backlog a queue would build (60 frames x 50 ms = 3 s)
    assert rep.latency_ms["max"] < 500
    assert rep.latency_ms["p50"] < 120


def test_exception_on_one_frame_is_logged_and_the_run_continues(settings: Settings) -> None:
    fp = FakePipeline(fail_on=(3, 7))
    app = App(settings, IterableSource((small_frame(i) for i in range(12)), settings.rig),
              ListSink(), pipeline=fp)
    rep = app.run()
    assert fp.seen == [i for i in range(12) if i not in (3, 7)]
    errs = [f for f in rep.faults if f["kind"] == "processing_error"]
    assert [f["frame"] for f in errs] == [3, 7]
    assert "bug on frame 3" in errs[0]["detail"]


def test_camera_lost_retry_and_back(settings: Settings) -> None:
    opens = {"n": 0}

    def open_fn():
        opens["n"] += 1
        n = opens["n"]
        if n == 2:  # the first reconnection attempt fails (still unplugged)
            raise DeviceError("no OAK device found")

        def frames():
            for i in range(5):
                yield small_frame(n * 100 + i)
            if n == 1:
                raise DeviceError("X_LINK_ERROR: device unplugged")
        return frames()

    src = ReconnectingSource(open_fn, settings.rig, backoff_s=(0.02, 0.05), max_attempts=5)
    fp = FakePipeline()
    sink = ListSink()
    rep = App(settings, IterableSource(_until(src, 10), settings.rig, live=True), sink,
              pipeline=fp).run()
    assert opens["n"] == 3
    kinds = [f["kind"] for f in rep.faults]
    assert kinds.count("camera_lost") == 1 and kinds.count("camera_back") == 1
    assert kinds.index("camera_lost") < kinds.index("camera_back")
    assert T("camera_lost") in sink.texts() and T("camera_back") in sink.texts()
    assert sink.texts().index(T("camera_lost")) < sink.texts().index(T("camera_back"))
    assert "camera_lost" in fp.events and "camera_back" in fp.events  # tracking was reset
    assert rep.frames_in == 10


def _until(src, n_frames: int):
    """Take items from a source until n frames have passed, then close it."""
    k = 0
    for item in src:
        yield item
        if isinstance(item, FrameBundle):
            k += 1
            if k >= n_frames:
                src.close()
                return


def test_camera_absent_at_start_then_plugged_in(settings: Settings) -> None:
    state = {"n": 0}

    def open_fn():
        state["n"] += 1
        if state["n"] < 3:
            raise DeviceError("no OAK device found on USB")
        return iter([small_frame(i) for i in range(3)])

    src = ReconnectingSource(open_fn, settings.rig, backoff_s=(0.01,))
    items = list(_until(src, 3))
    kinds = [i.kind for i in items if isinstance(i, SourceFault)]
    assert kinds == ["camera_lost", "camera_back"]


def test_camera_failed_after_max_attempts(settings: Settings) -> None:
    def open_fn():
        raise DeviceError("no OAK device found")

    src = ReconnectingSource(open_fn, settings.rig, backoff_s=(0.01,), max_attempts=3)
    items = list(src)
    assert [i.kind for i in items] == ["camera_lost", "camera_failed"]


def test_frames_stop_for_a_while_is_said_once(settings: Settings) -> None:
    def gen():
        for i in range(5):
            yield small_frame(i)
        time.sleep(0.8)  # frame_timeout_s is 0.3 in these settings
        for i in range(5, 8):
            yield small_frame(i)

    sink = ListSink()
    rep = App(settings, IterableSource(gen(), settings.rig, live=True, period_s=0.02), sink,
              pipeline=FakePipeline()).run()
    assert sink.texts().count(T("frames_stopped")) == 1
    assert rep.fault_counts["frames_stopped"] == 1
    assert rep.frames_processed == 8


def test_slow_start_is_not_frames_stopped(settings: Settings) -> None:
    def gen():
        time.sleep(0.8)  # a camera booting: longer than frame_timeout_s (0.3) before frame 0
        for i in range(3):
            yield small_frame(i)

    sink = ListSink()
    rep = App(settings, IterableSource(gen(), settings.rig, live=True, period_s=0.02), sink,
              pipeline=FakePipeline()).run()
    assert "frames_stopped" not in rep.fault_counts
    assert T("frames_stopped") not in sink.texts()
    assert rep.frames_processed == 3


def test_imu_missing_said_once_per_outage(settings: Settings) -> None:
    warn = {i: "imu_missing: no IMU samples" for i in range(5, 15)}
    sink = ListSink()
    rep = App(settings, IterableSource((small_frame(i) for i in range(20)), settings.rig), sink,
              pipeline=FakePipeline(warn=warn)).run()
    assert sink.texts().count(T("imu_missing")) == 1
    assert rep.fault_counts["imu_missing"] == 10
    assert [f["frame"] for f in rep.faults if f["kind"] == "imu_missing"] == [5]


def test_pause_resume_commands(settings: Settings) -> None:
    stop = threading.Event()
    fp = FakePipeline(say_on=tuple(range(0, 10000, 5)))
    sink = ListSink()
    app = App(settings, IterableSource(endless(0.01, stop), settings.rig, live=True), sink,
              pipeline=fp)

    def drive():
        time.sleep(0.15)
        app.command("pause")
        time.sleep(0.15)
        app.command("resume")
        time.sleep(0.1)
        app.command("stop")

    threading.Thread(target=drive).start()
    t0 = time.monotonic()
    app.run()
    stop.set()
    assert time.monotonic() - t0 < 2.0
    texts = sink.texts()
    assert texts.index(T("paused")) < texts.index(T("resumed"))
    assert "pause" in fp.events and "resume" in fp.events
    assert app.stopped_by == "stop command"
    assert T("stopping") in texts


def _walk_writer_factory(path: Path, rig, delay_s: float = 0.0, fail_after: int | None = None):
    from assistant.sensing.walk import WalkWriter

    class Slow(WalkWriter):
        def add_frame(self, frame, truth=None):
            if fail_after is not None and self.n_frames >= fail_after:
                raise OSError(errno.ENOSPC, "No space left on device")
            if delay_s:
                time.sleep(delay_s)
            super().add_frame(frame, truth)

    return lambda: Slow(path, rig, source="test", streams=("depth", "left"))


def _small_rig(settings: Settings):
    return dataclasses.replace(settings.rig, camera=settings.rig.camera.scaled(64, 40))


def test_recording_drops_frames_when_the_disk_is_slow(settings: Settings, tmp_path) -> None:
    from assistant.sensing.walk import WalkReader

    rig = _small_rig(settings)
    out = tmp_path / "rec"
    rec_app = App(settings, IterableSource((small_frame(i) for i in range(80)), rig, live=True,
                                           period_s=0.002), ListSink(), pipeline=FakePipeline(),
                  record_to=out, writer_factory=_walk_writer_factory(out, rig, delay_s=0.03))
    rep = rec_app.run()
    assert rep.frames_processed >= 40  # capture was never blocked by the writer
    assert rep.record_dropped > 0
    assert rep.record_frames + rep.record_dropped == 80
    r = WalkReader(out)
    assert r.meta.closed and r.meta.dropped_frames == rep.record_dropped
    assert len(r) == rep.record_frames


def test_disk_full_stops_recording_and_keeps_assisting(settings: Settings, tmp_path) -> None:
    from assistant.sensing.walk import WalkReader

    rig = _small_rig(settings)
    out = tmp_path / "full"
    sink = ListSink()
    fp = FakePipeline()
    rep = App(settings, IterableSource((small_frame(i) for i in range(30)), rig), sink,
              pipeline=fp, record_to=out,
              writer_factory=_walk_writer_factory(out, rig, fail_after=5)).run()
    assert fp.seen == list(range(30))  # assisting continued
    assert T("disk_full") in sink.texts()
    assert rep.fault_counts["disk_full"] == 1 and rep.record_stopped
    r = WalkReader(out)  # the frames written before the disk filled are a valid walk
    assert len(r) == 5 and [fb.index for fb in r] == list(range(5))


def test_stop_within_two_seconds_leaves_recording_valid(settings: Settings, tmp_path) -> None:
    from assistant.sensing.walk import WalkReader

    rig = _small_rig(settings)
    out = tmp_path / "stopme"
    stop = threading.Event()
    app = App(settings, IterableSource(endless(0.005, stop), rig, live=True), ListSink(),
              pipeline=FakePipeline(work_s=0.01), record_to=out,
              writer_factory=_walk_writer_factory(out, rig, delay_s=0.01))
    t = threading.Timer(0.4, app.command, args=("stop",))
    t.start()
    t0 = time.monotonic()
    rep = app.run()
    took = time.monotonic() - t0 - 0.4
    stop.set()
    assert took < 2.0
    r = WalkReader(out)
    assert r.meta.closed and len(r) == rep.record_frames > 0
    assert not r.report.truncated_tail


def test_ctrl_c_shuts_down_quickly_leaving_recording_valid(settings: Settings,
                                                          tmp_path) -> None:
    from assistant.sensing.walk import WalkReader

    rig = _small_rig(settings)
    out = tmp_path / "ctrlc"
    stop = threading.Event()
    app = App(settings, IterableSource(endless(0.01, stop), rig, live=True), ListSink(),
              pipeline=FakePipeline(work_s=0.02), record_to=out,
              writer_factory=_walk_writer_factory(out, rig, delay_s=0.005))
    sent: list[float] = []

    def ctrl_c() -> None:
        # Ctrl-C once the run loop is processing frames (on a loaded machine a fixed 0.3 s
        # timer could fire before run() reached its loop)
        while app.frames_processed < 2 and not stop.is_set():
            time.sleep(0.01)
        time.sleep(0.1)
        sent.append(time.monotonic())
        _thread.interrupt_main()

    # a process started in the background by a non-interactive shell inherits SIGINT ignored
    # (Python then installs no handler and interrupt_main does nothing): install the default
    # handler, so Ctrl-C reaches this run as KeyboardInterrupt, as in `assistant run`
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=ctrl_c, daemon=True).start()
        rep = app.run()
    finally:
        signal.signal(signal.SIGINT, old)
    stop.set()
    assert sent and time.monotonic() - sent[0] < 2.0
    assert rep.stopped_by == "Ctrl-C"
    r = WalkReader(out)
    assert r.meta.closed and len(r) == rep.record_frames > 0


def test_corrupt_frame_from_source_is_reported(settings: Settings) -> None:
    items = [small_frame(0), SourceFault("corrupt_frame", "frames/000001_depth.png: bad CRC", 1),
             small_frame(2)]
    rep = App(settings, IterableSource(items, settings.rig), ListSink(),
              pipeline=FakePipeline()).run()
    assert rep.faults[0]["kind"] == "corrupt_frame" and rep.faults[0]["frame"] == 1
    assert rep.frames_processed == 2


def test_system_announcements_and_print_sink(capsys) -> None:
    a = system_announcement("camera_lost", 5)
    assert a.topic == "system" and a.priority == 0 and a.interrupt
    PrintSink().say(a)
    assert T("camera_lost") in capsys.readouterr().out


def test_recorder_close_is_quick_when_writer_is_slow(settings: Settings, tmp_path) -> None:
    rig = _small_rig(settings)
    rec = Recorder(_walk_writer_factory(tmp_path / "w", rig, delay_s=0.2), tmp_path / "w",
                   lambda k, d: None, maxsize=20)
    for i in range(20):
        rec.offer(small_frame(i))
    t0 = time.monotonic()
    rec.close(timeout=0.5)
    assert time.monotonic() - t0 < 1.5
    assert rec.written + rec.dropped == 20 and rec.dropped > 0


# ---------------------------------------------------------------------------------- walks


def write_walk(path: Path, settings: Settings, n: int, h: int = 40, w: int = 64) -> None:
    from assistant.sensing.walk import WalkWriter

    rig = dataclasses.replace(settings.rig, camera=settings.rig.camera.scaled(w, h))
    with WalkWriter(path, rig, source="test", streams=("depth", "left")) as wr:
        for i in range(n):
            wr.add_frame(small_frame(i, h, w))


def test_walk_source_reports_corrupt_frames_and_loops(settings: Settings, tmp_path) -> None:
    write_walk(tmp_path / "w", settings, 6)
    png = tmp_path / "w" / "frames" / "000003_depth.png"
    data = bytearray(png.read_bytes())
    data[60:80] = b"\x00" * 20  # corrupt the image data, keep the file size
    png.write_bytes(bytes(data))
    src = WalkSource(tmp_path / "w", loop=2)
    items = list(src)
    frames = [i for i in items if isinstance(i, FrameBundle)]
    faults = [i for i in items if isinstance(i, SourceFault)]
    assert [f.kind for f in faults] == ["corrupt_frame", "corrupt_frame"]
    assert faults[0].frame_index == 3 and faults[1].frame_index == 9
    assert [f.index for f in frames] == [0, 1, 2, 4, 5, 6, 7, 8, 10, 11]
    ts = [f.timestamp_ns for f in frames]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))


def test_walk_source_realtime_paces_frames(settings: Settings, tmp_path) -> None:
    write_walk(tmp_path / "w", settings, 5)
    src = WalkSource(tmp_path / "w", realtime=True, speed=2.0)
    assert src.live
    t0 = time.monotonic()
    assert sum(isinstance(i, FrameBundle) for i in src) == 5
    took = time.monotonic() - t0
    assert 4 * 0.0667 / 2 * 0.8 < took < 1.0


def test_replay_command_end_to_end(settings: Settings, tmp_path) -> None:
    import json

    from assistant.cli import main

    write_walk(tmp_path / "w", settings, 8, h=80, w=128)
    said = tmp_path / "said.txt"
    rep = tmp_path / "rep.json"
    code = main(["replay", str(tmp_path / "w"), "--fast", "--speech", f"file:{said}",
                 "--json", str(rep), "--record", str(tmp_path / "again")])
    assert code == 0
    data = json.loads(rep.read_text())
    assert data["frames_processed"] == 8 and "total" in data["stage_ms"]
    assert data["record_frames"] == 8
    from assistant.sensing.walk import WalkReader

    assert len(WalkReader(tmp_path / "again")) == 8
    assert said.exists()


def test_sinks_from_specs(tmp_path, capsys) -> None:
    from assistant.commands.run import make_sink

    s = make_sink("console")
    s.say(Announcement(1, "stairs", 1, "stairs up, 3 metres"))
    s2 = make_sink(f"file:{tmp_path / 'said.txt'}")
    s2.say(Announcement(1, "stairs", 1, "stairs down"))
    s2.close()
    assert "stairs down" in (tmp_path / "said.txt").read_text()
    with pytest.raises(ValueError, match="unknown speech sink"):
        make_sink("carrier-pigeon")


def test_reconnecting_source_passes_device_faults_through(settings: Settings) -> None:
    inner = [small_frame(0), SourceFault("corrupt_frame", "bad", 1), small_frame(2)]
    src = ReconnectingSource(lambda: iter(inner), settings.rig, backoff_s=(0.01,))
    items = list(_until(src, 2))
    assert [type(i).__name__ for i in items] == ["FrameBundle", "SourceFault", "FrameBundle"]


def test_walk_source_streams_for_depth_modes() -> None:
    avail = ("depth", "left", "right", "rgb")
    assert WalkSource.streams_for("given", avail) == ("depth", "left")
    assert WalkSource.streams_for("auto", avail) == ("depth", "left")
    assert WalkSource.streams_for("sgbm", avail) == ("left", "right")
    assert WalkSource.streams_for("auto", ("left", "right")) == ("left", "right")


def test_missing_microphone_is_said_and_the_app_runs(settings: Settings) -> None:
    from assistant.errors import RecognizerError

    class NoMic:
        def start(self, callback):
            raise RecognizerError("microphone missing or busy")

        def stop(self):
            pass

    sink = ListSink()
    rep = App(settings, IterableSource((small_frame(i) for i in range(5)), settings.rig), sink,
              pipeline=FakePipeline(), commands=NoMic()).run()
    assert rep.frames_processed == 5
    assert rep.fault_counts["commands_unavailable"] == 1
    assert T("mic_missing") in sink.texts()


def test_how_many_steps_command_answers_with_steps_left(settings: Settings) -> None:
    """'how many steps' while climbing answers with the steps left, 'status' with the whole
    situation: the app must pass which question was asked to the speech policy."""
    from types import SimpleNamespace

    from assistant.speech.policy import SpeechPolicy
    from assistant.types import LineSegment3D, Staircase, Step

    edge = LineSegment3D(np.zeros(3), np.array([1.0, 0.0, 0.0]), "convex", "world")
    stairs = Staircase(id=1, steps=tuple(Step(0.17, 0.29, 1.0, edge) for _ in range(8)),
                       direction="up", kind="fixed", first_step_distance_m=0.0,
                       bearing_deg=0.0, approach_deg=0.0, steps_ahead=5, confidence=0.9,
                       on_stairs=True, count_complete=True)
    fp = FakePipeline()
    fp.slots["speech_policy"] = SimpleNamespace(
        obj=SpeechPolicy(settings.user, settings.thresholds.speech), available=True)
    fp.last_result = FrameResult(0, 1, None, (), (), None, (stairs,), (), {}, 1.0, ())
    stop = threading.Event()
    sink = ListSink()
    app = App(settings, IterableSource(endless(0.01, stop), settings.rig, live=True), sink,
              pipeline=fp)
    real_process = fp.process

    def process_keep_result(frame: FrameBundle) -> FrameResult:
        real_process(frame)
        fp.last_result = FrameResult(frame.index, frame.timestamp_ns, None, (), (), None,
                                     (stairs,), (), {}, 1.0, ())
        return fp.last_result

    fp.process = process_keep_result  # type: ignore[method-assign]

    def drive() -> None:
        time.sleep(0.1)
        app.command("how_many_steps")
        time.sleep(0.1)
        app.command("status")
        time.sleep(0.1)
        app.command("stop")

    threading.Thread(target=drive).start()
    app.run()
    stop.set()
    texts = sink.texts()
    assert "5 steps left" in texts, texts
    status = [t for t in texts if "5 steps left" in t and t != "5 steps left"]
    assert status, texts  # the status reply says more than the count alone


def test_replay_announcements_share_the_walk_clock(settings: Settings, tmp_path) -> None:
    """'started' is said before the first frame; in a replay it must be stamped on the walk's
    clock, or a console sink prints the walk's announcements hours before the start."""
    from assistant.sensing.walk import WalkWriter

    rig = _small_rig(settings)
    path = tmp_path / "w"
    with WalkWriter(path, rig, source="test", streams=("depth", "left")) as w:
        for i in range(5):
            w.add_frame(small_frame(i))
    src = WalkSource(path)
    assert src.clock_start_ns == small_frame(0).timestamp_ns
    sink = ListSink()
    App(dataclasses.replace(settings, rig=rig), src, sink,
        pipeline=FakePipeline(say_on=(3,))).run()
    started = next(a for a in sink.said if a.text == T("started"))
    stairs = next(a for a in sink.said if a.topic == "stairs")
    assert 0 <= stairs.timestamp_ns - started.timestamp_ns <= 5 * PERIOD_NS


class _SlowMatcher:
    """Stands in for the host matcher: sleeps, returns a constant disparity."""

    def __init__(self, camera, work_s: float) -> None:
        self.camera = camera
        self.work_s = work_s
        self.calls = 0

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        self.calls += 1
        time.sleep(self.work_s)
        return np.full(left.shape, 16.0, np.float32)


def test_host_stereo_runs_in_its_own_thread_pipelined_with_processing(settings: Settings
                                                                        ) -> None:
    cam = settings.rig.camera
    rng = np.random.default_rng(5)
    tex = rng.integers(0, 255, (cam.height, cam.width + 40), dtype=np.uint8)
    import cv2

    tex = cv2.GaussianBlur(tex, (3, 3), 0)
    left = np.ascontiguousarray(tex[:, :cam.width])
    right = np.ascontiguousarray(tex[:, 20:20 + cam.width])  # disparity 20 px everywhere
    frames = [FrameBundle(i, 1_000_000_000 + i * PERIOD_NS, depth_m=np.full(left.shape, 9.0,
                                                                            np.float32),
                          left=left, right=right) for i in range(3)]
    frames.append(FrameBundle(3, 1_000_000_000 + 3 * PERIOD_NS, left=left))  # no pair
    seen: list[FrameBundle] = []

    class Recording(FakePipeline):
        def process(self, frame: FrameBundle) -> FrameResult:
            seen.append(frame)
            return super().process(frame)

    app = App(settings, IterableSource(frames, settings.rig, live=False), ListSink(),
              stereo="sgbm")
    assert app.pipeline.stereo_mode == "given"  # the app's stereo thread does the matching
    app.pipeline = Recording()
    rep = app.run()
    assert [f.index for f in seen] == [0, 1, 2, 3]
    for f in seen[:3]:
        assert f.depth_m is None  # host stereo replaces the given depth
        assert np.nanmedian(f.disparity_px[:, 120:]) == pytest.approx(20.0, abs=0.3)
    assert seen[3].disparity_px is None and seen[3].depth_m is None
    assert rep.stage_ms["stereo"]["n"] == 3

    # stereo for frame n+1 overlaps processing of frame n: 10 frames x (60 + 60 ms) take about
    # 0.66 s pipelined, 1.2 s one after the other
    frames = [FrameBundle(i, 1_000_000_000 + i * PERIOD_NS, left=left, right=right)
              for i in range(10)]
    app = App(settings, IterableSource(frames, settings.rig, live=False), ListSink(),
              stereo="sgbm")
    app.pipeline = FakePipeline(work_s=0.06)
    app._matcher = _SlowMatcher(settings.rig.camera, 0.06)
    t0 = time.monotonic()
    rep = app.run()
    wall = time.monotonic() - t0
    assert rep.frames_processed == 10 and app._matcher.calls == 10
    assert wall < 1.0, wall


def test_host_stereo_failure_on_one_frame_is_a_fault_and_the_run_continues(
        settings: Settings) -> None:
    class Broken(_SlowMatcher):
        def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
            if self.calls == 1:
                self.calls += 1
                raise RuntimeError("matcher bug")
            return super().disparity(left, right)

    h, w = settings.rig.camera.height, settings.rig.camera.width
    img = np.zeros((h, w), np.uint8)
    frames = [FrameBundle(i, 1_000_000_000 + i * PERIOD_NS, left=img, right=img)
              for i in range(4)]
    app = App(settings, IterableSource(frames, settings.rig, live=False), ListSink(),
              stereo="sgbm")
    app.pipeline = FakePipeline()
    app._matcher = Broken(settings.rig.camera, 0.0)
    rep = app.run()
    assert rep.frames_processed == 4
    assert rep.fault_counts.get("stage_failed") == 1
    assert any(f["frame"] == 1 and "matcher bug" in f["detail"] for f in rep.faults)
