"""The optional live view for sighted helpers and developers: depth, detected edges, stair model.

Off by default (``assistant run / replay / record --view``). It runs in the App's own
visualisation thread on the latest processed frame only (:class:`assistant.app.App`
``visualize=``), so it never slows the pipeline down or queues frames up.

Three outputs of one drawing function, :func:`render_view`:

- an OpenCV window (``--view window``), when a display exists and OpenCV has GUI support;
- a rerun.io stream (``--view rerun``) when the optional ``rerun`` package (``rerun-sdk``) is
  installed -- it is not a dependency of the project: the 2-D view image, the depth image, the
  edges as 2-D line strips, and the stair model's step edges as 3-D line strips in the world;
- PNG files of every n-th frame (``--view-dir DIR``), which need neither.

``--view`` alone (``auto``) picks rerun when it is installed, else the window when there is a
display; with neither it says so clearly and the assistant runs on without a view.

What is drawn (pinhole projection ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``, Hartley and
Zisserman, *Multiple View Geometry*, 2nd ed., Sec. 6.1; world points are first taken into the
camera frame with the inverse of the odometry pose ``T_world_cam``):

- left panel: the rectified left image with the frame's 3-D edges (green convex nosings, orange
  concave corners, red drops), the classifier's candidate boxes (yellow), and the stair model's
  step edges (magenta, numbered from the first step) with one text line per staircase;
- right panel: depth colour-mapped (near = red, far = blue, black = invalid) with the same
  edges;
- a status line: frame, total time, valid-depth fraction.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from assistant.pipeline import FrameResult
from assistant.types import CameraModel, FrameBundle, LineSegment3D, Staircase

log = logging.getLogger(__name__)

#: BGR colours of the edge kinds.
KIND_BGR: dict[str, tuple[int, int, int]] = {"convex": (0, 255, 0), "concave": (255, 128, 0),
                                             "drop": (0, 0, 255)}
STAIR_BGR = (255, 0, 255)
CANDIDATE_BGR = (0, 255, 255)
WINDOW_NAME = "stair assistant"


def project(p_cam: np.ndarray, camera: CameraModel, min_z_m: float = 0.05
            ) -> tuple[int, int] | None:
    """Pixel (u, v) of a camera-frame point (metres), or None behind / too near the camera."""
    p = np.asarray(p_cam, dtype=np.float64)
    if not np.isfinite(p).all() or p[2] <= min_z_m:
        return None
    return (int(round(camera.fx * p[0] / p[2] + camera.cx)),
            int(round(camera.fy * p[1] / p[2] + camera.cy)))


def clip_segment(p0: np.ndarray, p1: np.ndarray, min_z_m: float = 0.05
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """The part of a camera-frame segment in front of the plane ``Z = min_z_m`` (None if none)."""
    a, b = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    if a[2] < min_z_m and b[2] < min_z_m:
        return None
    if a[2] < min_z_m or b[2] < min_z_m:
        t = (min_z_m - a[2]) / (b[2] - a[2])
        c = a + t * (b - a)
        a, b = (c, b) if a[2] < min_z_m else (a, c)
    return a, b


def segment_px(seg: LineSegment3D, camera: CameraModel,
               T_cam_world: np.ndarray | None = None) -> tuple[tuple[int, int], ...] | None:
    """Image end points of a 3-D segment; world segments need ``T_cam_world`` (4 x 4)."""
    p0, p1 = np.asarray(seg.p0, np.float64), np.asarray(seg.p1, np.float64)
    if seg.frame == "world":
        if T_cam_world is None:
            return None
        p0 = T_cam_world[:3, :3] @ p0 + T_cam_world[:3, 3]
        p1 = T_cam_world[:3, :3] @ p1 + T_cam_world[:3, 3]
    clipped = clip_segment(p0, p1)
    if clipped is None:
        return None
    a, b = project(clipped[0], camera), project(clipped[1], camera)
    if a is None or b is None:
        return None
    return a, b


def depth_of(frame: FrameBundle, camera: CameraModel) -> np.ndarray | None:
    """The frame's depth (m, NaN invalid), from its disparity when only that is given."""
    if frame.depth_m is not None:
        return np.asarray(frame.depth_m, dtype=np.float32)
    if frame.disparity_px is not None and camera.baseline_m > 0:
        from assistant.sensing.stereo import depth_from_disparity

        return depth_from_disparity(frame.disparity_px, camera)
    return None


def colorize_depth(depth_m: np.ndarray, max_depth_m: float = 8.0) -> np.ndarray:
    """BGR uint8 image of a depth map: turbo colour map, near = red, far = blue, invalid = black.
    """
    import cv2

    d = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    d8 = np.zeros(d.shape, np.uint8)
    d8[valid] = np.clip(255.0 - d[valid] / max_depth_m * 255.0, 1, 255).astype(np.uint8)
    out = cv2.applyColorMap(d8, cv2.COLORMAP_TURBO)
    out[~valid] = 0
    return out


def staircase_step_segments(s: Staircase) -> list[LineSegment3D]:
    """The step edges of a staircase (world frame), first step first."""
    return [st.edge_world for st in s.steps if st.edge_world is not None]


def render_view(frame: FrameBundle, result: FrameResult, camera: CameraModel,
                max_depth_m: float = 8.0) -> np.ndarray:
    """The view of one processed frame as a BGR uint8 image.

    Parameters
    ----------
    frame : FrameBundle
        The frame as processed (left image; depth or disparity).
    result : FrameResult
        What the pipeline made of it (edges, candidates, pose, staircases, timings).
    camera : CameraModel
        Intrinsics of the frame's images (the rig camera, scaled to the frame when needed).
    max_depth_m : float
        Far end of the depth colour map.

    Returns
    -------
    ndarray, shape (H, W) x 3 or (H, 2 W, 3), uint8
        Left panel (left image, or black when there is none) with edges, candidates and the
        stair model drawn; right panel (when there is depth) the colour-mapped depth with the
        edges.
    """
    import cv2

    h, w = camera.height, camera.width
    if frame.left is not None:
        g = np.asarray(frame.left)
        if g.ndim == 3:
            g = g[..., :3].mean(axis=2)
        base = cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        h, w = base.shape[:2]
    else:
        base = np.zeros((h, w, 3), np.uint8)
    depth = depth_of(frame, camera)
    dpanel = None
    if depth is not None:
        dpanel = colorize_depth(depth, max_depth_m)
        if dpanel.shape[:2] != (h, w):
            dpanel = cv2.resize(dpanel, (w, h), interpolation=cv2.INTER_NEAREST)
    T_cam_world = None
    if result.pose_world_cam is not None:
        T = np.asarray(result.pose_world_cam, np.float64)
        if T.shape == (4, 4) and np.isfinite(T).all():
            T_cam_world = np.linalg.inv(T)
    # edges of this frame, on both panels
    for seg in result.edges:
        px = segment_px(seg, camera, T_cam_world)
        if px is None:
            continue
        colour = KIND_BGR.get(seg.kind, (255, 255, 255))
        for panel in (base, dpanel):
            if panel is not None:
                cv2.line(panel, px[0], px[1], colour, 2, cv2.LINE_AA)
    for c in result.candidates:
        u0, v0, u1, v1 = (int(x) for x in c.bbox_px)
        cv2.rectangle(base, (u0, v0), (u1, v1), CANDIDATE_BGR, 1)
        cv2.putText(base, f"{c.label or '?'} {c.score:.2f}", (u0, max(12, v0 - 3)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, CANDIDATE_BGR, 1)
    # the stair model: its step edges (world) through the current pose
    y = 16
    for s in result.staircases[:4]:
        for k, seg in enumerate(staircase_step_segments(s)):
            px = segment_px(seg, camera, T_cam_world)
            if px is None:
                continue
            cv2.line(base, px[0], px[1], STAIR_BGR, 2)
            cv2.putText(base, str(k + 1), (px[1][0] + 3, px[1][1]), cv2.FONT_HERSHEY_SIMPLEX,
                        0.35, STAIR_BGR, 1)
        txt = (f"#{s.id} {s.kind} {s.direction} {s.n_steps} steps ({s.steps_ahead} ahead) "
               f"{s.first_step_distance_m:.1f} m {s.bearing_deg:+.0f} deg conf {s.confidence:.2f}")
        cv2.putText(base, txt, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
        y += 15
    cv2.putText(base, f"frame {result.index}  {result.timings_ms.get('total', 0.0):.0f} ms  "
                f"depth {result.depth_valid_fraction:.0%}", (6, h - 8),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
    return np.hstack([base, dpanel]) if dpanel is not None else base


# ------------------------------------------------------------------------------------------
# outputs
# ------------------------------------------------------------------------------------------


def display_available() -> bool:
    """True when a window can be opened: an X11 / Wayland display (or Windows / macOS)."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_available() -> bool:
    """True when the optional ``rerun`` package (rerun-sdk) can be imported."""
    import importlib.util

    return importlib.util.find_spec("rerun") is not None


class ViewUnavailableError(RuntimeError):
    """The requested view cannot be shown here (no display, no GUI OpenCV, no rerun)."""


class WindowView:
    """The view in an OpenCV window (``cv2.imshow``); needs a display and GUI OpenCV."""

    def __init__(self, camera: CameraModel) -> None:
        import cv2

        if not display_available():
            raise ViewUnavailableError("no display (DISPLAY / WAYLAND_DISPLAY is not set)")
        try:
            cv2.namedWindow(WINDOW_NAME, cv2.WINDOW_NORMAL)
        except cv2.error as exc:
            raise ViewUnavailableError("this OpenCV has no window support (opencv-python-headless "
                                  "is installed; pip install opencv-python for windows)") from exc
        self.camera = camera

    def __call__(self, frame: FrameBundle, result: FrameResult) -> None:
        import cv2

        cv2.imshow(WINDOW_NAME, render_view(frame, result, self.camera))
        cv2.waitKey(1)


class RerunView:
    """The view streamed to a rerun viewer (spawned, or ``connect`` to a running one).

    Logs per frame (timeline ``frame``): ``camera/view`` (the 2-D view image, RGB),
    ``camera/depth`` (depth image, metres), ``camera/edges`` (line strips in pixels, coloured by
    kind) and ``world/stairs`` (each staircase's step edges as 3-D line strips in the world).
    """

    def __init__(self, camera: CameraModel, *, spawn: bool = True, app_id: str = "stair-assistant"
                 ) -> None:
        if not rerun_available():
            raise ViewUnavailableError("the rerun package is not installed (pip install rerun-sdk)")
        import rerun as rr

        self.rr = rr
        self.camera = camera
        rr.init(app_id, spawn=spawn)

    def _set_frame(self, index: int) -> None:
        rr = self.rr
        if hasattr(rr, "set_time"):  # rerun >= 0.23
            rr.set_time("frame", sequence=int(index))
        else:
            rr.set_time_sequence("frame", int(index))

    def __call__(self, frame: FrameBundle, result: FrameResult) -> None:
        rr = self.rr
        self._set_frame(result.index)
        img = render_view(frame, result, self.camera)
        rr.log("camera/view", rr.Image(img[..., ::-1].copy()))
        depth = depth_of(frame, self.camera)
        if depth is not None:
            rr.log("camera/depth", rr.DepthImage(np.nan_to_num(depth, nan=0.0), meter=1.0))
        strips, colours = [], []
        for seg in result.edges:
            px = segment_px(seg, self.camera)
            if px is not None:
                strips.append([list(px[0]), list(px[1])])
                b, g, r = KIND_BGR.get(seg.kind, (255, 255, 255))
                colours.append((r, g, b))
        rr.log("camera/edges", rr.LineStrips2D(strips, colors=colours or None))
        stairs = [[np.asarray(seg.p0).tolist(), np.asarray(seg.p1).tolist()]
                  for s in result.staircases for seg in staircase_step_segments(s)]
        rr.log("world/stairs", rr.LineStrips3D(stairs, colors=[STAIR_BGR[::-1]] * len(stairs)
                                               or None))


class PngView:
    """The view of every ``every``-th frame written as ``view_<index>.png`` into a directory."""

    def __init__(self, camera: CameraModel, out_dir: str | Path, every: int = 15) -> None:
        self.camera = camera
        self.out_dir = Path(out_dir)
        self.every = max(1, int(every))
        self.out_dir.mkdir(parents=True, exist_ok=True)

    def __call__(self, frame: FrameBundle, result: FrameResult) -> None:
        import cv2

        if result.index % self.every == 0:
            cv2.imwrite(str(self.out_dir / f"view_{result.index:06d}.png"),
                        render_view(frame, result, self.camera))


class MultiView:
    """Several views fed the same frames."""

    def __init__(self, views: list[Callable[[FrameBundle, FrameResult], None]]) -> None:
        self.views = views

    def __call__(self, frame: FrameBundle, result: FrameResult) -> None:
        for v in self.views:
            v(frame, result)


def make_view(kind: str | None, camera: CameraModel, *, out_dir: str | Path | None = None,
              every: int = 15, stream: Any = None
              ) -> Callable[[FrameBundle, FrameResult], None] | None:
    """The view(s) asked for, or None (the default: no view).

    Parameters
    ----------
    kind : {None, "auto", "window", "rerun"}
        None: no live view. ``auto``: rerun when installed, else a window when there is a display.
    camera : CameraModel
    out_dir : path, optional
        Also write every ``every``-th frame's view as PNG there.
    stream : file, optional
        Where to say that a live view cannot be shown (default stderr).

    A view that cannot be shown here is *said* (one line naming why and what to do) and left
    out; the assistant itself runs on.
    """
    stream = stream if stream is not None else sys.stderr
    views: list[Callable[[FrameBundle, FrameResult], None]] = []
    if kind is not None:
        if kind not in ("auto", "window", "rerun"):
            raise ValueError(f"--view must be auto, window or rerun, got {kind!r}")
        order = {"auto": ("rerun", "window"), "window": ("window",), "rerun": ("rerun",)}[kind]
        why = []
        for k in order:
            if k == "rerun" and kind == "auto" and not rerun_available():
                why.append("rerun is not installed (pip install rerun-sdk)")
                continue
            try:
                views.append(RerunView(camera) if k == "rerun" else WindowView(camera))
                break
            except ViewUnavailableError as exc:
                why.append(str(exc))
            except Exception as exc:  # noqa: BLE001 - e.g. rerun failing to spawn its viewer
                log.exception("the %s view failed to start", k)
                why.append(f"{k} failed to start: {type(exc).__name__}: {exc}")
        if not views:
            print(f"--view {kind}: no live view here: {'; '.join(why)}. The assistant runs "
                  "without it; --view-dir DIR writes the view as PNG files instead.",
                  file=stream, flush=True)
    if out_dir is not None:
        views.append(PngView(camera, out_dir, every))
    if not views:
        return None
    return views[0] if len(views) == 1 else MultiView(views)
