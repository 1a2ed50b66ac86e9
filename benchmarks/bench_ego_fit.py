"""Accuracy and cost of the escalator tracker's walker-motion fits against the simulator's truth.

The tracker (``EscalatorTracker`` with the given settings overrides) runs over windows rendered
by ``eval_escalator.py --cache DIR`` (their candidates from ``--cand-cache``-style files in
``DIR/cands`` when there). At every frame pair where it fits the walker's rigid motion to its
tracked static corners with depth, the same corners are also fitted by

- ``pnp``: RANSAC EPnP (:func:`~assistant.detect.escalator.ego_pnp`, as shipped), and
- ``guided``: the gyro-guided 6-DoF fit (:func:`~assistant.detect.escalator.ego_gyro_guided`,
  ``ego_gyro_guided``), started from the tracker's previous translation,

each timed (CPU time of the thread, best of ``--repeats``) and compared with the true relative
pose of the two frames (the windows' ``pose``: T_world_cam): rotation error (degrees, angle of
``R_fit^T R_true``) and translation error (mm, ``|t_fit - t_true|``). A fit that fails (fewer
than ``min_pnp_inliers`` inliers) is counted; the tracker then falls back as in
:func:`~assistant.detect.escalator.walker_motion`. The tracker's own course is that of its
settings (the fits compared here do not feed back).

Usage::

    .venv/bin/python benchmarks/bench_ego_fit.py --sets fresh2 [--override all.toml] \
        [--out benchmarks/results/escalator_s11_ego_fit.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_escalator import window_candidates  # noqa: E402

import assistant.detect.escalator as esc  # noqa: E402
import assistant.track.escalator_tracker as esc_tracker  # noqa: E402
from assistant.pipeline import roll_from_gravity  # noqa: E402
from assistant.settings import load_settings  # noqa: E402


def rotation_error_deg(rvec: np.ndarray, R_true: np.ndarray) -> float:
    """Angle (degrees) of ``R(rvec)^T R_true``."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))
    c = (float(np.trace(R.T @ R_true)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def summary(rows: list[dict], name: str) -> dict:
    """Medians, 90th percentiles and maxima of one fit's errors and times over ``rows``."""
    got = [r[name] for r in rows if r[name] is not None]
    ms = np.array([r[name + "_ms"] for r in rows])
    out: dict = {"fitted": len(got), "pairs": len(rows),
                 "ms_median": float(np.median(ms)), "ms_mean": float(ms.mean())}
    if got:
        re = np.array([g[0] for g in got])
        te = np.array([g[1] for g in got])
        out.update(rot_deg_median=float(np.median(re)), rot_deg_p90=float(np.percentile(re, 90)),
                   rot_deg_max=float(re.max()), t_mm_median=float(np.median(te)),
                   t_mm_p90=float(np.percentile(te, 90)), t_mm_max=float(te.max()))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", nargs="+", required=True,
                    help="window sets under --root (eval_escalator.py --cache DIR names)")
    ap.add_argument("--root", type=Path, default=Path("/tmp/escalator"))
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override TOML ([thresholds.escalator] ...), repeatable")
    ap.add_argument("--repeats", type=int, default=2, help="timing repeats per fit (best)")
    ap.add_argument("--out", type=Path, default=None, help="JSON summary")
    args = ap.parse_args()
    st = load_settings(overrides=args.override)
    cam, th = st.rig.camera, st.thresholds.escalator
    rows: list[dict] = []
    here: dict = {}
    shipped = esc.walker_motion

    def fits(bg_prev, bg_cur, depth, K, gyro, dt, reproj, t_guess, t_prior) -> dict:
        rigid = {
            "pnp": lambda: esc.ego_pnp(bg_prev, bg_cur, depth, K, reproj, th.min_pnp_inliers),
            "guided": lambda: esc.ego_gyro_guided(bg_prev, bg_cur, depth, K, gyro, dt, reproj,
                                                  th.min_pnp_inliers, t_guess=t_guess,
                                                  t_prior=t_prior),
        }
        P = here["poses"]
        T_rel = np.linalg.inv(P[here["k"]]) @ P[here["k"] - 1]
        row: dict = {"window": here["name"], "frame": here["k"], "points": int(len(bg_prev))}
        for name, fit in rigid.items():
            best = math.inf
            for _ in range(args.repeats):
                c = time.thread_time()
                r = fit()
                best = min(best, time.thread_time() - c)
            row[name + "_ms"] = best * 1e3
            row[name] = None if r is None else (
                rotation_error_deg(r[0], T_rel[:3, :3]),
                float(np.linalg.norm(np.asarray(r[1], np.float64).ravel() - T_rel[:3, 3])) * 1e3)
        return row

    def walker_motion(bg_prev, bg_cur, th_, *, K=None, depth_prev=None, gyro_radps=None,
                      dt_s=0.0, scale=1.0, t_prior=None, t_guess=None, X_prev=None):
        if (depth_prev is not None and K is not None and gyro_radps is not None and dt_s > 0
                and len(bg_prev) >= th_.min_background_points):
            rows.append(fits(bg_prev, bg_cur, depth_prev, K, gyro_radps, dt_s,
                             th_.ego_reproj_px * scale, t_guess, t_prior))
        return shipped(bg_prev, bg_cur, th_, K=K, depth_prev=depth_prev, gyro_radps=gyro_radps,
                       dt_s=dt_s, scale=scale, t_prior=t_prior, t_guess=t_guess, X_prev=X_prev)

    esc_tracker.walker_motion = walker_motion  # the tracker's own calls, observed
    for set_name in args.sets:
        cache = args.root / set_name
        paths = sorted(cache.glob("seq_*.npz"))
        if not paths:
            print(f"error: no windows in {cache}; render them with benchmarks/eval_escalator.py "
                  f"--render-only --cache {cache}", file=sys.stderr)
            return 2
        for path in paths:
            z = dict(np.load(path))
            name = path.stem[len("seq_"):]
            cands = window_candidates(z, cam, st.thresholds.candidates,
                                      cache / "cands" / f"cand_{name}.npz")
            tracker = esc_tracker.EscalatorTracker(th, cam, st.rig.fps,
                                                   candidate_th=st.thresholds.candidates)
            here.update(poses=z["pose"], name=f"{set_name}/{name}")
            for k in range(len(z["ts"])):
                here["k"] = k
                grav = z["gravity"][k]
                tracker.update(z["gray"][k], cands[k], int(z["ts"][k]), z["gyro"][k],
                               roll_rad=roll_from_gravity(grav),
                               depth_m=z["depth"][k].astype(np.float32), gravity_cam=grav)
    res = {"sets": args.sets, "overrides": [str(p) for p in args.override or []],
           "pnp": summary(rows, "pnp"), "guided": summary(rows, "guided")}
    both = [r for r in rows if r["pnp"] is not None and r["guided"] is None]
    res["pnp_only_fitted"] = len(both)
    for name in ("pnp", "guided"):
        print(name, json.dumps(res[name]))
    print("pairs fitted by pnp and not by guided:", len(both))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
