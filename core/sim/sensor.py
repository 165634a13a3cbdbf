"""Depth-sensor error model: noise, quantisation, flying pixels, dropouts and range limits.

:meth:`SensorModel.apply` turns an exact rendered depth image (float32 metres along the
optical axis, 0 = nothing hit) into what the sensor would report, in this order:

1. discontinuities: a pixel is on an *edge* when a 3x3 neighbour is invalid, or when its 3x3
   neighbourhood crosses a surface boundary with a depth step over ``edge_jump_m``
   (:meth:`SensorModel.edges`);
2. flying pixels: with probability ``flying_pixel_rate`` an edge pixel between two valid
   surfaces takes a mixed depth ``z_near + a (z_far - z_near)``, ``a ~ U(0.1, 0.9)``, where
   z_near / z_far are the 3x3 minimum / maximum (a time-of-flight pixel integrating both
   returns);
3. edge dropouts: with probability ``edge_dropout_rate`` an edge pixel reports nothing
   (structured-light shadows, low-amplitude ToF pixels);
4. Gaussian noise (:func:`standard_normal_f32`) of standard deviation :meth:`sigma_m` ``= sigma_const_m + sigma_linear * z +
   sigma_quadratic_per_m * z^2``;
5. quantisation: structured light rounds the disparity ``f b / z`` to ``disparity_step_px``;
   every sensor then rounds to ``depth_unit_m``;
6. random dropouts (``Binomial(n_valid, dropout_rate)`` pixels drawn uniformly with replacement,
   so very nearly each valid pixel with probability ``dropout_rate``);
7. range: depths outside ``[min_range_m, max_range_m]`` become 0.

Randomness comes only from the ``numpy.random.Generator`` passed in, so a seed reproduces
every frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import cv2
import numpy as np

from ..errors import ConfigError

__all__ = ["SensorModel", "SENSOR_PRESETS", "sensor_preset", "frame_rng", "standard_normal_f32"]

_KINDS = ("tof", "structured_light")
_K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class SensorModel:
    """Error model of one depth camera (see the module notes for the order of effects).

    kind: ``"tof"`` (time of flight) or ``"structured_light"``.
    sigma_const_m, sigma_linear (per metre of depth, unitless), sigma_quadratic_per_m (1/m):
    Gaussian noise std ``sigma(z) = c + l z + q z^2`` metres.
    depth_unit_m: output step (0 = continuous). Structured light only: disparity_focal_px and
    baseline_m (native sensor, independent of the rendered resolution), disparity_step_px.
    min_range_m / max_range_m: measured interval. dropout_rate: i.i.d. missing pixels;
    edge_dropout_rate / flying_pixel_rate: probabilities per edge pixel; edge_jump_m: depth
    step that counts as a discontinuity.
    """

    name: str = "generic_tof"
    kind: str = "tof"
    sigma_const_m: float = 0.0015
    sigma_linear: float = 0.0015
    sigma_quadratic_per_m: float = 0.0
    depth_unit_m: float = 0.001
    disparity_focal_px: float = 580.0
    baseline_m: float = 0.075
    disparity_step_px: float = 0.125
    min_range_m: float = 0.5
    max_range_m: float = 4.5
    dropout_rate: float = 0.001
    edge_dropout_rate: float = 0.1
    flying_pixel_rate: float = 0.3
    edge_jump_m: float = 0.05

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ConfigError(f"sensor kind {self.kind!r} is unknown; choose one of: {', '.join(_KINDS)}")
        for f in fields(self):
            if f.name in ("name", "kind"):
                continue
            v = getattr(self, f.name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"sensor {f.name} must be a number, got {v!r}") from None
            if isinstance(v, bool) or not math.isfinite(fv) or fv < 0:
                raise ConfigError(f"sensor {f.name} must be a finite non-negative number, got {v!r}")
            object.__setattr__(self, f.name, fv)
        for name in ("dropout_rate", "edge_dropout_rate", "flying_pixel_rate"):
            if getattr(self, name) > 1:
                raise ConfigError(f"sensor {name} is a probability (0-1), got {getattr(self, name):g}")
        if not 0 <= self.min_range_m < self.max_range_m <= 100:
            raise ConfigError(
                f"sensor range {self.min_range_m:g}-{self.max_range_m:g} m is invalid; need 0 <= min < max <= 100 m"
            )
        if self.sigma_const_m > 0.5 or self.sigma_linear > 0.2 or self.sigma_quadratic_per_m > 0.1:
            raise ConfigError("sensor noise coefficients are absurd (over 0.5 m, 20 % or 0.1 z^2); check the units")
        if self.depth_unit_m > 0.1:
            raise ConfigError(f"sensor depth_unit_m = {self.depth_unit_m:g} m is absurd; use e.g. 0.001")
        if self.kind == "structured_light" and (self.disparity_focal_px <= 0 or self.baseline_m <= 0
                                                or self.disparity_step_px <= 0):
            raise ConfigError("a structured-light sensor needs positive disparity_focal_px, baseline_m, disparity_step_px")

    # -- the model ------------------------------------------------------------------------
    def sigma_m(self, z_m):
        """Gaussian noise standard deviation (metres) at depth ``z_m`` (scalar or array)."""
        z = np.asarray(z_m, dtype=np.float64) if not isinstance(z_m, np.ndarray) else z_m
        return self.sigma_const_m + z * (self.sigma_linear + z * self.sigma_quadratic_per_m)

    def quantisation_step_m(self, z_m):
        """Depth step (metres) of the output at depth ``z_m``: the disparity step for structured
        light (``step_px z^2 / (f b)``, to first order) or ``depth_unit_m``, whichever is larger."""
        z = np.asarray(z_m, dtype=np.float64)
        step = np.full_like(z, self.depth_unit_m)
        if self.kind == "structured_light":
            step = np.maximum(step, self.disparity_step_px * z * z / (self.disparity_focal_px * self.baseline_m))
        return step

    def expected_error_std_m(self, z_m):
        """Standard deviation of (noisy - exact) on a flat surface at ``z_m``, edges and dropouts
        aside: ``sqrt(sigma^2 + step^2 / 12)`` (Gaussian noise plus uniform rounding error)."""
        return np.sqrt(np.square(self.sigma_m(z_m)) + np.square(self.quantisation_step_m(z_m)) / 12.0)

    def replace(self, **changes) -> "SensorModel":
        return replace(self, **changes)

    def noiseless(self) -> "SensorModel":
        """The same sensor without noise, quantisation, flying pixels or dropouts (range kept)."""
        return replace(self, sigma_const_m=0.0, sigma_linear=0.0, sigma_quadratic_per_m=0.0, depth_unit_m=0.0,
                       kind="tof", dropout_rate=0.0, edge_dropout_rate=0.0, flying_pixel_rate=0.0)

    def edges(self, depth_m: np.ndarray, label: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Discontinuity analysis of an exact depth image (H, W) float32.

        Returns ``(edge, jump, z_near, z_far)``: z_near / z_far = 3x3 minimum / maximum of the
        valid depths; jump (H, W) bool = valid pixel at a depth discontinuity: its 3x3 neighbourhood
        spans more than ``edge_jump_m`` *and* crosses a surface boundary (the ``label`` image
        changes within it, when given; otherwise a second difference of depth along a row or column
        exceeds ``edge_jump_m`` next to it, so a steep but smooth surface such as a floor seen at a
        grazing angle is no edge); edge = jump or a valid pixel next to an invalid one.
        """
        z = np.asarray(depth_m, dtype=np.float32)
        valid = z > 0
        z_far = cv2.dilate(z, _K3, borderType=cv2.BORDER_REPLICATE)
        z_near = cv2.erode(np.where(valid, z, np.float32(np.inf)), _K3, borderType=cv2.BORDER_REPLICATE)
        near_invalid = cv2.dilate((~valid).view(np.uint8), _K3, borderType=cv2.BORDER_REPLICATE).view(bool)
        jump = (z_far - z_near) > self.edge_jump_m
        jump &= valid
        if label is not None:
            lab = np.asarray(label)
            if lab.shape != z.shape:
                raise ConfigError(f"label image {lab.shape} does not match the depth image {z.shape}")
            lab16 = lab.astype(np.int16)
            boundary = cv2.dilate(lab16, _K3, borderType=cv2.BORDER_REPLICATE) != \
                cv2.erode(lab16, _K3, borderType=cv2.BORDER_REPLICATE)
        else:
            step = np.zeros(z.shape, dtype=np.uint8)
            d2v = np.abs(z[2:, :] - 2 * z[1:-1, :] + z[:-2, :]) > self.edge_jump_m
            d2v &= valid[2:, :] & valid[1:-1, :] & valid[:-2, :]
            d2u = np.abs(z[:, 2:] - 2 * z[:, 1:-1] + z[:, :-2]) > self.edge_jump_m
            d2u &= valid[:, 2:] & valid[:, 1:-1] & valid[:, :-2]
            step[1:-1, :] |= d2v
            step[:, 1:-1] |= d2u
            boundary = cv2.dilate(step, _K3, borderType=cv2.BORDER_REPLICATE).view(bool)
        jump &= boundary
        edge = jump | (near_invalid & valid)
        return edge, jump, z_near, z_far

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator, label: np.ndarray | None = None) -> np.ndarray:
        """Sensor reading (H, W) float32 metres (0 = no measurement) of the exact ``depth_m``.

        ``label``: the renderer's label image (H, W), which tells surface boundaries from steep
        surfaces exactly (see :meth:`edges`); without it they are told from depth alone.
        """
        if not isinstance(rng, np.random.Generator):
            raise ConfigError("SensorModel.apply needs a numpy.random.Generator (e.g. frame_rng(seed, i))")
        z = np.array(depth_m, dtype=np.float32, copy=True)
        if z.ndim != 2:
            raise ConfigError(f"a depth image must be 2-D, got shape {z.shape}")
        valid = z > 0
        if self.flying_pixel_rate > 0 or self.edge_dropout_rate > 0:
            edge, jump, z_near, z_far = self.edges(z, label)
            if self.flying_pixel_rate > 0:
                idx = np.flatnonzero(jump)
                pick = idx[rng.random(idx.size) < self.flying_pixel_rate]
                a = rng.uniform(0.1, 0.9, pick.size).astype(np.float32)
                zn, zf = z_near.ravel()[pick], z_far.ravel()[pick]
                z.ravel()[pick] = zn + a * (zf - zn)
            if self.edge_dropout_rate > 0:
                idx = np.flatnonzero(edge)
                z.ravel()[idx[rng.random(idx.size) < self.edge_dropout_rate]] = 0.0
                valid = z > 0
        # the remaining effects act on the valid pixels only, as a compact vector
        idx = np.flatnonzero(valid)
        v = z.ravel()[idx]
        if self.sigma_const_m > 0 or self.sigma_linear > 0 or self.sigma_quadratic_per_m > 0:
            v += self.sigma_m(v).astype(np.float32, copy=False) * standard_normal_f32(rng, v.size)
        if self.kind == "structured_light":
            fb = np.float32(self.disparity_focal_px * self.baseline_m)
            step = np.float32(self.disparity_step_px)
            with np.errstate(divide="ignore", invalid="ignore"):
                disp = np.rint(fb / (v * step))
                disp *= step
                v = np.where(disp > 0, fb / disp, np.float32(0.0)).astype(np.float32, copy=False)
        if self.depth_unit_m > 0:
            unit = np.float32(self.depth_unit_m)
            v = np.rint(v * (np.float32(1.0) / unit))
            v *= unit
        if self.dropout_rate > 0 and v.size:
            k = int(rng.binomial(v.size, self.dropout_rate))
            v[rng.integers(0, v.size, k)] = 0.0
        v[(v < self.min_range_m) | (v > self.max_range_m)] = 0.0
        out = np.zeros_like(z)
        out.ravel()[idx] = v
        return out


#: Presets per camera of :data:`core.camera.CAMERA_PRESETS`.
#: - sr3000: CSEM SwissRanger SR3000 (20 MHz ToF, 7.5 m unambiguous range; the thesis's sensor,
#:   "an accuracy of higher than 1cm within the distance measurement range of 7 meters", Ch. 1):
#:   1 cm at 2 m, growing as the returned amplitude falls with distance (1.45 cm at 3 m);
#:   many flying pixels at silhouettes.
#: - kinect_v1: structured light; sigma = 1.425e-3 z^2 m (Khoshelham & Elberink 2012, Sensors
#:   12(2):1437) and disparity quantised to 1/8 px with f = 580 px, b = 7.5 cm (~1.1 cm steps at
#:   2 m); shadows drop many edge pixels, few flying pixels; 0.5-8 m as OpenNI / libfreenect
#:   report it (Microsoft's SDK cuts at 4 m).
#: - kinect_v2 / azure_nfov: ToF, ~1-1.5 mm + 0.1-0.15 % of z, flying pixels, 1 mm output.
SENSOR_PRESETS: dict[str, SensorModel] = {
    "sr3000": SensorModel(
        name="sr3000", kind="tof", sigma_const_m=0.004, sigma_linear=0.002, sigma_quadratic_per_m=0.0005,
        depth_unit_m=0.001, min_range_m=0.3, max_range_m=7.5, dropout_rate=0.001, edge_dropout_rate=0.05,
        flying_pixel_rate=0.6, edge_jump_m=0.05),
    "kinect_v1": SensorModel(
        name="kinect_v1", kind="structured_light", sigma_const_m=0.0, sigma_linear=0.0,
        sigma_quadratic_per_m=1.425e-3, depth_unit_m=0.001, disparity_focal_px=580.0, baseline_m=0.075,
        disparity_step_px=0.125, min_range_m=0.5, max_range_m=8.0, dropout_rate=0.002,
        edge_dropout_rate=0.35, flying_pixel_rate=0.05, edge_jump_m=0.05),
    "kinect_v2": SensorModel(
        name="kinect_v2", kind="tof", sigma_const_m=0.0015, sigma_linear=0.0015, depth_unit_m=0.001,
        min_range_m=0.5, max_range_m=4.5, dropout_rate=0.001, edge_dropout_rate=0.1, flying_pixel_rate=0.4,
        edge_jump_m=0.05),
    "azure_nfov": SensorModel(
        name="azure_nfov", kind="tof", sigma_const_m=0.001, sigma_linear=0.001, depth_unit_m=0.001,
        min_range_m=0.5, max_range_m=3.86, dropout_rate=0.001, edge_dropout_rate=0.2, flying_pixel_rate=0.2,
        edge_jump_m=0.05),
    # WFOV 2x2 binned: the NFOV noise, Microsoft's operating range 0.25-2.88 m
    "azure_wfov": SensorModel(
        name="azure_wfov", kind="tof", sigma_const_m=0.001, sigma_linear=0.001, depth_unit_m=0.001,
        min_range_m=0.25, max_range_m=2.88, dropout_rate=0.001, edge_dropout_rate=0.2, flying_pixel_rate=0.2,
        edge_jump_m=0.05),
}


def sensor_preset(name: str) -> SensorModel:
    """Sensor model of a camera preset name; the error lists the valid names."""
    try:
        return SENSOR_PRESETS[str(name).lower()]
    except KeyError:
        raise ConfigError(f"unknown sensor preset {name!r}; choose one of: {', '.join(sorted(SENSOR_PRESETS))}") from None


_NORMAL_TABLE: np.ndarray | None = None


def standard_normal_f32(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) float32 standard normal draws by inverse-CDF lookup in a 65536-entry table.

    Three times faster than ``Generator.standard_normal`` (this runs once per pixel per frame);
    the distribution is exact to the table's resolution and truncated at +-4.3 sigma.
    """
    global _NORMAL_TABLE
    if _NORMAL_TABLE is None:
        from scipy.special import ndtri

        _NORMAL_TABLE = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
        _NORMAL_TABLE.setflags(write=False)
    return np.take(_NORMAL_TABLE, rng.integers(0, 65536, n, dtype=np.uint16))


def frame_rng(seed: int, frame_index: int, stream: int = 0) -> np.random.Generator:
    """Independent generator for one frame: the same (seed, frame, stream) always gives the same draws."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(frame_index), int(stream)]))
