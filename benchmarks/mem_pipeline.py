"""Memory growth of the pipeline (and of the runtime around it) over a long replayed walk.

The soak (``benchmarks/soak.py``) says *whether* the resident set grows; this script says *what*
grows. It replays one walk over and over (each pass shifted in time and index, as the soak chains
its chunks, so trackers see one continuous walk), injects the soak's NaN-depth frames and IMU
gaps, and measures, every ``--sample-every`` frames:

- the resident set (``psutil``), and glibc's own account of its heap (``mallinfo2``: bytes in
  use by live allocations ``uordblks`` against bytes mapped ``arena + hblkhd``; free bytes held
  ``fordblks``) -- RSS that grows while ``in use`` stays flat is allocator fragmentation or
  retention, not a leak;
- optionally after ``malloc_trim(0)`` (``--trim``): RSS that drops back to flat was free memory
  glibc kept;
- with ``--trace``: Python's ``tracemalloc`` (numpy reports its buffers to it) started after the
  warm-up frames, a snapshot at the first sample after warm-up and one at the end, compared by
  traceback (``--depth`` frames deep); the top growth is printed with its traceback;
- live Python objects by type (``gc.get_objects()``) at the same two moments.

Modes: ``--mode pipeline`` calls :meth:`assistant.pipeline.Pipeline.process` in a plain loop
(frames decoded by :class:`~assistant.sensing.walk.WalkReader`, no prefetch thread);
``--mode app`` runs the same frames through :class:`assistant.app.App` (capture, processing,
speech, watchdog threads; :class:`~assistant.sensing.sources.WalkSource` with its prefetch
thread; recording to ``--record`` when given).

The RSS slope is the least-squares slope over the samples after ``--skip-frac`` of the run
(MB per 1000 frames and, at the run's frame rate, MB per minute). Results go to
``benchmarks/results/<--name>.json``.

Usage::

    nice -n 15 .venv/bin/python benchmarks/mem_pipeline.py --frames 3000 --trace
    MALLOC_ARENA_MAX=2 nice -n 15 .venv/bin/python benchmarks/mem_pipeline.py --frames 3000
    nice -n 15 .venv/bin/python benchmarks/mem_pipeline.py --mode app --frames 3000 \\
        --record /tmp/memory/rec
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import dataclasses
import gc
import json
import os
import shutil
import sys
import threading
import time
import tracemalloc
import types
from collections.abc import Iterator
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.sensing.walk import WalkReader  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.types import FrameBundle, ImuSample  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]


try:
    _LIBC = ctypes.CDLL("libc.so.6")
    _LIBC.mallinfo2.restype = _Mallinfo2
    _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
except (OSError, AttributeError):  # not glibc: RSS only
    _LIBC = None


def malloc_stats_mb() -> dict[str, float]:
    """glibc heap account in MB: ``in_use`` (live malloc'd bytes, main arena + thread arenas +
    mmapped blocks), ``free_held`` (free bytes glibc keeps), ``mapped`` (arena + mmap)."""
    if _LIBC is None:
        return {}
    mi = _LIBC.mallinfo2()
    mb = 2.0 ** 20
    return {"in_use": (mi.uordblks + mi.hblkhd) / mb, "free_held": mi.fordblks / mb,
            "mapped": (mi.arena + mi.hblkhd) / mb, "mmap_blocks": float(mi.hblks)}


def pymalloc_stats_mb() -> dict[str, float]:
    """Python's small-object allocator (its 1 MiB arenas are mmapped, outside glibc's
    account): ``py_arenas`` mapped, ``py_in_use`` in allocated blocks
    (``sys._debugmallocstats``, read from the C stderr)."""
    import re
    import tempfile

    with tempfile.TemporaryFile(mode="w+") as f:
        sys.stderr.flush()
        fd = os.dup(2)
        os.dup2(f.fileno(), 2)
        try:
            sys._debugmallocstats()
        finally:
            os.dup2(fd, 2)
            os.close(fd)
        f.seek(0)
        text = f.read()
    out: dict[str, float] = {}
    m = re.search(r"(\d+) arenas \* \d+ bytes/arena\s+=\s+([\d,]+)", text)
    if m:
        out["py_arenas"] = int(m.group(2).replace(",", "")) / 2**20
    m = re.search(r"# bytes in allocated blocks\s+=\s+([\d,]+)", text)
    if m:
        out["py_in_use"] = int(m.group(1).replace(",", "")) / 2**20
    return out


def malloc_trim() -> None:
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


def rss_split_mb() -> dict[str, float]:
    """RSS split by kind (``/proc/self/status``): ``rss_anon`` (heap, stacks, arenas: what a
    leak grows), ``rss_file`` (mapped library / code pages touched so far)."""
    out: dict[str, float] = {}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(("RssAnon:", "RssFile:", "RssShmem:")):
                key, val = line.split(":", 1)
                out["rss_" + key[3:].lower()] = int(val.split()[0]) / 1024
    except OSError:
        pass
    return out


def rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope dy/dx (NaN with fewer than 3 points)."""
    if len(xs) < 3:
        return float("nan")
    return float(np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)[0])


def looped_frames(walk: Path, n_frames: int, *, nan_every: int, imu_every: int, imu_gap: int,
                  streams: tuple[str, ...] = ("depth", "left")) -> Iterator[FrameBundle]:
    """``n_frames`` frames of ``walk`` played over and over, each pass shifted in index and
    time (one continuous walk), with the soak's injected faults: every ``nan_every``-th frame
    all-NaN depth, ``imu_gap`` frames without IMU every ``imu_every`` frames."""
    reader = WalkReader(walk, streams=streams)
    ts = reader.timestamps_ns
    dur = int(ts[-1]) - int(ts[0])
    span_t = dur + dur // max(len(ts) - 1, 1)
    span_i = max(reader.frame_indices) + 1
    off_i = off_t = 0
    n = 0
    while True:
        for fb in reader.frames(prefetch=0):
            if off_i or off_t:
                imu = tuple(ImuSample(s.timestamp_ns + off_t, s.accel_mps2, s.gyro_radps)
                            for s in fb.imu)
                fb = dataclasses.replace(fb, index=fb.index + off_i,
                                         timestamp_ns=fb.timestamp_ns + off_t, imu=imu)
            yield inject_faults(fb, nan_every=nan_every, imu_every=imu_every, imu_gap=imu_gap)
            n += 1
            if n >= n_frames:
                return
        off_i += span_i
        off_t += span_t


def inject_faults(fb: FrameBundle, *, nan_every: int, imu_every: int,
                  imu_gap: int) -> FrameBundle:
    """The soak's injected faults on frame ``fb`` (by its index): all-NaN depth on every
    ``nan_every``-th frame, no IMU samples on ``imu_gap`` frames every ``imu_every``."""
    k = fb.index
    if nan_every and k % nan_every == nan_every // 2 and fb.depth_m is not None:
        fb = dataclasses.replace(fb, depth_m=np.full_like(fb.depth_m, np.nan))
    if imu_every and (k % imu_every) < imu_gap and fb.imu:
        fb = dataclasses.replace(fb, imu=())
    return fb


class LoopedSource:
    """The walk replayed as the soak replays a chunk: a
    :class:`~assistant.sensing.sources.WalkSource` (prefetch thread, ``loop`` passes shifted
    in time and index) with the soak's faults injected, as a non-live App source that ends after
    ``n_frames`` frames."""

    live = False
    name = "mem-loop"

    def __init__(self, walk: Path, n_frames: int, prefetch: int = 2, **inject: int) -> None:
        from assistant.sensing.sources import WalkSource

        n_walk = len(WalkReader(walk))
        self.src = WalkSource(walk, streams="given", prefetch=prefetch,
                              loop=n_frames // max(n_walk, 1) + 1)
        self.rig = self.src.rig
        self.clock_start_ns = self.src.clock_start_ns
        self.n_frames = n_frames
        self._inject = inject

    def close(self) -> None:
        self.src.close()

    def __iter__(self) -> Iterator[object]:
        n = 0
        for item in self.src:
            if isinstance(item, FrameBundle):
                yield inject_faults(item, **self._inject)
                n += 1
                if n >= self.n_frames:
                    return
            else:
                yield item


_SKIP_TYPES = (type, types.ModuleType, types.FunctionType, types.BuiltinFunctionType,
               types.MethodType, threading.Thread, str, bytes, int, float, bool, type(None))


def deep_size(obj: object, seen: set[int] | None = None, limit: int = 200_000) -> int:
    """Bytes reachable from ``obj``: containers, object ``__dict__`` / ``__slots__``, numpy
    buffers (``nbytes`` of arrays owning their data); modules, functions, classes, threads and
    already-counted objects are not followed. Strings and numbers count their own size."""
    seen = set() if seen is None else seen
    total = 0
    stack = [obj]
    n = 0
    while stack and n < limit:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        n += 1
        if isinstance(o, np.ndarray):
            total += sys.getsizeof(o) if o.base is None else 112
            if o.base is not None:
                stack.append(o.base)
            continue
        if isinstance(o, (str, bytes, int, float, bool)) or o is None:
            total += sys.getsizeof(o)
            continue
        if isinstance(o, _SKIP_TYPES) or callable(o) and not hasattr(o, "__dict__"):
            continue
        try:
            total += sys.getsizeof(o)
        except TypeError:
            continue
        if isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, (list, tuple, set, frozenset, collections.deque)):
            stack.extend(o)
        elif hasattr(o, "__dict__") and not isinstance(o, type):
            stack.append(vars(o))
        slots = getattr(type(o), "__slots__", ())
        for name in (slots if isinstance(slots, (tuple, list)) else (slots,)):
            if hasattr(o, name):
                stack.append(getattr(o, name))
    return total


def state_sizes(pipe: object, app: object | None = None) -> dict[str, float]:
    """KB held by each attribute of each pipeline stage object (``slot.obj`` and
    ``slot.extra``), of the pipeline itself and, when given, of the app (pipeline, source,
    sink, settings excluded)."""
    out: dict[str, float] = {}
    shared: set[int] = set()
    settings = getattr(pipe, "settings", None)
    if settings is not None:
        deep_size(settings, shared)  # not counted anywhere
    for name, slot in getattr(pipe, "slots", {}).items():
        objs = {"obj": slot.obj, **{f"extra[{k}]": v for k, v in slot.extra.items()}}
        for what, obj in objs.items():
            if obj is None or callable(obj) and not hasattr(obj, "__dict__"):
                continue
            attrs = vars(obj) if hasattr(obj, "__dict__") else {"": obj}
            for a, v in attrs.items():
                if a in ("th", "settings", "camera", "cam"):
                    continue
                out[f"{name}.{what}.{a}"] = deep_size(v, set(shared)) / 1024
    for a, v in vars(pipe).items():
        if a in ("slots", "settings", "th", "rig", "camera", "_pool"):
            continue
        out[f"pipeline.{a}"] = deep_size(v, set(shared)) / 1024
    if app is not None:
        for a, v in vars(app).items():
            if a in ("pipeline", "source", "sink", "settings", "rt", "_threads", "_proc_thread",
                     "_say", "on_result", "visualize", "commands"):
                continue
            out[f"app.{a}"] = deep_size(v, set(shared)) / 1024
    return out


def type_counts() -> collections.Counter:
    return collections.Counter(type(o).__name__ for o in gc.get_objects())


def top_growth(before: tracemalloc.Snapshot, after: tracemalloc.Snapshot, n: int,
               depth: int) -> list[dict]:
    """The ``n`` tracebacks whose live bytes grew most from ``before`` to ``after``."""
    flt = [tracemalloc.Filter(False, tracemalloc.__file__),
           tracemalloc.Filter(False, "<frozen importlib._bootstrap>"),
           tracemalloc.Filter(False, "<unknown>")]
    stats = after.filter_traces(flt).compare_to(before.filter_traces(flt), "traceback")
    out = []
    for st in stats[:n]:
        frames = [f"{fr.filename.replace(str(REPO) + '/', '')}:{fr.lineno}"
                  for fr in st.traceback]
        out.append({"size_diff_kb": st.size_diff / 1024, "count_diff": st.count_diff,
                    "size_kb": st.size / 1024, "count": st.count, "traceback": frames})
    return out


def top_lines(before: tracemalloc.Snapshot, after: tracemalloc.Snapshot, n: int) -> list[dict]:
    """Growth grouped by the allocating source line (shorter, sums every traceback)."""
    stats = after.compare_to(before, "lineno")
    return [{"size_diff_kb": st.size_diff / 1024, "count_diff": st.count_diff,
             "where": f"{st.traceback[0].filename.replace(str(REPO) + '/', '')}:"
                      f"{st.traceback[0].lineno}"} for st in stats[:n]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--walk", type=Path, default=REPO / "out" / "bench" / "mixed-walk-1")
    ap.add_argument("--frames", type=int, default=3000, help="frames to process in all")
    ap.add_argument("--max-wall-min", type=float, default=None,
                    help="stop after this much wall time (pipeline mode)")
    ap.add_argument("--mode", choices=("pipeline", "app"), default="pipeline")
    ap.add_argument("--serial", action="store_true",
                    help="Pipeline(parallel=False): no edge worker thread")
    ap.add_argument("--warmup", type=int, default=300,
                    help="frames before the first snapshot (and before tracing starts)")
    ap.add_argument("--sample-every", type=int, default=100, help="frames between samples")
    ap.add_argument("--skip-frac", type=float, default=0.5,
                    help="the slope is fitted to the samples after this fraction of the run")
    ap.add_argument("--trim", action="store_true", help="malloc_trim(0) before each sample")
    ap.add_argument("--trace", action="store_true", help="tracemalloc snapshots")
    ap.add_argument("--depth", type=int, default=25, help="tracemalloc traceback depth")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--nan-every", type=int, default=200)
    ap.add_argument("--imu-every", type=int, default=450)
    ap.add_argument("--imu-gap", type=int, default=8)
    ap.add_argument("--prefetch", type=int, default=2, help="app mode: WalkSource prefetch")
    ap.add_argument("--record", type=Path, default=None, help="app mode: record there")
    ap.add_argument("--no-sizes", action="store_true",
                    help="skip the deep size of every stage's state at each sample")
    ap.add_argument("--name", default="mem_pipeline", help="results file name")
    args = ap.parse_args(argv)

    rig = WalkReader(args.walk).rig
    settings = load_settings(rig, "default")
    inject = dict(nan_every=args.nan_every, imu_every=args.imu_every, imu_gap=args.imu_gap)
    samples: list[dict] = []
    snaps: dict[str, tracemalloc.Snapshot] = {}
    types_at: dict[str, collections.Counter] = {}
    sizes_at: list[tuple[int, dict[str, float]]] = []
    held: dict[str, object] = {}
    t0 = time.monotonic()
    cpu0 = time.process_time()

    def sample(n_done: int) -> None:
        rec: dict = {"frames": n_done, "wall_s": round(time.monotonic() - t0, 1),
                     "cpu_s": round(time.process_time() - cpu0, 1)}
        if args.trim:
            rec["rss_before_trim_mb"] = rss_mb()
            malloc_trim()
        rec["rss_mb"] = rss_mb()
        rec.update(rss_split_mb())
        rec.update(malloc_stats_mb())
        rec.update(pymalloc_stats_mb())
        if tracemalloc.is_tracing():
            rec["traced_mb"] = tracemalloc.get_traced_memory()[0] / 2**20
        if not args.no_sizes and "pipe" in held and n_done >= args.warmup:
            try:
                sizes_at.append((n_done, state_sizes(held["pipe"], held.get("app"))))
                rec["state_mb"] = sum(sizes_at[-1][1].values()) / 1024
            except RuntimeError as exc:  # another thread changed a dict meanwhile
                print(f"  (state sizes skipped: {exc})")
        samples.append(rec)
        print(f"  {n_done:6d} frames {rec['wall_s']:7.1f} s  RSS {rec['rss_mb']:7.1f} MB "
              f"(anon {rec.get('rss_anon', float('nan')):6.1f})  "
              f"malloc in use {rec.get('in_use', float('nan')):7.1f}  free held "
              f"{rec.get('free_held', float('nan')):6.1f}  pymalloc "
              f"{rec.get('py_in_use', float('nan')):5.1f}/{rec.get('py_arenas', float('nan')):5.1f}"
              + (f"  traced {rec['traced_mb']:6.1f}" if "traced_mb" in rec else ""), flush=True)

    def checkpoint(n_done: int) -> None:
        if n_done == args.warmup:
            if args.trace:
                tracemalloc.start(args.depth)
            gc.collect()
            types_at["first"] = type_counts()
        if n_done % args.sample_every == 0:
            sample(n_done)
        if args.trace and n_done == args.warmup + args.sample_every:
            gc.collect()
            snaps["first"] = tracemalloc.take_snapshot()

    n_done = 0
    if args.mode == "pipeline":
        from assistant.pipeline import Pipeline

        pipe = Pipeline(settings, parallel=not args.serial)
        held["pipe"] = pipe
        pipe.warm_up()
        sample(0)
        for fb in looped_frames(args.walk, args.frames, **inject):
            pipe.process(fb)
            n_done += 1
            checkpoint(n_done)
            if args.max_wall_min and time.monotonic() - t0 > args.max_wall_min * 60:
                break
        pipe.close()
    else:
        from assistant.app import App

        class Sink:
            n = 0

            def say(self, a: object) -> None:
                self.n += 1

        if args.record is not None and args.record.exists():
            shutil.rmtree(args.record)
        src = LoopedSource(args.walk, args.frames, prefetch=args.prefetch, **inject)
        counted = {"n": 0}

        def on_result(_frame: FrameBundle, _res: object) -> None:
            counted["n"] += 1
            checkpoint(counted["n"])  # processing thread: tracemalloc is process-wide

        app = App(settings, src, Sink(), record_to=args.record, record_streams=("depth", "left"),
                  on_result=on_result, rss_every_s=30.0)
        held["pipe"], held["app"] = app.pipeline, app
        sample(0)
        if args.max_wall_min:
            threading.Timer(args.max_wall_min * 60, app.request_stop, ("wall limit",)).start()
        rep = app.run()
        n_done = counted["n"]
        print(rep.format())
        if args.record is not None:
            shutil.rmtree(args.record, ignore_errors=True)
    wall = time.monotonic() - t0
    gc.collect()
    sample(n_done)
    samples[-1]["final"] = True  # after the run and a collection: not in the slope
    result: dict = {"args": {k: str(v) if isinstance(v, Path) else v
                             for k, v in vars(args).items()},
                    "env": {k: os.environ[k] for k in os.environ if k.startswith("MALLOC_")},
                    "frames": n_done, "wall_s": wall, "fps": n_done / wall if wall else 0.0,
                    "loadavg_end": list(os.getloadavg()), "samples": samples}
    tail = [s for s in samples if s["frames"] >= args.skip_frac * n_done and s["frames"] > 0
            and not s.get("final")]
    fr = [s["frames"] for s in tail]
    fit: dict = {}
    for key in ("rss_mb", "rss_anon", "rss_file", "in_use", "free_held", "py_in_use",
                "py_arenas", "traced_mb", "rss_before_trim_mb", "state_mb"):
        if tail and key in tail[0]:
            fit[key] = slope(fr, [s[key] for s in tail]) * 1000.0  # MB per 1000 frames
    # per minute at the soak's sustained rate (10 frames/s: the 30-minute soak's rate)
    result["slope_mb_per_1000_frames"] = fit
    result["slope_mb_per_min_at_10fps"] = {k: v * 0.6 for k, v in fit.items()}
    print(f"\n{n_done} frames in {wall:.0f} s ({result['fps']:.1f} frames/s); slopes over "
          f"frames >= {args.skip_frac:.0%} of the run, MB per 1000 frames (x0.6 = MB/min at "
          f"10 fps): " + ", ".join(f"{k} {v:+.3f}" for k, v in fit.items()))
    if len(sizes_at) >= 2:
        (n_a, a), (n_b, b) = sizes_at[0], sizes_at[-1]
        grow = sorted(((b.get(k, 0.0) - a.get(k, 0.0), k) for k in set(a) | set(b)),
                      reverse=True)
        result["state_growth_kb"] = {"from_frame": n_a, "to_frame": n_b,
                                     "top": [{"what": k, "kb_added": d, "kb_now": b.get(k, 0.0)}
                                             for d, k in grow[:args.top]]}
        result["state_kb_curve"] = [(n, round(sum(d.values()), 1)) for n, d in sizes_at]
        print(f"state growth from frame {n_a} to {n_b} (KB): " + ", ".join(
            f"{k} {d:+.1f} (now {b.get(k, 0.0):.0f})" for d, k in grow[:args.top] if d > 0.5))
    if "first" in types_at:
        now = type_counts()
        diff = sorted(((now[k] - types_at["first"].get(k, 0), k) for k in now), reverse=True)
        result["object_growth"] = [{"type": k, "added": d, "now": now[k]}
                                   for d, k in diff[:args.top] if d > 0]
        print("live Python objects added since warm-up (type: +n):",
              ", ".join(f"{k}: +{d}" for d, k in diff[:args.top] if d > 0))
    if "first" in snaps:
        last = tracemalloc.take_snapshot()
        result["tracemalloc_top"] = top_growth(snaps["first"], last, args.top, args.depth)
        result["tracemalloc_lines"] = top_lines(snaps["first"], last, args.top)
        print(f"\ntracemalloc: growth from frame {args.warmup + args.sample_every} to {n_done}")
        for st in result["tracemalloc_lines"]:
            print(f"  {st['size_diff_kb']:+9.1f} KB {st['count_diff']:+7d}  {st['where']}")
        print("\nby traceback:")
        for st in result["tracemalloc_top"][:8]:
            print(f"  {st['size_diff_kb']:+9.1f} KB {st['count_diff']:+7d} blocks")
            for f in st["traceback"]:
                print(f"        {f}")
        tracemalloc.stop()
    out = RESULTS / f"{args.name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
