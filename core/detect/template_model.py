"""Head-neck-trunk (HNT) deformable template (thesis Sec. 3.2.3, Fig. 3.2, Eq. 3.10-3.14).

The template is a head circle ``H = {x_H0, y_H0, r_0}``, a neck trapezoid ``N`` rigidly on top of
a torso box ``T = {x_T, y_T, w_T, h_T, alpha}`` (``(x_T, y_T)`` = midpoint of the top edge,
``alpha`` = inclination from upright) and a waist trapezoid ``W`` hinged at the midpoint of the
torso's bottom edge with rotation ``beta``. Here the head centre is parameterised by its distance
``c`` from the neck top and a tilt ``phi``; the relative neck and waist sizes follow the body
calibration (anthropometry, Sec. 3.2.3 [92]).

A configuration ``L`` is scored by the posterior of Eq. 3.11: the image likelihood Eq. 3.12 with
``P(I|H) = exp(-l1 N10H - l2 N01H)``, ``P(I|N) = exp(-l3 N10N - l4 N01N)``,
``P(I|T) = exp(-l5 N10T)``, ``P(I|W) = exp(-l6 N10W - l7 N01W)`` (``N10`` background pixels inside a
part, ``N01`` foreground pixels in its buffer region; counted on sample points and expressed as a
fraction of each part's area so the weights do not depend on resolution), times the Gaussian priors
of Eq. 3.13 on ``r_0``, ``w_T``, ``h_T`` and ``c``. It is accepted when the log posterior exceeds
``DetectConfig.template_accept_logp`` (Eq. 3.14).

The search over configurations is :mod:`.template_search`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .accel import compiled
from .body import BodyCalibration

__all__ = ["HNTTemplate", "PARAM_NAMES", "score_params"]

#: template parameter vector (grid pixels / radians)
PARAM_NAMES = ("x_T", "y_T", "alpha", "w_T", "h_T", "phi", "c", "r_0", "beta", "h_N")
_X, _Y, _AL, _WT, _HT, _PHI, _C, _R0, _BE, _HN = range(10)
_NP = len(PARAM_NAMES)

# Eq. 3.12 weights lambda_1..7 (per unit fraction of each part's area)
_LAMBDA = np.array([6.0, 6.0, 3.0, 3.0, 8.0, 4.0, 1.5])


def _grid01(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    sx, sy = np.meshgrid((np.arange(nx) + 0.5) / nx, (np.arange(ny) + 0.5) / ny)
    return sx.ravel(), sy.ravel()


_TS, _TT = _grid01(5, 6)          # torso box (inset: the trunk's outline is rounded)
_TS = 0.5 + 0.84 * (_TS - 0.5)
_NS, _NT = _grid01(3, 4)          # neck trapezoid
_WS, _WT_ = _grid01(4, 3)         # waist trapezoid
_BS, _BT = _grid01(2, 3)          # side buffers
_HR = np.r_[0.0, np.repeat([0.45, 0.85], 8)]
_HA = np.r_[0.0, np.tile(np.arange(8) * (2 * np.pi / 8), 1), np.arange(8) * (2 * np.pi / 8) + np.pi / 8]
_HBA = np.linspace(-1.1, 1.1, 7)  # head buffer: angles about the head axis
_HBR = np.array([1.35, 1.7])
# sample counts per part in score_params' concatenated order: torso, neck, neck buffer (x2),
# head, head buffer, waist, waist buffer (x2)
_COUNTS = np.array([_TS.size, _NS.size, _BS.size, _BS.size, _HR.size, _HBA.size * _HBR.size, _WS.size,
                    _BS.size, _BS.size], dtype=np.float64)
_SPLITS = np.r_[0, np.cumsum(_COUNTS)[:-1]].astype(np.intp)


def _cached_vector(fn):
    """A derived (2,) vector of an :class:`HNTTemplate`, computed once (the template is immutable)
    and returned read-only."""
    def get(self):
        v = fn(self)
        v.setflags(write=False)
        return v

    get.__name__, get.__doc__ = fn.__name__, fn.__doc__
    return cached_property(get)


@dataclass(frozen=True, eq=False)
class HNTTemplate:
    """A fitted HNT configuration in grid-crop pixel coordinates (see module notes).

    params: (10,) in :data:`PARAM_NAMES` order; logp: log posterior (Eq. 3.11); accepted: Eq. 3.14;
    axis: (2,) unit torso axis pointing up (waist -> neck); side: (2,) unit vector to the image
    right of the axis; px_per_m: grid pixels per metre used; points (2,) each: head centre,
    neck_top, shoulder_mid (top edge midpoint), waist (bottom-edge midpoint = waist key-point),
    left/right shoulder and hip joints (the subject's left is on the image right when facing the
    camera: ``facing`` = +1, else -1).
    """

    params: np.ndarray
    logp: float
    accepted: bool
    px_per_m: float
    calib: BodyCalibration
    facing: int = 1
    fore: float = 1.0

    @_cached_vector
    def axis(self) -> np.ndarray:
        a = self.params[_AL]
        return np.array([math.sin(a), -math.cos(a)])

    @_cached_vector
    def side(self) -> np.ndarray:
        ax = self.axis
        return np.array([-ax[1], ax[0]])

    @_cached_vector
    def shoulder_mid(self) -> np.ndarray:
        return self.params[[_X, _Y]].astype(np.float64)

    @_cached_vector
    def neck_top(self) -> np.ndarray:
        return self.shoulder_mid + self.axis * self._neck_h()

    @_cached_vector
    def head_centre(self) -> np.ndarray:
        return self.neck_top + _rot(self.axis, self.params[_PHI]) * self.params[_C]

    @property
    def head_radius(self) -> float:
        return float(self.params[_R0])

    @_cached_vector
    def waist(self) -> np.ndarray:
        return self.shoulder_mid - self.axis * self.params[_HT]

    @_cached_vector
    def waist_joint(self) -> np.ndarray:
        """The waist key-point (pelvis centre): the calibrated trunk length below the shoulder line
        (foreshortened by the trunk's lean); steadier than the fitted box height."""
        return self.shoulder_mid - self.axis * (self.calib.torso_height_m * self.px_per_m * self.fore)

    @_cached_vector
    def waist_axis(self) -> np.ndarray:
        return _rot(self.axis, self.params[_BE])

    def _neck_h(self) -> float:
        return float(self.params[_HN])

    def shoulders(self, yaw_cos: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) shoulder joints in the image (2,) each (calibrated width and drop; the width
        foreshortened by ``yaw_cos``, the cosine of the trunk's turn away from the camera)."""
        s = self.px_per_m
        base = self.shoulder_mid - self.axis * (self.calib.shoulder_drop_m * s)
        half = 0.5 * self.calib.shoulder_width_m * s * yaw_cos
        return base + self.facing * self.side * half, base - self.facing * self.side * half

    def hips(self) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) hip joints in the image (2,) each."""
        s = self.px_per_m
        aw = self.waist_axis
        sw = np.array([-aw[1], aw[0]])
        base = self.waist_joint - aw * (self.calib.waist_to_hip_m * s * self.fore)
        half = 0.5 * self.calib.hip_width_m * s
        return base + self.facing * sw * half, base - self.facing * sw * half

    def _outline(self) -> tuple:
        """Corner points of torso, neck and waist as tuples of (u, v) Python floats, and the head
        (cx, cy, r): the arithmetic of the (2,) vector expressions done per coordinate (same values)."""
        p = self.params
        a0, a1 = self.axis.tolist()
        b0, b1 = self.side.tolist()
        T0, T1 = self.shoulder_mid.tolist()
        wT, hT = float(p[_WT]), float(p[_HT])
        # T -/+ b wT / 2, then - a hT
        dl0, dl1 = b0 * wT / 2, b1 * wT / 2
        ah0, ah1 = a0 * hT, a1 * hT
        torso = ((T0 - dl0, T1 - dl1), (T0 + dl0, T1 + dl1), (T0 + dl0 - ah0, T1 + dl1 - ah1),
                 (T0 - dl0 - ah0, T1 - dl1 - ah1))
        nh = self._neck_h()
        wn1, wn2 = _neck_widths(wT, self.calib)
        n20, n21 = b0 * wn2 / 2, b1 * wn2 / 2
        n10, n11 = b0 * wn1 / 2, b1 * wn1 / 2
        an0, an1 = a0 * nh, a1 * nh
        neck = ((T0 - n20, T1 - n21), (T0 + n20, T1 + n21), (T0 + n10 + an0, T1 + n11 + an1),
                (T0 - n10 + an0, T1 - n11 + an1))
        W0, W1 = self.waist.tolist()
        aw0, aw1 = self.waist_axis.tolist()
        bw0, bw1 = -aw1, aw0
        ww1, ww2, hw = _waist_dims(wT, self.calib, self.px_per_m, self.fore)
        w10, w11 = bw0 * ww1 / 2, bw1 * ww1 / 2
        w20, w21 = bw0 * ww2 / 2, bw1 * ww2 / 2
        ahw0, ahw1 = aw0 * hw, aw1 * hw
        waist = ((W0 - w10, W1 - w11), (W0 + w10, W1 + w11), (W0 + w20 - ahw0, W1 + w21 - ahw1),
                 (W0 - w20 - ahw0, W1 - w21 - ahw1))
        hc0, hc1 = self.head_centre.tolist()
        return torso, neck, waist, (hc0, hc1, float(p[_R0]))

    def polygons(self) -> dict[str, np.ndarray]:
        """Outline polygons (K, 2) of torso, neck and waist, and the head as (cx, cy, r)."""
        torso, neck, waist, head = self._outline()
        return {"torso": np.array(torso), "neck": np.array(neck), "waist": np.array(waist), "head": np.array(head)}

    def rasterize(self, shape: tuple[int, int], dilate_px: float = 0.0) -> dict[str, np.ndarray]:
        """Boolean masks (shape) of the template parts: head, neck, torso, waist, trunk (their union)."""
        out = {}
        torso, neck, waist, (hx, hy, r) = self._outline()
        for name, poly in (("torso", torso), ("neck", neck), ("waist", waist)):
            m = np.zeros(shape, np.uint8)
            # 1/16 pixel fixed point; round() rounds half to even, as np.round
            pts = np.array([(round(u * 16), round(v * 16)) for u, v in poly], np.int32)
            cv2.fillConvexPoly(m, pts, 1, lineType=cv2.LINE_8, shift=4)
            out[name] = m
        m = np.zeros(shape, np.uint8)
        cv2.circle(m, (int(round(hx * 16)), int(round(hy * 16))), int(round(r * 16)), 1, -1, shift=4)
        out["head"] = m
        trunk = out["torso"] | out["neck"]
        trunk |= out["waist"]
        trunk |= out["head"]
        if dilate_px >= 1:
            k = int(2 * round(dilate_px) + 1)
            trunk = cv2.dilate(trunk, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        out["trunk"] = trunk
        return {k: v.view(bool) for k, v in out.items()}  # 0 / 1 bytes: a bool view, no copy


def _rot(v: np.ndarray, ang) -> np.ndarray:
    """``v`` (..., 2) rotated by ``ang`` radians (counter-clockwise in the image's u/v frame)."""
    if np.ndim(v) == 1 and np.ndim(ang) == 0:  # one vector: plain floats (same values, no numpy overhead)
        c, s = math.cos(ang), math.sin(ang)
        x, y = float(v[0]), float(v[1])
        return np.array([c * x - s * y, s * x + c * y])
    c, s = np.cos(ang), np.sin(ang)
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


def _neck_widths(wT, calib: BodyCalibration):
    """Top and bottom widths of the neck trapezoid, proportional to the torso width."""
    k = 2.0 * calib.head_radius_m / calib.torso_width_m  # a neck about as wide as ~0.8 head
    return 0.75 * k * wT, 0.95 * k * wT


def _waist_dims(wT, calib: BodyCalibration, s: float, fore: float = 1.0):
    hw = (calib.waist_to_hip_m + 0.45 * calib.thigh_r_m * 2) * s * fore
    ratio = calib.pelvis_width_m / calib.torso_width_m
    return ratio * wT, 0.95 * ratio * wT, hw


def _lookup(mask: np.ndarray, u: np.ndarray, v: np.ndarray, padded: np.ndarray | None = None) -> np.ndarray:
    """``mask`` at the nearest pixels of (u, v) (any shape; False outside the image or for NaN).
    padded: ``np.append(mask.ravel(), False)`` when the caller looks up the same mask many times."""
    h, w = mask.shape
    with np.errstate(invalid="ignore"):          # NaN casts to INT64_MIN, handled below
        ui = np.rint(u).astype(np.int64)
        vi = np.rint(v).astype(np.int64)
    # negative (and NaN's INT64_MIN) wrap to huge unsigned values: one comparison per axis
    ok = (ui.view(np.uint64) < w) & (vi.view(np.uint64) < h)
    flat = vi * w
    flat += ui
    flat[~ok] = h * w  # a False sentinel after the last pixel
    return np.take(np.append(mask.ravel(), False) if padded is None else padded, flat)


def _priors(calib: BodyCalibration, s: float, measured: bool, fore: float = 1.0):
    """Means and standard deviations (grid px) of r_0, w_T, h_T, c (Eq. 3.13); ``fore`` is the
    foreshortening of the trunk's height (cosine of its lean towards / away from the camera)."""
    rel = 0.08 if measured else 0.18
    c_mu = calib.head_half_height_m + 0.45 * calib.neck_m
    hn_mu = 0.55 * calib.neck_m
    # the head-to-waist length (c + h_N + h_T) stays constant when the shoulders rise or drop: a
    # tight prior on it, looser ones on its parts
    mu = np.array([calib.head_radius_m, calib.torso_width_m, calib.torso_height_m * fore, c_mu, hn_mu,
                   c_mu + hn_mu + calib.torso_height_m * fore]) * s
    sig = mu * np.array([rel * 1.2, rel, rel * 1.6, rel * 1.5, 0.6, rel * 0.5]) + 0.7
    return mu, sig


# score_params' sample layout, fixed per part: offsets (s, t) of the torso / neck samples in units
# of the part's size, and the head's fixed angles (the buffer's angles follow the head axis)
_TS_OFF = _TS - 0.5
_NS_OFF = 2 * _NS - 1
_BT_NECK = 0.35 + 0.65 * _BT
_BT_WAIST = -(0.3 + 0.7 * _BT)
_WS_OFF = 2 * _WS - 1
_BS_WAIST = _BS * 0.2
_HA_COS, _HA_SIN = np.cos(_HA), np.sin(_HA)
_HB_ANG = np.tile(_HBA, len(_HBR))
_HB_RAD = np.repeat(_HBR, len(_HBA))
_N_TORSO, _N_NECK, _N_BUF = _TS.size, _NS.size, _BS.size
_N_HEAD, _N_HBUF, _N_WAIST = _HR.size, _HBA.size * _HBR.size, _WS.size
_N_SAMPLES = int(_COUNTS.sum())

# _Scorer's layout. Samples (columns of the (2, n, 109) u/v array), in _COUNTS order:
_I1 = _N_TORSO + _N_NECK + 2 * _N_BUF      # torso, neck, neck buffers: x_T + s * side + t * axis
_I2 = _I1 + _N_HEAD                        # head circle
_I3 = _I2 + _N_HBUF                        # head buffer; then the waist and its buffers
# The side coefficients s of every trapezoid / box sample and the per-row multiples of w_T they are
# made from, in one (n, 87) array ``S`` = w_T * _S_COEF (column 0 unused, so that S[:, 1:55] lines up
# with the axis coefficients T[:, 1:55]): torso 1:31, neck 31:43, neck buffers 43:49 / 49:55, waist
# 55:67, waist buffers 67:73 / 73:79, then w_T times (neck top / bottom width, waist bottom / top
# width, buffer gaps, buffer width, 1).
_S_NECK, _S_WAIST = 31, 55                 # the neck and waist blocks are 24 columns apart
_S_WT = 79
_S_COEF = np.zeros(_S_WT + 8)
_S_COEF[1:_S_NECK] = _TS_OFF
_T_HT = np.r_[0.04, -_TT]                  # T[:, 0] = 0.04 h_T (neck buffers), T[:, 1:31] torso
_T_NH = np.r_[_NT, _BT_NECK, _BT_NECK]     # T[:, 31:55]: neck and neck buffers (times h_N)
_NT_WT = np.stack((_NT, _WT_))             # trapezoid interpolation (neck, waist)
_OFF_NW = np.stack((_NS_OFF, _WS_OFF))
_BS_NW = np.stack((_BS, _BS_WAIST))
_R_COEF = np.r_[_HR, _HB_RAD]              # head and head-buffer radii (times r_0)
_HA_CS = np.stack((_HA_COS, _HA_SIN))[:, None, :]
_SGN = np.array([1.0, -1.0]).reshape(2, 1, 1)
_SGN_R = np.array([-1.0, 1.0]).reshape(2, 1, 1)
_ANG_COLS = np.array([_AL, _PHI, _BE])
_Q_COLS = np.array([_R0, _WT, _HT, _C, _HN, _HN, _PHI, _BE])  # column 5 becomes c + h_N + h_T
# N (Eq. 3.12) from G = [f (9 parts) | 1 - f | both neck buffers | both waist buffers]
_N_COLS = np.array([9 + 4, 5, 9 + 1, 18, 9 + 0, 9 + 6, 19])


class _Scorer:
    """:func:`score_params` for one mask and one set of body constants (one :func:`fit_template`
    call): everything that does not depend on the hypotheses is computed once here, and the
    per-hypothesis arithmetic is grouped into few, larger numpy calls. Every value is computed by
    the same floating-point operations, in the same order, as the part-by-part form (a + b and
    a * b commute exactly; x - (-y) == x + y), so the scores are bit-identical; each row's score
    depends on that row only."""

    def __init__(self, mask: np.ndarray, calib: BodyCalibration, s: float, up_angle: float, measured: bool,
                 predicted: np.ndarray | None = None, fore: float = 1.0):
        h, w = mask.shape
        self.w, self.h = w, h
        self.sentinel = h * w
        self.mask_flat = np.append(mask.ravel(), False)  # a False sentinel after the last pixel
        self.bounds = np.array([w, h], np.uint64).reshape(2, 1, 1)
        self.up_angle = up_angle
        k = 2.0 * calib.head_radius_m / calib.torso_width_m    # as _neck_widths
        hw = _waist_dims(1.0, calib, s, fore)[2]            # the same for every hypothesis
        ratio = calib.pelvis_width_m / calib.torso_width_m    # as _waist_dims
        coef = _S_COEF.copy()
        coef[_S_WT:] = (0.75 * k, 0.95 * ratio, 0.95 * k, ratio, 0.12, 0.08, 0.22, 1.0)
        self.s_coef = coef
        self.t_waist = np.concatenate((-_WT_ * hw, _BT_WAIST * hw, _BT_WAIST * hw))
        mu, sig = _priors(calib, s, measured, fore)
        self.mu8 = np.concatenate((mu, (0.0, 0.0)))    # = np.r_[mu, 0.0, 0.0]
        self.sig8 = np.concatenate((sig, (0.45, 0.5)))
        self.s = s
        self.set_predicted(predicted)

    def set_predicted(self, predicted: np.ndarray | None) -> None:
        self.predicted = predicted
        if predicted is not None:
            self.pred_e = np.array([[predicted[_X], predicted[_NP]],
                                    [predicted[_Y], predicted[_NP + 1]]]).reshape(2, 1, 2)
            self.pred_al = predicted[_AL]
            self.t_div = np.array([0.04 * self.s, 0.05 * self.s, 0.15])

    def __call__(self, P: np.ndarray, with_temporal: bool = False) -> tuple:
        n = len(P)
        # sin / cos of the torso inclination (absolute), head tilt and waist hinge
        ang = P.take(_ANG_COLS, axis=1)
        ang[:, 0] += self.up_angle
        trig = np.empty((2, n, 3))
        np.sin(ang, out=trig[0])
        np.cos(ang, out=trig[1])
        kern = compiled(_score_loop)
        if kern is not None:
            # the angles' sines and cosines stay numpy's (libraries differ in their last bit); the
            # rest is the compiled loop, the same operations in the same order
            A = trig[:, :, 0:1] * _SGN
            AH = trig[1, :, 1:2] * A
            AH += trig[0, :, 1:2] * trig[::-1, :, 0:1]
            angb = np.arctan2(AH[1], AH[0])
            angb = angb + _HB_ANG
            has_pred = self.predicted is not None
            lp, N, temporal = kern(P, trig, np.cos(angb), np.sin(angb), self.mask_flat, self.w, self.h,
                                   self.s_coef, self.t_waist, self.mu8, self.sig8, has_pred,
                                   self.pred_e.reshape(2, 2) if has_pred else _NO_PRED_E,
                                   float(self.pred_al) if has_pred else 0.0,
                                   self.t_div if has_pred else _NO_T_DIV, _SCORE_CONSTS)
            return (lp, N, temporal) if with_temporal else (lp, N)
        A = trig[:, :, 0:1] * _SGN                 # torso axis (up): (sin, -cos)
        B = trig[::-1, :, 0:1]                     # image right of the axis: (-a_y, a_x)
        AHW = trig[1, :, 1:3] * A                  # head axis and waist axis: rotations of A
        AHW += trig[0, :, 1:3] * B                 # (cos phi a_x - sin phi a_y, sin phi a_x + cos phi a_y)
        AH, AW = AHW[:, :, 0:1], AHW[:, :, 1:2]
        BW = AW[::-1] * _SGN_R                     # image right of the waist axis
        XY = P[:, _X:_Y + 1].T[:, :, None]         # (2, n, 1) torso top midpoint
        HXY = A * P[:, _HN:_HN + 1]
        HXY += XY
        HXY += AH * P[:, _C:_C + 1]                # head centre
        WXY = XY - A * P[:, _HT:_HT + 1]           # waist hinge
        # side (S) and axis (T) coefficients of the box / trapezoid samples
        S = P[:, _WT:_WT + 1] * self.s_coef
        wm = S[:, _S_WT:]
        Tc = np.empty((n, _I1 + 1))
        np.multiply(P[:, _HT:_HT + 1], _T_HT, out=Tc[:, :_N_TORSO + 1])
        np.multiply(P[:, _HN:_HN + 1], _T_NH, out=Tc[:, _N_TORSO + 1:])
        Tc[:, _N_TORSO + 1 + _N_NECK:] += Tc[:, 0:1]
        # neck and waist trapezoids: half widths 0.5 (w_2 + (w_1 - w_2) t) at once
        half = (wm[:, 0:2] - wm[:, 2:4])[:, :, None] * _NT_WT
        half += wm[:, 2:4, None]
        half *= 0.5
        np.multiply(_OFF_NW, half, out=S[:, _S_NECK:_S_NECK + 36].reshape(n, 3, 12)[:, ::2])
        # neck and waist buffers: w/2 + gap + s * width, on both sides
        edge = wm[:, 2:4] / 2
        edge += wm[:, 4:6]
        bufs = S[:, _S_NECK + 12:_S_NECK + 48].reshape(n, 3, 12)[:, ::2]
        np.add(wm[:, 6:8, None] * _BS_NW, edge[:, :, None], out=bufs[:, :, :_N_BUF])
        np.negative(bufs[:, :, :_N_BUF], out=bufs[:, :, _N_BUF:])
        UV = np.empty((2, n, _N_SAMPLES))          # u and v of every sample
        part = UV[:, :, :_I1]
        np.multiply(S[:, 1:_I1 + 1], B, out=part)
        part += XY
        part += Tc[:, 1:] * A
        R = P[:, _R0:_R0 + 1] * _R_COEF
        np.multiply(R[:, :_N_HEAD], _HA_CS, out=UV[:, :, _I1:_I2])
        angb = np.arctan2(AH[1], AH[0])
        angb = angb + _HB_ANG
        np.cos(angb, out=UV[0, :, _I2:_I3])
        np.sin(angb, out=UV[1, :, _I2:_I3])
        UV[:, :, _I2:_I3] *= R[:, _N_HEAD:]
        UV[:, :, _I1:_I3] += HXY
        part = UV[:, :, _I3:]
        np.multiply(S[:, _S_WAIST:_S_WT], BW, out=part)
        part += WXY
        part += self.t_waist * AW
        # nearest-pixel look-up (False outside the image and for NaN), as _lookup
        with np.errstate(invalid="ignore"):       # NaN casts to INT64_MIN: out of bounds
            ij = np.rint(UV, out=UV).astype(np.int64)
        out = ij.view(np.uint64) >= self.bounds
        bad = out[0] | out[1]
        flat = ij[1] * self.w
        flat += ij[0]
        flat[bad] = self.sentinel
        fg = self.mask_flat.take(flat)
        G = np.empty((n, 20))
        np.divide(np.add.reduceat(fg, _SPLITS, axis=1, dtype=np.float64), _COUNTS, out=G[:, :9])
        np.subtract(1, G[:, :9], out=G[:, 9:18])
        np.add(G[:, 2:8:5], G[:, 3:9:5], out=G[:, 18:20])
        G[:, 18:20] *= 0.5
        N = G.take(_N_COLS, axis=1)
        loglik = -(N * _LAMBDA).sum(axis=1)        # Eq. 3.12
        Q = P.take(_Q_COLS, axis=1)
        np.add(Q[:, 3], Q[:, 4], out=Q[:, 5])
        Q[:, 5] += Q[:, 2]
        Q -= self.mu8
        Q /= self.sig8
        np.square(Q, out=Q)
        logprior = -0.5 * Q[:, :6].sum(axis=1)     # Eq. 3.13 (+ h_N, trunk length)
        # tilt priors: the head rarely bends far from the trunk, the waist hinge is limited
        logprior -= 0.5 * (Q[:, 6] + Q[:, 7])
        if self.predicted is not None:             # Eq. 3.4-3.5: temporal prior
            E = np.concatenate((XY, HXY), axis=2)
            E -= self.pred_e
            D = np.empty((n, 3))
            np.hypot(E[0], E[1], out=D[:, :2])
            np.subtract(P[:, _AL], self.pred_al, out=D[:, 2])
            D /= self.t_div
            np.square(D, out=D)
            temporal = D[:, 0] + D[:, 1]
            temporal += D[:, 2]
            temporal *= -0.5
        else:
            temporal = np.zeros(n)
        lp = loglik + logprior
        lp += temporal
        if with_temporal:
            return lp, N, temporal
        return lp, N


_NO_PRED_E = np.zeros((2, 2))
_NO_T_DIV = np.ones(3)
# _score_loop's constant tables, one tuple (numba takes a tuple of arrays as one argument)
_SCORE_CONSTS = (_T_HT, _T_NH, _NT_WT, _OFF_NW, _BS_NW, _R_COEF, np.ascontiguousarray(_HA_CS[:, 0, :]), _LAMBDA,
                 _N_COLS.astype(np.int64), _COUNTS)


def _score_loop(P, trig, cb, sb, mask_flat, w, h, s_coef, t_waist, mu8, sig8, has_pred, pred_e, pred_al,
                t_div, consts):
    """numba kernel of :meth:`_Scorer.__call__` after the sines and cosines: row by row, every value
    by the same floating-point operations in the same order as the array form (products and sums of
    two commute exactly; x * -1 == -x; a part's sample count is an exact integer, so the order of
    the samples within a part does not matter; numpy sums a row of 6 or 7 values from left to
    right). trig: (2, n, 3) sin / cos of (absolute alpha, phi, beta); cb / sb: (n, 14) cos / sin of
    the head buffer's angles. Returns (log posterior (n,), N (n, 7), temporal prior (n,))."""
    T_HT, T_NH, NT_WT, OFF_NW, BS_NW, R_COEF, HA_CS, LAMBDA, N_COLS, COUNTS = consts
    n = P.shape[0]
    lp = np.empty(n)
    N = np.empty((n, 7))
    temporal = np.zeros(n)
    S = np.empty(87)
    Tc = np.empty(55)
    R = np.empty(31)
    G = np.empty(20)
    cnt = np.zeros(9)
    q = np.empty(8)
    for i in range(n):
        sa = trig[0, i, 0]
        ca = trig[1, i, 0]
        a0 = sa * 1.0  # torso axis A = (sin, -cos); B = (-a_y, a_x) = (cos, sin)
        a1 = ca * -1.0
        b0 = ca
        b1 = sa
        ah0 = trig[1, i, 1] * a0 + trig[0, i, 1] * b0  # head axis
        ah1 = trig[1, i, 1] * a1 + trig[0, i, 1] * b1
        aw0 = trig[1, i, 2] * a0 + trig[0, i, 2] * b0  # waist axis
        aw1 = trig[1, i, 2] * a1 + trig[0, i, 2] * b1
        bw0 = aw1 * -1.0
        bw1 = aw0 * 1.0
        x = P[i, 0]
        y = P[i, 1]
        wt = P[i, 3]
        ht = P[i, 4]
        c = P[i, 6]
        r0 = P[i, 7]
        hn = P[i, 9]
        hx = (a0 * hn + x) + ah0 * c  # head centre
        hy = (a1 * hn + y) + ah1 * c
        wx = x - a0 * ht  # waist hinge
        wy = y - a1 * ht
        for j in range(87):
            S[j] = wt * s_coef[j]
        for j in range(31):
            Tc[j] = ht * T_HT[j]
        for j in range(24):
            Tc[31 + j] = hn * T_NH[j]
        for j in range(43, 55):
            Tc[j] = Tc[j] + Tc[0]
        for t in range(2):  # neck (t = 0) and waist trapezoids, then their buffers
            base = 31 + 24 * t
            for k in range(12):
                half = (((S[79 + t] - S[81 + t]) * NT_WT[t, k]) + S[81 + t]) * 0.5
                S[base + k] = OFF_NW[t, k] * half
            edge = S[81 + t] / 2 + S[83 + t]
            for k in range(6):
                v = S[85 + t] * BS_NW[t, k] + edge
                S[base + 12 + k] = v
                S[base + 18 + k] = -v
        for j in range(31):
            R[j] = r0 * R_COEF[j]
        for p in range(9):
            cnt[p] = 0.0
        for k in range(109):
            if k < 54:  # torso, neck, neck buffers
                u = (S[1 + k] * b0 + x) + Tc[1 + k] * a0
                v = (S[1 + k] * b1 + y) + Tc[1 + k] * a1
                part = 0 if k < 30 else (1 if k < 42 else (2 if k < 48 else 3))
            elif k < 71:  # head circle
                u = R[k - 54] * HA_CS[0, k - 54] + hx
                v = R[k - 54] * HA_CS[1, k - 54] + hy
                part = 4
            elif k < 85:  # head buffer
                u = cb[i, k - 71] * R[k - 54] + hx
                v = sb[i, k - 71] * R[k - 54] + hy
                part = 5
            else:  # waist, waist buffers
                u = (S[k - 30] * bw0 + wx) + t_waist[k - 85] * aw0
                v = (S[k - 30] * bw1 + wy) + t_waist[k - 85] * aw1
                part = 6 if k < 97 else (7 if k < 103 else 8)
            ru = np.rint(u)
            rv = np.rint(v)
            if ru >= 0.0 and ru < w and rv >= 0.0 and rv < h:  # False for NaN
                if mask_flat[int(rv) * w + int(ru)]:
                    cnt[part] += 1.0
        for p in range(9):
            G[p] = cnt[p] / COUNTS[p]
            G[9 + p] = 1.0 - G[p]
        G[18] = (G[2] + G[3]) * 0.5
        G[19] = (G[7] + G[8]) * 0.5
        ll = 0.0
        for j in range(7):
            N[i, j] = G[N_COLS[j]]
            if j == 0:
                ll = N[i, j] * LAMBDA[j]
            else:
                ll = ll + N[i, j] * LAMBDA[j]
        q[0] = r0
        q[1] = wt
        q[2] = ht
        q[3] = c
        q[4] = hn
        q[5] = (c + hn) + ht
        q[6] = P[i, 5]
        q[7] = P[i, 8]
        for j in range(8):
            d = (q[j] - mu8[j]) / sig8[j]
            q[j] = d * d
        s6 = q[0]
        for j in range(1, 6):
            s6 = s6 + q[j]
        prior = -0.5 * s6
        prior = prior - 0.5 * (q[6] + q[7])
        tm = 0.0
        if has_pred:
            d0 = math.hypot(x - pred_e[0, 0], y - pred_e[1, 0]) / t_div[0]
            d1 = math.hypot(hx - pred_e[0, 1], hy - pred_e[1, 1]) / t_div[1]
            d2 = (P[i, 2] - pred_al) / t_div[2]
            tm = ((d0 * d0 + d1 * d1) + d2 * d2) * -0.5
            temporal[i] = tm
        lp[i] = (-ll + prior) + tm
    return lp, N, temporal


def score_params(P: np.ndarray, mask: np.ndarray, calib: BodyCalibration, s: float, up_angle: float,
                 measured: bool, predicted: np.ndarray | None = None, fore: float = 1.0,
                 with_temporal: bool = False) -> tuple:
    """Log posterior (Eq. 3.11) of each row of ``P`` (n, 10) on ``mask``; also the (n, 7) counts.

    up_angle: image angle of "up" (radians, 0 = towards -v); alpha is measured from it.
    fore: foreshortening of the trunk height (cos of its lean out of the image plane).
    predicted: the configuration predicted from the last frame (relative alpha), which adds the
    temporal prior p(x_t | x_t-1) of Eq. 3.4-3.5 (a Gaussian of 4 cm / 0.15 rad).
    with_temporal: also return the temporal prior term (n,) on its own.

    All hypotheses at once: the image coordinates of every part's samples are written into one
    (2, n, samples) array in the order of ``_COUNTS`` and looked up in the mask together
    (:class:`_Scorer`, which :func:`fit_template` builds once per call).
    """
    return _Scorer(mask, calib, s, up_angle, measured, predicted, fore)(np.asarray(P, dtype=np.float64), with_temporal)
