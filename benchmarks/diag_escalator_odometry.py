"""Is the visual odometry's frame-to-frame motion accurate enough for eq. 4 (Munoz et al. 2016,
Sec. 3.2)? Per frame pair of rendered escalator windows (``eval_escalator.py --cache``), the
escalator tracker's own fit of the walker's motion (its static corners, KLT, RANSAC EPnP:
``escalator.walker_motion``) against the odometry's relative pose ``T_cur^-1 T_prev``
(``VisualOdometry.update`` as the pipeline runs it, :func:`eval_escalator.window_odometry`):

* error against the true relative pose (translation mm, rotation deg per frame pair);
* the residual of the tracker's own static corners (its KLT tracks, the inliers of its own
  fit within ``3 ego_reproj_px``) under each motion, px median per pair: the prediction error
  of a static point, what eq. 4 subtracts;
* ``bg_displacement`` (the static corners' own 3D displacement, rise / away, mm) under each.

Pairs are split by whether the odometry measured both poses (``OdometryResult.ok``): the
tracker takes the odometry's motion only then (``ego_from_odometry``). The tracker runs with
no candidates (its region sources find the flights), so only pairs it measured are counted.

Usage::

    .venv/bin/python benchmarks/diag_escalator_odometry.py /tmp/escalator/cache4 \
        [/tmp/escalator/fresh ...] --out benchmarks/results/escalator_s13_odometry_accuracy.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_escalator import track_frame, window_odometry  # noqa: E402

import assistant.track.escalator_tracker as et  # noqa: E402
from assistant.detect.escalator import (  # noqa: E402
    WalkerMotion,
    static_prediction,
    step_displacement,
)
from assistant.settings import load_settings  # noqa: E402


def _rel(T_prev: np.ndarray, T_cur: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    M = np.linalg.inv(T_cur) @ T_prev
    return M[:3, :3], M[:3, 3]


def _rot_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1) / 2, -1, 1))))


def _q(a: list[float]) -> dict:
    x = np.asarray(a, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {}
    return {"median": round(float(np.median(x)), 3), "p90": round(float(np.percentile(x, 90)), 3),
            "max": round(float(x.max()), 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sets", type=Path, nargs="+", help="window caches of eval_escalator.py")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    st = load_settings()
    cam, th = st.rig.camera, st.thresholds
    K = cam.K
    cap: dict = {}
    own_fit = et.walker_motion

    def recording(bg_prev, bg_cur, th_, **kw):  # the tracker's own fit, recorded
        m = own_fit(bg_prev, bg_cur, th_, **kw)
        cap.update(m=m, p0=bg_prev.copy(), p1=bg_cur.copy(), dprev=kw.get("depth_prev"))
        return m

    et.walker_motion = recording
    rows = []
    for d in a.sets:
        for p in sorted(d.glob("seq_*.npz")):
            z = dict(np.load(p))
            odo, _ = window_odometry(z, cam, th.odometry)
            tr = et.EscalatorTracker(th.escalator, cam, st.rig.fps, candidate_th=th.candidates)
            for k in range(len(z["ts"])):
                depth, grav = z["depth"][k].astype(np.float32), z["gravity"][k]
                cap.clear()
                track_frame(tr, z, k, [], depth_m=depth)  # the tracker's own fit alone
                if k == 0 or "m" not in cap or not cap["m"].rigid:
                    continue
                m, p0, p1, dp = cap["m"], cap["p0"], cap["p1"], cap["dprev"]
                Rt, tt = _rel(z["pose"][k - 1], z["pose"][k])
                Ro, to = _rel(odo[k - 1].T_world_cam, odo[k].T_world_cam)
                Rm, _ = cv2.Rodrigues(m.rvec)
                mo = WalkerMotion("pnp", cv2.Rodrigues(Ro)[0], to.reshape(3, 1))
                e_m = np.linalg.norm(static_prediction(p0, m, K, dp) - p1, axis=1)
                e_o = np.linalg.norm(static_prediction(p0, mo, K, dp) - p1, axis=1)
                inl = e_m < 3.0 * th.escalator.ego_reproj_px
                d_m = step_displacement(p0[inl], p1[inl], m, K, dp, depth, grav)
                d_o = step_displacement(p0[inl], p1[inl], mo, K, dp, depth, grav)
                rows.append(dict(
                    window=f"{d.name}/{p.stem[4:]}", k=k,
                    odometry_ok=bool(odo[k].ok and odo[k - 1].ok),
                    t_err_mm=[float(np.linalg.norm(m.tvec.ravel() - tt)) * 1e3,
                              float(np.linalg.norm(to - tt)) * 1e3],
                    r_err_deg=[_rot_deg(Rm, Rt), _rot_deg(Ro, Rt)],
                    static_res_px=[float(np.nanmedian(e_m[inl])), float(np.nanmedian(e_o[inl]))],
                    bg_rise_mm=[abs(d_m.rise_m) * 1e3, abs(d_o.rise_m) * 1e3],
                    bg_away_mm=[abs(d_m.away_m) * 1e3, abs(d_o.away_m) * 1e3]))
            print(p, len(rows), flush=True)
    out: dict = {"sets": [str(d) for d in a.sets],
                 "columns": "each metric: [tracker's own fit, odometry]", "split": {}}
    for name, sel in (("all", lambda r: True), ("odometry_measured", lambda r: r["odometry_ok"]),
                      ("odometry_predicted", lambda r: not r["odometry_ok"])):
        rs = [r for r in rows if sel(r)]
        out["split"][name] = {"pairs": len(rs), **{
            key: [_q([r[key][0] for r in rs]), _q([r[key][1] for r in rs])]
            for key in ("t_err_mm", "r_err_deg", "static_res_px", "bg_rise_mm", "bg_away_mm")}}
    print(json.dumps(out["split"], indent=1))
    if a.out:
        a.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
