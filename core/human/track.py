"""The pose track: one human pose per input frame, with the solver's per-frame diagnostics.

:class:`PoseTrack` is what the key-point solver (:class:`~.clik.ClikSolver`) and the dense
trackers return, what ``poses.npz`` holds (:meth:`PoseTrack.to_npz` / :meth:`PoseTrack.from_npz`,
docs/formats.md) and what the bakes read: the human model of the subject is
:meth:`PoseTrack.model` (built once per track).

``poses.npz`` format ``depth_mocap.poses/1`` (:data:`POSES_FORMAT`): the arrays of
:meth:`PoseTrack.to_arrays`. Files without a ``format`` key are read as that format; files
without ``T_world_cam`` get the camera pose estimated from the subject
(:func:`estimate_T_world_cam`, as when they were read before); files without ``method``, ``calibration_json`` or
``undistortion_json`` read as 'features' and null.
"""
from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass, field, fields, replace
from typing import IO, Mapping

import numpy as np

from ...rigs.anthropometry import STATURE_RATIOS
from ..errors import ClipFormatError
from ..frames import T_world_cam_from_floor, default_T_world_cam
from ..keypoints import KEYPOINT_NAMES
from ..kin.so3 import quat_wxyz_to_matrix
from .model import BODY_MODES, JOINT_DOF_NAMES, BodyDimensions, HumanModel, HumanPose

__all__ = ["PoseTrack", "DenseDiagnostics", "POSES_FORMAT", "estimate_T_world_cam"]

#: the ``format`` value of the ``poses.npz`` files this version writes and reads
POSES_FORMAT = "depth_mocap.poses/1"
#: what a user does about a broken or foreign poses file
_RETRACK = "track the clip again ('depth-mocap track CLIP --out FOLDER', or Track in Blender)"
N_KP = len(KEYPOINT_NAMES)
N_JOINTS = len(JOINT_DOF_NAMES)
_SEGMENT_NAMES = tuple(f.name for f in fields(BodyDimensions))

#: ankle and waist heights above the floor as fractions of stature (rigs.anthropometry)
_ANKLE_HEIGHT_H = STATURE_RATIOS["ankle_h"]
_WAIST_HEIGHT_H = STATURE_RATIOS["waist_h"]


@dataclass(frozen=True, eq=False)
class DenseDiagnostics:
    """Per-frame diagnostics of the dense methods (lpicp, icp, fused), N frames.

    fit_residual_m: (N,) RMS point-to-surface distance after the fit (NaN where none);
    fit_iterations: (N,) int; lp_integral: (N,) int (1 = the labeling LP came out integral,
    0 = rounded, -1 = no LP); n_hypotheses: (N,) int (fused); pose_source: N strings ('init',
    'fit', 'none' or the winning fused hypothesis).
    """

    fit_residual_m: np.ndarray
    fit_iterations: np.ndarray
    lp_integral: np.ndarray
    n_hypotheses: np.ndarray
    pose_source: tuple[str, ...]

    #: the ``poses.npz`` keys these fields are stored under (pose_source as a string array)
    KEYS = ("fit_residual_m", "fit_iterations", "lp_integral", "n_hypotheses", "pose_source")

    def __post_init__(self) -> None:
        object.__setattr__(self, "fit_residual_m", np.asarray(self.fit_residual_m, dtype=np.float64))
        for k in ("fit_iterations", "lp_integral", "n_hypotheses"):
            object.__setattr__(self, k, np.asarray(getattr(self, k), dtype=np.int64))
        object.__setattr__(self, "pose_source", tuple(str(s) for s in np.asarray(self.pose_source).reshape(-1)))
        n = len(self.pose_source)
        bad = [f"{k} {getattr(self, k).shape} (want ({n},))" for k in self.KEYS[:4] if getattr(self, k).shape != (n,)]
        if bad:
            raise ClipFormatError(f"the dense diagnostics disagree on the frame count: {'; '.join(bad)}")

    def __len__(self) -> int:
        return len(self.pose_source)


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """Poses per input frame (observation frame: the OpenCV camera for detector output).

    times_s: (N,); root_pos_m: (N, 3); root_quat_wxyz: (N, 4) pelvis orientation (body frame x left,
    y up, z forward); joint_angles_rad: (N, 19) in ``JOINT_DOF_NAMES`` order; keypoints_m: (N, 14, 3)
    model key-points; diagnostics per frame: min_distance_m (smallest collision-pair distance over
    the solver steps leading to the frame), limit_margin_rad, solver_steps, residual_m (RMS model -
    observed over the observed key-points at the frame, NaN if none); dims: the subject's
    :class:`BodyDimensions`; body: 'full' or 'upper'; diagnostics: free-form solver facts
    (``rate_hz``, ``fps``, ``method`` fill the fields below when those are not given).

    The rest describe the whole track (defaults: what a bare solver run knows):
    pose_valid: (N,) bool (default all True; root and joints must be finite where True);
    observed: (N, 14) bool and confidence: (N, 14) what the detector observed (default none);
    fps: clip frames per second (default ``diagnostics['fps']``, else from times_s);
    rate_hz: solver rate (NaN for the dense methods); method: 'features', 'lpicp', 'icp' or 'fused';
    start_frame: the initialisation frame; dims_source: where the segment lengths came from;
    calibration_json / undistortion_json: the detector's measure of the subject and the lens
    report (JSON text, 'null' when unknown); T_world_cam: (4, 4) the camera's pose in the Blender
    world (default :func:`default_T_world_cam`, 1 m) with T_world_cam_source ('floor', 'subject'
    or 'default'); dense: :class:`DenseDiagnostics` of the dense methods (None for features).

    Malformed values raise :class:`ClipFormatError` saying which field is wrong.
    """

    times_s: np.ndarray
    root_pos_m: np.ndarray
    root_quat_wxyz: np.ndarray
    joint_angles_rad: np.ndarray
    keypoints_m: np.ndarray
    min_distance_m: np.ndarray
    limit_margin_rad: np.ndarray
    solver_steps: np.ndarray
    residual_m: np.ndarray
    dims: BodyDimensions
    body: str
    diagnostics: dict = field(default_factory=dict)
    pose_valid: np.ndarray | None = None
    observed: np.ndarray | None = None
    confidence: np.ndarray | None = None
    fps: float | None = None
    rate_hz: float | None = None
    method: str | None = None
    start_frame: int = 0
    dims_source: str = "given"
    calibration_json: str = "null"
    undistortion_json: str = "null"
    T_world_cam: np.ndarray | None = None
    T_world_cam_source: str = "default"
    dense: DenseDiagnostics | None = None

    def __post_init__(self) -> None:
        f64 = {k: np.asarray(getattr(self, k), dtype=np.float64)
               for k in ("times_s", "root_pos_m", "root_quat_wxyz", "joint_angles_rad", "keypoints_m",
                         "min_distance_m", "limit_margin_rad", "residual_m")}
        n = f64["times_s"].shape[0] if f64["times_s"].ndim == 1 else -1
        if n < 0:
            raise ClipFormatError(f"times_s must be (N,), got {f64['times_s'].shape}")
        want = {"root_pos_m": (n, 3), "root_quat_wxyz": (n, 4), "joint_angles_rad": (n, N_JOINTS),
                "keypoints_m": (n, N_KP, 3), "min_distance_m": (n,), "limit_margin_rad": (n,), "residual_m": (n,)}
        steps = np.asarray(self.solver_steps)
        d = self.diagnostics if isinstance(self.diagnostics, dict) else dict(self.diagnostics)
        valid = np.ones(n, bool) if self.pose_valid is None else np.asarray(self.pose_valid, dtype=bool)
        observed = np.zeros((n, N_KP), bool) if self.observed is None else np.asarray(self.observed, dtype=bool)
        conf = np.zeros((n, N_KP)) if self.confidence is None else np.asarray(self.confidence, dtype=np.float64)
        shapes = {**{k: f64[k].shape for k in want}, "solver_steps": steps.shape, "pose_valid": valid.shape,
                  "observed": observed.shape, "confidence": conf.shape}
        want.update({"solver_steps": (n,), "pose_valid": (n,), "observed": (n, N_KP), "confidence": (n, N_KP)})
        bad = [f"{k} {shapes[k]} (want {s})" for k, s in want.items() if shapes[k] != s]
        if bad:
            raise ClipFormatError(f"the pose track's arrays disagree with its {n} frames: {'; '.join(bad)}")
        if not isinstance(self.dims, BodyDimensions):
            raise ClipFormatError(f"dims must be a BodyDimensions, got {type(self.dims).__name__}")
        if self.body not in BODY_MODES:
            raise ClipFormatError(f"body must be one of {', '.join(BODY_MODES)}, got {self.body!r}")
        p, q, j = f64["root_pos_m"], f64["root_quat_wxyz"], f64["joint_angles_rad"]
        for name, ok in (("root_pos_m", np.isfinite(p).all(1)), ("root_quat_wxyz", np.isfinite(q).all(1)
                                                                 & (np.linalg.norm(q, axis=1) > 1e-9)),
                         ("joint_angles_rad", np.isfinite(j).all(1))):
            if np.any(valid & ~ok):
                frames = np.flatnonzero(valid & ~ok)
                raise ClipFormatError(f"{name} holds NaN (or a zero quaternion) in {len(frames)} frame(s) marked valid "
                                      f"(first {frames[:5].tolist()}); a valid frame needs a finite pose")
        for k, v in f64.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "solver_steps", steps.astype(np.int64, copy=False))
        object.__setattr__(self, "diagnostics", d)
        object.__setattr__(self, "pose_valid", valid)
        object.__setattr__(self, "observed", observed)
        object.__setattr__(self, "confidence", conf)
        fps = self.fps if self.fps is not None else d.get("fps", float("nan"))
        fps = float(fps) if fps is not None else float("nan")
        if not (math.isfinite(fps) and fps > 0):
            dt = np.diff(f64["times_s"])
            fps = (1.0 / float(np.median(dt))) if n > 1 and np.all(np.isfinite(dt)) and np.all(dt > 0) else float("nan")
        object.__setattr__(self, "fps", fps)
        rate = self.rate_hz if self.rate_hz is not None else d.get("rate_hz", float("nan"))
        object.__setattr__(self, "rate_hz", float("nan") if rate is None else float(rate))
        object.__setattr__(self, "method", str(self.method if self.method is not None else d.get("method", "features")))
        object.__setattr__(self, "start_frame", int(self.start_frame))
        for k in ("dims_source", "calibration_json", "undistortion_json", "T_world_cam_source"):
            object.__setattr__(self, k, str(getattr(self, k)))
        if self.T_world_cam is None:
            object.__setattr__(self, "T_world_cam", default_T_world_cam(1.0))
            object.__setattr__(self, "T_world_cam_source", "default")
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ClipFormatError(f"T_world_cam must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0 or np.abs(T[3] - (0, 0, 0, 1)).max() > 1e-9:
            raise ClipFormatError("T_world_cam must be a rigid transform (rotation + translation, last row 0 0 0 1)")
        object.__setattr__(self, "T_world_cam", T)
        if self.dense is not None:
            if not isinstance(self.dense, DenseDiagnostics):
                raise ClipFormatError(f"dense must be a DenseDiagnostics, got {type(self.dense).__name__}")
            if len(self.dense) != n:
                raise ClipFormatError(f"the dense diagnostics hold {len(self.dense)} frames, the track {n}")

    def __len__(self) -> int:
        return len(self.times_s)

    def pose(self, i: int) -> HumanPose:
        return HumanPose(self.root_pos_m[i], self.root_quat_wxyz[i], self.joint_angles_rad[i])

    def model(self) -> HumanModel:
        """The subject's :class:`HumanModel` (``dims``, ``body``), built on the first call and kept."""
        m = self.__dict__.get("_model")
        if m is None:
            m = HumanModel.build(self.dims, self.body)
            object.__setattr__(self, "_model", m)
        return m

    def use_model(self, model: HumanModel) -> None:
        """Keep ``model`` (the solver's, already built for these ``dims`` and ``body``) as :meth:`model`."""
        if model.dims != self.dims or model.body != self.body:
            raise ValueError("use_model needs the model of the track's own dims and body")
        object.__setattr__(self, "_model", model)

    @property
    def valid_frames(self) -> int:
        return int(self.pose_valid.sum())

    # -- poses.npz --------------------------------------------------------------------------------
    def to_arrays(self) -> dict:
        """The ``poses.npz`` content (docs/formats.md): names -> numpy arrays."""
        a = {
            "format": np.array(POSES_FORMAT),
            "fps": np.array(float(self.fps)),
            "time_s": self.times_s,
            "body": np.array(self.body),
            "joint_names": np.array(JOINT_DOF_NAMES),
            "joint_angles_rad": self.joint_angles_rad,
            "joint_limits_rad": np.array(self.model().limits_rad),
            "root_pos_m": self.root_pos_m,
            "root_quat_wxyz": self.root_quat_wxyz,
            "frame": np.array("opencv_camera"),
            "segment_names": np.array(_SEGMENT_NAMES),
            "segment_lengths_m": np.array([getattr(self.dims, k) for k in _SEGMENT_NAMES]),
            "dims_source": np.array(self.dims_source),
            "keypoint_names": np.array(KEYPOINT_NAMES),
            "keypoints_m": self.keypoints_m,
            "observed": self.observed,
            "confidence": self.confidence,
            "pose_valid": self.pose_valid,
            "start_frame": np.array(self.start_frame),
            "residual_m": self.residual_m,
            "min_distance_m": self.min_distance_m,
            "limit_margin_rad": self.limit_margin_rad,
            "solver_steps": self.solver_steps,
            "rate_hz": np.array(float(self.rate_hz)),
            "method": np.array(self.method),
        }
        if self.dense is not None:
            a.update({k: np.asarray(getattr(self.dense, k)) for k in DenseDiagnostics.KEYS})
        a.update({"undistortion_json": np.array(self.undistortion_json),
                  "calibration_json": np.array(self.calibration_json),
                  "T_world_cam": self.T_world_cam, "T_world_cam_source": np.array(self.T_world_cam_source)})
        return a

    def to_npz(self, path: str | os.PathLike | IO[bytes]) -> None:
        """Write the track to ``path`` (exactly that name, or an open binary file) as ``poses.npz``."""
        if hasattr(path, "write"):
            np.savez(path, **self.to_arrays())
            return
        with open(path, "wb") as fh:
            np.savez(fh, **self.to_arrays())

    @classmethod
    def from_npz(cls, path: str | os.PathLike) -> "PoseTrack":
        """Read a ``poses.npz`` written by ``depth-mocap track`` (any earlier version too, see the module
        notes). Raises :class:`ClipFormatError` naming the file and what is wrong."""
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ClipFormatError(f"{path}: no such file; {_RETRACK}") from None
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            raise ClipFormatError(f"{path} cannot be read ({exc}); it is damaged or truncated: {_RETRACK}") from None
        track = cls.from_arrays(arrays, where=str(path))
        if "T_world_cam" not in arrays:  # written before the camera pose was stored
            T, source = estimate_T_world_cam(None, track)
            track = replace(track, T_world_cam=T, T_world_cam_source=source)
        return track

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], where: str = "poses") -> "PoseTrack":
        """The track from ``poses.npz`` content (a mapping of arrays, e.g. :meth:`to_arrays`); ``where``
        names it in errors. Without ``T_world_cam`` the camera is the default one (1 m up, level)."""
        if not isinstance(arrays, Mapping):
            raise ClipFormatError(f"{where}: poses must be a mapping of arrays (poses.npz content), "
                                  f"got {type(arrays).__name__}")
        a = arrays
        fmt = str(np.asarray(a["format"])) if "format" in a else POSES_FORMAT
        if fmt != POSES_FORMAT:
            newer = fmt.startswith("depth_mocap.poses/")
            raise ClipFormatError(
                f"{where} is not a DepthMocap poses file of a known version (format {fmt!r}; this version reads "
                f"{POSES_FORMAT!r}); " + ("update DepthMocap, or " if newer else "") + _RETRACK)
        need = ("time_s", "joint_angles_rad", "root_pos_m", "root_quat_wxyz", "segment_names", "segment_lengths_m",
                "keypoints_m", "body")
        missing = [k for k in need if k not in a]
        if missing:
            raise ClipFormatError(f"{where} is not a DepthMocap poses file (missing {', '.join(missing)}); {_RETRACK}")

        def names(key: str, expected: tuple) -> None:
            if key in a:
                got = tuple(str(s) for s in np.asarray(a[key]).reshape(-1))
                if got != tuple(expected):
                    raise ClipFormatError(f"{where}: {key} are {list(got)}, expected {list(expected)}; {_RETRACK}")

        names("joint_names", JOINT_DOF_NAMES)
        names("keypoint_names", KEYPOINT_NAMES)
        if "frame" in a and str(np.asarray(a["frame"])) != "opencv_camera":
            raise ClipFormatError(f"{where}: poses in frame {str(np.asarray(a['frame']))!r}, expected 'opencv_camera'; "
                                  f"{_RETRACK}")
        seg = [str(s) for s in np.asarray(a["segment_names"]).reshape(-1)]
        lens = np.asarray(a["segment_lengths_m"], dtype=np.float64).reshape(-1)
        if len(seg) != len(lens) or set(seg) != set(_SEGMENT_NAMES) or not np.all(np.isfinite(lens) & (lens > 0)):
            raise ClipFormatError(f"{where}: segment_names / segment_lengths_m must give every body dimension "
                                  f"({', '.join(_SEGMENT_NAMES)}) a positive length; got {seg}; {_RETRACK}")
        n = np.asarray(a["time_s"]).shape[0] if np.asarray(a["time_s"]).ndim == 1 else 0
        if n < 1:
            raise ClipFormatError(f"{where}: time_s must be (N,) with N >= 1, got {np.asarray(a['time_s']).shape}; "
                                  f"{_RETRACK}")

        def opt(key, default=None):
            return a[key] if key in a else default

        def text(key, default):
            return str(np.asarray(a[key])) if key in a else default

        dense = None
        if all(k in a for k in DenseDiagnostics.KEYS):
            dense = DenseDiagnostics(*(a[k] for k in DenseDiagnostics.KEYS))
        fps = float(np.asarray(a["fps"])) if "fps" in a else None
        try:
            track = cls(
                times_s=a["time_s"], root_pos_m=a["root_pos_m"], root_quat_wxyz=a["root_quat_wxyz"],
                joint_angles_rad=a["joint_angles_rad"], keypoints_m=a["keypoints_m"],
                min_distance_m=opt("min_distance_m", np.full(n, np.inf)),
                limit_margin_rad=opt("limit_margin_rad", np.full(n, np.nan)),
                solver_steps=opt("solver_steps", np.zeros(n, np.int64)), residual_m=opt("residual_m", np.full(n, np.nan)),
                dims=BodyDimensions(**{k: float(v) for k, v in zip(seg, lens)}), body=text("body", "full"),
                pose_valid=opt("pose_valid"), observed=opt("observed"), confidence=opt("confidence"),
                fps=fps, rate_hz=float(np.asarray(a["rate_hz"])) if "rate_hz" in a else float("nan"),
                method=text("method", "features"), start_frame=int(np.asarray(opt("start_frame", 0))),
                dims_source=text("dims_source", "unknown"), calibration_json=text("calibration_json", "null"),
                undistortion_json=text("undistortion_json", "null"), T_world_cam=opt("T_world_cam"),
                T_world_cam_source=text("T_world_cam_source", "default"), dense=dense)
        except ClipFormatError as exc:
            raise ClipFormatError(f"{where} is inconsistent: {exc}; {_RETRACK}") from None
        except (TypeError, ValueError) as exc:
            raise ClipFormatError(f"{where} is inconsistent ({exc}); {_RETRACK}") from None
        if not (math.isfinite(track.fps) and track.fps > 0):
            raise ClipFormatError(f"{where} has no positive fps (and no increasing time_s to derive it); {_RETRACK}")
        return track

    @property
    def calibration(self) -> dict | None:
        """The detector's measure of the subject (``calibration_json`` parsed; None when unknown)."""
        return json.loads(self.calibration_json)


def estimate_T_world_cam(floor: dict | None, track: PoseTrack) -> tuple[np.ndarray, str]:
    """The camera's pose in the Blender world (z up, floor at z = 0) and where it came from:
    'floor' (the detector's floor plane ``floor``: ``up_cam``, ``offset_m``), else 'subject' (the
    mean pelvis up axis and the lowest ankles of ``track``'s valid frames), else 'default' (the
    level camera 1 m up of :func:`default_T_world_cam`)."""
    if floor is not None:
        try:
            return T_world_cam_from_floor(np.asarray(floor["up_cam"]), float(floor["offset_m"])), "floor"
        except (KeyError, TypeError, ValueError):
            pass
    valid = track.pose_valid
    if valid.sum() >= 1:
        Q = track.root_quat_wxyz[valid]
        up = quat_wxyz_to_matrix(Q)[:, :, 1].mean(axis=0)  # pelvis y axis = the subject's up
        if np.linalg.norm(up) > 0.5:
            up /= np.linalg.norm(up)
            K = track.keypoints_m[valid]
            H = float(track.dims.implied_height_m)
            # the lower ankle of each frame stands on the floor (a median over frames, so jumps and
            # single bad frames do not decide)
            h_ank = K[:, [KEYPOINT_NAMES.index("left_ankle"), KEYPOINT_NAMES.index("right_ankle")]] @ up
            low = np.nanmin(np.where(np.isfinite(h_ank), h_ank, np.inf), axis=1)
            low = low[np.isfinite(low)]
            if len(low):
                offset = _ANKLE_HEIGHT_H * H - float(np.median(low))
            else:
                w = K[:, KEYPOINT_NAMES.index("waist")]
                w = w[np.isfinite(w).all(1)]
                if not len(w):
                    return default_T_world_cam(1.0), "default"
                offset = _WAIST_HEIGHT_H * H - float(np.median(w @ up))
            return T_world_cam_from_floor(up, offset), "subject"
    return default_T_world_cam(1.0), "default"
