"""The visual odometry's frame-to-frame relative pose against the truth on rendered escalator
windows (``eval_escalator.py --cache``), without (A) and with (B) ``pairwise_rescue``
(``assistant/track/odometry.py``): frame pairs whose two poses are measured, keyframes taken,
and the translation (mm) and rotation (deg) error of the measured pairs' relative pose
``T_cur^-1 T_prev``.

Usage::

    .venv/bin/python benchmarks/diag_odometry_rescue.py /tmp/escalator/cache4 [...] \
        [--out benchmarks/results/x.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_escalator import window_odometry  # noqa: E402

from assistant.settings import load_settings  # noqa: E402


def _rel(T_prev: np.ndarray, T_cur: np.ndarray) -> np.ndarray:
    return np.linalg.inv(T_cur) @ T_prev


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sets", type=Path, nargs="+", help="window caches of eval_escalator.py")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    st = load_settings()
    cam, th = st.rig.camera, st.thresholds.odometry
    sides = {"A": dataclasses.replace(th, pairwise_rescue=False),
             "B": dataclasses.replace(th, pairwise_rescue=True)}
    acc = {k: {"pairs": 0, "both_measured": 0, "keyframes": 0, "t": [], "r": []} for k in sides}
    for d in a.sets:
        for p in sorted(d.glob("seq_*.npz")):
            z = dict(np.load(p))
            for name, t_odo in sides.items():
                odo, _ = window_odometry(z, cam, t_odo)
                r = acc[name]
                for k in range(1, len(odo)):
                    r["pairs"] += 1
                    r["keyframes"] += int(odo[k].keyframe)
                    if not (odo[k].ok and odo[k - 1].ok):
                        continue
                    r["both_measured"] += 1
                    Mt = _rel(z["pose"][k - 1], z["pose"][k])
                    Mo = _rel(odo[k - 1].T_world_cam, odo[k].T_world_cam)
                    r["t"].append(float(np.linalg.norm(Mt[:3, 3] - Mo[:3, 3])) * 1e3)
                    c = (np.trace(Mt[:3, :3].T @ Mo[:3, :3]) - 1) / 2
                    r["r"].append(float(np.degrees(np.arccos(np.clip(c, -1, 1)))))
    out: dict = {"sets": [str(d) for d in a.sets], "sides": {"A": "pairwise_rescue off",
                                                              "B": "pairwise_rescue on"}}
    for name, r in acc.items():
        t, q = np.array(r["t"]), np.array(r["r"])
        out[name] = {"pairs": r["pairs"], "both_measured": r["both_measured"],
                     "keyframes": r["keyframes"],
                     "t_err_mm": {"median": round(float(np.median(t)), 3),
                                  "p90": round(float(np.percentile(t, 90)), 3),
                                  "max": round(float(t.max()), 2)},
                     "r_err_deg": {"median": round(float(np.median(q)), 4),
                                   "p90": round(float(np.percentile(q, 90)), 4)}}
        print(name, json.dumps(out[name]))
    if a.out:
        a.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
