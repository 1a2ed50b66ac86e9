"""Named scenarios: a scene plus a walking plan, drawn from a seed.

Every scenario starts with the walker standing still for about a second at the world origin,
heading +y (the convention of :mod:`assistant.types`). Staircases are placed at 0-45 degrees to
that heading. ``approach-*`` walks start 5-10 m from the first step and stop at it;
``climb-up`` / ``descend`` start 3-8 m away and traverse the whole flight; ``mixed-walk`` chains
several structures over a few minutes; ``demo`` walks toward and up a staircase in about 25 s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from assistant.sensing.simulate.motion import Action, Pause, Ride, Walk
from assistant.sensing.simulate.scene import (
    Escalator,
    Placement,
    Scene,
    SceneBuilder,
    StairSpec,
    add_bench,
    add_escalator,
    add_floor,
    add_furniture,
    add_ladder,
    add_room_walls,
    add_shelving,
    add_stair_down,
    add_stair_up,
    random_stair_spec,
    step_truth,
)
from assistant.types import Rig, StaircaseTruth

WALK_MPS = (1.0, 1.3)
STAIR_HZ = (1.3, 1.7)


@dataclass
class Setup:
    """What a scenario builder returns."""

    scene: Scene
    plan: list[Action]
    notes: str = ""


def _angle(rng: np.random.Generator, max_deg: float = 45.0) -> float:
    return float(np.radians(rng.uniform(0.0, max_deg)) * rng.choice([-1.0, 1.0]))


def _wp(place: Placement, x: float, y: float) -> tuple[float, float]:
    p = place.point(np.array([x, y, 0.0]))
    return float(p[0]), float(p[1])


def _light(rng: np.random.Generator) -> dict:
    """Lighting variation: direction, ambient fraction and the level of the empty background."""
    az = rng.uniform(0, 2 * np.pi)
    el = rng.uniform(np.radians(25), np.radians(80))
    return {"light_dir": (np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)),
            "ambient": float(rng.uniform(0.35, 0.7)), "background": float(rng.uniform(0.3, 0.9))}


def _surroundings(b: SceneBuilder, place: Placement, x: tuple[float, float],
                  y: tuple[float, float], z0: float, z1: float) -> None:
    """Distant walls so that the far view is not empty (materials vary by seed)."""
    mat = str(b.rng.choice(["paint", "brick", "concrete"]))
    add_room_walls(b, place, x, y, z0, z1, material=mat, sides="lrfb")


def _stair_mat(rng: np.random.Generator) -> str:
    return str(rng.choice(["concrete", "concrete", "wood", "carpet", "stone", "tiles"]))


# --------------------------------------------------------------------------------------------
# staircases
# --------------------------------------------------------------------------------------------


def _up_scene(rng: np.random.Generator, D: float, theta: float, spec: StairSpec | None = None
              ) -> tuple[SceneBuilder, Placement, StairSpec]:
    b = SceneBuilder(rng)
    spec = spec or random_stair_spec(rng)
    place = Placement((float(rng.uniform(-0.3, 0.3)), D, 0.0), theta)
    add_floor(b, Placement(), (-20, 20), (-6, D + 25), 0.0, str(rng.choice(["concrete",
                                                                           "tiles", "carpet"])))
    walls = str(rng.choice(["both", "left", "right", "none"]))
    rails = str(rng.choice(["both", "left", "right", "none"]))
    add_stair_up(b, place, spec, 0, material=_stair_mat(rng), walls=walls, handrails=rails,
                 top_len_m=8.0, terrace_m=float(rng.uniform(1.5, 4.0)), end_wall=True)
    _surroundings(b, Placement(), (-20, 20), (-6, D + 25), 0.0, 6.0)
    return b, place, spec


def approach_up(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(5.0, 10.0))
    theta = _angle(rng)
    b, place, spec = _up_scene(rng, D, theta)
    # stop with the toes ~0.3 m from the first riser (perpendicular distance)
    y_stop = D - 0.45 / max(np.cos(theta), 0.5)
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)),
                                           (float(rng.uniform(*WALK_MPS)),)), Pause(2.0, True)]
    return Setup(b.build("approach-up", False, **_light(rng)), plan,
                 f"approach an up flight from {D:.1f} m at {np.degrees(theta):.0f} deg")


def _down_scene(rng: np.random.Generator, D: float, theta: float,
                spec: StairSpec | None = None) -> tuple[SceneBuilder, Placement, StairSpec]:
    b = SceneBuilder(rng)
    spec = spec or random_stair_spec(rng)
    place = Placement((float(rng.uniform(-0.3, 0.3)), D, 0.0), theta)
    side = 9.0
    add_floor(b, place, (-spec.width_m / 2 - side, spec.width_m / 2 + side), (-D - 8, 0.0), 0.0,
              str(rng.choice(["concrete", "tiles", "carpet"])))
    add_stair_down(b, place, spec, 0, material=_stair_mat(rng),
                   walls=str(rng.choice(["both", "left", "right"])),
                   handrails=str(rng.choice(["both", "left", "right", "none"])),
                   side_floor_m=side, bottom_len_m=8.0)
    H = spec.n_steps * spec.riser_m
    _surroundings(b, place, (-spec.width_m / 2 - side, spec.width_m / 2 + side),
                  (-D - 8, (spec.n_steps - 1) * spec.tread_m + 8.0), -H, 4.0)
    return b, place, spec


def approach_down(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(5.0, 10.0))
    theta = _angle(rng)
    b, place, spec = _down_scene(rng, D, theta)
    y_stop = D - 0.40 / max(np.cos(theta), 0.5)
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)),
                                           (float(rng.uniform(*WALK_MPS)),)), Pause(2.0, True)]
    return Setup(b.build("approach-down", False, **_light(rng)), plan,
                 f"approach a down flight from {D:.1f} m at {np.degrees(theta):.0f} deg")


def _traverse_plan(rng: np.random.Generator, place: Placement, spec: StairSpec, D: float,
                   end_y: float, stop_first: bool) -> list[Action]:
    """Walk from the origin to the foot (or top) of a flight, then along its axis to ``end_y``."""
    x_off = float(rng.uniform(-0.25, 0.25)) * spec.width_m
    v = float(rng.uniform(*WALK_MPS))
    v_st = spec.tread_m * float(rng.uniform(*STAIR_HZ))
    before = _wp(place, x_off, -0.9)
    at = _wp(place, x_off, -0.15)
    run = (spec.n_steps - 1) * spec.tread_m
    top = _wp(place, x_off, run + 0.3)
    end = _wp(place, x_off, end_y)
    plan: list[Action] = [Pause(1.0)]
    if stop_first:
        plan += [Walk(((0.0, 0.0), before, at), (v, 0.7 * v)), Pause(float(rng.uniform(0.8, 2.0)),
                                                                     True),
                 Walk((at, top, end), (v_st, v))]
    else:
        plan += [Walk(((0.0, 0.0), before, at, top, end), (v, 0.8 * v, v_st, v))]
    plan.append(Pause(1.0))
    return plan


def climb_up(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(3.0, 8.0))
    theta = _angle(rng)
    b, place, spec = _up_scene(rng, D, theta)
    plan = _traverse_plan(rng, place, spec, D, (spec.n_steps - 1) * spec.tread_m + 2.5,
                          bool(rng.random() < 0.5))
    return Setup(b.build("climb-up", False, **_light(rng)), plan,
                 f"walk {D:.1f} m to an up flight of {spec.n_steps} and climb it")


def descend(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(3.0, 8.0))
    theta = _angle(rng)
    b, place, spec = _down_scene(rng, D, theta)
    plan = _traverse_plan(rng, place, spec, D, (spec.n_steps - 1) * spec.tread_m + 3.0,
                          bool(rng.random() < 0.6))
    return Setup(b.build("descend", False, **_light(rng)), plan,
                 f"walk {D:.1f} m to a down flight of {spec.n_steps} and descend it")


def two_flights_landing(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(3.0, 7.0))
    theta = _angle(rng, 30.0)
    b = SceneBuilder(rng)
    s1 = random_stair_spec(rng, (4, 10), (1.0, 2.2))
    s2 = StairSpec(int(rng.integers(4, 11)), s1.riser_m, s1.tread_m, s1.width_m, s1.nosing_m)
    landing = float(rng.uniform(1.0, 1.6))
    place = Placement((0.0, D, 0.0), theta)
    add_floor(b, Placement(), (-20, 20), (-6, D + 30), 0.0, "concrete")
    mat = _stair_mat(rng)
    add_stair_up(b, place, s1, 0, material=mat, top_len_m=landing, flight=0)
    y2 = (s1.n_steps - 1) * s1.tread_m + landing
    z2 = s1.n_steps * s1.riser_m
    place2 = Placement(tuple(place.point(np.array([0.0, y2, z2]))), theta)
    add_stair_up(b, place2, s2, 1, material=mat, top_len_m=8.0, flight=1, base_z_m=-z2,
                 terrace_m=2.0, end_wall=True)
    _surroundings(b, Placement(), (-20, 20), (-6, D + 30), 0.0, 8.0)
    v = float(rng.uniform(*WALK_MPS))
    v_st = s1.tread_m * float(rng.uniform(*STAIR_HZ))
    x = 0.0
    run1 = (s1.n_steps - 1) * s1.tread_m
    run2 = (s2.n_steps - 1) * s2.tread_m
    pts = ((0.0, 0.0), _wp(place, x, -0.9), _wp(place, x, -0.15), _wp(place, x, run1 + 0.2),
           _wp(place, x, y2 - 0.15), _wp(place, x, y2 + run2 + 0.3), _wp(place, x, y2 + run2 + 2.5))
    plan: list[Action] = [Pause(1.0), Walk(pts, (v, 0.8 * v, v_st, 0.8 * v, v_st, v)), Pause(1.0)]
    return Setup(b.build("two-flights-landing", False, **_light(rng)), plan,
                 f"two up flights of {s1.n_steps} and {s2.n_steps} with a {landing:.1f} m landing")


def kerb(rng: np.random.Generator, rig: Rig) -> Setup:
    D = float(rng.uniform(4.0, 8.0))
    theta = _angle(rng, 30.0)
    r = float(rng.uniform(0.10, 0.16))
    b = SceneBuilder(rng)
    place = Placement((0.0, D, 0.0), theta)
    road_w = float(rng.uniform(6.0, 9.0))
    add_floor(b, place, (-30, 30), (-D - 6, 0.0), 0.0, "stone")
    add_floor(b, place, (-30, 30), (0.0, road_w), -r, "asphalt", 0.8)
    add_floor(b, place, (-30, 30), (road_w, road_w + 6), 0.0, "stone")
    # a second kerb (up) across the road, and building walls
    add_room_walls(b, place, (-30, 30), (-D - 6, road_w + 6), -r, 8.0, "brick", sides="fb")
    st_down = StaircaseTruth(0, "fixed", "down", (step_truth(place, -30, 30, 0.0, 0.0, r, -1.0,
                                                              1.0, 60.0),), r, 1.0, 60.0)
    st_up = StaircaseTruth(1, "fixed", "up", (step_truth(place, -30, 30, road_w, 0.0, r,
                                                          road_w + 1.0, 1.0, 60.0),), r, 1.0,
                           60.0)
    b.staircases += [st_down, st_up]
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), _wp(place, 0.0, -0.3)), (v,)),
                          Pause(float(rng.uniform(1.0, 2.5)), True),
                          Walk((_wp(place, 0.0, -0.3), _wp(place, 0.0, road_w / 2)), (0.9 * v,)),
                          Pause(1.0)]
    return Setup(b.build("kerb", False, **_light(rng)), plan,
                 f"walk to a {100 * r:.0f} cm kerb, step down onto the road")


def _escalator(rng: np.random.Generator, up: bool) -> Setup:
    D = float(rng.uniform(4.0, 8.0))
    theta = _angle(rng, 25.0)
    rise = float(rng.uniform(3.0, 5.0)) * (1 if up else -1)
    speed = float(rng.uniform(0.3, 0.75))
    b = SceneBuilder(rng)
    place = Placement((0.0, D, 0.0), theta)
    esc = Escalator(place, width_m=float(rng.choice([0.6, 0.8, 1.0])), rise_m=rise,
                    speed_mps=speed, angle_deg=float(rng.choice([27.3, 30.0, 35.0])), stair_id=0)
    add_floor(b, place, (-15, 15), (-D - 6, -8.0), 0.0, "tiles")
    # the floor beside the escalator: the upper level for a down escalator, the ground floor
    # (under the upper level) for an up one; it never ends in an unlabelled hole
    y_side = esc.exit_y_m if not up else esc.exit_y_m + 6.0
    add_floor(b, place, (-15, -esc.width_m / 2 - 3.0), (-8.0, y_side), 0.0, "tiles")
    add_floor(b, place, (esc.width_m / 2 + 3.0, 15), (-8.0, y_side), 0.0, "tiles")
    add_escalator(b, esc)
    lo = min(0.0, rise)
    _surroundings(b, place, (-15, 15), (-D - 6, esc.exit_y_m + 6.0), lo, max(0.0, rise) + 4.0)
    v = float(rng.uniform(*WALK_MPS))
    s_board = 0.35
    s_exit = esc.path_len_m - 0.2
    y_exit, _ = esc.path(np.array(s_exit))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), _wp(place, 0.0, -0.5)), (v,)),
                          Pause(float(rng.uniform(0.5, 1.5)), True),
                          Walk((_wp(place, 0.0, -0.5), _wp(place, 0.0, s_board)), (0.5,)),
                          Ride(0, s_board, s_exit),
                          Walk((_wp(place, 0.0, float(y_exit)), _wp(place, 0.0, float(y_exit)
                                                                     + 2.5)), (v,)), Pause(1.0)]
    name = "escalator-up" if up else "escalator-down"
    return Setup(b.build(name, False, **_light(rng)), plan,
                 f"ride an escalator {'up' if up else 'down'} {abs(rise):.1f} m at "
                 f"{speed:.2f} m/s")


def escalator_up(rng: np.random.Generator, rig: Rig) -> Setup:
    return _escalator(rng, True)


def escalator_down(rng: np.random.Generator, rig: Rig) -> Setup:
    return _escalator(rng, False)


# --------------------------------------------------------------------------------------------
# negatives
# --------------------------------------------------------------------------------------------


def _straight(rng: np.random.Generator, length: float, end_pause: float = 1.5) -> list[Action]:
    v = float(rng.uniform(*WALK_MPS))
    return [Pause(1.0), Walk(((0.0, 0.0), (float(rng.uniform(-0.3, 0.3)), length)), (v,)),
            Pause(end_pause, True)]


def corridor(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    w = float(rng.uniform(1.6, 3.0))
    L = 30.0
    hgt = float(rng.uniform(2.5, 3.2))
    p = Placement()
    add_floor(b, p, (-w / 2, w / 2), (-3, L), 0.0, str(rng.choice(["tiles", "carpet",
                                                                     "concrete"])))
    add_room_walls(b, p, (-w / 2, w / 2), (-3, L), 0.0, hgt, "paint", sides="lrfb", ceiling=True)
    # skirting boards, door frames, ceiling light strips: many horizontal and parallel lines
    for sx in (-1, 1):
        xa = sx * w / 2
        b.box(p, (min(xa, xa - sx * 0.015), -3, 0.0), (max(xa, xa - sx * 0.015), L, 0.1), "wood",
              walkable=False)
        y = 2.0
        while y < L - 2:
            dw = 0.9
            b.box(p, (min(xa, xa - sx * 0.03), y, 0.0), (max(xa, xa - sx * 0.03), y + dw, 2.05),
                  "wood", 0.8, walkable=False)
            y += float(rng.uniform(3.0, 6.0))
    y = 1.0
    while y < L:
        b.box(p, (-0.3, y, hgt - 0.03), (0.3, y + 1.2, hgt), "white_paint", 1.3, walkable=False)
        y += 2.5
    return Setup(b.build("corridor", True, **_light(rng)), _straight(rng, float(rng.uniform(10,
                                                                                        16))),
                 f"a {w:.1f} m wide corridor with doors and light strips")


def shelving(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(5.0, 9.0))
    theta = _angle(rng, 30.0)
    p = Placement((0.0, D, 0.0), theta)
    add_floor(b, Placement(), (-12, 12), (-4, D + 8), 0.0, "carpet")
    add_room_walls(b, Placement(), (-12, 12), (-4, D + 1.0), 0.0, 3.0, "paint", sides="lrfb")
    for k in range(int(rng.integers(1, 4))):
        add_shelving(b, Placement(tuple(p.point(np.array([k * 2.1 - 2.1, 0.0, 0.0]))), theta),
                     width=2.0, height=float(rng.uniform(1.6, 2.2)),
                     n_shelves=int(rng.integers(4, 7)))
    y_stop = D - 0.8 / max(np.cos(theta), 0.5)
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)), (v,)), Pause(2.0, True)]
    return Setup(b.build("shelving", True, **_light(rng)), plan, "walk up to a bookcase")


def tiles(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    add_floor(b, Placement(), (-10, 10), (-4, 25), 0.0, "tiles", 1.0)
    add_room_walls(b, Placement(), (-10, 10), (-4, 25), 0.0, 3.5, "paint", sides="lrfb")
    # tiles aligned with the walking direction: grout lines parallel and perpendicular to it
    return Setup(b.build("tiles", True, **_light(rng)), _straight(rng, float(rng.uniform(8, 14))),
                 "a hall with a tiled floor (parallel grout lines)")


def crossing(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(1.5, 4.0))
    road_w = float(rng.uniform(7.0, 10.0))
    p = Placement((0.0, D, 0.0), _angle(rng, 10.0))
    add_floor(b, p, (-30, 30), (-D - 5, road_w + 8), 0.0, "asphalt", 0.8)
    # bars 0.5 m wide with 0.5 m gaps, long axis along the road (across the walking direction),
    # 3-4 m long: seen by the walker as parallel horizontal edges, like steps
    stripe = 0.5
    half = float(rng.uniform(1.5, 2.0))
    y = 0.3
    while y < road_w - 0.5:
        b.box(p, (-half, y, 0.0), (half, y + stripe, 0.003), "white_paint", 1.2, walkable=True)
        y += 2 * stripe
    add_room_walls(b, p, (-30, 30), (-D - 5, road_w + 8), 0.0, 10.0, "brick", sides="fb")
    pts = ((0.0, 0.0), _wp(p, 0.0, road_w + 1.0))
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(pts, (v,)), Pause(1.0)]
    return Setup(b.build("crossing", True, **_light(rng)), plan,
                 "walk across a zebra crossing (flush painted stripes, no kerb)")


def ramp(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(4.0, 7.0))
    slope = np.radians(rng.uniform(4.0, 8.0))
    L = float(rng.uniform(4.0, 7.0))
    w = float(rng.uniform(1.2, 2.5))
    p = Placement((0.0, D, 0.0), _angle(rng, 25.0))
    add_floor(b, Placement(), (-15, 15), (-5, D + 20), 0.0, "concrete")
    H = L * np.tan(slope)
    # a 0.3 m slab whose top surface runs from (y 0, z 0) to (y L, z H)
    o = p.point(np.array([-w / 2, 0.3 * np.sin(slope), -0.3 * np.cos(slope)]))
    e1 = p.vector(np.array([w, 0.0, 0.0]))
    e2 = p.vector(np.array([0.0, L / np.cos(slope) * np.cos(slope), H]))
    e3 = p.vector(np.array([0.0, -np.sin(slope), np.cos(slope)]) * 0.3)
    b.oriented_box(o, e1, e2, e3, "concrete", 1.0, walkable=True)
    # the ramp leads onto a raised terrace that ends in a wall
    b.box(p, (-w / 2 - 2.0, L, 0.0), (w / 2 + 2.0, L + 8.0, H), "concrete", 1.0)
    b.box(p, (-w / 2 - 2.0, L + 8.0, 0.0), (w / 2 + 2.0, L + 8.2, H + 3.0), "brick",
          walkable=False)
    for sx in (-w / 2 - 0.1, w / 2):
        b.box(p, (sx, -0.5, 0.0), (sx + 0.1, L, H + 0.9), "concrete", 0.9, walkable=False)
    _surroundings(b, Placement(), (-15, 15), (-5, D + 20), 0.0, 5.0)
    pts = ((0.0, 0.0), _wp(p, 0.0, -0.8), _wp(p, 0.0, L + 2.5))
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(pts, (v, 0.8 * v)), Pause(1.0)]
    return Setup(b.build("ramp", True, **_light(rng)), plan,
                 f"walk up a {np.degrees(slope):.1f} deg ramp")


def ladder(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(4.0, 8.0))
    p = Placement((0.0, D, 0.0), _angle(rng, 20.0))
    add_floor(b, Placement(), (-10, 10), (-4, D + 4), 0.0, "concrete")
    add_room_walls(b, p, (-6, 6), (-D - 3, 0.0), 0.0, 3.5, str(rng.choice(["brick", "paint"])),
                   sides="f")
    add_ladder(b, Placement(tuple(p.point(np.array([float(rng.uniform(-0.5, 0.5)), 0.0, 0.0]))),
                            p.yaw), height=float(rng.uniform(2.2, 3.2)),
               lean_deg=float(rng.uniform(10, 20)))
    y_stop = D - 1.4
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)), (v,)), Pause(2.0, True)]
    return Setup(b.build("ladder", True, **_light(rng)), plan, "walk up to a ladder on a wall")


def benches(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(4.0, 8.0))
    add_floor(b, Placement(), (-12, 12), (-4, D + 14), 0.0, str(rng.choice(["stone",
                                                                              "concrete"])))
    theta = _angle(rng, 15.0)
    rows = int(rng.integers(3, 6))
    for k in range(rows):
        pl = Placement((float(rng.uniform(-0.3, 0.3)), D + k * 1.0, 0.0), theta)
        add_bench(b, pl, float(rng.uniform(1.5, 2.5)))
    _surroundings(b, Placement(), (-12, 12), (-4, D + 14), 0.0, 6.0)
    y_stop = D - 0.8
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)), (v,)), Pause(2.0, True)]
    return Setup(b.build("benches", True, **_light(rng)), plan, f"walk up to {rows} rows of "
                 "benches")


def furniture(rng: np.random.Generator, rig: Rig) -> Setup:
    b = SceneBuilder(rng)
    D = float(rng.uniform(4.0, 7.0))
    add_floor(b, Placement(), (-8, 8), (-4, D + 6), 0.0, str(rng.choice(["wood", "carpet"])))
    add_room_walls(b, Placement(), (-8, 8), (-4, D + 4), 0.0, 2.8, "paint", sides="lrfb",
                   ceiling=True)
    add_furniture(b, Placement((float(rng.uniform(-0.5, 0.5)), D, 0.0), _angle(rng, 30.0)))
    y_stop = D - 1.2
    v = float(rng.uniform(*WALK_MPS))
    plan: list[Action] = [Pause(1.0), Walk(((0.0, 0.0), (0.0, y_stop)), (v,)), Pause(2.0, True)]
    return Setup(b.build("furniture", True, **_light(rng)), plan, "walk into a furnished room")


# --------------------------------------------------------------------------------------------
# long walks
# --------------------------------------------------------------------------------------------


def mixed_walk(rng: np.random.Generator, rig: Rig) -> Setup:
    """A few minutes (about 3-3.5) through several structures, along +y:

    tiled hall -> up flight (id 0) -> upper floor past a bookcase -> down flight (id 1) ->
    benches -> escalator up (id 2) -> upper hall past furniture -> two down flights with a
    landing (ids 3, 4) -> pavement -> kerb down (id 5) -> wait, zebra crossing -> kerb up (id 6)
    -> pavement past a ladder on a wall -> up flight (id 7) -> terrace with a table -> escalator
    down (id 8) -> hall -> up flight (id 9) to a landing that ends in a wall.
    """
    b = SceneBuilder(rng)
    v = float(rng.uniform(*WALK_MPS))
    P0 = Placement()
    # 1: up flight at y = 8
    s1 = random_stair_spec(rng, (6, 12), (1.4, 2.5))
    H1 = s1.n_steps * s1.riser_m
    p1 = Placement((0.0, 8.0, 0.0), 0.0)
    add_floor(b, P0, (-8, 8), (-4, 8.0), 0.0, "tiles")
    add_stair_up(b, p1, s1, 0, material="concrete", walls="both", handrails="both", top_len_m=0.0)
    y_top = 8.0 + (s1.n_steps - 1) * s1.tread_m
    # 2: upper floor, bookcase at the side, then a down flight at y_top + 10
    y_d = y_top + 10.0
    add_floor(b, P0, (-8, 8), (y_top, y_d), H1, "carpet")
    add_shelving(b, Placement((-2.0, y_top + 5.0, H1), np.pi / 2), width=2.0)
    s2 = StairSpec(s1.n_steps, s1.riser_m, s1.tread_m, float(rng.uniform(1.2, 2.0)), 0.02)
    p2 = Placement((0.0, y_d, H1), 0.0)
    add_stair_down(b, p2, s2, 1, walls="both", handrails="right", side_floor_m=6.0,
                   bottom_len_m=0.5)
    y_bot = y_d + (s2.n_steps - 1) * s2.tread_m
    # 3: ground floor again with benches, then an escalator up
    y_e = y_bot + 12.0
    add_floor(b, P0, (-8, 8), (y_bot, y_e - 8.0), 0.0, "stone")
    for k in range(3):
        add_bench(b, Placement((2.5, y_bot + 3.0 + 1.2 * k, 0.0), 0.0), 1.8)
    H_e = float(rng.uniform(3.0, 3.6))
    esc = Escalator(Placement((0.0, y_e, 0.0), 0.0), 1.0, H_e, float(rng.uniform(0.4, 0.6)),
                    30.0, stair_id=2)
    add_escalator(b, esc, end_wall=False)  # the upper hall goes on
    for xs in ((-8.0, -esc.width_m / 2 - 3.0), (esc.width_m / 2 + 3.0, 8.0)):
        # the ground floor goes on beside the escalator and under the upper hall
        add_floor(b, P0, xs, (y_e - 8.0, y_e + esc.exit_y_m + 6.0), 0.0, "stone")
    y_exit, _ = esc.path(np.array(esc.path_len_m - 0.2))
    y_x = y_e + esc.exit_y_m  # the exit comb
    # 4: upper hall with furniture, then two down flights with a landing back to the ground
    y_d2 = y_x + 14.0
    add_floor(b, P0, (-8, 8), (y_x + 6.0, y_d2), H_e, "wood")
    add_furniture(b, Placement((3.0, y_x + 7.0, H_e), 0.0))
    n_tot = int(round(H_e / 0.17))
    n3 = n_tot // 2
    n4 = n_tot - n3
    r = H_e / n_tot
    t = float(np.clip(0.63 - 2 * r, 0.25, 0.34))
    landing = float(rng.uniform(1.0, 1.5))
    s3 = StairSpec(n3, r, t, 1.6, 0.0)
    s4 = StairSpec(n4, r, t, 1.6, 0.0)
    add_stair_down(b, Placement((0.0, y_d2, H_e), 0.0), s3, 3, walls="both", handrails="both",
                   side_floor_m=6.0, bottom_len_m=landing, flight=0)
    y_l = y_d2 + (n3 - 1) * t + landing
    add_stair_down(b, Placement((0.0, y_l, H_e - n3 * r), 0.0), s4, 4, walls="both",
                   handrails="both", side_floor_m=1.0, bottom_len_m=0.5, flight=1)
    y_g = y_l + (n4 - 1) * t  # back on the ground
    # 5: pavement, kerb down, zebra crossing, kerb up
    y_k = y_g + 8.0
    rk = float(rng.uniform(0.10, 0.15))
    road_w = 7.0
    add_floor(b, P0, (-8, 8), (y_g, y_k), 0.0, "stone")
    add_floor(b, P0, (-8, 8), (y_k, y_k + road_w), -rk, "asphalt", 0.8)
    add_floor(b, P0, (-8, 8), (y_k + road_w, y_k + road_w + 5.0), 0.0, "stone")
    yy = y_k + 0.4
    while yy < y_k + road_w - 0.5:
        b.box(P0, (-1.8, yy, -rk), (1.8, yy + 0.5, -rk + 0.003), "white_paint", 1.2)
        yy += 1.0
    b.staircases += [
        StaircaseTruth(5, "fixed", "down", (step_truth(P0, -8, 8, y_k, 0.0, rk, y_k - 1.0, 1.0,
                                                       16.0),), rk, 1.0, 16.0),
        StaircaseTruth(6, "fixed", "up", (step_truth(P0, -8, 8, y_k + road_w, 0.0, rk,
                                                     y_k + road_w + 1.0, 1.0, 16.0),), rk, 1.0,
                       16.0)]
    # 6: pavement past a ladder leaning on a wall, an up flight to a terrace, an escalator down
    # back to the ground, a hall, and a last up flight onto a landing closed by a wall
    y_p = y_k + road_w  # top of the kerb
    y_s7 = y_p + 16.0
    add_floor(b, P0, (-8, 8), (y_p + 5.0, y_s7), 0.0, "stone")
    wall = Placement((3.0, y_p + 7.0, 0.0), -np.pi / 2)  # local +y points to world +x
    add_room_walls(b, wall, (-3.0, 3.0), (-1.0, 0.0), 0.0, 3.0, "brick", sides="f")
    add_ladder(b, Placement(tuple(wall.point(np.array([0.0, 0.0, 0.0]))), wall.yaw),
               height=float(rng.uniform(2.2, 2.8)), lean_deg=float(rng.uniform(10, 20)))
    s7 = random_stair_spec(rng, (8, 12), (1.4, 2.5))
    H7 = s7.n_steps * s7.riser_m
    add_stair_up(b, Placement((0.0, y_s7, 0.0), 0.0), s7, 7, material=_stair_mat(rng),
                 walls="both", handrails="both", top_len_m=0.0)
    y_top7 = y_s7 + (s7.n_steps - 1) * s7.tread_m
    y_e2 = y_top7 + 11.0
    add_floor(b, P0, (-8, 8), (y_top7, y_e2), H7, "tiles")
    add_furniture(b, Placement((-3.0, y_top7 + 5.0, H7), 0.0))
    esc2 = Escalator(Placement((0.0, y_e2, H7), 0.0), 0.8, -H7, float(rng.uniform(0.4, 0.6)),
                     30.0, stair_id=8)
    hall = 12.0
    add_escalator(b, esc2, exit_hall_m=hall, end_wall=False)
    y_exit2, _ = esc2.path(np.array(esc2.path_len_m - 0.2))
    y_x2 = y_e2 + esc2.exit_y_m
    y_s9 = y_x2 + hall
    s9 = random_stair_spec(rng, (4, 9), (1.2, 2.0))
    add_stair_up(b, Placement((0.0, y_s9, 0.0), 0.0), s9, 9, material=_stair_mat(rng),
                 walls="both", handrails="right", top_len_m=4.5, terrace_m=1.0, end_wall=True)
    y_top9 = y_s9 + (s9.n_steps - 1) * s9.tread_m
    y_end = y_top9 + 5.0
    _surroundings(b, P0, (-8, 8), (-4, y_end), 0.0, H_e + 3.0)
    v_st7 = s7.tread_m * 1.5
    v_st9 = s9.tread_m * 1.5
    v_st = s1.tread_m * 1.5
    v_st3 = t * 1.5
    plan: list[Action] = [
        Pause(1.0),
        Walk(((0.0, 0.0), (0.0, 7.1), (0.0, 7.85), (0.0, y_top + 0.3), (0.0, y_top + 4.0),
              (0.5, y_top + 5.0), (0.0, y_d - 0.15), (0.0, y_bot + 0.3), (0.0, y_bot + 2.0)),
             (v, 0.8 * v, v_st, v, 0.7 * v, v, v_st, v)),
        Pause(2.0, True),
        Walk(((0.0, y_bot + 2.0), (-0.5, y_bot + 6.0), (0.0, y_e - 0.5)), (v, v)),
        Pause(1.0, True),
        Walk(((0.0, y_e - 0.5), (0.0, y_e + 0.35)), (0.5,)),
        Ride(0, 0.35, esc.path_len_m - 0.2),
        Walk(((0.0, y_e + float(y_exit)), (0.0, y_x + 5.0), (-0.8, y_x + 8.0),
              (0.0, y_d2 - 0.9), (0.0, y_d2 - 0.15)), (v, 0.8 * v, v, 0.6 * v)),
        Pause(1.5, True),
        Walk(((0.0, y_d2 - 0.15), (0.0, y_d2 + (n3 - 1) * t + 0.2), (0.0, y_l - 0.15),
              (0.0, y_g + 0.3), (0.0, y_g + 3.0), (0.0, y_k - 0.3)),
             (v_st3, 0.7 * v, v_st3, 0.8 * v, v)),
        Pause(float(rng.uniform(6.0, 9.0)), True),  # waiting to cross
        Walk(((0.0, y_k - 0.3), (0.0, y_p + 2.0)), (0.9 * v,)),
        Pause(1.0),
        Walk(((0.0, y_p + 2.0), (0.4, y_p + 6.0), (0.0, y_p + 10.0), (0.0, y_s7 - 0.9),
              (0.0, y_s7 - 0.15)), (v, v, v, 0.6 * v)),
        Pause(1.5, True),
        Walk(((0.0, y_s7 - 0.15), (0.0, y_top7 + 0.3), (0.0, y_top7 + 3.0), (0.6, y_top7 + 6.0),
              (0.0, y_e2 - 0.5)), (v_st7, 0.8 * v, v, v)),
        Pause(1.0, True),
        Walk(((0.0, y_e2 - 0.5), (0.0, y_e2 + 0.35)), (0.5,)),
        Ride(1, 0.35, esc2.path_len_m - 0.2),
        Walk(((0.0, y_e2 + float(y_exit2)), (0.0, y_x2 + 4.0), (-0.7, y_x2 + 7.0),
              (0.0, y_s9 - 0.9), (0.0, y_s9 - 0.15)), (v, 0.8 * v, v, 0.6 * v)),
        Pause(1.0, True),
        Walk(((0.0, y_s9 - 0.15), (0.0, y_top9 + 0.3), (0.0, y_top9 + 1.2)),
             (v_st9, 0.6 * v)),
        Pause(2.0),
    ]
    return Setup(b.build("mixed-walk", False, **_light(rng)), plan,
                 "hall, up flight, bookcase, down flight, benches, escalator up, furniture, "
                 "two down flights with a landing, kerb, zebra crossing, kerb, ladder, up flight, "
                 "escalator down, up flight")


def demo(rng: np.random.Generator, rig: Rig) -> Setup:
    """A walk toward and up a staircase: about 25 s."""
    D = float(rng.uniform(8.0, 10.0))
    theta = _angle(rng, 20.0)
    spec = StairSpec(int(rng.integers(8, 12)), 0.17, 0.29, 1.8, 0.02)
    b, place, spec = _up_scene(rng, D, theta, spec)
    plan = _traverse_plan(rng, place, spec, D, (spec.n_steps - 1) * spec.tread_m + 2.0, True)
    return Setup(b.build("demo", False, **_light(rng)), plan,
                 f"demo: walk {D:.1f} m to {spec.n_steps} steps up, stop, climb")


BUILDERS: dict[str, Callable[[np.random.Generator, Rig], Setup]] = {
    "approach-up": approach_up,
    "approach-down": approach_down,
    "climb-up": climb_up,
    "descend": descend,
    "two-flights-landing": two_flights_landing,
    "escalator-up": escalator_up,
    "escalator-down": escalator_down,
    "kerb": kerb,
    "corridor": corridor,
    "shelving": shelving,
    "tiles": tiles,
    "crossing": crossing,
    "ramp": ramp,
    "ladder": ladder,
    "benches": benches,
    "furniture": furniture,
    "mixed-walk": mixed_walk,
    "demo": demo,
}
