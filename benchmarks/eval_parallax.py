"""Ground-plane parallax drop detector (assistant/detect/ground_parallax.py): real and simulated.

Real data, surdis-21 (issues #4 and #6; assumed calibration: the surdis-assumed rig, f = 350 px,
principal point at the image centre, baseline 0.03 m; the pair's vertical alignment is measured on
the sequence itself):
- per frame: is a drop found inside the annotated ``down_steps`` box;
- the in-box drop followed from frame to frame (``follow_nearest`` of tests/detect/test_drops.py:
  the detection closest to the last distance, within 0.3 m, up to 2 frames missed) and, as a
  second, independent check, the project's line map (``assistant/track/line_map.py``) fed with
  the drops and a gravity-aligned pose per frame from the fitted ground plane (no odometry: the
  map's world frame moves with the walker, so a track follows the edge as it comes nearer);
  the distance (horizontal, camera foot -> edge line) per frame, its rank correlation with time.

Simulated data (oakd-helmet rig, rendered left / right pairs): positives ``kerb``,
``approach-down`` -- a frame counts when the truth's first step ahead is 1..5 m away and a drop
is found within 0.3 m of that distance; negatives ``tiles``, ``crossing``, ``ramp``,
``corridor`` -- frames with any drop (false drops).

Usage::

    .venv/bin/python benchmarks/eval_parallax.py [--surdis-only] [--seeds 0 1] [--stride 10]

Prints tables and writes ``benchmarks/results/eval_parallax.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from assistant.detect.ground_parallax import (  # noqa: E402
    PairAlignment,
    detect_parallax_drops,
    mount_plane,
)
from assistant.settings import load_rig, load_settings  # noqa: E402
from assistant.types import LineSegment3D  # noqa: E402

SURDIS = ROOT.parent / "shared" / "data" / "surdis-21"


def _pose_from_plane(n_cam: np.ndarray, h_m: float) -> np.ndarray:
    """T_world_cam with world z up (= -n), world y the camera's forward direction projected on
    the ground, the camera h_m above the world origin."""
    z_w = -np.asarray(n_cam, float)
    fwd = np.array([0.0, 0.0, 1.0]) - z_w[2] * z_w
    y_w = fwd / np.linalg.norm(fwd)
    x_w = np.cross(y_w, z_w)
    R_cw = np.vstack([x_w, y_w, z_w])  # rows: world axes in camera coordinates
    T = np.eye(4)
    T[:3, :3] = R_cw
    T[:3, 3] = (0.0, 0.0, h_m)
    return T


def surdis(step: int = 1) -> dict:
    from scipy.stats import spearmanr

    from assistant.sensing.importers.surdis import (
        frame_numbers,
        measure_pair_alignment,
        read_gray_pair,
        read_voc,
    )
    from assistant.track.line_map import LineMap, line_distance_m

    settings = load_settings("surdis-assumed", user=None)
    rig = settings.rig
    cam = rig.camera
    nums = frame_numbers(SURDIS)

    def pair(i: int) -> tuple[np.ndarray, np.ndarray]:
        left, right = read_gray_pair(SURDIS, i)
        assert left is not None and right is not None, f"surdis-21 frame {i} unreadable"
        return left, right

    al = measure_pair_alignment(SURDIS, cam, nums)
    prior = mount_plane(cam, rig.mount.height_m, rig.mount.pitch_deg)
    lm = LineMap(settings.thresholds.line_map, cam)
    rows = []
    cpu = []
    for k, i in enumerate(nums[::step]):
        boxes = [b for b in read_voc(SURDIS / "annotations" / f"l_img_{i}.xml")
                 if b.label == "down_steps"]
        c0 = time.process_time()
        res = detect_parallax_drops(*pair(i), cam, al, prior)
        cpu.append(time.process_time() - c0)
        b = boxes[0] if boxes else None

        def inb(q: object, b: object = b) -> bool:
            if b is None:
                return True
            mu = 0.5 * (q.uv0[0] + q.uv1[0])  # type: ignore[attr-defined]
            mv = 0.5 * (q.uv0[1] + q.uv1[1])  # type: ignore[attr-defined]
            return (b.u_min <= mu <= b.u_max  # type: ignore[attr-defined]
                    and b.v_min <= mv <= b.v_max)  # type: ignore[attr-defined]
        inside = [q for q in res.drops if inb(q)]
        track_id = None
        if res.plane is not None:
            n, h = res.plane.normal_and_height(cam)
            T = _pose_from_plane(n, h)
            tracks = lm.update([q.segment for q in res.drops], T, k)
            if inside:
                q = min(inside, key=lambda q: q.distance_m)
                R, t = T[:3, :3], T[:3, 3]
                P = (R @ np.vstack([q.segment.p0, q.segment.p1]).T).T + t
                best = math.inf
                for tr in tracks:
                    s: LineSegment3D = tr.segment
                    d = s.p1 - s.p0
                    dd = d / max(float(np.linalg.norm(d)), 1e-9)
                    dist = float(np.max(line_distance_m(s.p0, dd, P)))
                    if dist < best and dist <= settings.thresholds.line_map.associate_max_m:
                        best, track_id = dist, tr.id
        rows.append({"frame": i, "box": b is not None, "hit": bool(inside),
                     "drops": len(res.drops),
                     "nearest_in_box_m": (min(q.distance_m for q in inside) if inside else None),
                     "in_box_m": [q.distance_m for q in inside],
                     "drop_height_m": (min(inside, key=lambda q: q.distance_m).drop_height_m
                                       if inside else None),
                     "line_map_track": track_id,
                     "camera_height_m": (res.plane.normal_and_height(cam)[1]
                                         if res.plane is not None else None)})
    # the in-box drop followed frame to frame (the same follower as the test)
    from tests.detect.test_drops import follow_nearest

    per_frame = [(r["frame"], r["in_box_m"]) for r in rows]
    track = max(follow_nearest(per_frame), key=len)
    frames = [t[0] for t in track]
    dists = [t[1] for t in track]
    # the line-map track that holds the most in-box detections
    ids = [r["line_map_track"] for r in rows if r["line_map_track"] is not None]
    main_id = max(set(ids), key=ids.count) if ids else None
    lm_rows = [r for r in rows if r["line_map_track"] == main_id and main_id is not None]
    boxed = [r for r in rows if r["box"]]
    out = {
        "alignment": {"dy0_px": al.dy0_px, "mag": al.mag, "disparity_sign": al.disparity_sign,
                      "pairs": al.pairs},
        "assumed_calibration": {"fx_px": cam.fx, "cx": cam.cx, "cy": cam.cy,
                                "baseline_m": cam.baseline_m,
                                "prior_mount": [rig.mount.height_m, rig.mount.pitch_deg]},
        "frames": len(rows), "boxed_frames": len(boxed),
        "hits_in_box": sum(r["hit"] for r in boxed),
        "followed": {"frames": len(track), "first_m": dists[:3], "last_m": dists[-3:],
                     "spearman": float(spearmanr(frames, dists)[0]) if len(track) > 2 else None},
        "line_map": {"track_id": main_id, "frames": len(lm_rows),
                     "spearman": (float(spearmanr([r["frame"] for r in lm_rows],
                                                  [r["nearest_in_box_m"] for r in lm_rows])[0])
                                  if len(lm_rows) > 2 else None)},
        "cpu_s_per_frame_median": float(np.median(cpu)),
        "per_frame": rows,
    }
    return out


def simulated(seeds: list[int], stride: int) -> dict:
    from assistant.sensing.simulate import SimOptions, make_walk

    rig = load_rig("oakd-helmet")
    cam = rig.camera
    al = PairAlignment(0.0, 0.0, -1, 0)  # the simulator renders an exactly rectified pair
    prior = mount_plane(cam, rig.mount.height_m, rig.mount.pitch_deg)
    out: dict = {}
    for sc in ("kerb", "approach-down", "tiles", "crossing", "ramp", "corridor"):
        pos = sc in ("kerb", "approach-down")
        for seed in seeds:
            w = make_walk(sc, seed, rig, SimOptions(render_rgb=False))
            n = len(w.truths())
            frames = hits = fp_frames = 0
            errs = []
            for k in range(0, n, stride):
                fb, tr = w.frame(k)
                res = detect_parallax_drops(fb.left, fb.right, cam, al, prior)
                if pos:
                    truth = [d for d in tr.first_step_distance_m.values() if 1.0 <= d <= 5.0]
                    if not truth:
                        continue
                    frames += 1
                    e = [min(abs(q.distance_m - t) for q in res.drops) for t in truth
                         if res.drops]
                    if e and min(e) <= 0.3:
                        hits += 1
                        errs.append(min(e))
                else:
                    frames += 1
                    fp_frames += bool(res.drops)
            key = f"{sc}/s{seed}"
            out[key] = ({"frames": frames, "hits": hits,
                         "median_err_m": float(np.median(errs)) if errs else None}
                        if pos else {"frames": frames, "false_drop_frames": fp_frames})
            print(key, out[key], flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--surdis-only", action="store_true")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--stride", type=int, default=10)
    args = ap.parse_args()
    result: dict = {}
    if SURDIS.is_dir():
        s = surdis()
        result["surdis-21"] = s
        print(f"surdis-21: drop in the down_steps box {s['hits_in_box']}/{s['boxed_frames']} "
              f"frames; alignment dy0 {s['alignment']['dy0_px']:.3f} px, "
              f"mag {s['alignment']['mag']:.5f}; CPU {s['cpu_s_per_frame_median']:.2f} s/frame")
        f = s["followed"]
        print(f"  followed: {f['frames']}/{s['frames']} frames, first {f['first_m']}, "
              f"last {f['last_m']}, Spearman {f['spearman']}")
        print(f"  line map: track {s['line_map']['track_id']} holds the nearest in-box drop in "
              f"{s['line_map']['frames']} frames, Spearman {s['line_map']['spearman']}")
        print("  frame  hit  nearest_m  drop_m  track  cam_h_m")
        for r in s["per_frame"]:
            nm = "-" if r["nearest_in_box_m"] is None else f"{r['nearest_in_box_m']:.2f}"
            dh = "-" if r["drop_height_m"] is None else f"{r['drop_height_m']:.3f}"
            ch = "-" if r["camera_height_m"] is None else f"{r['camera_height_m']:.2f}"
            print(f"  {r['frame']:5d}  {int(r['hit']) if r['box'] else '-':>3}  {nm:>9}  "
                  f"{dh:>6}  {str(r['line_map_track']):>5}  {ch:>7}")
    else:
        print(f"{SURDIS} absent: real-data part skipped")
    if not args.surdis_only:
        result["simulated"] = simulated(args.seeds, args.stride)
    res_dir = ROOT / "benchmarks" / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    (res_dir / "eval_parallax.json").write_text(json.dumps(result, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
