"""Speed of the Munoz et al. 2016 stages on 640x400 simulated frames (oakd-helmet rig).

Times, per frame, exactly what the pipeline calls:

* ``candidates+svm``: :func:`assistant.detect.hough.find_candidates` (equalisation, Sobel,
  probabilistic Hough, concurrent parallel lines, depth profile) followed by
  :meth:`assistant.detect.classifier.StairClassifier.classify` on every candidate (the shipped
  model);
* ``escalator_update``: :meth:`assistant.track.escalator_tracker.EscalatorTracker.update`
  (Shi-Tomasi + KLT + the walker's motion from the static corners + eq. 4 and the 3D test, and
  the Farnebäck second opinion when ``use_flow``, as shipped) called as the pipeline calls it
  (gray, labelled candidates, timestamp, the frame's gyro in the camera frame, roll, depth and
  gravity) on ``--frames`` consecutive frames of one simulated escalator walk (escalator-up
  seed 1 from 12 % of the walk: the escalator ahead, a region tested on most frames); the
  median is over every frame but the first. ``escalator_update_no_flow`` is the same with
  ``use_flow`` off. The share of frames that tested a region is printed beside them.

  Why this row read 7-9 ms while ``bench_escalator.py`` read 2.3 ms (session 6): they time
  different frames, not different code. Here every frame tests two regions (the escalator
  fills the view), so the median is the cost of a busy frame; ``bench_escalator.py``'s
  overall median is over four walks where most calls test nothing (80 of 232 at 91a2a5a; its
  "busy" columns are the comparable figure). Until session 7 this row also called ``update``
  without the gyro and the gravity, which is not the pipeline's call and is cheaper per busy
  frame (no surface inclines, no drop test, no 3D test: 12.0 vs 18.2 ms thread CPU on a loaded
  machine, same frames, both testing 2 regions; /tmp/escalator/s7/benchdiff.py in session 7).
  ``bench_escalator.py`` (A/B against a git revision) remains the reference for the issue's
  KLT target.

Wall-clock medians are what the issue's targets mean; the process CPU time per call is printed
beside them because on a loaded machine the wall clock mostly measures waiting for a core (for
the escalator rows also the calling thread's, ``thread_time``, as ``bench_escalator.py`` reads).

Targets (issue 5): candidates + profile + SVM <= 10 ms median, KLT update <= 5 ms median.
The machine is shared: quote medians and rerun when it is quiet.

Usage::

    .venv/bin/python benchmarks/bench_candidates.py [--frames 20] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.detect.classifier import DEFAULT_MODEL_PATH, StairClassifier  # noqa: E402
from assistant.detect.hough import find_candidates  # noqa: E402
from assistant.pipeline import roll_from_gravity  # noqa: E402
from assistant.sensing.simulate import SimOptions, make_walk  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402


def frames(scenario: str, seed: int, n: int, start_frac: float) -> list:
    w = make_walk(scenario, seed, options=SimOptions(render_right=False, render_rgb=False))
    s0 = int(start_frac * w.n_frames)
    return [w.frame(k) for k in range(s0, min(s0 + n, w.n_frames))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "candidates.json")
    args = ap.parse_args()
    st = load_settings()
    cam, th = st.rig.camera, st.thresholds
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)

    cand_ms: list[float] = []
    cand_cpu: list[float] = []
    n_cands: list[int] = []
    for scen in ("approach-up", "approach-down", "corridor"):
        for fb, ft in frames(scen, 0, args.frames // 2, 0.4):
            roll = roll_from_gravity(ft.gravity_cam)
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                cs = find_candidates(fb.left, fb.depth_m, cam, th.candidates, roll_rad=roll)
                cs = [clf.classify(c, cam, ft.gravity_cam) for c in cs]
                cand_ms.append((time.perf_counter() - t0) * 1e3)
                cand_cpu.append((time.process_time() - c0) * 1e3)
            n_cands.append(len(cs))

    klt_ms: list[float] = []
    klt_noflow_ms: list[float] = []
    klt_cpu: dict[bool, list[float]] = {True: [], False: []}
    klt_thread: dict[bool, list[float]] = {True: [], False: []}
    n_tracks: list[int] = []
    busy: dict[bool, list[bool]] = {True: [], False: []}
    seq = frames("escalator-up", 1, args.frames, 0.12)
    items = []
    for fb, ft in seq:
        roll = roll_from_gravity(ft.gravity_cam)
        cs = [clf.classify(c, cam, ft.gravity_cam)
              for c in find_candidates(fb.left, fb.depth_m, cam, th.candidates, roll_rad=roll)]
        # the pipeline's call: the IMU's gyro samples since the last frame, in the camera frame
        gyro = (np.asarray([s.gyro_radps for s in fb.imu], dtype=np.float64) @ st.rig.R_cam_imu.T
                if fb.imu else None)
        items.append((fb, ft, roll, cs, gyro))
    for use_flow, sink in ((True, klt_ms), (False, klt_noflow_ms)):
        from dataclasses import replace

        tr = EscalatorTracker(replace(th.escalator, use_flow=use_flow), cam, st.rig.fps)
        for k, (fb, ft, roll, cs, gyro) in enumerate(items):
            t0, c0, h0 = time.perf_counter(), time.process_time(), time.thread_time()
            states = tr.update(fb.left, cs, fb.timestamp_ns, gyro, roll_rad=roll,
                               depth_m=fb.depth_m, gravity_cam=ft.gravity_cam)
            if k > 0:
                sink.append((time.perf_counter() - t0) * 1e3)
                klt_cpu[use_flow].append((time.process_time() - c0) * 1e3)
                klt_thread[use_flow].append((time.thread_time() - h0) * 1e3)
                n_tracks.append(len(tr.tracks))
                busy[use_flow].append(any(s.n_pairs > 0 for s in states))

    def stats(x: list[float]) -> dict:
        a = np.asarray(x)
        return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
                "n": int(a.size)}

    res = {
        "image": f"{cam.width}x{cam.height}",
        "candidates_svm": stats(cand_ms) | {"target_median_ms": 10.0,
                                            "cpu_median_ms": float(np.median(cand_cpu)),
                                            "mean_candidates": float(np.mean(n_cands))},
        "escalator_update": stats(klt_ms) | {
            "target_median_ms": 5.0, "farneback": True,
            "cpu_median_ms": float(np.median(klt_cpu[True])),
            "thread_cpu_median_ms": float(np.median(klt_thread[True])),
            "mean_regions": float(np.mean(n_tracks)),
            "share_frames_tested": float(np.mean(busy[True])),
            "call": "EscalatorTracker.update as the pipeline calls it (gyro, depth, gravity)",
            "frames": f"escalator-up seed 1, {len(items)} frames from 12 % of the walk"},
        "escalator_update_no_flow": stats(klt_noflow_ms) | {
            "farneback": False, "cpu_median_ms": float(np.median(klt_cpu[False])),
            "thread_cpu_median_ms": float(np.median(klt_thread[False])),
            "share_frames_tested": float(np.mean(busy[False]))},
        "load_average": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
    }
    print(f"{'stage':<26}{'median ms':>10}{'p90 ms':>10}{'cpu ms':>9}{'thread ms':>10}"
          f"{'n':>6}{'tested':>8}{'target':>8}")
    for key, tgt in (("candidates_svm", 10.0), ("escalator_update", 5.0),
                     ("escalator_update_no_flow", 5.0)):
        r = res[key]
        thr = r.get("thread_cpu_median_ms", float("nan"))
        tested = r.get("share_frames_tested", float("nan"))
        print(f"{key:<26}{r['median_ms']:>10.2f}{r['p90_ms']:>10.2f}{r['cpu_median_ms']:>9.2f}"
              f"{thr:>10.2f}{r['n']:>6}{tested:>8.2f}{tgt:>8.1f}")
    print(f"load average {res['load_average']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
