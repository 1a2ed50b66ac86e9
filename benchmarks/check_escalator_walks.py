"""Neighbour check of the escalator tracker (Munoz et al. 2016, Sec. 3.2) on recorded walks.

The escalator check reaches the rest of the pipeline only through its states: a candidate it
calls ``moving`` (with a travel direction) and a region found moving without a candidate. A
walk on which no state is ever called moving can therefore get no escalator from it. For every
frame of each walk given, this runs ``find_candidates`` (roll from the gravity) and then one
``EscalatorTracker`` per settings side, all on the same frames and called as the pipeline calls
it (gray, candidates, timestamp, the frame's gyro in the camera frame, roll, depth, gravity,
and the frame's visual odometry result: one ``VisualOdometry`` per side, run first on the same
gray image, depth, IMU samples and gravity as the pipeline runs it; with ``ego_from_odometry``
the tracker takes the walker's motion from it), and counts the frames with a moving state
and the moving runs (a run: consecutive moving frames of one region). The gravity is the
walk's true gravity where the truth has it (the simulator's walks), else the nominal gravity
of the rig's mount (``nominal_gravity_cam``).

Usage::

    .venv/bin/python benchmarks/check_escalator_walks.py WALK_DIR ... \\
        [--override A.toml] [--override-b B.toml] [--out benchmarks/results/x.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.detect.hough import find_candidates  # noqa: E402
from assistant.pipeline import nominal_gravity_cam, roll_from_gravity  # noqa: E402
from assistant.sensing.walk import WalkReader  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402
from assistant.track.odometry import VisualOdometry  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("walks", type=Path, nargs="+")
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override of side A (default: the shipped settings)")
    ap.add_argument("--override-b", type=Path, action="append", default=None,
                    help="settings override of side B (omit for side A only)")
    ap.add_argument("--max-frames", type=int, default=0, help="stop each walk after this many "
                    "frames (0: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "escalator_walks.json")
    args = ap.parse_args()
    sides = {"A": args.override}
    if args.override_b:
        sides["B"] = args.override_b
    rows = []
    for walk in args.walks:
        t0 = time.time()
        r = WalkReader(walk)
        sets = {k: load_settings(rig=r.rig, overrides=v) for k, v in sides.items()}
        st0 = next(iter(sets.values()))
        cam = st0.rig.camera
        trackers = {k: EscalatorTracker(s.thresholds.escalator, cam, s.rig.fps)
                    for k, s in sets.items()}
        odos = {k: VisualOdometry(cam, s.thresholds.odometry) for k, s in sets.items()}
        moving = {k: 0 for k in sets}
        runs = {k: 0 for k in sets}
        dirs: dict[str, dict[str, int]] = {k: {} for k in sets}
        was: dict[str, set[int]] = {k: set() for k in sets}
        n = 0
        for fb in r:
            if args.max_frames and n >= args.max_frames:
                break
            if fb.depth_m is None or fb.left is None:
                continue
            truth = r.frame_truth(fb.index) if hasattr(r, "frame_truth") else None
            g = getattr(truth, "gravity_cam", None) if truth is not None else None
            grav = (np.asarray(g, float) if g is not None
                    else nominal_gravity_cam(st0.rig.mount.pitch_deg))
            roll = roll_from_gravity(grav)
            cands = find_candidates(fb.left, fb.depth_m, cam, st0.thresholds.candidates,
                                    roll_rad=roll)
            gyro = (np.asarray([s.gyro_radps for s in fb.imu], dtype=np.float64)
                    @ st0.rig.R_cam_imu.T) if fb.imu else None
            for k, tr in trackers.items():
                odo = odos[k].update(fb.left, fb.depth_m, fb.timestamp_ns, imu=tuple(fb.imu),
                                     R_cam_imu=st0.rig.R_cam_imu, gravity_cam=grav)
                states = tr.update(fb.left, cands, fb.timestamp_ns, gyro, roll_rad=roll,
                                   depth_m=fb.depth_m, gravity_cam=grav, odometry=odo)
                mv = {s.track_id for s in states if s.moving}
                if mv:
                    moving[k] += 1
                    for s in states:
                        if s.moving:
                            d = str(s.direction)
                            dirs[k][d] = dirs[k].get(d, 0) + 1
                runs[k] += len(mv - was[k])
                was[k] = mv
            n += 1
        row = {"walk": str(walk), "frames": n, "moving_frames": moving, "moving_runs": runs,
               "directions": dirs}
        rows.append(row)
        print(f"{walk.name:28s} frames {n:5d} moving frames {moving} runs {runs} "
              f"({time.time() - t0:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"sides": {k: [str(p) for p in (v or [])]
                                              for k, v in sides.items()},
                                    "walks": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
