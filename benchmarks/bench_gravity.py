"""Gravity from the simulated IMU while walking: error against the simulator's true gravity.

Runs :class:`assistant.sensing.gravity.ImuGravityFilter` (the pipeline's filter, thresholds from
the oakd-helmet profile) over the IMU samples of simulated walks, one update per camera frame as
in the pipeline, and compares its estimate with the true gravity direction in the camera frame
at every frame (after the first second, which the filter needs to converge). Also times
``update`` per frame and, as a reference, the error of the raw accelerometer direction.

With ``--floor`` every frame is also rendered and a second filter is given the frame's depth
(the floor term, ``ImuGravityFilter(..., camera=).update(samples, depth_m)``); both filters run
on the same samples and their errors are printed side by side (rendering makes this slow: the
mixed walks have ~2800 frames each).

Targets (issue 4): error median <= 1 deg, 95th percentile <= 3 deg.

Usage::

    .venv/bin/python benchmarks/bench_gravity.py [--seeds 0 1 2] [--tau 1.0]
    nice -n 15 .venv/bin/python benchmarks/bench_gravity.py --floor --seeds 3 4 5 \
        --scenarios approach-up approach-down climb-up descend corridor
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.sensing.gravity import ImuGravityFilter, angle_deg  # noqa: E402
from assistant.sensing.simulate import make_walk  # noqa: E402
from assistant.settings import load_settings  # noqa: E402

SCENARIOS = ("approach-up", "approach-down", "climb-up", "descend", "corridor", "mixed-walk")


def run_walk(scenario: str, seed: int, th, floor: bool = False) -> dict:  # noqa: ANN001
    walk = make_walk(scenario, seed)
    f = ImuGravityFilter(walk.rig.R_cam_imu, th)
    ff = ImuGravityFilter(walk.rig.R_cam_imu, th, camera=walk.rig.camera) if floor else None
    errs, acc_errs, ms, ferrs, fms, pitch, fpitch = [], [], [], [], [], [], []
    floor_used = 0
    prev = 0
    for k in range(walk.n_frames):
        ts = int(walk.frame_ns[k])
        samples = walk.imu_between(prev, ts)
        prev = ts
        t0 = time.perf_counter()
        est = f.update(samples)
        ms.append((time.perf_counter() - t0) * 1e3)
        T = walk.pose(k)
        g_true = T[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        fest = None
        if ff is not None:
            fb, _ = walk.frame(k)
            c0 = time.thread_time()
            fest = ff.update(samples, fb.depth_m)
            fms.append((time.thread_time() - c0) * 1e3)
            floor_used += int(ff.floor_used)
        if est is None or ts - int(walk.frame_ns[0]) < 1_000_000_000:
            continue
        errs.append(angle_deg(est.gravity_cam, g_true))
        pitch.append(pitch_err_deg(est.gravity_cam, g_true))
        if fest is not None:
            ferrs.append(angle_deg(fest.gravity_cam, g_true))
            fpitch.append(pitch_err_deg(fest.gravity_cam, g_true))
        if samples:
            a = walk.rig.R_cam_imu @ np.asarray(samples[-1].accel_mps2)
            acc_errs.append(angle_deg(-a, g_true))
    r = {"scenario": scenario, "seed": seed, "frames": walk.n_frames, "errors_deg": errs,
         "pitch_err_mean_deg": float(np.mean(pitch)),
         "accel_only_errors_deg": acc_errs, "update_ms": ms}
    if ff is not None:
        r.update({"floor_errors_deg": ferrs, "floor_pitch_err_mean_deg": float(np.mean(fpitch)),
                  "floor_update_cpu_ms": fms, "floor_used_share": floor_used / walk.n_frames})
    return r


def pitch_err_deg(g: np.ndarray, g_true: np.ndarray) -> float:
    """Signed pitch error (deg): the angle of gravity in the camera's y-z plane, est - true."""
    return float(np.degrees(np.arctan2(g[2], g[1]) - np.arctan2(g_true[2], g_true[1])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--tau", type=float, default=None, help="override complementary_tau_s")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "gravity.json")
    ap.add_argument("--floor", action="store_true",
                    help="also run the filter with the floor term on rendered depth")
    args = ap.parse_args(argv)
    th = load_settings("oakd-helmet", user=None).thresholds.gravity
    if args.tau is not None:
        th = dataclasses.replace(th, complementary_tau_s=args.tau)
    rows = []
    fl = (f" {'floor med':>9s} {'p95':>6s} {'max':>6s} {'pitch':>6s} {'used':>5s}"
          if args.floor else "")
    print(f"{'scenario':16s} {'seed':>4s} {'frames':>6s} {'median':>7s} {'p95':>6s} "
          f"{'max':>6s} {'pitch':>6s} {'accel-only median':>18s}{fl}")
    for sc in args.scenarios:
        for seed in args.seeds:
            r = run_walk(sc, seed, th, floor=args.floor)
            e = np.asarray(r["errors_deg"])
            a = np.asarray(r["accel_only_errors_deg"])
            line = (f"{sc:16s} {seed:4d} {r['frames']:6d} {np.median(e):7.2f} "
                    f"{np.percentile(e, 95):6.2f} {e.max():6.2f} {r['pitch_err_mean_deg']:+6.2f} "
                    f"{np.median(a):18.2f}")
            if args.floor:
                fe = np.asarray(r["floor_errors_deg"])
                line += (f" {np.median(fe):9.2f} {np.percentile(fe, 95):6.2f} {fe.max():6.2f} "
                         f"{r['floor_pitch_err_mean_deg']:+6.2f} {r['floor_used_share']:5.2f}")
            print(line, flush=True)
            rows.append(r)
    all_e = np.concatenate([r["errors_deg"] for r in rows])
    all_a = np.concatenate([r["accel_only_errors_deg"] for r in rows])
    all_ms = np.concatenate([r["update_ms"] for r in rows])
    meds = [float(np.median(r["errors_deg"])) for r in rows]
    summary = {
        "command": "benchmarks/bench_gravity.py " + " ".join(argv or sys.argv[1:]),
        "tau_s": th.complementary_tau_s, "frames": int(all_e.size),
        "error_median_deg": float(np.median(all_e)),
        "error_p95_deg": float(np.percentile(all_e, 95)),
        "error_max_deg": float(all_e.max()),
        "walk_median_max_deg": max(meds), "walks_median_over_1deg": sum(m > 1.0 for m in meds),
        "accel_only_median_deg": float(np.median(all_a)),
        "update_ms_median": float(np.median(all_ms)),
        "targets": {"median_deg": 1.0, "p95_deg": 3.0},
    }
    print(f"{'all':16s} {'':4s} {all_e.size:6d} {summary['error_median_deg']:7.2f} "
          f"{summary['error_p95_deg']:6.2f} {summary['error_max_deg']:6.2f} {'':6s} "
          f"{summary['accel_only_median_deg']:18.2f}", end="")
    if args.floor:
        fe = np.concatenate([r["floor_errors_deg"] for r in rows])
        fmeds = [float(np.median(r["floor_errors_deg"])) for r in rows]
        summary.update({
            "floor_error_median_deg": float(np.median(fe)),
            "floor_error_p95_deg": float(np.percentile(fe, 95)),
            "floor_error_max_deg": float(fe.max()),
            "floor_walk_median_max_deg": max(fmeds),
            "floor_walks_median_over_1deg": sum(m > 1.0 for m in fmeds),
            "floor_update_cpu_ms_median": float(np.median(
                np.concatenate([r["floor_update_cpu_ms"] for r in rows])))})
        print(f" {summary['floor_error_median_deg']:9.2f} {summary['floor_error_p95_deg']:6.2f} "
              f"{summary['floor_error_max_deg']:6.2f}")
        print(f"walks with median > 1 deg: IMU only {summary['walks_median_over_1deg']}/"
              f"{len(rows)}, with floor {summary['floor_walks_median_over_1deg']}/{len(rows)}; "
              f"update with floor: median {summary['floor_update_cpu_ms_median']:.2f} ms CPU")
    else:
        print()
    print(f"update per frame: median {summary['update_ms_median']:.2f} ms")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out = {"summary": summary,
           "runs": [{k: v for k, v in r.items() if k not in ("update_ms", "floor_update_cpu_ms")}
                    for r in rows]}
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
