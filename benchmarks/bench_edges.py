"""Speed of the stair-edge detector at 640x400 (issue 4): per stage, median over repeated runs.

Times :func:`assistant.detect.edges.detect_edges` (the function the pipeline calls) on
simulated OAK-D frames (oakd-helmet rig, 640x400, stereo noise model) of an approaching
staircase (up and down), a descent, a corridor and a bookcase (many shelf edges for the
tread test of ``step_support``, part of "extract"), with the disparity image as the pipeline
passes it. Stages as timed inside ``detect_edges``: normals, orientation (δ, eq. 1), costs
(C1/C2, eqs. 2-4), extract (Otsu, regions, RDP, fits, 3D) and drops (drop edges, beyond the
paper); each as wall time and as CPU time of the calling thread (``EdgeResult.cpu_ms``).

Harms et al. 2015 report 40 + 5 + 5.5 + 20 = 70.5 ms for normals + δ + both costs + edge
extraction (C++, 2.67 GHz dual core); the target here is <= 20 ms for the same four stages.
The machine is shared: rerun when it is quiet and quote medians; the CPU times are less
sensitive to other processes than the wall times.

A/B: with ``--baseline DIR`` (a checkout of an older version, e.g.
``git archive <commit> | tar -x -C DIR``) the same frames also run through that version's
``detect_edges`` in a worker process, interleaved call by call with the current one, so both
see the same machine load. A baseline without ``EdgeResult.cpu_ms`` gets its per-stage CPU
times from a second call per request with its module clock switched to ``time.thread_time``.

Usage::

    .venv/bin/python benchmarks/bench_edges.py [--repeats 30] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PAPER_MS = {"normals": 40.0, "orientation": 5.0, "costs": 5.5, "extract": 20.0}
FRAMES = (("approach-up", 100), ("approach-down", 100), ("descend", 104), ("corridor", 60),
          ("shelving", 92))
STAGES = ("normals", "orientation", "costs", "extract", "drops", "total")

# The worker: builds the same frames with the tree on its sys.path, then runs one call of
# detect_edges per input line (a frame index) and answers with one JSON line of timings.
WORKER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from assistant.detect.edges import detect_edges
from assistant.sensing.simulate import make_walk
from assistant.settings import load_settings
th = load_settings("oakd-helmet", user=None).thresholds.edges
frames = json.loads(sys.argv[2])
inputs = []
for sc, k in frames:
    walk = make_walk(sc, 0)
    fb, ft = walk.frame(min(k, walk.n_frames - 1))
    inputs.append((fb.depth_m, fb.disparity_px, ft.gravity_cam, walk.rig.camera))
for depth, disp, g, cam in inputs:
    detect_edges(depth, g, cam, th, disparity_px=disp)
print("ready", flush=True)
import types
import assistant.detect.edges as edges_mod
thread_clock = types.SimpleNamespace(perf_counter=time.thread_time, thread_time=time.thread_time)
for line in sys.stdin:
    depth, disp, g, cam = inputs[int(line)]
    c0 = time.thread_time()
    r = detect_edges(depth, g, cam, th, disparity_px=disp)
    cpu_call = (time.thread_time() - c0) * 1e3
    cpu = getattr(r, "cpu_ms", None) or {}
    if not cpu:  # an older version without cpu_ms: a second call with its clock on CPU time
        edges_mod.time = thread_clock
        cpu = detect_edges(depth, g, cam, th, disparity_px=disp).timings_ms
        edges_mod.time = time
    print(json.dumps({"wall": r.timings_ms, "cpu": cpu, "cpu_call": cpu_call,
                      "segments": len(r.segments)}), flush=True)
"""


class Runner:
    """One version of ``detect_edges``: in this process (``tree`` None) or in a worker."""

    def __init__(self, tree: Path | None) -> None:
        self.proc = None
        if tree is None:
            from assistant.detect.edges import detect_edges
            from assistant.sensing.simulate import make_walk
            from assistant.settings import load_settings
            self.detect = detect_edges
            self.th = load_settings("oakd-helmet", user=None).thresholds.edges
            self.inputs = []
            for sc, k in FRAMES:
                walk = make_walk(sc, 0)
                fb, ft = walk.frame(min(k, walk.n_frames - 1))
                self.inputs.append((fb.depth_m, fb.disparity_px, ft.gravity_cam,
                                    walk.rig.camera))
            for i in range(len(self.inputs)):
                self.run(i)  # warm-up (compiles / loads the numba kernels)
            return
        env = dict(os.environ, PYTHONPATH=str(tree))
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, str(tree), json.dumps(FRAMES)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     cwd=str(tree), env=env)
        if self.proc.stdout is None or self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError(f"baseline worker in {tree} did not start")

    def run(self, i: int) -> dict:
        if self.proc is None:
            depth, disp, g, cam = self.inputs[i]
            c0 = time.thread_time()
            r = self.detect(depth, g, cam, self.th, disparity_px=disp)
            cpu = (time.thread_time() - c0) * 1e3
            return {"wall": r.timings_ms, "cpu": r.cpu_ms, "cpu_call": cpu,
                    "segments": len(r.segments)}
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{i}\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        if self.proc is not None and self.proc.stdin is not None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


def summarise(samples: list[dict]) -> dict:
    """Medians over all calls: wall and CPU per stage, the four paper stages, the whole call."""
    out: dict = {"wall_ms": {}, "cpu_ms": {}}
    for s in STAGES:
        out["wall_ms"][s] = float(np.median([x["wall"][s] for x in samples]))
        if all(s in x["cpu"] for x in samples):
            out["cpu_ms"][s] = float(np.median([x["cpu"][s] for x in samples]))
    out["wall_ms"]["core4"] = float(np.median([sum(x["wall"][s] for s in PAPER_MS)
                                               for x in samples]))
    if all(all(s in x["cpu"] for s in PAPER_MS) for x in samples):
        out["cpu_ms"]["core4"] = float(np.median([sum(x["cpu"][s] for s in PAPER_MS)
                                                  for x in samples]))
    out["cpu_ms"]["call"] = float(np.median([x["cpu_call"] for x in samples]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="checkout of an older version to run interleaved (A/B)")
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "bench_edges.json")
    args = ap.parse_args(argv)
    runners = {"current": Runner(None)}
    if args.baseline is not None:
        runners["baseline"] = Runner(args.baseline.resolve())
    load0 = os.getloadavg()[0]
    samples: dict[str, list[dict]] = {k: [] for k in runners}
    per_frame: dict[str, dict[str, list[dict]]] = {k: {} for k in runners}
    names = [f"{sc}#{k}" for sc, k in FRAMES]
    for _ in range(args.repeats):
        for i, name in enumerate(names):
            for key, runner in runners.items():  # interleaved: A, B, A, B, ...
                r = runner.run(i)
                samples[key].append(r)
                per_frame[key].setdefault(name, []).append(r)
    load1 = os.getloadavg()[0]
    for runner in runners.values():
        runner.close()
    paper = sum(PAPER_MS.values())
    print(f"detect_edges at 640x400, {args.repeats} runs per frame and version, "
          f"{len(names)} frames, load average {load0:.1f} -> {load1:.1f} on "
          f"{os.cpu_count()} cores")
    cols = list(STAGES[:-1]) + ["core4", "total"]
    print(f"{'version / frame':34s}" + "".join(f"{c:>12s}" for c in cols) + f"{'segs':>6s}")
    result: dict = {}
    for key in runners:
        summ = summarise(samples[key])
        result[key] = summ
        for name in names:
            fs = summarise(per_frame[key][name])
            print(f"{key + ' ' + name:34s}" + "".join(
                f"{fs['wall_ms'][c]:12.2f}" for c in cols)
                + f"{per_frame[key][name][-1]['segments']:6d}")
        print(f"{key + ' median wall':34s}" + "".join(f"{summ['wall_ms'][c]:12.2f}" for c in cols))
        if summ["cpu_ms"].get("core4") is not None:
            print(f"{key + ' median CPU':34s}" + "".join(
                f"{summ['cpu_ms'][c]:12.2f}" for c in cols))
        else:
            print(f"{key + ' median CPU (whole call)':34s}" + " " * 12 * (len(cols) - 1)
                  + f"{summ['cpu_ms']['call']:12.2f}")
    cur = result["current"]
    core_wall = cur["wall_ms"]["core4"]
    core_cpu = cur["cpu_ms"]["core4"]
    print("Harms et al. 2015 (C++, 2.67 GHz dual core): " + " + ".join(
        f"{k} {v}" for k, v in PAPER_MS.items()) + f" = {paper} ms")
    print(f"normals + δ + costs + extraction, current: {core_wall:.2f} ms wall median, "
          f"{core_cpu:.2f} ms CPU (target <= 20 ms: "
          f"{'met' if core_wall <= 20 else 'NOT met'} wall, "
          f"{'met' if core_cpu <= 20 else 'NOT met'} CPU); paper / here = "
          f"{paper / core_wall:.2f}x wall, {paper / core_cpu:.2f}x CPU; whole call with drops "
          f"{cur['wall_ms']['total']:.2f} ms wall, {cur['cpu_ms']['total']:.2f} ms CPU")
    if "baseline" in result:
        base = result["baseline"]
        print(f"baseline {args.baseline}: four stages {base['wall_ms']['core4']:.2f} ms wall, "
              f"whole call {base['wall_ms']['total']:.2f} ms wall, "
              f"{base['cpu_ms']['call']:.2f} ms CPU; speed-up of the four stages "
              f"{base['wall_ms']['core4'] / core_wall:.2f}x, of the whole call "
              f"{base['wall_ms']['total'] / cur['wall_ms']['total']:.2f}x (wall)")
    out = {"command": "benchmarks/bench_edges.py " + " ".join(argv or sys.argv[1:]),
           "machine": {"cpu_count": os.cpu_count(), "processor": platform.processor(),
                       "load_average_before": load0, "load_average_after": load1},
           "repeats": args.repeats, "frames": names, "stages": list(STAGES),
           "median": result, "paper_ms": PAPER_MS, "paper_total_ms": paper,
           "core4_median_ms": core_wall, "core4_cpu_median_ms": core_cpu,
           "total_median_ms": cur["wall_ms"]["total"],
           "ratio_paper_over_here": paper / core_wall,
           "ratio_paper_over_here_cpu": paper / core_cpu, "target_ms": 20.0,
           "baseline": None if args.baseline is None else str(args.baseline),
           "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
