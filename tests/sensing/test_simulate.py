"""Simulator tests: geometry, sensor model, motion, IMU and determinism (issue 3).

They check numbers against independent computations (ray-box slabs, Z^2 law, gravity), on small
images and short walks to stay fast.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from assistant.sensing.simulate import SCENARIOS, SimOptions, make_walk, render_depth
from assistant.sensing.simulate.imu import synthesize_imu
from assistant.sensing.simulate.motion import DENSE_HZ, G, Pause, Walk, build_trajectory
from assistant.sensing.simulate.noise import (
    NoiseBank,
    StereoNoise,
    expected_depth_sigma,
    stereo_depth,
)
from assistant.sensing.simulate.render import rasterize
from assistant.sensing.simulate.scene import (
    Placement,
    SceneBuilder,
    StairSpec,
    add_floor,
    add_stair_down,
    add_stair_up,
)
from assistant.settings import load_rig
from assistant.types import CameraModel

NEGATIVES = {"corridor", "shelving", "tiles", "crossing", "ramp", "ladder", "benches",
             "furniture"}


@pytest.fixture(scope="module")
def small_rig():
    rig = load_rig("oakd-helmet")
    return replace(rig, camera=rig.camera.scaled(160, 100))


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_cam for a camera at ``eye`` looking at ``target`` (world z up, image y down)."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], 1)
    T[:3, 3] = eye
    return T


# ------------------------------------------------------------------------------------------
# geometry
# ------------------------------------------------------------------------------------------


def _slab_depth(o: np.ndarray, d: np.ndarray, boxes: list[tuple[Placement, np.ndarray,
                                                                 np.ndarray]]) -> float:
    """Nearest ray parameter t of the ray o + t d hitting any box (slab method), independent of
    the renderer (Kay and Kajiya 1986)."""
    best = np.inf
    for place, lo, hi in boxes:
        R = place.R
        ol = R.T @ (o - np.asarray(place.origin))
        dl = R.T @ d
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - ol) / dl
            t2 = (hi - ol) / dl
        tmin = np.nanmax(np.minimum(t1, t2))
        tmax = np.nanmin(np.maximum(t1, t2))
        if tmax >= max(tmin, 0.0) and tmin > 0:
            best = min(best, tmin)
    return best


def test_depth_equals_ray_box_intersection():
    rng = np.random.default_rng(1)
    b = SceneBuilder(rng)
    boxes = []
    for _ in range(6):
        place = Placement((rng.uniform(-2, 2), rng.uniform(3, 8), 0.0), rng.uniform(-1, 1))
        lo = np.array([-rng.uniform(0.2, 0.8), -rng.uniform(0.2, 0.8), 0.0])
        hi = np.array([rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), rng.uniform(0.3, 2.0)])
        b.box(place, tuple(lo), tuple(hi), "concrete")
        boxes.append((place, lo, hi))
    floor = (Placement(), np.array([-10.0, -2.0, -0.2]), np.array([10.0, 20.0, 0.0]))
    add_floor(b, floor[0], (-10, 10), (-2, 20), 0.0)
    boxes.append(floor)
    scene = b.build("t", True)
    cam = CameraModel(200.0, 200.0, 80.0, 50.0, 160, 100, 0.075)
    T = look_at(np.array([0.3, 0.0, 1.6]), np.array([0.0, 5.0, 0.5]))
    depth = render_depth(scene, T, cam)
    face = rasterize(scene.faces, T, cam).face
    R, C = T[:3, :3], T[:3, 3]
    checked = 0
    for v in range(2, cam.height - 2, 3):
        for u in range(2, cam.width - 2, 3):
            if len(np.unique(face[v - 1:v + 2, u - 1:u + 2])) != 1:
                continue  # pixel coverage at a face border is the rasteriser's decision
            ray_c = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
            t = _slab_depth(C, R @ ray_c, boxes)
            if not np.isfinite(t):
                assert np.isnan(depth[v, u])
                continue
            assert depth[v, u] == pytest.approx(t, rel=2e-5, abs=1e-5)  # z = t for ray_c.z = 1
            checked += 1
    assert checked > 500


def test_stair_truth_matches_scene():
    rng = np.random.default_rng(2)
    b = SceneBuilder(rng)
    spec = StairSpec(n_steps=7, riser_m=0.17, tread_m=0.29, width_m=1.5, nosing_m=0.02)
    place = Placement((0.5, 4.0, 0.0), 0.3)
    add_floor(b, Placement(), (-10, 10), (-5, 15), 0.0)
    st = add_stair_up(b, place, spec, 0, top_len_m=2.0)
    scene = b.build("t", False)
    assert st.n_steps == 7 and st.riser_m == 0.17 and st.tread_m == 0.29
    # walk the axis and count the levels of the walkable surface: one riser per step
    s = np.linspace(-1.0, 6 * 0.29 + 1.5, 2000)
    pts = place.point(np.stack([np.zeros_like(s), s, np.zeros_like(s)], 1))[:, :2]
    g = scene.ground_height(pts)
    jumps = np.diff(g)
    big = jumps[np.abs(jumps) > 0.01]
    assert len(big) == st.n_steps
    assert np.allclose(big, spec.riser_m, atol=1e-9)
    # nosings: each at i * riser, one tread apart horizontally, width long
    for i, step in enumerate(st.steps, start=1):
        assert step.nosing_world[:, 2] == pytest.approx([i * 0.17, i * 0.17])
        assert np.linalg.norm(step.nosing_world[1] - step.nosing_world[0]) == pytest.approx(1.5)
        # the surface just behind the nosing is the tread at that height
        mid = step.nosing_world.mean(0)
        behind = mid[:2] + 0.05 * (place.R @ [0, 1, 0])[:2]
        assert scene.ground_height(behind[None])[0] == pytest.approx(i * 0.17)
    d = np.diff(np.array([s.nosing_world.mean(0) for s in st.steps]), axis=0)
    assert np.allclose(np.linalg.norm(d[:, :2], axis=1), 0.29)


def test_down_stair_truth_matches_scene():
    rng = np.random.default_rng(3)
    b = SceneBuilder(rng)
    spec = StairSpec(n_steps=5, riser_m=0.15, tread_m=0.32, width_m=1.2)
    place = Placement((0.0, 3.0, 0.0), -0.2)
    add_floor(b, place, (-6, 6), (-6, 0.0), 0.0)
    st = add_stair_down(b, place, spec, 0)
    scene = b.build("t", False)
    assert st.direction == "down"
    s = np.linspace(-1.0, 4 * 0.32 + 1.0, 2000)
    pts = place.point(np.stack([np.zeros_like(s), s, np.zeros_like(s)], 1))[:, :2]
    big = np.diff(scene.ground_height(pts))
    big = big[np.abs(big) > 0.01]
    assert len(big) == 5 and np.allclose(big, -0.15)
    # rendering from above: the depth at the projected nosing is the nosing's depth
    T = look_at(place.point(np.array([0.0, -2.0, 1.7])), place.point(np.array([0.0, 1.0, -0.5])))
    cam = CameraModel(300.0, 300.0, 160.0, 100.0, 320, 200, 0.075)
    depth = render_depth(scene, T, cam)
    for step in st.steps[:3]:
        p = step.nosing_world.mean(0) + np.array([0, 0, 0.0]) - 0.01 * (place.R @ [0, 1, 0])
        pc = T[:3, :3].T @ (p - T[:3, 3])
        u = int(round(cam.fx * pc[0] / pc[2] + cam.cx))
        v = int(round(cam.fy * pc[1] / pc[2] + cam.cy))
        assert depth[v, u] == pytest.approx(pc[2], abs=0.03)


def test_scenario_truth_dims_and_steps(small_rig):
    for name in ("climb-up", "descend", "approach-up", "approach-down", "two-flights-landing"):
        for seed in (0, 1):
            w = make_walk(name, seed, small_rig, SimOptions(duration_s=1.0))
            assert w.truth.staircases, name
            for st in w.truth.staircases:
                assert 0.10 <= st.riser_m <= 0.22 and 0.22 <= st.tread_m <= 0.40
                assert 0.8 <= st.width_m <= 4.0 and 1 <= st.n_steps <= 20
                z = np.array([s.nosing_world[:, 2].mean() for s in st.steps])
                sign = 1 if st.direction == "up" else -1
                assert np.allclose(np.diff(z), sign * st.riser_m)


def test_negatives_have_no_staircase(small_rig):
    for name in NEGATIVES:
        w = make_walk(name, 0, small_rig, SimOptions(duration_s=0.5))
        assert w.truth.negative and not w.truth.staircases


# ------------------------------------------------------------------------------------------
# walks: approach, traversal, gait
# ------------------------------------------------------------------------------------------


def test_approach_and_climb_distances(small_rig):
    opts = SimOptions(fps=5.0, render_right=False)
    w = make_walk("approach-up", 4, small_rig, opts)
    tr = w.truths()
    d0 = tr[0].first_step_distance_m[0]
    assert 4.5 <= d0 <= 10.5  # start 5-10 m from the first step (camera is ahead of the feet)
    assert tr[-1].first_step_distance_m[0] < 0.8
    assert tr[-1].steps_ahead[0] == w.truth.staircases[0].n_steps
    assert tr[-1].label == "up"
    w = make_walk("climb-up", 5, small_rig, opts)
    tr = w.truths()
    assert 2.5 <= tr[0].first_step_distance_m[0] <= 8.5
    ahead = [t.steps_ahead[0] for t in tr]
    assert ahead[0] == w.truth.staircases[0].n_steps and ahead[-1] == 0
    assert all(a >= b for a, b in zip(ahead, ahead[1:], strict=False))  # monotone
    assert set(range(ahead[0] + 1)) == set(ahead)  # every step is passed
    # the walker really is on top: camera height ~ flight height + mount height
    top = w.truth.staircases[0].n_steps * w.truth.staircases[0].riser_m
    assert w.pose(w.n_frames - 1)[2, 3] == pytest.approx(top + small_rig.mount.height_m, abs=0.1)


def test_gait_bob_at_step_frequency():
    rig = load_rig("oakd-helmet")
    rng = np.random.default_rng(0)
    b = SceneBuilder(rng)
    add_floor(b, Placement(), (-5, 5), (-5, 40), 0.0)
    scene = b.build("flat", True)
    tr = build_trajectory(scene, [Pause(1.0), Walk(((0.0, 0.0), (0.0, 30.0)), (1.2,))],
                          rig.mount, np.random.default_rng(1))
    t = tr.t_s
    sel = (t > 4.0) & (t < t[-1] - 4.0)
    z = tr.pos[sel, 2] - rig.mount.height_m
    z = z - z.mean()
    f = np.fft.rfftfreq(len(z), 1 / DENSE_HZ)
    peak = f[np.argmax(np.abs(np.fft.rfft(z)))]
    assert 1.5 <= peak <= 2.1
    p2p = np.percentile(z, 99) - np.percentile(z, 1)
    assert 0.015 <= p2p <= 0.045
    # standing still: no bob
    still = tr.pos[(t > 0.2) & (t < 0.8), 2]
    assert np.ptp(still) < 0.003


def test_helmet_and_chest_differ():
    rng = np.random.default_rng(0)
    b = SceneBuilder(rng)
    add_floor(b, Placement(), (-5, 5), (-5, 40), 0.0)
    scene = b.build("flat", True)
    plan = [Pause(1.0), Walk(((0.0, 0.0), (0.0, 10.0)), (1.2,))]
    h = build_trajectory(scene, plan, load_rig("oakd-helmet").mount, np.random.default_rng(1))
    c = build_trajectory(scene, plan, load_rig("oakd-chest").mount, np.random.default_rng(1))
    assert h.pos[500, 2] == pytest.approx(1.75, abs=0.01)
    assert c.pos[500, 2] == pytest.approx(1.35, abs=0.01)
    pitch_h = np.degrees(np.arcsin(-h.R[500, 2, 2]))
    pitch_c = np.degrees(np.arcsin(-c.R[500, 2, 2]))
    assert pitch_h > pitch_c + 5  # helmet 30 deg nominal, chest 20 deg


# ------------------------------------------------------------------------------------------
# IMU
# ------------------------------------------------------------------------------------------


def test_accelerometer_at_rest_reads_gravity(small_rig):
    # a rotated IMU mount: R_cam_imu = 90 degrees about the camera's z axis
    Rci = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rig = replace(small_rig, imu_to_cam=tuple(Rci.ravel()))
    w = make_walk("approach-up", 7, rig, SimOptions(duration_s=0.9))
    acc = []
    grav = []
    for fb, ft in w.frames():
        acc += [s.accel_mps2 for s in fb.imu]
        grav.append(ft.gravity_cam)
    acc = np.array(acc)
    assert len(acc) > 150  # 200 Hz
    mean = acc.mean(0)
    assert np.linalg.norm(mean) == pytest.approx(G, abs=0.15)
    # specific force points up: -gravity, expressed in the IMU frame
    g_imu = Rci.T @ np.mean(grav, 0)
    assert mean / np.linalg.norm(mean) @ (-g_imu / np.linalg.norm(g_imu)) > np.cos(
        np.radians(1.5))
    # exact model (no noise): exactly 9.80665 m/s^2 along -gravity on a still trajectory
    tr = w.trajectory
    i = np.arange(100, 700)
    tr_still = replace(tr, pos=np.repeat(tr.pos[i[:1]], len(tr.t_s), 0),
                       R=np.repeat(tr.R[i[:1]], len(tr.t_s), 0),
                       accel_world=np.zeros_like(tr.accel_world),
                       omega_cam=np.zeros_like(tr.omega_cam))
    f, g = synthesize_imu(tr_still, i / DENSE_HZ, Rci, None, np.random.default_rng(0))
    expect = Rci.T @ (tr.R[i[0]].T @ np.array([0.0, 0.0, G]))
    assert np.allclose(f, expect, atol=1e-9) and np.allclose(g, 0.0)


def test_gyro_integrates_to_the_pose_change(small_rig):
    from scipy.spatial.transform import Rotation

    w = make_walk("climb-up", 3, small_rig, SimOptions(duration_s=6.0, render_right=False))
    tr = w.trajectory
    t = np.arange(2.0, 4.0, 1 / 400)
    _, gyr = synthesize_imu(tr, t, small_rig.R_cam_imu, None, np.random.default_rng(0))
    R = np.eye(3)
    for om in gyr[:-1]:
        R = R @ Rotation.from_rotvec(om / 400).as_matrix()
    R_true = tr.pose(t[0])[:3, :3].T @ tr.pose(t[-1])[:3, :3]
    err = np.degrees(np.linalg.norm(Rotation.from_matrix(R.T @ R_true).as_rotvec()))
    moved = np.degrees(np.linalg.norm(Rotation.from_matrix(R_true).as_rotvec()))
    assert moved > 1.0 and err < 0.05 * moved + 0.05


def test_imu_timestamps_on_frame_clock(small_rig):
    w = make_walk("tiles", 1, small_rig, SimOptions(duration_s=1.5, imu_rate_hz=100.0))
    prev = None
    counts = []
    for fb, _ in w.frames():
        ts = [s.timestamp_ns for s in fb.imu]
        assert all(t <= fb.timestamp_ns for t in ts)
        if prev is not None:
            assert all(t > prev for t in ts)
            counts.append(len(ts))
        prev = fb.timestamp_ns
    assert np.mean(counts) == pytest.approx(100.0 / 15.0, rel=0.1)


# ------------------------------------------------------------------------------------------
# depth model
# ------------------------------------------------------------------------------------------


def test_depth_noise_grows_with_distance_squared():
    cam = CameraModel(441.25, 441.25, 80.0, 50.0, 160, 100, 0.075)
    sigma = 0.2
    noise = StereoNoise(disparity_noise_px=sigma, subpixel_bits=3, min_depth_m=0.2,
                        max_depth_m=20.0)
    bank = NoiseBank(np.random.default_rng(0), cam.height, cam.width)
    rng = np.random.default_rng(1)
    Zs = np.array([1.0, 2.0, 3.0, 4.5, 6.0, 8.0])
    stds = []
    for Z in Zs:
        iz = np.full((cam.height, cam.width), 1.0 / Z, np.float32)
        errs = []
        for _ in range(20):
            d, _ = stereo_depth(iz, iz, None, cam, noise, rng, bank)
            errs.append(d[np.isfinite(d)] - Z)
        stds.append(np.std(np.concatenate(errs)))
    stds = np.array(stds)
    slope = np.polyfit(np.log(Zs), np.log(stds), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.15)
    k = np.sum(stds * Zs ** 2) / np.sum(Zs ** 4)  # least squares sigma_Z = k Z^2
    k_expect = float(expected_depth_sigma(1.0, cam, noise))
    assert k == pytest.approx(k_expect, rel=0.12)
    # a smaller sigma gives proportionally less noise (configurable)
    d, _ = stereo_depth(np.full((cam.height, cam.width), 0.25, np.float32), None, None, cam,
                        replace(noise, disparity_noise_px=0.05), rng, bank)
    assert np.nanstd(d) < 0.5 * stds[Zs.tolist().index(4.5)] * (16 / 4.5 ** 2) + 0.05


def test_invalid_depth_where_a_matcher_fails():
    cam = CameraModel(200.0, 200.0, 80.0, 50.0, 160, 100, 0.075)
    bank = NoiseBank(np.random.default_rng(0), cam.height, cam.width)
    rng = np.random.default_rng(1)
    noise = StereoNoise(min_depth_m=0.35, max_depth_m=10.0)
    H, W = cam.height, cam.width
    # a near box in front of a wall: left half wall at 4 m, a block at 1 m in the middle
    iz = np.full((H, W), 0.25, np.float32)
    iz[30:70, 60:100] = 1.0
    iz[:, :10] = 1 / 15.0  # beyond range
    # the right view sees the block shifted left by d = fB/Z = 15 px
    izr = np.full((H, W), 0.25, np.float32)
    izr[30:70, 45:85] = 1.0
    izr[:, :10] = 1 / 15.0
    tex = np.random.default_rng(2).uniform(0, 200, (H, W)).astype(np.float32)
    tex[80:, 100:] = 120.0  # a flat, textureless patch
    d, disp = stereo_depth(iz, izr, tex, cam, noise, rng, bank)
    assert np.isnan(d[:, :10]).all()  # beyond range
    # occlusion: wall pixels left of the block map to u - 3.75 px in the right view, where the
    # block (u - 15 px) hides them: u in [49, 59]
    assert np.isnan(d[35:65, 50:59]).mean() > 0.9
    assert np.isfinite(d[35:65, 103:112]).mean() > 0.9  # right of the block: visible in both
    assert np.isfinite(d[35:65, 62:98]).mean() > 0.9  # the block itself
    assert np.isnan(d[85:, 110:]).mean() > 0.9  # low texture
    assert np.isnan(d[29:31, 60:100]).all()  # the border of the depth jump
    speck = replace(noise, speckle_fraction=0.02)
    d2, _ = stereo_depth(np.full((H, W), 0.25, np.float32), None, None, cam, speck, rng, bank)
    out = np.abs(d2 - 4.0) > 0.5
    assert 0.005 < out.mean() < 0.06


def test_sgbm_on_rendered_pair(small_rig):
    pytest.importorskip("cv2")
    from assistant.sensing.stereo import depth_from_disparity, disparity_sgbm

    rig = load_rig("oakd-helmet")
    rig = replace(rig, camera=rig.camera.scaled(320, 200))
    w = make_walk("tiles", 2, rig, SimOptions(duration_s=0.5, stereo="sgbm"))
    fb, ft = w.frame(3)
    exact = render_depth(w.scene, w.pose(3), rig.camera)
    ok = np.isfinite(fb.depth_m) & np.isfinite(exact) & (exact < 5)
    assert ok.mean() > 0.3
    fbase = rig.camera.fx * rig.camera.baseline_m
    err = fbase / fb.depth_m[ok] - fbase / exact[ok]  # disparity error, px
    # SGBM on the slanted floor: a small negative bias (~0.2 px) and ~0.2 px spread
    assert abs(np.median(err)) < 0.35 and np.median(np.abs(err - np.median(err))) < 0.4
    disp = disparity_sgbm(fb.left, fb.right, rig.camera)
    m = np.isfinite(fb.depth_m)  # the frame also applies the rig's range limits
    assert np.allclose(depth_from_disparity(disp, rig.camera)[m], fb.depth_m[m])


# ------------------------------------------------------------------------------------------
# scenarios and determinism
# ------------------------------------------------------------------------------------------


def test_every_scenario_renders(small_rig):
    assert len(SCENARIOS) >= 18
    rig = replace(small_rig, has_imu=False)
    for name in SCENARIOS:
        w = make_walk(name, 11, rig, SimOptions(duration_s=0.4))
        fb, ft = w.frame(w.n_frames - 1)
        assert fb.left.shape == (100, 160) and fb.left.dtype == np.uint8
        assert fb.depth_m.dtype == np.float32 and np.isfinite(fb.depth_m).mean() > 0.2, name
        assert fb.rgb is not None and fb.rgb.shape == (100, 160, 3)
        assert np.allclose(ft.gravity_cam, ft.pose_world_cam[:3, :3].T @ [0, 0, -1])
        assert fb.left.std() > 3, name  # textured, not blank


def _digest(walk, frames) -> str:
    h = hashlib.sha256()
    for k in frames:
        fb, ft = walk.frame(k)
        for a in (fb.depth_m, fb.left, fb.right, fb.rgb):
            h.update(np.ascontiguousarray(a).tobytes())
        for s in fb.imu:
            h.update(repr(s).encode())
        h.update(repr((ft.label, ft.in_view, ft.steps_ahead, ft.first_step_distance_m)).encode())
        h.update(ft.pose_world_cam.tobytes())
    return h.hexdigest()


def test_same_seed_same_bytes(small_rig):
    o = SimOptions(duration_s=2.0)
    a = _digest(make_walk("escalator-up", 5, small_rig, o), [0, 7, 20])
    b = _digest(make_walk("escalator-up", 5, small_rig, o), [0, 7, 20])
    c = _digest(make_walk("escalator-up", 6, small_rig, o), [0, 7, 20])
    assert a == b and a != c
    # frames are independent of the order they are made in
    w = make_walk("escalator-up", 5, small_rig, o)
    w.frame(20)
    assert _digest(w, [0, 7, 20]) == a


def test_write_walk_same_seed_same_bytes(tmp_path, small_rig):
    walk_mod = pytest.importorskip("assistant.sensing.walk")
    from assistant.sensing.simulate import write_walk

    o = SimOptions(duration_s=0.7)
    p1 = write_walk(tmp_path / "a", "kerb", 3, small_rig, o)
    p2 = write_walk(tmp_path / "b", "kerb", 3, small_rig, o)

    def files(p):
        return {f.relative_to(p).as_posix(): f.read_bytes() for f in sorted(p.rglob("*"))
                if f.is_file() and f.name != "meta.json"}

    f1, f2 = files(p1), files(p2)
    assert f1.keys() == f2.keys() and len(f1) > 10
    assert all(f1[k] == f2[k] for k in f1)
    r = walk_mod.WalkReader(p1)
    assert len(r) == make_walk("kerb", 3, small_rig, o).n_frames
    assert r.walk_truth is not None and r.walk_truth.staircases[0].riser_m > 0.09
    fb = r.frame(2)
    fb2, _ = make_walk("kerb", 3, small_rig, o).frame(2)
    assert np.array_equal(fb.left, fb2.left)


def test_escalator_steps_move(small_rig):
    w = make_walk("escalator-up", 2, small_rig, SimOptions(duration_s=0.5))
    esc = w.scene.escalators[0]
    st = w.truth.staircases[0]
    assert st.kind == "escalator_up" and 0.3 <= st.escalator_speed_mps <= 0.75
    e0 = esc.edges_at(0.0)
    dt = 0.1
    e1 = esc.edges_at(dt)
    # the same edges (in the incline) moved up the incline by speed * dt
    moved = e1[:, 0, :] - e0[: len(e1), 0, :]
    med = np.median(np.linalg.norm(moved, axis=1))
    assert med == pytest.approx(esc.speed_mps * dt, rel=0.1)


@pytest.mark.parametrize("name", ["escalator-up", "escalator-down", "mixed-walk"])
def test_no_unlabelled_hole_beside_an_escalator(small_rig, name):
    """The floor beside an escalator's entry goes on at the entry level (a hole there is a real
    drop with no ground truth: the detector would rightly call it a kerb)."""
    w = make_walk(name, 1, small_rig, SimOptions(duration_s=0.2))
    assert w.scene.escalators
    for esc in w.scene.escalators:
        p, half = esc.place, esc.width_m / 2
        z_entry = float(p.origin[2])  # the entry comb is at the local z = 0
        for sx in (-1.0, 1.0):
            for y in (-0.5, 0.3, 1.0, 2.0):  # before and past the entry comb
                for off in (0.4, 1.5, 2.8):
                    xy = p.point(np.array([sx * (half + off), y, 0.0]))[:2]
                    g = w.scene.ground_height(xy[None], below_z=z_entry + 0.5)[0]
                    assert g == pytest.approx(z_entry, abs=0.01), (name, esc.stair_id, sx, y,
                                                                   off, g)


def test_real_head_motion_drives_the_camera(small_rig):
    from assistant.errors import WalkFormatError
    from tests.conftest import real_data

    trace = real_data("kit-egomotion") / "vo_durlachBahnhof760.txt"
    opts = SimOptions(duration_s=4.0, head_motion=str(trace))
    w = make_walk("tiles", 0, small_rig, opts)
    from scipy.ndimage import gaussian_filter1d
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(w.trajectory.R).as_rotvec()
    hp = rv - gaussian_filter1d(rv, 1000.0, axis=0, mode="nearest")
    wiggle = np.degrees(hp.std(0))
    assert np.all(wiggle < 8.0) and wiggle.max() > 0.5  # real head sway: a few degrees
    with pytest.raises(WalkFormatError):
        make_walk("tiles", 0, small_rig, replace(opts, head_motion=str(trace.parent / "nope")))


def test_bad_options_and_scenario_are_refused(small_rig):
    with pytest.raises(ValueError, match="disparity_noise_px"):
        SimOptions(disparity_noise_px=-1.0)
    with pytest.raises(ValueError, match="stereo"):
        SimOptions(stereo="magic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown scenario"):
        make_walk("moonwalk", 0, small_rig)


def _seeds(name: str) -> tuple[int, ...]:
    return (2, 8) if name.startswith("escalator") or name == "ramp" else (3,)


@pytest.fixture(scope="module")
def all_walks(small_rig):
    """Every scenario (two seeds for escalators and the ramp), small images, with IMU: only the
    trajectory and IMU are used."""
    opts = SimOptions(render_right=False, render_rgb=False)
    return {(name, seed): make_walk(name, seed, small_rig, opts)
            for name in SCENARIOS for seed in _seeds(name)}


def test_walker_never_falls_or_climbs_more_than_a_step(all_walks):
    """The feet follow the walkable surfaces: between 20 ms samples the ground under the walker
    changes by at most one riser (0.22 m), on every scenario (catches walking through a gap, off
    an edge, or onto an escalator without riding it)."""
    for (name, seed), w in all_walks.items():
        g = w.trajectory.ground_z[::20]
        assert np.all(np.isfinite(g)), name
        assert np.abs(np.diff(g)).max() <= 0.221, (name, seed)


def test_mixed_walk_lasts_minutes_through_ten_structures(all_walks):
    """Issue 3: "a few minutes through several of them"."""
    w = all_walks[("mixed-walk", 3)]
    assert w.trajectory.duration_s >= 180.0
    kinds = {(st.kind, st.direction) for st in w.truth.staircases}
    assert len(w.truth.staircases) == 10 and len(kinds) == 4  # up, down, escalator up / down


MAX_RATE_DPS = 200.0  # a walking head: yaw/pitch rates stay well below this
MAX_ANG_ACC_DPS2 = 3000.0
MAX_SPEED_MPS = 2.5
MAX_ACC_MPS2 = 20.0  # heel-strike transients are 1.5-5 m/s^2


def _rot_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) of one (3, 3) or many (N, 3, 3) rotation matrices."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


def check_motion_is_continuous(w) -> None:  # noqa: ANN001
    """A head cannot jump: bounded angular rate and acceleration and bounded speed and
    acceleration on the dense trajectory; per frame, the rotation between consecutive poses is
    at most MAX_RATE x dt, and integrating the walk's own gyroscope samples over the frame
    interval gives the pose change (the IMU and the poses agree; a pose jump between two IMU
    samples would show as a large residual)."""
    from scipy.spatial.transform import Rotation

    tr = w.trajectory
    tag = (w.scenario, w.seed)
    # dense: rotation between consecutive samples, and the rates the IMU is made from
    step = _rot_deg(np.einsum("nji,njk->nik", tr.R[:-1], tr.R[1:])) * DENSE_HZ
    assert step.max() < MAX_RATE_DPS, (tag, step.max(), step.argmax() / DENSE_HZ)
    om = np.degrees(np.linalg.norm(tr.omega_cam, axis=1))
    assert om.max() < MAX_RATE_DPS, (tag, om.max())
    alpha = np.degrees(np.linalg.norm(np.gradient(tr.omega_cam, 1 / DENSE_HZ, axis=0), axis=1))
    assert alpha.max() < MAX_ANG_ACC_DPS2, (tag, alpha.max(), alpha.argmax() / DENSE_HZ)
    v = np.linalg.norm(np.diff(tr.pos, axis=0), axis=1) * DENSE_HZ
    assert v.max() < MAX_SPEED_MPS, (tag, v.max(), v.argmax() / DENSE_HZ)
    acc = np.linalg.norm(tr.accel_world, axis=1)
    assert acc.max() < MAX_ACC_MPS2, (tag, acc.max(), acc.argmax() / DENSE_HZ)
    # per frame: poses and gyro
    Rci = w.rig.R_cam_imu
    T = np.stack([w.pose(k) for k in range(w.n_frames)])
    dt = np.diff(w.frame_ns) * 1e-9
    rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    per_frame = _rot_deg(rel)
    assert np.all(per_frame <= MAX_RATE_DPS * dt), (tag, per_frame.max())
    assert np.all(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) <= MAX_SPEED_MPS * dt)
    ts, gyr = w._imu_ns, w._imu_gyr @ Rci.T  # gyro in the camera frame
    worst = 0.0
    for k in range(1, w.n_frames):
        a = int(np.searchsorted(ts, w.frame_ns[k - 1], side="right"))
        b = int(np.searchsorted(ts, w.frame_ns[k], side="right"))
        assert b > a, (tag, k, "no IMU sample in a frame interval")
        # each sample's rate covers the time since the previous one; the last one's rate runs on
        # to the frame time
        edges = np.concatenate([[w.frame_ns[k - 1]], ts[a:b], [w.frame_ns[k]]]) * 1e-9
        rates = np.concatenate([gyr[a:b], gyr[b - 1:b]])
        rv = rates * np.diff(edges)[:, None]
        Rint = np.eye(3)
        for r in Rotation.from_rotvec(rv).as_matrix():
            Rint = Rint @ r
        worst = max(worst, float(_rot_deg(Rint.T @ rel[k - 1])))
    assert worst < 0.25, (tag, worst)


def test_motion_is_continuous_and_matches_the_gyro(all_walks):
    """Every scenario: no jumps in orientation or position, and the simulated gyroscope
    integrates to the pose change of every frame (the bug this catches: a 10-12 deg orientation
    step within one frame that the gyro did not see)."""
    for w in all_walks.values():
        check_motion_is_continuous(w)


@pytest.mark.slow
@pytest.mark.parametrize(("mount", "seeds"), [("oakd-helmet", (0, 1)), ("oakd-chest", (2, 3))])
def test_motion_is_continuous_many_seeds(mount, seeds):
    """Every scenario on four more seeds, two per mount (the motion does not depend on the
    image size, so the camera is shrunk)."""
    rig = load_rig(mount)
    rig = replace(rig, camera=rig.camera.scaled(160, 100))
    opts = SimOptions(render_right=False, render_rgb=False)
    for name in SCENARIOS:
        for seed in seeds:
            check_motion_is_continuous(make_walk(name, seed, rig, opts))


def test_escalator_edges_follow_from_snapshot_and_speed(small_rig):
    """Consumers of a written walk can place the moving steps from the walk-level truth (t = 0
    snapshot + speed): that reconstruction matches the simulator's own moving edges."""
    from assistant.commands.draw import moving_escalator_edges

    for name in ("escalator-up", "escalator-down"):
        w = make_walk(name, 4, replace(small_rig, has_imu=False), SimOptions(duration_s=0.5))
        esc = w.scene.escalators[0]
        for t in (0.0, 0.37, 5.2):
            sim = esc.edges_at(t)
            rec = moving_escalator_edges(w.truth, t)[esc.stair_id]
            mid_rec = rec.mean(axis=1)
            inner = sim[2:-2].mean(axis=1)  # away from the transitions at both ends
            d = np.linalg.norm(inner[:, None, :] - mid_rec[None, :, :], axis=2).min(axis=1)
            assert np.all(d < 0.03), (name, t, d.max())


def test_a_down_escalators_gallery_ends_are_labelled_ledges_not_staircases():
    """Beside a down escalator each gallery ends half way along the incline in a storey-high
    drop behind a 1 m glass rail: the truth names both as ledges (no staircase) exactly where
    the walkable floor drops from the gallery to the lower level, and the walk truth carries
    them through JSON."""
    from assistant.sensing.simulate.scene import Escalator, add_escalator
    from assistant.sensing.walk import to_jsonable, truth_from_jsonable
    from assistant.types import WalkTruth

    b = SceneBuilder(np.random.default_rng(1))
    place = Placement((0.3, 5.0, 0.0), 0.25)
    esc = Escalator(place, width_m=0.8, rise_m=-3.5, speed_mps=0.5, stair_id=4)
    add_escalator(b, esc)
    scene = b.build("t", False)
    assert [s.id for s in scene.staircases] == [4]
    assert len(scene.ledges) == 2 and {lg.id for lg in scene.ledges} == {0, 1}
    y_gal = esc.flat_m + 0.5 * esc.run_m
    for lg in scene.ledges:
        assert lg.drop_m == pytest.approx(3.5)
        assert lg.guard_height_m == 1.0 and lg.guard_material == "glass"
        e = lg.edge_world
        assert e.shape == (2, 3) and np.allclose(e[:, 2], 0.0)
        mid = e.mean(0)
        ax = place.vector(np.array([0.0, 1.0, 0.0]))
        # just before the edge the gallery floor (z = 0), just beyond it the lower level
        h = scene.ground_height(np.stack([mid - 0.1 * ax, mid + 0.1 * ax])[:, :2])
        assert h[0] == pytest.approx(0.0) and h[1] == pytest.approx(-3.5)
        # the edge is the gallery's end, beside the escalator (not on its width)
        local = place.R.T @ (mid - np.asarray(place.origin))
        assert local[1] == pytest.approx(y_gal) and abs(local[0]) > esc.width_m / 2 + 0.15
    wt = WalkTruth("t", 0, scene.staircases, ledges=scene.ledges)
    back = truth_from_jsonable(WalkTruth, to_jsonable(wt))
    assert np.array_equal(back.ledges[1].edge_world, scene.ledges[1].edge_world)
    # an up escalator's upper slab edges are guarded ledges too (a storey above the ground)
    b2 = SceneBuilder(np.random.default_rng(1))
    add_escalator(b2, Escalator(Placement(), width_m=1.0, rise_m=3.0, speed_mps=0.5))
    assert [lg.drop_m for lg in b2.build("u", False).ledges] == [3.0, 3.0]
