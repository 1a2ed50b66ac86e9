"""Tracking speed at 640x400: visual odometry, line map + stair model per frame.

Times the functions the pipeline calls (``VisualOdometry.update``, ``LineMap.update``,
``StairModel.update``):

- odometry on 640x400 gray + depth frames of a simulated approach walk
  (``assistant.sensing.simulate.make_walk``) when the simulator is importable, otherwise on the
  rendered textured corridor of ``tests/track/test_odometry.py``;
- line map + stair model on the edge segments of an approach walk toward a 10-step staircase
  (the edge detector's segments on simulated frames when available, otherwise the synthetic
  edges of ``tests/track/test_stair_model.py``, about 10-20 segments a frame).

Prints a table (wall-clock median / p90 ms, and the median process CPU time, which a shared
machine disturbs less) and writes ``benchmarks/results/tracking.json``.

``--segments CACHE.npz`` takes the line map's input from a walk cached by
``benchmarks/eval_tracking.py extract`` (edge segments and odometry poses; no simulator, no
odometry timing). ``--ab COMMIT`` also times ``line_map.py`` + ``stair_model.py`` as of
``COMMIT`` on the same frames, call by call interleaved with the current code (a shared machine
disturbs both alike), and reports both, with thread CPU time per call.

Usage: ``.venv/bin/python benchmarks/bench_tracking.py [--frames 120] [--source auto|synthetic]
[--segments out/track_eval/approach-up-1.npz] [--ab a7d3f1e]``
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.settings import Thresholds, load_rig  # noqa: E402
from assistant.track.line_map import LineMap  # noqa: E402
from assistant.track.odometry import VisualOdometry  # noqa: E402
from assistant.track.stair_model import StairModel  # noqa: E402


def _sim_frames(n: int) -> tuple[list, str] | None:
    try:
        from assistant.sensing.simulate import make_walk
    except ImportError:
        return None
    rig = load_rig("oakd-helmet")
    walk = make_walk("approach-up", 1, rig=rig)
    out = []
    for fb, tr in walk.frames():
        if fb.left is None or fb.depth_m is None:
            continue
        out.append((fb, tr))
        if len(out) >= n:
            break
    return out, "simulator approach-up seed 1"


def _old_modules(commit: str) -> tuple[type, type]:
    """``LineMap`` and ``StairModel`` as of ``commit`` (imported from ``git show`` copies), or
    from the checkout or ``git archive`` tree at the directory ``commit`` names."""
    import importlib.util
    import subprocess
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="bench_tracking_ab_"))
    classes = []
    for name in ("line_map", "stair_model"):
        tree = Path(commit)
        if (tree / "assistant" / "track").is_dir():
            src = (tree / "assistant" / "track" / f"{name}.py").read_text()
        else:
            src = subprocess.run(["git", "show", f"{commit}:assistant/track/{name}.py"],
                                 cwd=REPO, capture_output=True, text=True, check=True).stdout
        src = src.replace("from assistant.track.line_map import", "from ab_line_map import")
        path = tmp / f"ab_{name}.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location(f"ab_{name}", path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[f"ab_{name}"] = mod
        spec.loader.exec_module(mod)
        classes.append(getattr(mod, "LineMap" if name == "line_map" else "StairModel"))
    return classes[0], classes[1]


def _ab(seg_frames: list, th: Thresholds, cam, commit: str, floor_h: float) -> dict:
    """Line map + stair model, current vs ``commit``, interleaved frame by frame."""
    import inspect

    OldLM, OldSM = _old_modules(commit)
    # both models with the camera (count completeness) where the old one takes it, as the
    # pipeline builds them
    old_cam = (cam,) if "camera" in inspect.signature(OldSM).parameters else ()
    runs = {"current": (LineMap(th.line_map, cam), StairModel(th.stair_model, cam)),
            commit: (OldLM(th.line_map, cam), OldSM(th.stair_model, *old_cam))}
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for f, (segs, T) in enumerate(seg_frames):
        order = list(runs) if f % 2 == 0 else list(runs)[::-1]
        for k in order:
            lm, sm = runs[k]
            t0, c0 = time.perf_counter(), time.thread_time()
            sm.update(lm.update(segs, T, f), T, floor_z=float(T[2, 3]) - floor_h)
            cpu[k].append((time.thread_time() - c0) * 1e3)
            wall[k].append((time.perf_counter() - t0) * 1e3)
    return {k: _stats(wall[k]) | {"cpu_median_ms": float(np.median(cpu[k])),
                                  "cpu_mean_ms": float(np.mean(cpu[k]))} for k in runs}


def _cached_segments(path: Path, n: int) -> list:
    sys.path.insert(0, str(REPO / "benchmarks"))
    from eval_tracking import load_cached

    _truth, frames, per = load_cached(path)
    return [(per[k], np.asarray(frames[k]["T_vo"])) for k in range(min(n, len(frames)))]


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "mean_ms": float(a.mean()), "n": int(a.size)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--source", choices=["auto", "synthetic"], default="auto")
    ap.add_argument("--segments", type=Path, default=None,
                    help="an eval_tracking cache (.npz): its segments and poses, no odometry")
    ap.add_argument("--ab", default=None, help="also time line map + stair model at COMMIT "
                    "(or from a `git archive` tree at that directory), interleaved")
    args = ap.parse_args()
    th = Thresholds()
    rig = load_rig("oakd-helmet")
    cam = rig.camera
    results: dict[str, dict] = {}
    if args.segments is not None:
        seg_frames = _cached_segments(args.segments, args.frames)
        src = f"cached segments of {args.segments.name}"
        if args.ab:
            ab = _ab(seg_frames, th, cam, args.ab, float(rig.mount.height_m))
            print(f"line map + stair model on {src}, {len(seg_frames)} frames, interleaved:")
            print(f"{'code':12s} {'median ms':>10s} {'p90 ms':>8s} {'cpu median ms':>14s}")
            for k, v in ab.items():
                print(f"{k:12s} {v['median_ms']:10.2f} {v['p90_ms']:8.2f} "
                      f"{v['cpu_median_ms']:14.2f}")
            out = REPO / "benchmarks" / "results" / "tracking_ab.json"
            out.write_text(json.dumps({"source": src, "results": ab}, indent=2))
            print(f"wrote {out}")
            return 0
    sim = None if args.source == "synthetic" or args.segments else _sim_frames(args.frames)

    # ---------------- odometry
    if args.segments is not None:
        pass  # no images in the cache: line map + stair model only
    elif sim is not None:
        frames, vo_src = sim
        imgs = [(fb.left, fb.depth_m, fb.timestamp_ns, fb.imu,
                 None if tr.gravity_cam is None else tr.gravity_cam) for fb, tr in frames]
        T0 = frames[0][1].pose_world_cam
    else:
        from tests.track.test_odometry import _walk, render
        vo_src = "rendered corridor (tests/track/test_odometry.py)"
        walk = _walk(n=args.frames)
        imgs = []
        for ts, T in walk:
            g, d = render(T, cam)
            imgs.append((g, d, ts, (), T[:3, :3].T @ np.array([0.0, 0.0, -1.0])))
        T0 = walk[0][1]
    if args.segments is None:
        vo = VisualOdometry(cam, th.odometry, initial_T_world_cam=T0)
        ms, cpu = [], []
        for g, d, ts, imu, grav in imgs:
            t0, c0 = time.perf_counter(), time.process_time()
            vo.update(g, d, ts, imu=imu, gravity_cam=grav, R_cam_imu=rig.R_cam_imu)
            ms.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
        results["odometry"] = _stats(ms[1:]) | {"source": vo_src,
                                                "cpu_median_ms": float(np.median(cpu[1:]))}

    # ---------------- line map + stair model
    if args.segments is not None:
        lm_src = src
    elif sim is not None:
        seg_frames = []
        from assistant.detect.edges import detect_edges
        for fb, tr in sim[0]:
            er = detect_edges(fb.depth_m, tr.gravity_cam, cam, th.edges)
            seg_frames.append((list(er.segments), tr.pose_world_cam))
        lm_src = "edge detector on " + sim[1]
    else:
        from tests.track.test_stair_model import camera_pose, make_stair, observe
        seg_frames = []
        rng = np.random.default_rng(0)
        edges = make_stair(n=10, y0=8.0)
        for f, y in enumerate(np.linspace(0.0, 7.0, args.frames)):
            T = camera_pose(y, z=1.75 + 0.02 * np.sin(f))
            seg_frames.append((observe(edges, T, rng), T))
        lm_src = "synthetic edges (tests/track/test_stair_model.py), 10-step flight"
    lm = LineMap(th.line_map, cam)
    model = StairModel(th.stair_model, cam)
    ms_lm, ms_sm, n_seg, cpu_t = [], [], [], []
    for f, (segs, T) in enumerate(seg_frames):
        t0, c0 = time.perf_counter(), time.process_time()
        tracks = lm.update(segs, T, f)
        t1 = time.perf_counter()
        model.update(tracks, T, floor_z=float(T[2, 3]) - float(rig.mount.height_m))
        t2 = time.perf_counter()
        cpu_t.append((time.process_time() - c0) * 1e3)
        ms_lm.append((t1 - t0) * 1e3)
        ms_sm.append((t2 - t1) * 1e3)
        n_seg.append(len(segs))
    ab = None
    if args.ab:
        # the same frames through the current code and the code at --ab, call by call
        ab = _ab(seg_frames, th, cam, args.ab, float(rig.mount.height_m))
    results["line_map"] = _stats(ms_lm) | {"source": lm_src}
    results["stair_model"] = _stats(ms_sm) | {"source": lm_src}
    results["line_map+stair_model"] = _stats([a + b for a, b in zip(ms_lm, ms_sm, strict=True)]
                                             ) | {"source": lm_src,
                                                  "segments_per_frame": float(np.mean(n_seg)),
                                                  "cpu_median_ms": float(np.median(cpu_t))}
    print(f"{'stage':24s} {'median ms':>10s} {'p90 ms':>8s} {'cpu ms':>7s} {'n':>5s}  source")
    for k, v in results.items():
        c = v.get("cpu_median_ms")
        cs = f"{c:7.2f}" if c is not None else f"{'':7s}"
        print(f"{k:24s} {v['median_ms']:10.2f} {v['p90_ms']:8.2f} {cs} {v['n']:5d}  "
              f"{v['source']}")
    print("(wall-clock medians; 'cpu ms' = process CPU time, less sensitive to a shared machine)")
    if ab is not None:
        print(f"\nline map + stair model A/B on the same {len(seg_frames)} frames, interleaved "
              "call by call (thread CPU time per call):")
        print(f"{'code':24s} {'median ms':>10s} {'p90 ms':>8s} {'cpu median':>11s} "
              f"{'cpu mean':>9s}")
        for k, v in ab.items():
            print(f"{k[-24:]:24s} {v['median_ms']:10.2f} {v['p90_ms']:8.2f} "
                  f"{v['cpu_median_ms']:11.2f} {v['cpu_mean_ms']:9.2f}")
    out = REPO / "benchmarks" / "results" / "tracking.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                               "python": platform.python_version(), "opencv": cv2.__version__,
                               "image": f"{cam.width}x{cam.height}", "results": results,
                               "ab": ab, "ab_code": args.ab},
                              indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
