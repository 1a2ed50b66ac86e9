"""Odometry speed at 640x400: ``VisualOdometry.update`` per frame, A/B against a baseline commit.

The frames of a few simulated walks (OAK-D helmet rig, 640x400, stereo noise model, IMU) are
rendered once and kept in memory; then the current :class:`assistant.track.odometry.
VisualOdometry` and the one of ``--baseline`` (loaded from ``git show <rev>:assistant/track/
odometry.py``) are called on the same frame one after the other, alternating which goes first,
so both see the same machine load (an interleaved A/B). Timed: wall (``perf_counter``) and CPU
of the calling thread (``thread_time``) and of the process (``process_time``, which includes
OpenCV's worker threads) per ``update``, with the pipeline's arguments (gray,
depth, timestamp, the frame's IMU samples, gravity from the IMU + floor filter, ``R_cam_imu``).
The first frame of each walk (no tracking yet) is left out.

Target (issue 6): odometry <= 15 ms per frame median at 640x400.

``--baseline-tree DIR`` takes the B side from an unpacked ``git archive`` instead (its
``assistant/track/odometry.py`` *and* its ``assistant/settings.py`` odometry thresholds, so the
baseline runs as it shipped). The gravity estimate's quality is passed to every side whose
``update`` takes ``gravity_quality`` (as the pipeline does). ``--frame-cache DIR`` reads and
writes rendered walks as ``benchmarks/eval_vo.py --frame-cache`` does.

Usage::

    .venv/bin/python benchmarks/bench_odometry.py [--baseline f9fd898~1 | --baseline-tree DIR]
        [--walks approach-up:1 corridor:1 crossing:1] [--out benchmarks/results/odometry.json]
        [--frame-cache out/vo/frames]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.sensing.gravity import ImuGravityFilter  # noqa: E402
from assistant.settings import Thresholds, load_rig  # noqa: E402
from assistant.track.odometry import VisualOdometry  # noqa: E402

# fields the baseline's module may read that the current OdometryThresholds no longer has
OLD_FIELDS = {"gravity_gain": 0.01}


def load_baseline(rev: str) -> types.ModuleType:
    """The odometry module of commit ``rev``, imported from a temporary file."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:assistant/track/odometry.py"],
                         check=True, capture_output=True, text=True).stdout
    fd, path = tempfile.mkstemp(suffix="_odometry_baseline.py")
    with os.fdopen(fd, "w") as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("odometry_baseline", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["odometry_baseline"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    os.unlink(path)
    return mod


def _load_file(path: Path, name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def load_baseline_tree(tree: Path) -> tuple[types.ModuleType, object]:
    """The odometry module and the odometry thresholds of an unpacked ``git archive``."""
    st = _load_file(tree / "assistant" / "settings.py", "settings_baseline")
    mod = _load_file(tree / "assistant" / "track" / "odometry.py", "odometry_baseline_tree")
    return mod, st.Thresholds().odometry


def render(scenario: str, seed: int, max_frames: int,
           frame_cache: Path | None = None) -> list[tuple]:
    """Frames of one walk: (gray, depth, timestamp, imu samples, gravity, true first pose,
    gravity quality)."""
    from benchmarks.eval_vo import walk_frames
    rig = load_rig("oakd-helmet")
    th = Thresholds()
    _, frames = walk_frames(scenario, seed, rig, frame_cache)
    filt = ImuGravityFilter(rig.R_cam_imu, th.gravity, camera=rig.camera)
    out = []
    for fb, ft in frames[:max_frames]:
        est = filt.update(fb.imu, fb.depth_m)
        g = est.gravity_cam if est is not None else ft.gravity_cam
        q = est.quality if est is not None else None
        out.append((fb.left, fb.depth_m, fb.timestamp_ns, fb.imu, g, ft.pose_world_cam, q))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=None,
                    help="git revision whose odometry is the B side (default: none, A only)")
    ap.add_argument("--walks", nargs="+", default=["approach-up:1", "corridor:1", "crossing:1"])
    ap.add_argument("--max-frames", type=int, default=150)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "odometry.json")
    ap.add_argument("--baseline-tree", type=Path, default=None,
                    help="unpacked git archive whose odometry (and settings) is the B side")
    ap.add_argument("--frame-cache", type=Path, default=None,
                    help="rendered walks (npz per walk), as eval_vo.py --frame-cache")
    args = ap.parse_args(argv)
    rig = load_rig("oakd-helmet")
    th = Thresholds().odometry
    sides: dict[str, type] = {"current": VisualOdometry}
    th_of: dict[str, object] = {"current": th}
    if args.baseline:
        mod = load_baseline(args.baseline)
        sides["baseline"] = mod.VisualOdometry
        th_of["baseline"] = types.SimpleNamespace(**(OLD_FIELDS | dataclasses.asdict(th)))
    elif args.baseline_tree:
        mod, th_b = load_baseline_tree(args.baseline_tree)
        sides["baseline"] = mod.VisualOdometry
        th_of["baseline"] = th_b
    takes_q = {k: "gravity_quality" in inspect.signature(cls.update).parameters
               for k, cls in sides.items()}
    wall: dict[str, list[float]] = {k: [] for k in sides}
    cpu: dict[str, list[float]] = {k: [] for k in sides}
    proc: dict[str, list[float]] = {k: [] for k in sides}  # all threads (OpenCV's pool too)
    per_walk = []
    for w in args.walks:
        sc, seed = w.split(":")
        frames = render(sc, int(seed), args.max_frames, args.frame_cache)
        vos = {k: cls(rig.camera, th_of[k], initial_T_world_cam=frames[0][5])
               for k, cls in sides.items()}
        ww: dict[str, list[float]] = {k: [] for k in sides}
        for i, (gray, depth, ts, imu, g, _, q) in enumerate(frames):
            order = list(sides) if i % 2 == 0 else list(sides)[::-1]
            for k in order:
                extra = {"gravity_quality": q} if takes_q[k] else {}
                p0, c0, t0 = time.process_time(), time.thread_time(), time.perf_counter()
                vos[k].update(gray, depth, ts, imu=imu, gravity_cam=g, R_cam_imu=rig.R_cam_imu,
                              **extra)
                t1, c1, p1 = time.perf_counter(), time.thread_time(), time.process_time()
                if i > 0:
                    wall[k].append((t1 - t0) * 1e3)
                    cpu[k].append((c1 - c0) * 1e3)
                    proc[k].append((p1 - p0) * 1e3)
                    ww[k].append((c1 - c0) * 1e3)
        per_walk.append({"walk": w, "frames": len(frames),
                         **{f"{k}_cpu_median_ms": float(np.median(v)) for k, v in ww.items()}})
        print(w, " ".join(f"{k} CPU median {np.median(v):.2f} ms" for k, v in ww.items()),
              flush=True)
    res = {"benchmark": "odometry", "target_median_ms": 15.0,
           "baseline": args.baseline or (str(args.baseline_tree) if args.baseline_tree else None),
           "walks": per_walk, "load_avg_1min": os.getloadavg()[0],
           "command": "benchmarks/bench_odometry.py " + " ".join(argv or sys.argv[1:])}
    print(f"\n{'side':<10}{'wall p50':>10}{'wall p90':>10}{'CPU p50':>10}{'CPU p90':>10}"
          f"{'proc p50':>10}  frames")
    for k in sides:
        w_, c_ = np.asarray(wall[k]), np.asarray(cpu[k])
        res[k] = {"wall_median_ms": float(np.median(w_)),
                  "wall_p90_ms": float(np.percentile(w_, 90)),
                  "cpu_median_ms": float(np.median(c_)), "cpu_p90_ms": float(np.percentile(c_, 90)),
                  "process_cpu_median_ms": float(np.median(proc[k])), "frames": len(w_)}
        print(f"{k:<10}{np.median(w_):10.2f}{np.percentile(w_, 90):10.2f}{np.median(c_):10.2f}"
              f"{np.percentile(c_, 90):10.2f}{np.median(proc[k]):10.2f}  {len(w_)}")
    print(f"load average (1 min) {res['load_avg_1min']:.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
