"""Speed of the escalator check (Munoz et al. 2016, Sec. 3.2): ``EscalatorTracker.update``.

Frames of simulated escalator walks (oakd-helmet rig, 640x400) go through the pipeline's image
stages once (``find_candidates`` + the shipped SVM); then every tracker under test gets the same
frames with ``update(gray, candidates, ts, gyro, roll_rad=, depth_m=, gravity_cam=)``, the
trackers interleaved frame by frame (A, B, then B, A on the next frame) so that the load of the
shared machine hits both alike. Per call: wall time (``perf_counter``) and the CPU time of the
calling thread (``thread_time``). Medians are over all calls and over the calls that tested at
least one region (the cost that matters when an escalator is in view); the overall median
depends on how many calls are busy ("busy" column), so compare it only between sides run on the
same frames (``bench_candidates.py``' escalator row times busy frames only).

The frames also go through the visual odometry first, as in the pipeline (which runs it before
the escalator check on the same gray image and depth): each tracker that takes ``odometry=``
gets that frame's ``OdometryResult`` (with ``ego_from_odometry`` it uses the odometry's motion
instead of fitting its own). **The odometry's cost is not in the tracker's row**: the pipeline
runs the odometry anyway, and ``bench_odometry.py`` times it (its CPU median on these frames
is printed beside, for reference); ``bench_pipeline.py`` shows the two stages together.

A last row times the tread-line region source alone
(``tread_lines.tread_regions``, the detector the tracker runs with ``tread_candidates`` on every
``tread_every``-th frame) on the same frames: its cost is part of those frames.

``--ab REV`` adds the tracker as it was at git revision REV as the A side: it and the detect
modules it runs (``detect/hough.py``, ``escalator.py``, ``edge_candidates.py``,
``tread_lines.py``; :data:`TRACKER_MODULES`) are loaded from git into private modules.

Target (issue 5): KLT update <= 5 ms per frame median.

Usage::

    .venv/bin/python benchmarks/bench_escalator.py [--ab 7e10caf [--override-a A.toml]] \
        [--frames 30] [--repeats 2] [--cache DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from eval_escalator import run_odometry  # noqa: E402

from assistant.detect.classifier import DEFAULT_MODEL_PATH, StairClassifier  # noqa: E402
from assistant.detect.hough import find_candidates  # noqa: E402
from assistant.detect.tread_lines import tread_regions  # noqa: E402
from assistant.pipeline import roll_from_gravity  # noqa: E402
from assistant.sensing.simulate import SimOptions, make_walk  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.track.escalator_tracker import EscalatorTracker  # noqa: E402

# the modules the tracker runs, in import order: at --ab REV each is loaded as it was at REV
# (a module REV does not have stays the working tree's)
TRACKER_MODULES = ("assistant/detect/hough.py", "assistant/detect/escalator.py",
                   "assistant/detect/edge_candidates.py", "assistant/detect/tread_lines.py",
                   "assistant/track/escalator_tracker.py")


def tracker_at(rev: str) -> type:
    """``EscalatorTracker`` as it was at git revision ``rev``: it and the detect modules it
    runs (:data:`TRACKER_MODULES`: the Hough line grouping, the escalator measurements, the
    edge and tread-line region sources) loaded from git into private modules."""
    loaded: list[tuple[str, str]] = []  # (import path, private module name)
    mod = None
    for path in TRACKER_MODULES:
        got = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
                             capture_output=True, text=True)
        if got.returncode != 0:
            continue  # not at rev: the working tree's module
        src = got.stdout
        for dotted, private in loaded:
            src = src.replace(f"from {dotted} import", f"from {private} import")
        dotted = path[:-3].replace("/", ".")
        name = "_bench_old_" + Path(path).stem
        spec = importlib.util.spec_from_loader(name, loader=None)
        assert spec is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)  # noqa: S102 - our own code
        loaded.append((dotted, name))
    if mod is None or loaded[-1][0] != "assistant.track.escalator_tracker":
        raise SystemExit(f"--ab {rev}: assistant/track/escalator_tracker.py is not in that "
                         "revision")
    return mod.EscalatorTracker


# the timed windows (scenario, seed, window kind), as eval_escalator.py names them
WINDOWS = (("escalator-up", 4, "walking"), ("escalator-up", 1, "standing"),
           ("escalator-down", 2, "walking"), ("approach-up", 1, "walking"))


def cached_items(path: Path, frames: int, cam, th_candidates, clf: StairClassifier) -> list:
    """The first ``frames`` frames of a window rendered by ``eval_escalator.py --cache`` (NPZ
    at ``path``), each as the tracker's ``update`` arguments with the pipeline's candidates
    (``find_candidates`` with the gravity's roll, labelled by ``clf``): (gray, candidates,
    timestamp_ns, gyro_cam, roll_rad, depth_m, gravity_cam)."""
    z = np.load(path)
    z = {k: z[k] for k in ("gray", "depth", "gravity", "ts", "gyro")}
    items = []
    for k in range(min(frames, len(z["ts"]))):
        depth, grav = z["depth"][k].astype(np.float32), z["gravity"][k]
        roll = roll_from_gravity(grav)
        cs = [clf.classify(c, cam, grav) for c in
              find_candidates(z["gray"][k], depth, cam, th_candidates, roll_rad=roll)]
        items.append((z["gray"][k], cs, int(z["ts"][k]), z["gyro"][k], roll, depth, grav))
    return items


def cached_windows(cache: Path, frames: int, cam, th_candidates, clf: StairClassifier
                   ) -> list[list]:
    """:func:`cached_items` of every window of :data:`WINDOWS` rendered in ``cache``
    (``eval_escalator.py --cache DIR``); FileNotFoundError naming the first one missing and how
    to render it."""
    seqs = []
    for scen, seed, kind in WINDOWS:
        path = cache / f"seq_{scen}_{seed}_{kind}.npz"
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing; render it with "
                                    f"benchmarks/eval_escalator.py --render-only --cache {cache}")
        seqs.append(cached_items(path, frames, cam, th_candidates, clf))
    return seqs


def sequence(scenario: str, seed: int, n: int, standing: bool) -> list:
    """``n`` frames of a walk from the first frame with a staircase in range (walking) or the
    first such frame where the walker stands still (standing)."""
    w = make_walk(scenario, seed, options=SimOptions(render_right=False, render_rgb=False))
    truths = w.truths()
    inview = [k for k, t in enumerate(truths) if t.label != "none"]
    k0 = inview[0]
    if standing:
        pos = np.array([w.pose(k)[:3, 3] for k in range(w.n_frames)])
        speed = np.r_[0, np.linalg.norm(np.diff(pos, axis=0), axis=1)] * w.options.fps
        k0 = next(k for k in inview if speed[k] < 0.1 and k + n < w.n_frames)
    return [w.frame(k) for k in range(k0, min(k0 + n, w.n_frames))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ab", default=None, help="git revision of the A side (baseline)")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "escalator_speed.json")
    ap.add_argument("--cache", type=Path, default=None,
                    help="read the windows rendered by eval_escalator.py --cache DIR instead of "
                         "rendering them (the same windows; depth stored as float16)")
    ap.add_argument("--override-a", type=Path, action="append", default=None,
                    help="settings override TOML for the A side only (e.g. the session-start "
                         "values of thresholds whose defaults changed since REV)")
    ap.add_argument("--override-b", type=Path, action="append", default=None,
                    help="settings override TOML for the working tree's side")
    args = ap.parse_args()
    st = load_settings(overrides=args.override_b)
    th_of: dict[str, object] = {}
    cam, th = st.rig.camera, st.thresholds
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)
    sides: dict[str, type] = {}
    if args.ab:
        sides[f"A {args.ab}"] = tracker_at(args.ab)
        if args.override_a or args.override_b:
            # A's own overrides, or none: --override-b is the working tree's side only
            th_of[f"A {args.ab}"] = load_settings(overrides=args.override_a).thresholds.escalator
    sides["B working tree"] = EscalatorTracker
    frames = []
    for scen, seed, kind in WINDOWS:
        standing = kind == "standing"
        hit = None if args.cache is None else args.cache / f"seq_{scen}_{seed}_{kind}.npz"
        if hit is not None and hit.exists():
            frames.append((f"{scen}-{seed}-{kind}",
                           cached_items(hit, args.frames, cam, th.candidates, clf)))
            continue
        seq = sequence(scen, seed, args.frames, standing)
        items = []
        for fb, ft in seq:
            roll = roll_from_gravity(ft.gravity_cam)
            cs = [clf.classify(c, cam, ft.gravity_cam)
                  for c in find_candidates(fb.left, fb.depth_m, cam, th.candidates, roll_rad=roll)]
            gyro = (np.asarray([s.gyro_radps for s in fb.imu]) @ st.rig.R_cam_imu.T
                    if fb.imu else None)
            items.append((fb.left, cs, fb.timestamp_ns, gyro, roll, fb.depth_m, ft.gravity_cam))
        frames.append((f"{scen}-{seed}-{'standing' if standing else 'walking'}", items))
    # the pipeline's odometry on every window (run ahead: it does not depend on the tracker),
    # timed apart: the pipeline runs it anyway (bench_odometry.py's row)
    odo_of: dict[str, list] = {}
    odo_cpu: list[float] = []
    for name, items in frames:
        odo_of[name], cpu_w = run_odometry(
            ((gray, depth, ts, gyro, grav) for gray, _cs, ts, gyro, _roll, depth, grav in items),
            cam, th.odometry)
        odo_cpu.extend(cpu_w[1:])  # the first frame only starts the odometry
    takes_odometry = {k: "odometry" in inspect.signature(cls.update).parameters
                      for k, cls in sides.items()}
    ego_sources: dict[str, dict[str, int]] = {k: {} for k in sides}
    wall: dict[str, list[float]] = {k: [] for k in sides}
    cpu: dict[str, list[float]] = {k: [] for k in sides}
    busy: dict[str, list[bool]] = {k: [] for k in sides}
    names = list(sides)
    # a tracker from before the gravity argument existed rejects it
    takes_gravity = {k: "gravity_cam" in inspect.signature(cls.update).parameters
                     for k, cls in sides.items()}
    for _rep in range(args.repeats):
        for name, items in frames:
            trackers = {k: cls(th_of.get(k, th.escalator), cam, st.rig.fps)
                        for k, cls in sides.items()}
            for i, (gray, cs, ts, gyro, roll, depth, grav) in enumerate(items):
                order = names if i % 2 == 0 else names[::-1]
                for k in order:
                    extra: dict = {"gravity_cam": grav} if takes_gravity[k] else {}
                    if takes_odometry[k]:
                        extra["odometry"] = odo_of[name][i]
                    t0, c0 = time.perf_counter(), time.thread_time()
                    states = trackers[k].update(gray, cs, ts, gyro, roll_rad=roll, depth_m=depth,
                                                **extra)
                    if i > 0:
                        wall[k].append((time.perf_counter() - t0) * 1e3)
                        cpu[k].append((time.thread_time() - c0) * 1e3)
                        busy[k].append(any(s.n_pairs > 0 for s in states))
            for k, tr in trackers.items():
                for src, n in getattr(tr, "ego_sources", {}).items():
                    ego_sources[k][src] = ego_sources[k].get(src, 0) + n
    # the tread-line source alone, on the same frames (interleaved with nothing: its own row)
    tread_wall: list[float] = []
    tread_cpu: list[float] = []
    for _rep in range(args.repeats):
        for _name, items in frames:
            for gray, _cs, _ts, _gyro, roll, depth, _grav in items:
                t0, c0 = time.perf_counter(), time.thread_time()
                tread_regions(gray, depth, cam, th.candidates, th.escalator, roll_rad=roll)
                tread_wall.append((time.perf_counter() - t0) * 1e3)
                tread_cpu.append((time.thread_time() - c0) * 1e3)
    res: dict = {"image": f"{cam.width}x{cam.height}", "target_median_ms": 5.0,
                 "sequences": [n for n, _ in frames], "load_average": list(os.getloadavg()),
                 "cpu_count": os.cpu_count(), "sides": {},
                 "override_a": [str(p) for p in args.override_a or []],
                 "override_b": [str(p) for p in args.override_b or []],
                 "odometry_excluded": "the odometry's cost is not in the tracker rows: the "
                                      "pipeline runs it anyway (bench_odometry.py times it)",
                 "odometry_cpu_median_ms": float(np.median(odo_cpu)) if odo_cpu else None,
                 "ego_sources": ego_sources}
    print(f"{'tracker':<22}{'wall med':>9}{'cpu med':>9}{'wall p90':>9}"
          f"{'busy wall':>10}{'busy cpu':>9}{'n':>5}{'busy':>5}")
    for k in names:
        w, c, b = np.asarray(wall[k]), np.asarray(cpu[k]), np.asarray(busy[k])
        r = {"wall_median_ms": float(np.median(w)), "cpu_median_ms": float(np.median(c)),
             "wall_p90_ms": float(np.percentile(w, 90)),
             "busy_wall_median_ms": float(np.median(w[b])) if b.any() else None,
             "busy_cpu_median_ms": float(np.median(c[b])) if b.any() else None,
             "n": int(w.size), "n_busy": int(b.sum())}
        res["sides"][k] = r
        print(f"{k:<22}{r['wall_median_ms']:>9.2f}{r['cpu_median_ms']:>9.2f}"
              f"{r['wall_p90_ms']:>9.2f}{r['busy_wall_median_ms'] or float('nan'):>10.2f}"
              f"{r['busy_cpu_median_ms'] or float('nan'):>9.2f}{r['n']:>5}{r['n_busy']:>5}")
    tw, tc = np.asarray(tread_wall), np.asarray(tread_cpu)
    res["tread_regions"] = {"wall_median_ms": float(np.median(tw)),
                            "cpu_median_ms": float(np.median(tc)),
                            "wall_p90_ms": float(np.percentile(tw, 90)), "n": int(tw.size),
                            "every_nth_frame": int(th.escalator.tread_every)}
    print(f"{'tread_regions (alone)':<22}{np.median(tw):>9.2f}{np.median(tc):>9.2f}"
          f"{np.percentile(tw, 90):>9.2f}{'':>10}{'':>9}{tw.size:>5}")
    print(f"odometry (not in the tracker rows: the pipeline runs it anyway, bench_odometry.py "
          f"times it): CPU median {res['odometry_cpu_median_ms'] or float('nan'):.2f} ms "
          "on these frames")
    for k in names:
        if ego_sources[k]:
            print(f"{k}: walker's motion from {ego_sources[k]}")
    print(f"load average {res['load_average']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
