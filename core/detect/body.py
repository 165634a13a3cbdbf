"""Body dimensions: anthropometric priors and the calibration measured from the depth images.

The HNT template's relative sizes come "from anthropometric studies reported in the biomechanics
literature [92]" (thesis Sec. 3.2.3; [92] = D. A. Winter, Biomechanics and Motor Control of
Human Movement, segment lengths as fractions of stature after Drillis & Contini 1966). Girths are
approximate adult means. :class:`BodyCalibration` holds the dimensions of the subject in metres;
:meth:`BodyCalibration.from_height` gives the priors, and the tracker replaces them by
measurements from T-pose or other separable frames (thesis Sec. 5.2: "body dimensions are
measured" at the T-pose).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace

from ...rigs.anthropometry import STATURE_RATIOS
from ..errors import ConfigError

__all__ = ["BodyCalibration", "STATURE_RATIOS"]

@dataclass(frozen=True)
class BodyCalibration:
    """The subject's body dimensions, metres (``det.calibration``).

    height_m: stature; segment lengths between joint centres (``upper_arm_m`` shoulder -> elbow,
    ``forearm_m`` elbow -> wrist, ``hand_m`` wrist -> finger tip, ``thigh_m`` hip -> knee,
    ``shin_m`` knee -> ankle); ``shoulder_width_m`` / ``hip_width_m`` between the left and right
    joint centres; ``torso_width_m`` silhouette width of the chest; ``torso_half_depth_m`` chest
    front surface to the joint plane; ``head_radius_m`` half width of the head,
    ``head_half_depth_m``; limb radii ``*_r_m`` (half the silhouette widths); ``shoulder_drop_m``
    shoulder line (top of the torso) to the shoulder joints; ``torso_height_m`` shoulder line to
    the waist (pelvis centre); ``waist_to_hip_m`` pelvis centre down to the hip-joint line;
    ``neck_m`` shoulder line to the chin; ``shoulder_depth_m`` / ``waist_depth_m`` / ``hip_depth_m``
    how far behind the trunk's front surface (its centre line) the shoulder joints, the pelvis
    centre and the hip joints lie (0 = the half depth of chest / pelvis); ``source``: "prior" (anthropometry at an assumed
    stature), "tpose" or "open" (measured from such frames); ``n_frames`` frames measured;
    ``measured``: the fields measured on the subject's own frames (the others follow the stature by
    ``STATURE_RATIOS``, or from a measured neighbour: the pelvis width from the chest's).
    """

    height_m: float
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    thigh_m: float
    shin_m: float
    shoulder_width_m: float
    hip_width_m: float
    torso_width_m: float
    torso_half_depth_m: float
    pelvis_width_m: float
    pelvis_half_depth_m: float
    head_radius_m: float
    head_half_depth_m: float
    head_half_height_m: float
    upper_arm_r_m: float
    forearm_r_m: float
    thigh_r_m: float
    shin_r_m: float
    shoulder_drop_m: float
    torso_height_m: float
    waist_to_hip_m: float
    neck_m: float
    ankle_height_m: float
    shoulder_depth_m: float = 0.0
    waist_depth_m: float = 0.0
    hip_depth_m: float = 0.0
    source: str = "prior"
    n_frames: int = 0
    measured: tuple = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("source", "n_frames", "measured"):
                continue
            v = getattr(self, f.name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"body calibration {f.name} must be a number of metres, got {v!r}") from None
            if f.name.endswith("depth_m") and f.name in ("shoulder_depth_m", "waist_depth_m", "hip_depth_m") \
                    and fv == 0.0:
                continue
            lo = -0.15 if f.name == "shoulder_drop_m" else 0.0
            if not math.isfinite(fv) or not lo < fv < 3.0:
                raise ConfigError(
                    f"body calibration {f.name} = {v!r} is not a plausible length in metres (0-3 m)"
                )
            object.__setattr__(self, f.name, fv)
        for name, default in (("shoulder_depth_m", self.torso_half_depth_m), ("waist_depth_m", self.pelvis_half_depth_m),
                              ("hip_depth_m", self.pelvis_half_depth_m)):
            if getattr(self, name) <= 0:
                object.__setattr__(self, name, float(default))
        if not 0.8 <= self.height_m <= 2.5:
            raise ConfigError(f"body calibration height {self.height_m:g} m is outside 0.8-2.5 m")
        if self.source not in ("prior", "tpose", "open"):
            raise ConfigError(f"body calibration source must be prior, tpose or open, got {self.source!r}")

    @classmethod
    def from_height(cls, height_m: float, source: str = "prior", n_frames: int = 0) -> "BodyCalibration":
        """Anthropometric dimensions of a ``height_m`` tall subject (module notes)."""
        H = float(height_m)
        if not math.isfinite(H):
            raise ConfigError(f"stature must be a finite number of metres, got {height_m!r}")
        return cls._scaled(min(2.5, max(0.8, H)), source, n_frames)

    @classmethod
    @functools.lru_cache(maxsize=64)
    def _scaled(cls, H: float, source: str, n_frames: int) -> "BodyCalibration":
        """:meth:`from_height` of a stature already clipped to 0.8-2.5 m. Cached: a calibration is
        immutable, and every new detector asks for the default stature's (the fields' validation
        costs 40 microseconds)."""
        r = STATURE_RATIOS
        return cls(
            height_m=H,
            upper_arm_m=r["upper_arm_m"] * H, forearm_m=r["forearm_m"] * H, hand_m=r["hand_m"] * H,
            thigh_m=r["thigh_m"] * H, shin_m=r["shin_m"] * H,
            shoulder_width_m=r["shoulder_width_m"] * H, hip_width_m=r["hip_width_m"] * H,
            torso_width_m=2 * r["chest_half_width_m"] * H, torso_half_depth_m=r["chest_half_depth_m"] * H,
            pelvis_width_m=2 * r["pelvis_half_width_m"] * H, pelvis_half_depth_m=r["pelvis_half_depth_m"] * H,
            head_radius_m=r["head_half_width_m"] * H, head_half_depth_m=r["head_half_depth_m"] * H,
            head_half_height_m=r["head_half_height_m"] * H,
            upper_arm_r_m=r["upper_arm_r_m"] * H, forearm_r_m=r["forearm_r_m"] * H,
            thigh_r_m=r["thigh_r_m"] * H, shin_r_m=r["shin_r_m"] * H,
            shoulder_drop_m=(r["shoulder_top_h"] - r["shoulder_joint_h"]) * H,
            torso_height_m=(r["shoulder_top_h"] - r["waist_h"]) * H,
            waist_to_hip_m=(r["waist_h"] - r["hip_joint_h"]) * H,
            neck_m=(r["chin_h"] - r["shoulder_top_h"]) * H,
            ankle_height_m=r["ankle_height_m"] * H,
            source=source, n_frames=n_frames,
        )

    def replace(self, **changes) -> "BodyCalibration":
        return replace(self, **changes)

    @property
    def arm_m(self) -> float:
        """Shoulder joint to finger tip."""
        return self.upper_arm_m + self.forearm_m + self.hand_m

    @property
    def leg_m(self) -> float:
        """Hip joint to the sole."""
        return self.thigh_m + self.shin_m + self.ankle_height_m

    def as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["measured"] = list(self.measured)
        return out
