"""Evaluate tracking on simulated walks: stair geometry (Harms Table I), counts, distances,
detection distance, odometry drift; and on real data (cityu-pcd, surdis-21).

Two stages, so that the expensive part runs once:

``extract``  renders each simulated walk (``assistant.sensing.simulate.make_walk``, OAK-D helmet
             rig, stereo noise model), estimates gravity from the IMU
             (``assistant.sensing.gravity.ImuGravityFilter``), runs the edge detector
             (``assistant.detect.edges.detect_edges``) and the visual odometry on every frame,
             and caches segments, poses and per-frame truth in ``out/track_eval/<walk>.npz``.
``evaluate`` replays the cached frames through ``LineMap`` + ``StairModel`` (the functions the
             pipeline calls) with odometry poses (``--poses vo``, default) or true poses, and
             prints / writes ``benchmarks/results/eval_tracking.json``:

- Table I of Harms et al. 2015 (mean +- std of the error, and in percent of the true value) for
  riser height, tread depth, width and pitch, over every (frame, staircase) where the walker is
  within 6 m of the first step and the staircase is reported (flight estimates), and per step;
- step count exact: share of staircases (<= 15 steps) whose count is exact on >= 90 % of the
  frames with the walker 0.5..3 m from the first step (and share of such frames);
- distance to the first step: |error| within 3 m and within 6 m (mean, p90, p95, max), on the
  frames where the walker approaches (all steps still ahead);
- detection distance: the true distance to the first step when a staircase of the right
  direction is first reported valid, per approach walk; share >= 2.5 m; any report on a
  negative walk is a false alarm;
- odometry drift: final translation error / distance walked, heading error per 10 m.

Session 5 readings (added; the issue's step-count metric above is unchanged):

- count completeness (:func:`summarize_complete`): how often a frame that reports a staircase
  with ``count_complete`` has the true count (the safety figure), and a "truthful count said"
  reading of the 0.5-3 m approach frames (complete and exact, or "at least N" with N <= true);
- ``causes``: per staircase of the step-count metric, why each approach frame's count is not
  exact -- geometry (a nosing never in the camera's view), detector (in view, not found),
  map (found, no usable track), model (tracked, mis-chained), odometry (exact with true
  poses) -- and how many staircases each fix could reach (:func:`frame_cause`).

``--compare-filters`` evaluates the line map's filters (mean, weighted_mean, kalman) on the same
cache. ``--real`` runs the real-data checks.

Session 6: ``extract --walk DIR ...`` caches walks already rendered to a directory (run_suite's
walks), e.g. the mixed walk, whose flight #9 was claimed complete one short (now a case of the
count-completeness safety figure: ``extract --cache out/stepcount/track_eval_mixed --walk
out/suite-full/sim/mixed-walk-s1`` then ``evaluate --cache out/stepcount/track_eval_mixed``).

Usage::

    .venv/bin/python benchmarks/eval_tracking.py extract --set main
    .venv/bin/python benchmarks/eval_tracking.py extract --walk out/suite-full/sim/mixed-walk-s1
        --cache out/stepcount/track_eval_mixed
    .venv/bin/python benchmarks/eval_tracking.py evaluate [--poses vo|truth] [--compare-filters]
        [--cache DIR] [--prefer out/track_eval_drops]
    .venv/bin/python benchmarks/eval_tracking.py real
    .venv/bin/python benchmarks/eval_tracking.py causes [--cache DIR] [--prefer DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.settings import Thresholds, load_rig  # noqa: E402
from assistant.speech.policy import KERB_MAX_RISER_M  # noqa: E402
from assistant.track.line_map import LineMap  # noqa: E402
from assistant.track.odometry import VisualOdometry, rotation_angle_deg  # noqa: E402
from assistant.track.stair_model import StairModel  # noqa: E402
from assistant.types import LineSegment3D, Staircase  # noqa: E402

CACHE = REPO / "out" / "track_eval"  # --cache changes it
KINDS = ("convex", "concave", "drop")
POSITIVE = ("approach-up", "approach-down", "climb-up", "descend", "two-flights-landing")
NEGATIVE = ("corridor", "shelving", "tiles", "crossing", "ramp", "ladder", "benches",
            "furniture")
SETS = {
    # two halves, so that two processes can extract in parallel
    "main-a": [(s, k) for k in range(1, 7) for s in ("approach-up",)]
    + [(s, 1) for s in NEGATIVE[:4]] + [("climb-up", 1), ("two-flights-landing", 1)],
    "main-b": [(s, k) for k in range(1, 7) for s in ("approach-down",)]
    + [(s, 1) for s in NEGATIVE[4:]] + [("descend", 1), ("kerb", 1)],
    "more": [(s, k) for k in range(7, 13) for s in ("approach-up", "approach-down")]
    + [(s, 2) for s in ("climb-up", "descend", "two-flights-landing")],
    "small": [("approach-up", 1), ("approach-down", 1), ("corridor", 1)],
    # the walks where drop heights matter: down flights, the kerb, the negatives
    "drops": [(s, k) for k in range(1, 13) for s in ("approach-down",)]
    + [(s, 1) for s in NEGATIVE] + [("kerb", 1), ("descend", 1), ("descend", 2)],
}
SETS["main"] = SETS["main-a"] + SETS["main-b"]
# session 4: fresh seeds never used to tune the stair model (held-out check)
SETS["heldout"] = ([(s, k) for k in range(13, 19) for s in ("approach-up", "approach-down")]
                   + [(s, 3) for s in ("climb-up", "descend", "two-flights-landing")])
# session 5: fresh seeds for the blind check of the count completeness (never looked at before)
SETS["fresh5"] = ([(s, k) for k in (19, 20, 21) for s in ("approach-up", "approach-down")]
                  + [(s, 4) for s in ("climb-up", "descend", "two-flights-landing")])
# a second fresh set, rendered after fresh5 had been looked at (the depth limit of the count
# completeness was set from the tuning walks' detection rates after fresh5 showed a miss at 5 m)
SETS["fresh6"] = ([(s, k) for k in (22, 23, 24) for s in ("approach-up", "approach-down")]
                  + [(s, 5) for s in ("climb-up", "descend", "two-flights-landing")])
# long flights (10-14 steps) walked over: the first seeds >= 3 whose flight has >= 13 steps
# (chosen by length alone), for the count while climbing / descending
SETS["long"] = [(s, k) for k in (9, 10, 11) for s in ("climb-up", "descend")]
# session 7: the 39 tuning walks of out/track_eval ("main" + "more") in one set, to rebuild that
# cache (19 of its walks were rendered in session 1 before the simulator's motion changes of
# 3309482 / 40198dd / a410d41 and no longer match the simulator's poses)
SETS["tuning"] = SETS["main"] + SETS["more"]
# session 7: a blind set rendered for the final figures, seeds never used before by any
# evaluator or helper (approach 71-73; flights and two negatives 71)
SETS["blind7"] = ([(s, k) for k in (71, 72, 73) for s in ("approach-up", "approach-down")]
                  + [(s, 71) for s in ("climb-up", "descend", "two-flights-landing",
                                        "shelving", "ramp")])


# ------------------------------------------------------------------------------------------
# stage 1: extract
# ------------------------------------------------------------------------------------------


def extract(scenario: str, seed: int, out: Path) -> None:
    """Render one walk, detect edges, run odometry; cache everything in ``out``."""
    from assistant.sensing.simulate import make_walk

    rig = load_rig("oakd-helmet")
    walk = make_walk(scenario, seed, rig=rig)
    _extract_frames(rig, (walk.frame(k) for k in range(walk.n_frames)), walk.scene.staircases,
                    scenario, seed, bool(walk.truth.negative) if hasattr(walk, "truth")
                    else scenario in NEGATIVE, out)


def extract_walk_dir(path: Path, out: Path) -> None:
    """Like :func:`extract` on a walk already rendered to a directory (``assistant
    simulate``, run_suite's walks: e.g. the mixed walk, ``out/suite-full/sim/mixed-walk-s1``)
    read with :class:`~assistant.sensing.walk.WalkReader`; its own rig."""
    from assistant.sensing.walk import WalkReader

    r = WalkReader(path)
    wt = r.walk_truth
    if wt is None:
        raise SystemExit(f"{path}: no truth.json; only simulated walks can be evaluated")
    frames = ((r.frame(i), r.frame_truth(i)) for i in range(len(r)))
    _extract_frames(r.rig, frames, wt.staircases, wt.scenario, int(wt.seed or 0),
                    bool(wt.negative), out)


def _extract_frames(rig, frame_iter, staircases, scenario: str, seed: int,  # noqa: ANN001
                    negative: bool, out: Path) -> None:
    from assistant.detect.edges import detect_edges
    from assistant.sensing.gravity import ImuGravityFilter

    th = Thresholds()
    cam = rig.camera
    gf = ImuGravityFilter(rig.R_cam_imu, th.gravity, camera=cam)
    vo: VisualOdometry | None = None
    segs, frames = [], []
    ms_vo, ms_edges = [], []
    for k, (fb, ft) in enumerate(frame_iter):
        g = gf.update(fb.imu, fb.depth_m, camera=cam)  # the floor term, as in the pipeline
        grav = g.gravity_cam if g is not None else ft.gravity_cam
        t0 = time.perf_counter()
        er = detect_edges(fb.depth_m, grav, cam, th.edges)
        t1 = time.perf_counter()
        if vo is None:
            vo = VisualOdometry(cam, th.odometry, initial_T_world_cam=ft.pose_world_cam)
        r = vo.update(fb.left, fb.depth_m, fb.timestamp_ns, imu=fb.imu, gravity_cam=grav,
                      R_cam_imu=rig.R_cam_imu)
        t2 = time.perf_counter()
        ms_edges.append((t1 - t0) * 1e3)
        ms_vo.append((t2 - t1) * 1e3)
        for s in er.segments:
            uv0 = s.uv0 if s.uv0 is not None else (np.nan, np.nan)
            uv1 = s.uv1 if s.uv1 is not None else (np.nan, np.nan)
            drop = s.drop_height_m if s.drop_height_m is not None else np.nan
            segs.append([k, KINDS.index(s.kind), *s.p0, *s.p1, *uv0, *uv1, s.support,
                         s.residual, drop])
        frames.append({
            "index": k, "timestamp_ns": fb.timestamp_ns, "vo_ok": bool(r.ok),
            "vo_inliers": r.n_inliers,
            "T_vo": r.T_world_cam.tolist(), "T_true": ft.pose_world_cam.tolist(),
            "dist": {str(i): v for i, v in ft.first_step_distance_m.items()},
            "ahead": {str(i): v for i, v in ft.steps_ahead.items()},
            "in_view": list(ft.in_view), "in_range": list(ft.in_range),
        })
    truth = {
        "scenario": scenario, "seed": seed, "negative": negative,
        "staircases": [{
            "id": st.id, "direction": st.direction, "kind": st.kind, "n_steps": st.n_steps,
            "riser_m": st.riser_m, "tread_m": st.tread_m, "width_m": st.width_m,
            "pitch_deg": st.pitch_deg, "flight": st.flight,
            "nosings": [s.nosing_world.tolist() for s in st.steps]}
            for st in staircases],
        "ms_vo": ms_vo, "ms_edges": ms_edges,
        "simulator": simulator_fingerprint(),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, segs=np.asarray(segs, dtype=np.float64).reshape(-1, 15),
                        meta=json.dumps({"truth": truth, "frames": frames}))
    tmp.replace(out)


def simulator_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) of the simulator's sources (``assistant/sensing/simulate/
    *.py``), stored in every cache extracted since session 7: a cache made by another simulator
    (its poses, scenes, noise) is told apart without rendering (:func:`check_cache`)."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted((REPO / "assistant" / "sensing" / "simulate").glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def check_cache(path: Path, tol_m: float = 1e-4) -> dict:
    """Compare one cached walk with the simulator as it is now: the frame count and, frame by
    frame, the cached true pose against ``make_walk(scenario, seed).pose(k)`` (the trajectory
    only, nothing is rendered), and the stored simulator fingerprint.

    Session 7: 24 walks of ``out/track_eval`` (all of "main": "main-a" / "main-b", extracted by two
    processes started at 12:51 on 2026-12-13) were rendered with the simulator of that time:
    their poses match a ``git archive`` of ea0a5a9 to the bit, and differ from 9148f2f on
    (heel-strike transients, 9-25 mm) and more after the continuous head motion, terraces and
    foot heights (3309482, a410d41, 40198dd: up to 1.9 m on ramp-1, frame counts up to 35
    apart), all deliberate simulator changes made while those processes ran; the 15 walks of
    "more", extracted after 13:38, match today's simulator to the bit."""
    from assistant.sensing.simulate import make_walk

    d = np.load(path)
    meta = json.loads(str(d["meta"]))
    truth, frames = meta["truth"], meta["frames"]
    out = {"walk": path.stem, "frames_cache": len(frames)}
    stored = truth.get("simulator")
    out["fingerprint"] = ("match" if stored == simulator_fingerprint() else
                          "absent" if stored is None else "differs")
    if truth.get("scenario") is None or truth.get("seed") is None:
        out["status"] = "no scenario/seed"
        return out
    w = make_walk(truth["scenario"], int(truth["seed"]))
    n = min(len(frames), w.n_frames)
    err = np.array([np.linalg.norm(np.asarray(frames[k]["T_true"])[:3, 3] - w.pose(k)[:3, 3])
                    for k in range(n)])
    out.update({"frames_now": int(w.n_frames), "pose_err_max_m": float(err.max()),
                "pose_err_median_m": float(np.median(err))})
    out["status"] = ("ok" if len(frames) == w.n_frames and err.max() <= tol_m else "stale")
    return out


def run_check(args: argparse.Namespace) -> int:
    """``check``: which cached walks no longer match the simulator (exit status 1 if any)."""
    paths = sorted(p for p in CACHE.glob("*.npz") if not p.name.endswith(".tmp.npz"))
    rows = [check_cache(p) for p in paths]
    for r in rows:
        print(f"{r['walk']:28s} {r['status']:6s} frames {r['frames_cache']:4d} / "
              f"{r.get('frames_now', -1):4d}  pose error max {r.get('pose_err_max_m', np.nan):.3f}"
              f" m, median {r.get('pose_err_median_m', np.nan):.3f} m; fingerprint "
              f"{r['fingerprint']}")
    stale = [r["walk"] for r in rows if r["status"] != "ok"]
    print(f"{len(rows) - len(stale)}/{len(rows)} cached walks match the simulator; stale: {stale}")
    out = REPO / "benchmarks" / "results" / f"eval_tracking_check_{CACHE.name}.json"
    out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {out}")
    return 1 if stale else 0


def load_cached(path: Path) -> tuple[dict, list[dict], list[list[LineSegment3D]]]:
    d = np.load(path)
    meta = json.loads(str(d["meta"]))
    frames = meta["frames"]
    per: list[list[LineSegment3D]] = [[] for _ in frames]
    for row in d["segs"]:
        k = int(row[0])
        uv0 = None if np.isnan(row[8]) else (float(row[8]), float(row[9]))
        uv1 = None if np.isnan(row[10]) else (float(row[10]), float(row[11]))
        # column 14 (drop height, m; NaN unknown) exists in caches extracted since session 2
        drop = float(row[14]) if row.size > 14 and np.isfinite(row[14]) else None
        # (an older checkout's LineSegment3D has no drop height: ``bench``/A-B runs skip it)
        extra = ({"drop_height_m": drop} if drop is not None
                 and "drop_height_m" in LineSegment3D.__dataclass_fields__ else {})
        per[k].append(LineSegment3D(row[2:5].copy(), row[5:8].copy(), KINDS[int(row[1])],
                                    "camera", int(row[12]), float(row[13]), None, uv0, uv1,
                                    **extra))
    return meta["truth"], frames, per


# ------------------------------------------------------------------------------------------
# stage 2: evaluate
# ------------------------------------------------------------------------------------------


def _match(sc: Staircase, truth: dict, T_true_est: np.ndarray | None = None
           ) -> tuple[dict, list[int]] | None:
    """The true staircase whose nosings the model's steps lie on, and the step indices.

    ``T_true_est`` maps the estimate's world frame into the true one through the current
    camera (T_true @ inv(T_vo)): odometry drift must not count as a wrong staircase, what
    matters is where the steps are relative to the walker now."""
    best = None
    A = np.eye(4) if T_true_est is None else T_true_est
    for st in truth["staircases"]:
        nos = np.array([np.mean(n, axis=0) for n in st["nosings"]])
        idx, dists = [], []
        for step in sc.steps:
            m = A[:3, :3] @ np.asarray(step.edge_world.midpoint) + A[:3, 3]
            # distance to each true nosing line (horizontal offset along it is free)
            d = []
            for n in st["nosings"]:
                a, b = np.asarray(n[0]), np.asarray(n[1])
                u = (b - a) / np.linalg.norm(b - a)
                v = m - a
                d.append(float(np.linalg.norm(v - (v @ u) * u)))
            j = int(np.argmin(d))
            idx.append(j)
            dists.append(d[j])
        score = float(np.median(dists))
        if score < 0.15 and (best is None or score < best[0]):
            best = (score, st, idx)
        del nos
    return None if best is None else (best[1], best[2])


def nosings_in_view(st: dict, T_world_cam: np.ndarray, cam, th_lm, min_rows: float = 0.0
                    ) -> np.ndarray:
    """Which true nosings of staircase ``st`` the edge detector can see from this pose (bool
    per nosing): a part of at least ``VIEW_MIN_LEN_M`` inside the image (``view_margin_px``)
    within the line map's depth range (``view_min_depth_m`` .. ``view_max_depth_m``, the
    detector's range), and, on a flight seen from above, not hidden behind the nosing above
    it (the sight line to its midpoint passes over that nosing) and, with ``min_rows``, at
    least that many image rows of its tread visible between it and the nosing above (the
    detector needs the tread between two nosings to separate them: the edge detector misses
    nosings about 3 rows apart, status note #4)."""
    nos = np.asarray(st["nosings"], dtype=np.float64)  # (n, 2, 3) world
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    cam_w = t
    m = th_lm.view_margin_px
    u0, u1 = (m - cam.cx) / cam.fx, (cam.width - 1 - m - cam.cx) / cam.fx
    v0, v1 = (m - cam.cy) / cam.fy, (cam.height - 1 - m - cam.cy) / cam.fy
    planes = [(np.array([1.0, 0.0, -u0]), 0.0), (np.array([-1.0, 0.0, u1]), 0.0),
              (np.array([0.0, 1.0, -v0]), 0.0), (np.array([0.0, -1.0, v1]), 0.0),
              (np.array([0.0, 0.0, 1.0]), -th_lm.view_min_depth_m),
              (np.array([0.0, 0.0, -1.0]), th_lm.view_max_depth_m)]
    out = np.zeros(len(nos), dtype=bool)
    for j, (a_w, b_w) in enumerate(nos):
        a, b = R.T @ (a_w - t), R.T @ (b_w - t)
        t0, t1, d = 0.0, 1.0, b - a
        for n, off in planes:
            fa, fd = float(n @ a) + off, float(n @ d)
            if abs(fd) < 1e-12:
                if fa < 0:
                    t0, t1 = 1.0, 0.0
                continue
            tt = -fa / fd
            t0, t1 = (max(t0, tt), t1) if fd > 0 else (t0, min(t1, tt))
        if (t1 - t0) * float(np.linalg.norm(d)) < VIEW_MIN_LEN_M:
            continue
        if st["direction"] == "down" and j > 0:
            mj, o = nos[j].mean(axis=0), nos[j - 1].mean(axis=0)
            el_cam = np.arctan2(cam_w[2] - o[2], np.linalg.norm((cam_w - o)[:2]))
            el_pitch = np.arctan2(o[2] - mj[2], np.linalg.norm((o - mj)[:2]))
            if el_cam <= el_pitch:
                continue
            if min_rows > 0:
                pj, po = R.T @ (mj - t), R.T @ (o - t)
                rows = cam.fy * (po[1] / po[2] - pj[1] / pj[2])
                if not rows >= min_rows:
                    continue
        out[j] = True
    return out


def nosings_detected(st: dict, segs_cam: list[LineSegment3D], T_world_cam: np.ndarray,
                     tol_m: float = 0.08) -> np.ndarray:
    """Which true nosings of ``st`` the edge detector found on this frame (bool per nosing):
    a convex or drop segment whose midpoint, moved into the world with the *true* pose, lies
    within ``tol_m`` of the nosing's line and within its lateral extent."""
    out = np.zeros(len(st["nosings"]), dtype=bool)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    for g in segs_cam:
        if g.kind == "concave":
            continue
        m = R @ (0.5 * (np.asarray(g.p0) + np.asarray(g.p1))) + t
        out |= _near_nosings(m, st["nosings"], tol_m)
    return out


def _near_nosings(m: np.ndarray, nosings, tol_m: float) -> np.ndarray:  # noqa: ANN001
    """Per true nosing (a, b): whether the world point ``m`` lies within ``tol_m`` of its line
    and within its lateral extent (0.1 m slack at each end)."""
    out = np.zeros(len(nosings), dtype=bool)
    for j, (a, b) in enumerate(nosings):
        a, b = np.asarray(a), np.asarray(b)
        u = b - a
        L = float(np.linalg.norm(u))
        u = u / L
        v = m - a
        al = float(v @ u)
        out[j] = -0.1 <= al <= L + 0.1 and np.linalg.norm(v - al * u) < tol_m
    return out


def nosings_tracked(st: dict, tracks, T_true_est: np.ndarray, th_sm) -> np.ndarray:
    """Which true nosings of ``st`` the line map holds a track for that the stair model may
    use now (bool per nosing): a usable nosing track (valid, or established and out of view;
    ``stair_model._usable``) whose midpoint, moved into the true world frame with
    ``T_true_est`` (odometry drift removed at the current camera), lies within 0.08 m of the
    nosing's line and within its lateral extent."""
    from assistant.track.stair_model import _usable

    out = np.zeros(len(st["nosings"]), dtype=bool)
    A = T_true_est
    for tr in tracks:
        if tr.segment.kind == "concave" or not _usable(tr, th_sm):
            continue
        m = A[:3, :3] @ np.asarray(tr.segment.midpoint) + A[:3, 3]
        out |= _near_nosings(m, st["nosings"], 0.08)
    return out


VIEW_MIN_LEN_M = 0.25  # shortest visible part of a nosing that counts as seen
VIEW_MIN_FRAMES = 3  # frames a nosing must have been seen on (the line map's n_min)
VIEW_MIN_ROWS = 6.0  # stricter reading: tread rows visible between two nosings of a flight down


def evaluate_walk(truth: dict, frames: list[dict], segs: list[list[LineSegment3D]],
                  th: Thresholds, poses: str) -> dict:
    rig = load_rig("oakd-helmet")
    lm = LineMap(th.line_map, rig.camera)
    # with the camera: the model sets the count completeness (Staircase.count_complete)
    model = StairModel(th.stair_model, rig.camera)
    rec: dict = {"complete": [], "table": [], "steps": [], "count": [], "count_said": [],
                 "count_on": [], "dist": [],
                 "first_valid": {},
                 "false_alarms": 0, "wrong_direction": 0, "ms_track": [], "count_frames": [],
                 "count_cause": [], "arrive": [], "left_on": []}
    seen = {str(st["id"]): np.zeros(len(st["nosings"]), dtype=np.int64)
            for st in truth["staircases"]}
    seen_rows = {k: v.copy() for k, v in seen.items()}
    detected = {k: v.copy() for k, v in seen.items()}
    for f, fr in enumerate(frames):
        for st in truth["staircases"]:
            Tt = np.asarray(fr["T_true"])
            detected[str(st["id"])] += nosings_detected(st, segs[f], Tt)
            seen[str(st["id"])] += nosings_in_view(st, Tt, rig.camera, th.line_map)
            seen_rows[str(st["id"])] += nosings_in_view(st, Tt, rig.camera, th.line_map,
                                                        VIEW_MIN_ROWS)
        reported: dict[str, list[int]] = {}
        reported_ahead: dict[str, list[int]] = {}
        T = np.asarray(fr["T_vo"] if poses == "vo" else fr["T_true"])
        t0 = time.perf_counter()
        tracks = lm.update(segs[f], T, f)
        # the walker's floor from the rig's mount height, as the pipeline passes it
        scs = model.update(tracks, T, floor_z=float(T[2, 3]) - float(rig.mount.height_m))
        rec["ms_track"].append((time.perf_counter() - t0) * 1e3)
        T_true_est = np.asarray(fr["T_true"]) @ np.linalg.inv(T)
        for sc in scs:
            m = _match(sc, truth, T_true_est)
            if m is None:
                rec["false_alarms"] += 1
                continue
            st, idx = m
            sid = str(st["id"])
            d_true = fr["dist"].get(sid)
            if sc.direction == st["direction"]:
                reported.setdefault(sid, []).append(sc.n_steps)
                reported_ahead.setdefault(sid, []).append(sc.steps_ahead)
                ah = fr["ahead"].get(sid, 0)
                phase = ("approach" if ah == st["n_steps"] else "on" if ah > 0 else "past")
                rec["complete"].append((sid, f, st["n_steps"], sc.n_steps, bool(sc.count_complete),
                                        float(sc.confidences.get("count_complete", 0.0)),
                                        phase, ah, sc.steps_ahead, d_true))
            if sc.direction != st["direction"]:
                # a walker who passed a flight and looks back at it sees the other direction
                if fr["ahead"].get(str(st["id"]), 0) > 0:
                    rec["wrong_direction"] += 1
                continue
            if d_true is None:
                continue
            if sid not in rec["first_valid"]:
                rec["first_valid"][sid] = d_true
            if d_true <= 6.0 and sc.n_steps >= 2 and st["n_steps"] >= 2:
                # Table I is flight geometry: one-step staircases (kerbs) have no tread / pitch
                rec["table"].append({
                    "d": d_true, "riser": sc.riser_m - st["riser_m"],
                    "tread": sc.tread_m - st["tread_m"], "width": sc.width_m - st["width_m"],
                    "pitch": sc.pitch_deg - st["pitch_deg"], "riser_true": st["riser_m"],
                    "tread_true": st["tread_m"], "width_true": st["width_m"],
                    "pitch_true": st["pitch_deg"], "frame": f, "n_est": sc.n_steps,
                    "n_true": st["n_steps"], "width_est": sc.width_m, "sid": sid})
                for step in sc.steps:
                    if np.isfinite(step.riser_m):
                        rec["steps"].append(("riser", step.riser_m - st["riser_m"]))
                    if np.isfinite(step.tread_m):
                        rec["steps"].append(("tread", step.tread_m - st["tread_m"]))
                if fr["ahead"].get(sid, 0) == st["n_steps"]:  # approaching (not on it)
                    rec["dist"].append((d_true, sc.first_step_distance_m - d_true, f))
            ahead = fr["ahead"].get(sid, 0)
            if 0.5 <= d_true <= 3.0 and ahead == st["n_steps"]:
                rec["count"].append((sid, st["n_steps"], sc.n_steps))
                # the count the walker is told: the speech policy says no count for a single
                # drop deeper than a kerb (the top of a flight whose steps are not resolved)
                said = not (sc.kind == "fixed" and sc.n_steps == 1 and np.isfinite(sc.riser_m)
                            and sc.riser_m > KERB_MAX_RISER_M)
                rec["count_said"].append((sid, st["n_steps"], sc.n_steps if said else None))
        # on the flight (some steps passed, some ahead: climbing or descending), reported or
        # not: (sid, true n, reported counts)
        for st in truth["staircases"]:
            sid = str(st["id"])
            if 0 < fr["ahead"].get(sid, 0) < st["n_steps"]:
                rec["count_on"].append((sid, st["n_steps"], reported.get(sid, [])))
                # session 7: the steps left said while climbing / descending
                rec["left_on"].append((sid, f, st["n_steps"], fr["ahead"][sid],
                                       reported.get(sid, []), reported_ahead.get(sid, [])))
            d_arr = fr["dist"].get(sid)
            if (d_arr is not None and d_arr < 0.5
                    and fr["ahead"].get(sid, 0) == st["n_steps"]):
                # session 7: the walker at the first step (within 0.5 m, none passed yet)
                rec["arrive"].append((sid, f, st["n_steps"], reported.get(sid, []),
                                      round(float(d_arr), 3)))
        # every approach frame within 3 m, reported or not: (sid, true n, reported counts,
        # every nosing seen on >= VIEW_MIN_FRAMES frames so far, nosings seen so far)
        for st in truth["staircases"]:
            sid = str(st["id"])
            d_true = fr["dist"].get(sid)
            if (d_true is not None and 0.5 <= d_true <= 3.0
                    and fr["ahead"].get(sid, 0) == st["n_steps"]):
                n_seen = int((seen[sid] >= VIEW_MIN_FRAMES).sum())
                n_rows = int((seen_rows[sid] >= VIEW_MIN_FRAMES).sum())
                n_det = int((detected[sid] >= VIEW_MIN_FRAMES).sum())
                rec["count_frames"].append((sid, st["n_steps"], reported.get(sid, []),
                                            n_seen == st["n_steps"], n_seen,
                                            n_rows == st["n_steps"], n_det == st["n_steps"]))
                # for the cause breakdown (``causes``): nosings in view now, seen (cumulative),
                # detected (cumulative), held by a usable track of the map now
                n_now = int(nosings_in_view(st, np.asarray(fr["T_true"]), rig.camera,
                                            th.line_map).sum())
                n_trk = int(nosings_tracked(st, tracks, T_true_est, th.stair_model).sum())
                rec["count_cause"].append((sid, f, st["n_steps"], reported.get(sid, []),
                                           n_now, n_seen, n_det, n_trk, round(d_true, 3)))
    # odometry drift
    Tt = [np.asarray(fr["T_true"]) for fr in frames]
    Tv = [np.asarray(fr["T_vo"]) for fr in frames]
    walked = float(sum(np.linalg.norm(Tt[i + 1][:3, 3] - Tt[i][:3, 3]) for i in range(len(Tt) - 1)))

    def heading(R: np.ndarray) -> float:
        return float(np.degrees(np.arctan2(R[0, 2], R[1, 2])))

    rec["vo"] = {
        "walked_m": walked,
        "t_err_m": float(np.linalg.norm(Tv[-1][:3, 3] - Tt[-1][:3, 3])),
        "heading_err_deg": float((heading(Tv[-1][:3, :3]) - heading(Tt[-1][:3, :3]) + 180) % 360
                                 - 180),
        "rot_err_deg": rotation_angle_deg(Tv[-1][:3, :3].T @ Tt[-1][:3, :3]),
        "ok_share": float(np.mean([fr["vo_ok"] for fr in frames])),
    }
    return rec


def _ms(x: list[float]) -> str:
    a = np.asarray(x, dtype=np.float64)
    return f"{a.mean() * 100:+.2f} ± {a.std() * 100:.2f}" if a.size else "n/a"


def summarize(results: dict[str, tuple[dict, dict]], label: str) -> dict:
    table = [r for _, (t, rec) in results.items() for r in rec["table"]]
    steps = [s for _, (t, rec) in results.items() for s in rec["steps"]]
    out: dict = {"label": label, "n_walks": len(results)}
    print(f"\n=== {label}: {len(results)} walks ===")
    print("Table I (Harms et al. 2015 layout): error of the estimate, over (frame, staircase)"
          f" pairs within 6 m, n = {len(table)}")
    print(f"{'':10s} {'error (cm / deg)':>22s} {'error (%)':>20s}")
    tab = {}
    for key, unit in (("riser", "cm"), ("tread", "cm"), ("width", "cm"), ("pitch", "deg")):
        e = np.array([r[key] for r in table], dtype=np.float64)
        tv = np.array([r[key + "_true"] for r in table], dtype=np.float64)
        if e.size == 0:
            continue
        scale = 100.0 if unit == "cm" else 1.0
        pct = e / tv * 100
        tab[key] = {"mean": float(e.mean() * scale), "std": float(e.std() * scale),
                    "abs_mean": float(np.abs(e).mean() * scale),
                    "pct_mean": float(pct.mean()), "pct_std": float(pct.std()),
                    "unit": unit, "n": int(e.size)}
        print(f"{key:10s} {e.mean() * scale:+9.2f} ± {e.std() * scale:6.2f} {unit:3s}"
              f" {pct.mean():+8.2f} ± {pct.std():5.2f} %")
    out["table_I"] = tab
    for key in ("riser", "tread"):
        e = np.array([v for k, v in steps if k == key])
        if e.size:
            out[f"per_step_{key}_cm"] = {"mean": float(e.mean() * 100),
                                         "std": float(e.std() * 100), "n": int(e.size)}
            print(f"per-step {key}: {e.mean() * 100:+.2f} ± {e.std() * 100:.2f} cm "
                  f"(n = {e.size})")
    # counts
    per_sc: dict = {}
    for name, (_t, rec) in results.items():
        for sid, n_true, n_est in rec["count"]:
            per_sc.setdefault((name, sid), []).append((n_true, n_est))
    exact_sc = [np.mean([a == b for a, b in v]) >= 0.9 for v in per_sc.values()
                if v[0][0] <= 15]
    frames_exact = [a == b for v in per_sc.values() for a, b in v if a <= 15]
    out["count"] = {"staircases": len(exact_sc),
                    "share_exact_staircases": float(np.mean(exact_sc)) if exact_sc else None,
                    "share_exact_frames": float(np.mean(frames_exact)) if frames_exact else None}
    print(f"step count exact (<= 15 steps, 0.5-3 m): {sum(exact_sc)}/{len(exact_sc)} staircases "
          f"exact on >= 90 % of frames; {np.mean(frames_exact) * 100 if frames_exact else 0:.1f}"
          " % of frames")
    # second reading (session 4): the count *said*. Frames 0.5-3 m before the first step on
    # which the flight is reported with a count the speech policy says (a single drop deeper
    # than a kerb is said as "stairs down" with no count: not a count claim); a staircase is
    # exact when >= 90 % of them are. The frames with no count said are counted separately.
    said: dict = {}
    for name, (_t, rec) in results.items():
        for sid, n_true, n_est in rec.get("count_said", []):
            said.setdefault((name, sid), []).append((n_true, n_est))
    said_sc, said_frames, unsaid = [], [], 0
    for key, v in said.items():
        if v[0][0] > 15:
            continue
        ex = [a == b for a, b in v if b is not None]
        unsaid += sum(1 for _a, b in v if b is None)
        if ex:
            said_sc.append((key, float(np.mean(ex)) >= 0.9, len(ex), float(np.mean(ex))))
            said_frames += ex
    out["count"]["said_staircases"] = len(said_sc)
    out["count"]["said_exact_staircases"] = sum(1 for _k, ok, _n, _s in said_sc if ok)
    out["count"]["said_frames_share_exact"] = (float(np.mean(said_frames)) if said_frames
                                               else None)
    out["count"]["said_frames_no_count"] = unsaid
    out["count"]["said_detail"] = [(f"{k[0]}/{k[1]}", ok, n, round(sh, 3))
                                   for k, ok, n, sh in said_sc]
    print(f"step count said (frames 0.5-3 m with a count said; a deep lone drop says none): "
          f"{out['count']['said_exact_staircases']}/{len(said_sc)} staircases exact on >= 90 % "
          f"of them ({np.mean(said_frames) * 100 if said_frames else 0:.1f} % of {len(said_frames)}"
          f" frames; {unsaid} frames without a count); not exact: "
          f"{[(f'{k[0]}/{k[1]}', n, round(sh, 2)) for k, ok, n, sh in said_sc if not ok]}")
    # third reading (session 4): the count while on the flight (climbing or descending: the
    # map keeps the steps passed, and the top of a long flight comes into view). Every frame
    # with some steps passed and some ahead; a frame without a report of the flight, or with
    # it reported as two, is not exact
    on: dict = {}
    for name, (_t, rec) in results.items():
        for sid, n_true, rep in rec.get("count_on", []):
            on.setdefault((name, sid), []).append(len(rep) == 1 and rep[0] == n_true)
    on_sc = [(k, float(np.mean(v)) >= 0.9, len(v), float(np.mean(v))) for k, v in on.items()]
    out["count"]["on_flight_staircases"] = len(on_sc)
    out["count"]["on_flight_exact_staircases"] = sum(1 for _k, ok, _n, _s in on_sc if ok)
    out["count"]["on_flight_detail"] = [(f"{k[0]}/{k[1]}", ok, n, round(sh, 3))
                                        for k, ok, n, sh in on_sc]
    print(f"step count on the flight (climbing / descending, every frame): "
          f"{out['count']['on_flight_exact_staircases']}/{len(on_sc)} staircases exact on >= 90 %"
          f" of them; per staircase: "
          f"{[(f'{k[0]}/{k[1]}', n, round(sh, 2)) for k, ok, n, sh in on_sc]}")
    # the same on the flights whose every nosing is within the detector's range (6 m) from 3 m
    # in front of the first step: the top of a longer flight cannot be seen from there
    runs = {(name, str(st["id"])): (st["n_steps"] - 1) * st["tread_m"]
            for name, (t, _rec) in results.items() for st in t["staircases"]}
    obs = [np.mean([a == b for a, b in v]) >= 0.9 for k, v in per_sc.items()
           if v[0][0] <= 15 and runs.get(k, np.inf) + 3.0 <= 6.0]
    out["count"]["observable_staircases"] = len(obs)
    out["count"]["observable_share_exact"] = float(np.mean(obs)) if obs else None
    print(f"  of these, flights fully within 6 m from 3 m: {sum(obs)}/{len(obs)} exact on >= 90 %"
          " of frames")
    # the same over every approach frame within 0.5-3 m (a frame without a report, or with
    # the flight reported as two staircases, is not exact), on the frames where every step of
    # the flight has been in the detector's view (>= 3 frames, within its 6 m range, not
    # hidden): what the issue's "once the walker is within 3 m" can ask of a helmet camera
    # pitched 30 deg down, which cannot see the top of a long or tall flight from its foot
    per_all: dict = {}
    for name, (_t, rec) in results.items():
        for sid, n_true, rep, complete, n_seen, comp_rows, comp_det in rec.get("count_frames",
                                                                               []):
            per_all.setdefault((name, sid), []).append((n_true, rep, complete, n_seen,
                                                        comp_rows, comp_det))
    obs_sc, obs_frames, all_frames, lower, rows_sc, det_sc = [], [], [], [], [], []
    for key, v in per_all.items():
        if v[0][0] > 15:
            continue
        ex = [len(rep) == 1 and rep[0] == n for n, rep, *_ in v]
        all_frames += ex
        # never more steps than exist, never fewer than were seen (one report per flight)
        lower += [len(rep) == 1 and min(n, ns) <= rep[0] <= n for n, rep, _c, ns, *_ in v]
        comp = [e for e, x in zip(ex, v, strict=True) if x[2]]
        if comp:
            obs_sc.append((key, float(np.mean(comp)) >= 0.9, len(comp), float(np.mean(comp))))
            obs_frames += comp
        comp_r = [e for e, x in zip(ex, v, strict=True) if x[4]]
        if comp_r:
            rows_sc.append((key, float(np.mean(comp_r)) >= 0.9, len(comp_r),
                            float(np.mean(comp_r))))
        comp_d = [e for e, x in zip(ex, v, strict=True) if x[5]]
        if comp_d:
            det_sc.append((key, float(np.mean(comp_d)) >= 0.9, len(comp_d),
                           float(np.mean(comp_d))))
    out["count"]["detected_staircases"] = len(det_sc)
    out["count"]["detected_exact_staircases"] = sum(1 for _k, ok, _n, _s in det_sc if ok)
    out["count"]["detected_detail"] = [(f"{k[0]}/{k[1]}", ok, n, round(sh, 3))
                                       for k, ok, n, sh in det_sc]
    out["count"]["rows_staircases"] = len(rows_sc)
    out["count"]["rows_exact_staircases"] = sum(1 for _k, ok, _n, _s in rows_sc if ok)
    out["count"]["rows_detail"] = [(f"{k[0]}/{k[1]}", ok, n, round(sh, 3))
                                   for k, ok, n, sh in rows_sc]
    out["count"]["all_frames_share_exact"] = float(np.mean(all_frames)) if all_frames else None
    out["count"]["observed_staircases"] = len(obs_sc)
    out["count"]["observed_exact_staircases"] = sum(1 for _k, ok, _n, _s in obs_sc if ok)
    out["count"]["observed_share_exact"] = (float(np.mean([ok for _k, ok, _n, _s in obs_sc]))
                                            if obs_sc else None)
    out["count"]["observed_frames_share_exact"] = (float(np.mean(obs_frames)) if obs_frames
                                                   else None)
    out["count"]["seen_bound_frames_share"] = float(np.mean(lower)) if lower else None
    out["count"]["observed_detail"] = [(f"{k[0]}/{k[1]}", ok, n, round(sh, 3))
                                       for k, ok, n, sh in obs_sc]
    print(f"step count on every approach frame 0.5-3 m (no report = not exact): "
          f"{np.mean(all_frames) * 100 if all_frames else 0:.1f} % of frames exact; between "
          f"the steps seen and the true count: {np.mean(lower) * 100 if lower else 0:.1f} %")
    print(f"step count exact, frames 0.5-3 m with every step seen (>= {VIEW_MIN_FRAMES} frames "
          f"in view, <= 6 m, unhidden): {out['count']['observed_exact_staircases']}/"
          f"{len(obs_sc)} staircases exact on >= 90 % of them "
          f"({np.mean(obs_frames) * 100 if obs_frames else 0:.1f} % of frames); not exact: "
          f"{[(f'{k[0]}/{k[1]}', n, round(sh, 2)) for k, ok, n, sh in obs_sc if not ok]}")
    print(f"  the same, stricter view (down flights: >= {VIEW_MIN_ROWS:g} tread rows between "
          f"nosings): {out['count']['rows_exact_staircases']}/{len(rows_sc)} staircases; not "
          f"exact: {[(f'{k[0]}/{k[1]}', n, round(sh, 2)) for k, ok, n, sh in rows_sc if not ok]}")
    print(f"  tracker alone: frames 0.5-3 m once the edge detector has found every nosing (on "
          f">= {VIEW_MIN_FRAMES} frames): {out['count']['detected_exact_staircases']}/"
          f"{len(det_sc)} staircases exact on >= 90 % of them; not exact: "
          f"{[(f'{k[0]}/{k[1]}', n, round(sh, 2)) for k, ok, n, sh in det_sc if not ok]}")
    out["count"]["complete"] = summarize_complete(results)
    out["count"]["arrival"] = summarize_arrival(results)
    # distances
    dist = np.array([d for _, (_t, rec) in results.items() for d in rec["dist"]])
    out["distance"] = {}
    for lim in (3.0, 6.0):
        if dist.size == 0:
            break
        e = np.abs(dist[dist[:, 0] <= lim, 1])
        if e.size == 0:
            continue
        out["distance"][f"within_{lim:g}m"] = {
            "mean_cm": float(e.mean() * 100), "median_cm": float(np.median(e) * 100),
            "p90_cm": float(np.percentile(e, 90) * 100),
            "p95_cm": float(np.percentile(e, 95) * 100), "max_cm": float(e.max() * 100),
            "n": int(e.size)}
        print(f"distance to first step within {lim:g} m: |err| mean {e.mean() * 100:.1f} cm, "
              f"median {np.median(e) * 100:.1f}, p90 {np.percentile(e, 90) * 100:.1f}, "
              f"p95 {np.percentile(e, 95) * 100:.1f}, "
              f"max {e.max() * 100:.1f} (n = {e.size})")
    # detection distances
    det = {"up": [], "down": []}
    missed = {"up": [], "down": []}
    fa_walks = []
    for name, (t, rec) in results.items():
        if t["scenario"] in NEGATIVE:
            fa_walks.append((name, rec["false_alarms"]))
            continue
        if not t["scenario"].startswith("approach"):
            continue
        for st in t["staircases"]:
            d = rec["first_valid"].get(str(st["id"]))
            if st["flight"] != 0:
                continue
            (det[st["direction"]] if d is not None else missed[st["direction"]]).append(
                d if d is not None else name)
    out["detection"] = {}
    for k in ("up", "down"):
        n = len(det[k]) + len(missed[k])
        ok = sum(1 for d in det[k] if d >= 2.5)
        out["detection"][k] = {"walks": n, "valid_at_2_5m": ok,
                               "share": ok / n if n else None,
                               "distances_m": sorted(round(d, 2) for d in det[k]),
                               "never": missed[k]}
        print(f"approach-{k}: valid >= 2.5 m before the first step on {ok}/{n} walks; first "
              f"valid at {sorted(round(d, 2) for d in det[k])} m; never: {missed[k]}")
    out["negatives"] = {"walks": len(fa_walks),
                        "walks_with_false_alarm": sum(1 for _, n in fa_walks if n > 0),
                        "detail": fa_walks}
    print(f"negative walks with a reported staircase: "
          f"{sum(1 for _, n in fa_walks if n > 0)}/{len(fa_walks)} {fa_walks}")
    fa_pos = sum(rec["false_alarms"] for _, (t, rec) in results.items()
                 if t["scenario"] not in NEGATIVE)
    wd = sum(rec["wrong_direction"] for _, (t, rec) in results.items())
    out["wrong_direction_by_walk"] = {n: rec["wrong_direction"] for n, (_t, rec)
                                      in results.items() if rec["wrong_direction"]}
    out["unmatched_by_walk"] = {n: rec["false_alarms"] for n, (_t, rec) in results.items()
                                if rec["false_alarms"]}
    print(f"wrong direction by walk {out['wrong_direction_by_walk']}; unmatched by walk "
          f"{out['unmatched_by_walk']}")
    out["unmatched_reports_on_positive_walks"] = fa_pos
    out["wrong_direction_reports"] = wd
    print(f"unmatched staircase reports on positive walks (frames): {fa_pos}; wrong direction: "
          f"{wd}")
    # odometry
    vo = [rec["vo"] for _, (_t, rec) in results.items() if rec["vo"]["walked_m"] > 1.0]
    if vo:
        rel = np.array([v["t_err_m"] / v["walked_m"] * 100 for v in vo])
        hd = np.array([abs(v["heading_err_deg"]) / v["walked_m"] * 10 for v in vo])
        out["odometry"] = {"walks": len(vo), "t_err_pct_mean": float(rel.mean()),
                           "t_err_pct_max": float(rel.max()),
                           "heading_deg_per_10m_mean": float(hd.mean()),
                           "heading_deg_per_10m_max": float(hd.max()),
                           "ok_share_mean": float(np.mean([v["ok_share"] for v in vo]))}
        print(f"odometry drift: translation {rel.mean():.2f} % of distance (max {rel.max():.2f}),"
              f" heading {hd.mean():.2f} deg / 10 m (max {hd.max():.2f}), {len(vo)} walks")
    ms = np.concatenate([np.asarray(rec["ms_track"]) for _, (_t, rec) in results.items()])
    out["ms_track_median"] = float(np.median(ms))
    print(f"line map + stair model: median {np.median(ms):.2f} ms / frame")
    return out


def summarize_arrival(results: dict[str, tuple[dict, dict]]) -> dict:
    """Session 7 readings of the step count beside the issue's (0.5-3 m approach frames,
    unchanged above): the count the walker has when reaching the first step, and the steps
    left while on the flight. Flights of <= 15 steps.

    - *at the first step*: the last approach frame (no step passed yet) with the walker
      within 0.5 m of the first step's edge -- what was said as the walker steps on; exact
      when the flight is reported once with the true count; also the share of all approach
      frames within 0.5 m that are exact (a staircase passes at >= 90 %).
    - *steps left on the flight*: every frame with some steps passed and some ahead; the
      flight reported once with ``steps_ahead`` equal to the truth, or within one (the model
      counts a step passed when the camera is over its edge, the truth when the body is); a
      staircase passes when >= 90 % of its frames are within one.
    """
    last: dict = {}
    near: dict = {}
    for name, (_t, rec) in results.items():
        for sid, f, n, rep, d in rec.get("arrive", []):
            if n > 15:
                continue
            key = (name, sid)
            ok = len(rep) == 1 and rep[0] == n
            near.setdefault(key, []).append(ok)
            if key not in last or f > last[key][0]:
                last[key] = (f, ok, n, tuple(rep), d)
    left: dict = {}
    for name, (_t, rec) in results.items():
        for sid, _f, n, ah, _rep, rep_ah in rec.get("left_on", []):
            if n > 15:
                continue
            one = len(rep_ah) == 1
            left.setdefault((name, sid), []).append(
                (one and rep_ah[0] == ah, one and abs(rep_ah[0] - ah) <= 1))
    out = {
        "at_first_step_staircases": len(last),
        "at_first_step_exact": sum(1 for v in last.values() if v[1]),
        "at_first_step_detail": {f"{k[0]}/{k[1]}": {"n": v[2], "said": list(v[3]),
                                                     "d_m": v[4], "exact": v[1]}
                                 for k, v in sorted(last.items())},
        "within_0_5m_pass": sum(1 for v in near.values() if np.mean(v) >= 0.9),
        "within_0_5m_staircases": len(near),
        "left_staircases": len(left),
        "left_exact_pass": sum(1 for v in left.values()
                               if np.mean([a for a, _b in v]) >= 0.9),
        "left_within_1_pass": sum(1 for v in left.values()
                                  if np.mean([b for _a, b in v]) >= 0.9),
        "left_frames_exact": (float(np.mean([a for v in left.values() for a, _b in v]))
                              if left else None),
        "left_frames_within_1": (float(np.mean([b for v in left.values() for _a, b in v]))
                                 if left else None),
        "left_detail": {f"{k[0]}/{k[1]}": [round(float(np.mean([a for a, _b in v])), 3),
                                           round(float(np.mean([b for _a, b in v])), 3), len(v)]
                        for k, v in sorted(left.items())},
    }
    miss = [(k, v["n"], v["said"]) for k, v in out["at_first_step_detail"].items()
            if not v["exact"]]
    print(f"step count at the first step (last approach frame within 0.5 m): "
          f"{out['at_first_step_exact']}/{len(last)} staircases exact; on >= 90 % of the "
          f"frames within 0.5 m: {out['within_0_5m_pass']}/{len(near)}; not exact (truth, "
          f"said): {miss}")
    print(f"steps left on the flight: {out['left_within_1_pass']}/{len(left)} staircases within"
          f" one on >= 90 % of their frames ({out['left_exact_pass']} exact); frames exact "
          f"{(out['left_frames_exact'] or 0) * 100:.1f} %, within one "
          f"{(out['left_frames_within_1'] or 0) * 100:.1f} %")
    return out


def summarize_complete(results: dict[str, tuple[dict, dict]]) -> dict:
    """The count-completeness figures (session 5).

    - *claims*: every frame on which a staircase is reported (matched, right direction) with
      ``count_complete``; right when its count is the true one (and, on the flight, its steps
      ahead too). A wrong complete claim is the safety figure: "N steps" said when there
      are more (or fewer).
    - *truthful count said* (a further reading of the issue's step count, approach frames
      0.5-3 m before the first step, flights <= 15 steps): a frame is truthful when the flight
      is reported once and either complete with the exact count ("N steps") or not complete
      with a count no larger than the truth ("at least N steps"); a staircase passes when
      >= 90 % of its frames are. Also the share of these frames said complete and exact.
    """
    claims = [(name, c) for name, (_t, rec) in results.items() for c in rec.get("complete", [])
              if c[4]]
    out: dict = {}
    for phase in ("approach", "on", "past", "all"):
        cl = [(n, c) for n, c in claims if phase == "all" or c[6] == phase]
        right = [c[3] == c[2] for _n, c in cl]
        wrong = sorted({f"{n}/{c[0]}" for (n, c), r in zip(cl, right, strict=True) if not r})
        # on the flight, steps ahead too (the model counts a step passed when the camera is
        # over its edge, the truth when the walker is: they differ for a frame or two)
        ahead = [c[8] == c[7] for _n, c in cl if c[6] == "on"]
        ahead1 = [abs(c[8] - c[7]) <= 1 for _n, c in cl if c[6] == "on"]
        out[phase] = {"claims": len(cl), "right": int(sum(right)),
                      "share_right": float(np.mean(right)) if right else None,
                      "wrong_staircases": wrong,
                      "on_flight_ahead_exact": float(np.mean(ahead)) if ahead else None,
                      "on_flight_ahead_within_1": float(np.mean(ahead1)) if ahead1 else None}
    n_rep = sum(len(rec.get("complete", [])) for _n, (_t, rec) in results.items())
    out["report_frames"] = n_rep
    # approach frames 0.5-3 m: (walk, sid) -> per frame (n_true, [(n_est, complete)])
    per: dict = {}
    for name, (_t, rec) in results.items():
        by_f: dict = {}
        for c in rec.get("complete", []):
            if c[6] == "approach":
                by_f.setdefault((c[0], c[1]), []).append((c[3], c[4]))
        for sid, f, n, *_rest in rec.get("count_cause", []):
            if n <= 15:
                per.setdefault((name, sid), []).append((n, by_f.get((sid, f), [])))
    truthful_sc, frames_truth, frames_exact_complete, lower_ok = [], [], [], []
    for key, v in per.items():
        tr = [len(r) == 1 and ((r[0][1] and r[0][0] == n) or (not r[0][1] and r[0][0] <= n))
              for n, r in v]
        truthful_sc.append((key, float(np.mean(tr)) >= 0.9, float(np.mean(tr))))
        frames_truth += tr
        frames_exact_complete += [len(r) == 1 and r[0][1] and r[0][0] == n for n, r in v]
        lower_ok += [len(r) == 1 and r[0][0] <= n for n, r in v]
    out["truthful_staircases"] = len(truthful_sc)
    out["truthful_pass"] = sum(1 for _k, ok, _s in truthful_sc if ok)
    out["truthful_frames_share"] = float(np.mean(frames_truth)) if frames_truth else None
    out["complete_exact_frames_share"] = (float(np.mean(frames_exact_complete))
                                          if frames_exact_complete else None)
    out["reported_not_above_truth_share"] = float(np.mean(lower_ok)) if lower_ok else None
    out["truthful_failing"] = [(f"{k[0]}/{k[1]}", round(sh, 2)) for k, ok, sh in truthful_sc
                               if not ok]
    a = out["all"]
    print(f"count complete claimed on {a['claims']} of {n_rep} report frames: count right on "
          f"{a['right']} ({(a['share_right'] or 0) * 100:.1f} %; on the flight steps ahead exact "
          f"{(a['on_flight_ahead_exact'] or 0) * 100:.1f} %, within one "
          f"{(a['on_flight_ahead_within_1'] or 0) * 100:.1f} %); approach "
          f"{out['approach']['right']}/{out['approach']['claims']}, on the flight "
          f"{out['on']['right']}/{out['on']['claims']}, past {out['past']['right']}/"
          f"{out['past']['claims']}; wrong on {a['wrong_staircases']}")
    print(f"truthful count said (0.5-3 m; complete and exact, or 'at least N' with N <= true): "
          f"{out['truthful_pass']}/{len(truthful_sc)} staircases on >= 90 % of frames "
          f"({(out['truthful_frames_share'] or 0) * 100:.1f} % of frames; complete and exact "
          f"{(out['complete_exact_frames_share'] or 0) * 100:.1f} %); failing: "
          f"{out['truthful_failing']}")
    return out


def run_evaluate(args: argparse.Namespace) -> int:
    paths = sorted(CACHE.glob("*.npz"))
    paths = [p for p in paths if not p.name.endswith(".tmp.npz")]
    if args.prefer is not None:
        # walks extracted again (e.g. with drop heights) replace the same walks of --cache
        newer = {p.name: p for p in sorted(args.prefer.resolve().glob("*.npz"))
                 if not p.name.endswith(".tmp.npz")}
        paths = sorted({**{p.name: p for p in paths}, **newer}.values(), key=lambda p: p.name)
    if not paths:
        print(f"no cached walks in {CACHE}; run `extract` first")
        return 1
    loaded = {p.stem: load_cached(p) for p in paths}
    th = Thresholds()
    variants = [("default", th)]
    if args.compare_filters:
        variants = [(f, dataclasses.replace(th, line_map=dataclasses.replace(th.line_map,
                                                                             filter=f)))
                    for f in ("mean", "weighted_mean", "kalman")]
    summary = {}
    for name, tv in variants:
        results = {}
        for walk, (truth, frames, segs) in loaded.items():
            results[walk] = (truth, evaluate_walk(truth, frames, segs, tv, args.poses))
        summary[name] = summarize(results, f"{name} filter, {args.poses} poses")
    ms_vo = np.concatenate([np.asarray(t["ms_vo"][1:]) for t, _f, _s in loaded.values()])
    ms_e = np.concatenate([np.asarray(t["ms_edges"]) for t, _f, _s in loaded.values()])
    summary["timing_during_extract"] = {"odometry_median_ms": float(np.median(ms_vo)),
                                        "edges_median_ms": float(np.median(ms_e))}
    print(f"\n(timings while extracting, machine shared: odometry median {np.median(ms_vo):.1f}"
          f" ms, edge detector median {np.median(ms_e):.1f} ms)")
    tag = "_filters" if args.compare_filters else ""
    if CACHE.name != "track_eval":  # another cache: its own results file
        tag += "_" + CACHE.name.removeprefix("track_eval_")
    if args.prefer is not None:
        tag += "_prefer_" + args.prefer.resolve().name.removeprefix("track_eval_")
    out = REPO / "benchmarks" / "results" / f"eval_tracking_{args.poses}{tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2, default=str))
    print(f"wrote {out}")
    return 0


CAUSES = ("geometry", "detector", "map", "model", "odometry")


def frame_cause(n_true: int, rep: list[int], n_seen: int, n_det: int, n_trk_truth: int,
                exact_truth: bool) -> str | None:
    """Why the count on one approach frame is not exact (None when it is).

    In order: a reported count above the truth is the model's (it invented a step);
    ``geometry`` -- some nosing has not been in the camera's view (frustum, 0.4-6 m, not
    hidden behind the nosing above on a flight down) on >= ``VIEW_MIN_FRAMES`` frames so far
    (:func:`nosings_in_view` on the true poses), so no stage after the camera can count it;
    ``detector`` -- every nosing was in view but the edge detector found some nosing on fewer
    than ``VIEW_MIN_FRAMES`` frames (:func:`nosings_detected`); ``odometry`` -- the same
    detections replayed with the true poses give the exact count; ``map`` -- with true poses,
    some nosing the detector found has no usable track in the line map now (erased, not
    valid, merged away); ``model`` -- every nosing has a usable track with true poses and the
    stair model still mis-chains / mis-splits them."""
    if len(rep) == 1 and rep[0] == n_true:
        return None
    if any(r > n_true for r in rep) and not exact_truth:
        return "model"
    if n_seen < n_true:
        return "geometry"
    if n_det < n_true:
        return "detector"
    if exact_truth:
        return "odometry"
    if n_trk_truth < n_true:
        return "map"
    return "model"


def run_causes(args: argparse.Namespace) -> int:
    """Per staircase of the evaluator's step-count metric (approach frames 0.5-3 m, <= 15
    steps), the cause of each frame whose count is not exact (:func:`frame_cause`), and what
    is reachable: the share of frames exact if every model / map / odometry fault were fixed
    (geometry and detector remain), and if the detector's were fixed too."""
    paths = sorted(p for p in CACHE.glob("*.npz") if not p.name.endswith(".tmp.npz"))
    if args.prefer is not None:
        newer = {p.name: p for p in sorted(args.prefer.resolve().glob("*.npz"))
                 if not p.name.endswith(".tmp.npz")}
        paths = sorted({**{p.name: p for p in paths}, **newer}.values(), key=lambda p: p.name)
    th = Thresholds()
    rows = []
    for p in paths:
        truth, frames, segs = load_cached(p)
        if truth["scenario"] in NEGATIVE:
            continue
        rv = evaluate_walk(truth, frames, segs, th, "vo")
        rt = evaluate_walk(truth, frames, segs, th, "truth")
        tmap = {(c[0], c[1]): c for c in rt["count_cause"]}
        per: dict[str, list] = {}
        for c in rv["count_cause"]:
            sid, f, n, rep, n_now, n_seen, n_det, _n_trk, d = c
            ct = tmap[(sid, f)]
            ex_t = len(ct[3]) == 1 and ct[3][0] == n
            per.setdefault(sid, []).append(
                (frame_cause(n, rep, n_seen, n_det, ct[7], ex_t), n, rep, n_now, n_seen,
                 n_det, ct[7], d))
        for sid, v in per.items():
            n = v[0][1]
            if n > 15:
                continue
            causes = {k: sum(1 for x in v if x[0] == k) for k in CAUSES}
            exact = sum(1 for x in v if x[0] is None)
            rows.append({"walk": p.stem, "sid": sid, "n_steps": n, "frames": len(v),
                         "exact": exact, "share": exact / len(v), "causes": causes,
                         "reach_model": (exact + causes["map"] + causes["model"]
                                         + causes["odometry"]) / len(v),
                         "reach_detector": 1.0 - causes["geometry"] / len(v),
                         "seen_min": min(x[4] for x in v), "det_min": min(x[5] for x in v),
                         "counts": sorted({(tuple(x[2]) if x[2] else ()) for x in v})[:6]})
    ok = [r for r in rows if r["share"] >= 0.9]
    bad = [r for r in rows if r["share"] < 0.9]
    print(f"\nstep count (issue metric): {len(ok)}/{len(rows)} staircases exact on >= 90 % of "
          "their approach frames 0.5-3 m")
    print(f"{'walk/flight':30s} {'n':>3s} {'fr':>3s} {'exact':>6s} "
          + " ".join(f"{k[:5]:>6s}" for k in CAUSES) + "  main cause   reach(model) "
          "reach(det)")
    for r in sorted(bad, key=lambda r: (r["walk"], r["sid"])):
        main = max(CAUSES, key=lambda k: r["causes"][k])
        print(f"{r['walk'] + '/' + r['sid']:30s} {r['n_steps']:3d} {r['frames']:3d} "
              f"{r['share'] * 100:5.0f}% " + " ".join(f"{r['causes'][k]:6d}" for k in CAUSES)
              + f"  {main:11s} {r['reach_model'] * 100:5.0f}%       "
              f"{r['reach_detector'] * 100:5.0f}%")
    tot = {k: sum(r["causes"][k] for r in bad) for k in CAUSES}
    print("wrong frames on the failing staircases by cause: " + ", ".join(
        f"{k} {v}" for k, v in tot.items()))
    by_main: dict[str, int] = {}
    for r in bad:
        main = max(CAUSES, key=lambda k: r["causes"][k])
        by_main[main] = by_main.get(main, 0) + 1
    n_m = sum(1 for r in rows if r["reach_model"] >= 0.9)
    n_d = sum(1 for r in rows if r["reach_detector"] >= 0.9)
    print(f"failing staircases by main cause: {by_main}")
    print(f"reachable: {n_m}/{len(rows)} with every map / model / odometry fault fixed; "
          f"{n_d}/{len(rows)} with the detector's fixed too (the rest are geometry-bound)")
    out = REPO / "benchmarks" / "results" / f"eval_tracking_causes_{CACHE.name}.json"
    out.write_text(json.dumps({"rows": rows, "wrong_frames_by_cause": tot,
                               "failing_by_main_cause": by_main,
                               "reachable_model": n_m, "reachable_detector": n_d},
                              indent=2, default=str))
    print(f"wrote {out}")
    return 0


def run_extract(args: argparse.Namespace) -> int:
    if args.walk:
        for path in args.walk:
            wt = json.loads((path / "truth.json").read_text()) if (path / "truth.json").exists() \
                else {}
            out = CACHE / f"{wt.get('scenario', path.name)}-{wt.get('seed', 0)}.npz"
            if out.exists() and not args.force:
                continue
            t0 = time.time()
            extract_walk_dir(path, out)
            print(f"{out.name} (from {path}): {time.time() - t0:.0f} s", flush=True)
        return 0
    todo = SETS[args.set]
    if args.order == "interleave":  # one of each scenario first, so early results are mixed
        by: dict[str, list] = {}
        for w in todo:
            by.setdefault(w[0], []).append(w)
        todo = [w for rnd in range(max(len(v) for v in by.values()))
                for v in by.values() if rnd < len(v) for w in [v[rnd]]]
    if args.only:
        todo = [w for w in todo if w[0] in args.only.split(",")]
    for scenario, seed in todo:
        out = CACHE / f"{scenario}-{seed}.npz"
        if out.exists() and not args.force:
            continue
        t0 = time.time()
        extract(scenario, seed, out)
        print(f"{out.name}: {time.time() - t0:.0f} s", flush=True)
    return 0


# ------------------------------------------------------------------------------------------
# real data
# ------------------------------------------------------------------------------------------

DATA = REPO.parent / "shared" / "data"


def gravity_from_treads(depth: np.ndarray, cam, pitch_deg: float) -> np.ndarray:
    """Gravity (camera frame) as the mean normal of the up-facing surfaces (the treads),
    searched around the mount's nominal pitch (the rig profile's prior; no IMU here)."""
    from assistant.detect.normals import normals_from_depth

    n = normals_from_depth(depth, cam).reshape(-1, 3)
    n = n[np.all(np.isfinite(n), axis=1)]
    p = np.radians(pitch_deg)
    up = np.array([0.0, -np.cos(p), -np.sin(p)])
    n = np.where((n @ up)[:, None] < 0, -n, n)
    for cone in (30.0, 20.0, 10.0, 5.0):
        sel = n[(n @ up) > np.cos(np.radians(cone))]
        up = sel.mean(axis=0)
        up /= np.linalg.norm(up)
    return -up


def real_cityu() -> dict:
    """Riser and tread from a single frame of the CityU RGB-D capture."""
    from assistant.detect.edges import detect_edges
    from assistant.sensing.importers.pcd import read_pcd

    paths = sorted((DATA / "cityu-pcd").glob("*.pcd"))
    if not paths:
        return {"skipped": f"{DATA / 'cityu-pcd'} not present"}
    rig = load_rig("cityu-pcd")
    cam = rig.camera
    th = Thresholds()
    depth = read_pcd(paths[0]).depth_m
    g = gravity_from_treads(depth, cam, rig.mount.pitch_deg)
    er = detect_edges(depth, g, cam, th.edges)
    T = VisualOdometry(cam, th.odometry).update(np.zeros(depth.shape, np.uint8), depth, 0,
                                                gravity_cam=g).T_world_cam
    lm = LineMap(dataclasses.replace(th.line_map, n_min=1), cam)
    tracks = lm.update(list(er.segments), T, 0)
    # the walker's floor from the rig profile's mount height (no IMU / floor in this capture)
    scs = StairModel(th.stair_model).update(tracks, T, floor_z=float(T[2, 3]
                                                                     - rig.mount.height_m))
    kinds = {k: sum(s.kind == k for s in er.segments) for k in KINDS}
    res = {"file": paths[0].name, "segments": kinds, "gravity_cam": g.tolist(),
           "staircases": [{"direction": sc.direction, "n_steps": sc.n_steps,
                           "riser_m": sc.riser_m, "tread_m": sc.tread_m, "width_m": sc.width_m,
                           "pitch_deg": sc.pitch_deg,
                           "first_step_distance_m": sc.first_step_distance_m,
                           "step_risers_m": [st.riser_m for st in sc.steps],
                           "step_treads_m": [st.tread_m for st in sc.steps]} for sc in scs]}
    print(f"cityu-pcd {paths[0].name}: edges {kinds}")
    for sc in res["staircases"]:
        print(f"  staircase {sc['direction']} {sc['n_steps']} steps: riser {sc['riser_m']:.3f} m "
              f"(ref 0.170, err {(sc['riser_m'] - 0.170) * 100:+.1f} cm), tread "
              f"{sc['tread_m']:.3f} m (ref 0.297, err {(sc['tread_m'] - 0.297) * 100:+.1f} cm), "
              f"width {sc['width_m']:.2f} m")
    if not scs:
        print("  no staircase found")
    return res


SURDIS_CAL = {"fx": 400.0, "fy": 400.0, "cx": 376.0, "cy": 240.0, "height_m": 1.4}


def real_surdis() -> dict:
    """Track the down-step of SurDis sequence 21 over frames 18..67.

    No calibration is published. Assumed: fx = fy = 400 px (a DUO MLX with its ~86 degree
    lens at 752 px), principal point at the image centre, camera 1.4 m above the ground;
    depth = K / map, with K fitted once so that the ground plane of the first frame lies
    1.4 m below the camera. Gravity from the ground plane (no IMU); poses from the visual
    odometry on the left images.
    """
    import cv2

    from assistant.detect.edges import detect_edges
    from assistant.sensing.gravity import GroundPlaneGravity
    from assistant.types import CameraModel

    root = DATA / "surdis-21"
    if not root.exists():
        return {"skipped": f"{root} not present"}
    maps = np.load(root / "maps.npz")
    idx = sorted(int(k.split("_")[1]) for k in maps.files)
    c = SURDIS_CAL
    cam = CameraModel(c["fx"], c["fy"], c["cx"], c["cy"], 752, 480, 0.0)
    th = Thresholds()
    # K from the first frame's ground plane: 1/Z = map / K is linear in v on the ground
    m0 = maps[f"map_{idx[0]}"]
    rows = np.arange(300, 470, 5)
    med = np.array([np.nanmedian(m0[r, 200:550]) for r in rows])
    slope, icpt = np.polyfit(rows, med, 1)
    v_h = -icpt / slope
    pitch = np.arctan2(c["cy"] - v_h, c["fy"])
    K = float(slope * c["height_m"] * c["fy"] / np.cos(pitch))
    prior = np.array([0.0, np.cos(pitch), np.sin(pitch)])
    gp = GroundPlaneGravity(cam, th.gravity, prior_gravity_cam=prior)
    vo: VisualOdometry | None = None
    lm = LineMap(th.line_map, cam)
    sth = dataclasses.replace(th.stair_model, min_steps=1)
    rows_out = []
    drop_track = None
    for k in idx:
        mp = maps[f"map_{k}"].astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(mp > 0.5, K / mp, np.nan).astype(np.float32)
        depth[depth > 8.0] = np.nan
        gray = cv2.imread(str(root / "left" / f"l_img_{k}.png"), cv2.IMREAD_GRAYSCALE)
        g = gp.update(depth).gravity_cam
        if vo is None:
            vo = VisualOdometry(cam, th.odometry)
        r = vo.update(gray, depth, k * 33_333_333, gravity_cam=g)
        er = detect_edges(depth, g, cam, th.edges)
        tracks = lm.update(list(er.segments), r.T_world_cam, k)
        cam_pos = r.T_world_cam[:3, 3]
        # the down-step: a nosing / drop track seen inside the annotated down_steps box
        box = _voc_box(root / "annotations" / f"l_img_{k}.xml", "down_steps")
        in_box = [sg for sg in er.segments if sg.kind in ("drop", "convex") and box is not None
                  and sg.uv0 is not None and sg.uv1 is not None
                  and box[0] <= 0.5 * (sg.uv0[0] + sg.uv1[0]) <= box[2]
                  and box[1] <= 0.5 * (sg.uv0[1] + sg.uv1[1]) <= box[3]]
        if drop_track is None and in_box:
            mids = [r.T_world_cam[:3, :3] @ sg.midpoint + cam_pos for sg in in_box]
            cands = [t for t in tracks if t.segment.kind in ("drop", "convex")]
            if cands:
                drop_track = min(cands, key=lambda t: min(np.linalg.norm(
                    np.asarray(t.segment.midpoint) - m) for m in mids)).id
        tr = next((t for t in tracks if t.id == drop_track), None)
        d = None
        if tr is not None:
            from assistant.track.stair_model import _point_segment_dist_2d

            d = _point_segment_dist_2d(cam_pos[:2], np.asarray(tr.segment.p0)[:2],
                                       np.asarray(tr.segment.p1)[:2])
        scs = fit_staircases_safe(tracks, r.T_world_cam, sth)
        rows_out.append({"frame": k, "vo_ok": r.ok, "n_segments": len(er.segments),
                         "n_in_down_step_box": len(in_box),
                         "n_drop": sum(s.kind == "drop" for s in er.segments),
                         "track": drop_track if tr is not None else None,
                         "track_valid": bool(tr.valid) if tr is not None else False,
                         "distance_m": d, "staircases": scs})
    ds = [(r["frame"], r["distance_m"]) for r in rows_out if r["distance_m"] is not None]
    valid = [r for r in rows_out if r["track_valid"]]
    dec = None
    if len(ds) >= 3:
        f, dd = np.array(ds).T
        dec = float(np.polyfit(f, dd, 1)[0])
        rho = float(np.corrcoef(f, dd)[0, 1])
    n_box = sum(1 for r in rows_out if r["n_in_down_step_box"] > 0)
    print(f"surdis-21: frames with a drop / convex edge inside the annotated down-step box: "
          f"{n_box}/{len(rows_out)}")
    print(f"surdis-21 (assumed calibration {SURDIS_CAL}, depth = {K:.1f} / map): tracked "
          f"drop/nosing edge id {drop_track} on {len(ds)}/{len(rows_out)} frames, valid on "
          f"{len(valid)}")
    if ds:
        print("  distance (m) by frame: " + ", ".join(f"{a}:{b:.2f}" for a, b in ds[::4]))
    if dec is not None:
        print(f"  distance slope {dec * 30:.2f} m/s at 30 fps, correlation with frame {rho:.2f}")
    return {"calibration": SURDIS_CAL | {"K": K}, "track_id": drop_track, "frames": rows_out,
            "distance_slope_m_per_frame": dec}


def _voc_box(path: Path, name: str) -> tuple[float, float, float, float] | None:
    """The first PASCAL-VOC box of class ``name`` in ``path`` (xmin, ymin, xmax, ymax)."""
    import xml.etree.ElementTree as ET

    if not path.exists():
        return None
    for obj in ET.parse(path).getroot().iter("object"):
        if obj.findtext("name") == name:
            b = obj.find("bndbox")
            if b is None:
                return None
            return tuple(float(b.findtext(k, "nan")) for k in  # type: ignore[return-value]
                         ("xmin", "ymin", "xmax", "ymax"))
    return None


def fit_staircases_safe(tracks, T, th) -> list[dict]:
    from assistant.track.stair_model import fit_staircases

    return [{"direction": sc.direction, "n_steps": sc.n_steps, "riser_m": sc.riser_m,
             "first_step_distance_m": sc.first_step_distance_m}
            for sc in fit_staircases(tracks, T, th)]


def run_real() -> int:
    out = {"cityu": real_cityu(), "surdis": real_surdis()}
    p = REPO / "benchmarks" / "results" / "eval_tracking_real.json"
    p.write_text(json.dumps(out, indent=2, default=str))
    print(f"wrote {p}")
    return 0


# ------------------------------------------------------------------------------------------
# edge-level simulation (the tracking stages alone, fast)
# ------------------------------------------------------------------------------------------


def run_synthetic(args: argparse.Namespace) -> int:
    """Approach walks on the synthetic edges of ``tests/track/test_stair_model.py``: exact
    staircase edges seen through a pinhole camera (frustum and range clipping, occlusion of
    lower nosings on descending stairs, 10 % missed detections, depth-dependent noise), true
    poses with head sway. Measures the line map + stair model alone, without the renderer and
    the edge detector."""
    from tests.track.test_stair_model import CAM, camera_pose, make_stair, observe

    th = Thresholds()
    results = {}
    for k in range(args.walks):
        rng = np.random.default_rng(1000 + k)
        direction = "up" if k % 2 == 0 else "down"
        r = float(rng.uniform(0.13, 0.20))
        t = float(np.clip(0.63 - 2 * r + rng.normal(0, 0.03), 0.22, 0.40))
        n = int(rng.integers(3, 15))
        w = float(rng.uniform(0.9, 3.0))
        yaw = float(rng.uniform(-30, 30))
        y0 = float(rng.uniform(5.0, 10.0))
        # the flight turned by ``yaw`` about its first step, whose centre is y0 ahead
        a = np.radians(yaw)
        x_c = float(rng.uniform(-0.3, 0.3))
        edges = make_stair(n=n, riser=r, tread=t, width=w, y0=y0, direction=direction,
                           yaw_deg=yaw, x0=x_c - np.sin(a) * y0, y_off=y0 - np.cos(a) * y0)
        first = edges[0]
        nos = [e for e in edges if e.kind != "concave"]
        truth = {"scenario": f"approach-{direction}", "seed": k, "staircases": [{
            "id": 0, "direction": direction, "kind": "fixed", "n_steps": n, "riser_m": r,
            "tread_m": t, "width_m": w, "pitch_deg": float(np.degrees(np.arctan2(r, t))),
            "flight": 0, "nosings": [[e.p0.tolist(), e.p1.tolist()] for e in nos]}]}
        frames, segs = [], []
        speed, fps = float(rng.uniform(1.0, 1.3)), 15.0
        n_fr = int((y0 - 0.3) / speed * fps)
        for f in range(n_fr):
            y = f * speed / fps
            T = camera_pose(0.05 * np.sin(f * 0.4), z=1.75 + 0.02 * np.sin(f * 0.9),
                            pitch_deg=30 + 3 * np.sin(f * 0.37),
                            roll_deg=1.5 * np.sin(f * 0.29), yaw_deg=4 * np.sin(f * 0.21))
            T[1, 3] = y
            segs.append(observe(edges, T, rng, cam=CAM))
            a, b = first.p0, first.p1
            ab = (b - a)[:2]
            tt = np.clip((T[:2, 3] - a[:2]) @ ab / (ab @ ab), 0, 1)
            d = float(np.linalg.norm(T[:2, 3] - (a[:2] + tt * ab)))
            frames.append({"T_true": T.tolist(), "T_vo": T.tolist(), "dist": {"0": d},
                           "ahead": {"0": n}, "vo_ok": True})
        results[f"synthetic-{direction}-{k}"] = (truth, evaluate_walk(truth, frames, segs, th,
                                                                      "truth"))
    summary = summarize(results, "edge-level synthetic approach walks (true poses)")
    summary.pop("odometry", None)
    out = REPO / "benchmarks" / "results" / "eval_tracking_synthetic.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2, default=str))
    print(f"wrote {out}")
    return 0


def main() -> int:
    global CACHE
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("extract")
    e.add_argument("--set", choices=sorted(SETS), default="main")
    e.add_argument("--order", choices=["interleave", "given"], default="interleave")
    e.add_argument("--only", default="", help="comma-separated scenarios")
    e.add_argument("--force", action="store_true")
    e.add_argument("--walk", type=Path, nargs="*", default=[],
                   help="rendered walk directories to cache instead of --set (e.g. the mixed "
                        "walk: out/suite-full/sim/mixed-walk-s1)")
    v = sub.add_parser("evaluate")
    v.add_argument("--poses", choices=["vo", "truth"], default="vo")
    v.add_argument("--compare-filters", action="store_true")
    sub.add_parser("real")
    ca = sub.add_parser("causes", help="why the step count misses, per staircase")
    ck = sub.add_parser("check", help="which cached walks no longer match the simulator")
    sy = sub.add_parser("synthetic")
    sy.add_argument("--walks", type=int, default=40)
    for p in (e, v, ca, ck):
        p.add_argument("--cache", type=Path, default=None,
                       help=f"cache directory (default {CACHE.relative_to(REPO)})")
    for p in (v, ca):
        p.add_argument("--prefer", type=Path, default=None,
                       help="second cache whose walks replace the same walks of --cache (e.g. "
                            "out/track_eval_drops, re-extracted with drop heights)")
    args = ap.parse_args()
    if getattr(args, "cache", None) is not None:
        CACHE = args.cache.resolve()
    if args.cmd == "synthetic":
        return run_synthetic(args)
    if args.cmd == "extract":
        return run_extract(args)
    if args.cmd == "evaluate":
        return run_evaluate(args)
    if args.cmd == "causes":
        return run_causes(args)
    if args.cmd == "check":
        return run_check(args)
    return run_real()


if __name__ == "__main__":
    raise SystemExit(main())
