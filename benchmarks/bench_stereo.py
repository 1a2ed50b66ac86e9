"""Host stereo matchers at 640x400: time, accuracy against the simulator's exact depth, and their
effect on the whole pipeline.

For simulated walks (``approach-up`` seed 1 by default) every frame's rectified pair is rendered
by the simulator together with its exact depth (the rasteriser's z-buffer, no noise model). Each
matcher -- the pipeline's :func:`assistant.pipeline.host_stereo` ``"bm"`` (StereoBM, Konolige
1997) and ``"sgbm"`` (StereoSGBM 3-way, Hirschmueller 2008, with the Lucas-Kanade sub-pixel
refinement), the same SGBM without that refinement, and SGBM on the pair downscaled by 2
with its disparity upscaled (nearest, x2) -- is run on the same frames, interleaved (A/B on a
shared machine), and measured for:

- CPU time per pair (``time.thread_time``: only this thread; OpenCV's own worker threads are
  switched off with ``cv2.setNumThreads(1)`` so it is the whole cost) and wall time;
- accuracy over the pixels whose true depth is in the rig's range: fraction valid, median
  absolute depth error (cm), median relative error, fraction with relative error > 5 %;
- pixel locking: the fraction of disparities whose fractional part is below 1/8 px (1/8 =
  unbiased);
- downstream: the depth from each matcher fed through its own :class:`~assistant.pipeline.
  Pipeline` (``stereo="given"`` with the disparity, exactly what ``stereo="sgbm"`` computes)
  over consecutive frames: pipeline CPU time per frame, edges per frame, frames with a
  staircase, compared with the simulator's noise-model depth (what ``depth given`` uses).

Prints a table and writes ``benchmarks/results/stereo.json``.

Usage::

    .venv/bin/python benchmarks/bench_stereo.py [--scenario approach-up] [--seed 1]
        [--frames 150] [--every 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from assistant.pipeline import Pipeline, host_stereo  # noqa: E402
from assistant.sensing.simulate import SimOptions, make_walk  # noqa: E402
from assistant.sensing.simulate.render import rasterize  # noqa: E402
from assistant.sensing.stereo import SgbmMatcher, depth_from_disparity  # noqa: E402
from assistant.settings import load_settings  # noqa: E402
from assistant.types import CameraModel  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"


def half_res_sgbm(camera: CameraModel, depth_min_m: float) -> Callable[[np.ndarray, np.ndarray],
                                                                      np.ndarray]:
    """SGBM (host_stereo's parameters) on the pair downscaled 2x (area), disparity upscaled
    (nearest) and doubled back to full-resolution pixels."""
    w, h = camera.width // 2, camera.height // 2
    m = SgbmMatcher(camera.scaled(w, h), min_depth_m=max(depth_min_m, 0.1), block_size=5,
                    uniqueness=10, speckle_window=50, speckle_range=2,
                    mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY, max_disparities=256)

    def f(left: np.ndarray, right: np.ndarray) -> np.ndarray:
        lh = cv2.resize(left, (w, h), interpolation=cv2.INTER_AREA)
        rh = cv2.resize(right, (w, h), interpolation=cv2.INTER_AREA)
        d = m.disparity(lh, rh)
        return cv2.resize(d, (camera.width, camera.height),
                          interpolation=cv2.INTER_NEAREST) * np.float32(2.0)

    return f


def accuracy(z: np.ndarray, z_true: np.ndarray, disp: np.ndarray, lo: float, hi: float
             ) -> dict[str, float]:
    """Valid fraction, median |dz| (m), median relative error, fraction > 5 % and pixel
    locking over the pixels whose true depth is in [lo, hi]."""
    ref = np.isfinite(z_true) & (z_true >= lo) & (z_true <= hi)
    v = ref & np.isfinite(z) & (z >= lo) & (z <= hi)
    if not v.any():
        return {"valid": 0.0, "abs_m": float("nan"), "rel": float("nan"),
                "gt5": float("nan"), "locked": float("nan")}
    dz = np.abs(z[v] - z_true[v])
    rel = dz / z_true[v]
    frac = np.modf(disp[v])[0]
    return {"valid": float(v.sum() / max(ref.sum(), 1)), "abs_m": float(np.median(dz)),
            "rel": float(np.median(rel)), "gt5": float((rel > 0.05).mean()),
            "locked": float((frac < 0.125).mean())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="approach-up")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--every", type=int, default=1, help="accuracy on every n-th frame")
    ap.add_argument("--json", type=Path, default=RESULTS / "stereo.json")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)

    walk = make_walk(args.scenario, args.seed, options=SimOptions(render_right=True))
    rig = walk.rig
    cam = rig.camera
    settings = load_settings(rig, "default")
    lo, hi = rig.depth_min_m, rig.depth_max_m
    methods: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray] | None] = {
        "given (noise model)": None,
        "bm (host_stereo default)": host_stereo(cam, lo, "bm").disparity,
        "sgbm 3-way + LK": host_stereo(cam, lo, "sgbm").disparity,
        "sgbm 3-way, unrefined": SgbmMatcher(
            cam, min_depth_m=max(lo, 0.1), block_size=5, uniqueness=10, speckle_window=50,
            speckle_range=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY, max_disparities=256).disparity,
        "sgbm 3-way, half res": half_res_sgbm(cam, lo),
    }
    pipes = {k: Pipeline(settings, stereo="given") for k in methods}
    acc: dict[str, list[dict[str, float]]] = {k: [] for k in methods}
    cpu: dict[str, list[float]] = {k: [] for k in methods}
    wall: dict[str, list[float]] = {k: [] for k in methods}
    pcpu: dict[str, list[float]] = {k: [] for k in methods}
    n_edges: dict[str, list[int]] = {k: [] for k in methods}
    n_stairs = dict.fromkeys(methods, 0)
    n = min(args.frames, walk.n_frames)
    truth_stairs = 0
    print(f"{args.scenario} seed {args.seed}: {n} frames {cam.width}x{cam.height}", flush=True)
    for k in range(n):
        fb, ft = walk.frame(k)
        truth_stairs += ft.label != "none"
        z_true = None
        if k % args.every == 0:
            z_true = rasterize(walk.scene.faces_at(float(walk.frame_t_s[k])), walk.pose(k),
                               cam).depth()
        for name, fn in methods.items():
            if fn is None:
                g, disp = fb, fb.disparity_px
            else:
                t, c = time.perf_counter(), time.thread_time()
                disp = fn(fb.left, fb.right)
                cpu[name].append((time.thread_time() - c) * 1e3)
                wall[name].append((time.perf_counter() - t) * 1e3)
                g = dataclasses.replace(fb, depth_m=None, disparity_px=disp)
            if z_true is not None:
                z = (fb.depth_m if fn is None else depth_from_disparity(disp, cam))
                acc[name].append(accuracy(z, z_true, disp if disp is not None
                                          else np.full_like(z, np.nan), lo, hi))
            c = time.process_time()
            res = pipes[name].process(g)
            pcpu[name].append((time.process_time() - c) * 1e3)
            n_edges[name].append(len(res.edges))
            n_stairs[name] += bool(res.staircases)
        if k % 30 == 0:
            print(f"  frame {k}/{n}", flush=True)
    out: dict = {"scenario": args.scenario, "seed": args.seed, "frames": n,
                 "frames_with_staircase_truth": truth_stairs,
                 "width": cam.width, "height": cam.height,
                 "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "methods": {}}
    print(f"\n{'matcher':<26}{'cpu ms':>8}{'wall ms':>8}{'valid':>7}{'|dz| cm':>8}{'rel %':>7}"
          f"{'>5% %':>7}{'locked':>7}{'pipe cpu':>9}{'edges':>7}{'stairs':>8}")
    for name in methods:
        a = {key: float(np.nanmean([x[key] for x in acc[name]])) for key in
             ("valid", "abs_m", "rel", "gt5", "locked")}
        row = {"stereo_cpu_ms_p50": float(np.median(cpu[name])) if cpu[name] else 0.0,
               "stereo_wall_ms_p50": float(np.median(wall[name])) if wall[name] else 0.0,
               "accuracy": a, "pipeline_cpu_ms_p50": float(np.median(pcpu[name])),
               "edges_per_frame": float(np.mean(n_edges[name])),
               "frames_with_staircase": n_stairs[name]}
        out["methods"][name] = row
        print(f"{name:<26}{row['stereo_cpu_ms_p50']:>8.1f}{row['stereo_wall_ms_p50']:>8.1f}"
              f"{a['valid']:>7.3f}{a['abs_m'] * 100:>8.2f}{a['rel'] * 100:>7.2f}"
              f"{a['gt5'] * 100:>7.1f}{a['locked']:>7.2f}{row['pipeline_cpu_ms_p50']:>9.1f}"
              f"{row['edges_per_frame']:>7.1f}{n_stairs[name]:>5}/{n}")
    print(f"truth: {truth_stairs}/{n} frames with a staircase in range")
    for p in pipes.values():
        p.close()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
