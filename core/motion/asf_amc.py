"""Acclaim ASF (skeleton) + AMC (motion) reader.

ASF
---
``:units`` (``mass``, ``length``, ``angle deg|rad``), ``:root`` (``order`` of the AMC root
values, ``axis`` order, ``position``, ``orientation``), ``:bonedata`` (``begin``/``end`` blocks
with ``id``, ``name``, ``direction`` (unit, global rest frame), ``length``,
``axis a b c ORDER``, ``dof rx ry rz``, ``limits``) and ``:hierarchy`` (``parent child...``).

Length unit: lengths are multiplied by ``1 / length`` to get inches (CMU writes
``length 0.45``), then by 0.0254 to get metres. Angles in the ASF and AMC follow
``angle`` (the AMC's own ``:DEGREES``/``:RADIANS`` line wins when present).

Forward kinematics (the ASF spec)
---------------------------------
Euler orders are *extrinsic*: the letters give the order in which the turns are applied, so
``axis 0 0 20 XYZ`` is ``C = Rz(20) @ Ry(0) @ Rx(0)`` and ``dof rx ry rz`` is
``M = Rz @ Ry @ Rx`` (this matches the CMU BVH conversions, whose ``Zrotation Yrotation
Xrotation`` channels are the same product). With ``W_root = C_root @ M_root @ C_root^-1``
(``C_root`` from ``orientation`` in the ``axis`` order)::

    L_bone = C @ M(dof) @ C^-1             (rest-relative local rotation, stored in the clip)
    W_bone = W_parent @ L_bone
    start  = end of the parent (the root position for the root's children)
    end    = start + W_bone @ (direction * length)

The root's translation values (``TX TY TZ`` in the ``order``) are its position; axes the
order leaves out keep ``position``. Axes: y up, converted to the z-up world by
:data:`~.clip.R_WORLD_MOCAP`. AMC files carry no frame rate: CMU's is 120 Hz (``fps``).

Errors (:class:`MotionFormatError`, naming the file and line): missing sections or fields,
unknown or unsupported dofs, hierarchy problems, AMC bones not in the ASF, wrong value
counts, NaN values, non-consecutive frame numbers, frames lacking bones, and truncated
files (unless ``allow_truncated=True``, which drops the incomplete last frame and records a
warning on the clip).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MotionFormatError
from .mocap import MotionClip, NamingConvention, PointRef, clip_from_rotations
from .skeleton_build import make_skeleton
from ..kin.so3 import euler_to_matrix

__all__ = [
    "AsfSkeleton",
    "AsfBone",
    "parse_asf",
    "load_asf",
    "parse_amc",
    "load_asf_amc",
    "CMU_ASF",
    "ASF_CONVENTIONS",
    "CMU_AMC_FPS",
    "METRES_PER_INCH",
]

#: CMU's AMC files are captured at 120 frames per second (the file does not say).
CMU_AMC_FPS = 120.0

METRES_PER_INCH = 0.0254

P = PointRef


def _sided(s: str) -> dict[str, tuple[PointRef, ...]]:
    """CMU ASF bones of one side, prefix ``s`` = 'l' or 'r'."""
    std = "left" if s == "l" else "right"
    return {
        f"{std}_shoulder": (P.start(f"{s}humerus"),),
        f"{std}_elbow": (P.start(f"{s}radius"),),
        f"{std}_wrist": (P.start(f"{s}wrist"), P.end(f"{s}radius")),
        f"{std}_hand": (P.end(f"{s}fingers"), P.end(f"{s}hand"), P.end(f"{s}wrist")),
        f"{std}_hip": (P.start(f"{s}femur"),),
        f"{std}_knee": (P.start(f"{s}tibia"),),
        f"{std}_ankle": (P.start(f"{s}foot"),),
        f"{std}_toe": (P.end(f"{s}toes"), P.end(f"{s}foot")),
    }


#: CMU ASF bones (root, lowerback, upperback, thorax, lowerneck, upperneck, head, lhumerus, ...).
CMU_ASF = NamingConvention(
    "cmu_asf",
    {
        "pelvis": (P.start("root"),),
        "spine": (P.start("upperback"),),
        "chest": (P.start("thorax"),),
        "neck": (P.start("lowerneck"),),
        "head": (P.mid("head"), P.extrapolate("head", 0.5)),
        "head_top": (P.end("head"), P.extrapolate("head", 1.0)),
        **_sided("l"),
        **_sided("r"),
    },
)

#: Conventions tried in order for ASF skeletons.
ASF_CONVENTIONS: tuple[NamingConvention, ...] = (CMU_ASF,)

_ROT_DOFS = {"rx": "X", "ry": "Y", "rz": "Z"}
_ROOT_TRANS = {"tx": 0, "ty": 1, "tz": 2}


@dataclass(frozen=True)
class AsfBone:
    """One ``:bonedata`` entry; ``direction`` (3,) unit vector, ``length`` in ASF units,
    ``axis_rad`` (3,) and ``axis_order`` (e.g. 'XYZ'), ``dofs`` e.g. ('rx', 'ry', 'rz')."""

    name: str
    direction: np.ndarray
    length: float
    axis_rad: np.ndarray
    axis_order: str
    dofs: tuple[str, ...]
    line: int


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF file.

    ``metres_per_unit`` converts its lengths; ``angle_unit`` is 'deg' or 'rad';
    ``root_order`` the AMC root value order (e.g. ('tx', 'ty', 'tz', 'rx', 'ry', 'rz'));
    ``root_axis_order`` e.g. 'XYZ'; ``root_position`` (3,) ASF units;
    ``root_orientation_rad`` (3,); ``bones`` by name; ``children`` by parent name (file order).
    """

    source: str
    metres_per_unit: float
    angle_unit: str
    root_order: tuple[str, ...]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation_rad: np.ndarray
    bones: dict[str, AsfBone]
    children: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def order(self) -> list[str]:
        """``['root', ...bones]`` parents before children (depth first, file order)."""
        out: list[str] = []
        stack = ["root"]
        while stack:
            name = stack.pop()
            out.append(name)
            stack.extend(reversed(self.children.get(name, ())))
        return out


def _strip(line: str) -> str:
    return line.split("#", 1)[0].strip()


def _numbers(toks: list[str], n: int, where: str, what: str) -> np.ndarray:
    if len(toks) < n:
        raise MotionFormatError(f"{where}: {what} needs {n} numbers, got {' '.join(toks)!r}")
    try:
        out = np.array([float(t) for t in toks[:n]])
    except ValueError:
        raise MotionFormatError(f"{where}: {what} needs {n} numbers, got {' '.join(toks)!r}") from None
    if not np.all(np.isfinite(out)):
        raise MotionFormatError(f"{where}: {what} holds NaN or infinite values")
    return out


def _axis_order(tok: str, where: str) -> str:
    order = tok.upper()
    if len(order) != 3 or sorted(order) != ["X", "Y", "Z"]:
        raise MotionFormatError(f"{where}: axis order must be a permutation of XYZ, got {tok!r}")
    return order


def _asf_root_line(key: str, toks: list[str], where: str, root: dict) -> None:
    """One line of the ``:root`` section into ``root`` (order, axis, position, orientation)."""
    if key == "order":
        order = tuple(t.lower() for t in toks[1:])
        bad = [t for t in order if t not in _ROT_DOFS and t not in _ROOT_TRANS]
        if bad or len(set(order)) != len(order):
            raise MotionFormatError(
                f"{where}: ':root order' must list TX TY TZ RX RY RZ each at most once, "
                f"got {' '.join(toks[1:])!r}"
            )
        root["order"] = order
    elif key == "axis":
        root["axis"] = _axis_order(toks[1] if len(toks) > 1 else "", where)
    elif key == "position":
        root["position"] = _numbers(toks[1:], 3, where, "':root position'")
    elif key == "orientation":
        root["orientation"] = _numbers(toks[1:], 3, where, "':root orientation'")


def _asf_bone_line(key: str, toks: list[str], where: str, current: dict) -> None:
    """One line inside a ``:bonedata`` begin/end block into ``current`` (name, direction, length,
    axis, dof; id, limits, bodymass and cofmass are not needed)."""
    if key == "name":
        if len(toks) < 2:
            raise MotionFormatError(f"{where}: 'name' needs a bone name")
        current["name"] = toks[1]
    elif key == "direction":
        current["direction"] = _numbers(toks[1:], 3, where, "'direction'")
    elif key == "length":
        current["length"] = float(_numbers(toks[1:], 1, where, "'length'")[0])
    elif key == "axis":
        current["axis"] = _numbers(toks[1:], 3, where, "'axis'")
        current["axis_order"] = _axis_order(toks[4], where) if len(toks) > 4 else "XYZ"
    elif key == "dof":
        dofs = tuple(t.lower() for t in toks[1:])
        for d in dofs:
            if d in ("tx", "ty", "tz", "l"):
                raise MotionFormatError(
                    f"{where}: translation/length dof {d!r} on a bone is not supported; only rx ry rz"
                )
            if d not in _ROT_DOFS:
                raise MotionFormatError(f"{where}: unknown dof {d!r}; valid dofs are rx ry rz")
        if len(set(dofs)) != len(dofs):
            raise MotionFormatError(f"{where}: repeated dof in {' '.join(toks[1:])!r}")
        current["dof"] = dofs
    # id, limits (and their continuation lines), bodymass, cofmass: not needed


def _asf_bones(bones_raw: list[dict], to_rad: float, path: str) -> dict[str, "AsfBone"]:
    """The :class:`AsfBone` of each ``:bonedata`` block, checked (names, lengths, directions)."""
    bones: dict[str, AsfBone] = {}
    for b in bones_raw:
        where = f"{path}:{b['line']}"
        for k in ("name", "direction", "length"):
            if k not in b:
                raise MotionFormatError(f"{where}: bone block lacks '{k}'")
        name = str(b["name"])
        if name in bones or name.lower() == "root":
            raise MotionFormatError(f"{where}: bone name {name!r} is used twice (or is 'root')")
        direction = np.asarray(b["direction"], dtype=np.float64)
        norm = float(np.linalg.norm(direction))
        length = float(b["length"])  # type: ignore[arg-type]
        if length < 0:
            raise MotionFormatError(f"{where}: bone {name!r} has a negative length")
        if norm < 1e-12 and length > 0:
            raise MotionFormatError(f"{where}: bone {name!r} has a zero direction")
        bones[name] = AsfBone(
            name=name,
            direction=direction / norm if norm > 0 else direction,
            length=length,
            axis_rad=np.asarray(b.get("axis", np.zeros(3)), dtype=np.float64) * to_rad,
            axis_order=str(b.get("axis_order", "XYZ")),
            dofs=tuple(b.get("dof", ())),  # type: ignore[arg-type]
            line=int(b["line"]),  # type: ignore[arg-type]
        )
    return bones


def _asf_children(hierarchy: list, bones: dict, path: str) -> dict[str, list[str]]:
    """Each bone's children from the ``:hierarchy`` lines (every name a bone, one parent each)."""
    children: dict[str, list[str]] = {}
    parent_of: dict[str, str] = {}
    for ln, toks in hierarchy:
        parent, kids = toks[0], toks[1:]
        for name in [parent, *kids]:
            if name != "root" and name not in bones:
                raise MotionFormatError(
                    f"{path}:{ln}: :hierarchy names {name!r}, which is not a bone of :bonedata "
                    f"(bones: {sorted(bones)})"
                )
        for kid in kids:
            if kid == "root" or kid in parent_of:
                raise MotionFormatError(f"{path}:{ln}: {kid!r} has more than one parent in :hierarchy")
            parent_of[kid] = parent
        children.setdefault(parent, []).extend(kids)
    return children


def parse_asf(text: str, *, source: str = "<string>") -> AsfSkeleton:
    """Parse ASF ``text`` (module docstring). Raises :class:`MotionFormatError`."""
    path = source
    section = ""
    units = {"length": 1.0, "angle": "deg"}
    root: dict[str, object] = {}
    bones_raw: list[dict[str, object]] = []
    current: dict[str, object] | None = None
    hierarchy: list[tuple[int, list[str]]] = []
    seen_sections: set[str] = set()
    for ln, raw in enumerate(text.splitlines(), start=1):
        line = _strip(raw)
        if not line:
            continue
        where = f"{path}:{ln}"
        toks = line.split()
        if line.startswith(":"):
            section = toks[0][1:].lower()
            seen_sections.add(section)
            if section in ("name", "version"):
                section = ""
            continue
        key = toks[0].lower()
        if section == "units":
            if key == "length":
                units["length"] = float(_numbers(toks[1:], 1, where, "':units length'")[0])
                if not units["length"] > 0:
                    raise MotionFormatError(f"{where}: ':units length' must be positive")
            elif key == "angle":
                if len(toks) < 2 or toks[1].lower() not in ("deg", "rad"):
                    raise MotionFormatError(f"{where}: ':units angle' must be 'deg' or 'rad'")
                units["angle"] = toks[1].lower()
        elif section == "root":
            _asf_root_line(key, toks, where, root)
        elif section == "bonedata":
            if key == "begin":
                current = {"line": ln}
            elif key == "end":
                if current is None:
                    raise MotionFormatError(f"{where}: 'end' without 'begin' in :bonedata")
                bones_raw.append(current)
                current = None
            elif current is None:
                raise MotionFormatError(f"{where}: {toks[0]!r} outside a begin/end block in :bonedata")
            else:
                _asf_bone_line(key, toks, where, current)
        elif section == "hierarchy":
            if key not in ("begin", "end"):  # the begin/end pair is optional
                hierarchy.append((ln, toks))
    if current is not None:
        raise MotionFormatError(
            f"{path}: a :bonedata block starting at line {current['line']} has no 'end'; the file is truncated"
        )
    for sec in ("root", "bonedata", "hierarchy"):
        if sec not in seen_sections:
            raise MotionFormatError(f"{path}: no ':{sec}' section; is this an ASF skeleton file?")

    to_rad = math.pi / 180.0 if units["angle"] == "deg" else 1.0
    bones = _asf_bones(bones_raw, to_rad, path)
    children = _asf_children(hierarchy, bones, path)
    asf = AsfSkeleton(
        source=path,
        metres_per_unit=METRES_PER_INCH / float(units["length"]),
        angle_unit=str(units["angle"]),
        root_order=tuple(root.get("order", ("tx", "ty", "tz", "rx", "ry", "rz"))),  # type: ignore[arg-type]
        root_axis_order=str(root.get("axis", "XYZ")),
        root_position=np.asarray(root.get("position", np.zeros(3)), dtype=np.float64),
        root_orientation_rad=np.asarray(root.get("orientation", np.zeros(3)), dtype=np.float64) * to_rad,
        bones=bones,
        children={k: tuple(v) for k, v in children.items()},
    )
    reached = asf.order()
    if len(reached) != len(set(reached)) or len(reached) != len(bones) + 1:
        unconnected = sorted(set(bones) - set(reached))
        raise MotionFormatError(
            f"{path}: the :hierarchy does not connect every bone to the root exactly once"
            + (f" (not connected: {unconnected})" if unconnected else " (it has a cycle)")
        )
    return asf


def load_asf(path: str | Path) -> AsfSkeleton:
    """Read and parse an ``.asf`` file."""
    return parse_asf(_read(Path(path), "ASF"), source=str(path))


def _read(p: Path, kind: str) -> str:
    try:
        return p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MotionFormatError(f"{p}: no such {kind} file; check the path") from None
    except OSError as exc:
        raise MotionFormatError(f"{p}: cannot read the {kind} file ({exc})") from None


def _amc_arrays(values: dict, lines_of: dict, n_values: dict, n_frames: int, path: str) -> dict[str, np.ndarray]:
    """Each bone's (N, dofs) values as numbers; a clear error naming the line of a token that is not
    a number or of a NaN / infinite value."""
    arrays: dict[str, np.ndarray] = {}
    for bone, rows in values.items():
        try:
            arr = np.array(rows, dtype=np.float64).reshape(n_frames, n_values[bone])
        except ValueError:
            for row, ln in zip(rows, lines_of[bone]):
                for t in row:
                    try:
                        float(t)
                    except ValueError:
                        raise MotionFormatError(f"{path}:{ln}: {t!r} is not a number") from None
            raise
        bad = ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            raise MotionFormatError(
                f"{path}:{lines_of[bone][int(np.argmax(bad))]}: NaN or infinite value for {bone!r}; the file is damaged"
            )
        arrays[bone] = arr
    return arrays


def parse_amc(
    text: str,
    asf: AsfSkeleton,
    *,
    name: str = "amc",
    source: str = "<string>",
    fps: float = CMU_AMC_FPS,
    allow_truncated: bool = False,
    joint_map=None,
) -> MotionClip:
    """Parse AMC ``text`` against the skeleton ``asf`` into a :class:`MotionClip` (module docstring).

    ``joint_map``: a :class:`.joint_map.JointMap` naming the bones where the names are not CMU's."""
    path = source
    n_values = {"root": len(asf.root_order)}
    n_values.update({b.name: len(b.dofs) for b in asf.bones.values() if b.dofs})
    values: dict[str, list[list[str]]] = {k: [] for k in n_values}
    lines_of: dict[str, list[int]] = {k: [] for k in n_values}
    angle_unit = asf.angle_unit
    raw_lines = text.splitlines()
    last_ln = max((i for i, l in enumerate(raw_lines, 1) if l.strip()), default=0)
    frame_number: int | None = None
    frame_line = 0
    n_frames = 0
    seen: set[str] = set()
    warnings: list[str] = []
    truncated_at: int | None = None

    def close_frame() -> bool:
        """Check the frame just read; False when it is incomplete."""
        return len(seen) == len(n_values)

    for ln, raw in enumerate(raw_lines, start=1):
        line = raw.strip()
        if not line or line[0] == "#":
            continue
        if line[0] == ":":
            kw = line.split()[0].upper()
            if kw == ":RADIANS":
                angle_unit = "rad"
            elif kw == ":DEGREES":
                angle_unit = "deg"
            continue
        toks = line.split()
        if len(toks) == 1 and toks[0].isdigit():
            if frame_number is not None and not close_frame():
                missing = sorted(set(n_values) - seen)
                raise MotionFormatError(
                    f"{path}:{frame_line}: AMC frame {frame_number} lacks values for {missing}; every frame "
                    "must list every bone that has dofs in the ASF"
                )
            num = int(toks[0])
            if frame_number is not None and num != frame_number + 1:
                raise MotionFormatError(
                    f"{path}:{ln}: AMC frame number {num} follows {frame_number}; frames must be consecutive"
                )
            frame_number, frame_line, seen = num, ln, set()
            n_frames += 1
            continue
        bone = toks[0]
        where = f"{path}:{ln}"
        if frame_number is None:
            raise MotionFormatError(f"{where}: bone values before the first frame number")
        if bone not in n_values:
            if bone in asf.bones:
                raise MotionFormatError(f"{where}: bone {bone!r} has no dof in the ASF but has values in the AMC")
            raise MotionFormatError(
                f"{where}: bone {bone!r} is not in the ASF skeleton {asf.source}; is this the subject's "
                f"ASF? Its bones: {sorted(asf.bones)}"
            )
        if bone in seen:
            raise MotionFormatError(f"{where}: bone {bone!r} appears twice in frame {frame_number}")
        if len(toks) - 1 != n_values[bone]:
            if ln == last_ln and len(toks) - 1 < n_values[bone]:
                truncated_at = ln
                break
            raise MotionFormatError(
                f"{where}: bone {bone!r} has {len(toks) - 1} values but its dofs in the ASF need {n_values[bone]}"
            )
        seen.add(bone)
        values[bone].append(toks[1:])
        lines_of[bone].append(ln)

    if frame_number is None:
        raise MotionFormatError(f"{path}: the AMC file has no frames")
    if not close_frame() or truncated_at is not None:
        msg = (
            f"{path}:{truncated_at or frame_line}: the last AMC frame ({frame_number}) is incomplete; "
            "the file is truncated"
        )
        if not allow_truncated:
            raise MotionFormatError(msg + " (re-download it, or load it with allow_truncated=True to drop that frame)")
        n_frames -= 1
        if n_frames == 0:
            raise MotionFormatError(msg + " and has no complete frame")
        for k in values:
            del values[k][n_frames:]
            del lines_of[k][n_frames:]
        warnings.append(msg + f"; kept the {n_frames} complete frames")

    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0
    arrays = _amc_arrays(values, lines_of, n_values, n_frames, path)
    return _build_clip(asf, arrays, n_frames, name=name, fps=fps, to_rad=to_rad, warnings=warnings, where=path,
                       joint_map=joint_map)


def _build_clip(
    asf: AsfSkeleton,
    arrays: dict[str, np.ndarray],
    n: int,
    *,
    name: str,
    fps: float,
    to_rad: float,
    warnings: list[str],
    where: str,
    joint_map=None,
) -> MotionClip:
    order = asf.order()
    index = {nm: i for i, nm in enumerate(order)}
    J = len(order)
    s = asf.metres_per_unit
    parents = [-1] + [0] * (J - 1)
    offsets = np.zeros((J, 3))
    end_offsets = np.full((J, 3), np.nan)
    offsets[0] = asf.root_position * s
    for parent, kids in asf.children.items():
        for kid in kids:
            parents[index[kid]] = index[parent]
            if parent != "root":
                pb = asf.bones[parent]
                offsets[index[kid]] = pb.direction * pb.length * s
    for nm, b in asf.bones.items():
        end_offsets[index[nm]] = b.direction * b.length * s
    skeleton, naming_notes = make_skeleton(
        joint_names=order,
        parents=parents,
        offsets_m=offsets,
        end_offsets_m=end_offsets,
        end_child=[-1] * J,
        conventions=ASF_CONVENTIONS,
        where=asf.source,
        joint_map=joint_map,
    )
    warnings = list(warnings) + list(naming_notes)

    R_local = np.empty((n, J, 3, 3))
    # root: C M C^-1 from the rotation values in :root order; translation values are the position
    root_vals = arrays["root"]
    rot_cols = [k for k, d in enumerate(asf.root_order) if d in _ROT_DOFS]
    rot_axes = "".join(_ROT_DOFS[asf.root_order[k]] for k in rot_cols)
    C = euler_to_matrix(asf.root_orientation_rad, asf.root_axis_order, intrinsic=False)
    M = euler_to_matrix(root_vals[:, rot_cols] * to_rad, rot_axes, intrinsic=False)
    R_local[:, 0] = C @ M @ C.T
    root_src = np.broadcast_to(asf.root_position, (n, 3)).copy()
    for k, d in enumerate(asf.root_order):
        if d in _ROOT_TRANS:
            root_src[:, _ROOT_TRANS[d]] = root_vals[:, k]
    for nm, b in asf.bones.items():
        C = euler_to_matrix(b.axis_rad, b.axis_order, intrinsic=False)
        if b.dofs:
            axes = "".join(_ROT_DOFS[d] for d in b.dofs)
            M = euler_to_matrix(arrays[nm] * to_rad, axes, intrinsic=False)
            R_local[:, index[nm]] = C @ M @ C.T
        else:
            R_local[:, index[nm]] = np.eye(3)
    return clip_from_rotations(
        name=name,
        fps=fps,
        skeleton=skeleton,
        R_local=R_local,
        root_position_source_m=root_src * s,
        warnings=warnings,
    )


def load_asf_amc(
    amc_path: str | Path,
    asf_path: str | Path,
    *,
    fps: float = CMU_AMC_FPS,
    allow_truncated: bool = False,
    joint_map=None,
) -> MotionClip:
    """Read an ``.amc`` motion with its ``.asf`` skeleton into a :class:`MotionClip` named after the AMC."""
    asf = load_asf(asf_path)
    amc = Path(amc_path)
    return parse_amc(
        _read(amc, "AMC"), asf, name=amc.stem, source=str(amc), fps=fps, allow_truncated=allow_truncated,
        joint_map=joint_map,
    )
