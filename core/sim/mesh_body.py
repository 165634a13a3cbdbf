"""Skinned human meshes for the simulator: bodies that are not the tracker's model.

The bodies in ``core/sim/bodies/`` are exported once from the Anny body model (MakeHuman's CC0
assets; ``tools/export_bodies.py``): children to tall adults, thin to heavy, two with loose
clothing and one with long hair, a few thousand vertices each. A body file (``.npz``) holds

- ``vertices_m`` (V, 3) float32 and ``faces`` (K, 3) int32: the rest mesh (arms in MakeHuman's
  A-pose), metres, Z up, facing +Y with the subject's left towards -X, soles at z = 0;
- ``part_index`` (V, 4) uint8 and ``part_weight`` (V, 4) float16: linear-blend skin weights on
  the 17 body parts of :data:`~.body.BODY_PART_NAMES` (each row sums to 1);
- ``face_label`` (K,) int8: each face's part (the renderer's label image);
- ``rest_joints_m`` (22, 3): the standard skeleton's joints at rest in ``STANDARD_JOINTS`` order,
  from the rig's joint centres: shoulder = glenohumeral centre (``upperarm01``), elbow, wrist,
  hip = femoral head centre (``upperleg01``), knee, ankle, toe = the toes' bases, hand = the
  middle finger's base; ``pelvis`` = the pelvis centre, the lumbosacral joint (MakeHuman's
  ``spine04``, about 0.05 H above the hips' midpoint: the waist key-point, docs/keypoints.md);
  ``head`` = the centre of the head's vertices (the head key-point), ``head_top`` above it at
  the vertex; ``skull_base_m`` (3,): the head's pivot on the neck;
- ``meta``: JSON with the name, stature, BMI (Anny's volume estimate at 980 kg/m^3), phenotype,
  clothing, hair and whether the body is held out of all tuning.

:func:`pose_body` moves a body through a motion: every part's rotation from the motion's
standard joint positions (module :mod:`core.motion`), its joints by forward kinematics over the
body's own rest offsets (so every bone keeps the body's length), and :func:`skin` the vertices
by linear-blend skinning. Rotations from positions:

- trunk parts (pelvis, abdomen, chest) from two directions each: the part's axis (hips' midpoint
  -> spine, spine -> chest, chest -> neck) and its left-right axis (left hip - right hip, left
  shoulder - right shoulder, their sum for the abdomen), aligned with the rest mesh's;
- the neck, head, forearms, hands, shins and feet swing their rest direction onto the motion's
  with the smallest rotation after their parent's (their twist follows the parent);
- the upper arms and thighs likewise, but where the elbow or knee is bent (15-35 degrees,
  blended) the twist about the bone turns the rest mesh's flexion plane (the plane of its bent
  rest joint; for a straight one: elbow the forearm forwards, knee the shin backwards) onto the
  motion's, so the joint bends like a hinge.
Not carried over from the motion: the head's turn about the neck's axis and the forearms'
pronation (depth barely sees them), and shoulder shrugs (the shoulders are fixed on the chest).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..motion import STANDARD_JOINTS
from ..kin.so3 import quat_wxyz_to_matrix, rotation_between_vectors
from .body import BODY_PART_INDEX, BODY_PART_NAMES, BodyShape

__all__ = ["MeshBody", "BODY_DIR", "body_names", "load_body", "pose_body", "skin", "PosedBody", "mesh_body_shape"]

#: the bodies shipped with the simulator
BODY_DIR = Path(__file__).resolve().parent / "bodies"

_J = {n: i for i, n in enumerate(STANDARD_JOINTS)}
_P = BODY_PART_INDEX
_Z = np.array([0.0, 0.0, 1.0])
_Y = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class MeshBody:
    """One skinned body (module notes)."""

    name: str
    vertices_m: np.ndarray
    faces: np.ndarray
    part_index: np.ndarray
    part_weight: np.ndarray
    face_label: np.ndarray
    rest_joints_m: np.ndarray
    skull_base_m: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def height_m(self) -> float:
        return float(self.meta.get("height_m", self.vertices_m[:, 2].max() - self.vertices_m[:, 2].min()))

    @property
    def held_out(self) -> bool:
        return bool(self.meta.get("held_out", False))

    @property
    def dense_weights(self) -> np.ndarray:
        """(V, 17) skin weights per part (zeros where a vertex has none)."""
        Wd = self.__dict__.get("_dense")
        if Wd is None:
            Wd = np.zeros((len(self.vertices_m), len(BODY_PART_NAMES)))
            np.add.at(Wd, (np.repeat(np.arange(len(Wd)), self.part_index.shape[1]), self.part_index.reshape(-1)),
                      self.part_weight.reshape(-1))
            object.__setattr__(self, "_dense", Wd)
        return Wd

    @property
    def rest_pivots_m(self) -> np.ndarray:
        """(17, 3) each part's pivot at rest (``BODY_PART_NAMES`` order)."""
        piv = self.__dict__.get("_pivots")
        if piv is None:
            piv = np.stack([self.skull_base_m if _PIVOT[p] == "skull_base" else self.rest_joints_m[_J[_PIVOT[p]]]
                            for p in BODY_PART_NAMES])
            object.__setattr__(self, "_pivots", piv)
        return piv

    @property
    def n_vertices(self) -> int:
        return len(self.vertices_m)

    def bone_lengths_m(self) -> dict[str, float]:
        """Rest lengths of the limb bones, metres (key ``"left_upper_arm"`` ...)."""
        J = self.rest_joints_m
        out = {}
        for side in ("left", "right"):
            for name, a, b in (("upper_arm", "shoulder", "elbow"), ("forearm", "elbow", "wrist"),
                               ("thigh", "hip", "knee"), ("shin", "knee", "ankle")):
                out[f"{side}_{name}"] = float(np.linalg.norm(J[_J[f"{side}_{b}"]] - J[_J[f"{side}_{a}"]]))
        return out


def body_names() -> tuple[str, ...]:
    """Names of the bodies in :data:`BODY_DIR`, sorted."""
    return tuple(sorted(p.stem for p in BODY_DIR.glob("*.npz")))


@lru_cache(maxsize=32)
def _load_cached(path: str) -> MeshBody:
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read the body file {p}: {e}; re-export it with tools/export_bodies.py") from e
    need = ("vertices_m", "faces", "part_index", "part_weight", "face_label", "rest_joints_m", "skull_base_m", "meta")
    missing = [k for k in need if k not in data]
    if missing:
        raise ConfigError(f"the body file {p} lacks {', '.join(missing)}; re-export it with tools/export_bodies.py")
    V = data["vertices_m"].astype(np.float64)
    F = data["faces"].astype(np.int64)
    idx = data["part_index"].astype(np.int64)
    w = data["part_weight"].astype(np.float64)
    n_parts = len(BODY_PART_NAMES)
    bad = (V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)) or F.ndim != 2 or F.shape[1] != 3
           or F.min() < 0 or F.max() >= len(V) or idx.shape != (len(V), 4) or w.shape != (len(V), 4)
           or idx.max() >= n_parts or data["face_label"].shape != (len(F),)
           or data["rest_joints_m"].shape != (len(STANDARD_JOINTS), 3))
    if bad:
        raise ConfigError(f"the body file {p} has inconsistent arrays; re-export it with tools/export_bodies.py")
    s = w.sum(axis=1, keepdims=True)
    if np.any(s <= 0):
        raise ConfigError(f"the body file {p} has vertices without skin weights")
    return MeshBody(
        name=p.stem, vertices_m=V, faces=F, part_index=idx, part_weight=w / s,
        face_label=data["face_label"].astype(np.int8), rest_joints_m=data["rest_joints_m"].astype(np.float64),
        skull_base_m=data["skull_base_m"].astype(np.float64), meta=json.loads(str(data["meta"])),
    )


def load_body(name_or_path) -> MeshBody:
    """A body by name (one of :func:`body_names`) or by the path of its ``.npz``."""
    p = Path(name_or_path)
    if p.suffix != ".npz":
        p = BODY_DIR / f"{name_or_path}.npz"
        if not p.is_file():
            raise ConfigError(f"unknown body {name_or_path!r}; the bodies are: {', '.join(body_names())}")
    elif not p.is_file():
        raise ConfigError(f"no body file {p}")
    return _load_cached(str(p.resolve()))


def mesh_body_shape(body: MeshBody) -> BodyShape:
    """The capsule :class:`BodyShape` nearest to a mesh body: its stature, its skeleton's limb
    lengths and joint widths, girths scaled by sqrt(BMI / 22) (the simulator's visibility test
    and ``body_shape_json`` use it; the mesh itself is what is rendered)."""
    L = body.bone_lengths_m()
    J = body.rest_joints_m

    def d(a, b):
        return float(np.linalg.norm(J[_J[a]] - J[_J[b]]))

    mean = {k: 0.5 * (L[f"left_{k}"] + L[f"right_{k}"]) for k in ("upper_arm", "forearm", "thigh", "shin")}
    girth = float(np.clip(np.sqrt(float(body.meta.get("bmi", 22.0)) / 22.0), 0.6, 2.0))
    return BodyShape.from_height(
        round(body.height_m, 3), girth_scale=girth,
        upper_arm_m=mean["upper_arm"], forearm_m=mean["forearm"], thigh_m=mean["thigh"], shin_m=mean["shin"],
        shoulder_width_m=d("left_shoulder", "right_shoulder"), hip_width_m=d("left_hip", "right_hip"),
    )


# --------------------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation with columns (left, forward, up) from an axis and a rough left."""
    u = _unit(up)
    lf = _unit(left - u * np.sum(left * u, axis=-1, keepdims=True))
    return np.stack([lf, np.cross(lf, u), u], axis=-1)


def _smoothstep(x, lo, hi):
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@dataclass(frozen=True)
class PosedBody:
    """A body moved through a motion: ``rotations`` (N, 17, 3, 3) rest -> posed per part,
    ``pivots_m`` (N, 17, 3) each part's pivot joint, ``joints_m`` (N, 22, 3) the standard joints
    (``pelvis`` = the pelvis centre, ``head`` = the head centre), world metres."""

    body: MeshBody
    rotations: np.ndarray
    pivots_m: np.ndarray
    joints_m: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.joints_m)


#: each part's pivot (a standard joint, or "skull_base") and its rest pivot
_PIVOT = {
    "pelvis": "pelvis", "abdomen": "spine", "chest": "chest", "neck": "neck", "head": "skull_base",
    **{f"{s}_{p}": f"{s}_{j}" for s in ("left", "right") for p, j in (
        ("upper_arm", "shoulder"), ("forearm", "elbow"), ("hand", "wrist"),
        ("thigh", "hip"), ("shin", "knee"), ("foot", "ankle"))},
}


def pose_body(body: MeshBody, standard_positions_m: np.ndarray, source_height_m: float,
              floor_z_m: float = 0.0) -> PosedBody:
    """Move ``body`` through a motion's standard joint positions (N, 22, 3), world metres.

    Rotations as in the module notes; the hips' midpoint follows the motion's, its path scaled
    by the body's stature over ``source_height_m`` about the first frame's ground point; then the
    whole clip is shifted vertically so the soles touch ``floor_z_m`` (2nd percentile over the
    frames of the lowest foot vertex).
    """
    M = np.asarray(standard_positions_m, dtype=np.float64)
    if M.ndim != 3 or M.shape[1:] != (len(STANDARD_JOINTS), 3) or len(M) == 0 or not np.all(np.isfinite(M)):
        raise ConfigError(f"standard positions must be finite, of shape (N, {len(STANDARD_JOINTS)}, 3); got {M.shape}")
    if not (np.isfinite(source_height_m) and source_height_m > 0.3):
        raise ConfigError(f"source_height_m = {source_height_m!r} must be a stature in metres")
    n = len(M)
    J0 = body.rest_joints_m
    sk0 = body.skull_base_m

    def m(name):
        return M[:, _J[name]]

    def r(name):
        return sk0 if name == "skull_base" else J0[_J[name]]

    R = np.empty((n, len(BODY_PART_NAMES), 3, 3))
    mid_m = 0.5 * (m("left_hip") + m("right_hip"))
    hips_l = m("left_hip") - m("right_hip")
    sh_l = m("left_shoulder") - m("right_shoulder")
    hips_l0 = r("left_hip") - r("right_hip")
    mid0 = 0.5 * (r("left_hip") + r("right_hip"))
    sh_l0 = r("left_shoulder") - r("right_shoulder")
    for part, up, left, up0, left0 in (
        ("pelvis", m("spine") - mid_m, hips_l, r("spine") - mid0, hips_l0),
        ("abdomen", m("chest") - m("spine"), _unit(hips_l) + _unit(sh_l), r("chest") - r("spine"),
         _unit(hips_l0) + _unit(sh_l0)),
        ("chest", m("neck") - m("chest"), sh_l, r("neck") - r("chest"), sh_l0),
    ):
        R[:, _P[part]] = _frame(up, left) @ _frame(up0[None], left0[None])[0].T

    def swing_after(parent: str, d_cur: np.ndarray, d_rest: np.ndarray) -> np.ndarray:
        Rp = R[:, _P[parent]]
        a = Rp @ _unit(d_rest)
        # a bone of zero length in the motion keeps its parent's turn
        d = np.where(np.linalg.norm(d_cur, axis=-1, keepdims=True) > 1e-12, d_cur, a)
        return rotation_between_vectors(a, d) @ Rp

    R[:, _P["neck"]] = swing_after("chest", m("head") - m("neck"), sk0 - r("neck"))
    R[:, _P["head"]] = swing_after("neck", m("head_top") - m("head"), r("head_top") - sk0)
    fwd0 = _frame((r("neck") - mid0)[None], hips_l0[None])[0][:, 1]
    for side in ("left", "right"):
        for upper, lower, end, a, b, c, bend_to in (
            ("upper_arm", "forearm", "hand", "shoulder", "elbow", "wrist", fwd0),
            ("thigh", "shin", "foot", "hip", "knee", "ankle", -fwd0),
        ):
            parent = "chest" if upper == "upper_arm" else "pelvis"
            u_cur = _unit(m(f"{side}_{b}") - m(f"{side}_{a}"))
            l_cur = _unit(m(f"{side}_{c}") - m(f"{side}_{b}"))
            u0 = _unit(r(f"{side}_{b}") - r(f"{side}_{a}"))
            Rs = swing_after(parent, u_cur, u0)
            # the rest flexion plane's normal: the rest mesh's own where its joint is bent (MakeHuman's
            # A-pose bends the elbows ~40 degrees, the knees ~10), else the lower bone bending towards bend_to
            l0 = _unit(r(f"{side}_{c}") - r(f"{side}_{b}"))
            n0 = np.cross(u0, l0)
            if np.linalg.norm(n0) < np.sin(np.radians(8.0)):
                n0 = np.cross(u0, bend_to)
            n0 = _unit(n0)
            n_sw = Rs @ n0
            n_cur = np.cross(u_cur, l_cur)
            s = np.linalg.norm(n_cur, axis=-1)
            bend = np.arctan2(s, np.sum(u_cur * l_cur, axis=-1))
            n_cur = n_cur / np.where(s > 1e-12, s, 1.0)[:, None]
            phi = np.arctan2(np.sum(np.cross(n_sw, n_cur) * u_cur, axis=-1), np.sum(n_sw * n_cur, axis=-1))
            w = _smoothstep(bend, np.radians(15.0), np.radians(35.0))
            half = 0.5 * w * phi  # the twist about the bone, as a quaternion
            twist = quat_wxyz_to_matrix(np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * u_cur], axis=1))
            R[:, _P[f"{side}_{upper}"]] = twist @ Rs
            R[:, _P[f"{side}_{lower}"]] = swing_after(f"{side}_{upper}", l_cur, r(f"{side}_{c}") - r(f"{side}_{b}"))
        R[:, _P[f"{side}_hand"]] = swing_after(f"{side}_forearm", m(f"{side}_hand") - m(f"{side}_wrist"),
                                               r(f"{side}_hand") - r(f"{side}_wrist"))
        R[:, _P[f"{side}_foot"]] = swing_after(f"{side}_shin", m(f"{side}_toe") - m(f"{side}_ankle"),
                                               r(f"{side}_toe") - r(f"{side}_ankle"))

    # forward kinematics over the body's rest offsets
    ratio = body.height_m / float(source_height_m)
    ground0 = np.array([mid_m[0, 0], mid_m[0, 1], 0.0])
    root = ground0 + (mid_m - ground0) * ratio  # the hips' midpoint
    pos = {"pelvis": root + R[:, _P["pelvis"]] @ (r("pelvis") - mid0)}

    def place(child: str, part: str):
        piv = _PIVOT[part]
        pos[child] = pos[piv] + R[:, _P[part]] @ (r(child) - r(piv))

    for child, part in (("spine", "pelvis"), ("left_hip", "pelvis"), ("right_hip", "pelvis"),
                        ("chest", "abdomen"), ("neck", "chest"), ("left_shoulder", "chest"),
                        ("right_shoulder", "chest"), ("skull_base", "neck"), ("head", "head"),
                        ("head_top", "head")):
        place(child, part)
    for side in ("left", "right"):
        for child, part in (("elbow", "upper_arm"), ("wrist", "forearm"), ("hand", "hand"),
                            ("knee", "thigh"), ("ankle", "shin"), ("toe", "foot")):
            place(f"{side}_{child}", f"{side}_{part}")
    pivots = np.stack([pos[_PIVOT[p]] for p in BODY_PART_NAMES], axis=1)
    joints = np.stack([pos[name] for name in STANDARD_JOINTS], axis=1)
    posed = PosedBody(body, R, pivots, joints)
    feet = np.flatnonzero(np.isin(body.part_index[:, 0], [_P["left_foot"], _P["right_foot"]]))
    lowest = skin(posed, vertex_subset=feet)[..., 2].min(axis=1) if len(feet) else joints[..., 2].min(axis=1)
    dz = floor_z_m - float(np.percentile(lowest, 2.0))
    return PosedBody(body, R, pivots + [0.0, 0.0, dz], joints + [0.0, 0.0, dz])


def skin(posed: PosedBody, frames=None, vertex_subset=None) -> np.ndarray:
    """Linear-blend skinned vertices, (N, V, 3) world metres (``frames``: indices or a slice;
    ``vertex_subset``: vertex indices)."""
    body = posed.body
    V0, Wd = body.vertices_m, body.dense_weights
    if vertex_subset is not None:
        V0, Wd = V0[vertex_subset], Wd[vertex_subset]
    sel = slice(None) if frames is None else frames
    R = posed.rotations[sel]
    piv = posed.pivots_m[sel]
    single = R.ndim == 3
    if single:
        R, piv = R[None], piv[None]
    piv0 = body.rest_pivots_m
    # per part: x -> R x + (piv - R piv0); blend the 3x4 affine maps with the weights
    A = np.concatenate([R, (piv - np.einsum("npij,pj->npi", R, piv0))[..., None]], axis=-1)  # (N, 17, 3, 4)
    Ab = (Wd @ A.reshape(len(A), len(BODY_PART_NAMES), 12)).reshape(len(A), len(V0), 3, 4)
    out = np.einsum("nvij,vj->nvi", Ab[..., :3], V0) + Ab[..., 3]
    return out[0] if single else out
