"""Replay a tracking cache with other odometry poses: the stair model's figures per gravity source.

``benchmarks/eval_tracking.py extract`` caches, per walk, the edge segments (camera frame) and
the odometry poses of every frame; ``evaluate`` moves the segments into the world with those
poses. The stair pitch spread of issue 6 comes from the odometry's tilt, so a better gravity
estimate is measured by swapping the poses alone. This script copies a cache (default
``out/track_eval_drops``, which matches the current simulator frame for frame) into
``out/track_eval_gv_<source>`` with ``T_vo`` / ``vo_ok`` replaced by the poses
``benchmarks/eval_vo.py --poses-dir`` wrote for that gravity source (``imu``, ``imu+floor`` or
``truth``); then ``eval_tracking.py evaluate --cache out/track_eval_gv_<source>`` writes
``benchmarks/results/eval_tracking_vo_gv_<source>.json``.

The segments stay those detected with the cache's gravity (the session-2 IMU filter): only the
odometry changes. A walk whose frames or true poses differ from the pose file is refused.

Usage::

    .venv/bin/python benchmarks/eval_vo_tracking.py --source imu+floor [--evaluate]

All 39 walks (the ``out/track_eval`` cache, with the drops cache preferred where it has the
walk, as ``eval_tracking.py evaluate --prefer``)::

    .venv/bin/python benchmarks/eval_vo_tracking.py --source imu+floor --poses out/vo/poses \
        --base out/track_eval_drops --out out/vo/gv_floor_drops
    .venv/bin/python benchmarks/eval_vo_tracking.py --source imu+floor --poses out/vo/poses \
        --base out/track_eval --out out/vo/gv_floor --prefer out/vo/gv_floor_drops --evaluate
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def swap_poses(base: Path, poses: Path, source: str, out: Path) -> list[str]:
    """Write ``out/<walk>.npz`` for every walk of ``base`` that has a pose file; return them."""
    out.mkdir(parents=True, exist_ok=True)
    done = []
    for p in sorted(base.glob("*.npz")):
        if p.name.endswith(".tmp.npz"):
            continue
        q = poses / p.name
        if not q.exists():
            print(f"{p.stem}: no poses in {poses}, skipped")
            continue
        d = np.load(p)
        meta = json.loads(str(d["meta"]))
        frames = meta["frames"]
        P = np.load(q)
        T_src, ok_src, T_true = P[f"T_{source}"], P[f"ok_{source}"], P["T_true"]
        if len(frames) != len(T_src):
            raise ValueError(f"{p}: {len(frames)} frames but {q} has {len(T_src)}; the cache "
                             "and the simulator differ, re-extract the walk")
        dev = max(float(np.abs(np.asarray(f["T_true"]) - T).max())
                  for f, T in zip(frames, T_true, strict=True))
        if dev > 1e-6:
            raise ValueError(f"{p}: true poses differ from {q} by {dev:.2e}; re-extract the walk")
        for f, T, ok in zip(frames, T_src, ok_src, strict=True):
            f["T_vo"] = np.asarray(T).tolist()
            f["vo_ok"] = bool(ok)
        np.savez_compressed(out / p.name, segs=d["segs"],
                            meta=json.dumps({"truth": meta["truth"], "frames": frames}))
        done.append(p.stem)
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", choices=["imu", "imu+floor", "truth"], required=True)
    ap.add_argument("--base", type=Path, default=ROOT / "out" / "track_eval_drops")
    ap.add_argument("--poses", type=Path, default=ROOT / "out" / "gravity-vo" / "poses")
    ap.add_argument("--out", type=Path, default=None,
                    help="the new cache (default out/track_eval_gv_<source>)")
    ap.add_argument("--prefer", type=Path, default=None,
                    help="with --evaluate: passed on to eval_tracking.py evaluate --prefer")
    ap.add_argument("--evaluate", action="store_true",
                    help="then run eval_tracking.py evaluate on the new cache")
    args = ap.parse_args(argv)
    tag = {"imu": "imu", "imu+floor": "floor", "truth": "truthg"}[args.source]
    out = args.out or ROOT / "out" / f"track_eval_gv_{tag}"
    done = swap_poses(args.base, args.poses, args.source, out)
    print(f"{len(done)} walks with {args.source} odometry poses in {out}")
    if args.evaluate:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "eval_tracking.py"), "evaluate",
               "--cache", str(out)]
        if args.prefer is not None:
            cmd += ["--prefer", str(args.prefer)]
        return subprocess.call(cmd)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
