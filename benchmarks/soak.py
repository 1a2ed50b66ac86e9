"""Soak test: a long simulated mixed walk at full speed through the real runtime, with faults.

The walk is ``--minutes`` of simulated walking made of consecutive simulator ``mixed-walk``
segments (seeds ``--seed``, ``--seed``+1, ...; each about 76 s: corridor, stairs up and down,
landings, an escalator), chained with continuous timestamps and frame indices. Segments are
*chunks on disk*: a niced subprocess renders the next chunk into ``--work`` with the project's
:class:`~assistant.sensing.walk.WalkWriter` (depth, left, IMU) while the runtime replays the
current one through :class:`~assistant.sensing.sources.WalkSource`, and a chunk is deleted once
played, so disk (at most ``--keep`` chunks, about 0.3 GB each) and memory stay bounded however
long the run. When the generator falls behind (a busy machine), the last chunk is replayed again
(shifted in time and index) rather than waiting -- the runtime never idles on the benchmark.

Everything runs through :class:`assistant.app.App` -- capture, processing, speech, watchdog, and
recording of what it received (``--record``, default on) -- with these faults injected:

- **corrupt recorded frames**: ``--corrupt`` depth PNGs per chunk get 64 garbage bytes (the
  reader must skip each and the runtime report it, ``corrupt_frame``, with its frame index);
- **NaN depth**: every ``--nan-every``-th frame has all-NaN depth (``depth_invalid``);
- **missing IMU samples**: runs of ``--imu-gap`` frames without IMU samples every
  ``--imu-every`` frames (``imu_missing``, said once per outage);
- **camera outage**: after ``--outage-at`` seconds of walk time the "camera" raises
  DeviceError and stays unavailable for ``--outage-s`` seconds of wall time before coming back
  (``camera_lost`` / ``frames_stopped`` / ``camera_back``, through the same
  :class:`~assistant.sensing.sources.ReconnectingSource` the OAK-D uses).

The run ends after ``--minutes`` of walk time or ``--max-wall-min`` of wall time, whichever
comes first (the runtime is then stopped as by "stop": the recording is closed and valid). While
it runs, ``benchmarks/results/soak.json`` is rewritten every ``--progress-s`` seconds (status
``running``: frames so far, fault counts, the memory curve), so an interrupted run is still
evidence. At the end it checks that every injected fault was reported, that nothing crashed,
that the recording opens and decodes cleanly, and that the resident set stays <= ``--rss-max``
MB without growth over the second half (RSS sampled every ``--rss-every`` seconds).

Usage::

    nice -n 10 .venv/bin/python benchmarks/soak.py --minutes 30 [--max-wall-min 60]
    .venv/bin/python benchmarks/soak.py --minutes 3          # the short check
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.app import App, system_text  # noqa: E402
from assistant.errors import DeviceError  # noqa: E402
from assistant.sensing.sources import ReconnectingSource, SourceFault, WalkSource  # noqa: E402
from assistant.sensing.walk import WalkReader  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.types import FrameBundle, ImuSample  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
SCENARIO = "mixed-walk"
SYSTEM_KINDS = ("camera_lost", "camera_back", "frames_stopped", "imu_missing", "disk_full")


class CountingSink:
    """Speech sink that keeps (seconds since start, text) of what was said."""

    def __init__(self) -> None:
        self.said: list[tuple[float, str]] = []
        self.t0 = time.monotonic()
        self.n = 0

    def say(self, a: object) -> None:
        self.n += 1
        text = a.text  # type: ignore[attr-defined]
        if len(self.said) < 5000:
            self.said.append((round(time.monotonic() - self.t0, 2), text))


# ------------------------------------------------------------------------------------------
# chunks
# ------------------------------------------------------------------------------------------


def make_chunk(out: Path, seed: int, duration_s: float | None = None) -> None:
    """Render simulator ``mixed-walk`` seed ``seed`` (depth, left, IMU, truth; no right / RGB
    image; cut to ``duration_s`` when given) into the walk directory ``out`` (written under
    ``out.tmp``, then renamed)."""
    from assistant.sensing.simulate import SimOptions, make_walk
    from assistant.sensing.walk import WalkWriter

    walk = make_walk(SCENARIO, seed, options=SimOptions(render_right=False, render_rgb=False,
                                                        duration_s=duration_s))
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    with WalkWriter(tmp, walk.rig, source=f"simulate:{SCENARIO}:{seed}",
                    streams=("depth", "left"), extra={"scenario": SCENARIO, "seed": seed}) as w:
        for fb, ft in walk.frames():
            w.add_frame(fb, ft)
        w.set_walk_truth(walk.truth)
    tmp.rename(out)


def corrupt_frames(walk: Path, n: int, rng: np.random.Generator) -> list[int]:
    """Overwrite 64 bytes in the middle of ``n`` frames' depth PNGs (not the first or last 5
    frames); returns their recorded indices, sorted."""
    idx = np.asarray(WalkReader(walk).frame_indices)
    if n <= 0 or len(idx) <= 10:
        return []
    picks = sorted(int(i) for i in rng.choice(idx[5:-5], min(n, len(idx) - 10), replace=False))
    for i in picks:
        p = walk / "frames" / f"{i:06d}_depth.png"
        data = bytearray(p.read_bytes())
        mid = len(data) // 2
        data[mid:mid + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        p.unlink()  # break a hard link: never touch an adopted walk's original frame
        p.write_bytes(bytes(data))
    return picks


def adopt_walk(src: Path, dst: Path) -> None:
    """Use an existing walk as a chunk: ``dst`` gets its files, frames hard-linked where possible
    (a corrupted frame is rewritten as a new file, so the original is never touched)."""
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for f in src.iterdir():
        if f.is_file():
            shutil.copy2(f, dst / f.name)
    (dst / "frames").mkdir()
    for f in (src / "frames").iterdir():
        try:
            (dst / "frames" / f.name).hardlink_to(f)
        except OSError:
            shutil.copy2(f, dst / "frames" / f.name)


@dataclass
class Chunk:
    path: Path
    seed: int
    corrupted: list[int]
    n_frames: int
    plays: int = 0
    source: WalkSource | None = None  # opened ahead (index parsed) by the feeder thread


class ChunkFeeder:
    """Renders chunks ahead in a niced subprocess; at most ``keep`` chunks on disk.

    ``take()`` returns a new chunk when one is ready, else None (the caller replays the one it
    has); ``release(chunk)`` deletes a played chunk.
    """

    def __init__(self, work: Path, first_seed: int, corrupt: int, *, keep: int = 3,
                 nice: int = 5, rng_seed: int = 7, chunk_s: float | None = None,
                 first_walk: Path | None = None) -> None:
        self.work = work
        self.chunk_s = chunk_s
        self.first_walk = first_walk
        self.next_seed = first_seed
        self.corrupt = corrupt
        self.keep = max(2, keep)
        self.nice = nice
        self.rng = np.random.default_rng(rng_seed)
        self._ready: queue.Queue[Chunk] = queue.Queue()
        self._on_disk = 0
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self.generated: list[dict] = []
        self.errors: list[str] = []
        self._proc: subprocess.Popen | None = None
        self._thread = threading.Thread(target=self._loop, name="chunk-feeder", daemon=True)
        work.mkdir(parents=True, exist_ok=True)
        for old in work.glob("chunk-*"):
            shutil.rmtree(old, ignore_errors=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._cv:
                while self._on_disk >= self.keep and not self._stop.is_set():
                    self._cv.wait(0.5)
                if self._stop.is_set():
                    return
                self._on_disk += 1
            seed = self.next_seed
            self.next_seed += 1
            path = self.work / f"chunk-{seed:04d}"
            t0 = time.monotonic()
            if self.first_walk is not None and not self.generated:
                adopt_walk(self.first_walk, path)  # an existing mixed walk: no wait at start
                bad = corrupt_frames(path, self.corrupt, self.rng)
                self.generated.append({"seed": seed, "frames": len(WalkReader(path)),
                                       "corrupted": bad, "adopted_from": str(self.first_walk)})
                self._ready.put(Chunk(path, seed, bad, self.generated[-1]["frames"],
                                      source=WalkSource(path, streams="given", prefetch=2)))
                continue
            cmd = [sys.executable, str(Path(__file__).resolve()), "--make-chunk", str(path),
                   "--seed", str(seed)] + (["--chunk-s", str(self.chunk_s)]
                                           if self.chunk_s else [])
            try:
                self._proc = subprocess.Popen(
                    cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                    # the first chunk is waited for: not niced; later ones render ahead
                    preexec_fn=(lambda: os.nice(self.nice))
                    if self.nice and self.generated else None)
                _out, err = self._proc.communicate()
                rc = self._proc.returncode
            except OSError as exc:
                rc, err = -1, str(exc).encode()
            if self._stop.is_set():
                shutil.rmtree(path, ignore_errors=True)
                return
            if rc != 0 or not (path / "meta.json").exists():
                msg = f"chunk seed {seed}: generator exited {rc}: {err.decode()[-500:]}"
                logging.error(msg)
                self.errors.append(msg)
                with self._cv:
                    self._on_disk -= 1
                if len(self.errors) > 3:
                    return
                continue
            bad = corrupt_frames(path, self.corrupt, self.rng)
            n = len(WalkReader(path))
            self.generated.append({"seed": seed, "frames": n, "corrupted": bad,
                                   "gen_wall_s": round(time.monotonic() - t0, 1)})
            # open it here, not at the switch: parsing a walk's index under load can take
            # longer than the runtime's frame timeout
            self._ready.put(Chunk(path, seed, bad, n, source=WalkSource(path, streams="given",
                                                                         prefetch=2)))

    def take(self, wait_s: float = 0.0) -> Chunk | None:
        try:
            return self._ready.get(timeout=wait_s) if wait_s > 0 else self._ready.get_nowait()
        except queue.Empty:
            return None

    def release(self, chunk: Chunk) -> None:
        shutil.rmtree(chunk.path, ignore_errors=True)
        with self._cv:
            self._on_disk -= 1
            self._cv.notify_all()

    def close(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
        self._thread.join(5.0)


# ------------------------------------------------------------------------------------------
# the faulty "camera"
# ------------------------------------------------------------------------------------------


def shifted(fb: FrameBundle, di: int, dt_ns: int) -> FrameBundle:
    """The same frame ``di`` indices and ``dt_ns`` later (chunks chained into one walk)."""
    imu = tuple(ImuSample(s.timestamp_ns + dt_ns, s.accel_mps2, s.gyro_radps) for s in fb.imu)
    return dataclasses.replace(fb, index=fb.index + di, timestamp_ns=fb.timestamp_ns + dt_ns,
                               imu=imu)


class SoakCamera:
    """Chained chunks as one walk, with NaN depth, IMU gaps and a camera outage injected; a
    :class:`ReconnectingSource` around it turns the outage into camera lost / back."""

    def __init__(self, feeder: ChunkFeeder, first: Chunk, *, total_frames: int, nan_every: int,
                 imu_every: int, imu_gap: int, outage_at_s: float, outage_s: float,
                 backoff_s: list[float]) -> None:
        self.feeder = feeder
        self.first = first
        self.total_frames = total_frames
        self.nan_every, self.imu_every, self.imu_gap = nan_every, imu_every, imu_gap
        self.outage_at_ns = int(outage_at_s * 1e9)
        self.outage_s = outage_s
        self.rig = WalkReader(first.path).rig
        self.nan_frames: list[int] = []
        self.imu_missing_frames: list[int] = []
        self.corrupt_expected: list[int] = []  # global indices of corrupted frames played past
        self.chunks_played: list[dict] = []
        self.outage_started: float | None = None
        self.outage_done = False
        self.n_delivered = 0
        self.last_index = -1
        self._pending_corrupt: list[int] = []
        self._t_first: int | None = None
        self._it: Iterator | None = None
        self._walk: WalkSource | None = None
        self.recon = ReconnectingSource(self._open, self.rig, backoff_s=backoff_s)

    # the chained walk, faults of the reader included
    def _chained(self) -> Iterator[FrameBundle | SourceFault]:
        chunk, off_i, off_t = self.first, 0, 0
        while True:
            chunk.plays += 1
            if chunk.source is None:
                chunk.source = WalkSource(chunk.path, streams="given", prefetch=2)
            self._walk = chunk.source  # replayed again when no new chunk is ready
            reader = self._walk.reader
            ts = reader.timestamps_ns
            dur = int(ts[-1]) - int(ts[0])
            span_t = dur + dur // max(len(ts) - 1, 1)  # next chunk: one frame period later
            span_i = max(reader.frame_indices) + 1
            self.chunks_played.append({"seed": chunk.seed, "play": chunk.plays,
                                       "first_index": off_i, "frames": len(reader)})
            self._pending_corrupt = [off_i + i for i in chunk.corrupted]
            for item in self._walk:
                if isinstance(item, SourceFault):
                    if item.frame_index is not None:
                        item = SourceFault(item.kind, item.detail, item.frame_index + off_i,
                                           item.wall_s)
                    yield item
                    continue
                fb = shifted(item, off_i, off_t) if (off_i or off_t) else item
                while self._pending_corrupt and self._pending_corrupt[0] < fb.index:
                    self.corrupt_expected.append(self._pending_corrupt.pop(0))
                yield fb
            self.corrupt_expected.extend(self._pending_corrupt)
            self._pending_corrupt = []
            off_i += span_i
            off_t += span_t
            new = self.feeder.take()
            if new is not None:
                self.feeder.release(chunk)
                chunk = new

    def _open(self) -> Iterator:
        if self.outage_started is not None and not self.outage_done:
            if time.monotonic() - self.outage_started < self.outage_s:
                raise DeviceError("soak: camera unplugged (injected outage)")
            self.outage_done = True
        if self._it is None:
            self._it = self._chained()
        return self._frames()

    def _frames(self) -> Iterator[FrameBundle | SourceFault]:
        assert self._it is not None
        for item in self._it:
            if isinstance(item, SourceFault):
                yield item
                continue
            fb: FrameBundle = item
            if self._t_first is None:
                self._t_first = fb.timestamp_ns
            k = fb.index
            if (self.outage_started is None and self.outage_at_ns
                    and fb.timestamp_ns - self._t_first >= self.outage_at_ns):
                self.outage_started = time.monotonic()  # this frame is lost with the camera
                raise DeviceError("soak: X_LINK_ERROR (injected: camera unplugged)")
            if self.nan_every and k % self.nan_every == self.nan_every // 2:
                fb = dataclasses.replace(fb, depth_m=np.full_like(fb.depth_m, np.nan))
                self.nan_frames.append(k)
            if self.imu_every and (k % self.imu_every) < self.imu_gap and fb.imu:
                fb = dataclasses.replace(fb, imu=())
                self.imu_missing_frames.append(k)
            yield fb

    def close(self) -> None:
        if self._walk is not None:
            self._walk.close()
        self.recon.close()


class Limited:
    """The soak camera as the app's source: non-live (full speed), ends after the frames asked
    for."""

    live = False
    name = "soak"

    def __init__(self, cam: SoakCamera) -> None:
        self.cam = cam
        self.rig = cam.rig

    def close(self) -> None:
        self.cam.close()

    def __iter__(self) -> Iterator:
        self.cam.recon.live = False
        for item in self.cam.recon:
            if isinstance(item, FrameBundle):
                self.cam.n_delivered += 1
                self.cam.last_index = item.index
            yield item
            if isinstance(item, FrameBundle) and self.cam.n_delivered >= self.cam.total_frames:
                return


# ------------------------------------------------------------------------------------------
# checks and the JSON
# ------------------------------------------------------------------------------------------


def growth_mb_per_min(rss: list[tuple[float, float]], wall_s: float) -> float:
    """Least-squares slope of RSS over the second half of the run, MB per minute."""
    pts = [(t, r) for t, r in rss if t >= wall_s / 2 and np.isfinite(r)]
    if len(pts) < 3:
        return float("nan")
    t, r = np.asarray(pts).T
    return float(np.polyfit(t, r, 1)[0]) * 60.0


def fault_check(cam: SoakCamera, faults: list[dict], counts: dict[str, int]) -> dict[str, bool]:
    by_kind: dict[str, list] = {}
    for f in faults:
        by_kind.setdefault(f["kind"], []).append(f["frame"])
    lost = [f["t_s"] for f in faults if f["kind"] == "camera_lost"]
    back = [f["t_s"] for f in faults if f["kind"] == "camera_back"]
    stopped_in_outage = any(lost[0] <= f["t_s"] <= back[-1] for f in faults
                            if f["kind"] == "frames_stopped") if lost and back else False
    corrupt_reported = {x for x in by_kind.get("corrupt_frame", []) if x is not None}
    nan_reported = set(by_kind.get("depth_invalid", []))
    outage = cam.outage_started is not None
    return {
        "every corrupt frame reported": set(cam.corrupt_expected) <= corrupt_reported,
        "every NaN-depth frame reported": set(cam.nan_frames) <= nan_reported,
        "IMU gaps reported": (counts.get("imu_missing", 0) >= len(cam.imu_missing_frames) > 0)
        if cam.imu_missing_frames else True,
        "camera outage: lost + back reported": ("camera_lost" in by_kind
                                                and "camera_back" in by_kind) if outage else True,
        "frames stopped during the outage reported": stopped_in_outage if outage else True,
    }


def fault_summary(cam: SoakCamera, faults: list[dict], counts: dict[str, int],
                  said: list[tuple[float, str]]) -> dict:
    by_kind: dict[str, list] = {}
    for f in faults:
        by_kind.setdefault(f["kind"], []).append(f)
    texts = {system_text(k): k for k in SYSTEM_KINDS}
    return {
        "injected": {"corrupt_frames": sorted(cam.corrupt_expected),
                     "nan_depth_frames": len(cam.nan_frames),
                     "frames_without_imu": len(cam.imu_missing_frames),
                     "imu_gaps": len({k // max(cam.imu_every, 1) for k in cam.imu_missing_frames}),
                     "outage": cam.outage_started is not None, "outage_s": cam.outage_s},
        "reported_counts": counts,
        "corrupt_frames_reported": sorted({f["frame"] for f in by_kind.get("corrupt_frame", [])
                                           if f["frame"] is not None}),
        "camera_events": [f for f in faults if f["kind"] in
                          ("camera_lost", "camera_back", "frames_stopped", "camera_failed")],
        "other_faults": [f for f in faults if f["kind"] not in
                         ("corrupt_frame", "depth_invalid", "imu_missing", "camera_lost",
                          "camera_back", "frames_stopped")][:50],
        "spoken_system": [s for s in said if s[1] in texts],
        "imu_missing_said": sum(t == system_text("imu_missing") for _, t in said),
    }


def validate_recording(path: Path, n_written: int, budget_s: float) -> tuple[bool, str]:
    """Open the recording (closed, index complete, every written frame listed) and decode its
    frames in order within ``budget_s`` (all of them when time allows). Returns (ok, detail)."""
    try:
        r = WalkReader(path)
        t0 = time.monotonic()
        n_dec = 0
        for _fb in r:
            n_dec += 1
            if time.monotonic() - t0 > budget_s:
                break
        vr = r.report
        ok = (r.meta.closed and vr.n_skipped == 0 and not vr.truncated_tail
              and len(r) == n_written)
        return ok, (f"{len(r)} frames ({n_written} written), dropped_frames="
                    f"{r.meta.dropped_frames}, closed={r.meta.closed}, decoded {n_dec} of "
                    f"{len(r)} in {time.monotonic() - t0:.0f} s, {vr.summary()}")
    except Exception as exc:  # noqa: BLE001 - the check reports it
        return False, f"{type(exc).__name__}: {exc}"


def write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str) + "\n")
    tmp.replace(path)


# ------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="walk time to replay")
    ap.add_argument("--max-wall-min", type=float, default=None,
                    help="stop (cleanly) after this much wall time even if the walk is not over")
    ap.add_argument("--seed", type=int, default=1, help="first mixed-walk seed")
    ap.add_argument("--work", type=Path, default=REPO / "out" / "soak")
    ap.add_argument("--keep", type=int, default=3, help="chunks on disk at most")
    ap.add_argument("--corrupt", type=int, default=2, help="corrupt frames per chunk")
    ap.add_argument("--nan-every", type=int, default=200)
    ap.add_argument("--imu-every", type=int, default=450)
    ap.add_argument("--imu-gap", type=int, default=8)
    ap.add_argument("--outage-at", type=float, default=None,
                    help="walk seconds before the camera outage (default: a third of the run)")
    ap.add_argument("--outage-s", type=float, default=3.0)
    ap.add_argument("--no-record", action="store_true", help="do not record while assisting")
    ap.add_argument("--rss-every", type=float, default=60.0, help="RSS sample period, s")
    ap.add_argument("--rss-max", type=float, default=600.0, help="RSS limit, MB")
    ap.add_argument("--growth-max", type=float, default=0.5,
                    help="largest RSS slope over the second half counted as no growth, MB/min")
    ap.add_argument("--progress-s", type=float, default=60.0)
    ap.add_argument("--json", type=Path, default=RESULTS / "soak.json")
    ap.add_argument("--first-walk", type=Path, default=None,
                    help="use this existing mixed-walk (of seed --seed) as the first chunk "
                    "instead of rendering it (frames hard-linked, corrupted ones copied)")
    ap.add_argument("--validate-s", type=float, default=600.0,
                    help="time budget for decoding the recording's frames at the end")
    ap.add_argument("--chunk-s", type=float, default=None,
                    help="cut each mixed-walk chunk to this many seconds (tests; default whole)")
    ap.add_argument("--make-chunk", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.make_chunk is not None:  # the generator subprocess
        make_chunk(args.make_chunk, args.seed, args.chunk_s)
        return 0
    logging.basicConfig(level=logging.ERROR, format="%(asctime)s %(levelname)s %(message)s")

    t_start = time.monotonic()
    feeder = ChunkFeeder(args.work / "chunks", args.seed, args.corrupt, keep=args.keep,
                         chunk_s=args.chunk_s, first_walk=args.first_walk)
    print(f"soak: rendering the first chunk (mixed-walk seed {args.seed}) ...", flush=True)
    first = feeder.take(wait_s=1800.0)
    if first is None:
        print(f"soak: no chunk could be made: {feeder.errors}", file=sys.stderr)
        feeder.close()
        return 2
    rig = WalkReader(first.path).rig
    settings = load_settings(rig, "default")
    total_frames = int(round(args.minutes * 60 * rig.fps))
    outage_at = args.outage_at if args.outage_at is not None else args.minutes * 60 / 3
    cam = SoakCamera(feeder, first, total_frames=total_frames, nan_every=args.nan_every,
                     imu_every=args.imu_every, imu_gap=args.imu_gap, outage_at_s=outage_at,
                     outage_s=args.outage_s,
                     backoff_s=list(settings.thresholds.runtime.reconnect_backoff_s))
    rec_path = args.work / "recording"
    if rec_path.exists():
        shutil.rmtree(rec_path)
    # compile the edge detector's kernels before the clock starts (numba compiles on the first
    # frame holding the GIL, which would stall capture and look like a camera fault)
    from assistant.pipeline import Pipeline

    warm = Pipeline(settings)
    for fb in WalkReader(first.path, streams=("depth", "left")):
        warm.process(fb)
        break
    warm.close()
    sink = CountingSink()
    app = App(settings, Limited(cam), sink, record_to=None if args.no_record else rec_path,
              record_streams=("depth", "left"), rss_every_s=args.rss_every)
    print(f"soak: {args.minutes:g} min of walk = {total_frames} frames, chunks of "
          f"{first.n_frames} frames, {args.corrupt} corrupt per chunk, outage at "
          f"{outage_at:.0f} s walk time for {args.outage_s:g} s"
          + (f", wall limit {args.max_wall_min:g} min" if args.max_wall_min else ""), flush=True)

    base = {"minutes_requested": args.minutes, "max_wall_min": args.max_wall_min,
            "scenario": SCENARIO, "first_seed": args.seed,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "params": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "loadavg_start": list(os.getloadavg())}
    done = threading.Event()

    def progress() -> None:
        while not done.wait(args.progress_s):
            snap = app.snapshot()
            walk_min = snap["frames_in"] / rig.fps / 60
            with app._lock:
                faults = list(app.faults)
            write_json(args.json, {**base, "status": "running", "progress": snap,
                                   "walk_minutes_so_far": walk_min,
                                   "chunks_generated": list(feeder.generated),
                                   "chunks_played": list(cam.chunks_played),
                                   "faults": fault_summary(cam, faults, snap["fault_counts"],
                                                           list(sink.said)),
                                   "loadavg": list(os.getloadavg())})
            rss_now = snap["rss_mb"][-1][1] if snap["rss_mb"] else float("nan")
            print(f"  [{snap['wall_s'] / 60:5.1f} min wall] {snap['frames_in']} frames "
                  f"({walk_min:.2f} min walk), RSS {rss_now:.0f} MB, "
                  f"faults {snap['fault_counts']}", flush=True)
            if args.max_wall_min and time.monotonic() - t_start > args.max_wall_min * 60:
                app.request_stop(f"wall limit {args.max_wall_min:g} min")

    prog = threading.Thread(target=progress, name="soak-progress", daemon=True)
    prog.start()
    import signal

    # SIGTERM (e.g. a time limit outside) ends the run like "stop": checks and JSON still written
    signal.signal(signal.SIGTERM, lambda signum, _f: app.request_stop(f"signal {signum}"))
    crashed = ""
    try:
        rep = app.run()
    except Exception as exc:  # noqa: BLE001 - the soak reports a crash instead of dying
        crashed = f"{type(exc).__name__}: {exc}"
        logging.exception("the runtime crashed")
        rep = app.report()
    done.set()
    feeder.close()
    wall = rep.wall_s

    checks = {"no crash": not crashed and not any(
        f["kind"] in ("processing_died", "source_failed") for f in rep.faults)}
    checks.update(fault_check(cam, rep.faults, rep.fault_counts))
    rec_detail = "not recorded"
    if not args.no_record:
        rec_ok, rec_detail = validate_recording(rec_path, rep.record_frames, args.validate_s)
        checks["recording opens and decodes cleanly"] = rec_ok
    rss = rep.rss_mb
    growth = growth_mb_per_min(rss, wall)
    rss_end = rss[-1][1] if rss else float("nan")
    checks[f"RSS <= {args.rss_max:g} MB at the end"] = bool(rss_end <= args.rss_max)
    checks[f"no RSS growth over the second half (<= {args.growth_max:g} MB/min)"] = bool(
        np.isfinite(growth) and growth <= args.growth_max)
    walk_min = rep.frames_in / rig.fps / 60
    complete = rep.frames_in >= total_frames

    print()
    print(rep.format())
    print(f"\nwall {wall / 60:.1f} min for {walk_min:.2f} min of walk time "
          f"({rep.fps:.1f} frames/s)" + ("" if complete else
                                         f" -- stopped early: {rep.stopped_by}"))
    summ = fault_summary(cam, rep.faults, rep.fault_counts, sink.said)
    inj = summ["injected"]
    print(f"chunks: {len(feeder.generated)} generated, {len(cam.chunks_played)} played "
          f"(seeds {[c['seed'] for c in cam.chunks_played]})")
    print(f"injected: {len(inj['corrupt_frames'])} corrupt frames, {inj['nan_depth_frames']} "
          f"NaN-depth frames, {inj['frames_without_imu']} frames without IMU in "
          f"{inj['imu_gaps']} gaps, outage {'yes' if inj['outage'] else 'no'}")
    print(f"reported: {rep.fault_counts}; 'IMU missing' said {summ['imu_missing_said']}x")
    print("camera events: " + "; ".join(f"{f['t_s']:.1f} s {f['kind']}"
                                        for f in summ["camera_events"]))
    print(f"recording: {rec_detail}")
    print("memory curve (t s, RSS MB): " + ", ".join(f"({t:.0f}, {r:.0f})" for t, r in rss))
    print(f"RSS growth over the second half: {growth:+.2f} MB/min")
    for name, ok in checks.items():
        print(f"  [{'ok' if ok else 'FAIL'}] {name}")
    out = {**base, "status": "finished" if complete else f"stopped early: {rep.stopped_by}",
           "walk_minutes_run": walk_min, "wall_s": wall, "crashed": crashed, "checks": checks,
           "all_ok": all(checks.values()), "rss_mb_end": rss_end,
           "rss_growth_mb_per_min": growth, "memory_curve": rss, "recording": rec_detail,
           "chunks_generated": feeder.generated, "chunks_played": cam.chunks_played,
           "chunk_errors": feeder.errors, "faults": summ, "report": rep.to_json(),
           "loadavg_end": list(os.getloadavg())}
    write_json(args.json, out)
    print(f"wrote {args.json}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
