"""Detection rate and accuracy of the stair-edge detector on simulated walks (issue 4 numbers).

For every evaluated frame of the positive scenarios the detector (:func:`detect_edges`, with
gravity from :class:`ImuGravityFilter` run over the walk's IMU, the floor estimated as in the
pipeline) is compared with the simulator's true step edges:

- true edges: for an ascending flight the nosing of each step (kind ``convex``) and the bottom of
  its riser (``concave``); for a descending flight each nosing (``drop``);
- an edge is *visible* in a frame when at least 40 % of 21 points along it project into the image
  unoccluded (exact depth from the renderer not nearer than the point by more than 3 cm + 1 %)
  and the visible part spans at least 30 px; *within 4 m* when the horizontal distance from the
  camera to the visible part's midpoint is at most 4 m. For the nosings of a descending flight
  an edge point also needs the surface on its near side (the tread in front of it, the landing
  for the top nosing) seen over at least ``--min-near-px`` (3) pixels next to it: seen along the
  pitch line, each nosing hides all but a sub-pixel sliver of the next tread and the nosings
  project onto one image line, where no range-image detector can separate them. The first
  definition (no such test, exact kind) is still computed and printed for comparison;
- a segment *detects* an edge when it has the edge's kind (a nosing: ``convex`` or ``drop``,
  the two labels of one physical edge that the line map merges), is within 10 degrees of it, its
  midpoint is at most 8 cm from the true line and projects onto the edge (±10 cm); or (since
  session 3) the segment is a collinear continuation: where its span along the edge overlaps
  the edge's span over at least min(0.25 m, half the edge), the segment's point at the centre
  of the overlap is at most 8 cm from the true line. The top nosing of a flight that ends on a
  terrace wider than the flight is one physical convex edge with the terrace's front: a segment
  along all of it detects the nosing although its midpoint lies beside the flight.
  ``--midpoint-rule`` keeps only the first test (the session-2 definition);
- position error = distance of the matched segment's midpoint (for a continuation: of its
  point at the centre of the overlap) from the true line; orientation error = angle between
  them;
- drop height error (nosings of descending flights and kerbs down): ``drop_height_m`` of the
  matched ``drop`` segment minus the true riser of the step below the nosing, for every match
  within 4 m whose height is known (the share of matches without a height is reported too).
  A kerb (scenario ``kerb``; its edge is tens of metres long and never "visible" as defined
  above) counts only here: every ``drop`` segment within 4 m of the camera that matches it.

Targets: >= 95 % of the (edge, walk) pairs that are visible and within 4 m are detected in >= 80 %
of the frames where they are; position error median <= 2 cm within 3 m; orientation error median
<= 2 degrees.

Negative scenarios (corridor, shelving, tiles, crossing, ramp, ladder, benches, furniture;
session 1 used the first five): segments per frame, "spurious pairs" per frame (two parallel
edges that look like one step: horizontal spacing 0.15-0.5 m and height difference
0.08-0.25 m) and frames with a chain of three edges a stair model could link (consecutive
spacing and height differences in those ranges, same direction of climb), and of those the
chains that start at the floor (one edge within 0.3 m of the floor height: a flight one could
walk onto).

Usage::

    .venv/bin/python benchmarks/eval_edges.py [--seeds 0 1] [--stride 3] [--out JSON]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from assistant.detect.edges import detect_edges  # noqa: E402
from assistant.sensing.gravity import ImuGravityFilter, angle_deg  # noqa: E402
from assistant.sensing.simulate import make_walk, render_depth  # noqa: E402
from assistant.settings import build_dataclass, load_settings  # noqa: E402

POSITIVE = ("approach-up", "approach-down", "climb-up", "descend")
NEGATIVE = ("corridor", "shelving", "tiles", "crossing", "ramp", "ladder", "benches", "furniture")


NOSING_KINDS = ("convex", "drop")  # one physical edge; the line map merges the two kinds
KERB_MIN_LENGTH_M = 10.0  # a true drop edge this long is a kerb (scenario "kerb")


def true_edges(walk_truth) -> list[tuple[str, str, np.ndarray, np.ndarray | None]]:  # noqa: ANN001
    """(key, kind, 2x3 world end points, near side) of every true step edge.

    ``near`` is, for the nosings of a descending flight, the horizontal unit vector from the
    nosing towards the surface on its near (walker's) side -- the tread of the same step, or the
    landing for the top nosing -- and its depth in metres: (3,) direction and the tread depth as
    a 4-vector; None for the edges of ascending flights.
    """
    out = []
    for st in walk_truth.staircases:
        mids = [np.asarray(s.nosing_world).mean(axis=0) for s in st.steps]
        for i, step in enumerate(st.steps):
            key = f"{st.id}:{i}"
            if st.direction == "up":
                out.append((key + ":convex", "convex", np.asarray(step.nosing_world), None))
                out.append((key + ":concave", "concave", np.asarray(step.corners_world)[0:2],
                            None))
            else:
                e = np.asarray(step.nosing_world)
                d = e[1] - e[0]
                b = np.array([-d[1], d[0], 0.0])
                b /= np.linalg.norm(b)
                j = i + 1 if i + 1 < len(mids) else i - 1
                if j >= 0 and j != i and (mids[j] - mids[i])[:2] @ b[:2] * (j - i) > 0:
                    b = -b  # towards the upper steps (the walker's side of a down flight)
                depth = 0.3 if i == 0 else float(step.tread_m)
                out.append((key + ":drop", "drop", e, np.append(b, depth)))
    return out


def _unoccluded(pts: np.ndarray, T: np.ndarray, depth_exact: np.ndarray,
                cam) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
    """(visible mask, u, v) of world points: in the image and not behind a nearer surface
    (exact renderer depth not nearer than the point by more than 3 cm + 1 %)."""
    pc = (pts - T[:3, 3]) @ T[:3, :3]
    z = pc[..., 2]
    ok = z > 0.2
    zs = np.where(ok, z, 1.0)
    u = cam.fx * pc[..., 0] / zs + cam.cx
    v = cam.fy * pc[..., 1] / zs + cam.cy
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    ok &= (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
    dz = np.full(z.shape, np.nan)
    dz[ok] = depth_exact[vi[ok], ui[ok]]
    return ok & ~(dz < z - 0.03 - 0.01 * z), u, v


def visible_part(edge_w: np.ndarray, T: np.ndarray, depth_exact: np.ndarray,
                 cam, near: np.ndarray | None = None,  # noqa: ANN001
                 min_near_px: float = 0.0) -> np.ndarray | None:
    """World points of the visible part of an edge, or None if it is not visible enough.

    With ``near`` (see :func:`true_edges`) and ``min_near_px`` > 0, an edge point counts as
    visible only if the surface on the edge's near side is seen over at least ``min_near_px``
    pixels in the image next to it: on a down flight seen along its pitch line each nosing
    hides all but a sliver of the tread in front of the next one, and an edge with no
    measurable surface beside it is not something any range-image detector can see.
    """
    s = np.linspace(0.0, 1.0, 21)[:, None]
    pts = edge_w[0] * (1 - s) + edge_w[1] * s
    vis, u, v = _unoccluded(pts, T, depth_exact, cam)
    if near is not None and min_near_px > 0:
        b, depth = near[:3], float(near[3])
        ts = np.arange(0.01, max(depth - 0.01, 0.02), 0.01)
        q = pts[:, None, :] + ts[None, :, None] * b[None, None, :]
        qv, qu, qvv = _unoccluded(q, T, depth_exact, cam)
        # contiguous visible run from the edge outwards, its extent in pixels
        run = np.cumprod(qv, axis=1).astype(bool)
        ext = np.hypot(qu - u[:, None], qvv - v[:, None])
        ext = np.where(run, ext, 0.0).max(axis=1)
        vis &= ext >= min_near_px
    if vis.sum() < 0.4 * len(pts):
        return None
    uv = np.stack([u[vis], v[vis]], 1)
    if np.linalg.norm(uv.max(0) - uv.min(0)) < 30:
        return None
    return pts[vis]


OVERLAP_RULE = True  # False: the midpoint rule only (--midpoint-rule)


def match(seg, a: np.ndarray, b: np.ndarray) -> tuple[float, float] | None:  # noqa: ANN001
    """(position error m, angle deg) if segment ``seg`` (camera frame) detects edge a-b."""
    d = b - a
    L = float(np.linalg.norm(d))
    d = d / L
    ang = float(np.degrees(np.arccos(min(1.0, abs(float(seg.direction @ d))))))
    if ang > 10.0:
        return None
    m = seg.midpoint
    x = m - a
    t = float(x @ d)
    if -0.1 <= t <= L + 0.1:
        pos = float(np.linalg.norm(x - t * d))
        if pos <= 0.08:
            return pos, ang
    if not OVERLAP_RULE:
        return None
    # a collinear continuation: the part of the segment over the edge's span
    p0, p1 = np.asarray(seg.p0, float), np.asarray(seg.p1, float)
    t0, t1 = float((p0 - a) @ d), float((p1 - a) @ d)
    if abs(t1 - t0) < 1e-9:
        return None
    lo, hi = max(min(t0, t1), 0.0), min(max(t0, t1), L)
    if hi - lo < min(0.25, 0.5 * L):
        return None
    tc = 0.5 * (lo + hi)
    q = p0 + (p1 - p0) * ((tc - t0) / (t1 - t0))
    xq = q - a
    pos = float(np.linalg.norm(xq - float(xq @ d) * d))
    if pos > 0.08:
        return None
    return pos, ang


def gravity_track(walk, th) -> list[np.ndarray]:  # noqa: ANN001
    """IMU-filter gravity estimate at every frame (camera frame)."""
    f = ImuGravityFilter(walk.rig.R_cam_imu, th)
    out = []
    prev = 0
    for k in range(walk.n_frames):
        ts = int(walk.frame_ns[k])
        est = f.update(walk.imu_between(prev, ts))
        prev = ts
        if est is None:
            p = np.radians(walk.rig.mount.pitch_deg)
            out.append(np.array([0.0, np.cos(p), np.sin(p)]))
        else:
            out.append(est.gravity_cam)
    return out


def step_like(h: np.ndarray, pos: np.ndarray, dirs: np.ndarray, i: int, j: int) -> bool:
    """Edges i -> j look like consecutive step edges (in a gravity-aligned frame)."""
    if abs(float(dirs[i] @ dirs[j])) < np.cos(np.radians(10.0)):
        return False
    perp = np.array([-dirs[i][1], dirs[i][0]])
    dd = abs(float((pos[j] - pos[i]) @ perp))
    dh = abs(float(h[j] - h[i]))
    return 0.15 <= dd <= 0.5 and 0.08 <= dh <= 0.25


def negative_stats(segments, g: np.ndarray) -> tuple[int, bool, bool]:  # noqa: ANN001
    """(spurious step-like pairs, whether three edges chain, whether such a chain starts at
    the floor: one of its edges within 0.3 m of the floor height) for one frame."""
    if len(segments) < 2:
        return 0, False, False
    z = -g / np.linalg.norm(g)
    e1 = np.cross(z, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(z, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    B = np.stack([e1, e2])
    mids = np.array([s.midpoint for s in segments])
    h = mids @ z
    pos = mids @ B.T
    dirs = np.array([B @ s.direction for s in segments])
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-9)
    n = len(segments)
    adj = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(i + 1, n):
            adj[i, j] = adj[j, i] = step_like(h, pos, dirs, i, j)
    pairs = int(adj.sum() // 2)
    chain = floor_chain = False
    floor_h = [np.inf if s.height_m is None else s.height_m for s in segments]
    for j in range(n):
        nb = np.flatnonzero(adj[j])
        for a in nb:
            for c in nb:
                if a < c and (h[a] - h[j]) * (h[c] - h[j]) < 0:  # j between a and c in height
                    perp = np.array([-dirs[j][1], dirs[j][0]])
                    if ((pos[a] - pos[j]) @ perp) * ((pos[c] - pos[j]) @ perp) < 0:
                        chain = True
                        if min(abs(floor_h[i]) for i in (a, j, c)) <= 0.3:
                            floor_chain = True
    return pairs, chain, floor_chain


def evaluate(scenario: str, seed: int, stride: int, settings,  # noqa: ANN001
             min_near_px: float = 3.0) -> dict:
    walk = make_walk(scenario, seed)
    cam = walk.rig.camera
    th = settings.thresholds
    grav = gravity_track(walk, th.gravity)
    edges = true_edges(walk.truth)
    seen: dict[str, int] = defaultdict(int)
    hit: dict[str, int] = defaultdict(int)
    seen_legacy: dict[str, int] = defaultdict(int)
    hit_legacy: dict[str, int] = defaultdict(int)
    pos_err, ang_err, pos_err_kind = [], [], defaultdict(list)
    riser = {f"{st.id}:{i}:drop": float(step.riser_m) for st in walk.truth.staircases
             if st.direction == "down" for i, step in enumerate(st.steps)}
    dh_err: list[float] = []
    dh_unknown = 0
    n_segs, n_pairs, n_chain, n_floor_chain, g_err = [], [], 0, 0, []
    times = []
    frames = list(range(0, walk.n_frames, stride))
    for k in frames:
        fb, ft = walk.frame(k)
        T = walk.pose(k)
        g = grav[k]
        g_err.append(angle_deg(g, ft.gravity_cam))
        res = detect_edges(fb.depth_m, g, cam, th.edges, disparity_px=fb.disparity_px)
        times.append(res.timings_ms["total"])
        n_segs.append(len(res.segments))
        if walk.truth.negative or not walk.truth.staircases:
            p, c, fc = negative_stats(res.segments, g)
            n_pairs.append(p)
            n_chain += int(c)
            n_floor_chain += int(fc)
            continue
        exact = render_depth(walk.scene.faces_at(float(walk.frame_t_s[k])), T, cam)
        for key, kind, e, near in edges:
            a = (e[0] - T[:3, 3]) @ T[:3, :3]
            b = (e[1] - T[:3, 3]) @ T[:3, :3]
            if kind == "drop" and float(np.linalg.norm(e[1] - e[0])) > KERB_MIN_LENGTH_M:
                # a kerb (tens of metres long, never "visible" as a whole): its drop height
                # from every matching drop segment within 4 m; no detection statistics
                for s in res.segments:
                    if (s.kind == "drop" and float(np.hypot(s.midpoint[0], s.midpoint[2])) <= 4.0
                            and match(s, a, b) is not None):
                        if s.drop_height_m is None:
                            dh_unknown += 1
                        else:
                            dh_err.append(float(s.drop_height_m) - riser[key])
                continue
            # first definition (kept for comparison): no near-side test, exact kind
            vis0 = visible_part(e, T, exact, cam)
            if vis0 is not None and float(np.hypot(*(vis0.mean(axis=0) - T[:3, 3])[:2])) <= 4.0:
                seen_legacy[key] += 1
                if any(s.kind == kind and match(s, a, b) is not None for s in res.segments):
                    hit_legacy[key] += 1
            vis = visible_part(e, T, exact, cam, near, min_near_px)
            if vis is None:
                continue
            mid = vis.mean(axis=0)
            dist = float(np.hypot(*(mid - T[:3, 3])[:2]))
            if dist > 4.0:
                continue
            seen[key] += 1
            ok_kinds = NOSING_KINDS if kind in NOSING_KINDS else (kind,)
            best = None
            best_drop = None
            for s in res.segments:
                if s.kind not in ok_kinds:
                    continue
                m = match(s, a, b)
                if m is not None and (best is None or m[0] < best[0]):
                    best = m
                if m is not None and s.kind == "drop" and kind == "drop" and (
                        best_drop is None or m[0] < best_drop[0]):
                    best_drop = (m[0], s)
            if best_drop is not None:
                if best_drop[1].drop_height_m is None:
                    dh_unknown += 1
                else:
                    dh_err.append(float(best_drop[1].drop_height_m) - riser[key])
            if best is not None:
                hit[key] += 1
                if dist <= 3.0:
                    pos_err.append(best[0])
                    ang_err.append(best[1])
                    pos_err_kind[kind].append(best[0])
    out = {"scenario": scenario, "seed": seed, "frames": len(frames), "stride": stride,
           "segments_per_frame": float(np.mean(n_segs)) if n_segs else 0.0,
           "gravity_err_deg_median": float(np.median(g_err)) if g_err else None,
           "detect_ms_median": float(np.median(times)) if times else None}
    if walk.truth.negative or not walk.truth.staircases:
        out.update({"negative": True, "spurious_pairs_per_frame": float(np.mean(n_pairs)),
                    "frames_with_chain": n_chain, "frames_with_floor_chain": n_floor_chain})
    else:
        rates = {k: hit[k] / seen[k] for k in seen}
        out.update({"negative": False, "edges": {k: [hit[k], seen[k]] for k in seen},
                    "edges_seen": len(rates),
                    "edges_detected_80pct": int(sum(r >= 0.8 for r in rates.values())),
                    "edges_legacy": {k: [hit_legacy[k], seen_legacy[k]] for k in seen_legacy},
                    "edges_seen_legacy": len(seen_legacy),
                    "edges_detected_80pct_legacy": int(sum(
                        hit_legacy[k] >= 0.8 * seen_legacy[k] for k in seen_legacy)),
                    "pos_err_m": pos_err, "ang_err_deg": ang_err,
                    "drop_height_err_m": dh_err, "drop_height_unknown": dh_unknown,
                    "pos_err_by_kind": {k: v for k, v in pos_err_kind.items()}})
    return out


def edge_overrides(th, items: list[str]):  # noqa: ANN001, ANN201
    """``th`` (EdgeThresholds) with ``KEY=VALUE`` items (VALUE in TOML syntax: ``true``,
    ``0.25``) applied and validated like a profile's ``[thresholds.edges]`` table."""
    table = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"--edges {item!r}: expected KEY=VALUE")
        try:
            table[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise SystemExit(f"--edges {item!r}: {exc}") from exc
    return build_dataclass(type(th), table, "--edges", base=th)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--stride", type=int, default=3, help="evaluate every n-th frame")
    ap.add_argument("--scenarios", nargs="+", default=list(POSITIVE + NEGATIVE))
    ap.add_argument("--min-near-px", type=float, default=3.0,
                    help="a down-flight nosing counts as visible only where the surface on its "
                         "near side spans at least this many pixels (0 = off)")
    ap.add_argument("--midpoint-rule", action="store_true",
                    help="a segment detects an edge only if its midpoint projects onto it "
                         "(session-2 definition; default also accepts collinear continuations)")
    ap.add_argument("--edges", action="append", default=[], metavar="KEY=VALUE",
                    help="override one EdgeThresholds field for an A/B run (repeatable), "
                         "e.g. --edges tread_support=false")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                    "eval_edges.json")
    args = ap.parse_args(argv)
    global OVERLAP_RULE
    OVERLAP_RULE = not args.midpoint_rule
    settings = load_settings("oakd-helmet", user=None)
    if args.edges:
        settings = replace(settings, thresholds=replace(
            settings.thresholds, edges=edge_overrides(settings.thresholds.edges, args.edges)))
    runs = []
    t0 = time.time()
    for sc in args.scenarios:
        for seed in args.seeds:
            r = evaluate(sc, seed, args.stride, settings, args.min_near_px)
            runs.append(r)
            if r["negative"]:
                print(f"{sc:14s} seed {seed}: {r['frames']} frames, "
                      f"{r['segments_per_frame']:.2f} segments/frame, "
                      f"{r['spurious_pairs_per_frame']:.2f} step-like pairs/frame, "
                      f"{r['frames_with_chain']} frames with a 3-edge chain "
                      f"({r['frames_with_floor_chain']} starting at the floor)", flush=True)
            else:
                pe = np.median(r["pos_err_m"]) * 100 if r["pos_err_m"] else float("nan")
                ae = np.median(r["ang_err_deg"]) if r["ang_err_deg"] else float("nan")
                print(f"{sc:14s} seed {seed}: {r['frames']} frames, edges >=80%: "
                      f"{r['edges_detected_80pct']}/{r['edges_seen']} (first definition "
                      f"{r['edges_detected_80pct_legacy']}/{r['edges_seen_legacy']}), "
                      f"pos err median "
                      f"{pe:.2f} cm, angle median {ae:.2f} deg, gravity median "
                      f"{r['gravity_err_deg_median']:.2f} deg", flush=True)
    pos = [r for r in runs if not r["negative"]]
    neg = [r for r in runs if r["negative"]]
    summary: dict = {"command": "benchmarks/eval_edges.py " + " ".join(argv or sys.argv[1:]),
                     "seconds": time.time() - t0}
    if pos:
        seen = sum(r["edges_seen"] for r in pos)
        det = sum(r["edges_detected_80pct"] for r in pos)
        pe = [x for r in pos for x in r["pos_err_m"]]
        ae = [x for r in pos for x in r["ang_err_deg"]]
        by_kind: dict[str, list] = defaultdict(list)
        for r in pos:
            for k, v in r["pos_err_by_kind"].items():
                by_kind[k] += v
        summary.update({
            "edges_seen": seen, "edges_detected_in_80pct_of_frames": det,
            "edge_fraction": det / seen if seen else None,
            "min_near_px": args.min_near_px, "overlap_rule": OVERLAP_RULE,
            "edges_seen_first_definition": sum(r["edges_seen_legacy"] for r in pos),
            "edges_detected_first_definition": sum(r["edges_detected_80pct_legacy"]
                                                   for r in pos),
            "pos_err_median_m_within_3m": float(np.median(pe)) if pe else None,
            "pos_err_median_m_by_kind": {k: float(np.median(v)) for k, v in by_kind.items()},
            "ang_err_median_deg_within_3m": float(np.median(ae)) if ae else None,
            "n_matches_within_3m": len(pe)})
        dh = np.array([x for r in pos for x in r["drop_height_err_m"]])
        n_unk = sum(r["drop_height_unknown"] for r in pos)
        if dh.size or n_unk:
            summary.update({
                "drop_height_matches": int(dh.size), "drop_height_unknown": int(n_unk),
                "drop_height_err_median_m": float(np.median(dh)) if dh.size else None,
                "drop_height_abs_err_median_m": float(np.median(np.abs(dh))) if dh.size
                else None,
                "drop_height_abs_err_p90_m": float(np.percentile(np.abs(dh), 90)) if dh.size
                else None})
    if neg:
        fr = sum(r["frames"] for r in neg)
        summary.update({
            "negative_frames": fr,
            "spurious_pairs_per_frame": float(sum(r["spurious_pairs_per_frame"] * r["frames"]
                                                  for r in neg) / fr),
            "segments_per_frame_negatives": float(sum(r["segments_per_frame"] * r["frames"]
                                                      for r in neg) / fr),
            "frames_with_chain": int(sum(r["frames_with_chain"] for r in neg)),
            "frames_with_floor_chain": int(sum(r["frames_with_floor_chain"] for r in neg))})
    print(json.dumps(summary, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "runs": runs}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
