"""The first moving verdict of each escalator window and its evidence (issue 5, Munoz et al.
2016 Sec. 3.2 eq. 4): which region, from which source, its flight class and slope, eq. 4's
window test (n, t, rate, sign agreement), the steps' rise test, the 3D test, the region's depth
and the walker's speed. Session 12 used it on fixed flights walked towards (``--scen
approach-up approach-down``, the default) to see why they were called moving, and on the
escalator windows to compare.

Usage::

    .venv/bin/python benchmarks/diag_escalator_first_verdict.py /tmp/escalator/fixd \
        --seeds 900 ... 939 [--override X.toml] [--json OUT.json]
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from eval_escalator import (  # noqa: E402
    track_frame,
    window_candidates,
    window_odometry,
    windows,
)

from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker, _evidence  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("cache", type=Path)
ap.add_argument("--seeds", type=int, nargs="+", required=True)
ap.add_argument("--override", action="append", type=Path, default=None)
ap.add_argument("--scen", nargs="+", default=["approach-up", "approach-down"])
ap.add_argument("--json", type=Path, default=None)
a = ap.parse_args()
st = load_settings(overrides=a.override)
cam = st.rig.camera
th = st.thresholds.escalator

def first_verdict(tr: EscalatorTracker, t, s, elapsed_ns: int, depth: np.ndarray) -> dict:
    """The evidence of region ``t`` (state ``s``) when first called moving."""
    ev = _evidence(t, tr.th.slip_floor_px_s)
    mt, rz = ev.motion, ev.rise_test
    src = ("treads" if t.from_treads else "edges" if t.from_edges else
           "motion" if t.from_motion else "inclines" if t.from_inclines else "cand")
    m3 = tr._motion3d(t, s.flight)
    u0, v0, u1, v1 = t.region
    b = t.slope()
    return dict(t_s=round(elapsed_ns * 1e-9, 2), id=t.track_id, box=[u0, v0, u1, v1],
                dir=s.direction, flight=s.flight, src=src, cf=t.candidate_frames,
                slope=round(float(b), 2) if math.isfinite(b) else None,
                drops=sum(bool(d) for _, d, _ in t.drops), rails=[r.flight for r in t.rails][-3:],
                eq4=dict(n=mt.n, t=round(float(mt.t), 2), rate=round(float(mt.rate_px_s), 1),
                         agree=round(float(mt.agree), 2)),
                rise=dict(n=rz.n, t=round(float(rz.t), 2), mps=round(float(rz.rate_px_s), 3)),
                m3=[m3[0], round(float(m3[1]), 2)],
                depth=round(float(np.nanmedian(depth[v0:v1, u0:u1])), 2),
                walker=round(ev.walker_mps, 2))


rows = []
for scen in a.scen:
    for seed in a.seeds:
        for kind, z in windows(scen, seed, 30, a.cache).items():
            cp = a.cache / "cands" / f"cand_{scen}_{seed}_{kind}.npz"
            cands = window_candidates(z, cam, st.thresholds.candidates,
                                      cp if cp.exists() else None)
            tr = EscalatorTracker(th, cam, st.rig.fps, candidate_th=st.thresholds.candidates)
            odo, _ = window_odometry(z, cam, st.thresholds.odometry)  # the pipeline's path
            first = None
            for k in range(len(z["ts"])):
                ts = int(z["ts"][k])
                states = track_frame(tr, z, k, cands[k], odometry=odo[k])
                for s, t in zip(states, tr.tracks, strict=True):
                    if s.moving and first is None:
                        first = first_verdict(tr, t, s, ts - int(z["ts"][0]), z["depth"][k])
            truth = {"escalator-up": "up", "escalator-down": "down"}.get(scen)
            rows.append(dict(scen=scen, seed=seed, kind=kind, truth=truth, first=first))
            print(scen, seed, kind, json.dumps(first), flush=True)
fixed = [r for r in rows if r["truth"] is None]
print(f"fixed false {sum(r['first'] is not None for r in fixed)}/{len(fixed)}")
if a.json:
    a.json.write_text(json.dumps(rows, indent=1))
