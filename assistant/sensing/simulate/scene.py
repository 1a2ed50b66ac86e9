"""Scenes for the simulator: oriented boxes and planar quads in a gravity-aligned world (metres).

A scene is a set of planar convex quads (``FaceSet``): every box contributes its six faces. Each
face carries its plane (outward normal), a material (see :mod:`.textures`), texture axes in metres,
an albedo and an RGB tint. Moving objects (escalator steps) are ``Escalator`` objects whose faces
are generated for a time ``t``.

Builders in this module make the structures the issue lists: straight staircases up and down with
optional nosings, walls and handrails; two flights with a landing; a kerb; escalators (moving
steps with safety strips and balustrades); and the negatives (corridor, shelving, tiled floor,
pedestrian crossing, ramp, ladder, benches, furniture). Staircase builders also return the ground
truth (:class:`assistant.types.StaircaseTruth`) computed from the very numbers that placed the
boxes, so truth and scene cannot disagree.

Step convention for ground truth: step ``i`` (1-based, in the walker's order) has a riser of height
``riser_m``; its *nosing* is the top edge of that riser; ``corners_world`` holds the riser's four
corners (bottom-left, bottom-right, top-right, top-left) then the four corners of the horizontal
tread that meets the riser at its top (front-left, front-right, back-right, back-left, where
"front" is the nosing). For an ascending flight the tread lies beyond the nosing; for a descending
flight it is the tread the walker stands on before stepping down.

Geometry follows the building-code ranges used by the issue (riser 0.10-0.22 m, tread
0.22-0.40 m; e.g. Blondel's rule 2R + T ~ 0.63 m, as in Harms et al. 2015, Sec. IV).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from assistant.sensing.simulate.textures import MAT, MATERIALS, TINTS
from assistant.types import LedgeTruth, StaircaseTruth, StairKind, StepTruth

# --------------------------------------------------------------------------------------------
# Faces
# --------------------------------------------------------------------------------------------


@dataclass
class FaceSet:
    """N planar convex quads with their surface attributes (all arrays have N rows).

    Attributes
    ----------
    verts : (N, 4, 3) float64, world metres, in order around the quad.
    normal : (N, 3) float64 unit outward normals (the side a camera may see).
    material : (N,) int16 index into ``textures.MATERIALS``.
    albedo : (N,) float32 reflectance multiplier (about 0.5-1.3).
    tint : (N, 3) float32 RGB multiplier.
    tex_u, tex_v : (N, 3) float64 unit texture axes in the face plane.
    tex_offset : (N, 2) float32 texel offset (decorrelates repeated tiles).
    walkable : (N,) bool, the walker may stand on this face (used for the ground-height query).
    obj : (N,) int32 object id (for debugging / colouring).
    """

    verts: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    albedo: np.ndarray
    tint: np.ndarray
    tex_u: np.ndarray
    tex_v: np.ndarray
    tex_offset: np.ndarray
    walkable: np.ndarray
    obj: np.ndarray

    def __len__(self) -> int:
        return int(self.verts.shape[0])

    @staticmethod
    def empty() -> FaceSet:
        return FaceSet(np.zeros((0, 4, 3)), np.zeros((0, 3)), np.zeros(0, np.int16),
                       np.zeros(0, np.float32), np.zeros((0, 3), np.float32), np.zeros((0, 3)),
                       np.zeros((0, 3)), np.zeros((0, 2), np.float32), np.zeros(0, bool),
                       np.zeros(0, np.int32))

    @staticmethod
    def concat(sets: list[FaceSet]) -> FaceSet:
        sets = [s for s in sets if len(s)]
        if not sets:
            return FaceSet.empty()
        if len(sets) == 1:
            return sets[0]
        return FaceSet(*[np.concatenate([getattr(s, f) for s in sets]) for f in _FIELDS])


_FIELDS = ("verts", "normal", "material", "albedo", "tint", "tex_u", "tex_v", "tex_offset",
           "walkable", "obj")

# Corner index tables for a box with corners c[a, b, c] = o + a e1 + b e2 + c e3 (index a*4+b*2+c)
# Each face lists 4 corners so that (v1 - v0) x (v3 - v0) points outward.
_BOX_FACES = np.array([
    [0, 1, 3, 2],  # a = 0 (-e1): corners (0,0,0),(0,0,1),(0,1,1),(0,1,0)
    [4, 6, 7, 5],  # a = 1 (+e1)
    [0, 4, 5, 1],  # b = 0 (-e2)
    [2, 3, 7, 6],  # b = 1 (+e2)
    [0, 2, 6, 4],  # c = 0 (-e3)
    [1, 5, 7, 3],  # c = 1 (+e3)
])
_CORNER_ABC = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], np.float64)


def box_faces(origin: np.ndarray, e1: np.ndarray, e2: np.ndarray, e3: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Faces of N oriented boxes spanned by edge vectors from a corner.

    Parameters
    ----------
    origin, e1, e2, e3 : (N, 3) arrays, metres. ``e1, e2, e3`` must be mutually orthogonal and
        right-handed (e1 x e2 along e3).

    Returns
    -------
    verts : (6N, 4, 3), normals : (6N, 3)
    """
    origin = np.atleast_2d(origin)
    e = np.stack([np.atleast_2d(e1), np.atleast_2d(e2), np.atleast_2d(e3)], axis=1)  # (N,3,3)
    corners = origin[:, None, :] + np.einsum("kj,njd->nkd", _CORNER_ABC, e)  # (N,8,3)
    verts = corners[:, _BOX_FACES, :]  # (N,6,4,3)
    n = np.cross(verts[:, :, 1] - verts[:, :, 0], verts[:, :, 3] - verts[:, :, 0])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return verts.reshape(-1, 4, 3), n.reshape(-1, 3)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Placement:
    """A local frame: local points p map to world ``R_z(yaw) p + origin``."""

    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0

    @property
    def R(self) -> np.ndarray:  # noqa: N802
        return _rot_z(self.yaw)

    def point(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, np.float64) @ self.R.T + np.asarray(self.origin)

    def vector(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v, np.float64) @ self.R.T


class SceneBuilder:
    """Collects boxes and quads (with random texture offsets and albedo jitter) into a Scene."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._sets: list[FaceSet] = []
        self.staircases: list[StaircaseTruth] = []
        self.escalators: list[Escalator] = []
        self.ledges: list[LedgeTruth] = []
        self._obj = 0

    def ledge(self, place: Placement, a: tuple[float, float, float],
              b: tuple[float, float, float], drop_m: float, guard_height_m: float = 0.0,
              guard_material: str = "") -> LedgeTruth:
        """Label a drop edge that is no staircase (local end points ``a``, ``b`` of its top
        edge; ``drop_m`` below it): truth only, nothing is built or drawn, no random draw."""
        lt = LedgeTruth(id=len(self.ledges),
                        edge_world=np.stack([place.point(np.asarray(a, np.float64)),
                                             place.point(np.asarray(b, np.float64))]),
                        drop_m=float(drop_m), guard_height_m=float(guard_height_m),
                        guard_material=guard_material)
        self.ledges.append(lt)
        return lt

    def _attrs(self, verts: np.ndarray, normals: np.ndarray, material: str, albedo: float,
               walkable: bool, jitter: float = 0.06, tint: tuple[float, float, float] | None = None
               ) -> FaceSet:
        n = verts.shape[0]
        tu = verts[:, 1] - verts[:, 0]
        tu /= np.maximum(np.linalg.norm(tu, axis=-1, keepdims=True), 1e-12)
        tv = np.cross(normals, tu)
        alb = albedo * (1.0 + jitter * self.rng.standard_normal(n))
        base = np.asarray(tint if tint is not None else TINTS[material], np.float32)
        tints = np.repeat(base[None, :], n, axis=0) * (
            1.0 + 0.04 * self.rng.standard_normal((n, 3))).astype(np.float32)
        fs = FaceSet(
            verts=verts.astype(np.float64), normal=normals.astype(np.float64),
            material=np.full(n, MAT[material], np.int16), albedo=alb.astype(np.float32),
            tint=tints.astype(np.float32), tex_u=tu, tex_v=tv,
            tex_offset=self.rng.uniform(0, 512, (n, 2)).astype(np.float32),
            walkable=np.full(n, walkable, bool), obj=np.full(n, self._obj, np.int32))
        self._obj += 1
        return fs

    def box(self, place: Placement, lo: tuple[float, float, float], hi: tuple[float, float, float],
            material: str, albedo: float = 1.0, walkable: bool = True,
            tint: tuple[float, float, float] | None = None) -> None:
        """An axis-aligned box in ``place``'s local frame, from corner ``lo`` to corner ``hi``."""
        lo_a, hi_a = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        d = hi_a - lo_a
        if np.any(d <= 0):
            return
        o = place.point(lo_a)
        ex, ey, ez = (place.vector(np.array(v) * s) for v, s in
                      (([1, 0, 0], d[0]), ([0, 1, 0], d[1]), ([0, 0, 1], d[2])))
        self.oriented_box(o, ex, ey, ez, material, albedo, walkable, tint)

    def oriented_box(self, origin: np.ndarray, e1: np.ndarray, e2: np.ndarray, e3: np.ndarray,
                     material: str, albedo: float = 1.0, walkable: bool = False,
                     tint: tuple[float, float, float] | None = None) -> None:
        verts, normals = box_faces(origin[None], e1[None], e2[None], e3[None])
        fs = self._attrs(verts, normals, material, albedo, walkable, tint=tint)
        # only the top face of a walkable box is walkable
        fs.walkable = fs.walkable & (fs.normal[:, 2] > 0.5)
        self._sets.append(fs)

    def quad(self, corners: np.ndarray, material: str, albedo: float = 1.0,
             walkable: bool = False, tint: tuple[float, float, float] | None = None) -> None:
        """A one-sided planar quad (4, 3) world corners; visible from the side of
        (c1 - c0) x (c3 - c0)."""
        c = np.asarray(corners, np.float64)[None]
        n = np.cross(c[:, 1] - c[:, 0], c[:, 3] - c[:, 0])
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        self._sets.append(self._attrs(c, n, material, albedo, walkable, tint=tint))

    def build(self, name: str, negative: bool, background: float = 0.55,
              light_dir: tuple[float, float, float] = (0.3, -0.5, 0.8), ambient: float = 0.55,
              notes: str = "") -> Scene:
        ld = np.asarray(light_dir, np.float64)
        return Scene(name=name, faces=FaceSet.concat(self._sets), escalators=list(self.escalators),
                     staircases=tuple(self.staircases), negative=negative, background=background,
                     light_dir=ld / np.linalg.norm(ld), ambient=ambient, notes=notes,
                     ledges=tuple(self.ledges))


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------


@dataclass
class Scene:
    """Everything the renderer and the motion planner need about the world."""

    name: str
    faces: FaceSet
    escalators: list[Escalator] = field(default_factory=list)
    staircases: tuple[StaircaseTruth, ...] = ()
    negative: bool = False
    background: float = 0.55
    light_dir: np.ndarray = field(default_factory=lambda: np.array([0.3, -0.5, 0.8]))
    ambient: float = 0.55
    notes: str = ""
    ledges: tuple[LedgeTruth, ...] = ()
    """Drop edges that are no staircases (truth only; :class:`assistant.types.LedgeTruth`)."""

    def faces_at(self, t_s: float) -> FaceSet:
        """Static faces plus the moving ones at time ``t_s`` (seconds since the walk started)."""
        if not self.escalators:
            return self.faces
        return FaceSet.concat([self.faces] + [e.faces_at(t_s) for e in self.escalators])

    def ground_height(self, xy: np.ndarray, below_z: np.ndarray | float = np.inf) -> np.ndarray:
        """Height (m) of the highest walkable surface under each point ``xy`` (N, 2) that is
        lower than ``below_z``; NaN where there is none."""
        f = self.faces
        sel = np.nonzero(f.walkable)[0]
        xy = np.atleast_2d(np.asarray(xy, np.float64))
        out = np.full(xy.shape[0], -np.inf)
        below = np.broadcast_to(np.asarray(below_z, np.float64), (xy.shape[0],))
        for i in sel:
            v = f.verts[i]
            n = f.normal[i]
            if n[2] < 0.3:
                continue
            # point in convex polygon (xy projection): same side of every edge
            cross_sign = []
            for k in range(4):
                a, b = v[k, :2], v[(k + 1) % 4, :2]
                cross_sign.append((b[0] - a[0]) * (xy[:, 1] - a[1])
                                  - (b[1] - a[1]) * (xy[:, 0] - a[0]))
            cs = np.stack(cross_sign)
            inside = np.all(cs >= -1e-9, axis=0) | np.all(cs <= 1e-9, axis=0)
            if not inside.any():
                continue
            z = v[0, 2] - (n[0] * (xy[:, 0] - v[0, 0]) + n[1] * (xy[:, 1] - v[0, 1])) / n[2]
            ok = inside & (z < below)
            out = np.where(ok & (z > out), z, out)
        out[~np.isfinite(out)] = np.nan
        return out


# --------------------------------------------------------------------------------------------
# Structures
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StairSpec:
    """Dimensions of a straight flight."""

    n_steps: int
    riser_m: float
    tread_m: float
    width_m: float
    nosing_m: float = 0.0


def random_stair_spec(rng: np.random.Generator, n_range: tuple[int, int] = (3, 14),
                      width_range: tuple[float, float] = (0.9, 3.0)) -> StairSpec:
    """Dimensions drawn in the issue's ranges, near Blondel's 2R + T = 0.63 m rule."""
    r = float(rng.uniform(0.13, 0.20))
    t = float(np.clip(0.63 - 2 * r + rng.normal(0.0, 0.03), 0.22, 0.40))
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    w = float(rng.uniform(*width_range))
    nos = float(rng.choice([0.0, 0.0, 0.02, 0.03]))
    return StairSpec(n, r, t, w, nos)


def step_truth(place: Placement, x0: float, x1: float, y_edge: float, z_top: float, riser: float,
                y_tread_far: float, tread: float, width: float) -> StepTruth:
    """Step truth from local numbers (see module docstring for the corner order)."""
    riser_c = np.array([[x0, y_edge, z_top - riser], [x1, y_edge, z_top - riser],
                        [x1, y_edge, z_top], [x0, y_edge, z_top]])
    tread_c = np.array([[x0, y_edge, z_top], [x1, y_edge, z_top],
                        [x1, y_tread_far, z_top], [x0, y_tread_far, z_top]])
    corners = place.point(np.concatenate([riser_c, tread_c]))
    nosing = place.point(np.array([[x0, y_edge, z_top], [x1, y_edge, z_top]]))
    return StepTruth(riser_m=riser, tread_m=tread, width_m=width, nosing_world=nosing,
                     corners_world=corners)


def add_stair_up(b: SceneBuilder, place: Placement, spec: StairSpec, stair_id: int, *,
                 top_len_m: float = 2.0, material: str = "concrete", walls: str = "both",
                 handrails: str = "both", wall_height_m: float = 2.6, flight: int = 0,
                 kind: StairKind = "fixed", escalator_speed: float = 0.0,
                 base_z_m: float = 0.0, terrace_m: float = 0.0, end_wall: bool = False
                 ) -> StaircaseTruth:
    """An ascending flight in local frame: first riser at y = 0 from z = 0, climbing along +y.

    Steps 1..n-1 are solid boxes down to ``base_z_m`` (the ground under the flight); the n-th
    tread is a landing ``top_len_m`` deep, ``terrace_m`` wider than the flight on each side (a
    raised terrace, so that its edges are not unlabelled drops next to the walker), optionally
    closed by a wall at its far end. ``walls`` and ``handrails`` are "none" | "left" | "right" |
    "both".
    """
    n, r, t, w, nos = spec.n_steps, spec.riser_m, spec.tread_m, spec.width_m, spec.nosing_m
    x0, x1 = -w / 2, w / 2
    z0 = base_z_m
    alb = float(b.rng.uniform(0.8, 1.15))
    for i in range(1, n):
        b.box(place, (x0, (i - 1) * t, z0), (x1, i * t, i * r), material, alb)
    y_top = (n - 1) * t
    b.box(place, (x0 - terrace_m, y_top, z0), (x1 + terrace_m, y_top + top_len_m, n * r),
          material, alb)
    if terrace_m > 0:
        # parapets along the terrace's sides (1 m above it): its edges are no open drops
        for xa in (x0 - terrace_m - 0.15, x1 + terrace_m):
            b.box(place, (xa, y_top, z0), (xa + 0.15, y_top + top_len_m, n * r + 1.0),
                  "concrete", 0.9, walkable=False)
    if end_wall:
        b.box(place, (x0 - terrace_m, y_top + top_len_m, z0),
              (x1 + terrace_m, y_top + top_len_m + 0.2, n * r + wall_height_m),
              str(b.rng.choice(["paint", "brick", "concrete"])), walkable=False)
    if nos > 0:
        for i in range(1, n + 1):
            b.box(place, (x0, (i - 1) * t - nos, i * r - 0.03), (x1, (i - 1) * t, i * r),
                  material, alb * 0.95)
    y_end = y_top + top_len_m
    _stair_sides(b, place, x0, x1, y0=0.0, y1=y_top if terrace_m > 0 else y_end, z_base=z0,
                 z_top=n * r + wall_height_m, walls=walls, handrails=handrails,
                 rail_line=((0.0, 0.0), ((n - 1) * t, n * r)), pitch_rise=n * r,
                 pitch_run=(n - 1) * t)
    steps = []
    for i in range(1, n + 1):
        y_edge = (i - 1) * t - nos
        steps.append(step_truth(place, x0, x1, y_edge, i * r, r, y_edge + t, t, w))
    st = StaircaseTruth(id=stair_id, kind=kind, direction="up", steps=tuple(steps), riser_m=r,
                        tread_m=t, width_m=w, escalator_speed_mps=escalator_speed, flight=flight)
    b.staircases.append(st)
    return st


def add_stair_down(b: SceneBuilder, place: Placement, spec: StairSpec, stair_id: int, *,
                   material: str = "concrete", walls: str = "both", handrails: str = "both",
                   bottom_len_m: float = 4.0, flight: int = 0, side_floor_m: float = 3.0
                   ) -> StaircaseTruth:
    """A descending flight in local frame: the top edge at y = 0, z = 0, going down along +y.

    Builds the stairwell too: the upper floor ends at y = 0 across the flight's width (with
    floor on both sides beyond the walls), the lower floor is at z = -n*riser.
    """
    n, r, t, w, nos = spec.n_steps, spec.riser_m, spec.tread_m, spec.width_m, spec.nosing_m
    x0, x1 = -w / 2, w / 2
    H = n * r
    alb = float(b.rng.uniform(0.8, 1.15))
    for i in range(1, n):
        b.box(place, (x0, (i - 1) * t, -H), (x1, i * t, -i * r), material, alb)
    if nos > 0:
        for i in range(1, n + 1):
            b.box(place, (x0, (i - 1) * t, -(i - 1) * r - 0.03), (x1, (i - 1) * t + nos,
                                                                   -(i - 1) * r), material, alb)
    y_end = (n - 1) * t + bottom_len_m
    # lower floor
    b.box(place, (-side_floor_m - w / 2, 0.0, -H - 0.2), (w / 2 + side_floor_m, y_end, -H),
          "concrete", 0.9)
    wall_t = 0.12
    # galleries on the upper level at both sides of the stairwell (with the balustrade walls)
    # the galleries run to the far end of the lower level (where the scenarios put a wall), so
    # that their edges are no unlabelled drops in front of the walker
    gal_len = y_end
    for sgn in (-1.0, 1.0):
        xa, xb = sorted((sgn * (w / 2 + wall_t), sgn * (w / 2 + side_floor_m)))
        b.box(place, (xa, 0.0, -0.25), (xb, gal_len, 0.0), "concrete", 0.9)
    _stair_sides(b, place, x0, x1, y0=0.0, y1=gal_len, z_base=-H, z_top=0.95,
                 walls=walls, handrails=handrails,
                 rail_line=((0.0, 0.0), ((n - 1) * t, -H)), pitch_rise=-H, pitch_run=(n - 1) * t)
    steps = []
    for i in range(1, n + 1):
        y_edge = (i - 1) * t + nos
        steps.append(step_truth(place, x0, x1, y_edge, -(i - 1) * r, r, y_edge - t, t, w))
    st = StaircaseTruth(id=stair_id, kind="fixed", direction="down", steps=tuple(steps),
                        riser_m=r, tread_m=t, width_m=w, flight=flight)
    b.staircases.append(st)
    return st


def _stair_sides(b: SceneBuilder, place: Placement, x0: float, x1: float, *, y0: float, y1: float,
                 z_base: float, z_top: float, walls: str, handrails: str,
                 rail_line: tuple[tuple[float, float], tuple[float, float]], pitch_rise: float,
                 pitch_run: float) -> None:
    wall_t = 0.12
    wall_mat = str(b.rng.choice(["paint", "paint", "concrete", "brick"]))
    for side, sx in (("left", x0), ("right", x1)):
        if walls in (side, "both"):
            xa, xb = (sx - wall_t, sx) if side == "left" else (sx, sx + wall_t)
            b.box(place, (xa, y0, z_base), (xb, y1, z_top), wall_mat, walkable=False)
        if handrails in (side, "both"):
            (ya, za), (yb, zb) = rail_line
            run = np.hypot(yb - ya, zb - za)
            if run < 1e-6:
                continue
            xr = sx + (0.06 if side == "left" else -0.10)
            o = place.point(np.array([xr, ya, za + 0.88]))
            e2 = place.vector(np.array([0.0, yb - ya, zb - za]))
            e3d = np.array([0.0, -(zb - za), yb - ya]) / run * 0.05
            e3 = place.vector(e3d if e3d[2] > 0 else -e3d)
            e1 = np.cross(e2, e3)
            e1 = e1 / np.linalg.norm(e1) * 0.04
            b.oriented_box(o, e1, e2, e3, "rubber", 1.0, walkable=False)
            # posts at both ends
            for (yy, zz) in rail_line:
                b.box(place, (xr, yy - 0.02, zz), (xr + 0.04, yy + 0.02, zz + 0.9), "metal",
                      walkable=False)


def add_floor(b: SceneBuilder, place: Placement, x: tuple[float, float], y: tuple[float, float],
              z: float = 0.0, material: str = "concrete", albedo: float = 0.9,
              thickness: float = 0.2) -> None:
    """A floor slab (top at ``z``) over local rectangle x by y."""
    b.box(place, (x[0], y[0], z - thickness), (x[1], y[1], z), material, albedo)


def add_room_walls(b: SceneBuilder, place: Placement, x: tuple[float, float],
                   y: tuple[float, float], z0: float, z1: float, material: str = "paint",
                   sides: str = "lrf", ceiling: bool = False) -> None:
    """Walls around a local rectangle: l(eft) r(ight) f(ar) b(ack); optional ceiling."""
    t = 0.15
    if "l" in sides:
        b.box(place, (x[0] - t, y[0], z0), (x[0], y[1], z1), material, walkable=False)
    if "r" in sides:
        b.box(place, (x[1], y[0], z0), (x[1] + t, y[1], z1), material, walkable=False)
    if "f" in sides:
        b.box(place, (x[0] - t, y[1], z0), (x[1] + t, y[1] + t, z1), material, walkable=False)
    if "b" in sides:
        b.box(place, (x[0] - t, y[0] - t, z0), (x[1] + t, y[0], z1), material, walkable=False)
    if ceiling:
        b.box(place, (x[0] - t, y[0] - t, z1), (x[1] + t, y[1] + t, z1 + 0.2), "paint", 1.1,
              walkable=False)


# --------------------------------------------------------------------------------------------
# Escalators
# --------------------------------------------------------------------------------------------


@dataclass
class Escalator:
    """An escalator in a local frame: entry comb at y = 0, level z = 0, running along +y.

    ``rise_m`` > 0 goes up, < 0 goes down (for a walker entering at y = 0). Steps (chain pitch
    ``step_m``, 0.4 m) move along +y at ``speed_mps``; they run flat for ``flat_m`` after the entry
    comb, incline at ``angle_deg`` and run flat again for ``flat_m`` before the exit comb.
    """

    place: Placement
    width_m: float
    rise_m: float
    speed_mps: float
    angle_deg: float = 30.0
    flat_m: float = 1.2
    step_m: float = 0.4
    stair_id: int = 0
    rng_offset: np.ndarray = field(default_factory=lambda: np.zeros((1, 2), np.float32))

    @property
    def run_m(self) -> float:
        return abs(self.rise_m) / np.tan(np.radians(self.angle_deg))

    @property
    def path_len_m(self) -> float:
        return 2 * self.flat_m + abs(self.rise_m) / np.sin(np.radians(self.angle_deg))

    @property
    def exit_y_m(self) -> float:
        return 2 * self.flat_m + self.run_m

    def path(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local (y, z) of the chain at arc length ``s`` (the front edge of a step there)."""
        a = np.radians(self.angle_deg)
        s = np.asarray(s, np.float64)
        L_inc = abs(self.rise_m) / np.sin(a)
        sgn = np.sign(self.rise_m)
        s1 = np.clip(s - self.flat_m, 0.0, L_inc)
        y = np.minimum(s, self.flat_m) + s1 * np.cos(a) + np.maximum(s - self.flat_m - L_inc, 0.0)
        z = sgn * s1 * np.sin(a)
        return y, z

    def step_fronts(self, t_s: float) -> np.ndarray:
        """Chain coordinates of all visible steps at time ``t_s``."""
        n = int(np.ceil(self.path_len_m / self.step_m)) + 1
        s = (np.arange(n) * self.step_m + self.speed_mps * t_s) % (n * self.step_m)
        return np.sort(s[s < self.path_len_m + self.step_m])

    def faces_at(self, t_s: float) -> FaceSet:
        s = self.step_fronts(t_s) - self.step_m  # the entry comb hides the first one
        y0, z0 = self.path(np.maximum(s, 0.0) if False else s)
        y0 = np.where(s < 0, s, y0)
        y1, _ = self.path(s + self.step_m)
        y1 = np.where(s + self.step_m < 0, s + self.step_m, y1)
        gap = 0.008
        n = s.shape[0]
        w = self.width_m
        z_top = z0 - 0.006 * (np.abs(np.gradient(z0)) < 1e-6)  # flat steps sit under the combs
        lo = np.stack([np.full(n, -w / 2), y0, z_top - 0.35], axis=1)
        depth = np.maximum(y1 - y0 - gap, 0.05)
        ex = np.repeat(self.place.vector(np.array([w, 0.0, 0.0]))[None], n, 0)
        ey = self.place.vector(np.stack([np.zeros(n), depth, np.zeros(n)], axis=1))
        ez = np.repeat(self.place.vector(np.array([0.0, 0.0, 0.35]))[None], n, 0)
        verts, normals = box_faces(self.place.point(lo), ex, ey, ez)
        m = verts.shape[0]
        # yellow strip on the down-slope edge of each tread, 1 mm above it
        sd = 0.05
        if self.rise_m >= 0:
            ya, yb = y0, y0 + sd
        else:
            ya, yb = y0 + depth - sd, y0 + depth
        zz = z_top + 0.001
        strips = np.stack([
            np.stack([np.full(n, -w / 2), ya, zz], 1), np.stack([np.full(n, w / 2), ya, zz], 1),
            np.stack([np.full(n, w / 2), yb, zz], 1), np.stack([np.full(n, -w / 2), yb, zz], 1)],
            axis=1)
        sv = self.place.point(strips.reshape(-1, 3)).reshape(n, 4, 3)
        sn = np.repeat(np.array([[0.0, 0.0, 1.0]]), n, 0)
        allv = np.concatenate([verts, sv])
        alln = np.concatenate([normals, sn])
        k = allv.shape[0]
        mat = np.concatenate([np.full(m, MAT["metal"], np.int16), np.full(n, MAT["yellow"],
                                                                          np.int16)])
        tint = np.array([TINTS[MATERIALS[i]] for i in mat], np.float32)
        tu = allv[:, 1] - allv[:, 0]
        tu /= np.linalg.norm(tu, axis=-1, keepdims=True)
        tv = np.cross(alln, tu)
        # texture moves with the step: offset along the step's travel (texels)
        off = np.zeros((k, 2), np.float32)
        return FaceSet(allv, alln, mat, np.full(k, 0.9, np.float32), tint, tu, tv, off,
                       np.zeros(k, bool), np.full(k, -1 - self.stair_id, np.int32))

    def edges_at(self, t_s: float) -> np.ndarray:
        """World end points (k, 2, 3) of the visible step edges of the moving steps at ``t_s``:
        riser tops (up) or drop edges (down) where neighbouring treads differ by > 2 cm."""
        s = self.step_fronts(t_s) - self.step_m
        y0, z0 = self.path(s)
        y1, z1 = self.path(s + self.step_m)
        w = self.width_m
        if self.rise_m >= 0:
            # the step in front (s) is lower: the riser of the step at s + L shows, top at z1
            sel = (z1 - z0 > 0.02) & (s > 0)
            yy, zz = y1[sel], z1[sel]
        else:
            sel = (z0 - z1 > 0.02) & (s > 0)
            yy, zz = y1[sel] - 0.008, z0[sel]
        k = len(yy)
        a = np.stack([np.full(k, -w / 2), yy, zz], 1)
        b = np.stack([np.full(k, w / 2), yy, zz], 1)
        return np.stack([self.place.point(a), self.place.point(b)], 1) if k else np.zeros(
            (0, 2, 3))

    def truth(self, stair_id: int, t_s: float = 0.0) -> StaircaseTruth:
        """Steps of the inclined part at ``t_s`` (their edges move at ``speed_mps``)."""
        a = np.radians(self.angle_deg)
        r = self.step_m * np.sin(a)
        tr = self.step_m * np.cos(a)
        n = int(round(abs(self.rise_m) / r))
        w = self.width_m
        steps = []
        for i in range(1, n + 1):
            # the i-th visible edge of the incline: a riser top (up) or a drop (down)
            y_edge = self.flat_m + i * tr
            if self.rise_m > 0:
                steps.append(step_truth(self.place, -w / 2, w / 2, y_edge, i * r, r, y_edge + tr,
                                         tr, w))
            else:
                steps.append(step_truth(self.place, -w / 2, w / 2, y_edge, -(i - 1) * r, r,
                                         y_edge - tr, tr, w))
        kind: StairKind = "escalator_up" if self.rise_m > 0 else "escalator_down"
        return StaircaseTruth(id=stair_id, kind=kind, direction="up" if self.rise_m > 0 else "down",
                              steps=tuple(steps), riser_m=float(r), tread_m=float(tr),
                              width_m=w, escalator_speed_mps=self.speed_mps)


def add_escalator(b: SceneBuilder, esc: Escalator, exit_hall_m: float = 6.0,
                  end_wall: bool = True) -> StaircaseTruth:
    """Register a moving escalator, its balustrades, combs and the two floors it connects.

    The exit hall runs ``exit_hall_m`` beyond the exit comb and ends in a wall (``end_wall``;
    without it the walk can go on over floors the scenario adds)."""
    p = esc.place
    w = esc.width_m
    H = esc.rise_m
    a = np.radians(esc.angle_deg)
    y_in0, y_in1 = esc.flat_m, esc.flat_m + esc.run_m
    y_exit = esc.exit_y_m
    # balustrades: inclined glass panel + rubber handrail on each side, solid skirt below
    for sx in (-1.0, 1.0):
        xa = sx * (w / 2 + 0.02)
        xb = sx * (w / 2 + 0.12)
        lo_x, hi_x = min(xa, xb), max(xa, xb)
        # flat parts
        z_hi = max(H, 0.0)
        z_lo = min(H, 0.0)
        b.box(p, (lo_x, -0.8, min(0.0, H) - 0.5 if H < 0 else -0.5),
              (hi_x, y_in0, 0.0 + 0.95), "glass", 1.0, walkable=False)
        b.box(p, (lo_x, y_in1, H - 0.5), (hi_x, y_exit + 0.8, H + 0.95), "glass", 1.0,
              walkable=False)
        # inclined part
        o = p.point(np.array([lo_x, y_in0, -0.5 + 0.0]))
        e2 = p.vector(np.array([0.0, esc.run_m, H]))
        e3 = p.vector(np.array([0.0, -np.sin(a) * np.sign(H), np.cos(a)]) * 1.45 / np.cos(a))
        e3 = p.vector(np.array([0.0, -np.sign(H) * np.sin(a), np.cos(a)]) * 1.45)
        e1 = np.cross(e2, e3)
        e1 = e1 / np.linalg.norm(e1) * (hi_x - lo_x)
        o_fix = o if e1 @ p.vector(np.array([1.0, 0, 0])) > 0 else o - e1
        if (np.cross(e1, e2) @ e3) < 0:
            e1 = -e1
            o_fix = o - e1 if e1 @ p.vector(np.array([1.0, 0, 0])) < 0 else o
        b.oriented_box(o_fix, e1, e2, e3, "glass", 1.0, walkable=False)
        # handrail along the top of the inclined panel
        top = p.point(np.array([(lo_x + hi_x) / 2 - 0.03, y_in0, 0.95]))
        e2r = p.vector(np.array([0.0, esc.run_m, H]))
        e3r = p.vector(np.array([0.0, -np.sign(H) * np.sin(a), np.cos(a)]) * 0.06)
        e1r = np.cross(e2r, e3r)
        e1r = e1r / np.linalg.norm(e1r) * 0.08
        if np.cross(e1r, e2r) @ e3r < 0:
            e1r = -e1r
        b.oriented_box(top, e1r, e2r, e3r, "rubber", 1.0, walkable=False)
        del z_hi, z_lo
    # entry and exit comb plates (floors around the escalator)
    floor = str(b.rng.choice(["tiles", "stone", "concrete"]))
    b.box(p, (-w / 2 - 0.15, -1.0, -0.2), (w / 2 + 0.15, 0.0, 0.0), "metal", 0.9)
    b.box(p, (-w / 2 - 3.0, -8.0, -0.2), (w / 2 + 3.0, -1.0, 0.0), floor, 0.9)
    for sx in (-1.0, 1.0):
        lo_x, hi_x = sorted((sx * (w / 2 + 0.15), sx * (w / 2 + 3.0)))
        b.box(p, (lo_x, -1.0, -0.2), (hi_x, 0.0, 0.0), floor, 0.9)
        b.box(p, (lo_x, y_exit, H - 0.2), (hi_x, y_exit + 1.0, H), floor, 0.9)
    b.box(p, (-w / 2 - 0.15, y_exit, H - 0.2), (w / 2 + 0.15, y_exit + 1.0, H), "metal", 0.9)
    y_hall = y_exit + exit_hall_m
    b.box(p, (-w / 2 - 3.0, y_exit + 1.0, H - 0.2), (w / 2 + 3.0, y_hall, H), floor, 0.9)
    # the hall at the exit ends in a wall (no unlabelled drop ahead of the walker)
    wall_mat = str(b.rng.choice(["paint", "brick", "concrete"]))
    if end_wall:
        b.box(p, (-w / 2 - 3.0, y_hall, H - 0.2), (w / 2 + 3.0, y_hall + 0.2, H + 3.0),
              wall_mat, walkable=False)
    # Open edges of a level get a 1.0 m glass balustrade, as in any public building: an
    # unguarded slab edge would be a real drop that no ground truth labels.
    rail_h, rail_t = 1.0, 0.03
    if H > 0:
        # the upper level's slab edge seen from below, guarded towards the incline
        b.box(p, (-w / 2 - 3.0, y_in1, H - 0.5), (-w / 2 - 0.2, y_hall, H), "concrete",
              0.9)
        b.box(p, (w / 2 + 0.2, y_in1, H - 0.5), (w / 2 + 3.0, y_hall, H), "concrete", 0.9)
        for lo_x, hi_x in ((-w / 2 - 3.0, -w / 2 - 0.2), (w / 2 + 0.2, w / 2 + 3.0)):
            b.box(p, (lo_x, y_in1, H), (hi_x, y_in1 + rail_t, H + rail_h), "glass", 1.0,
                  walkable=False)
            # truth: the slab edge is a storey-high drop behind its glass rail, no staircase
            b.ledge(p, (lo_x, y_in1, H), (hi_x, y_in1, H), H, rail_h, "glass")
        # the ground floor goes on beside the escalator and under the upper level (without
        # it the floor would end in a hole at the entry comb: a false "drop")
        for lo_x, hi_x in ((-w / 2 - 3.0, -w / 2 - 0.15), (w / 2 + 0.15, w / 2 + 3.0)):
            b.box(p, (lo_x, 0.0, -0.2), (hi_x, y_hall, 0.0), floor, 0.9)
    else:
        # lower level floor beyond the exit (and under the galleries), galleries at the top,
        # each gallery guarded at its end and along its outer side
        b.box(p, (-w / 2 - 3.0, y_in0, H - 0.2), (w / 2 + 3.0, y_exit, H), "concrete", 0.9)
        y_gal = y_in0 + 0.5 * esc.run_m
        for lo_x, hi_x in ((-w / 2 - 3.0, -w / 2 - 0.2), (w / 2 + 0.2, w / 2 + 3.0)):
            b.box(p, (lo_x, 0.0, H - 0.2), (hi_x, y_in0, H), "concrete", 0.9)  # under
            b.box(p, (lo_x, 0.0, -0.3), (hi_x, y_gal, 0.0), "concrete", 0.9)
            b.box(p, (lo_x, y_gal - rail_t, 0.0), (hi_x, y_gal, rail_h), "glass", 1.0,
                  walkable=False)
            # truth: the gallery's end is a storey-high drop to the lower level behind its
            # glass rail (the camera sees the edge, seldom the glass): a ledge, no staircase
            b.ledge(p, (lo_x, y_gal, 0.0), (hi_x, y_gal, 0.0), -H, rail_h, "glass")
        for x_out in (-w / 2 - 3.0, w / 2 + 3.0 - rail_t):
            b.box(p, (x_out, 0.0, 0.0), (x_out + rail_t, y_exit, rail_h), "glass", 1.0,
                  walkable=False)
    b.escalators.append(esc)
    st = esc.truth(esc.stair_id)
    b.staircases.append(st)
    return st


# --------------------------------------------------------------------------------------------
# Negatives (things that fool stair detectors)
# --------------------------------------------------------------------------------------------


def add_shelving(b: SceneBuilder, place: Placement, width: float = 2.0, depth: float = 0.35,
                 height: float = 2.0, n_shelves: int = 5) -> None:
    """A bookcase: side panels, horizontal boards at regular spacing, books on each shelf."""
    x0, x1 = -width / 2, width / 2
    b.box(place, (x0, 0.0, 0.0), (x0 + 0.02, depth, height), "wood", walkable=False)
    b.box(place, (x1 - 0.02, 0.0, 0.0), (x1, depth, height), "wood", walkable=False)
    b.box(place, (x0, depth - 0.01, 0.0), (x1, depth, height), "wood", 0.7, walkable=False)
    gap = height / n_shelves
    for k in range(n_shelves + 1):
        z = k * gap
        b.box(place, (x0, 0.0, max(z - 0.02, 0.0)), (x1, depth, max(z, 0.02)), "wood",
              walkable=False)
        if k < n_shelves:
            hbook = gap * float(b.rng.uniform(0.6, 0.9))
            b.box(place, (x0 + 0.03, 0.05, z), (x1 - 0.03, depth - 0.02, z + hbook), "books",
                  walkable=False)


def add_bench(b: SceneBuilder, place: Placement, length: float = 1.8) -> None:
    """A park bench: seat slats, back rest and legs."""
    for k in range(3):
        b.box(place, (-length / 2, 0.02 + k * 0.14, 0.42), (length / 2, 0.14 + k * 0.14, 0.45),
              "wood", walkable=False)
    for k in range(3):
        b.box(place, (-length / 2, 0.42, 0.55 + k * 0.12), (length / 2, 0.45, 0.64 + k * 0.12),
              "wood", walkable=False)
    for lx in (-length / 2 + 0.1, length / 2 - 0.15):
        b.box(place, (lx, 0.05, 0.0), (lx + 0.05, 0.1, 0.42), "metal", walkable=False)
        b.box(place, (lx, 0.38, 0.0), (lx + 0.05, 0.44, 0.9), "metal", walkable=False)


def add_ladder(b: SceneBuilder, place: Placement, height: float = 2.6, width: float = 0.45,
               lean_deg: float = 15.0, rung_m: float = 0.28) -> None:
    """A ladder leaning against a wall at y = 0 (local), its feet toward -y."""
    lean = np.radians(lean_deg)
    foot_y = -height * np.tan(lean)
    up = np.array([0.0, -foot_y, height])
    L = np.linalg.norm(up)
    u = up / L
    back = np.array([0.0, -u[2], u[1]])  # perpendicular to the rails, pointing away from wall
    for x in (-width / 2, width / 2 - 0.04):
        o = place.point(np.array([x, foot_y, 0.0]))
        e1 = place.vector(np.array([0.04, 0.0, 0.0]))
        e2 = place.vector(up)
        e3 = place.vector(back * -0.06)
        if np.cross(e1, e2) @ e3 < 0:
            e3 = -e3
        b.oriented_box(o, e1, e2, e3, "metal", 0.9)
    k = 1
    while k * rung_m < L - 0.1:
        p0 = np.array([-width / 2, foot_y, 0.0]) + u * (k * rung_m)
        o = place.point(p0)
        e1 = place.vector(np.array([width, 0.0, 0.0]))
        e2 = place.vector(u * 0.03)
        e3 = place.vector(back * -0.03)
        if np.cross(e1, e2) @ e3 < 0:
            e3 = -e3
        b.oriented_box(o, e1, e2, e3, "metal", 1.0)
        k += 1


def add_furniture(b: SceneBuilder, place: Placement) -> None:
    """A table with four legs, two chairs and a low cabinet (horizontal edges at many heights)."""
    rng = b.rng
    tw, td, th = float(rng.uniform(1.0, 1.6)), float(rng.uniform(0.7, 0.9)), 0.74
    b.box(place, (-tw / 2, 0.0, th - 0.04), (tw / 2, td, th), "wood", walkable=False)
    for lx in (-tw / 2, tw / 2 - 0.05):
        for ly in (0.0, td - 0.05):
            b.box(place, (lx, ly, 0.0), (lx + 0.05, ly + 0.05, th - 0.04), "wood",
                  walkable=False)
    for cx in (-0.35, 0.35):
        y0 = -0.55
        b.box(place, (cx - 0.22, y0, 0.43), (cx + 0.22, y0 + 0.42, 0.47), "wood",
              walkable=False)
        b.box(place, (cx - 0.22, y0, 0.47), (cx + 0.22, y0 + 0.04, 0.9), "wood", walkable=False)
        for lx in (cx - 0.22, cx + 0.18):
            for ly in (y0, y0 + 0.38):
                b.box(place, (lx, ly, 0.0), (lx + 0.04, ly + 0.04, 0.43), "metal",
                      walkable=False)
    cw = float(rng.uniform(0.8, 1.4))
    b.box(place, (tw / 2 + 0.6, 0.2, 0.0), (tw / 2 + 0.6 + cw, 0.65, 0.8), "wood", 0.8,
          walkable=False)
    b.box(place, (tw / 2 + 0.6, 0.18, 0.38), (tw / 2 + 0.6 + cw, 0.2, 0.40), "metal",
          walkable=False)
