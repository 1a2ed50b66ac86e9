"""The live view (assistant/view.py): drawing, headless fallbacks, PNG output, the CLI flag."""

from __future__ import annotations

import io

import numpy as np
import pytest

from assistant import view
from assistant.pipeline import FrameResult
from assistant.settings import Settings, load_settings
from assistant.types import FrameBundle, LineSegment3D, Staircase, Step


@pytest.fixture(scope="module")
def settings() -> Settings:
    return load_settings("oakd-helmet", "default")


def _frame(h: int = 200, w: int = 320) -> FrameBundle:
    return FrameBundle(7, 1_000_000_000, depth_m=np.full((h, w), 2.0, np.float32),
                       left=np.full((h, w), 90, np.uint8))


def _result(edges=(), staircases=(), pose=None) -> FrameResult:
    return FrameResult(7, 1_000_000_000, None, tuple(edges), (), pose, tuple(staircases), (),
                       {"total": 3.0}, 1.0, ())


def _px(cam, p):
    return (int(round(cam.fx * p[0] / p[2] + cam.cx)), int(round(cam.fy * p[1] / p[2] + cam.cy)))


def test_render_draws_each_edge_kind_in_its_colour_on_both_panels(settings: Settings) -> None:
    cam = settings.rig.camera.scaled(320, 200)
    segs = [LineSegment3D(np.array([-0.5, y, 2.0]), np.array([0.5, y, 2.0]), kind)
            for y, kind in ((0.3, "convex"), (0.0, "concave"), (-0.3, "drop"))]
    img = view.render_view(_frame(), _result(segs), cam)
    assert img.shape == (200, 640, 3) and img.dtype == np.uint8  # left | depth
    for seg in segs:
        u0, v = _px(cam, seg.p0)
        u1, _ = _px(cam, seg.p1)
        colour = view.KIND_BGR[seg.kind]
        for off in (0, 320):  # left panel, depth panel
            band = img[v - 1:v + 2, off + u0 + 3:off + u1 - 3]
            hit = (band == colour).all(axis=2).any(axis=0)
            assert hit.mean() > 0.9, (seg.kind, off)
    # with no edges nothing is drawn there in those colours
    plain = view.render_view(_frame(), _result(), cam)
    for colour in view.KIND_BGR.values():
        assert not (plain[:, :320] == colour).all(axis=2)[30:180].any()


def test_render_projects_the_stair_model_through_the_pose(settings: Settings) -> None:
    cam = settings.rig.camera.scaled(320, 200)
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, -1.0)  # camera 1 m behind the world origin: world z=2 -> cam z=3
    edge = LineSegment3D(np.array([-0.6, 0.4, 2.0]), np.array([0.6, 0.4, 2.0]), "convex",
                         frame="world")
    st = Staircase(id=1, steps=(Step(0.17, 0.28, 1.2, edge),), direction="up", kind="fixed",
                   first_step_distance_m=3.0, bearing_deg=0.0, approach_deg=0.0, steps_ahead=1,
                   confidence=0.9)
    img = view.render_view(_frame(), _result(staircases=[st], pose=pose), cam)
    u0, v = _px(cam, (-0.6, 0.4, 3.0))
    u1, _ = _px(cam, (0.6, 0.4, 3.0))
    band = img[v - 1:v + 2, u0 + 3:u1 - 3]
    assert (band == view.STAIR_BGR).all(axis=2).any(axis=0).mean() > 0.9
    # without a pose a world edge cannot be placed: not drawn
    img2 = view.render_view(_frame(), _result(staircases=[st], pose=None), cam)
    assert not (img2[v - 1:v + 2, u0 + 3:u1 - 3] == view.STAIR_BGR).all(axis=2).any()


def test_segment_behind_the_camera_is_clipped_not_wrapped(settings: Settings) -> None:
    cam = settings.rig.camera
    seg = LineSegment3D(np.array([0.0, 0.5, -1.0]), np.array([0.0, 0.5, 2.0]), "drop")
    px = view.segment_px(seg, cam)
    assert px is not None
    (ua, va), (ub, vb) = px
    assert va > vb  # the near end is low in the image, never mirrored to the top
    assert view.segment_px(LineSegment3D(np.array([0, 0, -2.0]), np.array([1, 0, -1.0]),
                                         "drop"), cam) is None


def test_depth_from_disparity_only_and_no_images(settings: Settings) -> None:
    cam = settings.rig.camera.scaled(320, 200)
    disp = np.full((200, 320), cam.fx * cam.baseline_m / 2.0, np.float32)
    disp[:20] = np.nan
    img = view.render_view(FrameBundle(0, 1, disparity_px=disp), _result(), cam)
    assert img.shape == (200, 640, 3)
    assert (img[50:150, 330:630] != 0).any(axis=2).all()  # depth drawn right
    assert (img[2:12, 330:630] == 0).all()  # invalid disparity -> black
    only = view.render_view(FrameBundle(0, 1), _result(), cam)
    assert only.shape == (200, 320, 3)


def test_headless_view_says_why_and_returns_none(settings: Settings, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(view, "rerun_available", lambda: False)
    out = io.StringIO()
    assert view.make_view("auto", settings.rig.camera, stream=out) is None
    msg = out.getvalue()
    assert "rerun is not installed" in msg and "no display" in msg and "--view-dir" in msg
    out = io.StringIO()
    assert view.make_view("rerun", settings.rig.camera, stream=out) is None
    assert "pip install rerun-sdk" in out.getvalue()
    assert view.make_view(None, settings.rig.camera) is None  # off by default
    with pytest.raises(ValueError, match="--view"):
        view.make_view("x11", settings.rig.camera)


def test_png_view_writes_every_nth_frame(settings: Settings, tmp_path) -> None:
    import cv2

    cam = settings.rig.camera.scaled(320, 200)
    v = view.make_view(None, cam, out_dir=tmp_path / "v", every=7)
    assert v is not None
    v(_frame(), _result())  # index 7
    v(FrameBundle(8, 2, left=np.zeros((200, 320), np.uint8)),
      FrameResult(8, 2, None, (), (), None, (), (), {}, 0.0, ()))
    files = sorted(p.name for p in (tmp_path / "v").iterdir())
    assert files == ["view_000007.png"]
    assert cv2.imread(str(tmp_path / "v" / files[0])).shape == (200, 640, 3)


def test_cli_view_flag_defaults_off_and_show_means_window(settings: Settings, monkeypatch
                                                          ) -> None:
    import argparse

    from assistant.commands import run as run_cmd

    p = argparse.ArgumentParser()
    run_cmd.add_common_args(p, profile_default="oakd-helmet")
    assert p.parse_args([]).view is None
    assert p.parse_args(["--view"]).view == "auto"
    assert p.parse_args(["--view", "rerun"]).view == "rerun"
    seen = {}

    def fake(kind, camera, out_dir=None):
        seen["kind"] = kind
        return None

    monkeypatch.setattr(view, "make_view", fake)
    run_cmd.make_viewer(p.parse_args(["--show"]), settings.rig.camera)
    assert seen["kind"] == "window"
    run_cmd.make_viewer(p.parse_args([]), settings.rig.camera)
    assert seen["kind"] is None
