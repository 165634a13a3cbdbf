"""Simulate a depth clip of a motion-capture take, with ground truth.

:func:`simulate` renders a :class:`~depth_mocap.core.motion.MotionClip` on a parameterised body
(:mod:`.body`) in a scene (:mod:`.scene`) seen by a depth camera (:mod:`.render` +
:mod:`.sensor`). It is a generator: it yields one :class:`SimulationFrame` per frame (progress
``index`` of ``n_frames`` plus the images) and returns a :class:`SimulationResult` (ground
truth and timing) as ``StopIteration.value``. :func:`simulate_to_clip` streams the frames into a
canonical clip folder and writes the ground truth beside them; :func:`simulate_cli` is the
command line's entry point.

Ground truth written by :func:`simulate_to_clip` into the clip folder:

- ``ground_truth.npz``: ``keypoints_cam_m`` (N, 14, 3) OpenCV camera frame metres in
  ``KEYPOINT_NAMES`` order, ``keypoints_world_m`` (N, 14, 3), ``keypoints_uv_px`` (N, 14, 2),
  ``keypoint_names``, ``keypoints_visible`` (N, 14) bool, ``joint_names`` / ``joint_quat_wxyz``
  (N, J, 4: the source's local rotations), ``standard_joint_names``,
  ``standard_positions_world_m`` (N, 22, 3: the joints of the *rendered* body), ``T_world_cam``
  (4, 4), ``fps``, ``time_s`` (N,), ``n_tpose_frames``, ``body_shape_json``,
  ``sensor_json``, ``label_names``;
- ``ground_truth_keypoints.json``: the project's key-point file (``depth_mocap.keypoints/1``);
- optionally ``labels/000000.png`` ...: 8-bit label images holding label id + 1 (0 = nothing).

With a :class:`~depth_mocap.core.sim.scene.SecondPerson` (``SimulationConfig.second_person``)
a second body is rendered behind (or in front of) the subject (label ``"person"``), and
``SimulationConfig.other_people`` adds more of them; the ground truth stays the subject's, and
``ground_truth.npz`` adds ``second_person_standard_positions_world_m`` (N, 22, 3) and
``second_person_body_shape_json`` (the first other person), and for every other person
``other_people_standard_positions_world_m`` (K, N, 22, 3) and ``other_people_body_shapes_json`` (K,).

Lens distortion (``SimulationConfig.lens``, e.g. ``"azure_kinect"``: the factory model of
:data:`core.lens.AZURE_KINECT_DEPTH_FACTORY`): every distorted output pixel looks along its ideal
ray (:meth:`core.lens.LensDistortion.undistort` of the pixel grid, computed once). The scene is
rendered into an ideal pinhole image ``lens_oversample`` times finer than the output that holds
all those rays, and each output pixel takes the depth and label of the ideal pixel nearest its ray
(nearest: depth is never blended across an edge; z is the same for both cameras, which share
their centre and axis). Pixels whose ray lies beyond the lens's valid radius read 0 (no
measurement), as the Azure Kinect SDK marks them. The sensor model then acts on the distorted
image. Ground truth stays in 3D camera coordinates; ``keypoints_uv_px`` are the *distorted*
pixels, and the clip states the lens (camera.json ``"distortion"``) so the tracker undistorts.

Key-point visibility (``keypoints_visible``) is decided on the exact (noise-free) render: a
key-point ``p`` (camera frame) is visible iff (1) ``p_z > 0`` and its pixel
``(round(fx p_x / p_z + cx), round(fy p_y / p_z + cy))`` (through the lens, when there is one)
lies in the image, (2) the label there
is one of the body parts that carry the key-point (:data:`KEYPOINT_CARRIERS`, e.g. upper arm or
forearm for an elbow), and (3) the rendered depth ``z`` there satisfies
``p_z - depth_allowance - 0.03 m <= z <= p_z + 0.03 m``, with the per-key-point allowance of
:func:`keypoint_depth_allowance_m` (how far in front of the joint centre the carrying surface
can lie: the limb radius, the torso half depth, the foot length for ankles).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Generator

import cv2
import numpy as np

from ..camera import Intrinsics, camera_preset
from ..errors import CalibrationError, ConfigError, MocapError
from ..frames import look_at_T_world_cam, transform_points
from ..lens import LensDistortion, lens_preset
from ..keypoints import KEYPOINT_NAMES, KEYPOINTS_FORMAT_ID
from ..motion import KEYPOINT_STANDARD_JOINTS, STANDARD_INDEX, STANDARD_JOINTS, heading_yaw_rad
from ..progress import Progress, drain
from .body import BODY_PART_INDEX, BodyShape, body_geometry, estimate_source_height_m, retarget_positions
from .mesh_body import MeshBody, load_body, mesh_body_shape, pose_body, skin
from .render import Capsules, DepthRenderer, Ellipsoids, Triangles
from .scene import LABEL_NAMES, SCENE_LABELS, SceneConfig, SceneLayout, SecondPerson, build_scene
from .sensor import SENSOR_PRESETS, SensorModel, frame_rng, sensor_preset

__all__ = [
    "SimulationConfig",
    "SimulationFrame",
    "SimulationResult",
    "simulate",
    "place_people",
    "simulate_to_clip",
    "simulate_cli",
    "KEYPOINT_JOINTS",
    "KEYPOINT_CARRIERS",
    "keypoint_depth_allowance_m",
    "keypoint_visibility",
    "VISIBILITY_TOLERANCE_M",
]

#: standard joint of each key-point (the table lives in core.motion)
KEYPOINT_JOINTS: dict[str, str] = KEYPOINT_STANDARD_JOINTS
_KP_STD = np.array([STANDARD_INDEX[KEYPOINT_JOINTS[n]] for n in KEYPOINT_NAMES])


def _carriers() -> dict[str, tuple[str, ...]]:
    out = {"head": ("head",), "waist": ("pelvis", "abdomen")}
    for s in ("left", "right"):
        out[f"{s}_shoulder"] = ("chest", f"{s}_upper_arm")
        out[f"{s}_elbow"] = (f"{s}_upper_arm", f"{s}_forearm")
        out[f"{s}_wrist"] = (f"{s}_forearm", f"{s}_hand")
        out[f"{s}_hip"] = ("pelvis", f"{s}_thigh")
        out[f"{s}_knee"] = (f"{s}_thigh", f"{s}_shin")
        out[f"{s}_ankle"] = (f"{s}_shin", f"{s}_foot")
    return out


#: body parts whose surface counts as "seeing" each key-point
KEYPOINT_CARRIERS: dict[str, tuple[str, ...]] = _carriers()
#: depth slack of the visibility test, metres
VISIBILITY_TOLERANCE_M = 0.03


def keypoint_depth_allowance_m(shape: BodyShape) -> np.ndarray:
    """(14,) metres: how far in front of each key-point its carrying surface may lie."""
    s = shape
    per = {"head": s.head_half_depth_m, "waist": s.pelvis_half_depth_m}
    for side in ("left", "right"):
        per[f"{side}_shoulder"] = s.chest_half_depth_m
        per[f"{side}_elbow"] = s.upper_arm_r_m
        per[f"{side}_wrist"] = s.forearm_r_m
        per[f"{side}_hip"] = s.pelvis_half_depth_m
        per[f"{side}_knee"] = s.thigh_r_m
        per[f"{side}_ankle"] = s.foot_m
    return np.array([per[n] for n in KEYPOINT_NAMES])


_CARRIER_TABLE = np.zeros((len(KEYPOINT_NAMES), 128), dtype=bool)  # [key-point, label id]
for _k, _n in enumerate(KEYPOINT_NAMES):
    for _p in KEYPOINT_CARRIERS[_n]:
        _CARRIER_TABLE[_k, BODY_PART_INDEX[_p]] = True


def keypoint_visibility(points_cam_m: np.ndarray, depth_m: np.ndarray, label: np.ndarray,
                        intrinsics: Intrinsics, allowance_m: np.ndarray,
                        tol_m: float = VISIBILITY_TOLERANCE_M,
                        lens: LensDistortion | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Visibility (14,) bool and pixels (14, 2) float of one frame's key-points (module notes).

    points_cam_m: (14, 3) OpenCV camera frame; depth_m / label: the exact render (H, W); lens:
    the camera's distortion (None: pinhole), the pixels are then the distorted ones (NaN for a
    ray beyond the lens's valid radius).
    """
    p = np.asarray(points_cam_m, dtype=np.float64)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = p[:, 0] / z, p[:, 1] / z
        if lens is not None:
            inside = np.hypot(x - lens.centre[0], y - lens.centre[1]) <= lens.valid_radius
            x, y = lens.distort(np.where(inside, x, np.nan), np.where(inside, y, np.nan))
        uv = np.stack((intrinsics.fx * x + intrinsics.cx, intrinsics.fy * y + intrinsics.cy), 1)
    ok = (z > 0) & np.all(np.isfinite(uv), axis=1)
    ui = np.where(ok, np.rint(uv[:, 0]), -1).astype(int)
    vi = np.where(ok, np.rint(uv[:, 1]), -1).astype(int)
    ok &= (ui >= 0) & (ui < intrinsics.width) & (vi >= 0) & (vi < intrinsics.height)
    ui, vi = np.where(ok, ui, 0), np.where(ok, vi, 0)
    lab = label[vi, ui].astype(int)
    zr = depth_m[vi, ui].astype(np.float64)
    ok &= (lab >= 0) & _CARRIER_TABLE[np.arange(len(p)), np.clip(lab, 0, 127)]
    ok &= (zr > 0) & (zr >= z - allowance_m - tol_m) & (zr <= z + tol_m)
    return ok, uv


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SimulationConfig:
    """Everything :func:`simulate` needs besides the motion.

    camera: preset name (``core.camera.CAMERA_PRESETS``) or :class:`Intrinsics`; scale: image
    scale (e.g. 0.5 makes kinect_v1 320x240, via ``Intrinsics.scaled``).
    Camera pose: ``distance_m`` horizontal distance from the subject's working-area centre (None =
    3 m, or farther until the whole body stays in view over the clip), ``camera_height_m`` above
    the floor, ``yaw_deg`` turn of the camera about the subject (0 = in front, facing the subject
    in frame 0 / the T-pose; positive = towards the subject's left), ``pitch_deg`` downward tilt
    (None = aim at the middle of the body's vertical extent); ``T_world_cam`` (4, 4) replaces all
    of these. Time: ``fps`` (None = the motion's rate), ``start_s`` / ``duration_s`` of the source
    motion (None = to its end), then ``tpose_hold_s`` seconds of T-pose (0 = none) blended into
    the first frame over ``tpose_blend_s``. ``subject``: body shape (None = Drillis-Contini
    proportions at the motion's own stature). ``body``: a skinned human mesh instead (a name of
    :func:`core.sim.mesh_body.body_names`, a ``.npz`` path or a :class:`MeshBody`): rendered
    as triangles, posed by :func:`core.sim.mesh_body.pose_body`, its own skeleton the ground
    truth (then ``subject`` must be None). ``sensor``: error model (None = the camera
    preset's, or a generic ToF for custom intrinsics); ``noise=False`` writes the exact depth.
    ``pan_deg``: the camera then turns about the vertical through itself (positive = to its left, the
    subject moves right in the image; with ``distance_m`` None the distance still grows until the
    whole body is in view). ``lens``: lens distortion (a :data:`core.lens.LENS_PRESETS` name such as
    ``"azure_kinect"`` or a :class:`~core.lens.LensDistortion`; None = ideal pinhole), rendered with
    ``lens_oversample`` (module notes).
    ``scene``: floor, walls, clutter. ``second_person``: an optional :class:`SecondPerson` moving
    behind (or in front of) the subject (None = none); ``other_people``: more of them (rendered
    after ``second_person``). ``seed``: every random draw. ``with_labels``: pass the label
    images on in the yielded frames (they are always rendered: the visibility test and the
    sensor's edge model use them).
    """

    camera: str | Intrinsics = "kinect_v1"
    scale: float = 1.0
    distance_m: float | None = None
    camera_height_m: float = 1.0
    yaw_deg: float = 0.0
    pitch_deg: float | None = None
    pan_deg: float = 0.0
    T_world_cam: np.ndarray | None = None
    fps: float | None = 30.0
    start_s: float = 0.0
    duration_s: float | None = None
    tpose_hold_s: float = 1.0
    tpose_blend_s: float = 0.5
    subject: BodyShape | None = None
    sensor: SensorModel | None = None
    noise: bool = True
    scene: SceneConfig = field(default_factory=SceneConfig)
    seed: int = 0
    with_labels: bool = True
    second_person: SecondPerson | None = None
    other_people: tuple[SecondPerson, ...] = ()
    lens: str | LensDistortion | None = None
    lens_oversample: int = 2
    body: str | MeshBody | None = None

    def __post_init__(self) -> None:
        if isinstance(self.camera, str):
            camera_preset(self.camera)  # raises with the valid names
        elif not isinstance(self.camera, Intrinsics):
            raise ConfigError(f"camera must be a preset name or Intrinsics, got {type(self.camera).__name__}")

        def num(name, lo, hi, optional=False):
            v = getattr(self, name)
            if v is None and optional:
                return
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) \
                    or not lo <= v <= hi:
                raise ConfigError(f"simulation {name} = {v!r} must be a number in {lo:g}-{hi:g}")
            object.__setattr__(self, name, float(v))

        num("scale", 0.05, 4.0)
        num("distance_m", 0.3, 30.0, optional=True)
        num("camera_height_m", -5.0, 10.0)
        num("yaw_deg", -360.0, 360.0)
        num("pitch_deg", -89.0, 89.0, optional=True)
        num("pan_deg", -80.0, 80.0)
        if self.lens is not None and not isinstance(self.lens, LensDistortion):
            try:
                object.__setattr__(self, "lens", lens_preset(self.lens))
            except CalibrationError as exc:
                raise ConfigError(str(exc)) from None
        if isinstance(self.lens_oversample, bool) or not isinstance(self.lens_oversample, (int, np.integer)) \
                or not 1 <= self.lens_oversample <= 4:
            raise ConfigError(f"lens_oversample must be a whole number 1-4, got {self.lens_oversample!r}")
        num("fps", 1.0, 1000.0, optional=True)
        num("start_s", 0.0, 1e6)
        num("duration_s", 1e-3, 1e6, optional=True)
        num("tpose_hold_s", 0.0, 60.0)
        num("tpose_blend_s", 0.0, 60.0)
        if self.T_world_cam is not None:
            T = np.array(self.T_world_cam, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]) \
                    or not np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6) or np.linalg.det(T[:3, :3]) < 0:
                raise ConfigError("T_world_cam must be a 4x4 rigid transform (orthonormal rotation, last row 0 0 0 1)")
            T.setflags(write=False)
            object.__setattr__(self, "T_world_cam", T)
        if self.subject is not None and not isinstance(self.subject, BodyShape):
            raise ConfigError("subject must be a BodyShape (see BodyShape.from_spec)")
        if self.body is not None:
            if not isinstance(self.body, MeshBody):
                object.__setattr__(self, "body", load_body(self.body))
            if self.subject is not None:
                raise ConfigError("give either subject (a BodyShape) or body (a skinned mesh), not both")
        if self.sensor is not None and not isinstance(self.sensor, SensorModel):
            raise ConfigError("sensor must be a SensorModel (see core.sim.sensor_preset)")
        if not isinstance(self.scene, SceneConfig):
            raise ConfigError("scene must be a SceneConfig")
        if self.second_person is not None and not isinstance(self.second_person, SecondPerson):
            raise ConfigError("second_person must be a SecondPerson (see core.sim.scene)")
        others = tuple(self.other_people)
        if not all(isinstance(o, SecondPerson) for o in others):
            raise ConfigError("other_people must be a tuple of SecondPerson (see core.sim.scene)")
        if len(others) > 8:
            raise ConfigError(f"other_people holds {len(others)} people; at most 8")
        object.__setattr__(self, "other_people", others)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative whole number, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "noise", bool(self.noise))
        object.__setattr__(self, "with_labels", bool(self.with_labels))

    @property
    def people(self) -> tuple[SecondPerson, ...]:
        """Every person besides the subject: ``second_person`` (when set), then ``other_people``."""
        return ((self.second_person,) if self.second_person is not None else ()) + self.other_people

    @property
    def intrinsics(self) -> Intrinsics:
        base = camera_preset(self.camera) if isinstance(self.camera, str) else self.camera
        return base if self.scale == 1.0 else base.scaled(self.scale)

    @property
    def sensor_model(self) -> SensorModel | None:
        """The error model applied (None when ``noise`` is off)."""
        if not self.noise:
            return None
        if self.sensor is not None:
            return self.sensor
        if isinstance(self.camera, str):
            return SENSOR_PRESETS.get(self.camera.lower(), SensorModel())
        return SensorModel()

    @property
    def lens_model(self) -> LensDistortion | None:
        """The lens distortion rendered (None: ideal pinhole, also for a lens with zero coefficients)."""
        return None if self.lens is None or self.lens.is_identity else self.lens

    def replace(self, **changes) -> "SimulationConfig":
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class SimulationFrame(Progress):
    """Progress report of :func:`simulate` (a :class:`core.progress.Progress`: ``stage`` =
    "simulate", ``done`` = frames finished, ``total`` = frames) carrying frame ``index`` and its images.

    depth_m: (H, W) float32 sensor reading (= depth_clean_m without noise); depth_clean_m: exact
    render; label: (H, W) int8 label ids (:data:`core.sim.scene.LABEL_NAMES`, -1 = nothing) or
    None; keypoints_visible: (14,) bool; time_s: seconds from the clip's first frame.
    """

    index: int
    time_s: float
    depth_m: np.ndarray
    depth_clean_m: np.ndarray
    label: np.ndarray | None
    keypoints_visible: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.total


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Ground truth and diagnostics of a simulation (arrays in frame order, N frames).

    keypoints_*: (N, 14, ...) in ``KEYPOINT_NAMES`` order (cam = OpenCV camera frame, world = z
    up, uv = pixels); standard_positions_world_m: (N, 22, 3) joints of the rendered body;
    joint_quat_wxyz: (N, J, 4) source local rotations of ``joint_names``; n_tpose_frames: frames
    of the prepended T-pose hold and blend; in_view_fraction: share of frames with every
    key-point projecting inside the image; render_s / sensor_s / total_s: seconds spent.
    second_person_positions_world_m: (N, 22, 3) standard joints of the first other person (None
    without one); second_person_shape: its body shape; other_people_positions_world_m /
    other_people_shapes: the same of every other person (``SimulationConfig.people`` order).
    """

    source_name: str
    intrinsics: Intrinsics
    T_world_cam: np.ndarray
    fps: float
    time_s: np.ndarray
    keypoint_names: tuple[str, ...]
    keypoints_world_m: np.ndarray
    keypoints_cam_m: np.ndarray
    keypoints_uv_px: np.ndarray
    keypoints_visible: np.ndarray
    standard_joint_names: tuple[str, ...]
    standard_positions_world_m: np.ndarray
    joint_names: tuple[str, ...]
    joint_quat_wxyz: np.ndarray
    body_shape: BodyShape
    sensor: SensorModel | None
    n_tpose_frames: int
    camera_distance_m: float
    scene: SceneLayout
    in_view_fraction: float
    render_s: float
    sensor_s: float
    total_s: float
    seed: int
    warnings: tuple[str, ...] = ()
    clip_dir: Path | None = None
    second_person_positions_world_m: np.ndarray | None = None
    second_person_shape: BodyShape | None = None
    other_people_positions_world_m: tuple[np.ndarray, ...] = ()
    other_people_shapes: tuple[BodyShape, ...] = ()
    lens: LensDistortion | None = None
    mesh_body: str | None = None

    @property
    def n_frames(self) -> int:
        return int(len(self.time_s))

    @property
    def render_fps(self) -> float:
        return self.n_frames / self.render_s if self.render_s > 0 else math.inf

    def summary(self) -> str:
        vis = float(self.keypoints_visible.mean()) if self.keypoints_visible.size else 0.0
        where = f" -> {self.clip_dir}" if self.clip_dir is not None else ""
        return (f"simulated {self.n_frames} frames ({self.n_frames / self.fps:.1f} s at {self.fps:g} fps, "
                f"{self.intrinsics.width}x{self.intrinsics.height}) of {self.source_name} at "
                f"{self.camera_distance_m:.2f} m; key-points visible {100 * vis:.0f} %; "
                f"{self.n_frames / self.total_s:.0f} frames/s{where}")

    def ground_truth_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``ground_truth.npz`` (module notes)."""
        extra = {}
        if self.second_person_positions_world_m is not None:
            extra = {"second_person_standard_positions_world_m":
                     self.second_person_positions_world_m.astype(np.float32),
                     "second_person_body_shape_json": np.array(self.second_person_shape.to_json())}
        if self.other_people_positions_world_m:
            extra["other_people_standard_positions_world_m"] = np.stack(
                self.other_people_positions_world_m).astype(np.float32)
            extra["other_people_body_shapes_json"] = np.array([b.to_json() for b in self.other_people_shapes])
        return {
            "keypoints_cam_m": self.keypoints_cam_m.astype(np.float32),
            "keypoints_world_m": self.keypoints_world_m.astype(np.float32),
            "keypoints_uv_px": self.keypoints_uv_px.astype(np.float32),
            "keypoint_names": np.array(self.keypoint_names),
            "keypoints_visible": self.keypoints_visible.astype(bool),
            "joint_names": np.array(self.joint_names),
            "joint_quat_wxyz": self.joint_quat_wxyz.astype(np.float32),
            "standard_joint_names": np.array(self.standard_joint_names),
            "standard_positions_world_m": self.standard_positions_world_m.astype(np.float32),
            "T_world_cam": self.T_world_cam.astype(np.float64),
            "fps": np.float64(self.fps),
            "time_s": self.time_s.astype(np.float64),
            "n_tpose_frames": np.int64(self.n_tpose_frames),
            "body_shape_json": np.array(self.body_shape.to_json()),
            "sensor_json": np.array(json.dumps(None if self.sensor is None else asdict(self.sensor), sort_keys=True)),
            "label_names": np.array(LABEL_NAMES),
            "lens_json": np.array(json.dumps(None if self.lens is None else self.lens.as_dict(), sort_keys=True)),
            "mesh_body": np.array("" if self.mesh_body is None else self.mesh_body),
            **extra,
        }

    def keypoints_json(self) -> dict:
        """The ``depth_mocap.keypoints/1`` document of the ground-truth key-points."""
        frames = []
        for i in range(self.n_frames):
            frames.append({
                "index": i,
                "time_s": round(float(self.time_s[i]), 6),
                "points": [[round(float(c), 5) for c in p] for p in self.keypoints_cam_m[i]],
                "visible": [bool(v) for v in self.keypoints_visible[i]],
                "confidence": [1.0] * len(self.keypoint_names),
            })
        intr = self.intrinsics
        return {
            "format": KEYPOINTS_FORMAT_ID,
            "fps": self.fps,
            "camera": {"width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy,
                       "cx": intr.cx, "cy": intr.cy},
            "names": list(self.keypoint_names),
            "frames": frames,
        }


# --------------------------------------------------------------------------------------------
def _prepare_motion(motion, cfg: SimulationConfig):
    """Slice, resample and prepend the T-pose hold; returns (clip, n_tpose_frames, warnings)."""
    warnings = []
    src_fps = float(motion.fps)
    a = int(round(cfg.start_s * src_fps))
    if a >= motion.n_frames:
        raise ConfigError(
            f"start_s = {cfg.start_s:g} s is past the end of the motion ({(motion.n_frames - 1) / src_fps:.2f} s)"
        )
    b = motion.n_frames if cfg.duration_s is None else min(motion.n_frames, a + int(round(cfg.duration_s * src_fps)) + 1)
    if cfg.duration_s is not None and a + int(round(cfg.duration_s * src_fps)) + 1 > motion.n_frames:
        warnings.append(f"the motion ends {(motion.n_frames - 1 - a) / src_fps:.2f} s after start_s; "
                        f"the clip is shorter than the {cfg.duration_s:g} s asked for")
    clip = motion.slice(a, b) if (a, b) != (0, motion.n_frames) else motion
    if cfg.fps is not None and abs(cfg.fps - src_fps) > 1e-9:
        clip = clip.resample(cfg.fps)
    n_tpose = 0
    if cfg.tpose_hold_s > 0:
        n0 = clip.n_frames
        clip = clip.with_tpose_hold(cfg.tpose_hold_s, cfg.tpose_blend_s)
        n_tpose = clip.n_frames - n0
    return clip, n_tpose, warnings


def _subject_positions(clip, cfg: SimulationConfig):
    """The subject's standard joints (N, 22, 3) world, its :class:`BodyShape` and, for a mesh
    body, its :class:`PosedBody` (else None)."""
    P_src = np.asarray(clip.standard_positions_m, dtype=np.float64)
    h_src = estimate_source_height_m(P_src)
    if cfg.body is not None:
        posed = pose_body(cfg.body, P_src, h_src, floor_z_m=cfg.scene.floor_z_m)
        return posed.joints_m, mesh_body_shape(cfg.body), posed
    shape = cfg.subject if cfg.subject is not None else BodyShape.from_height(round(h_src, 2))
    return retarget_positions(P_src, shape, source_height_m=h_src, floor_z_m=cfg.scene.floor_z_m), shape, None


def _margin_points(P: np.ndarray, max_frames: int = 400) -> np.ndarray:
    """Joint positions of up to ``max_frames`` evenly spaced frames, (M, 3)."""
    idx = np.unique(np.linspace(0, len(P) - 1, min(len(P), max_frames)).round().astype(int))
    return P[idx].reshape(-1, 3)


class _LensSampler:
    """Rendering through a lens (module notes): ``canvas`` is the ideal pinhole to render; ``sample``
    turns its render into the distorted camera's image by one gather per image."""

    def __init__(self, intr: Intrinsics, lens: LensDistortion, oversample: int):
        u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
        x, y = lens.undistort((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy)  # the ideal ray of each pixel
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.any():
            raise ConfigError(f"{lens.source or lens.model}: no pixel of the {intr.width}x{intr.height} camera "
                              "sees through this lens")
        fx, fy = oversample * intr.fx, oversample * intr.fy
        x0, x1, y0, y1 = x[ok].min(), x[ok].max(), y[ok].min(), y[ok].max()
        w, h = int(math.ceil((x1 - x0) * fx)) + 3, int(math.ceil((y1 - y0) * fy)) + 3
        self.canvas = Intrinsics(w, h, fx, fy, 1.0 - x0 * fx, 1.0 - y0 * fy)
        ui = np.rint(np.where(ok, x, x0) * fx + self.canvas.cx).astype(np.int64)
        vi = np.rint(np.where(ok, y, y0) * fy + self.canvas.cy).astype(np.int64)
        self.index = (vi * w + ui).reshape(-1)
        self.invalid = ~ok.reshape(-1)
        self.shape = (intr.height, intr.width)

    def sample(self, res):
        depth = res.depth_m.reshape(-1).take(self.index)
        depth[self.invalid] = 0.0
        label = None
        if res.label is not None:
            label = res.label.reshape(-1).take(self.index)
            label[self.invalid] = -1
            label = label.reshape(self.shape)
        return dataclasses.replace(res, depth_m=depth.reshape(self.shape), label=label)


def _in_view(points_world: np.ndarray, T_world_cam: np.ndarray, intr: Intrinsics, margin_m: float) -> np.ndarray:
    """Per point: projects inside the image with ``margin_m`` of body around it."""
    pc = transform_points(np.linalg.inv(T_world_cam), points_world)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * pc[:, 0] / z + intr.cx
        v = intr.fy * pc[:, 1] / z + intr.cy
        mu, mv = intr.fx * margin_m / z, intr.fy * margin_m / z
    return (z > margin_m + 0.1) & (u - mu >= 0) & (u + mu <= intr.width - 1) & (v - mv >= 0) & (v + mv <= intr.height - 1)


def _camera_pose(P: np.ndarray, cfg: SimulationConfig, intr: Intrinsics):
    """(T_world_cam, distance_m, working centre xy, working radius, warnings) for the retargeted clip."""
    warnings = []
    pts = _margin_points(P)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre_xy = 0.5 * (lo[:2] + hi[:2])
    radius = float(np.max(np.linalg.norm(pts[:, :2] - centre_xy, axis=1))) + 0.2
    if cfg.T_world_cam is not None:
        T = np.array(cfg.T_world_cam)
        return T, float(np.linalg.norm(T[:2, 3] - centre_xy)), centre_xy, radius, warnings
    heading = float(heading_yaw_rad(P[0]))
    az = heading + math.radians(cfg.yaw_deg)
    out_dir = np.array([math.cos(az), math.sin(az)])  # from the subject towards the camera
    z_mid = 0.5 * (lo[2] + hi[2])

    def pose(d):
        eye = np.r_[centre_xy + out_dir * d, cfg.camera_height_m]
        if cfg.pitch_deg is None:
            target = np.r_[centre_xy, z_mid]
        else:
            p = math.radians(cfg.pitch_deg)
            target = eye + np.r_[-out_dir * math.cos(p), -math.sin(p)]
        T = look_at_T_world_cam(eye, target)
        if cfg.pan_deg:  # turn about the world vertical through the camera: the horizon stays level
            c, s_ = math.cos(math.radians(cfg.pan_deg)), math.sin(math.radians(cfg.pan_deg))
            T[:3, :3] = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ T[:3, :3]
        return T

    if cfg.distance_m is not None:
        d = cfg.distance_m
        if d < radius + 0.3:
            raise ConfigError(
                f"distance_m = {d:g} m puts the camera inside the subject's working area (radius {radius:.2f} m); "
                f"use at least {radius + 0.3:.2f} m or leave it unset"
            )
    else:
        d = max(3.0, radius + 0.3)
        while not np.all(_in_view(pts, pose(d), intr, 0.12)) and d < 15.0:
            d += 0.05
        d = round(d, 2)
        if d >= 15.0:
            warnings.append("the body does not fit in the image even 15 m away; key-points leave the view")
    T = pose(d)
    return T, float(d), centre_xy, radius, warnings


def _second_person_positions(sp: SecondPerson, n: int, fps: float, T_world_cam: np.ndarray,
                             centre_xy: np.ndarray, floor_z_m: float) -> tuple[np.ndarray, BodyShape]:
    """(n, 22, 3) world standard joints of the second person, placed (see :class:`SecondPerson`)."""
    m = sp.motion
    a = int(round(sp.start_s * m.fps))
    if a > 0:
        m = m.slice(a, m.n_frames)
    if abs(m.fps - fps) > 1e-9:
        m = m.resample(fps)
    P_all = np.asarray(m.standard_positions_m, dtype=np.float64)
    h = estimate_source_height_m(P_all)
    shape = sp.subject if sp.subject is not None else BodyShape.from_height(round(h, 2))
    delay = int(round(sp.delay_s * fps))
    P_src = P_all[np.clip(np.arange(n) - delay, 0, len(P_all) - 1)]  # holds the first pose, then the last
    P = retarget_positions(P_src, shape, source_height_m=h, floor_z_m=floor_z_m)
    pts = _margin_points(P)
    own_centre = 0.5 * (pts[:, :2].min(axis=0) + pts[:, :2].max(axis=0))
    cam_xy = T_world_cam[:2, 3]
    view = np.asarray(centre_xy, dtype=np.float64) - cam_xy
    view /= max(float(np.linalg.norm(view)), 1e-9)
    right = np.array([view[1], -view[0]])  # view x up: the camera's horizontal right (world z up)
    target = np.asarray(centre_xy, dtype=np.float64) + view * sp.behind_m + right * sp.side_m
    to_cam = cam_xy - target
    yaw = math.atan2(to_cam[1], to_cam[0]) + math.radians(sp.facing_deg) - float(heading_yaw_rad(P[0]))
    c, s_ = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    origin = np.r_[own_centre, 0.0]
    return (P - origin) @ Rz.T + np.r_[target, 0.0], shape


def place_people(motion, config: SimulationConfig | None = None) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Where everyone stands, without rendering: ``(T_world_cam (4, 4), subject (N, 22, 3),
    (other person (N, 22, 3), ...))`` world standard joints of the clip :func:`simulate` renders
    (T-pose frames included; ``config.people`` order)."""
    cfg = SimulationConfig() if config is None else config
    clip, _, _ = _prepare_motion(motion, cfg)
    P, _, _ = _subject_positions(clip, cfg)
    T_world_cam, _, centre_xy, _, _ = _camera_pose(P, cfg, cfg.intrinsics)
    others = tuple(_second_person_positions(sp, len(P), float(clip.fps), T_world_cam, centre_xy,
                                            cfg.scene.floor_z_m)[0] for sp in cfg.people)
    return T_world_cam, P, others


def simulate(motion, config: SimulationConfig | None = None) -> Generator[SimulationFrame, None, SimulationResult]:
    """Render ``motion`` (a :class:`MotionClip`) frame by frame; see the module notes.

    Yields a :class:`SimulationFrame` per frame; returns the :class:`SimulationResult`.
    Raises :class:`ConfigError` (a :class:`MocapError`) for settings the motion cannot satisfy.
    """
    cfg = SimulationConfig() if config is None else config
    if not isinstance(cfg, SimulationConfig):
        raise ConfigError(f"config must be a SimulationConfig, got {type(cfg).__name__}")
    t_total = time.perf_counter()
    intr = cfg.intrinsics
    clip, n_tpose, warnings = _prepare_motion(motion, cfg)
    P, shape, posed = _subject_positions(clip, cfg)
    T_world_cam, dist, centre_xy, radius, w2 = _camera_pose(P, cfg, intr)
    warnings += w2
    T_cam_world = np.linalg.inv(T_world_cam)
    scene = build_scene(cfg.scene, centre_xy, radius, T_world_cam[:2, 3], seed=cfg.seed)
    scene_cam = [g.transformed(T_cam_world) for g in scene.groups]

    R, t = T_cam_world[:3, :3], T_cam_world[:3, 3]
    if posed is None:
        geo = body_geometry(P, shape)
        cap0 = geo.capsule_p0_m @ R.T + t
        cap1 = geo.capsule_p1_m @ R.T + t
        ecen = geo.ellipsoid_centre_m @ R.T + t
        eax = np.einsum("ij,nkjl->nkil", R, geo.ellipsoid_axes)

    n = len(P)
    others = []  # per other person: (positions (n, 22, 3), shape, capsules p0, p1, ellipsoid centres, axes, geo)
    view = np.asarray(centre_xy) - T_world_cam[:2, 3]
    view /= np.linalg.norm(view)
    for k, sp in enumerate(cfg.people):
        Pk, shape_k = _second_person_positions(sp, n, float(clip.fps), T_world_cam, centre_xy, cfg.scene.floor_z_m)
        pts_k = _margin_points(Pk)[:, :2]
        what = "the second person" if k == 0 else f"other person {k + 1}"
        if cfg.scene.back_wall:
            reach = float(np.max((pts_k - centre_xy) @ view)) + 0.2
            if reach > radius + cfg.scene.wall_gap_m:
                raise ConfigError(
                    f"{what} reaches {reach:.2f} m behind the subject's centre, through the back wall "
                    f"({radius + cfg.scene.wall_gap_m:.2f} m); reduce its behind_m or raise scene.wall_gap_m"
                )
        near = float(np.min((pts_k - T_world_cam[:2, 3]) @ view))
        if near < 0.5:
            raise ConfigError(
                f"{what} comes {near:.2f} m in front of the camera (at least 0.5 m needed); "
                "raise its behind_m (it is negative in front of the subject)"
            )
        geo_k = body_geometry(Pk, shape_k)
        others.append((Pk, shape_k, geo_k.capsule_p0_m @ R.T + t, geo_k.capsule_p1_m @ R.T + t,
                       geo_k.ellipsoid_centre_m @ R.T + t, np.einsum("ij,nkjl->nkil", R, geo_k.ellipsoid_axes), geo_k))
    person = SCENE_LABELS["person"]
    kp_world = P[:, _KP_STD]
    kp_cam = transform_points(T_cam_world, kp_world)
    allowance = keypoint_depth_allowance_m(shape)
    visible = np.zeros((n, len(KEYPOINT_NAMES)), dtype=bool)
    uv = np.zeros((n, len(KEYPOINT_NAMES), 2))
    fps = float(clip.fps)
    time_s = np.arange(n) / fps
    sensor = cfg.sensor_model
    lens = cfg.lens_model
    sampler = _LensSampler(intr, lens, cfg.lens_oversample) if lens is not None else None
    renderer = DepthRenderer(intr if sampler is None else sampler.canvas)
    render_s = sensor_s = 0.0
    for i in range(n):
        t0 = time.perf_counter()
        if posed is None:
            groups = [Capsules(cap0[i], cap1[i], geo.capsule_radius_m, geo.capsule_label),
                      Ellipsoids(ecen[i], eax[i], geo.ellipsoid_semi_axes_m, geo.ellipsoid_label), *scene_cam]
        else:
            groups = [Triangles(skin(posed, frames=i) @ R.T + t, posed.body.faces, posed.body.face_label),
                      *scene_cam]
        for _, _, c0, c1, ec, ea, g in others:
            groups += [Capsules(c0[i], c1[i], g.capsule_radius_m, person),
                       Ellipsoids(ec[i], ea[i], g.ellipsoid_semi_axes_m, person)]
        res = renderer.render(groups, None, with_labels=True)
        if sampler is not None:
            res = sampler.sample(res)
        t1 = time.perf_counter()
        depth = sensor.apply(res.depth_m, frame_rng(cfg.seed, i), res.label) if sensor is not None else res.depth_m
        t2 = time.perf_counter()
        render_s += t1 - t0
        sensor_s += t2 - t1
        visible[i], uv[i] = keypoint_visibility(kp_cam[i], res.depth_m, res.label, intr, allowance, lens=lens)
        yield SimulationFrame("simulate", i + 1, n, i, float(time_s[i]), depth, res.depth_m,
                              res.label if cfg.with_labels else None, visible[i].copy())
    in_view = (kp_cam[..., 2] > 0) & np.isfinite(uv).all(-1) & (uv[..., 0] >= -0.5) & (uv[..., 0] <= intr.width - 0.5) \
        & (uv[..., 1] >= -0.5) & (uv[..., 1] <= intr.height - 0.5)
    in_view_fraction = float(np.mean(np.all(in_view, axis=1)))
    if in_view_fraction < 1.0:
        warnings.append(f"{100 * (1 - in_view_fraction):.0f} % of the frames have key-points outside the image")
    if sensor is not None and dist + radius > sensor.max_range_m:
        warnings.append(f"parts of the working area lie beyond the sensor's {sensor.max_range_m:g} m range")
    return SimulationResult(
        source_name=str(getattr(clip, "name", "motion")),
        intrinsics=intr, T_world_cam=T_world_cam, fps=fps, time_s=time_s,
        keypoint_names=KEYPOINT_NAMES, keypoints_world_m=kp_world, keypoints_cam_m=kp_cam,
        keypoints_uv_px=uv, keypoints_visible=visible,
        standard_joint_names=STANDARD_JOINTS, standard_positions_world_m=P,
        joint_names=tuple(clip.joint_names), joint_quat_wxyz=np.asarray(clip.local_quat_wxyz),
        body_shape=shape, sensor=sensor, n_tpose_frames=n_tpose, camera_distance_m=dist, scene=scene,
        in_view_fraction=in_view_fraction, render_s=render_s, sensor_s=sensor_s,
        total_s=time.perf_counter() - t_total, seed=cfg.seed, warnings=tuple(warnings),
        second_person_positions_world_m=others[0][0] if others else None,
        second_person_shape=others[0][1] if others else None,
        other_people_positions_world_m=tuple(o[0] for o in others), other_people_shapes=tuple(o[1] for o in others),
        lens=lens, mesh_body=None if posed is None else posed.body.name,
    )


def simulate_in_memory(motion, config: SimulationConfig | None = None, depth_edit=None):
    """Run :func:`simulate` to the end and return ``(clip, result)``: the frames as a
    :class:`~depth_mocap.core.clip.MemoryClip` (no files) and the :class:`SimulationResult` with the
    ground truth. ``depth_edit(index, depth_m) -> depth_m`` may alter frames (e.g. corrupt a burst)."""
    from ..clip.memory import MemoryClip

    frames = []
    res = drain(simulate(motion, config),
                lambda f: frames.append(f.depth_m if depth_edit is None else depth_edit(f.index, f.depth_m)))
    return MemoryClip(frames, res.intrinsics, res.fps, np.asarray(res.time_s, dtype=np.float64),
                      name=f"simulated {res.source_name}",
                      distortion=None if res.lens is None else res.lens.as_dict()), res


def simulate_to_clip(motion, out_dir: str | os.PathLike, config: SimulationConfig | None = None,
                     overwrite: bool = False, write_labels: bool = False
                     ) -> Generator[SimulationFrame, None, SimulationResult]:
    """:func:`simulate` streamed into a canonical clip folder ``out_dir`` plus ground truth.

    Writes ``camera.json`` + ``frames/`` (via :class:`CanonicalClipWriter`, 1 mm units),
    ``ground_truth.npz``, ``ground_truth_keypoints.json`` and, with ``write_labels``, ``labels/``
    (module notes). Refuses a non-empty folder unless ``overwrite``. Yields the frames; returns
    the result with ``clip_dir`` set.
    """
    from ..clip import CanonicalClipWriter

    cfg = SimulationConfig() if config is None else config
    out = Path(out_dir)
    lens = cfg.lens_model
    writer = CanonicalClipWriter(out, cfg.intrinsics, float(cfg.fps or motion.fps), depth_unit_m=0.001,
                                 overwrite=overwrite, distortion=None if lens is None else lens.as_dict())
    labels_dir = out / "labels"
    if write_labels:
        labels_dir.mkdir(exist_ok=True)
        for p in labels_dir.glob("*.png"):
            p.unlink()
    gen = simulate(motion, cfg)
    while True:
        try:
            frame = next(gen)
        except StopIteration as stop:
            result = stop.value
            break
        writer.write(frame.depth_m)
        if write_labels and frame.label is not None:
            ok, enc = cv2.imencode(".png", (frame.label.astype(np.int16) + 1).astype(np.uint8))
            if not ok:
                raise MocapError(f"{labels_dir}: PNG encoding of labels failed")
            enc.tofile(labels_dir / f"{frame.index:06d}.png")
        yield frame
    if abs(writer.fps - result.fps) > 1e-9:  # fps=None in the config: the motion's own rate
        raise ConfigError("internal: the clip's frame rate differs from the simulation's")  # pragma: no cover
    np.savez_compressed(out / "ground_truth.npz", **result.ground_truth_arrays())
    (out / "ground_truth_keypoints.json").write_text(json.dumps(result.keypoints_json()) + "\n", encoding="utf-8")
    warnings = result.warnings
    if writer.n_clipped:
        warnings += (f"{writer.n_clipped} pixels beyond 65.5 m were written as 0",)
    return replace(result, clip_dir=out, warnings=warnings)


def simulate_cli(motion_path, out_dir, camera: str = "kinect_v1", subject_spec: str | None = None,
                 asf=None, fps: float = 30.0, seconds: float | None = None, start_s: float = 0.0,
                 tpose_hold_s: float = 1.0, noise: bool = True, floor: bool = True, walls: bool = False,
                 clutter: int = 0, seed: int = 0, scale: float = 1.0, overwrite: bool = False,
                 write_labels: bool = False, lens: str | None = None, body: str | None = None,
                 artefacts: bool = False) -> Generator[SimulationFrame, None, SimulationResult]:
    """The ``depth-mocap simulate`` command: load a .bvh / .amc(+.asf), simulate into ``out_dir``.

    ``motion_path`` may also be a :class:`core.motion.MotionClip` loaded already (``--map``, FBX).

    ``subject_spec``: :meth:`BodyShape.from_spec` text (its height defaults to the motion's own
    stature); ``body``: a skinned mesh body's name or ``.npz`` path instead; ``artefacts``: the
    camera's own artefacts on (``sensor_preset(camera, artefacts=True)``, docs/sensors.md). Loads the motion and checks the settings now (raising :class:`MocapError`), then
    returns the generator of :func:`simulate_to_clip`: drain it for progress; its return value
    is the :class:`SimulationResult` (``result.summary()`` is a one-line report).
    """
    from ..motion import MotionClip, load_motion

    motion = motion_path if isinstance(motion_path, MotionClip) else load_motion(motion_path, asf=asf)
    subject = None
    if subject_spec:
        h = round(estimate_source_height_m(motion.standard_positions_m), 2)
        subject = BodyShape.from_spec(subject_spec, default_height_m=h)
    sensor = None
    if artefacts:
        if not noise:
            raise ConfigError("artefacts need the sensor model: keep noise=True (or artefacts=False)",
                              setting="noise")
        try:
            sensor = sensor_preset(camera, artefacts=True)
        except ConfigError as exc:
            raise ConfigError(f"no artefact model for camera {camera!r}: {exc}") from None
    cfg = SimulationConfig(
        camera=camera, scale=scale, fps=fps, start_s=start_s, duration_s=seconds, tpose_hold_s=tpose_hold_s,
        subject=subject, noise=noise, sensor=sensor, scene=SceneConfig(floor=floor, back_wall=walls, side_walls=walls,
                                                        clutter=int(clutter)), seed=seed, lens=lens, body=body)
    return simulate_to_clip(motion, out_dir, cfg, overwrite=overwrite, write_labels=write_labels)
