"""Settings of the key-point detector (thesis Ch. 3), every length in metres.

Image-space sizes (morphology, template buffers, slice widths ...) are derived per frame from
these metric values, the focal length and the subject's depth, so one configuration works at
any resolution (176x144 to 640x576) and distance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ConfigError

__all__ = ["DetectConfig", "BODY_MODES", "SUBJECT_MODES", "parse_subject"]

#: ``DetectConfig.body`` values: whole body, or head / torso / arms only (thesis Ch. 7).
BODY_MODES = ("full", "upper")
#: ``DetectConfig.subject`` values besides a pixel ``"U,V"`` (see :func:`parse_subject`)
SUBJECT_MODES = ("auto", "nearest", "largest", "center")
#: settings that are not numbers
_TEXT_FIELDS = ("body", "subject")


def parse_subject(value) -> tuple[str, tuple[float, float] | None]:
    """``DetectConfig.subject`` as ``(mode, pixel)``: ``("auto" | "nearest" | "largest" | "center", None)``
    or ``("pixel", (u, v))`` for ``"U,V"`` (full-image pixels, ``u`` to the right, ``v`` down, both
    >= 0). Raises :class:`ConfigError` naming the valid forms."""
    text = str(value).strip().lower() if isinstance(value, str) else None
    if text in SUBJECT_MODES:
        return text, None
    parts = text.split(",") if text is not None else []
    if len(parts) == 2:
        try:
            u, v = float(parts[0]), float(parts[1])
        except ValueError:
            u = v = float("nan")
        if math.isfinite(u) and math.isfinite(v) and u >= 0 and v >= 0:
            return "pixel", (u, v)
    raise ConfigError(f"subject must be one of {', '.join(SUBJECT_MODES)} or a pixel 'U,V' (full-image pixels, "
                      f"e.g. '320,240'), got {value!r}")

# name -> (lower, upper) bound of each numeric setting (inclusive)
_RANGES: dict[str, tuple[float, float]] = {
    "min_depth_m": (0.0, 5.0),
    "max_depth_m": (0.5, 20.0),
    "grid_m": (0.005, 0.06),
    "normal_baseline_m": (0.01, 0.2),
    "floor_angle_deg": (1.0, 60.0),
    "floor_band_m": (0.0, 0.3),
    "floor_normal_band_m": (0.0, 0.5),
    "depth_jump_m": (0.02, 1.0),
    "open_m": (0.0, 0.2),
    "hole_area_m2": (0.0, 0.2),
    "min_person_area_m2": (0.005, 1.0),
    "max_person_width_m": (0.5, 5.0),
    "min_person_height_m": (0.2, 2.5),
    "max_person_height_m": (1.0, 3.5),
    "max_person_depth_m": (0.3, 5.0),
    "default_height_m": (0.8, 2.5),
    "template_accept_logp": (-1000.0, 0.0),
    "tpose_arm_angle_deg": (1.0, 60.0),
    "slice_min_m": (0.01, 0.5),
    "slice_step_m": (0.005, 0.2),
    "max_arm_area_m2": (0.005, 0.5),
    "label_gamma_per_m": (0.1, 1000.0),
    "visible_fraction": (0.0, 1.0),
    "predict_decay": (0.0, 1.0),
    "predict_max_s": (0.0, 10.0),
    "lost_after_s": (0.0, 10.0),
}


@dataclass(frozen=True)
class DetectConfig:
    """Settings of :class:`~depth_mocap.core.detect.KeypointDetector`.

    body: ``"full"`` (14 key-points) or ``"upper"`` (head, waist, shoulders, elbows, wrists;
    the leg key-points stay NaN).

    Segmentation (Sec. 3.2.2): ``min_depth_m`` / ``max_depth_m`` bound the working volume
    ``[0, Z_max]``; ``grid_m`` is the pixel size (at the subject's depth) of the working grid
    the analysis runs on (the depth image is reduced by a whole factor to come close to it);
    ``normal_baseline_m`` the span of the central differences of Eq. 3.7; a pixel whose normal
    lies within ``floor_angle_deg`` of the floor's up vector and less than
    ``floor_normal_band_m`` above the floor is floor (Eq. 3.9), and so is anything less than
    ``floor_band_m`` above it; neighbouring pixels whose depths differ by more than
    ``depth_jump_m`` are not connected (separates the subject from walls and objects behind);
    ``open_m`` is the size of the morphological opening (skipped when it is under two grid
    pixels), holes up to ``hole_area_m2`` are filled. A blob is a person candidate when its area
    is at least ``min_person_area_m2``, it is at most ``max_person_width_m`` wide,
    ``min_person_height_m`` - ``max_person_height_m`` tall and at most ``max_person_depth_m`` deep
    along the view (2nd to 98th percentile of its depths: a person with both arms reaching towards
    the camera spans well under a metre; a wall or a desk seen at a slant spans more).

    Several people (see ``docs/multi_person.md``): ``subject`` says whom to follow when there is no
    subject yet (the first frame with a person): ``"auto"`` (default) the best person-like candidate,
    near the camera, near the image centre, of a person's size (the segmentation's own score);
    ``"nearest"`` the candidate nearest the camera (smallest centroid depth); ``"largest"`` the one
    with the largest surface area (m^2, not pixels: a child in front is not larger than an adult
    behind); ``"center"`` the one whose centroid is nearest the optical axis; ``"U,V"`` (full-image
    pixels) the candidate that contains that pixel, else the one nearest to it in the image. Once a
    subject is established (the first frame whose person passes the head-neck-trunk template test)
    it is followed as the same person: a candidate beyond a gate around its last centroid, or one
    continuing another person's track, is never taken; when it is lost it is re-acquired by its last
    centroid and height, not by this rule (:mod:`.tracker`, ``SUBJECT_GATE_M``).

    Body model: ``default_height_m`` is the stature assumed until a calibration frame measured it.

    HNT template (Sec. 3.2.3): ``template_accept_logp`` is the threshold ``thr`` of Eq. 3.14.

    Limbs (Sec. 3.2.4-3.2.7): ``tpose_arm_angle_deg`` is how far from horizontal both arms may be
    in a T-pose; depth slicing looks for limbs at least ``slice_min_m`` in front of the trunk
    surface, in steps of ``slice_step_m``, and stops when a blob grows beyond
    ``max_arm_area_m2``; ``label_gamma_per_m`` is gamma of Eq. 3.17 (per metre of image-plane
    distance at the subject's depth); a limb is visible when at least ``visible_fraction`` of its
    predicted area is labelled (Eq. 3.22-3.23).

    Export (:mod:`.keypoint_output`): 3D positions come from many depths on the key-point's body part (never
    one pixel) pushed into the body; unobserved key-points are predicted at constant velocity
    decaying by ``predict_decay`` per frame for at most ``predict_max_s``; after ``lost_after_s``
    without a person the tracker re-initialises.
    """

    body: str = "full"
    subject: str = "auto"
    min_depth_m: float = 0.2  # below every supported sensor's minimum (Azure Kinect WFOV: 0.25 m)
    max_depth_m: float = 7.0
    grid_m: float = 0.02
    normal_baseline_m: float = 0.05
    floor_angle_deg: float = 25.0
    floor_band_m: float = 0.035
    floor_normal_band_m: float = 0.09
    depth_jump_m: float = 0.12
    open_m: float = 0.0
    hole_area_m2: float = 0.004
    min_person_area_m2: float = 0.06
    max_person_width_m: float = 2.6
    min_person_height_m: float = 0.6
    max_person_height_m: float = 2.6
    max_person_depth_m: float = 1.2
    default_height_m: float = 1.70
    template_accept_logp: float = -14.0
    tpose_arm_angle_deg: float = 25.0
    slice_min_m: float = 0.03
    slice_step_m: float = 0.03
    max_arm_area_m2: float = 0.07
    label_gamma_per_m: float = 25.0
    visible_fraction: float = 0.25
    predict_decay: float = 0.85
    predict_max_s: float = 1.0
    lost_after_s: float = 0.5

    def __post_init__(self) -> None:
        if self.body not in BODY_MODES:
            raise ConfigError(f"body must be one of {', '.join(BODY_MODES)}, got {self.body!r}")
        mode, uv = parse_subject(self.subject)
        object.__setattr__(self, "subject", mode if uv is None else f"{uv[0]:g},{uv[1]:g}")
        for f in fields(self):
            if f.name in _TEXT_FIELDS:
                continue
            v = getattr(self, f.name)
            lo, hi = _RANGES[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ConfigError(f"detect setting {f.name} must be a number, got {v!r}")
            fv = float(v)
            if not math.isfinite(fv) or not lo <= fv <= hi:
                unit = "m" if f.name.endswith("_m") else ""
                raise ConfigError(
                    f"detect setting {f.name} = {v!r} is out of range; use a value in "
                    f"{lo:g}-{hi:g}{' ' + unit if unit else ''}"
                    + (" (metres, not pixels)" if f.name.endswith("_m") else "")
                )
            object.__setattr__(self, f.name, fv)
        if self.min_depth_m >= self.max_depth_m:
            raise ConfigError(
                f"min_depth_m ({self.min_depth_m:g}) must be below max_depth_m ({self.max_depth_m:g})"
            )
        if self.min_person_height_m >= self.max_person_height_m:
            raise ConfigError("min_person_height_m must be below max_person_height_m")
        if self.floor_normal_band_m < self.floor_band_m:
            raise ConfigError("floor_normal_band_m must be at least floor_band_m")

    @property
    def subject_pick(self) -> tuple[str, tuple[float, float] | None]:
        """:func:`parse_subject` of :attr:`subject`."""
        return parse_subject(self.subject)

    @property
    def upper_only(self) -> bool:
        return self.body == "upper"

    def replace(self, **changes) -> "DetectConfig":
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
