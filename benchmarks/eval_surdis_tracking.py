"""SurDis-21 (issue 6): the down-step held by the project's line map, with visual odometry poses.

The requirement: "on surdis-21 a down-step is tracked over the sequence and its distance
decreases as the walker approaches (state the calibration you assumed)". Session 4 showed it
with a frame-to-frame follower of the parallax detector's distances; without odometry the line
map (which holds tracks in a fixed world frame) broke the edge into several tracks. Here every
frame goes through the stages a walk goes through:

1. **Depth**: the sequence imported by :func:`assistant.sensing.importers.surdis.import_surdis`
   (the dataset's own block-matching maps scaled to disparity on the ground plane, then
   ``depth = f B / d``) into a temporary walk and read back with
   :class:`assistant.sensing.walk.WalkReader`.
2. **Drop edges and gravity**: :func:`assistant.detect.ground_parallax.detect_parallax_drops` on
   the raw pair (the pair's vertical alignment measured on the sequence itself,
   :func:`~assistant.sensing.importers.surdis.measure_pair_alignment`); its ground plane gives
   the gravity direction (the plane's normal) of each frame, as the ground-plane fallback of
   Harms et al. 2015 would without an IMU (the sequence has none).
3. **Odometry**: :class:`assistant.track.odometry.VisualOdometry` on the left image and the
   imported depth, no gyro, the ground normal as the gravity measurement; the first pose is
   gravity aligned at the measured camera height (z up, origin on the ground).
4. **Line map**: :class:`assistant.track.line_map.LineMap` (the project's thresholds of the
   ``surdis-assumed`` profile) fed with the frame's drop segments and the odometry pose.

Measured: the line-map track that holds the annotated down-step (the in-box drop of each frame
is associated to the track whose line it lies on, within ``associate_max_m``), the frames over
which that one track holds it (and the longest run without a break of more than T_p frames),
the horizontal distance from the camera to the track's line in the world frame per frame, and
its Spearman rank correlation with the frame index (strongly negative = the distance
decreases as the walker approaches). The distance the parallax detector measures in the frame
itself is printed beside it. A second run with the ground-plane pose of each frame (no
odometry, the session-4 baseline) is reported for comparison (``--no-baseline`` skips it).

Assumed calibration (SurDis publishes none): the ``surdis-assumed`` rig, f = 350 px, principal
point at the image centre (375.5, 239.5), baseline 0.03 m (the DUO MLX's published baseline).
None of surdis-21 is held out: it is the only such sequence.

Usage::

    nice -n 5 .venv/bin/python benchmarks/eval_surdis_tracking.py [--data ../shared/data/surdis-21]
        [--out benchmarks/results/eval_surdis_tracking.json] [--no-baseline]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from assistant.detect.ground_parallax import detect_parallax_drops, mount_plane  # noqa: E402
from assistant.sensing.importers.surdis import (  # noqa: E402
    import_surdis,
    measure_pair_alignment,
    read_gray_pair,
    read_voc,
)
from assistant.sensing.walk import WalkReader  # noqa: E402
from assistant.settings import Settings, load_settings  # noqa: E402
from assistant.track.line_map import LineMap, LineTrack, line_distance_m  # noqa: E402
from assistant.track.odometry import VisualOdometry, world_from_gravity  # noqa: E402

SURDIS = ROOT.parent / "shared" / "data" / "surdis-21"


def pose_from_plane(n_cam: np.ndarray, h_m: float) -> np.ndarray:
    """``T_world_cam`` with world z up (``-n``), heading +y, the camera ``h_m`` above the origin."""
    T = world_from_gravity(np.asarray(n_cam, dtype=np.float64))
    T[:3, 3] = (0.0, 0.0, h_m)
    return T


def horizontal_distance_m(track: LineTrack, T_world_cam: np.ndarray) -> float:
    """Horizontal distance (world x-y) from the camera centre to the track's line, metres."""
    s = track.segment
    p0, p1 = np.asarray(s.p0, float)[:2], np.asarray(s.p1, float)[:2]
    c = np.asarray(T_world_cam, float)[:2, 3]
    d = p1 - p0
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return float(np.linalg.norm(c - p0))
    return float(abs((c[0] - p0[0]) * d[1] - (c[1] - p0[1]) * d[0]) / n)


def _in_box(q: object, box: object) -> bool:
    mu = 0.5 * (q.uv0[0] + q.uv1[0])  # type: ignore[attr-defined]
    mv = 0.5 * (q.uv0[1] + q.uv1[1])  # type: ignore[attr-defined]
    return (box.u_min <= mu <= box.u_max  # type: ignore[attr-defined]
            and box.v_min <= mv <= box.v_max)  # type: ignore[attr-defined]


def detect_sequence(data: Path, settings: Settings) -> list[dict]:
    """The parallax detector on every frame: drops, the in-box one, the ground plane."""
    cam = settings.rig.camera
    rig = settings.rig
    from assistant.sensing.importers.surdis import frame_numbers

    nums = frame_numbers(data)
    al = measure_pair_alignment(data, cam, nums)
    prior = mount_plane(cam, rig.mount.height_m, rig.mount.pitch_deg)
    out = []
    for i in nums:
        left, right = read_gray_pair(data, i)
        if left is None or right is None:
            raise FileNotFoundError(f"{data}: frame {i} unreadable (left/l_img_{i}.png or "
                                    f"right/r_img_{i}.png)")
        boxes = [b for b in read_voc(data / "annotations" / f"l_img_{i}.xml")
                 if b.label == "down_steps"]
        c0 = time.process_time()
        res = detect_parallax_drops(left, right, cam, al, prior)
        cpu = time.process_time() - c0
        inside = [q for q in res.drops if boxes and _in_box(q, boxes[0])]
        plane = res.plane.normal_and_height(cam) if res.plane is not None else None
        out.append({"frame": i, "drops": res.drops, "box": bool(boxes), "boxes": boxes,
                    "in_box": min(inside, key=lambda q: q.distance_m) if inside else None,
                    "plane": plane, "cpu_s": cpu})
    return out


def track_sequence(det: list[dict], settings: Settings, reader: WalkReader | None) -> dict:
    """Line map over the sequence, poses from the odometry (``reader`` given) or, without it,
    from each frame's ground plane (no odometry: the world moves with the walker)."""
    cam = settings.rig.camera
    th = settings.thresholds
    lm = LineMap(th.line_map, cam)
    vo = None
    rows = []
    vo_cpu = []
    n_bad = 0
    T = None
    for k, r in enumerate(det):
        g = r["plane"][0] if r["plane"] is not None else None
        if reader is not None:
            fb = reader.frame(k)
            if fb.left is None or fb.depth_m is None:
                raise ValueError(f"{reader.path if hasattr(reader, 'path') else 'walk'}: frame "
                                 f"{k} has no left image or depth")
            if vo is None:
                h = r["plane"][1] if r["plane"] is not None else settings.rig.mount.height_m
                T0 = pose_from_plane(g if g is not None else np.array([0.0, 1.0, 0.0]), h)
                vo = VisualOdometry(cam, th.odometry, initial_T_world_cam=T0)
            c0 = time.thread_time()
            res = vo.update(fb.left, fb.depth_m, fb.timestamp_ns, gravity_cam=g)
            vo_cpu.append(time.thread_time() - c0)
            n_bad += int(not res.ok)
            T = res.T_world_cam
        else:
            if r["plane"] is None:
                rows.append({"frame": r["frame"], "track": None})
                continue
            T = pose_from_plane(*r["plane"])
        tracks = lm.update([q.segment for q in r["drops"]], T, k)
        q = r["in_box"]
        tid, dist_track = None, None
        if q is not None:
            R, t = T[:3, :3], T[:3, 3]
            P = (R @ np.vstack([q.segment.p0, q.segment.p1]).T).T + t
            best = math.inf
            for tr in tracks:
                s = tr.segment
                d = s.p1 - s.p0
                dd = d / max(float(np.linalg.norm(d)), 1e-9)
                dist = float(np.max(line_distance_m(s.p0, dd, P)))
                if dist < best and dist <= th.line_map.associate_max_m:
                    best, tid = dist, tr.id
                    dist_track = horizontal_distance_m(tr, T)
        rows.append({"frame": r["frame"], "track": tid, "track_distance_m": dist_track,
                     "detector_distance_m": None if q is None else q.distance_m,
                     "camera_xyz_m": None if T is None else T[:3, 3].round(4).tolist()})
    return {"rows": rows, "vo_cpu_ms_median": (1e3 * float(np.median(vo_cpu)) if vo_cpu else None),
            "vo_unmeasured_frames": n_bad if reader is not None else None,
            "tracks_total": len(lm.tracks)}


def summarize(run: dict, t_p: int) -> dict:
    """The track that holds the down-step most often, its frames and distance trend."""
    from scipy.stats import spearmanr

    rows = run["rows"]
    ids = [r["track"] for r in rows if r.get("track") is not None]
    if not ids:
        return {"track_id": None, "frames": 0}
    main = max(set(ids), key=ids.count)
    held = [(k, r) for k, r in enumerate(rows) if r.get("track") == main]
    pos = [k for k, _ in held]
    # the longest run of the track with no gap longer than T_p frames (a track in view without
    # detections for T_p frames is erased by the line map)
    best, cur = 1, 1
    for a, b in zip(pos, pos[1:], strict=False):
        cur = cur + 1 if b - a <= t_p else 1
        best = max(best, cur)
    fr = [r["frame"] for _, r in held]
    dt = [r["track_distance_m"] for _, r in held]
    dd = [r["detector_distance_m"] for _, r in held]
    other = sorted({i for i in ids if i != main})
    return {"track_id": main, "frames": len(held), "first_frame": fr[0], "last_frame": fr[-1],
            "span_frames": pos[-1] - pos[0] + 1, "longest_run_frames": best,
            "in_box_frames_on_other_tracks": len(ids) - len(held), "other_track_ids": other,
            "track_distance_first_last_m": [dt[0], dt[-1]],
            "detector_distance_first_last_m": [dd[0], dd[-1]],
            "spearman_track_distance": float(spearmanr(fr, dt)[0]) if len(fr) > 2 else None,
            "spearman_detector_distance": float(spearmanr(fr, dd)[0]) if len(fr) > 2 else None,
            "per_frame": [{"frame": f, "track_distance_m": a, "detector_distance_m": b}
                          for f, a, b in zip(fr, dt, dd, strict=True)]}


def evaluate(data: Path, baseline: bool = True, work: Path | None = None,
             det: list[dict] | None = None, walk: Path | None = None) -> dict:
    """Run the whole measurement on a SurDis sequence folder; returns the JSON-able result.

    ``det`` is :func:`detect_sequence`'s output for ``data`` and ``walk`` a walk already imported
    from it by :func:`import_surdis`, when the caller has them (the tests share both between
    modules); otherwise both are made here, the walk in a temporary folder under ``work``."""
    settings = load_settings("surdis-assumed", user=None)
    cam = settings.rig.camera
    if det is None:
        det = detect_sequence(data, settings)
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        messages: list[str] = []
        if walk is None:
            walk = Path(tmp) / "surdis-walk"
            messages = list(import_surdis(data, walk).messages)
        reader = WalkReader(walk, streams=("depth", "left"))
        if len(reader) != len(det):
            raise ValueError(f"{walk}: {len(reader)} imported frames, {len(det)} pairs read")
        vo_run = track_sequence(det, settings, reader)
    t_p = settings.thresholds.line_map.t_p_frames
    out = {
        "assumed_calibration": {"rig": settings.rig.name, "fx_px": cam.fx, "fy_px": cam.fy,
                                "cx_px": cam.cx, "cy_px": cam.cy, "baseline_m": cam.baseline_m},
        "import_messages": messages,
        "frames": len(det), "boxed_frames": sum(r["box"] for r in det),
        "in_box_frames": sum(r["in_box"] is not None for r in det),
        "parallax_cpu_s_median": float(np.median([r["cpu_s"] for r in det])),
        "odometry": {"summary": summarize(vo_run, t_p),
                     "vo_cpu_ms_median": vo_run["vo_cpu_ms_median"],
                     "vo_unmeasured_frames": vo_run["vo_unmeasured_frames"],
                     "tracks_total": vo_run["tracks_total"],
                     "camera_path_m": [r.get("camera_xyz_m") for r in vo_run["rows"]]},
    }
    if baseline:
        b = track_sequence(det, settings, None)
        out["ground_plane_pose"] = {"summary": summarize(b, t_p), "tracks_total": b["tracks_total"]}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=SURDIS)
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "eval_surdis_tracking.json")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the run with ground-plane poses (no odometry)")
    args = ap.parse_args(argv)
    if not (args.data / "left").is_dir():
        print(f"{args.data}: no SurDis sequence there (left/, right/, maps.npz); see "
              "../shared/data/README.md", file=sys.stderr)
        return 2
    res = evaluate(args.data, not args.no_baseline, ROOT / "out")
    c = res["assumed_calibration"]
    print(f"surdis-21, assumed calibration: f = {c['fx_px']:.0f} px, principal point "
          f"({c['cx_px']:.1f}, {c['cy_px']:.1f}), baseline {c['baseline_m']} m")
    print(f"frames {res['frames']}, with a down_steps box {res['boxed_frames']}, in-box drop "
          f"found {res['in_box_frames']}")
    for name in ("odometry", "ground_plane_pose"):
        if name not in res:
            continue
        s = res[name]["summary"]
        if s.get("track_id") is None:
            print(f"{name:18s}: no track holds the down-step")
            continue
        print(f"{name:18s}: track {s['track_id']} holds the down-step on {s['frames']} frames "
              f"(frames {s['first_frame']}-{s['last_frame']}, longest run "
              f"{s['longest_run_frames']},"
              f" {s['in_box_frames_on_other_tracks']} in-box frames on {len(s['other_track_ids'])}"
              f" other tracks); track distance {s['track_distance_first_last_m'][0]:.2f} -> "
              f"{s['track_distance_first_last_m'][1]:.2f} m, Spearman "
              f"{s['spearman_track_distance']:.2f} (detector's own distance "
              f"{s['detector_distance_first_last_m'][0]:.2f} -> "
              f"{s['detector_distance_first_last_m'][1]:.2f} m, Spearman "
              f"{s['spearman_detector_distance']:.2f}); {res[name]['tracks_total']} tracks")
    o = res["odometry"]
    print(f"odometry: {o['vo_unmeasured_frames']} of {res['frames']} frames not measured, "
          f"{o['vo_cpu_ms_median']:.1f} ms CPU median per update")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    res["command"] = "benchmarks/eval_surdis_tracking.py " + " ".join(argv or sys.argv[1:])
    args.out.write_text(json.dumps(res, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
