"""Synthetic walks with ground truth: the simulator every other stage is measured on.

``make_walk(scenario, seed)`` builds a scene from boxes and planes (:mod:`.scene`), plans a walk
through it (:mod:`.scenarios`), turns the plan into a dense head trajectory with gait
(:mod:`.motion`), and then, frame by frame, renders exact depth by rasterisation
(:mod:`.render`), textured gray left / right images (and RGB), the depth the stereo camera would
report (:mod:`.noise`, or a real SGBM matcher on the rendered pair), and the IMU samples since the
previous frame (:mod:`.imu`), together with per-frame ground truth.

Same scenario, seed, rig and options give the same bytes: every random draw comes from
generators seeded by ``(seed, purpose[, frame])``, so frames can also be rendered in any order.

Ground-truth conventions (see also :mod:`.scene`)
-------------------------------------------------
- ``WalkTruth.staircases``: every flight (each flight of a two-flight stair is its own
  ``StaircaseTruth`` with ``flight`` 0, 1), kerbs as one-step "staircases" (tread = 1 m, nominal),
  escalators with ``kind`` escalator_up / escalator_down and ``escalator_speed_mps``. Steps are in
  the walker's order; ``nosing_world`` is the top edge of each riser. For escalators the steps
  are a snapshot of the inclined part at t = 0 (they move along the incline at the speed);
  per-frame visibility uses the moving edges (``Escalator.edges_at``).
- ``WalkTruth.ledges``: drop edges that are no staircases (:class:`assistant.types.LedgeTruth`):
  the end of each gallery beside a down escalator and the upper slab's edges beside an up one,
  storey-high drops behind a 1 m glass balustrade. A report there is a real drop (said as one),
  neither a staircase nor a false report.
- ``FrameTruth``: ``pose_world_cam``, ``gravity_cam`` (unit, down); ``in_view``: at least three
  points sampled along nosings project into the image unoccluded (exact depth); ``in_range``:
  also within min(6 m, rig depth max) of camera depth; ``steps_ahead``: all steps before the first
  nosing (along the flight's axis), none beyond the last, on the flight the nosings still above
  (up) / below (down) the feet by more than half a riser; ``first_step_distance_m``: horizontal
  distance camera -> nosing segment of the first step still ahead (absent when none is ahead);
  ``label``: class of the nearest in-range staircase with steps ahead, else "none"; ``boxes``:
  image boxes of in-view staircases.
- Timestamps: frames at ``fps`` with 0.3 ms jitter from ``T0_NS``; IMU at ``imu_rate_hz`` with
  30 us jitter on the same clock; ``FrameBundle.imu`` = samples in (previous frame, this frame].
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from assistant.sensing.simulate import scenarios as _scenarios
from assistant.sensing.simulate.imu import ImuNoise, imu_times_ns, synthesize_imu, to_samples
from assistant.sensing.simulate.motion import Pause, Trajectory, build_trajectory
from assistant.sensing.simulate.noise import NoiseBank, StereoNoise, stereo_depth
from assistant.sensing.simulate.render import (
    Lighting,
    Raster,
    dn_to_gray_u8,
    exposed_dn,
    radiance,
    radiance_right,
    rasterize,
    render_depth,
    to_gray_u8,
    to_rgb_u8,
)
from assistant.sensing.simulate.scene import Scene
from assistant.types import (
    FrameBundle,
    FrameTruth,
    LabelBox,
    Rig,
    SceneLabel,
    StaircaseTruth,
    WalkTruth,
)

__all__ = ["SCENARIOS", "SimOptions", "SimulatedWalk", "make_walk", "write_walk",
           "render_depth", "Scene", "frame_truth"]

SCENARIOS: tuple[str, ...] = tuple(_scenarios.BUILDERS)
T0_NS = 5_000_000_000  # device clock at the start of the walk
TRUTH_RANGE_M = 6.0
AE_TARGET = 0.5  # mean radiance the auto-exposure aims for (x 210 DN before vignetting)


@dataclass(frozen=True)
class SimOptions:
    """Sensor and timing options of a simulated walk.

    Attributes
    ----------
    disparity_noise_px : std of the stereo matching error (px), 0.05-0.3 is realistic.
    subpixel_bits : disparity quantisation 2^-bits px (3 = 1/8 px, the OAK-D's).
    speckle_fraction : fraction of pixels replaced by speckle outliers.
    texture : procedural texture on surfaces (False = flat shading).
    imu_rate_hz, fps : sample rates.
    duration_s : cut (or extend by standing still) the walk to this length; None = the plan's.
    stereo : "model" (noise model on exact depth) or "sgbm" (OpenCV SGBM on the rendered pair).
    render_right : render the right gray image (the model also uses its z-buffer for the
        left-right check).
    render_rgb : None = the rig's ``has_rgb``.
    head_motion : path of a kit-egomotion trace whose real head rotation replaces the synthetic
        sway, or None.
    """

    disparity_noise_px: float = 0.1
    subpixel_bits: int = 3
    speckle_fraction: float = 0.0
    texture: bool = True
    imu_rate_hz: float = 200.0
    fps: float = 15.0
    duration_s: float | None = None
    stereo: Literal["model", "sgbm"] = "model"
    render_right: bool = True
    render_rgb: bool | None = None
    head_motion: str | None = None
    frame_jitter_ns: float = 300_000.0

    def __post_init__(self) -> None:
        checks = [
            (0.0 <= self.disparity_noise_px <= 5.0, "disparity_noise_px must be in 0..5 px"),
            (0 <= self.subpixel_bits <= 8, "subpixel_bits must be in 0..8"),
            (0.0 <= self.speckle_fraction <= 0.5, "speckle_fraction must be in 0..0.5"),
            (1.0 <= self.imu_rate_hz <= 2000.0, "imu_rate_hz must be in 1..2000 Hz"),
            (0.5 <= self.fps <= 120.0, "fps must be in 0.5..120"),
            (self.duration_s is None or self.duration_s > 0, "duration_s must be > 0 or None"),
            (self.stereo in ("model", "sgbm"), "stereo must be 'model' or 'sgbm'"),
            (0.0 <= self.frame_jitter_ns < 1e7, "frame_jitter_ns must be in 0..1e7"),
        ]
        bad = [msg for ok, msg in checks if not ok]
        if bad:
            raise ValueError(f"SimOptions: {'; '.join(bad)} (got {self})")


def _rng(seed: int, *purpose: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *purpose]))


class SimulatedWalk:
    """A generated walk: ground truth, rig, and a frame iterator (rendered lazily)."""

    def __init__(self, scenario: str, seed: int, rig: Rig, options: SimOptions) -> None:
        if scenario not in _scenarios.BUILDERS:
            raise ValueError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if options.stereo not in ("model", "sgbm"):
            raise ValueError(f"SimOptions.stereo must be 'model' or 'sgbm', got {options.stereo!r}")
        if rig.camera.baseline_m <= 0:
            raise ValueError(f"rig {rig.name!r} has no stereo baseline; the simulator needs one")
        self.scenario = scenario
        self.seed = int(seed)
        self.rig = rig
        self.options = options
        setup = _scenarios.BUILDERS[scenario](_rng(seed, 1), rig)
        self.scene: Scene = setup.scene
        self.notes = setup.notes
        plan = list(setup.plan)
        mrng = _rng(seed, 2)
        pitch_off = float(np.radians(mrng.uniform(-3.0, 3.0)))
        traj = build_trajectory(self.scene, plan, rig.mount, mrng, head_motion=options.head_motion,
                                pitch_offset_rad=pitch_off)
        if options.duration_s is not None and options.duration_s > traj.duration_s:
            plan.append(Pause(options.duration_s - traj.duration_s + 0.5))
            traj = build_trajectory(self.scene, plan, rig.mount, _rng(seed, 2),
                                    head_motion=options.head_motion, pitch_offset_rad=pitch_off)
        self.trajectory: Trajectory = traj
        duration = traj.duration_s if options.duration_s is None else options.duration_s
        trng = _rng(seed, 3)
        t_first = 0.05
        n = max(int(np.floor((min(duration, traj.duration_s) - t_first - 0.01) * options.fps)) + 1,
                1)
        nominal = t_first + np.arange(n) / options.fps
        jit = trng.normal(0.0, options.frame_jitter_ns * 1e-9, n)
        self.frame_t_s = np.clip(nominal + jit, 0.0, traj.duration_s)
        self.frame_ns = T0_NS + np.round(self.frame_t_s * 1e9).astype(np.int64)
        self.n_frames = n
        # exposure (auto-exposure hunting) per frame
        ph = trng.uniform(0, 2 * np.pi)
        self._exposure = (1.0 + 0.06 * np.sin(2 * np.pi * self.frame_t_s / 7.0 + ph)
                          + 0.02 * trng.standard_normal(n)) * trng.uniform(0.7, 1.1)
        # IMU over the whole walk
        if rig.has_imu:
            irng = _rng(seed, 4)
            noise = ImuNoise()
            t_ns = imu_times_ns(T0_NS, int(self.frame_ns[-1]), options.imu_rate_hz, irng,
                                noise.jitter_ns)
            acc, gyr = synthesize_imu(traj, (t_ns - T0_NS) * 1e-9, rig.R_cam_imu, noise, irng)
            self._imu_ns, self._imu_acc, self._imu_gyr = t_ns, acc, gyr
        else:
            self._imu_ns = np.zeros(0, np.int64)
            self._imu_acc = np.zeros((0, 3))
            self._imu_gyr = np.zeros((0, 3))
        self.render_rgb = rig.has_rgb if options.render_rgb is None else options.render_rgb
        self.stereo_noise = StereoNoise(disparity_noise_px=options.disparity_noise_px,
                                        subpixel_bits=options.subpixel_bits,
                                        speckle_fraction=options.speckle_fraction,
                                        min_depth_m=rig.depth_min_m, max_depth_m=rig.depth_max_m)
        self._bank: NoiseBank | None = None
        self.last_timings: dict[str, float] = {}
        self.truth = WalkTruth(scenario=scenario, seed=self.seed,
                               staircases=self.scene.staircases, negative=self.scene.negative,
                               notes=self.notes, ledges=self.scene.ledges)

    # ------------------------------------------------------------------------------------
    @property
    def bank(self) -> NoiseBank:
        if self._bank is None:
            cam = self.rig.camera
            self._bank = NoiseBank(_rng(self.seed, 5), cam.height, cam.width)
        return self._bank

    def imu_between(self, t0_ns: int, t1_ns: int) -> tuple:
        """IMU samples with t0_ns < timestamp <= t1_ns."""
        a = int(np.searchsorted(self._imu_ns, t0_ns, side="right"))
        b = int(np.searchsorted(self._imu_ns, t1_ns, side="right"))
        return tuple(to_samples(self._imu_ns[a:b], self._imu_acc[a:b], self._imu_gyr[a:b]))

    def pose(self, k: int) -> np.ndarray:
        return self.trajectory.pose(float(self.frame_t_s[k]))

    def frame(self, k: int) -> tuple[FrameBundle, FrameTruth]:
        """Render frame ``k`` (independent of the others: frames can be made in any order)."""
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} out of range 0..{self.n_frames - 1}")
        opt = self.options
        cam = self.rig.camera
        rng = _rng(self.seed, 6, k)
        tm: dict[str, float] = {}
        c0 = time.perf_counter()
        t = float(self.frame_t_s[k])
        faces = self.scene.faces_at(t)
        T = self.pose(k)
        rl = rasterize(faces, T, cam)
        need_right = opt.render_right or opt.stereo == "sgbm"
        rr: Raster | None = None
        if need_right or opt.stereo == "model":
            Tr = T.copy()
            Tr[:3, 3] = T[:3, 3] + T[:3, 0] * cam.baseline_m
            rr = rasterize(faces, Tr, cam)
        c1 = time.perf_counter()
        tm["raster_ms"] = 1e3 * (c1 - c0)
        light = Lighting(self.scene.light_dir, self.scene.ambient, 1.0, self.scene.background)
        rad_l, _ = radiance(faces, rl, T, cam, light, opt.texture)
        # auto-exposure: bring the mean level to the target, with the exposure hunting of the
        # walk on top (the camera's AE is never exact)
        level = float(cv2.mean(rad_l[::4, ::4])[0])
        gain = float(np.clip(AE_TARGET / max(level, 1e-3), 0.25, 4.0) * self._exposure[k])
        bank = self.bank
        dn_l = exposed_dn(rad_l, cam, gain)  # also the noise-free image of the texture check
        left = dn_to_gray_u8(dn_l, bank.white(rng))
        right = None
        if need_right and rr is not None:
            rad_r = radiance_right(faces, rl, rr, rad_l, Tr, cam, light, opt.texture)
            right = to_gray_u8(rad_r, cam, bank.white(rng), gain=gain)
        c2 = time.perf_counter()
        tm["shade_ms"] = 1e3 * (c2 - c1)
        if opt.stereo == "sgbm":
            from assistant.sensing.stereo import depth_from_disparity, disparity_sgbm

            assert right is not None
            disp = disparity_sgbm(left, right, cam)
            depth = depth_from_disparity(disp, cam)
            out_of_range = (depth < self.rig.depth_min_m) | (depth > self.rig.depth_max_m)
            depth[out_of_range] = np.nan
            disp[out_of_range] = np.nan
        else:
            depth, disp = stereo_depth(rl.inv_z, rr.inv_z if rr is not None else None, dn_l, cam,
                                       self.stereo_noise, rng, bank)
        c3 = time.perf_counter()
        tm["depth_ms"] = 1e3 * (c3 - c2)
        rgb = (to_rgb_u8(rad_l * np.float32(gain), faces, rl, cam, bank.white(rng))
               if self.render_rgb else None)
        ts = int(self.frame_ns[k])
        prev = int(self.frame_ns[k - 1]) if k > 0 else T0_NS - 1
        c4 = time.perf_counter()
        tm["rgb_ms"] = 1e3 * (c4 - c3)
        imu = self.imu_between(prev, ts) if self.rig.has_imu else ()
        c5 = time.perf_counter()
        tm["imu_ms"] = 1e3 * (c5 - c4)
        fb = FrameBundle(index=k, timestamp_ns=ts, depth_m=depth, disparity_px=disp, left=left,
                         right=right if opt.render_right else None, rgb=rgb, imu=imu)
        ft = frame_truth(self.scene.staircases, T, rl.inv_z, cam, k, ts, inverse_depth=True,
                         body_xy=self.trajectory.body_xy[self.trajectory.index(t)],
                         ground_z=float(self.trajectory.ground_z[self.trajectory.index(t)]),
                         range_m=min(TRUTH_RANGE_M, self.rig.depth_max_m),
                         moving_edges=self._moving_edges(t))
        tm["truth_ms"] = 1e3 * (time.perf_counter() - c5)
        self.last_timings = tm
        return fb, ft

    def _moving_edges(self, t_s: float) -> dict[int, np.ndarray]:
        return {e.stair_id: e.edges_at(t_s) for e in self.scene.escalators}

    def frames(self) -> Iterator[tuple[FrameBundle, FrameTruth]]:
        """Frames in order; ``FrameBundle.imu`` holds the IMU samples since the previous frame
        (for frame 0: since the walk started)."""
        for k in range(self.n_frames):
            yield self.frame(k)

    def truths(self) -> list[FrameTruth]:
        """Per-frame truth without rendering images (one depth raster per frame)."""
        out = []
        cam = self.rig.camera
        for k in range(self.n_frames):
            t = float(self.frame_t_s[k])
            T = self.pose(k)
            d = rasterize(self.scene.faces_at(t), T, cam).depth()
            out.append(frame_truth(self.scene.staircases, T, d, cam, k, int(self.frame_ns[k]),
                                   body_xy=self.trajectory.body_xy[self.trajectory.index(t)],
                                   ground_z=float(self.trajectory.ground_z[
                                       self.trajectory.index(t)]),
                                   range_m=min(TRUTH_RANGE_M, self.rig.depth_max_m),
                                   moving_edges=self._moving_edges(t)))
        return out


def _steps_ahead(st: StaircaseTruth, body_xy: np.ndarray, ground_z: float) -> int:
    """Steps still to climb / descend for a walker whose feet are at ``body_xy``, ``ground_z``.

    Before the first nosing (along the flight's axis) all steps are ahead, past the last none;
    on the flight, the nosings above (up) / below (down) the feet by more than half a riser.
    """
    nos = np.array([s.nosing_world.mean(axis=0) for s in st.steps])
    if st.n_steps == 1:
        c = st.steps[0].corners_world
        td = (c[7] - c[4])[:2]  # from the nosing across its tread
        axis = td if st.direction == "up" else -td
    else:
        axis = nos[-1, :2] - nos[0, :2]
    axis = axis / max(float(np.linalg.norm(axis)), 1e-9)
    a = float(np.dot(np.asarray(body_xy)[:2] - nos[0, :2], axis))
    if a < 0:
        return st.n_steps
    a_last = float(np.dot(nos[-1, :2] - nos[0, :2], axis))
    if a > a_last + 0.6:
        return 0
    z = nos[:, 2]
    if st.direction == "up":
        return int(np.sum(z > ground_z + 0.5 * st.riser_m))
    return int(np.sum(z < ground_z + 0.5 * st.riser_m))


def _seg_dist_xy(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b[:2] - a[:2]
    t = np.clip(np.dot(p[:2] - a[:2], ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p[:2] - (a[:2] + t * ab)))


_LABEL: dict[str, SceneLabel] = {"escalator_up": "escalator_up",
                                 "escalator_down": "escalator_down"}


def frame_truth(staircases: tuple[StaircaseTruth, ...], T_world_cam: np.ndarray,
                depth_exact: np.ndarray, camera, index: int, timestamp_ns: int, *,
                body_xy: np.ndarray, ground_z: float, range_m: float = TRUTH_RANGE_M,
                moving_edges: dict[int, np.ndarray] | None = None,
                inverse_depth: bool = False) -> FrameTruth:
    """Per-frame ground truth.

    A staircase is *in view* when at least 3 points sampled along its step nosings project into
    the image unoccluded (the exact depth there is not nearer than the point); *in range* when
    one of those points is within ``range_m`` (camera depth). ``steps_ahead`` counts nosings above
    (up) / below (down) the walker's feet by more than half a riser; ``first_step_distance_m`` is
    the horizontal distance from the camera to the nosing of the first step still ahead. The
    label is the class of the nearest in-range staircase with steps ahead, else "none".
    ``depth_exact`` is the exact depth (m, NaN = nothing), or with ``inverse_depth=True`` the
    exact inverse depth (1/m, 0 = nothing) of the renderer's z-buffer.
    """
    R = T_world_cam[:3, :3]
    C = T_world_cam[:3, 3]
    H, W = depth_exact.shape
    inv_depth = depth_exact.dtype == np.float32 and inverse_depth
    in_view: list[int] = []
    in_range: list[int] = []
    dist: dict[int, float] = {}
    ahead: dict[int, int] = {}
    boxes: list[LabelBox] = []
    best: tuple[float, SceneLabel] | None = None
    for st in staircases:
        n_ahead = _steps_ahead(st, body_xy, ground_z)
        ahead[st.id] = n_ahead
        if n_ahead > 0:
            first = st.steps[st.n_steps - n_ahead]
            dist[st.id] = _seg_dist_xy(C, first.nosing_world[0], first.nosing_world[1])
        n_s = int(np.clip(st.width_m / 0.1, 9, 300))
        s = np.linspace(0.01, 0.99, n_s)
        edges = [step.nosing_world for step in st.steps]
        if moving_edges is not None and st.id in moving_edges:
            edges = list(moving_edges[st.id])
        if not edges:
            continue
        pts = np.concatenate([a[None] * (1 - s[:, None]) + b[None] * s[:, None]
                              for a, b in edges])
        pc = (pts - C) @ R
        z = pc[:, 2]
        ok = z > 0.1
        u = np.where(ok, camera.fx * pc[:, 0] / np.where(ok, z, 1) + camera.cx, -1)
        v = np.where(ok, camera.fy * pc[:, 1] / np.where(ok, z, 1) + camera.cy, -1)
        ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
        ok &= (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
        dz = np.full(z.shape, np.nan)
        if inv_depth:  # given 1/z (0 = nothing): only the sampled pixels are inverted
            iz = depth_exact[vi[ok], ui[ok]].astype(np.float64)
            with np.errstate(divide="ignore"):
                dz[ok] = np.where(iz > 0, 1.0 / np.maximum(iz, 1e-12), np.nan)
        else:
            dz[ok] = depth_exact[vi[ok], ui[ok]]
        vis = ok & ~(dz < z - 0.05 - 0.02 * z)  # NaN (nothing there) counts as not occluded
        if int(vis.sum()) < 3:
            continue
        in_view.append(st.id)
        if float(z[vis].min()) <= range_m:
            in_range.append(st.id)
            if n_ahead > 0:
                lab: SceneLabel = _LABEL.get(st.kind, st.direction)  # type: ignore[assignment]
                d0 = dist[st.id]
                if best is None or d0 < best[0]:
                    best = (d0, lab)
        cs = np.concatenate([step.corners_world for step in st.steps])
        cc = (cs - C) @ R
        cz = cc[:, 2]
        okc = cz > 0.1
        if okc.sum() >= 2:
            cu = camera.fx * cc[okc, 0] / cz[okc] + camera.cx
            cv = camera.fy * cc[okc, 1] / cz[okc] + camera.cy
            box = (float(np.clip(cu.min(), 0, W - 1)), float(np.clip(cv.min(), 0, H - 1)),
                   float(np.clip(cu.max(), 0, W - 1)), float(np.clip(cv.max(), 0, H - 1)))
            if box[2] > box[0] and box[3] > box[1]:
                boxes.append(LabelBox(_LABEL.get(st.kind, st.direction), *box))
    g = R.T @ np.array([0.0, 0.0, -1.0])
    return FrameTruth(index=index, timestamp_ns=timestamp_ns, pose_world_cam=T_world_cam.copy(),
                      gravity_cam=g, in_view=tuple(in_view), in_range=tuple(in_range),
                      first_step_distance_m=dist, steps_ahead=ahead,
                      label=best[1] if best is not None else "none", boxes=tuple(boxes))


def make_walk(scenario: str, seed: int, rig: Rig | None = None,
              options: SimOptions | None = None) -> SimulatedWalk:
    """Build a simulated walk (scene, trajectory, IMU); frames are rendered on iteration.

    ``rig`` defaults to the "oakd-helmet" profile; ``options.fps`` / ``imu_rate_hz`` set the
    rates (the rig's are used for nothing else).
    """
    if rig is None:
        from assistant.settings import load_rig

        rig = load_rig("oakd-helmet")
    options = options or SimOptions()
    if options.render_rgb is None and not rig.has_rgb:
        options = replace(options, render_rgb=False)
    return SimulatedWalk(scenario, seed, rig, options)


def write_walk(out: str | Path, scenario: str, seed: int, rig: Rig | None = None,
               options: SimOptions | None = None, overwrite: bool = False) -> Path:
    """Generate a walk and write it (frames + truth) with the project's WalkWriter."""
    from assistant.sensing.walk import WalkWriter

    walk = make_walk(scenario, seed, rig, options)
    streams = ["depth", "left"]
    if walk.options.render_right:
        streams.append("right")
    if walk.render_rgb:
        streams.append("rgb")
    out = Path(out)
    with WalkWriter(out, walk.rig, source="simulator", streams=tuple(streams),
                    notes=walk.notes, extra={"scenario": scenario, "seed": seed,
                                             "options": _options_dict(walk.options),
                                             "t0_ns": T0_NS},
                    overwrite=overwrite) as w:
        for fb, ft in walk.frames():
            w.add_frame(fb, ft)
        w.set_walk_truth(walk.truth)
    return out


def _options_dict(o: SimOptions) -> dict:
    from dataclasses import asdict

    return {k: v for k, v in asdict(o).items() if v is not None}
