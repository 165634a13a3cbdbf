"""Lens distortion of depth cameras: the models, their inverse, and the undistortion map.

Normalised image coordinates: ``x = X / Z``, ``y = Y / Z`` of a point in the OpenCV camera frame
(the *ideal* pinhole ray), and ``(xd, yd)`` the distorted coordinates, with pixel
``u = fx xd + cx``, ``v = fy yd + cy`` (pixel-centre origin, :mod:`core.camera`).

Models (:class:`LensDistortion.model`):

- ``"brown_conrady"``: OpenCV's rational model, coefficients in OpenCV order
  ``(k1, k2, p1, p2, k3, k4, k5, k6)``::

      r2 = xp^2 + yp^2 with xp = x - codx, yp = y - cody
      g  = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
      xd = xp g + 2 p1 xp yp + p2 (r2 + 2 xp^2) + codx
      yd = yp g + p1 (r2 + 2 yp^2) + 2 p2 xp yp + cody

  It is ROS's ``plumb_bob`` (k4..k6 = 0) and ``rational_polynomial``, RealSense's
  ``Brown Conrady`` and Azure Kinect's ``BrownConrady`` (whose centre of distortion codx, cody
  the factory sets to 0);
- ``"rational_6kt"``: Azure Kinect's ``Rational6KT``: the same but the tangential ``xp yp``
  terms have no factor 2 (Azure Kinect SDK, ``transformation_project_internal``);
- ``"kannala_brandt"``: ROS's ``equidistant`` and RealSense's ``Kannala Brandt4`` (OpenCV's
  fisheye model), coefficients ``(k1, k2, k3, k4)``::

      theta = atan(r), r = |(x, y)|;  xd = x theta (1 + k1 theta^2 + ... + k4 theta^8) / r

Validity: a model holds within ``max_radius`` (the ideal radius ``r``; Azure's ``MetricRadius``,
beyond which the SDK marks pixels invalid) and only while the distorted radius grows with ``r``
(a polynomial fitted to a lens folds back beyond its data); :attr:`LensDistortion.valid_radius`
is the smaller of the two. Rays outside it have no pixel, pixels outside it no ray.

Undistortion (:func:`undistort_map`): one table per (camera, lens), cached, maps every pixel of an
*ideal* pinhole image to the distorted pixel it comes from; a frame is then one
``cv2.remap(INTER_NEAREST)``: depth is never interpolated across an edge, and a depth value
(z along the optical axis) is the same in both images because both cameras share their centre
and optical axis. The ideal camera (:func:`ideal_intrinsics`) keeps the focal lengths (the
resolution at the image centre, where the map is about one to one) and grows the image so that it
sees the sensor's whole field along its horizontal and vertical centre lines (for the barrel
distortion of depth cameras only the distorted image's corners are cut). Two alternatives were
measured and rejected: keeping the image as it is (OpenCV's default, ``newCameraMatrix = K``)
cuts a band off every border, exactly where a subject near the border stands (with the Azure
Kinect NFOV factory calibration of ``../shared/data/sensors/azure_kinect`` it keeps 75 % of the
sensor's pixels, 40 and 32 of the 640 columns of the centre row lost on the left and right; this
choice keeps 93 %; WFOV 2x2-binned: 68 % against 99.7 %); keeping the size and scaling the focal
length down to fit (``getOptimalNewCameraMatrix``-like) loses 15 % of the resolution (NFOV), and
in the simulator the detector found 10 points fewer key-points at the image centre with it. The
price of this choice is pixels: NFOV 640x576 becomes about 749x640, WFOV 512x512 about 877x877.
"""
from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Intrinsics
from .errors import CalibrationError

__all__ = [
    "LensDistortion", "DistortionWarning", "UnsupportedDistortionError", "LENS_MODELS", "LENS_PRESETS",
    "AZURE_KINECT_DEPTH_FACTORY", "KINECT_V2_DEPTH_FACTORY", "lens_distortion", "lens_preset", "ideal_intrinsics",
    "UndistortMap", "undistort_map", "distort_pixels", "undistort_pixels",
]

#: model name -> number of coefficients
LENS_MODELS = {"brown_conrady": 8, "rational_6kt": 8, "kannala_brandt": 4}
_OPENCV_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
_FISHEYE_NAMES = ("k1", "k2", "k3", "k4")
#: beyond this ideal radius (about 80 degrees off axis) no depth camera's model is used
_MAX_RADIUS_CAP = 6.0


class DistortionWarning(UserWarning):
    """A clip's lens distortion is not applied (unknown model); tracking runs on the pinhole model."""


class UnsupportedDistortionError(CalibrationError):
    """A clip states a distortion model this package does not implement (``model``: its name)."""

    def __init__(self, message: str, model: str):
        super().__init__(message)
        self.model = model


@dataclass(frozen=True)
class LensDistortion:
    """A lens-distortion model (module notes) in normalised image coordinates.

    model: a key of :data:`LENS_MODELS`; coeffs: its coefficients (OpenCV order for
    ``brown_conrady`` / ``rational_6kt``: k1, k2, p1, p2, k3, k4, k5, k6; k1..k4 for
    ``kannala_brandt``); centre: (codx, cody), the centre of distortion (Brown-Conrady family;
    0 for every factory calibration seen); max_radius: ideal radius where the calibration ends
    (None: no stated limit); source: where it came from (e.g. ``"Azure Kinect BrownConrady"``).
    """

    model: str
    coeffs: tuple[float, ...]
    centre: tuple[float, float] = (0.0, 0.0)
    max_radius: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if self.model not in LENS_MODELS:
            raise CalibrationError(f"lens model {self.model!r} is not one of {', '.join(LENS_MODELS)}")
        try:
            coeffs = tuple(float(c) for c in self.coeffs)
            centre = tuple(float(c) for c in self.centre)
        except (TypeError, ValueError):
            raise CalibrationError(f"distortion coefficients must be numbers, got {self.coeffs!r}") from None
        n = LENS_MODELS[self.model]
        if len(coeffs) != n or len(centre) != 2:
            raise CalibrationError(f"the {self.model} model takes {n} coefficients, got {len(coeffs)}")
        what = self.source or self.model
        if not all(math.isfinite(c) for c in coeffs + centre):
            raise CalibrationError(f"{what}: distortion coefficients {list(coeffs)} are not all finite; the "
                                   "calibration is corrupt (re-export it from the device, or turn undistortion "
                                   "off: undistort=False)", setting="undistort")
        if any(abs(c) > 1e4 for c in coeffs) or any(abs(c) > 1.0 for c in centre):
            raise CalibrationError(f"{what}: distortion coefficients {list(coeffs)} (centre {list(centre)}) are "
                                   "absurd for a lens; check the calibration (or turn undistortion off: "
                                   "undistort=False)", setting="undistort")
        if self.model == "kannala_brandt" and any(centre):
            raise CalibrationError(f"{what}: the kannala_brandt model has no centre of distortion")
        mr = self.max_radius
        if mr is not None:
            mr = float(mr)
            if not math.isfinite(mr) or mr < 0:
                raise CalibrationError(f"{what}: metric radius {self.max_radius!r} must be a positive number")
            mr = mr if mr > 0 else None  # 0 = not stated (Azure colour cameras)
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "max_radius", mr)
        r = self.valid_radius
        if r < 0.2:
            raise CalibrationError(f"{what}: distortion coefficients {list(coeffs)} fold the image back "
                                   f"{math.degrees(math.atan(r)):.0f} degrees off axis; they are absurd for a "
                                   "lens (check their order and units, or turn undistortion off: "
                                   "undistort=False)", setting="undistort")

    # -- the model ---------------------------------------------------------------------
    @property
    def is_identity(self) -> bool:
        return not any(self.coeffs) and not any(self.centre)

    def as_dict(self) -> dict:
        """JSON form (``camera.json``'s ``"distortion"``), read back by :func:`lens_distortion`."""
        names = _FISHEYE_NAMES if self.model == "kannala_brandt" else _OPENCV_NAMES
        d = {"model": self.model, **dict(zip(names, self.coeffs))}
        if any(self.centre):
            d["codx"], d["cody"] = self.centre
        if self.max_radius is not None:
            d["max_radius"] = self.max_radius
        return d

    def opencv_coeffs(self) -> np.ndarray:
        """Coefficients for OpenCV: (8,) ``k1, k2, p1, p2, k3, k4, k5, k6`` for ``cv2.undistort*`` /
        ``cv2.projectPoints``, or (4,) for ``cv2.fisheye``. Exact for ``brown_conrady`` and
        ``kannala_brandt``; ``rational_6kt`` (tangential terms half of OpenCV's) and a nonzero centre
        of distortion have no OpenCV form (:class:`CalibrationError`)."""
        if self.model == "rational_6kt" and (self.coeffs[2] or self.coeffs[3]):
            raise CalibrationError("Azure's Rational6KT tangential terms have no OpenCV equivalent; use "
                                   "core.lens.undistort_map")
        if any(self.centre):
            raise CalibrationError("a centre of distortion (codx, cody) has no OpenCV equivalent")
        return np.array(self.coeffs, dtype=np.float64)

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted normalised coordinates of ideal ones (any equal shapes, float64)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if self.model == "kannala_brandt":
            k1, k2, k3, k4 = self.coeffs
            r = np.hypot(x, y)
            th = np.arctan(r)
            t2 = th * th
            thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(r > 1e-12, thd / np.where(r > 1e-12, r, 1.0), 1.0)
            return x * s, y * s
        k1, k2, p1, p2, k3, k4, k5, k6 = self.coeffs
        cx, cy = self.centre
        xp, yp = x - cx, y - cy
        r2 = xp * xp + yp * yp
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        g = num / np.where(den != 0, den, 1.0)  # as the Azure SDK: a zero denominator counts as 1
        m = 1.0 if self.model == "rational_6kt" else 2.0
        xy = xp * yp
        xd = xp * g + m * p1 * xy + p2 * (r2 + 2 * xp * xp) + cx
        yd = yp * g + p1 * (r2 + 2 * yp * yp) + m * p2 * xy + cy
        return xd, yd

    def _radial(self, r: np.ndarray) -> np.ndarray:
        """Distorted radius of ideal radius ``r`` on the x axis through the centre, tangential terms left out."""
        if self.model == "kannala_brandt":
            return self.distort(r, np.zeros_like(r))[0]
        k1, k2, _, _, k3, k4, k5, k6 = self.coeffs
        r2 = r * r
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        return r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / np.where(den != 0, den, 1.0)

    @functools.cached_property
    def _radial_table(self) -> tuple[np.ndarray, np.ndarray]:
        cap = min(self.max_radius or _MAX_RADIUS_CAP, _MAX_RADIUS_CAP)
        r = np.linspace(0.0, cap, 6001)
        rd = self._radial(r)
        step = np.diff(rd)
        bad = np.flatnonzero(~(step > 0))  # the first fold (or a non-finite value) ends the valid range
        end = int(bad[0]) if bad.size else len(r) - 1
        return r[: end + 1], rd[: end + 1]

    @property
    def valid_radius(self) -> float:
        """Ideal radius up to which the model holds (module notes)."""
        return float(self._radial_table[0][-1])

    def undistort(self, xd: np.ndarray, yd: np.ndarray, iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """Ideal normalised coordinates of distorted ones; NaN where no ray within
        :attr:`valid_radius` gives them. Radial inverse from a monotonic table, then Newton steps on
        the full model (finite-difference Jacobian): converges to ~1e-12 on every factory model."""
        xd = np.asarray(xd, dtype=np.float64)
        yd = np.asarray(yd, dtype=np.float64)
        r_tab, rd_tab = self._radial_table
        cx, cy = self.centre
        rd = np.hypot(xd - cx, yd - cy)
        r0 = np.interp(rd, rd_tab, r_tab)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(rd > 1e-12, r0 / np.where(rd > 1e-12, rd, 1.0), 1.0)
        x, y = cx + (xd - cx) * s, cy + (yd - cy) * s
        h = 1e-7
        for _ in range(iterations):
            fx, fy = self.distort(x, y)
            ex, ey = fx - xd, fy - yd
            ax, ay = self.distort(x + h, y)
            bx, by = self.distort(x, y + h)
            j11, j21 = (ax - fx) / h, (ay - fy) / h
            j12, j22 = (bx - fx) / h, (by - fy) / h
            det = j11 * j22 - j12 * j21
            det = np.where(np.abs(det) > 1e-12, det, 1e-12)
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (-j21 * ex + j11 * ey) / det
        fx, fy = self.distort(x, y)
        bad = (rd > rd_tab[-1] * (1 + 1e-9)) | (np.hypot(x - cx, y - cy) > r_tab[-1] * (1 + 1e-9)) \
            | ~(np.hypot(fx - xd, fy - yd) < 1e-6)
        return np.where(bad, np.nan, x), np.where(bad, np.nan, y)


# --------------------------------------------------------------------------------------------
# Factory calibration of a real Azure Kinect's depth camera (CALIBRATION_CameraLocationD0 of the
# calibration.json that k4arecorder attached to ../shared/data/sensors/azure_kinect/recording.mkv:
# ModelType CALIBRATION_LensDistortionModelBrownConrady, ModelParameters[4:14] = k1..k6, codx,
# cody, p2, p1, MetricRadius 1.74). One lens serves every depth mode (binning and crop leave
# normalised coordinates unchanged).
AZURE_KINECT_DEPTH_FACTORY = LensDistortion(
    "brown_conrady",
    (0.5479397773742676, -0.020971370860934258,  # k1, k2
     2.0557534298859537e-05, -7.210415787994862e-05,  # p1, p2
     -0.002652231603860855, 0.8896790742874146, 0.08613020926713943, -0.013910384848713875),  # k3..k6
    max_radius=1.739999771118164, source="Azure Kinect depth camera, factory calibration")

# Kinect v2 (Kinect for Xbox One) depth camera: the factory IR-camera parameters one device reports
# through libfreenect2 (Freenect2Device::getIrCameraParams: fx = fy = 365.456 px, cx 254.878,
# cy 205.395 at 512x424; k1 0.0905474, k2 -0.26819, k3 0.0950862, p1 = p2 = 0), as reproduced in
# CodingTrain/website-archive Processing/12_kinect/sketch_12_3_PointCloud2/CameraParams.pde.
KINECT_V2_DEPTH_FACTORY = LensDistortion(
    "brown_conrady", (0.0905474, -0.26819, 0.0, 0.0, 0.0950862, 0.0, 0.0, 0.0),
    source="Kinect v2 depth camera, factory parameters of one device (libfreenect2)")

#: named lens models for the simulator (``SimulationConfig.lens``, ``depth-mocap simulate --lens``)
LENS_PRESETS: dict[str, LensDistortion] = {"azure_kinect": AZURE_KINECT_DEPTH_FACTORY,
                                           "kinect_v2": KINECT_V2_DEPTH_FACTORY}


def lens_preset(name: str) -> LensDistortion:
    try:
        return LENS_PRESETS[str(name).lower()]
    except KeyError:
        raise CalibrationError(f"unknown lens preset {name!r}; choose one of: {', '.join(LENS_PRESETS)}") from None


# --------------------------------------------------------------------------------------------
# the distortion dicts of the readers
_AZURE_MODELS = {"brownconrady": "brown_conrady", "rational6kt": "rational_6kt"}
_ROS_MODELS = {"plumb_bob": "brown_conrady", "rational_polynomial": "brown_conrady", "brown conrady": "brown_conrady",
               "brown_conrady": "brown_conrady", "equidistant": "kannala_brandt", "kannala brandt4": "kannala_brandt",
               "kannala_brandt": "kannala_brandt", "fisheye": "kannala_brandt"}
_NO_MODEL = {"", "none", "unknown"}


def _numbers(values, where: str) -> list[float]:
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: distortion coefficients {values!r} are not numbers") from None
    if not all(math.isfinite(v) for v in out):
        raise CalibrationError(f"{where}: distortion coefficients {out} are not all finite (NaN or inf); the "
                               "calibration is corrupt (re-export it, or track with undistortion off: "
                               "undistort=False)", setting="undistort")
    return out


def lens_distortion(distortion: dict | LensDistortion | None, where: str = "clip") -> LensDistortion | None:
    """The :class:`LensDistortion` of a clip's ``distortion`` dict, or None when it has none (no dict,
    model "none", or every coefficient zero).

    Understands the readers' dicts: Azure Kinect MKV (:func:`core.clip.mkv.azure_depth_intrinsics`:
    model ``BrownConrady`` / ``Rational6KT``, k1..k6, p1, p2, codx, cody, metric_radius), ROS
    CameraInfo (``{"model": distortion_model, "D": [...]}``: plumb_bob / rational_polynomial in
    OpenCV order, equidistant k1..k4, RealSense's ``Brown Conrady`` / ``Kannala Brandt4``) and
    :meth:`LensDistortion.as_dict`. Raises :class:`UnsupportedDistortionError` (naming the model)
    for another model with nonzero coefficients, :class:`CalibrationError` for NaN or absurd ones.
    """
    if distortion is None or isinstance(distortion, LensDistortion):
        return None if distortion is not None and distortion.is_identity else distortion
    if not isinstance(distortion, dict):
        raise CalibrationError(f"{where}: distortion must be a dict of coefficients, got {type(distortion).__name__}")
    raw_model = str(distortion.get("model", ""))
    key = raw_model.strip().lower()
    if "D" in distortion:  # ROS CameraInfo
        d = _numbers(np.asarray(distortion["D"], dtype=object).ravel(), where)
        if not any(d) or key in _NO_MODEL:
            if any(d):
                raise UnsupportedDistortionError(
                    f"{where}: distortion model {raw_model!r} is not stated but D = {d} is not zero", raw_model)
            return None
        model = _ROS_MODELS.get(key)
        if model is None:
            raise UnsupportedDistortionError(
                f"{where}: distortion model {raw_model!r} is not supported (supported: plumb_bob, "
                "rational_polynomial, equidistant, RealSense 'Brown Conrady' / 'Kannala Brandt4')", raw_model)
        n = LENS_MODELS[model]
        if len(d) > n and any(d[n:]):
            raise CalibrationError(f"{where}: {raw_model} takes at most {n} coefficients, D has {len(d)}: {d}")
        coeffs = (d + [0.0] * n)[:n]
        return LensDistortion(model, coeffs, source=f"{where} ({raw_model})")
    names_present = [k for k in _OPENCV_NAMES if k in distortion]
    azure = key.replace("calibration_lensdistortionmodel", "")
    if azure in _AZURE_MODELS or "metric_radius" in distortion:
        model = _AZURE_MODELS.get(azure)
        coeffs = _numbers([distortion.get(k, 0.0) for k in _OPENCV_NAMES], where)
        centre = _numbers([distortion.get("codx", 0.0), distortion.get("cody", 0.0)], where)
        radius = _numbers([distortion.get("metric_radius", 0.0)], where)[0]
        if model is None:
            if not any(coeffs) and not any(centre):
                return None
            raise UnsupportedDistortionError(
                f"{where}: Azure Kinect lens model {raw_model!r} is not supported (supported: BrownConrady, "
                "Rational6KT, the two the Azure Kinect SDK implements)", raw_model)
        lens = LensDistortion(model, coeffs, tuple(centre), radius, source=f"{where} (Azure {raw_model})")
        return None if lens.is_identity else lens
    if key in LENS_MODELS:  # our own camera.json form
        names = _FISHEYE_NAMES if key == "kannala_brandt" else _OPENCV_NAMES
        coeffs = _numbers([distortion.get(k, 0.0) for k in names], where)
        centre = _numbers([distortion.get("codx", 0.0), distortion.get("cody", 0.0)], where)
        mr = distortion.get("max_radius")
        lens = LensDistortion(key, coeffs, tuple(centre), None if mr is None else _numbers([mr], where)[0],
                              source=f"{where} ({key})")
        return None if lens.is_identity else lens
    if key in _NO_MODEL and not any(_numbers([distortion[k] for k in names_present], where)):
        return None
    raise UnsupportedDistortionError(
        f"{where}: distortion model {raw_model!r} is not supported (supported: {', '.join(LENS_MODELS)}, "
        "ROS plumb_bob / rational_polynomial / equidistant, Azure BrownConrady / Rational6KT)", raw_model)


# --------------------------------------------------------------------------------------------
def _through(uv: np.ndarray, intr: Intrinsics, fn) -> np.ndarray:
    """(..., 2) pixels ``uv`` of camera ``intr`` taken through ``fn`` in normalised coordinates."""
    x, y = fn((uv[..., 0] - intr.cx) / intr.fx, (uv[..., 1] - intr.cy) / intr.fy)
    return np.stack((x * intr.fx + intr.cx, y * intr.fy + intr.cy), axis=-1)


def distort_pixels(uv: np.ndarray, intr: Intrinsics, lens: LensDistortion | None) -> np.ndarray:
    """(..., 2) distorted pixels of ideal pinhole pixels ``uv`` of the same camera ``intr``."""
    uv = np.asarray(uv, dtype=np.float64)
    return uv.copy() if lens is None else _through(uv, intr, lens.distort)


def undistort_pixels(uv: np.ndarray, intr: Intrinsics, lens: LensDistortion | None) -> np.ndarray:
    """(..., 2) ideal pinhole pixels of distorted pixels ``uv`` (NaN where outside the lens's validity)."""
    uv = np.asarray(uv, dtype=np.float64)
    return uv.copy() if lens is None else _through(uv, intr, lens.undistort)


def _axis_extent(intr: Intrinsics, lens: LensDistortion, du: float, dv: float) -> float:
    """Largest ideal normalised coordinate (along the direction du, dv = +-1, 0) of a valid pixel
    on the image's centre line from the principal point to the border."""
    if du:
        end = (intr.width - 0.5 - intr.cx) if du > 0 else (intr.cx + 0.5)
    else:
        end = (intr.height - 0.5 - intr.cy) if dv > 0 else (intr.cy + 0.5)
    t = np.linspace(0.0, max(end, 1.0), 4001)
    u = np.clip(intr.cx + du * t, -0.5, intr.width - 0.5)
    v = np.clip(intr.cy + dv * t, -0.5, intr.height - 0.5)
    x, y = lens.undistort((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy)
    c = x * du if du else y * dv
    c = c[np.isfinite(c)]
    return float(c.max()) if c.size else 0.0


@functools.lru_cache(maxsize=32)
def ideal_intrinsics(intr: Intrinsics, lens: LensDistortion) -> Intrinsics:
    """The pinhole camera a distorted image is undistorted into (module notes): the same focal
    lengths, the image grown (or shrunk) to span the sensor's valid field along its horizontal and
    vertical centre lines, with the principal point where that puts it."""
    xl, xr = _axis_extent(intr, lens, -1, 0), _axis_extent(intr, lens, 1, 0)
    yt, yb = _axis_extent(intr, lens, 0, -1), _axis_extent(intr, lens, 0, 1)
    if min(xl, xr, yt, yb) <= 0:
        raise CalibrationError(f"{lens.source or lens.model}: no valid pixel on the image's centre lines; the "
                               "distortion does not match this camera")
    w = max(1, int(math.floor((xl + xr) * intr.fx)))
    h = max(1, int(math.floor((yt + yb) * intr.fy)))
    return Intrinsics(w, h, intr.fx, intr.fy, xl * intr.fx - 0.5, yt * intr.fy - 0.5)


@dataclass(frozen=True, eq=False)
class UndistortMap:
    """The table undistorting frames of ``source`` (distorted camera) into ``ideal`` (pinhole).

    map1 / map2: ``cv2.convertMaps`` fixed-point form (nearest pixel: map2 is None) of, for each
    ideal pixel, the distorted pixel it takes its value from; valid: (H, W) bool, ideal pixels that have one;
    max_shift_px: the largest distance between an ideal pixel and its source pixel (in source
    pixels, ideal pixel expressed in the source camera's own pinhole), a measure of the distortion.
    """

    source: Intrinsics
    ideal: Intrinsics
    lens: LensDistortion
    map1: np.ndarray
    map2: np.ndarray | None
    valid: np.ndarray
    max_shift_px: float

    def apply(self, depth_m: np.ndarray) -> np.ndarray:
        """(H, W) float32 depth of the ideal camera from a distorted frame (same units, 0 = none)."""
        d = np.ascontiguousarray(depth_m, dtype=np.float32)
        if d.shape != (self.source.height, self.source.width):
            raise CalibrationError(f"frame is {d.shape[1]}x{d.shape[0]} but the undistortion map is for "
                                   f"{self.source.width}x{self.source.height}")
        return cv2.remap(d, self.map1, self.map2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def summary(self) -> str:
        i = self.ideal
        return (f"{self.lens.source or self.lens.model}: undistorted into a {i.width}x{i.height} pinhole "
                f"(fx {i.fx:.1f} px), {100 * self.valid.mean():.1f} % of its pixels seen, corrections up to "
                f"{self.max_shift_px:.0f} px")


@functools.lru_cache(maxsize=8)
def undistort_map(intr: Intrinsics, lens: LensDistortion, ideal: Intrinsics | None = None) -> UndistortMap:
    """The cached :class:`UndistortMap` of camera ``intr`` with ``lens`` into ``ideal`` (default
    :func:`ideal_intrinsics`); computed once per (camera, lens)."""
    out = ideal_intrinsics(intr, lens) if ideal is None else ideal
    u, v = np.meshgrid(np.arange(out.width, dtype=np.float64), np.arange(out.height, dtype=np.float64))
    x, y = (u - out.cx) / out.fx, (v - out.cy) / out.fy
    cx, cy = lens.centre
    ok = np.hypot(x - cx, y - cy) <= lens.valid_radius
    xd, yd = lens.distort(x, y)
    su, sv = xd * intr.fx + intr.cx, yd * intr.fy + intr.cy
    ok &= (su > -0.5) & (su < intr.width - 0.5) & (sv > -0.5) & (sv < intr.height - 0.5)
    mx = np.where(ok, su, -10.0).astype(np.float32)
    my = np.where(ok, sv, -10.0).astype(np.float32)
    map1, map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2, nninterpolation=True)
    pu, pv = x * intr.fx + intr.cx, y * intr.fy + intr.cy  # the ideal pixel in the source's own pinhole
    shift = np.hypot(su - pu, sv - pv)[ok]
    for a in (map1, ok):
        a.setflags(write=False)
    return UndistortMap(intr, out, lens, map1, map2, ok, float(shift.max()) if shift.size else 0.0)


def warn_unsupported(exc: UnsupportedDistortionError) -> None:
    """The one warning of an unknown distortion model (the run goes on with the pinhole model)."""
    warnings.warn(f"{exc}; tracking without undistortion (pinhole model)", DistortionWarning, stacklevel=3)
