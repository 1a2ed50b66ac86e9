"""The pipeline wiring: every stage timed, bad input turned into warnings, absent or failing
stages reported honestly (never fake output)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from assistant import pipeline as pl
from assistant.pipeline import FrameResult, Pipeline
from assistant.sensing.stereo import depth_from_disparity
from assistant.settings import Settings, load_settings
from assistant.types import CameraModel, FrameBundle, ImuSample

PERIOD_NS = 66_666_667


@pytest.fixture(scope="module")
def settings() -> Settings:
    """The OAK-D helmet rig at 320x200 (the real stages run; a quarter of the pixels keeps
    the module fast on a shared machine)."""
    s = load_settings("oakd-helmet", "default")
    rig = dataclasses.replace(s.rig, camera=s.rig.camera.scaled(320, 200))
    return dataclasses.replace(s, rig=rig)


def floor_depth(cam: CameraModel, height_m: float, pitch_deg: float,
                step_at_m: float | None = None, riser_m: float = 0.17) -> np.ndarray:
    """Exact depth of a flat floor (and optionally a raised block beyond ``step_at_m``)."""
    return pl.synthetic_floor_depth(cam, height_m, pitch_deg, step_at_m, riser_m)


def make_frame(settings: Settings, i: int, *, imu: bool = True, depth: np.ndarray | None = None,
               seed: int = 0) -> FrameBundle:
    rig = settings.rig
    cam = rig.camera
    if depth is None:
        depth = floor_depth(cam, rig.mount.height_m, rig.mount.pitch_deg, step_at_m=3.0)
    rng = np.random.default_rng(seed + i)
    gray = rng.integers(0, 255, (cam.height, cam.width), dtype=np.uint8)
    ts = 1_000_000_000 + i * PERIOD_NS
    g = pl.nominal_gravity_cam(rig.mount.pitch_deg)
    samples = tuple(ImuSample(ts - PERIOD_NS + k * PERIOD_NS // 4,
                              tuple(float(x) for x in -9.81 * g), (0.0, 0.0, 0.0))
                    for k in range(1, 5)) if imu else ()
    return FrameBundle(i, ts, depth_m=depth, left=gray, imu=samples)


def test_result_fields_and_timings(settings: Settings) -> None:
    p = Pipeline(settings)
    res = p.process(make_frame(settings, 0))
    assert isinstance(res, FrameResult)
    assert res.index == 0 and res.timestamp_ns == 1_000_000_000
    assert res.timings_ms["total"] > 0 and res.timings_ms["depth"] >= 0
    assert res.timings_ms["total"] >= max(v for k, v in res.timings_ms.items()
                                          if "." not in k and k != "total") * 0.99
    assert 0.3 < res.depth_valid_fraction <= 1.0
    assert isinstance(res.edges, tuple) and isinstance(res.staircases, tuple)
    assert isinstance(res.announcements, tuple) and isinstance(res.warnings, tuple)
    for name, status in p.stage_status.items():
        if status != "ok":  # an absent stage says so on every frame
            assert any(w.startswith(f"stage_absent: {name}") for w in res.warnings) or name in (
                "classifier", "escalator")


def test_gravity_from_imu_matches_the_mount(settings: Settings) -> None:
    p = Pipeline(settings)
    if not p.slots["gravity"].available:
        pytest.skip(f"gravity stage absent: {p.slots['gravity'].reason}")
    res = p.process(make_frame(settings, 0))
    assert res.gravity is not None and res.gravity.source == "imu"
    expect = pl.nominal_gravity_cam(settings.rig.mount.pitch_deg)
    assert np.degrees(np.arccos(np.clip(res.gravity.gravity_cam @ expect, -1, 1))) < 1.0


def test_missing_imu_is_a_warning_and_ground_plane_is_used(settings: Settings) -> None:
    p = Pipeline(settings)
    res = p.process(make_frame(settings, 0, imu=False))
    assert "imu_missing" in res.warning_codes()
    if p.slots["gravity"].available:
        assert res.gravity is not None and res.gravity.source in ("ground_plane", "prior")
        expect = pl.nominal_gravity_cam(settings.rig.mount.pitch_deg)
        assert float(res.gravity.gravity_cam @ expect) > math.cos(math.radians(5))


@pytest.mark.parametrize("bad", ["nan", "zero", "inf", "negative"])
def test_bad_depth_never_raises(settings: Settings, bad: str) -> None:
    cam = settings.rig.camera
    value = {"nan": np.nan, "zero": 0.0, "inf": np.inf, "negative": -1.0}[bad]
    p = Pipeline(settings)
    p.process(make_frame(settings, 0))
    res = p.process(make_frame(settings, 1, depth=np.full((cam.height, cam.width), value,
                                                          np.float32)))
    assert res.depth_valid_fraction == 0.0
    assert "depth_invalid" in res.warning_codes()
    assert res.edges == () and res.staircases == ()
    # and the next good frame runs normally
    res2 = p.process(make_frame(settings, 2))
    assert res2.depth_valid_fraction > 0.3 and "depth_invalid" not in res2.warning_codes()


def test_frame_with_nothing_in_it(settings: Settings) -> None:
    res = Pipeline(settings).process(FrameBundle(0, 5))
    assert {"depth_missing", "gray_missing"} <= res.warning_codes()
    assert res.depth_valid_fraction == 0.0 and res.edges == ()


def test_wrong_frame_size_scales_camera(settings: Settings) -> None:
    cam = settings.rig.camera
    small = cam.scaled(160, 100)
    d = floor_depth(small, settings.rig.mount.height_m, settings.rig.mount.pitch_deg)
    fb = FrameBundle(0, 1, depth_m=d, left=np.zeros((100, 160), np.uint8))
    res = Pipeline(settings).process(fb)
    assert "depth_shape" in res.warning_codes()
    assert res.depth_valid_fraction > 0.3


def test_disparity_input_becomes_depth(settings: Settings) -> None:
    cam = settings.rig.camera
    disp = np.full((cam.height, cam.width), 16.5, np.float32)
    disp[:10] = 0.0
    d = depth_from_disparity(disp, cam)
    assert np.isnan(d[:10]).all()
    np.testing.assert_allclose(d[20, 20], cam.fx * cam.baseline_m / 16.5, rtol=1e-6)
    res = Pipeline(settings).process(FrameBundle(0, 1, disparity_px=disp,
                                                 left=np.zeros((cam.height, cam.width),
                                                               np.uint8)))
    assert res.depth_valid_fraction == pytest.approx(1 - 10 / cam.height, abs=1e-6)


def test_host_sgbm_recovers_a_known_disparity(settings: Settings) -> None:
    cam = settings.rig.camera
    rng = np.random.default_rng(3)
    tex = rng.integers(0, 255, (cam.height, cam.width + 40), dtype=np.uint8)
    import cv2

    tex = cv2.GaussianBlur(tex, (3, 3), 0)
    shift = 20  # pixels -> depth fx * B / 20
    left = np.ascontiguousarray(tex[:, :cam.width])  # left(x) = right(x - shift)
    right = np.ascontiguousarray(tex[:, shift:shift + cam.width])
    p = Pipeline(settings, stereo="sgbm")
    res = p.process(FrameBundle(0, 1, left=left, right=right))
    assert "stereo" in res.timings_ms
    z_true = cam.fx * cam.baseline_m / shift
    assert res.depth_valid_fraction > 0.5
    sg = p._host_stereo.disparity(left, right)
    assert np.nanmedian(sg[:, 80:]) == pytest.approx(shift, abs=0.3)
    d = depth_from_disparity(sg, cam)
    assert np.nanmedian(d[:, 80:]) == pytest.approx(z_true, rel=0.03)


def test_absent_stages_give_warnings_not_output(settings: Settings, monkeypatch) -> None:
    monkeypatch.setattr(pl, "STAGE_MODULES", {k: f"assistant.no_such_{k}"
                                              for k in pl.STAGE_MODULES})
    p = Pipeline(settings)
    assert all(v.endswith("is not built yet") for v in p.stage_status.values())
    res = p.process(make_frame(settings, 0))
    codes = [w.split(":", 1)[1].split()[0] for w in res.warnings if w.startswith("stage_absent")]
    assert {"edges", "odometry", "line_map", "stair_model", "speech_policy", "gravity"} <= set(
        codes)
    assert res.edges == () and res.staircases == () and res.announcements == ()
    assert res.pose_world_cam is None
    # gravity falls back to the mount prior, labelled as such
    assert res.gravity is not None and res.gravity.source == "prior"
    assert "gravity_prior" in res.warning_codes()


def test_failing_stage_is_reported_and_the_next_frame_runs(settings: Settings) -> None:
    p = Pipeline(settings)
    if not p.slots["edges"].available:
        pytest.skip("edges stage absent")
    good = p.slots["edges"].obj
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("boom")
        return good(*a, **k)

    p.slots["edges"].obj = flaky
    r1 = p.process(make_frame(settings, 0))
    assert any(w.startswith("stage_failed: edges failed on frame 0: RuntimeError: boom")
               for w in r1.warnings)
    assert r1.edges == ()
    r2 = p.process(make_frame(settings, 1))
    assert "stage_failed" not in r2.warning_codes()
    assert p.slots["edges"].failures == 1


def test_pause_resume_and_events(settings: Settings) -> None:
    p = Pipeline(settings)
    p.process(make_frame(settings, 0))
    p.pause()
    res = p.process(make_frame(settings, 1))
    assert res.warning_codes() == {"paused"}
    assert res.edges == () and res.announcements == () and res.gravity is None
    p.handle_event("resume")
    assert not p.paused
    res = p.process(make_frame(settings, 2))
    assert "paused" not in res.warning_codes()
    p.handle_event("camera_lost")
    p.handle_event("camera_back")
    with pytest.raises(ValueError, match="unknown event"):
        p.handle_event("dance")


def test_events_are_phrased_by_the_speech_policy(settings: Settings) -> None:
    p = Pipeline(settings)
    if not p.slots["speech_policy"].available:
        assert p.handle_event("pause") is None  # the runtime says it in its own words
        pytest.skip(f"speech policy absent: {p.slots['speech_policy'].reason}")
    from assistant.speech import templates

    said = p.handle_event("pause", 10**9)
    assert said is not None and [a.text for a in said] == [templates.phrase("en", "paused")]
    assert p.paused
    status = p.handle_event("status", 10**9 + 1)
    assert status and status[0].text == templates.phrase("en", "paused_status")
    assert [a.text for a in p.handle_event("resume", 10**9 + 2)] == [
        templates.phrase("en", "resumed")]
    assert p.handle_event("frames_stopped") is None  # not a policy event: runtime's words


def test_recognition_verdict_from_candidates() -> None:
    from assistant.types import StairCandidate

    def cand(label, score, moving=None, motion=None):
        return StairCandidate(np.zeros((3, 4)), (0, 0, 0, 1), (0, 0, 1, 1), np.zeros(8),
                              label=label, score=score, moving=moving, motion=motion)

    assert pl.recognition_from([]) is None
    assert pl.recognition_from([cand(None, 0.0)]) is None
    r = pl.recognition_from([cand("up", 0.6), cand("down", 0.9, True, "down")])
    assert r == {"label": "down", "score": 0.9, "moving": True, "motion": "down"}
    # a moving region wins over a better-scored static one, even when the SVM said "none"
    r = pl.recognition_from([cand("up", 0.95, False), cand("none", 0.4, True, "up")])
    assert r == {"label": "none", "score": 0.4, "moving": True, "motion": "up"}
    r = pl.recognition_from([cand(None, 0.0, True, "down")])
    assert r is not None and r["moving"] is True and r["motion"] == "down"
    assert pl.recognition_from([cand("up", 0.7, False)]) == {
        "label": "up", "score": 0.7, "moving": False, "motion": None}
    # a direction the escalator check revised says so (the stair model withdraws the other)
    fixed_dir = dataclasses.replace(cand("none", 0.4, True, "up"), motion_corrected=True)
    assert pl.recognition_from([fixed_dir])["corrected"] is True
    # a region the tracker carried along (no Hough candidate this frame) found moving
    from types import SimpleNamespace as Ns

    free = [Ns(moving=True, direction="down", motion="towards", confidence=0.6),
            Ns(moving=True, direction=None, motion="away", confidence=0.9),
            Ns(moving=False, direction="up", motion=None, confidence=1.0)]
    assert pl.recognition_from([cand("up", 0.7, False)], free) == {
        "label": "down", "score": 0.6, "moving": True, "motion": "towards"}
    # a moving candidate still wins over a carried region
    r = pl.recognition_from([cand("none", 0.4, True, "up")], free)
    assert r == {"label": "none", "score": 0.4, "moving": True, "motion": "up"}
    assert pl.recognition_from([], free[1:]) is None


def test_sanitize_and_gravity_helpers() -> None:
    d = np.array([[0.0, 0.1, 1.0], [np.inf, np.nan, 12.0]], np.float32)
    s, frac = pl.sanitize_depth(d, 0.2, 10.0)
    assert frac == pytest.approx(1 / 6)
    assert np.isnan(s).sum() == 5 and s[0, 2] == 1.0 and s.dtype == np.float32
    g = pl.nominal_gravity_cam(90.0)
    np.testing.assert_allclose(g, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pl.nominal_gravity_cam(0.0), [0, 1, 0])
    assert pl.roll_from_gravity(np.array([0.0, 1.0, 0.0])) == 0.0
    assert pl.roll_from_gravity(np.array([math.sin(0.1), math.cos(0.1), 0.0])) == \
        pytest.approx(0.1)


def test_settings_without_imu_do_not_warn_imu_missing(settings: Settings) -> None:
    s = dataclasses.replace(settings, rig=dataclasses.replace(settings.rig, has_imu=False))
    res = Pipeline(s).process(make_frame(s, 0, imu=False))
    assert "imu_missing" not in res.warning_codes()


def test_parallel_and_sequential_give_the_same_result(settings: Settings) -> None:
    a, b = Pipeline(settings, parallel=True), Pipeline(settings, parallel=False)
    for i in range(3):
        fb = make_frame(settings, i)
        ra, rb = a.process(fb), b.process(fb)
        assert len(ra.edges) == len(rb.edges)
        for sa, sb in zip(ra.edges, rb.edges, strict=True):
            np.testing.assert_array_equal(sa.p0, sb.p0)
            assert sa.kind == sb.kind
        assert set(ra.timings_ms) == set(rb.timings_ms)
        assert ra.warnings == rb.warnings
        if ra.pose_world_cam is not None:
            np.testing.assert_allclose(ra.pose_world_cam, rb.pose_world_cam)
    a.close()


def test_warm_up_leaves_no_trace(settings: Settings) -> None:
    """After the synthetic warm-up frames the pipeline behaves exactly like a fresh one: no
    track, pose or announcement memory of the warm-up reaches the walker."""
    warm, fresh = Pipeline(settings, parallel=False), Pipeline(settings, parallel=False)
    took = warm.warm_up()
    assert took > 0 and warm.last_result is None and not warm.paused
    for i in range(4):
        fb = make_frame(settings, i)
        rw, rf = warm.process(fb), fresh.process(fb)
        assert [a.text for a in rw.announcements] == [a.text for a in rf.announcements]
        assert [(s.direction, s.n_steps) for s in rw.staircases] == [
            (s.direction, s.n_steps) for s in rf.staircases]
        assert rw.warnings == rf.warnings
        if rf.pose_world_cam is None:
            assert rw.pose_world_cam is None
        else:
            np.testing.assert_allclose(rw.pose_world_cam, rf.pose_world_cam, atol=1e-9)


def test_warm_up_keeps_a_pause(settings: Settings) -> None:
    p = Pipeline(settings, parallel=False)
    p.pause()
    p.warm_up()
    assert p.paused and p.process(make_frame(settings, 0)).warnings[0].startswith("paused")


def test_odometry_runs_before_the_escalator_check_and_is_handed_to_it(
        settings: Settings) -> None:
    """The escalator tracker gets this frame's odometry result (``odometry=``; with
    ``ego_from_odometry`` it takes the walker's motion from it): the odometry runs first."""
    p = Pipeline(settings)
    if not (p.slots["odometry"].available and p.slots["escalator"].available):
        pytest.skip("odometry or escalator stage absent")
    order: list[str] = []
    seen: list[object] = []
    vo_update, esc_update = p.slots["odometry"].obj.update, p.slots["escalator"].obj.update

    def vo(*a, **k):
        order.append("odometry")
        r = vo_update(*a, **k)
        seen.append(r)
        return r

    def esc(*a, odometry=None, **k):
        order.append("escalator")
        assert odometry is seen[-1]
        return esc_update(*a, odometry=odometry, **k)

    p.slots["odometry"].obj.update = vo
    p.slots["escalator"].obj.update = esc
    for i in range(3):
        res = p.process(make_frame(settings, i))
        assert "stage_failed" not in res.warning_codes()
    assert order == ["odometry", "escalator"] * 3
