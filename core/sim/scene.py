"""The static world around the subject: floor, walls and clutter (world frame, Z up, metres).

The subject moves inside a *working area*, a vertical cylinder (centre_xy, radius) enclosing
every joint of the clip plus a body margin. Walls stand outside it; clutter is placed (seeded)
beside and behind the subject, never inside the working area and never in the wedge between
the camera and the subject, so it never intersects or hides the subject by construction.

:class:`SecondPerson` describes another moving body (a distractor) that
:func:`core.sim.simulate` places behind or in front of the subject and to one side (one as
``SimulationConfig.second_person``, more as ``SimulationConfig.other_people``); every one is
labelled ``"person"`` in the label image and has no key-point ground truth of its own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..motion import MotionClip
from .body import BODY_PART_NAMES, BodyShape
from .render import Boxes, Cylinders, Spheres

__all__ = ["ClutterObject", "SceneConfig", "SceneLayout", "SecondPerson", "build_scene", "LABEL_NAMES",
           "SCENE_LABELS"]

#: label ids of the scene in the renderer's label image (after the subject's body parts);
#: "person" labels every part of a :class:`SecondPerson`
SCENE_LABELS: dict[str, int] = {"floor": len(BODY_PART_NAMES), "wall": len(BODY_PART_NAMES) + 1,
                                "clutter": len(BODY_PART_NAMES) + 2, "person": len(BODY_PART_NAMES) + 3}
#: every label id's name (index = id); -1 = nothing hit
LABEL_NAMES: tuple[str, ...] = BODY_PART_NAMES + tuple(SCENE_LABELS)

_KINDS = ("box", "cylinder", "sphere")


@dataclass(frozen=True)
class ClutterObject:
    """One object standing on the floor at world ``position_xy_m``.

    kind ``"box"``: ``size_m`` = (width, depth, height), turned by ``yaw_deg`` about Z;
    ``"cylinder"``: (radius, height); ``"sphere"``: (radius,) resting on the floor.
    """

    kind: str
    position_xy_m: tuple[float, float]
    size_m: tuple[float, ...]
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ConfigError(f"clutter kind {self.kind!r} is unknown; choose one of: {', '.join(_KINDS)}")
        need = {"box": 3, "cylinder": 2, "sphere": 1}[self.kind]
        try:
            size = tuple(float(s) for s in self.size_m)
            pos = tuple(float(p) for p in self.position_xy_m)
        except (TypeError, ValueError):
            raise ConfigError(f"clutter size_m and position_xy_m must be numbers, got {self.size_m!r}, "
                              f"{self.position_xy_m!r}") from None
        if len(size) != need or len(pos) != 2:
            raise ConfigError(f"a {self.kind} needs {need} size value(s) and an (x, y) position, got {size}, {pos}")
        if not all(math.isfinite(s) and 0.02 <= s <= 5.0 for s in size) or not all(map(math.isfinite, pos)):
            raise ConfigError(f"clutter sizes must be 0.02-5 m and positions finite, got {size}, {pos}")
        object.__setattr__(self, "size_m", size)
        object.__setattr__(self, "position_xy_m", pos)
        object.__setattr__(self, "yaw_deg", float(self.yaw_deg))

    @property
    def footprint_radius_m(self) -> float:
        """Radius of the vertical cylinder around the object."""
        if self.kind == "box":
            return 0.5 * math.hypot(self.size_m[0], self.size_m[1])
        return self.size_m[0]


@dataclass(frozen=True)
class SceneConfig:
    """What stands around the subject.

    floor: a floor slab at ``floor_z_m`` (``floor_half_size_m`` around the working area, or the
    room between the walls). back_wall / side_walls: walls ``wall_gap_m`` beyond the working area
    (the back wall faces the camera; the side walls run from behind the camera to the back wall),
    ``wall_height_m`` tall. clutter: number of seeded random objects; clutter_objects: explicit
    ones (must stay outside the working area); clutter_seed: None = the simulation seed.
    """

    floor: bool = True
    floor_z_m: float = 0.0
    floor_half_size_m: float = 6.0
    back_wall: bool = False
    side_walls: bool = False
    wall_gap_m: float = 1.0
    wall_height_m: float = 2.6
    clutter: int = 0
    clutter_objects: tuple[ClutterObject, ...] = field(default_factory=tuple)
    clutter_seed: int | None = None

    def __post_init__(self) -> None:
        for name, lo, hi in (("floor_z_m", -10, 10), ("floor_half_size_m", 1, 100), ("wall_gap_m", 0.05, 20),
                             ("wall_height_m", 0.5, 20)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ConfigError(f"scene {name} = {v!r} must be a number in {lo}-{hi}")
        if isinstance(self.clutter, bool) or not isinstance(self.clutter, int) or not 0 <= self.clutter <= 50:
            raise ConfigError(f"scene clutter = {self.clutter!r} must be a whole number of objects, 0-50")
        objs = tuple(self.clutter_objects)
        if not all(isinstance(o, ClutterObject) for o in objs):
            raise ConfigError("scene clutter_objects must be ClutterObject instances")
        object.__setattr__(self, "clutter_objects", objs)

    @property
    def walls(self) -> bool:
        return self.back_wall or self.side_walls


@dataclass(frozen=True, eq=False)
class SecondPerson:
    """Another body moving behind or in front of the subject (a distractor for person segmentation).

    motion: a :class:`~depth_mocap.core.motion.MotionClip` it performs from ``start_s`` seconds
    on, resampled to the clip's rate; it holds its first pose for the clip's first ``delay_s``
    seconds (the clip's T-pose hold frames included: with 0 it starts moving with the clip's
    first frame) and its last pose when the motion ends before the clip.
    subject: its :class:`BodyShape` (None = Drillis-Contini proportions at the motion's own
    stature). Placement (world, metres): the centre of its own working area (the box around its
    retargeted joints) goes ``behind_m`` beyond the subject's working-area centre along the
    camera's horizontal viewing direction (negative: in front of the subject, between it and the
    camera; :func:`~depth_mocap.core.sim.simulate` refuses a path that comes within 0.5 m of the
    camera) and ``side_m`` along the camera's horizontal right (+x
    of the OpenCV camera; negative = left); it is turned so that it faces the camera in its first
    frame, plus ``facing_deg`` (positive = turned towards its own left). It stands on the same
    floor. It is not kept clear of seeded clutter, and :func:`~depth_mocap.core.sim.simulate`
    refuses a placement that crosses the back wall.
    """

    motion: MotionClip
    subject: BodyShape | None = None
    behind_m: float = 1.2
    side_m: float = 0.8
    facing_deg: float = 0.0
    start_s: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.motion, MotionClip):
            raise ConfigError(f"second person motion must be a MotionClip (see load_motion), got "
                              f"{type(self.motion).__name__}")
        if self.subject is not None and not isinstance(self.subject, BodyShape):
            raise ConfigError("second person subject must be a BodyShape (see BodyShape.from_height)")
        for name, lo, hi in (("behind_m", -20.0, 20.0), ("side_m", -20.0, 20.0), ("facing_deg", -360.0, 360.0),
                             ("start_s", 0.0, 1e6), ("delay_s", 0.0, 1e6)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ConfigError(f"second person {name} = {v!r} must be a number in {lo:g}-{hi:g}")
            object.__setattr__(self, name, float(v))
        if self.start_s * self.motion.fps >= self.motion.n_frames:
            raise ConfigError(f"second person start_s = {self.start_s:g} s is past the end of its motion "
                              f"({self.motion.duration_s:.2f} s)")


@dataclass(frozen=True)
class SceneLayout:
    """The built scene: renderer groups (world frame) and the placed clutter objects."""

    groups: tuple
    clutter: tuple[ClutterObject, ...]
    working_centre_xy_m: tuple[float, float]
    working_radius_m: float


def _box(centre, axes, half, label) -> tuple:
    return (np.asarray(centre, float), np.asarray(axes, float), np.asarray(half, float), label)


def build_scene(config: SceneConfig, working_centre_xy_m, working_radius_m: float, camera_xy_m,
                seed: int = 0) -> SceneLayout:
    """Primitives of the scene for a subject inside the working area, seen from ``camera_xy_m``.

    working_centre_xy_m (2,), working_radius_m: the subject's working area (world metres);
    camera_xy_m (2,): the camera's ground position (orients the walls and the clutter).
    Raises :class:`ConfigError` when an explicit clutter object intrudes into the working area, or
    when the camera stands inside it while there are walls or clutter.
    """
    c = np.asarray(working_centre_xy_m, dtype=np.float64)
    cam = np.asarray(camera_xy_m, dtype=np.float64)
    R = float(working_radius_m)
    to_cam = cam - c
    dist_cam = float(np.linalg.norm(to_cam))
    # walls and clutter are laid out around the working area, seen from outside it; a floor alone
    # needs no such room (a camera at arm's length, close-range scenarios)
    if dist_cam < R + 0.1 and (config.walls or config.clutter or config.clutter_objects):
        raise ConfigError(
            f"the camera stands {dist_cam:.2f} m from the subject, inside its {R:.2f} m working area; move it farther"
        )
    view = -to_cam / dist_cam  # horizontal viewing direction (camera -> subject)
    side = np.array([-view[1], view[0]])
    floor_z = float(config.floor_z_m)
    boxes = []
    gap = config.wall_gap_m
    back_d = R + gap  # back wall plane: this far beyond the working centre along the view
    side_d = R + gap
    thick = 0.1

    if config.back_wall:
        centre = np.r_[c + view * (back_d + thick / 2), floor_z + config.wall_height_m / 2]
        half_w = side_d + 2.0 if config.side_walls else max(6.0, 2 * back_d)
        boxes.append(_box(centre, _axes(view, side), (thick / 2, half_w, config.wall_height_m / 2), SCENE_LABELS["wall"]))
    if config.side_walls:
        near_end = -dist_cam - 1.0
        far_end = back_d + (thick if config.back_wall else 3.0)
        mid, half_len = 0.5 * (near_end + far_end), 0.5 * (far_end - near_end)
        for sgn in (-1.0, 1.0):
            centre = np.r_[c + view * mid + side * sgn * (side_d + thick / 2), floor_z + config.wall_height_m / 2]
            boxes.append(_box(centre, _axes(view, side), (half_len, thick / 2, config.wall_height_m / 2),
                              SCENE_LABELS["wall"]))
    if config.floor:
        if config.walls:
            near_end, far_end = -dist_cam - 1.0, back_d + thick
            half_side = side_d + thick if config.side_walls else config.floor_half_size_m
        else:
            near_end, far_end = -config.floor_half_size_m, config.floor_half_size_m
            near_end = min(near_end, -dist_cam - 1.0)
            half_side = config.floor_half_size_m
        mid, half_len = 0.5 * (near_end + far_end), 0.5 * (far_end - near_end)
        centre = np.r_[c + view * mid, floor_z - 0.05]
        boxes.append(_box(centre, _axes(view, side), (half_len, half_side, 0.05), SCENE_LABELS["floor"]))

    placed = list(config.clutter_objects)
    for obj in placed:
        d = float(np.linalg.norm(np.asarray(obj.position_xy_m) - c))
        if d < R + obj.footprint_radius_m:
            raise ConfigError(
                f"clutter {obj.kind} at {obj.position_xy_m} reaches into the subject's working area "
                f"(centre {tuple(np.round(c, 2))}, radius {R:.2f} m); place it at least "
                f"{R + obj.footprint_radius_m:.2f} m from the centre"
            )
    rng = np.random.default_rng(np.random.SeedSequence([int(seed if config.clutter_seed is None else config.clutter_seed) & 0xFFFFFFFF, 7331]))
    limit_side = side_d - 0.05 if config.side_walls else None
    limit_back = back_d - 0.05 if config.back_wall else None
    for _ in range(config.clutter):
        for _attempt in range(200):
            kind = _KINDS[int(rng.integers(3))]
            if kind == "box":
                size = (float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.4, 1.2)))
            elif kind == "cylinder":
                size = (float(rng.uniform(0.12, 0.3)), float(rng.uniform(0.4, 1.2)))
            else:
                size = (float(rng.uniform(0.15, 0.35)),)
            obj = ClutterObject(kind, (0.0, 0.0), size, float(rng.uniform(0, 180)))
            fr = obj.footprint_radius_m
            # beside or behind the subject: 60-300 degrees away from the camera direction
            ang = math.radians(float(rng.uniform(60.0, 300.0)))
            rho = float(rng.uniform(R + fr + 0.15, R + fr + 1.5))
            local = np.array([math.cos(ang), math.sin(ang)]) * rho  # (towards camera, side)
            along, across = -local[0], local[1]  # along the view, across it
            if limit_back is not None and along + fr > limit_back:
                continue
            if limit_side is not None and abs(across) + fr > limit_side:
                continue
            pos = c + view * along + side * across
            if any(np.linalg.norm(pos - np.asarray(o.position_xy_m)) < fr + o.footprint_radius_m + 0.1 for o in placed):
                continue
            placed.append(ClutterObject(kind, (float(pos[0]), float(pos[1])), size, obj.yaw_deg))
            break

    groups = []
    for obj in placed:
        x, y = obj.position_xy_m
        if obj.kind == "box":
            yaw = math.radians(obj.yaw_deg)
            ax = _axes(np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)]))
            w, d, h = obj.size_m
            boxes.append(_box((x, y, floor_z + h / 2), ax, (w / 2, d / 2, h / 2), SCENE_LABELS["clutter"]))
    if boxes:
        groups.append(Boxes(np.stack([b[0] for b in boxes]), np.stack([b[1] for b in boxes]),
                            np.stack([b[2] for b in boxes]), np.array([b[3] for b in boxes])))
    cyl = [o for o in placed if o.kind == "cylinder"]
    if cyl:
        groups.append(Cylinders([(o.position_xy_m[0], o.position_xy_m[1], floor_z) for o in cyl],
                                [(o.position_xy_m[0], o.position_xy_m[1], floor_z + o.size_m[1]) for o in cyl],
                                [o.size_m[0] for o in cyl], SCENE_LABELS["clutter"]))
    sph = [o for o in placed if o.kind == "sphere"]
    if sph:
        groups.append(Spheres([(o.position_xy_m[0], o.position_xy_m[1], floor_z + o.size_m[0]) for o in sph],
                              [o.size_m[0] for o in sph], SCENE_LABELS["clutter"]))
    return SceneLayout(tuple(groups), tuple(placed), (float(c[0]), float(c[1])), R)


def _axes(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """3x3 axes (columns): horizontal a, horizontal b, world up."""
    return np.array([[a_xy[0], b_xy[0], 0.0], [a_xy[1], b_xy[1], 0.0], [0.0, 0.0, 1.0]])
