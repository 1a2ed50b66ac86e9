"""Analytic test scenes for the edge detector: axis-aligned boxes rendered by ray casting.

World frame z up, the walker looks along +y. A scene is a list of rectangles, each lying in a
plane ``axis = value`` with bounds on the two other axes. Rendering intersects every pixel's ray
with every rectangle and keeps the nearest hit: a few lines, exact depth, no simulator needed.
"""

from __future__ import annotations

import numpy as np

from assistant.types import CameraModel

Rect = tuple[int, float, tuple[float, float], tuple[float, float]]  # axis, value, lo/hi, lo/hi

CAMERA = CameraModel(fx=400.0, fy=400.0, cx=319.5, cy=199.5, width=640, height=400,
                     baseline_m=0.075)
# the oakd-helmet rig's camera (profiles/rigs), fixed here so that a profile edit does not
# move the tests' geometry
OAKD_CAMERA = CameraModel(fx=441.25, fy=441.25, cx=320.0, cy=200.0, width=640, height=400,
                          baseline_m=0.075)


def camera_pose(height_m: float, pitch_deg: float, yaw_deg: float = 0.0,
                x_m: float = 0.0, y_m: float = 0.0) -> np.ndarray:
    """T_world_cam of a camera at (x, y, height) looking along +y, pitched down, yawed left."""
    p, yw = np.radians(pitch_deg), np.radians(yaw_deg)
    fwd = np.array([-np.sin(yw) * np.cos(p), np.cos(yw) * np.cos(p), -np.sin(p)])
    right = np.array([np.cos(yw), np.sin(yw), 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = right, down, fwd
    T[:3, 3] = (x_m, y_m, height_m)
    return T


def gravity_cam(T_world_cam: np.ndarray) -> np.ndarray:
    return T_world_cam[:3, :3].T @ np.array([0.0, 0.0, -1.0])


def stairs(direction: str = "up", n: int = 5, riser: float = 0.17, tread: float = 0.29,
           y0: float = 2.0, width: float = 1.6) -> tuple[list[Rect], list[tuple[np.ndarray, str]]]:
    """Rectangles of a floor and a straight flight starting at y = y0, and its true edges.

    Returns the rectangles and a list of (2x3 world end points, kind) with kind "convex",
    "concave" (up) or "drop" (down).
    """
    hw = width / 2
    far = y0 + n * tread + 30.0
    rects: list[Rect] = [(2, 0.0, (-30.0, 30.0), (-30.0, y0))]
    rects += [(2, 0.0, (-30.0, -hw), (y0, far)), (2, 0.0, (hw, 30.0), (y0, far))]
    edges: list[tuple[np.ndarray, str]] = []
    s = 1.0 if direction == "up" else -1.0
    for k in range(1, n + 1):
        yk = y0 + (k - 1) * tread
        zk = s * k * riser
        zprev = s * (k - 1) * riser
        y_end = yk + tread if k < n else far
        rects.append((2, zk, (-hw, hw), (yk, y_end)))
        rects.append((1, yk, (-hw, hw), tuple(sorted((zprev, zk)))))
        if direction == "up":
            edges.append((np.array([[-hw, yk, zprev], [hw, yk, zprev]]), "concave"))
            edges.append((np.array([[-hw, yk, zk], [hw, yk, zk]]), "convex"))
        else:
            edges.append((np.array([[-hw, yk, zprev], [hw, yk, zprev]]), "drop"))
    return rects, edges


def render(rects: list[Rect], T_world_cam: np.ndarray, camera: CameraModel = CAMERA,
           noise_rel: float = 0.0, seed: int = 0) -> np.ndarray:
    """Depth image (float32 metres, NaN = no hit) of the rectangles seen from T_world_cam."""
    h, w = camera.height, camera.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                         np.ones_like(u)], axis=-1)
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    rays = rays_cam @ R.T
    best = np.full((h, w), np.inf)
    for axis, value, (a0, a1), (b0, b1) in rects:
        others = [i for i in range(3) if i != axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (value - o[axis]) / rays[..., axis]
        pa = o[others[0]] + t * rays[..., others[0]]
        pb = o[others[1]] + t * rays[..., others[1]]
        hit = (t > 1e-6) & (pa >= a0) & (pa <= a1) & (pb >= b0) & (pb <= b1) & (t < best)
        best[hit] = t[hit]
    z = best  # rays_cam has unit z, so the ray parameter is the depth
    z[~np.isfinite(z)] = np.nan
    if noise_rel > 0:
        rng = np.random.default_rng(seed)
        z = z * (1.0 + noise_rel * z * rng.standard_normal(z.shape))
    return z.astype(np.float32)


def to_camera(points_world: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """World points (N, 3) into the camera frame."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    return (np.asarray(points_world) - t) @ R


def match_edge(seg_p0: np.ndarray, seg_p1: np.ndarray, true_cam: np.ndarray) -> tuple[float, float]:
    """(position error m, angle error deg) of a detected segment against a true edge (2, 3).

    Position error = distance of the segment midpoint from the true (infinite) line.
    """
    a, b = true_cam
    d = (b - a) / np.linalg.norm(b - a)
    m = 0.5 * (np.asarray(seg_p0) + np.asarray(seg_p1))
    x = m - a
    pos = float(np.linalg.norm(x - (x @ d) * d))
    sd = np.asarray(seg_p1) - np.asarray(seg_p0)
    sd = sd / np.linalg.norm(sd)
    ang = float(np.degrees(np.arccos(min(1.0, abs(float(sd @ d))))))
    return pos, ang


def step_chains(segments, gravity: np.ndarray) -> tuple[int, bool, bool]:  # noqa: ANN001
    """Staircase-like structure in one frame's segments (camera frame), gravity aligned.

    Two segments are *step-like neighbours* when they are parallel within 10 degrees, 0.15-0.5 m
    apart horizontally (across the edge) and 0.08-0.25 m apart in height. A *chain* is three
    segments a-j-c with j between a and c both in height and horizontally (what a stair model
    could link into a flight). Returns (number of step-like pairs, whether a chain exists,
    whether a chain has an edge within 0.3 m of the floor, i.e. one could walk onto it).
    """
    n = len(segments)
    if n < 2:
        return 0, False, False
    g = np.asarray(gravity, dtype=np.float64)
    z = -g / np.linalg.norm(g)
    e1 = np.cross(z, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    B = np.stack([e1, np.cross(z, e1)])
    mids = np.array([s.midpoint for s in segments])
    h = mids @ z
    pos = mids @ B.T
    dirs = np.array([B @ s.direction for s in segments])
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-9)
    hf = [np.inf if s.height_m is None else abs(s.height_m) for s in segments]
    adj = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(i + 1, n):
            if abs(float(dirs[i] @ dirs[j])) < np.cos(np.radians(10.0)):
                continue
            perp = np.array([-dirs[i][1], dirs[i][0]])
            dd = abs(float((pos[j] - pos[i]) @ perp))
            dh = abs(float(h[j] - h[i]))
            adj[i, j] = adj[j, i] = 0.15 <= dd <= 0.5 and 0.08 <= dh <= 0.25
    chain = floor_chain = False
    for j in range(n):
        perp = np.array([-dirs[j][1], dirs[j][0]])
        nb = np.flatnonzero(adj[j])
        for a in nb:
            for c in nb:
                if (a < c and (h[a] - h[j]) * (h[c] - h[j]) < 0
                        and ((pos[a] - pos[j]) @ perp) * ((pos[c] - pos[j]) @ perp) < 0):
                    chain = True
                    floor_chain |= min(hf[a], hf[j], hf[c]) <= 0.3
    return int(adj.sum() // 2), chain, floor_chain


def bookcase(y0: float = 3.0, width: float = 2.0, height: float = 2.0, n_shelves: int = 5,
             depth: float = 0.35, book_fill: tuple[float, ...] = (0.8, 0.65, 0.75, 0.7, 0.85)
             ) -> list[Rect]:
    """Rectangles of a floor and a bookcase facing the walker, its front at y = y0.

    As the simulator's shelving negative (``add_shelving``): 2 cm boards at regular spacing,
    0.35 m deep; on each board a row of books from 5 cm behind the board's front to 2 cm before
    the back panel (0.28 m deep), ``book_fill[k]`` of the shelf gap high; a back panel. Every
    book top is a convex edge (books' front below, their top above) and every board's top
    meets the books above it in a concave edge: the local profile of a step.
    """
    hw = width / 2
    rects: list[Rect] = [(2, 0.0, (-30.0, 30.0), (-30.0, 30.0))]
    rects.append((1, y0 + depth - 0.01, (-hw, hw), (0.0, height)))  # back panel
    rects += [(0, -hw, (y0, y0 + depth), (0.0, height)), (0, hw, (y0, y0 + depth), (0.0, height))]
    gap = height / n_shelves
    for k in range(n_shelves + 1):
        zb = k * gap
        z0 = max(zb - 0.02, 0.0)
        zt = max(zb, 0.02)
        rects.append((2, zt, (-hw, hw), (y0, y0 + depth)))  # board top
        rects.append((1, y0, (-hw, hw), (z0, zt)))  # board front
        if z0 > 0:
            rects.append((2, z0, (-hw, hw), (y0, y0 + depth)))  # board underside
        if k < n_shelves:
            hb = gap * book_fill[k % len(book_fill)]
            yb0, yb1 = y0 + 0.05, y0 + depth - 0.02
            rects.append((1, yb0, (-hw + 0.03, hw - 0.03), (zt, zt + hb)))  # books' front
            rects.append((2, zt + hb, (-hw + 0.03, hw - 0.03), (yb0, yb1)))  # books' top
    return rects
