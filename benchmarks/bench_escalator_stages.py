"""Where the escalator tracker's time goes, stage by stage, without a profiler's overhead.

``EscalatorTracker.update`` (Munoz et al. 2016, Sec. 3.2, and the depth stages around it) runs
on ``bench_escalator.py``'s frames (four windows of ``eval_escalator.py --cache DIR``, the
pipeline's candidates). Each stage below is wrapped by a timer of the calling thread's CPU time
(``time.thread_time``); a stage called inside another is counted in both (``klt`` inside
``_walker_motion``, say), so the rows do not add up to the total. The detect functions are
timed where the tracker's module calls them: their own inner calls (``step_motion``'s KLT,
say) count in the caller's row only. Per stage: its mean CPU time
per frame over all frames, and over the frames whose total lies within 15 % of the median
total (the frames that set the median the issue's bound is about: issue 5, KLT update
<= 5 ms per frame median).

``cProfile`` (``profile_escalator.py``) gives shares per function but doubles the run time;
this gives milliseconds per stage. Compare runs only on the same machine load: the JSON records
the load average.

Usage::

    .venv/bin/python benchmarks/bench_escalator_stages.py --cache /tmp/escalator/cache4 \
        [--override settings.toml] [--repeats 3] [--out benchmarks/results/X.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_escalator import WINDOWS, cached_windows  # noqa: E402

import assistant.track.escalator_tracker as et  # noqa: E402
from assistant.detect.classifier import DEFAULT_MODEL_PATH, StairClassifier  # noqa: E402
from assistant.settings import load_settings  # noqa: E402

# (where, name): methods of the tracker, and the detect functions it calls by these names
METHODS = ("_walker_motion", "_measure_pair", "_measure_history", "_measure_surface",
           "_state", "_place_region")
FUNCTIONS = ("walker_motion", "static_corners", "klt", "step_motion", "propagate_region",
             "steps_region", "flight_slope", "drop_beyond", "rail_class", "height_grid",
             "frame_rays", "tread_regions")


def _timed(f: Callable, name: str, acc: dict[str, float]) -> Callable:
    @functools.wraps(f)
    def g(*a: object, **k: object) -> object:
        t0 = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            acc[name] = acc.get(name, 0.0) + time.thread_time() - t0
    return g


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, required=True,
                    help="windows rendered by eval_escalator.py --cache DIR")
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override TOML ([thresholds.escalator] ...), repeatable")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "escalator_stages.json")
    args = ap.parse_args()
    st = load_settings(overrides=args.override)
    cam, th = st.rig.camera, st.thresholds
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)
    try:
        seqs = cached_windows(args.cache, args.frames, cam, th.candidates, clf)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    acc: dict[str, float] = {}
    cls = et.EscalatorTracker
    saved = {n: getattr(cls, n) for n in METHODS}
    saved_f = {n: getattr(et, n) for n in FUNCTIONS if hasattr(et, n)}
    rows: list[dict[str, float]] = []
    try:
        for n, f in saved.items():
            setattr(cls, n, _timed(f, n, acc))
        for n, f in saved_f.items():
            setattr(et, n, _timed(f, n, acc))
        for _ in range(args.repeats):
            for items in seqs:
                tracker = cls(th.escalator, cam, st.rig.fps)
                for gray, cands, ts, gyro, roll, depth, grav in items:
                    acc.clear()
                    t0 = time.thread_time()
                    tracker.update(gray, cands, ts, gyro, roll_rad=roll, depth_m=depth,
                                   gravity_cam=grav)
                    acc["update (total)"] = time.thread_time() - t0
                    rows.append(dict(acc))
    finally:
        for n, f in saved.items():
            setattr(cls, n, f)
        for n, f in saved_f.items():
            setattr(et, n, f)
    total = np.array([r["update (total)"] for r in rows])
    med = float(np.median(total))
    near = np.abs(total - med) <= 0.15 * med
    names = ["update (total)"] + [n for n in (*METHODS, *FUNCTIONS) if any(n in r for r in rows)]
    table = {}
    print(f"{len(rows)} frames, median update {med * 1e3:.2f} ms CPU; {int(near.sum())} frames "
          f"within 15 % of it")
    print(f"{'stage':22s} {'ms/frame (all)':>15s} {'ms/frame (near median)':>23s}")
    for n in names:
        v = np.array([r.get(n, 0.0) for r in rows])
        table[n] = {"mean_ms_all": float(v.mean() * 1e3),
                    "mean_ms_near_median": float(v[near].mean() * 1e3) if near.any() else None}
        near_ms = table[n]["mean_ms_near_median"]
        print(f"{n:22s} {table[n]['mean_ms_all']:15.2f} "
              f"{float('nan') if near_ms is None else near_ms:23.2f}")
    out = {"median_update_cpu_ms": med * 1e3, "frames": len(rows),
           "frames_near_median": int(near.sum()), "stages": table,
           "windows": [list(w) for w in WINDOWS], "cache": str(args.cache),
           "overrides": [str(p) for p in args.override or []],
           "load_average": list(os.getloadavg()),
           "note": "stages called inside others are counted in both; CPU time of the "
                   "calling thread"}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"load average {out['load_average']}\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
