"""Why escalator windows are missed (issue 5): the tracker's regions against the simulator's truth.

For each chosen window (``--only scenario:seed:kind``, or every escalator window an
``eval_escalator.py`` JSON missed within 1.5 s, ``--eval-json``) the tracker runs as in
``eval_escalator.py --no-svm --edges none`` (the window's cached candidates, the same overrides),
and frame by frame the moving steps' pixels are taken from the simulator (the raster's object id
of the escalator, ``rasterize(scene.faces_at(t), pose, camera)``). Each region is reported with
its share of the steps (``cover``), flight class, eq. 4 rate, verdict, its surface history and,
when on the steps, :func:`~assistant.detect.escalator.rail_class`'s details; the 3D velocity
along the level flight and the rise tests of its rates. A window's cause: ``no_region`` (no
region with ``cover`` >= 0.3 by 1.5 s), ``region_no_class`` (such a region, never a flight by
1.5 s) or ``class_no_verdict`` (a flight by 1.5 s, no right verdict by then).

Candidates are read from ``CACHE/cands`` when there (never written: another run may own that
cache); else computed.

Usage::

    .venv/bin/python benchmarks/diag_escalator_misses.py /tmp/escalator/fresh2 OUT.json \
        --override treads_rails.toml --eval-json /tmp/lead10/t/s0tr_f2.json
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from eval_escalator import (  # noqa: E402
    OPT,
    track_frame,
    window_candidates,
    window_odometry,
    windows,
)

from assistant.detect.escalator import (  # noqa: E402
    flight_slope,
    height_grid,
    incline_velocity,
    motion_test,
    rail_class,
    rise_test,
)
from assistant.sensing.simulate import make_walk  # noqa: E402
from assistant.sensing.simulate.render import rasterize  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("cache", type=Path)
ap.add_argument("out", type=Path)
ap.add_argument("--override", action="append", type=Path, default=None)
ap.add_argument("--only", nargs="*", default=None)
ap.add_argument("--eval-json", type=Path, default=None, help="only the windows missed here")
args = ap.parse_args()
st = load_settings(overrides=args.override)
cam = st.rig.camera
K = cam.K
th = st.thresholds.escalator

todo = []
if args.only:
    for s in args.only:
        sc, sd, kd = s.split(":")
        todo.append((sc, int(sd), kd))
elif args.eval_json:
    for w in json.load(open(args.eval_json))["windows"]:
        if w["truth"] and not (w["first_correct_s"] is not None and w["first_correct_s"] <= 1.5):
            todo.append((w["scenario"], w["seed"], w["window"]))


def v3(t):
    if not t.rates:
        return None
    m = motion_test(incline_velocity(np.array([x[4] for x in t.rates]),
                                     np.array([x[5] for x in t.rates]), 0.0))
    return [m.n, round(float(m.t), 1), round(float(m.rate_px_s), 2), round(float(m.agree), 2)]


def rz(t):
    if not t.rates:
        return None
    m = rise_test(np.array([x[3] for x in t.rates]))
    return [m.n, round(float(m.t), 1), round(float(m.rate_px_s), 2), round(float(m.agree), 2)]


out = []
for scen, seed, kind in todo:
    wk = make_walk(scen, seed, options=OPT)
    sid = (-1 - wk.scene.escalators[0].stair_id) if wk.scene.escalators else -10 ** 7
    z = windows(scen, seed, 30, args.cache)[kind]
    cpath = args.cache / "cands" / f"cand_{scen}_{seed}_{kind}.npz"
    cands = window_candidates(z, cam, st.thresholds.candidates,
                              cpath if cpath.exists() else None)
    tr = EscalatorTracker(th, cam, st.rig.fps, candidate_th=st.thresholds.candidates)
    odo, _ = window_odometry(z, cam, st.thresholds.odometry)  # the pipeline's path, as eval
    truth = {"escalator-up": "up", "escalator-down": "down"}.get(scen)
    frames = []
    for k in range(len(z["ts"])):
        ts = int(z["ts"][k])
        kk = int(np.argmin(np.abs(wk.frame_ns - ts)))
        T = wk.pose(kk)
        ras = rasterize(wk.scene.faces_at(float(wk.frame_t_s[kk])), T, cam)
        obj = ras.lookup(wk.scene.faces_at(float(wk.frame_t_s[kk])).obj, 10 ** 6)
        mask = obj == sid
        zt = ras.depth()
        depth = z["depth"][k].astype(np.float32)
        grav = z["gravity"][k]
        states = track_frame(tr, z, k, cands[k], odometry=odo[k], depth_m=depth)
        el = (ts - int(z["ts"][0])) * 1e-9
        fr = {"k": k, "t": round(el, 3), "steps_px": int(mask.sum()),
              "steps_depth": float(np.nanmedian(zt[mask])) if mask.any() else None,
              "n_cands": len(cands[k])}
        if mask.any():
            vv, uu = np.nonzero(mask)
            fr["steps_box"] = [int(uu.min()), int(vv.min()), int(uu.max()), int(vv.max())]
        grid = height_grid(depth, K, grav)
        regs = []
        for s, t in zip(states, tr.tracks, strict=True):
            u0, v0, u1, v1 = t.region
            sub = mask[max(0, v0):v1, max(0, u0):u1]
            cover = float(sub.mean()) if sub.size else 0.0
            r = {"id": t.track_id, "box": list(map(int, t.region)), "cover": round(cover, 2),
                 "flight": s.flight, "moving": s.moving, "dir": s.direction,
                 "n": s.n_pairs, "rate": None if not np.isfinite(s.rate_px_s) else round(
                     float(s.rate_px_s), 1),
                 "slope": None if not np.isfinite(s.slope) else round(float(s.slope), 3),
                 "treads": t.from_treads, "cf": t.candidate_frames,
                 "nslopes": len(t.slopes),
                 "slopecls": [c for _, _, c in t.slopes],
                 "drops": sum(bool(d) for _, d, _ in t.drops),
                 "rails": [r.flight for r in t.rails],
                 "v3": v3(t), "rise": rz(t),
                 "region_depth": float(np.nanmedian(depth[v0:v1, u0:u1])) if sub.size else None}
            if (cover > 0.2 or r['flight']) and grid is not None:
                rc = rail_class(grid, t.region, th.drop_m, th.handrail_max_m, th.beyond_min_low,
                                th.rail_entry_m, hidden_fall=th.rail_hidden_fall,
                                up_near_side=th.rail_up_near_side)
                r["rc"] = {"f": rc.flight, "hi": rc.n_high, "lo": rc.n_low,
                           "fdh": round(rc.floor_dh_m, 2), "lvl": round(rc.level_m, 2),
                           "side": rc.n_side,
                           "seen": round(rc.seen_m, 2), "fs": rc.fall_seen,
                           "lr": [rc.n_left, rc.n_right]}
                b = flight_slope(depth, t.region, K, grav)[0]
                r["slope_now"] = round(float(b), 3)
            regs.append(r)
        fr["regions"] = regs
        frames.append(fr)
    # classify
    lim = 1.5
    on = [(f["t"], r) for f in frames if f["t"] <= lim for r in f["regions"] if r["cover"] >= 0.3]
    verdict = next((f["t"] for f in frames for r in f["regions"]
                    if r["moving"] and r["dir"] == truth), None)
    if not on:
        cause = "no_region"
    elif not any(r["flight"] for _, r in on):
        cause = "region_no_class"
    else:
        cause = "class_no_verdict"
    first_on = min((t for t, _ in on), default=None)
    first_cls = min((t for t, r in on if r["flight"]), default=None)
    first_cls_right = min((t for t, r in on if r["flight"] == truth), default=None)
    rec = {"scenario": scen, "seed": seed, "window": kind, "truth": truth, "cause": cause,
           "first_region_s": first_on, "first_class_s": first_cls,
           "first_right_class_s": first_cls_right, "verdict_s": verdict,
           "in_view": int(sum(f["steps_px"] > 0 for f in frames)),
           "steps_depth_first": next((f["steps_depth"] for f in frames if f["steps_px"]), None),
           "frames": frames}
    out.append(rec)
    print(f"{scen:15s} {seed:3d} {kind:9s} {cause:17s} region@{first_on} class@{first_cls} "
          f"right@{first_cls_right} verdict@{verdict} inview {rec['in_view']} "
          f"d0 {rec['steps_depth_first']}", flush=True)
args.out.write_text(json.dumps(out) + "\n")
