"""Escalator check (Munoz et al. 2016, Sec. 3.2) on simulated walks: detection time and false calls.

For every walk, a window of ``--frames`` consecutive frames (2 s at 15 fps) is rendered:

* escalator-up / escalator-down: from the first frame with the escalator in view (walking
  towards it), and from the first in-view frame where the walker stands still at its foot or top
  ("standing");
* approach-up / approach-down (fixed flights): from 35 % of the walk, walking with head sway.

Each frame goes through the pipeline's stages: ``find_candidates`` (true gravity roll), the
profile SVM, the visual odometry (:func:`window_odometry`; the pipeline runs it before the
escalator check) and ``EscalatorTracker.update`` (with the frame's depth, gyro and odometry
result; the tracker uses the odometry's motion with ``ego_from_odometry``). The SVM used for
a walk of seed s is trained on the simulated candidate profiles of the *other* seeds (files
written by ``assistant classifier export-sim``, ``--profiles``), so no frame of the walk was
seen in training.

Targets (issue 5): >= 90 % of escalator windows called moving with the right direction within
1.5 s; <= 5 % of fixed-stair windows ever called escalators.

The summary counts, per window kind (walking / standing) and direction, the windows recognised
within 1.5 s, the wrong-direction windows and the fixed-stair false calls, overall and per seed
set: seeds up to ``--tuned-max`` (escalator-up 0-9, escalator-down 0-5, fixed 0-7: the seeds
the thresholds were set on) are "tuning", the others "held_out". Session 6 also tuned on
extra seeds rendered for it (escalator-up 40-45, escalator-down 36-47, fixed 38-45; pass
``--tuned-max 99 99 99`` for them).

Usage::

    .venv/bin/python benchmarks/eval_escalator.py --profiles out/sim-profiles \
        [--cache /tmp/esc-windows] [--up-seeds 0 ... 9] [--down-seeds 0 ... 5] \
        [--fixed-seeds 0 ... 7] [--no-svm] [--render-only]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.commands.classifier import featurize, load_profile_dir  # noqa: E402
from assistant.detect.classifier import StairClassifier, select_hyperparameters  # noqa: E402
from assistant.detect.edges import detect_edges  # noqa: E402
from assistant.detect.hough import find_candidates  # noqa: E402
from assistant.pipeline import roll_from_gravity  # noqa: E402
from assistant.sensing.simulate import (  # noqa: E402
    TRUTH_RANGE_M,
    SimOptions,
    frame_truth,
    make_walk,
)
from assistant.sensing.simulate.render import rasterize  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402
from assistant.track.odometry import VisualOdometry  # noqa: E402
from assistant.types import StairCandidate  # noqa: E402

OPT = SimOptions(render_right=False, render_rgb=False)


def frame_truth_of(w, k: int):
    """Truth of frame ``k`` of walk ``w`` without rendering it: the body of
    ``SimulatedWalk.truths()`` for one frame (one depth raster)."""
    t = float(w.frame_t_s[k])
    T = w.pose(k)
    cam = w.rig.camera
    d = rasterize(w.scene.faces_at(t), T, cam).depth()
    i = w.trajectory.index(t)
    return frame_truth(w.scene.staircases, T, d, cam, k, int(w.frame_ns[k]),
                       body_xy=w.trajectory.body_xy[i], ground_z=float(w.trajectory.ground_z[i]),
                       range_m=min(TRUTH_RANGE_M, w.rig.depth_max_m),
                       moving_edges=w._moving_edges(t))


def windows(scenario: str, seed: int, n: int, cache: Path | None) -> dict[str, dict]:
    """Rendered windows of one walk: {kind: arrays}; cached as NPZ when ``cache`` is given."""
    out: dict[str, dict] = {}
    if cache is not None:
        hits = sorted(cache.glob(f"seq_{scenario}_{seed}_*.npz"))
        if hits:
            for p in hits:
                out[p.stem.rsplit("_", 1)[1]] = dict(np.load(p))
            return out
    w = make_walk(scenario, seed, options=OPT)
    starts: dict[str, int] = {}
    if scenario.startswith("escalator"):
        # the same windows as from w.truths(), with the truth of only the frames needed
        labels: dict[int, str] = {}

        def label(k: int) -> str:
            if k not in labels:
                labels[k] = frame_truth_of(w, k).label
            return labels[k]

        pos = np.array([w.pose(k)[:3, 3] for k in range(w.n_frames)])
        speed = np.r_[0, np.linalg.norm(np.diff(pos, axis=0), axis=1)] * OPT.fps
        first = next((k for k in range(w.n_frames) if label(k) != "none"), None)
        if first is None:
            return out
        starts["walking"] = first
        still = next((k for k in range(first, w.n_frames - n)
                      if speed[k] < 0.1 and label(k) != "none"), None)
        if still is not None:
            starts["standing"] = still
    else:
        starts["walking"] = int(0.35 * w.n_frames)
    for kind, s0 in starts.items():
        fr = [w.frame(k) for k in range(s0, min(s0 + n, w.n_frames))]
        arr = {
            "gray": np.stack([f.left for f, _ in fr]),
            "depth": np.stack([f.depth_m for f, _ in fr]).astype(np.float16),
            "gravity": np.stack([t.gravity_cam for _, t in fr]),
            "labels": np.array([t.label for _, t in fr]),
            "ts": np.array([f.timestamp_ns for f, _ in fr]),
            "gyro": np.stack([np.mean([s.gyro_radps for s in f.imu], axis=0) if f.imu
                              else np.zeros(3) for f, _ in fr]) @ w.rig.R_cam_imu.T,
            # true camera poses (diagnostics only: the tracker never sees them)
            "pose": np.stack([t.pose_world_cam for _, t in fr]),
        }
        if cache is not None:
            cache.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(cache / f"seq_{scenario}_{seed}_{kind}.npz", **arr)
        out[kind] = arr
    return out


def run_odometry(frames, cam, th_odometry) -> tuple[list, list[float]]:
    """The pipeline's visual odometry (``VisualOdometry.update``) on a sequence of frames, as
    the pipeline runs it before the escalator check.

    ``frames`` yields (gray, depth_m, timestamp_ns, gyro, gravity_cam) per frame; gyro is the
    camera-frame rate(s) since the previous frame ((3,) or (K, 3) rad/s, or None). The
    odometry does not depend on the tracker, so it is run ahead. Returns the results (one
    ``OdometryResult`` per frame) and the CPU time of each update, ms (not the tracker's: the
    pipeline runs the odometry anyway, ``bench_odometry.py`` times it)."""
    vo = VisualOdometry(cam, th_odometry)
    out, cpu = [], []
    for k, (gray, depth, ts, gyro, grav) in enumerate(frames):
        g = np.asarray(gyro, float).reshape(-1, 3) if gyro is not None else np.zeros((0, 3))
        c0 = time.thread_time()
        out.append(vo.update(gray, np.asarray(depth, np.float32), int(ts),
                             gyro=[tuple(float(x) for x in r) for r in g] if k else (),
                             gravity_cam=grav))
        cpu.append((time.thread_time() - c0) * 1e3)
    return out, cpu


def window_odometry(z: dict, cam, th_odometry) -> tuple[list, list[float]]:
    """:func:`run_odometry` on every frame of a window: its gray image, depth, gravity and the
    frame's mean gyro rate (camera frame, the only IMU data a window keeps: no accelerometer,
    so the odometry's velocity is the constant-velocity model)."""
    return run_odometry(((z["gray"][k], z["depth"][k], z["ts"][k], z["gyro"][k], z["gravity"][k])
                         for k in range(len(z["ts"]))), cam, th_odometry)


def track_frame(tr, z: dict, k: int, cands, *, odometry=None, depth_m=None,
                edge_segments=()) -> list:
    """Frame ``k`` of window ``z`` into the escalator tracker ``tr`` as the pipeline gives it:
    the gray image, ``cands``, the timestamp, the frame's gyro, the roll from gravity, depth,
    gravity, ``edge_segments`` and this frame's ``odometry`` result (the pipeline runs the
    odometry first: :func:`window_odometry`; None for the tracker's own fit alone).
    ``depth_m`` is the frame's depth as float32 when the caller has it already. Returns the
    tracker's states."""
    grav = z["gravity"][k]
    depth = z["depth"][k].astype(np.float32) if depth_m is None else depth_m
    return tr.update(z["gray"][k], cands, int(z["ts"][k]), z["gyro"][k],
                     roll_rad=roll_from_gravity(grav), depth_m=depth, gravity_cam=grav,
                     edge_segments=edge_segments, odometry=odometry)


def window_candidates(z: dict, cam, th_candidates, path: Path | None) -> list[list]:
    """``find_candidates`` (true gravity roll) of every frame of a window, unlabelled; kept in
    ``path`` (NPZ: the candidates' arrays per frame) when given, and read from it when it
    exists and was made from the same number of frames (the candidates do not depend on the
    escalator thresholds, so runs that only change those need not redo them)."""
    n = len(z["ts"])
    if path is not None and path.exists():
        c = np.load(path)
        if int(c["n_frames"]) == n:
            out: list[list] = [[] for _ in range(n)]
            for i in range(int(c["n"])):
                out[int(c[f"frame_{i}"])].append(StairCandidate(
                    c[f"lines_{i}"], tuple(float(x) for x in c[f"mid_{i}"]),
                    tuple(int(x) for x in c[f"bbox_{i}"]), c[f"profile_{i}"]))
            return out
    out = []
    for k in range(n):
        depth = z["depth"][k].astype(np.float32)
        out.append(find_candidates(z["gray"][k], depth, cam, th_candidates,
                                   roll_rad=roll_from_gravity(z["gravity"][k])))
    if path is not None:
        arr: dict[str, np.ndarray] = {"n_frames": np.array(n)}
        i = 0
        for k, cs in enumerate(out):
            for c in cs:
                arr[f"frame_{i}"] = np.array(k)
                arr[f"lines_{i}"] = np.asarray(c.lines_px)
                arr[f"mid_{i}"] = np.asarray(c.midline_px, float)
                arr[f"bbox_{i}"] = np.asarray(c.bbox_px, int)
                arr[f"profile_{i}"] = np.asarray(c.profile_m)
                i += 1
        arr["n"] = np.array(i)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **arr)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--profiles", type=Path, default=ROOT / "out" / "sim-profiles",
                    help="simulated candidate profiles (assistant classifier export-sim)")
    ap.add_argument("--cache", type=Path, default=None, help="keep rendered windows here")
    ap.add_argument("--up-seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--down-seeds", type=int, nargs="+", default=list(range(6)))
    ap.add_argument("--fixed-seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--override", type=Path, action="append", default=None,
                    help="settings override TOML ([thresholds.escalator] ...), repeatable")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "escalator.json")
    ap.add_argument("--tuned-max", type=int, nargs=3, default=[9, 5, 7],
                    metavar=("UP", "DOWN", "FIXED"),
                    help="seeds up to these (escalator-up, escalator-down, fixed flights) were "
                         "used to tune; the summary reports the others as held out")
    ap.add_argument("--no-svm", action="store_true",
                    help="candidates unlabelled (faster; the tracker decides flights from the "
                         "depth whenever depth and gravity are given, as here)")
    ap.add_argument("--edges", choices=("previous", "current", "none"), default="previous",
                    help="stair edges given to the tracker (detect_edges, as the pipeline "
                         "calls it): the previous frame's (the pipeline's wiring: the edge job "
                         "runs beside this frame's candidates), this frame's, or none")
    ap.add_argument("--cand-cache", type=Path, default=None,
                    help="keep each window's Hough candidates here (they do not depend on the "
                         "escalator thresholds; the same candidates as computed afresh)")
    ap.add_argument("--render-only", action="store_true",
                    help="only render the windows into --cache (no evaluation)")
    args = ap.parse_args()
    if args.render_only:
        if args.cache is None:
            ap.error("--render-only needs --cache")
        for scen, seeds in (("escalator-up", args.up_seeds), ("escalator-down", args.down_seeds),
                            ("approach-up", args.fixed_seeds), ("approach-down", args.fixed_seeds)):
            for seed in seeds:
                t0 = time.time()
                got = windows(scen, seed, args.frames, args.cache)
                print(f"{scen} seed {seed}: {sorted(got)} ({time.time() - t0:.0f} s)", flush=True)
        return 0
    st = load_settings(overrides=args.override)
    cam = st.rig.camera
    if not args.no_svm:
        seqs = load_profile_dir(args.profiles)
        feats, y, g = featurize(seqs, "shape")
        seed_of = np.array([int(re.search(r"-(\d+)\.txt", n).group(1))
                            for n, _, _ in seqs])[g]
        c, gamma, _ = select_hyperparameters(feats, y, seed_of, feature_kind="shape")
    models: dict[int, StairClassifier] = {}

    def model_for(seed: int) -> StairClassifier | None:
        if args.no_svm:
            return None
        if seed not in models:
            keep = seed_of != seed
            models[seed] = StairClassifier.fit(feats[keep], y[keep], C=c, gamma=gamma,
                                               feature_kind="shape")
        return models[seed]

    jobs = ([("escalator-up", s) for s in args.up_seeds]
            + [("escalator-down", s) for s in args.down_seeds]
            + [("approach-up", s) for s in args.fixed_seeds]
            + [("approach-down", s) for s in args.fixed_seeds])
    results, upd_ms, upd_cpu = [], [], []
    ego_sources: Counter[str] = Counter()
    speed_of: dict[tuple[str, int], float] = {}
    for scen, seed in jobs:
        if scen.startswith("escalator"):
            # the escalator's speed (truth; for the report only)
            w = make_walk(scen, seed, options=OPT)
            speed_of[(scen, seed)] = float(w.scene.escalators[0].speed_mps)
        t0 = time.time()
        truth = {"escalator-up": "up", "escalator-down": "down"}.get(scen)
        for kind, z in windows(scen, seed, args.frames, args.cache).items():
            clf = model_for(seed)
            all_cands = window_candidates(
                z, cam, st.thresholds.candidates,
                None if args.cand_cache is None
                else args.cand_cache / f"cand_{scen}_{seed}_{kind}.npz")
            tr = EscalatorTracker(st.thresholds.escalator, cam, st.rig.fps,
                                  candidate_th=st.thresholds.candidates)
            odo, _odo_cpu = window_odometry(z, cam, st.thresholds.odometry)
            first_ok = first_wrong = None
            # the tracker revising a region's direction (EscalatorState.corrected): when, to
            # what, and whether the window's called direction ends right after a wrong one
            corrected: list = []
            last_dir = None
            moving_frames = 0
            prev_edges: tuple = ()
            for k in range(len(z["ts"])):
                depth, grav = z["depth"][k].astype(np.float32), z["gravity"][k]
                edges: tuple = ()
                if args.edges != "none":
                    edges = detect_edges(depth, grav, cam, st.thresholds.edges).segments
                cands = all_cands[k]
                if clf is not None:
                    cands = [clf.classify(cc, cam, grav) for cc in cands]
                t1, c1 = time.perf_counter(), time.thread_time()
                states = track_frame(
                    tr, z, k, cands, odometry=odo[k], depth_m=depth,
                    edge_segments=edges if args.edges == "current" else prev_edges)
                prev_edges = edges
                upd_ms.append((time.perf_counter() - t1) * 1e3)
                upd_cpu.append((time.thread_time() - c1) * 1e3)
                el = float((z["ts"][k] - z["ts"][0]) * 1e-9)
                moving = [s for s in states if s.moving]
                if moving:
                    moving_frames += 1
                    best = max(moving, key=lambda s: s.confidence)
                    if truth and best.direction == truth and first_ok is None:
                        first_ok = el
                    if best.direction != truth and first_wrong is None:
                        first_wrong = [el, best.direction]
                    last_dir = best.direction
                for s in states:
                    if s.moving and s.corrected and not any(c[1] == s.track_id for c in corrected):
                        corrected.append([el, s.track_id, s.direction])
            ego_sources.update(tr.ego_sources)
            r = {"scenario": scen, "seed": seed, "window": kind, "truth": truth,
                 "speed_mps": speed_of.get((scen, seed)),
                 "first_correct_s": first_ok, "first_wrong": first_wrong,
                 "moving_frames": moving_frames, "frames": int(len(z["ts"])),
                 # the first correction of a direction called wrong before it (s), None if none
                 "corrected_s": next((c[0] for c in corrected if first_wrong is not None
                                      and c[0] >= first_wrong[0] and c[2] == truth), None),
                 # corrections (time s, region, new direction) and those to a wrong direction
                 "corrections": corrected,
                 "wrong_corrections": sum(c[2] != truth for c in corrected),
                 "ends_right": last_dir == truth if first_wrong is not None else None,
                 "in_view_frames": int(np.sum(z["labels"] != "none"))}
            results.append(r)
            print(f"{scen:15s} seed {seed} {kind:9s} correct@{first_ok} wrong@{first_wrong} "
                  f"corrected@{r['corrected_s']} bad_corr {r['wrong_corrections']} "
                  f"moving {moving_frames}/{len(z['ts'])} ({time.time() - t0:.0f} s)", flush=True)
    tuned_max = dict(zip(("escalator-up", "escalator-down", "fixed"), args.tuned_max,
                         strict=True))
    for r in results:
        group = r["scenario"] if r["truth"] else "fixed"
        r["set"] = "tuning" if r["seed"] <= tuned_max[group] else "held_out"

    def tally(rows: list[dict]) -> dict:
        esc = [r for r in rows if r["truth"]]
        ok = [r for r in esc if r["first_correct_s"] is not None and r["first_correct_s"] <= 1.5]
        fixed = [r for r in rows if not r["truth"]]
        out = {"escalator_recognised_1_5s": [len(ok), len(esc)],
               "wrong_direction": sum(r["first_wrong"] is not None for r in esc),
               # wrong-direction windows whose direction was corrected to the right one, and
               # corrections anywhere to a wrong direction (fixed flights: any correction)
               "wrong_corrected": sum(r["first_wrong"] is not None
                                      and r.get("corrected_s") is not None for r in esc),
               "corrected_to_wrong": sum(r.get("wrong_corrections", 0) for r in rows),
               "fixed_called_escalator": [sum(r["moving_frames"] > 0 for r in fixed),
                                          len(fixed)]}
        for kind in ("walking", "standing"):
            for truth in ("up", "down"):
                sub = [r for r in esc if r["window"] == kind and r["truth"] == truth]
                out[f"{kind}_{truth}"] = [sum(r in ok for r in sub), len(sub)]
        return out

    summary = {**tally(results),
               "by_set": {name: tally([r for r in results if r["set"] == name])
                          for name in ("tuning", "held_out")},
               "tuned_max_seed": tuned_max,
               "tracker_update_median_ms": float(np.median(upd_ms)) if upd_ms else None,
               "tracker_update_cpu_median_ms": float(np.median(upd_cpu)) if upd_cpu else None,
               # where the tracker's walker motion came from, over the frames it was measured
               "ego_sources": dict(ego_sources.most_common()),
               "load_average": list(os.getloadavg()),
               "targets": {"recognised": ">= 0.90", "fixed_false": "<= 0.05"}}
    print(json.dumps(summary, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "windows": results}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
