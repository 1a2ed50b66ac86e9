"""Visual-odometry drift on simulated walks, without the edge detector (odometry + gravity only).

For every walk (by default the 39 walks of ``benchmarks/eval_tracking.py``, sets ``main`` and
``more``) the frames are rendered once (``assistant.sensing.simulate.make_walk``, OAK-D helmet
rig, stereo noise model) and fed to one :class:`assistant.track.odometry.VisualOdometry` per
gravity source, interleaved on the same frames (an A/B on identical input):

- ``imu``: :class:`assistant.sensing.gravity.ImuGravityFilter` on the frame's IMU samples only
  (what ``eval_tracking.py extract`` and, until the pipeline passes depth, the pipeline do);
- ``imu+floor``: the same filter also given the frame's depth (the floor-plane term);
- ``truth``: the simulator's true gravity (the floor of what better gravity can give).

Each odometry starts at the true first pose, like ``eval_tracking.py``. Drift is measured as
there: the final translation error over the distance walked (percent), and the final heading
error per 10 m walked. Also the gravity error of the two filters (median, p95 over frames after
the first second) and their CPU time per update.

Targets (issue 6): translation error <= 2 % of the distance walked, heading <= 1 deg per 10 m.

``--sources`` runs a subset of the three; ``--baseline REV`` adds ``imu+floor@base``, the
odometry of commit ``REV`` on the ``imu+floor`` gravity (an A/B on the same frames).
``--frame-cache DIR`` keeps every rendered walk in ``DIR/<walk>.npz`` (gray, depth, IMU, true
pose and gravity; about 0.3 MB per frame) and replays it from there on the next run: the
renderer takes ~175 ms a frame, the odometry and gravity ~15 ms, so iterations on the odometry
run ten times faster on identical frames. The figures do not change (same arrays, bit for bit).

Usage::

    nice -n 15 .venv/bin/python benchmarks/eval_vo.py [--walks approach-up:1 crossing:1 ...]
        [--sources imu+floor truth] [--baseline f9fd898~1]
        [--out benchmarks/results/eval_vo.json] [--poses-dir out/vo/poses]
        [--frame-cache out/vo/frames]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.sensing.gravity import ImuGravityFilter, angle_deg  # noqa: E402
from assistant.sensing.simulate import make_walk  # noqa: E402
from assistant.settings import Thresholds, load_rig  # noqa: E402
from assistant.track.odometry import VisualOdometry, rotation_angle_deg  # noqa: E402
from assistant.types import ImuSample, Rig  # noqa: E402
from benchmarks.bench_odometry import load_baseline  # noqa: E402

POSITIVE = ("approach-up", "approach-down", "climb-up", "descend", "two-flights-landing")
NEGATIVE = ("corridor", "shelving", "tiles", "crossing", "ramp", "ladder", "benches",
            "furniture")
# the 39 walks of eval_tracking.py (its sets "main" and "more")
WALKS = ([("approach-up", k) for k in range(1, 13)] + [("approach-down", k) for k in range(1, 13)]
         + [(s, 1) for s in NEGATIVE] + [(s, k) for k in (1, 2) for s in
                                         ("climb-up", "descend", "two-flights-landing")]
         + [("kerb", 1)])
SOURCES = ("imu", "imu+floor", "truth")
BASE = "imu+floor@base"  # the baseline odometry of --baseline on the imu+floor gravity


def heading_deg(R: np.ndarray) -> float:
    """Heading of the optical axis in the world x-y plane (degrees, as eval_tracking.py)."""
    return float(np.degrees(np.arctan2(R[0, 2], R[1, 2])))


def yaw_err_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """The attitude error's rotation about world z (degrees): ``log(R_est R_true^T)_z``.

    Unlike :func:`heading_deg` of the optical axis, this has no share of the tilt (roll and
    pitch) error: with the optical axis ``b`` below the horizon, a tilt error ``e`` about the
    horizontal viewing direction turns the axis's azimuth by ``e tan(b)`` (the camera looking
    down at the foot of a flight, ``b`` = 30-50 deg). Reported beside the heading, not instead.
    """
    E = np.asarray(R_est, float) @ np.asarray(R_true, float).T
    c = np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0)
    ang = float(np.arccos(c))
    if ang < 1e-12:
        return 0.0
    axis = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / (2 * np.sin(ang))
    return float(np.degrees(ang * axis[2]))


def _render(scenario: str, seed: int, rig: Rig) -> dict[str, np.ndarray]:
    """Render a walk into arrays (the frames ``run_walk`` uses), for :func:`walk_frames`."""
    walk = make_walk(scenario, seed, rig=rig)
    cols: dict[str, list] = {k: [] for k in ("left", "depth", "ts", "T_true", "g_true",
                                             "imu_count", "imu_ts", "imu_acc", "imu_gyro")}
    for k in range(walk.n_frames):
        fb, ft = walk.frame(k)
        cols["left"].append(fb.left)
        cols["depth"].append(fb.depth_m)
        cols["ts"].append(fb.timestamp_ns)
        cols["T_true"].append(ft.pose_world_cam)
        cols["g_true"].append(ft.gravity_cam)
        cols["imu_count"].append(len(fb.imu))
        cols["imu_ts"].extend(s.timestamp_ns for s in fb.imu)
        cols["imu_acc"].extend(s.accel_mps2 for s in fb.imu)
        cols["imu_gyro"].extend(s.gyro_radps for s in fb.imu)
    out = {k: np.asarray(v) for k, v in cols.items()}
    out["imu_ts"] = out["imu_ts"].astype(np.int64).reshape(-1)
    out["imu_acc"] = out["imu_acc"].astype(np.float64).reshape(-1, 3)
    out["imu_gyro"] = out["imu_gyro"].astype(np.float64).reshape(-1, 3)
    out["frame_ns0"] = np.asarray(int(walk.frame_ns[0]))
    return out


def walk_frames(scenario: str, seed: int, rig: Rig, cache_dir: Path | None = None
                ) -> tuple[int, list[tuple[types.SimpleNamespace, types.SimpleNamespace]]]:
    """The frames of a walk as ``(frame_ns0, [(frame, truth), ...])``.

    ``frame`` has ``left`` (H, W) uint8, ``depth_m`` (H, W) float32 metres, ``timestamp_ns`` and
    ``imu`` (tuple of :class:`ImuSample`); ``truth`` has ``pose_world_cam`` (4, 4) and
    ``gravity_cam`` (3,). Rendered by the simulator, or read from ``cache_dir/<walk>.npz``
    (written on the first render when ``cache_dir`` is given)."""
    path = None if cache_dir is None else cache_dir / f"{scenario}-{seed}.npz"
    if path is not None and path.exists():
        with np.load(path) as z:
            a = {k: z[k] for k in z.files}
    else:
        a = _render(scenario, seed, rig)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **a)
            tmp.replace(path)
    ends = np.cumsum(a["imu_count"])
    frames = []
    for k in range(len(a["ts"])):
        i0, i1 = int(ends[k] - a["imu_count"][k]), int(ends[k])
        imu = tuple(ImuSample(int(a["imu_ts"][i]), tuple(float(x) for x in a["imu_acc"][i]),
                              tuple(float(x) for x in a["imu_gyro"][i]))  # type: ignore[arg-type]
                    for i in range(i0, i1))
        frames.append((types.SimpleNamespace(left=a["left"][k], depth_m=a["depth"][k],
                                             timestamp_ns=int(a["ts"][k]), imu=imu),
                       types.SimpleNamespace(pose_world_cam=a["T_true"][k],
                                             gravity_cam=a["g_true"][k])))
    return int(a["frame_ns0"]), frames


def run_walk(scenario: str, seed: int, poses_dir: Path | None = None,
             sources: tuple[str, ...] = SOURCES, baseline: types.ModuleType | None = None,
             frame_cache: Path | None = None, use_quality: bool = True) -> dict:
    """Render one walk and run the odometry once per gravity source; return its figures.

    With ``poses_dir`` the per-frame poses of every source are written to
    ``poses_dir/<scenario>-<seed>.npz`` (arrays ``T_<source>`` (N, 4, 4), ``T_true``,
    ``ok_<source>``), e.g. to replay a tracking cache with other odometry poses.

    With ``baseline`` (an odometry module, e.g. of an older commit) one more source,
    ``imu+floor@base``, runs that module's odometry on the ``imu+floor`` gravity: an A/B of
    two odometries on identical frames. ``frame_cache``: see :func:`walk_frames`.

    The odometry gets each filter's ``GravityEstimate.quality`` (as the pipeline passes it;
    ``use_quality=False``: not passed, every estimate weighted alike as before session 6)."""
    rig = load_rig("oakd-helmet")
    th = Thresholds()
    cam = rig.camera
    frame_ns0, frames = walk_frames(scenario, seed, rig, frame_cache)
    n_frames = len(frames)
    filters = {"imu": ImuGravityFilter(rig.R_cam_imu, th.gravity),
               "imu+floor": ImuGravityFilter(rig.R_cam_imu, th.gravity, camera=cam)}
    filters = {k: v for k, v in filters.items() if k in sources}
    vos: dict[str, VisualOdometry] = {}
    g_err: dict[str, list[float]] = {k: [] for k in filters}
    cpu_ms: dict[str, list[float]] = {k: [] for k in filters}
    floor_used = 0
    ok = {k: 0 for k in sources}
    T_true: list[np.ndarray] = []
    T_last: dict[str, np.ndarray] = {}
    T_all: dict[str, list[np.ndarray]] = {k: [] for k in sources}
    ok_all: dict[str, list[bool]] = {k: [] for k in sources}
    for fb, ft in frames:
        T_true.append(ft.pose_world_cam)
        grav = {"truth": ft.gravity_cam}
        qual: dict[str, float | None] = {"truth": None}
        for name, f in filters.items():
            c0 = time.thread_time()
            est = f.update(fb.imu, fb.depth_m) if name == "imu+floor" else f.update(fb.imu)
            cpu_ms[name].append((time.thread_time() - c0) * 1e3)
            grav[name] = est.gravity_cam if est is not None else ft.gravity_cam
            qual[name] = est.quality if est is not None and use_quality else None
            if est is not None and fb.timestamp_ns - frame_ns0 >= 1_000_000_000:
                g_err[name].append(angle_deg(est.gravity_cam, ft.gravity_cam))
        if "imu+floor" in filters:
            floor_used += int(filters["imu+floor"].floor_used)
        for name in sources:
            if name not in vos:
                if name == BASE:
                    assert baseline is not None
                    old_th = types.SimpleNamespace(**({"gravity_gain": 0.01}
                                                      | dataclasses.asdict(th.odometry)))
                    vos[name] = baseline.VisualOdometry(cam, old_th,
                                                        initial_T_world_cam=ft.pose_world_cam)
                else:
                    vos[name] = VisualOdometry(cam, th.odometry,
                                               initial_T_world_cam=ft.pose_world_cam)
            gsrc = "imu+floor" if name == BASE else name
            extra = {} if name == BASE else {"gravity_quality": qual[gsrc]}
            r = vos[name].update(fb.left, fb.depth_m, fb.timestamp_ns, imu=fb.imu,
                                 gravity_cam=grav[gsrc], R_cam_imu=rig.R_cam_imu, **extra)
            ok[name] += int(r.ok)
            T_last[name] = r.T_world_cam
            T_all[name].append(r.T_world_cam)
            ok_all[name].append(bool(r.ok))
    if poses_dir is not None:
        poses_dir.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(poses_dir / f"{scenario}-{seed}.npz", T_true=np.asarray(T_true),
                            **{f"T_{n}": np.asarray(T_all[n]) for n in sources},
                            **{f"ok_{n}": np.asarray(ok_all[n]) for n in sources})
    walked = float(sum(np.linalg.norm(T_true[i + 1][:3, 3] - T_true[i][:3, 3])
                       for i in range(len(T_true) - 1)))
    out: dict = {"scenario": scenario, "seed": seed, "frames": n_frames,
                 "walked_m": walked, "floor_used_share": floor_used / n_frames}
    Tt = T_true[-1]
    for name in sources:
        Tv = T_last[name]
        t_err = float(np.linalg.norm(Tv[:3, 3] - Tt[:3, 3]))
        h_err = (heading_deg(Tv[:3, :3]) - heading_deg(Tt[:3, :3]) + 180.0) % 360.0 - 180.0
        out[name] = {"t_err_m": t_err, "t_err_pct": 100.0 * t_err / max(walked, 1e-9),
                     "t_err_xyz_m": (Tv[:3, 3] - Tt[:3, 3]).tolist(),
                     "heading_err_deg": h_err,
                     "heading_deg_per_10m": abs(h_err) / max(walked, 1e-9) * 10.0,
                     "yaw_err_deg": yaw_err_deg(Tv[:3, :3], Tt[:3, :3]),
                     "yaw_deg_per_10m": abs(yaw_err_deg(Tv[:3, :3], Tt[:3, :3]))
                     / max(walked, 1e-9) * 10.0,
                     "rot_err_deg": rotation_angle_deg(Tv[:3, :3].T @ Tt[:3, :3]),
                     "ok_share": ok[name] / n_frames}
    for name in filters:
        e = np.asarray(g_err[name])
        out[name]["gravity_median_deg"] = float(np.median(e)) if e.size else float("nan")
        out[name]["gravity_p95_deg"] = float(np.percentile(e, 95)) if e.size else float("nan")
        out[name]["gravity_cpu_ms_median"] = float(np.median(cpu_ms[name]))
        out[name]["gravity_errors_deg"] = e.tolist()
    return out


def summarize(rows: list[dict]) -> dict:
    s: dict = {"walks": len(rows)}
    for name in [n for n in (*SOURCES, BASE) if rows and n in rows[0]]:
        t = np.array([r[name]["t_err_pct"] for r in rows])
        h = np.array([r[name]["heading_deg_per_10m"] for r in rows])
        s[name] = {"t_err_pct_mean": float(t.mean()), "t_err_pct_max": float(t.max()),
                   "t_err_pct_median": float(np.median(t)),
                   "walks_over_2pct": int((t > 2.0).sum()),
                   "heading_deg_per_10m_mean": float(h.mean()),
                   "heading_deg_per_10m_max": float(h.max()),
                   "walks_over_1deg_per_10m": int((h > 1.0).sum())}
        if "yaw_deg_per_10m" in rows[0][name]:
            y = np.array([r[name]["yaw_deg_per_10m"] for r in rows])
            s[name] |= {"yaw_deg_per_10m_mean": float(y.mean()),
                        "yaw_deg_per_10m_max": float(y.max())}
        if name in ("imu", "imu+floor"):
            e = np.concatenate([r[name]["gravity_errors_deg"] for r in rows])
            s[name]["gravity_median_deg"] = float(np.median(e))
            s[name]["gravity_p95_deg"] = float(np.percentile(e, 95))
            s[name]["gravity_cpu_ms_median"] = float(np.median(
                [r[name]["gravity_cpu_ms_median"] for r in rows]))
    return s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--walks", nargs="+", default=None,
                    help="scenario:seed pairs (default: the 39 walks of eval_tracking.py)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "eval_vo.json")
    ap.add_argument("--sources", nargs="+", choices=SOURCES, default=list(SOURCES),
                    help="gravity sources to run (default: all three)")
    ap.add_argument("--baseline", default=None,
                    help="git revision whose odometry also runs on the imu+floor gravity "
                         "(source imu+floor@base; needs imu+floor in --sources)")
    ap.add_argument("--poses-dir", type=Path, default=None,
                    help="write every walk's per-frame poses here (npz per walk)")
    ap.add_argument("--frame-cache", type=Path, default=None,
                    help="keep rendered walks here (npz per walk) and replay them on later runs")
    ap.add_argument("--ignore-quality", action="store_true",
                    help="do not pass the gravity estimate's quality to the odometry")
    args = ap.parse_args(argv)
    walks = WALKS if args.walks is None else [
        (w.split(":")[0], int(w.split(":")[1])) for w in args.walks]
    sources = tuple(n for n in SOURCES if n in args.sources)
    baseline = None
    if args.baseline:
        if "imu+floor" not in sources:
            ap.error("--baseline needs imu+floor in --sources")
        baseline = load_baseline(args.baseline)
        sources = (*sources, BASE)
    rows: list[dict] = []
    hdr = " ".join(f"{n + ' %':>10s} {'deg/10m':>7s}" for n in sources)
    print(f"{'walk':24s} {'frames':>6s} {'walked':>6s} {hdr} {'g median':>9s}")
    for sc, seed in walks:
        r = run_walk(sc, seed, args.poses_dir, sources, baseline, args.frame_cache,
                     not args.ignore_quality)
        rows.append(r)
        cols = " ".join(f"{r[n]['t_err_pct']:10.2f} {r[n]['heading_deg_per_10m']:7.2f}"
                        for n in sources)
        gm = "/".join(f"{r[n]['gravity_median_deg']:.2f}" for n in ("imu", "imu+floor")
                      if n in sources)
        print(f"{sc + '-' + str(seed):24s} {r['frames']:6d} {r['walked_m']:6.1f} {cols} {gm:>9s}",
              flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        slim = [{k: ({kk: vv for kk, vv in v.items() if kk != "gravity_errors_deg"}
                     if isinstance(v, dict) else v) for k, v in row.items()} for row in rows]
        args.out.write_text(json.dumps({
            "command": "benchmarks/eval_vo.py " + " ".join(argv or sys.argv[1:]),
            "summary": summarize(rows), "walks": slim}, indent=1))
    s = summarize(rows)
    for name in sources:
        m = s[name]
        extra = (f", gravity median {m['gravity_median_deg']:.2f} p95 {m['gravity_p95_deg']:.2f}"
                 f" deg, {m['gravity_cpu_ms_median']:.2f} ms CPU/update"
                 if name in ("imu", "imu+floor") else "")
        print(f"{name:10s}: translation {m['t_err_pct_mean']:.2f} % mean, "
              f"{m['t_err_pct_median']:.2f} median, {m['t_err_pct_max']:.2f} max, "
              f"{m['walks_over_2pct']} walks > 2 %; heading {m['heading_deg_per_10m_mean']:.2f} "
              f"deg/10 m mean, {m['heading_deg_per_10m_max']:.2f} max{extra}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
