"""Indoor worlds: a room, furniture-like boxes and a target person, all textured boxes.

Frames and units: local NED in metres, the floor at ``z = 0`` (so heights are ``-z``).
Every solid is a :class:`Box`: a centre, half sizes along its own axes and a yaw about
the down axis, with one texture per face. The room itself is a box seen from inside.

The target is a standing person (legs, torso, head, face plate) whose face, the plate, is
centred 1.8 m above the floor and looks along the person's yaw. The ground-truth target
point is the centre of that face (:attr:`World.target_face_center`).

- :func:`named_world` builds ``paper-room`` (the paper's layout: target at [5 5 0] m, the
  drone starting at [0 0 -5] m, furniture around), ``office`` and ``empty-room``.
- :func:`random_world` draws a room for training: size, textures, tints, lighting,
  furniture, faceless distractor people, the target's place, face and clothes.

Face index of a box, used by the renderer and by :attr:`Box.textures`:
0 ``-x``, 1 ``+x`` (the front of a person), 2 ``-y``, 3 ``+y``, 4 ``-z`` (top), 5 ``+z``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from sim.world_textures import SURFACE_NAMES, texture_atlas, texture_index

FACE_HEIGHT_M = 1.8
FACE_SIZE_M = (0.20, 0.26)  # width, height of the front of the head
FRONT = 1


@dataclass(frozen=True)
class Box:
    """An oriented box; ``tile_m`` metres per texture repeat, 0 stretches one copy per face."""

    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    yaw: float = 0.0
    textures: tuple[str, str, str, str, str, str] = ("plain",) * 6
    tile_m: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    inside: bool = False


@dataclass(frozen=True)
class Lighting:
    """A directional light (unit vector of travel, NED) over an ambient level in [0, 1]."""

    direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    ambient: float = 0.55
    gain: float = 1.0


@dataclass(frozen=True)
class World:
    """Boxes, lighting and which box is the target's face plate (its ``+x`` face)."""

    name: str
    boxes: tuple[Box, ...]
    target_face: int
    target_feet: tuple[float, float, float]
    target_yaw: float
    lighting: Lighting = field(default_factory=Lighting)
    drone_start: tuple[float, float, float] = (0.0, 0.0, -5.0)

    @property
    def target_face_center(self) -> np.ndarray:
        """Centre of the target's face, NED metres."""
        plate = self.boxes[self.target_face]
        c, s = np.cos(plate.yaw), np.sin(plate.yaw)
        return np.asarray(plate.center) + plate.half_size[0] * np.array([c, s, 0.0])

    def face_corners(self) -> np.ndarray:
        """The four corners ``(4, 3)`` of the target's face, NED metres."""
        plate = self.boxes[self.target_face]
        c, s = np.cos(plate.yaw), np.sin(plate.yaw)
        right = np.array([-s, c, 0.0])
        centre = self.target_face_center
        hy, hz = plate.half_size[1], plate.half_size[2]
        return np.array(
            [centre + a * hy * right + np.array([0, 0, b * hz]) for a in (-1, 1) for b in (-1, 1)]
        )

    @functools.cached_property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Renderer input: geometry ``(N, 10)``, texture ids ``(N, 6)``, tints ``(N, 3)``.

        Geometry rows: centre (3), half sizes (3), cos yaw, sin yaw, tile_m, inside flag.
        """
        geom = np.array(
            [
                (*b.center, *b.half_size, np.cos(b.yaw), np.sin(b.yaw), b.tile_m, float(b.inside))
                for b in self.boxes
            ],
            dtype=np.float64,
        )
        tex = np.array([[texture_index(t) for t in b.textures] for b in self.boxes], np.int64)
        tint = np.array([b.tint for b in self.boxes], np.float64)
        return geom, tex, tint

    @property
    def atlas(self) -> np.ndarray:
        return texture_atlas()[0]

    def light_vector(self) -> np.ndarray:
        """``[lx, ly, lz, ambient, gain]`` with the direction normalised."""
        d = np.asarray(self.lighting.direction, float)
        d = d / np.linalg.norm(d)
        return np.array([*d, self.lighting.ambient, self.lighting.gain])


def room(
    size_x: tuple[float, float],
    size_y: tuple[float, float],
    height: float,
    wall: str = "brick",
    floor: str = "coffee",
    ceiling: str = "paper",
    tile_m: float = 1.5,
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> Box:
    """The room as a box seen from inside, walls at the given NED x/y bounds, floor z = 0."""
    (x0, x1), (y0, y1) = size_x, size_y
    return Box(
        center=((x0 + x1) / 2, (y0 + y1) / 2, -height / 2),
        half_size=((x1 - x0) / 2, (y1 - y0) / 2, height / 2),
        textures=(wall, wall, wall, wall, ceiling, floor),
        tile_m=tile_m,
        tint=tint,
        inside=True,
    )


def person(
    feet: tuple[float, float, float],
    yaw: float,
    face: str | None,
    shirt: tuple[float, float, float] = (0.2, 0.35, 0.8),
    trousers: tuple[float, float, float] = (0.25, 0.25, 0.3),
    skin: tuple[float, float, float] = (0.85, 0.65, 0.5),
    hair: tuple[float, float, float] = (0.3, 0.2, 0.1),
    face_tint: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> list[Box]:
    """Legs, torso, head and face plate of a person facing ``yaw``; the plate shows ``face``.

    The face plate is the last box; its ``+x`` face is the target's face. ``face=None``
    makes a distractor whose head shows hair all round.
    """
    x, y, z = feet
    hw, hh = FACE_SIZE_M[0] / 2, FACE_SIZE_M[1] / 2
    c, s = np.cos(yaw), np.sin(yaw)
    boxes = [
        Box((x, y, z - 0.5), (0.1, 0.17, 0.5), yaw, tint=trousers, tile_m=0.0),
        Box((x, y, z - 1.325), (0.12, 0.22, 0.325), yaw, tint=shirt, tile_m=0.0),
        Box((x, y, z - FACE_HEIGHT_M), (0.1, hw, hh), yaw, tint=skin if face else hair, tile_m=0.0),
    ]
    if face:
        # A thin plate in front of the head carries the face, untinted by the skin colour.
        plate = (x + 0.1 * c, y + 0.1 * s, z - FACE_HEIGHT_M)
        textures = ("plain", face, "plain", "plain", "plain", "plain")
        boxes.append(Box(plate, (0.004, hw, hh), yaw, textures, 0.0, face_tint))
    return boxes


def _yaw_towards(src: tuple[float, float], dst: tuple[float, float]) -> float:
    return float(np.arctan2(dst[1] - src[1], dst[0] - src[0]))


def paper_room() -> World:
    """The paper's scene: target at [5 5 0] m facing the drone's start at [0 0 -5] m."""
    feet = (5.0, 5.0, 0.0)
    yaw = _yaw_towards(feet[:2], (0.0, 0.0))
    boxes = [
        room((-4.0, 12.0), (-4.0, 12.0), 7.0, wall="brick", floor="coffee", ceiling="stone"),
        Box((9.0, 2.0, -0.4), (0.8, 1.4, 0.4), 0.0, ("coffee",) * 6, 0.6),
        Box((1.5, 9.5, -0.9), (0.4, 1.5, 0.9), 0.3, ("paper",) * 6, 0.8, (0.9, 0.8, 0.6)),
        Box((8.5, 6.0, -0.6), (0.6, 0.6, 0.6), 0.5, ("coins",) * 6, 0.5),
        Box((-2.0, 5.0, -1.2), (0.3, 1.0, 1.2), 0.0, ("gravel",) * 6, 0.7, (0.7, 0.8, 1.0)),
        Box((11.9, 5.0, -2.5), (0.05, 1.2, 0.9), 0.0, ("rocket",) * 6, 0.0),
        Box((5.0, 11.9, -2.5), (1.2, 0.05, 0.9), 0.0, ("cat",) * 6, 0.0),
        Box((3.0, 1.0, -0.35), (0.5, 0.5, 0.35), 0.8, ("grass",) * 6, 0.5),
    ]
    face_box = len(boxes) + 3
    boxes += person(feet, yaw, "face_astronaut", shirt=(0.95, 0.45, 0.15))
    return World("paper-room", tuple(boxes), face_box, feet, yaw)


def office() -> World:
    """A smaller room, target by a desk, a distractor person with their back turned."""
    feet = (4.0, -1.0, 0.0)
    yaw = _yaw_towards(feet[:2], (0.0, 0.0))
    boxes = [
        room((-3.0, 8.0), (-5.0, 5.0), 3.2, wall="stone", floor="gravel", ceiling="paper"),
        Box((5.0, 1.5, -0.38), (0.6, 1.0, 0.38), 0.0, ("coffee",) * 6, 0.5),
        Box((7.8, -2.0, -1.0), (0.2, 1.5, 1.0), 0.0, ("paper",) * 6, 0.6, (1.0, 0.9, 0.7)),
        Box((2.0, 4.9, -1.6), (1.0, 0.05, 0.7), 0.0, ("retina",) * 6, 0.0),
    ]
    boxes += person((6.0, 3.0, 0.0), 0.4, None, shirt=(0.3, 0.6, 0.3))
    face_box = len(boxes) + 3
    boxes += person(feet, yaw, "face_lfw_03", shirt=(0.7, 0.1, 0.2))
    return World("office", tuple(boxes), face_box, feet, yaw, drone_start=(0.0, 0.0, -1.5))


def empty_room() -> World:
    """The paper's target alone in a bare room (for tests of geometry)."""
    feet = (5.0, 5.0, 0.0)
    yaw = _yaw_towards(feet[:2], (0.0, 0.0))
    boxes = [room((-4.0, 12.0), (-4.0, 12.0), 7.0)]
    face_box = len(boxes) + 3
    boxes += person(feet, yaw, "face_astronaut")
    return World("empty-room", tuple(boxes), face_box, feet, yaw)


NAMED_WORLDS = {"paper-room": paper_room, "office": office, "empty-room": empty_room}


def named_world(name: str) -> World:
    """One of :data:`NAMED_WORLDS` by name."""
    try:
        return NAMED_WORLDS[name]()
    except KeyError:
        raise ValueError(f"unknown world {name!r}; known: {', '.join(NAMED_WORLDS)}") from None


def _colour(rng: np.random.Generator, lo: float = 0.15, hi: float = 1.0) -> tuple[float, ...]:
    return tuple(float(c) for c in rng.uniform(lo, hi, 3))


def random_world(rng: np.random.Generator) -> World:
    """A randomised room for training: layout, textures, tints, light, distractors, target."""
    sx, sy = rng.uniform(8.0, 18.0, 2)
    height = rng.uniform(3.0, 8.0)
    x0, y0 = -rng.uniform(2.0, 4.0, 2)
    xs, ys = (x0, x0 + sx), (y0, y0 + sy)

    def pick() -> str:
        return str(rng.choice(SURFACE_NAMES))

    boxes = [
        room(xs, ys, height, pick(), pick(), pick(), rng.uniform(0.8, 2.5), _colour(rng, 0.5, 1.1))
    ]

    def free_spot(margin: float) -> tuple[float, float]:
        return (
            rng.uniform(xs[0] + margin, xs[1] - margin),
            rng.uniform(ys[0] + margin, ys[1] - margin),
        )

    feet_xy = free_spot(1.5)
    for _ in range(rng.integers(3, 10)):
        cx, cy = free_spot(0.8)
        if np.hypot(cx - feet_xy[0], cy - feet_xy[1]) < 1.2:
            continue
        half = (rng.uniform(0.2, 1.2), rng.uniform(0.2, 1.2), rng.uniform(0.2, 1.3))
        tex = pick()
        boxes.append(
            Box(
                (cx, cy, -half[2]),
                half,
                rng.uniform(-np.pi, np.pi),
                (tex,) * 6,
                rng.uniform(0.3, 1.0),
                _colour(rng, 0.5, 1.1),
            )
        )
    for _ in range(rng.integers(0, 3)):
        # Posters on the walls: photographs that are not the target.
        wall = rng.integers(4)
        w, h = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.2)
        z = -rng.uniform(1.0, min(height - 0.8, 3.0))
        if wall < 2:
            x = xs[wall] + (0.03 if wall == 0 else -0.03)
            centre, half = (x, rng.uniform(ys[0] + 1, ys[1] - 1), z), (0.02, w, h)
        else:
            y = ys[wall - 2] + (0.03 if wall == 2 else -0.03)
            centre, half = (rng.uniform(xs[0] + 1, xs[1] - 1), y, z), (w, 0.02, h)
        boxes.append(Box(centre, half, 0.0, (pick(),) * 6, 0.0))
    for _ in range(rng.integers(0, 3)):
        cx, cy = free_spot(1.0)
        if np.hypot(cx - feet_xy[0], cy - feet_xy[1]) < 1.0:
            continue
        boxes += person((cx, cy, 0.0), rng.uniform(-np.pi, np.pi), None, _colour(rng), _colour(rng))
    face = f"face_lfw_{rng.integers(40):02d}" if rng.random() < 0.7 else "face_astronaut"
    yaw = rng.uniform(-np.pi, np.pi)
    face_box = len(boxes) + 3
    skin = tuple(float(c) for c in np.array([0.9, 0.7, 0.55]) * rng.uniform(0.6, 1.1))
    face_tint = tuple(float(c) for c in np.full(3, rng.uniform(0.7, 1.15)))
    boxes += person(
        (*feet_xy, 0.0),
        yaw,
        face,
        _colour(rng),
        _colour(rng),
        skin,
        _colour(rng, 0.05, 0.5),
        face_tint,
    )
    direction = (rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), 1.0)
    light = Lighting(direction, rng.uniform(0.35, 0.75), rng.uniform(0.7, 1.25))
    return World("random", tuple(boxes), face_box, (*feet_xy, 0.0), yaw, light)
