"""Whole-pipeline speed at 640x400: throughput, per-stage times, and runtime latency.

Calls exactly what the app calls: :meth:`assistant.pipeline.Pipeline.process` per frame, and the
threaded :class:`assistant.app.App` for latency.

1. **depth given** -- frames of a simulated walk (decoded into memory first, so disk and PNG
   decoding are not counted) through ``Pipeline.process`` one after another: sustained
   frames/s, per-frame time percentiles, per-stage medians.
2. **runtime, realtime** -- the same frames delivered by a live source at the walk's 15 Hz
   through the App (capture -> latest-frame-wins -> processing -> speech): frame latency from
   arrival to decision (p50 / p95 / p99) and the fraction of frames dropped.
3. **host stereo** -- the frames' rectified left/right pair only (no depth), stereo matched on
   the host then the whole pipeline, with both matchers of
   :func:`assistant.pipeline.host_stereo` (``bm``, the default, and ``sgbm``):

   a. *sequential*: ``Pipeline(stereo="sgbm")`` matching inside ``process`` (the two matchers
      interleaved frame by frame, A/B): frames/s and per-frame time percentiles;
   b. *runtime, pipelined*: the App with ``stereo="sgbm"`` (its stereo thread matches frame n+1
      while processing runs frame n) fed as fast as it takes frames: frames/s and the latency
      from a frame entering the runtime to its decision (p50 / p95 / p99); runs alternate
      bm, sgbm, bm, sgbm and the better of each pair is kept.

Prints a table and writes ``benchmarks/results/pipeline.json``.

Usage::

    .venv/bin/python benchmarks/bench_pipeline.py [--walk DIR] [--frames 150] [--skip-sgbm] \
        [--override X.toml]

Without ``--walk`` the simulator's ``approach-up`` seed 1 walk is generated into
``out/bench/approach-up-1`` on first use.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.app import App, percentiles  # noqa: E402
from assistant.pipeline import Pipeline, host_stereo  # noqa: E402
from assistant.sensing.sources import IterableSource  # noqa: E402
from assistant.sensing.walk import WalkReader  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.types import FrameBundle  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
DEFAULT_WALK = REPO / "out" / "bench" / "approach-up-1"


class _NullSink:
    def __init__(self) -> None:
        self.n = 0

    def say(self, a: object) -> None:
        self.n += 1


def generate_walk(out: Path, scenario: str, seed: int, duration_s: float | None = None) -> Path:
    """Write a simulated walk (all its streams, truth included) with the project's WalkWriter,
    from :func:`assistant.sensing.simulate.make_walk`."""
    from assistant.sensing.simulate import SimOptions, make_walk
    from assistant.sensing.walk import WalkWriter

    walk = make_walk(scenario, seed, options=SimOptions(duration_s=duration_s))
    streams = ["depth", "left"] + (["right"] if walk.options.render_right else []) + (
        ["rgb"] if getattr(walk, "render_rgb", False) else [])
    t0 = time.perf_counter()
    with WalkWriter(out, walk.rig, source=f"simulate:{scenario}:{seed}", streams=streams,
                    extra={"scenario": scenario, "seed": seed}, overwrite=True) as w:
        for k, (fb, ft) in enumerate(walk.frames()):
            w.add_frame(fb, ft)
            if k % 300 == 0:
                print(f"  {out.name}: frame {k}/{walk.n_frames} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
        w.set_walk_truth(walk.truth)
    return out


def load_frames(walk: Path, n: int) -> tuple[list[FrameBundle], object]:
    if not (walk / "meta.json").exists():
        print(f"generating {walk} (simulator approach-up, seed 1) ...", flush=True)
        generate_walk(walk, "approach-up", 1)
    probe = WalkReader(walk)
    reader = WalkReader(walk, streams=tuple(x for x in probe.meta.streams
                                            if x in ("depth", "disparity", "left", "right")))
    frames = []
    for fb in reader:
        frames.append(fb)
        if len(frames) >= n:
            break
    return frames, reader.rig


def _pipeline(settings, stereo: str, method: str | None):
    pipe = Pipeline(settings, stereo=stereo)  # type: ignore[arg-type]
    if method is not None:  # the matcher Pipeline._depth would build, of the chosen method
        pipe._host_stereo = host_stereo(settings.rig.camera, settings.rig.depth_min_m, method)
    return pipe


def run_sequential(settings, frames: list[FrameBundle], stereo: str) -> dict:
    return run_interleaved(settings, frames, {"": (stereo, None)})[""]


def run_interleaved(settings, frames: list[FrameBundle], configs: dict[str, tuple[str, str | None]]
                    ) -> dict[str, dict]:
    """Each config (stereo mode, host matcher) has its own pipeline; every frame goes through
    all of them in turn (A/B on a shared machine). Per config: frames/s (sum of its frame
    times), per-frame wall and CPU percentiles, per-stage medians."""
    for stereo, method in configs.values():
        _pipeline(settings, stereo, method).process(frames[0])  # warm-up (imports, kernels)
    pipes = {k: _pipeline(settings, *cfg) for k, cfg in configs.items()}
    per_stage: dict[str, dict[str, list[float]]] = {k: {} for k in configs}
    totals: dict[str, list[float]] = {k: [] for k in configs}
    cpu: dict[str, list[float]] = {k: [] for k in configs}
    n_staircases = dict.fromkeys(configs, 0)
    for fb in frames:
        for k, pipe in pipes.items():
            t = time.perf_counter()
            c = time.process_time()
            res = pipe.process(fb)
            totals[k].append((time.perf_counter() - t) * 1e3)
            cpu[k].append((time.process_time() - c) * 1e3)
            n_staircases[k] += bool(res.staircases)
            for name, v in res.timings_ms.items():
                per_stage[k].setdefault(name, []).append(v)
    out = {}
    for k, pipe in pipes.items():
        wall = sum(totals[k]) / 1e3
        out[k] = {
            "frames": len(frames), "wall_s": wall, "fps": len(frames) / wall,
            "frame_ms": percentiles(totals[k]),
            "frame_cpu_ms": percentiles(cpu[k]),
            "stage_ms": {n: percentiles(v) | {"n": len(v)} for n, v in per_stage[k].items()},
            "frames_with_staircase": n_staircases[k],
            "stage_status": pipe.stage_status,
        }
        pipe.close()
    return out


def run_runtime_stereo(settings, pairs: list[FrameBundle], method: str) -> dict:
    """The App with host stereo pipelined (its stereo thread), fed as fast as it takes frames."""
    src = IterableSource(pairs, settings.rig, live=False)
    c = time.process_time()
    app = App(settings, src, _NullSink(), stereo="sgbm", stereo_method=method, rss_every_s=5.0)
    rep = app.run()
    cpu = (time.process_time() - c) * 1e3 / max(rep.frames_processed, 1)
    return {"method": method, "frames_in": rep.frames_in,
            "frames_processed": rep.frames_processed, "frames_dropped": rep.frames_dropped,
            "fps": rep.fps, "wall_s": rep.wall_s, "latency_ms": rep.latency_ms,
            "cpu_ms_per_frame": cpu,
            "stereo_ms": rep.stage_ms.get("stereo", {}),
            "pipeline_total_ms": rep.stage_ms.get("total", {})}


def run_runtime(settings, frames: list[FrameBundle], fps: float) -> dict:
    src = IterableSource(frames, settings.rig, live=True, period_s=1.0 / fps)
    app = App(settings, src, _NullSink(), rss_every_s=5.0)
    rep = app.run()
    return {"frames_in": rep.frames_in, "frames_processed": rep.frames_processed,
            "frames_dropped": rep.frames_dropped,
            "drop_fraction": rep.frames_dropped / max(rep.frames_in, 1),
            "processed_fps": rep.fps, "latency_ms": rep.latency_ms, "source_fps": fps}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--walk", type=Path, default=DEFAULT_WALK)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--skip-sgbm", action="store_true")
    ap.add_argument("--skip-runtime", action="store_true")
    ap.add_argument("--json", type=Path, default=RESULTS / "pipeline.json")
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override TOML (e.g. [thresholds.escalator] switches)")
    args = ap.parse_args(argv)

    frames, rig = load_frames(args.walk, args.frames)
    settings = load_settings(rig, "default", overrides=args.override)
    cam = settings.rig.camera
    print(f"walk {args.walk}: {len(frames)} frames {cam.width}x{cam.height}, rig {rig.name}")
    out: dict = {"walk": str(args.walk), "width": cam.width, "height": cam.height,
                 "machine": {"python": platform.python_version(), "cpus": _cpus(),
                             "platform": platform.platform(),
                             "loadavg_start": _loadavg()},
                 "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    seq = run_sequential(settings, frames, "given")
    out["depth_given"] = seq
    rows = [("depth given, sequential", seq["fps"], seq["frame_ms"])]
    if not args.skip_runtime:
        out["runtime_realtime"] = rt = run_runtime(settings, frames, rig.fps)
    if not args.skip_sgbm:
        pairs = [dataclasses.replace(fb, depth_m=None, disparity_px=None) for fb in frames
                 if fb.left is not None and fb.right is not None]
        if pairs:
            seq2 = run_interleaved(settings, pairs, {"bm": ("sgbm", "bm"),
                                                     "sgbm": ("sgbm", "sgbm")})
            out["host_stereo_sequential"] = seq2
            out["host_sgbm"] = seq2["bm"]  # the pipeline's host stereo (default matcher)
            for m in ("bm", "sgbm"):
                rows.append((f"host {m.upper()} + pipeline, seq.", seq2[m]["fps"],
                             seq2[m]["frame_ms"]))
            runs: dict[str, list[dict]] = {"bm": [], "sgbm": []}
            for m in ("bm", "sgbm", "bm", "sgbm"):
                runs[m].append(run_runtime_stereo(settings, pairs, m))
            best = {m: max(r, key=lambda x: x["fps"]) for m, r in runs.items()}
            out["host_stereo_runtime"] = {"best": best, "runs": runs}
            for m in ("bm", "sgbm"):
                rows.append((f"host {m.upper()}, runtime pipelined", best[m]["fps"],
                             best[m]["latency_ms"]))
        else:
            out["host_sgbm"] = {"skipped": "the walk has no right images"}

    print(f"\n{'mode':<36}{'fps':>7}{'p50 ms':>9}{'p95 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    for name, fps, ms in rows:
        print(f"{name:<36}{fps:>7.1f}{ms['p50']:>9.1f}{ms['p95']:>9.1f}{ms['p99']:>9.1f}"
              f"{ms['max']:>9.1f}")
    print("(runtime rows: latency from a frame entering the runtime to its decision)")
    if "runtime_realtime" in out:
        lat = rt["latency_ms"]
        label = f"runtime @ {rig.fps:.0f} Hz (latency)"
        print(f"{label:<36}{rt['processed_fps']:>7.1f}"
              f"{lat['p50']:>9.1f}{lat['p95']:>9.1f}{lat['p99']:>9.1f}{lat['max']:>9.1f}"
              f"   dropped {rt['frames_dropped']}/{rt['frames_in']}")
    print(f"CPU time per frame (all threads; what a quiet machine needs): depth given p50 "
          f"{seq['frame_cpu_ms']['p50']:.0f} ms"
          + "".join(f", host {m.upper()} p50 {v['frame_cpu_ms']['p50']:.0f} ms"
                    for m, v in out.get("host_stereo_sequential", {}).items()))
    print(f"\n{'stage (depth given)':<24}{'p50 ms':>9}{'p95 ms':>9}{'mean ms':>9}")
    for k, st in sorted(seq["stage_ms"].items(), key=lambda kv: -kv[1]["p50"]):
        print(f"{k:<24}{st['p50']:>9.1f}{st['p95']:>9.1f}{st['mean']:>9.1f}")
    absent = {k: v for k, v in seq["stage_status"].items() if v != "ok"}
    if absent:
        print("stages absent:", "; ".join(f"{k}: {v}" for k, v in absent.items()))
    out["machine"]["loadavg_end"] = _loadavg()
    print(f"load average (1/5/15 min) at start {out['machine']['loadavg_start']}, "
          f"end {out['machine']['loadavg_end']} on {_cpus()} cores: quote medians of quiet runs")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(f"wrote {args.json}")
    return 0


def _loadavg() -> list[float]:
    import os

    return [round(x, 2) for x in os.getloadavg()]


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


if __name__ == "__main__":
    sys.exit(main())
