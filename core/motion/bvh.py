"""BVH (Biovision hierarchy) reader.

Format
------
``HIERARCHY`` then one ``ROOT`` block of nested ``JOINT`` / ``End Site`` blocks, each with an
``OFFSET x y z`` (its start relative to the parent, in the parent's rest frame) and, for
joints, ``CHANNELS n name...`` (any of ``X/Y/Zposition``, ``X/Y/Zrotation`` in any order,
each at most once). Then ``MOTION``, ``Frames: N``, ``Frame Time: dt`` and N lines of one
value per channel, in hierarchy order. Angles are degrees.

Rules this reader applies
-------------------------
- Rotations: ``R_local = R(c1) @ R(c2) @ R(c3)`` over a joint's rotation channels in file
  order (intrinsic), e.g. ``Zrotation Yrotation Xrotation`` gives ``Rz @ Ry @ Rx``.
- Position channels (normally only the root's) *replace* the OFFSET on their axes, as in
  Blender's importer: the root's position is its Xposition..Zposition values.
- The bone end of a joint is its End Site, else its only child; joints with several
  children and no End Site have no end.
- Length unit: BVH states none. With ``scale_m_per_unit`` given it is used; otherwise the
  skeleton is scaled so its T-pose stands ``standing_height_m`` tall (skull top to floor,
  :data:`~.clip.SOLE_OFFSET_M` under the lowest foot joint). The CMU conversion's unit is
  about 5.6 cm.
- Axes: y up in the file, converted to the z-up world by :data:`~.clip.R_WORLD_MOCAP`.
- Joint names: the CMU table (:data:`CMU_BVH`) when it fits, otherwise the body parts found by
  :mod:`core.body_naming` (Mixamo, LAFAN1, Bandai-Namco ``UpperArm_L``, 3ds Max ``Bip01 L
  UpperArm``, Motive ``LUArm``, Poser ``lShldr``, SMPL ``L_Shoulder`` ..., extra roots above the
  hips, twist bones, fingers), with a joint map (:mod:`.joint_map`) naming what it cannot find.
- Rest pose: one that does not stand upright (joint axes baked into the offsets, as in the
  Bandai-Namco files) is replaced by frame 0's pose (:func:`~.clip.upright_rest`); the points are
  the same, the local rotations are then relative to frame 0.
- ``fps = 1 / Frame Time``, snapped to the nearest integer when within 0.01 % (the CMU files
  print ``.0083333`` for 120 Hz).
- Damaged files raise :class:`MotionFormatError` naming the file and line: a value count that
  does not match CHANNELS, non-numeric or NaN/inf values, unknown channel names, zero frames,
  more frame lines than declared, and fewer (truncated), unless ``allow_truncated=True``,
  which keeps the complete frames and records a warning on the clip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MotionFormatError
from .mocap import (
    DEFAULT_STANDING_HEIGHT_M,
    SOLE_OFFSET_M,
    MotionClip,
    NamingConvention,
    PointRef,
    clip_from_rotations,
    R_WORLD_MOCAP,
)
from .skeleton_build import make_skeleton, upright_rest
from ..kin.so3 import euler_to_matrix

__all__ = ["load_bvh", "parse_bvh", "CMU_BVH", "BVH_CONVENTIONS"]

P = PointRef


def _sided(side: str) -> dict[str, tuple[PointRef, ...]]:
    """CMU BVH names of one side ('Left'/'Right'); ``s`` is the one-letter prefix (L/R)."""
    S, s, std = side, side[0], side.lower()
    return {
        f"{std}_shoulder": (P.start(f"{S}Arm"),),
        f"{std}_elbow": (P.start(f"{S}ForeArm"),),
        f"{std}_wrist": (P.start(f"{S}Hand"),),
        f"{std}_hand": (
            P.end(f"{s}Fingers"), P.end(f"{S}HandIndex1"), P.end(f"{S}FingerBase"), P.end(f"{S}Hand"),
        ),
        f"{std}_hip": (P.start(f"{S}UpLeg"),),
        f"{std}_knee": (P.start(f"{S}Leg"),),
        f"{std}_ankle": (P.start(f"{S}Foot"),),
        f"{std}_toe": (P.end(f"{S}ToeBase"), P.start(f"{S}ToeBase"), P.end(f"{S}Foot")),
    }


#: CMU BVH conversions (Hips, LowerBack, Spine, Spine1, Neck, Neck1, Head, LeftArm, ...).
#: ``chest`` is the middle of the Spine bone because in these files Spine1 coincides with the
#: neck base (the thorax has zero length); ``head_top`` is the Head's End Site.
CMU_BVH = NamingConvention(
    "cmu_bvh",
    {
        "pelvis": (P.start("Hips"),),
        "spine": (P.start("Spine"),),
        "chest": (P.mid("Spine"),),
        "neck": (P.start("Neck"),),
        "head": (P.mid("Head"), P.extrapolate("Head", 0.5)),
        "head_top": (P.end("Head"), P.extrapolate("Head", 1.0)),
        **_sided("Left"),
        **_sided("Right"),
    },
)

#: Conventions tried in order for BVH files.
BVH_CONVENTIONS: tuple[NamingConvention, ...] = (CMU_BVH,)

_CHANNELS = {
    "xposition": ("pos", 0), "yposition": ("pos", 1), "zposition": ("pos", 2),
    "xrotation": ("rot", "X"), "yrotation": ("rot", "Y"), "zrotation": ("rot", "Z"),
}


_KEYWORDS = {"ROOT", "JOINT", "OFFSET", "CHANNELS", "MOTION", "HIERARCHY"}


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: np.ndarray | None = None
    channels: list[str] = field(default_factory=list)
    end_offset: np.ndarray | None = None
    children: list[int] = field(default_factory=list)


def _tokens(lines: list[str], start: int):
    """Yield (token, line number 1-based) from ``lines[start:]`` with braces split off."""
    for i in range(start, len(lines)):
        for tok in lines[i].replace("{", " { ").replace("}", " } ").split():
            yield tok, i + 1


def _floats(values: list[str], where: str, what: str) -> np.ndarray:
    try:
        out = np.array([float(v) for v in values])
    except ValueError:
        raise MotionFormatError(f"{where}: {what} must be numbers, got {' '.join(values)!r}") from None
    if not np.all(np.isfinite(out)):
        raise MotionFormatError(f"{where}: {what} holds NaN or infinite values ({' '.join(values)})")
    return out


def _parse_hierarchy(lines: list[str], path: str) -> tuple[list[_Joint], int]:
    """Joints in file order and the index of the ``MOTION`` line."""
    toks = _tokens(lines, 0)

    def take(what: str) -> tuple[str, int]:
        try:
            return next(toks)
        except StopIteration:
            raise MotionFormatError(
                f"{path}: the file ends inside the HIERARCHY while expecting {what}; it is truncated"
            ) from None

    tok, ln = take("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        raise MotionFormatError(f"{path}:{ln}: a BVH file starts with HIERARCHY, found {tok!r}; is this a BVH file?")
    joints: list[_Joint] = []
    stack: list[int | str] = []  # joint index, or "end" for an End Site block
    pending: tuple[str, int, str] | None = None  # ("joint"/"end", line, name) awaiting "{"
    while True:
        tok, ln = take("a block or MOTION")
        key = tok.upper()
        where = f"{path}:{ln}"
        if pending is not None:
            naming = pending[0] == "joint" and not pending[2]  # a joint may be called 'Root'
            if tok != "{" and (tok == "}" or (key in _KEYWORDS and not naming)):
                raise MotionFormatError(f"{where}: expected '{{' to open the block started on line {pending[1]}")
            if tok != "{":
                if pending[0] == "joint":  # names with spaces: keep collecting until "{"
                    pending = (pending[0], pending[1], f"{pending[2]} {tok}".strip())
                continue
            kind, pln, name = pending
            pending = None
            if kind == "end":
                if not stack or stack[-1] == "end":
                    raise MotionFormatError(f"{path}:{pln}: an End Site must be inside a JOINT or ROOT block")
                stack.append("end")
                continue
            if not name:
                raise MotionFormatError(f"{path}:{pln}: a ROOT/JOINT needs a name")
            parent = -1 if not stack else stack[-1]
            assert parent != "end"
            joints.append(_Joint(name=name, parent=int(parent), line=pln))
            if parent != -1:
                joints[int(parent)].children.append(len(joints) - 1)
            stack.append(len(joints) - 1)
            continue
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and (stack or joints):
                raise MotionFormatError(
                    f"{where}: a second ROOT (or a ROOT inside a block); only single-skeleton BVH files are supported"
                )
            if key == "JOINT" and (not stack or stack[-1] == "end"):
                raise MotionFormatError(f"{where}: JOINT outside a ROOT/JOINT block")
            pending = ("joint", ln, "")
        elif key == "END":
            pending = ("end", ln, "")
        elif key == "SITE":
            raise MotionFormatError(f"{where}: 'Site' without 'End'")
        elif tok == "}":
            if not stack:
                raise MotionFormatError(f"{where}: unbalanced '}}'")
            stack.pop()
        elif key == "OFFSET":
            if not stack:
                raise MotionFormatError(f"{where}: OFFSET outside a block")
            vals = [take("an OFFSET value")[0] for _ in range(3)]
            off = _floats(vals, where, "OFFSET values")
            if stack[-1] == "end":
                parent_joint = joints[_innermost_joint(stack)]
                if parent_joint.end_offset is None:
                    parent_joint.end_offset = off
            else:
                joints[int(stack[-1])].offset = off
        elif key == "CHANNELS":
            if not stack or stack[-1] == "end":
                raise MotionFormatError(f"{where}: CHANNELS outside a ROOT/JOINT block")
            count_tok = take("the channel count")[0]
            if not count_tok.isdigit() or int(count_tok) > 6:
                raise MotionFormatError(f"{where}: CHANNELS needs a count from 0 to 6, got {count_tok!r}")
            names = [take("a channel name")[0] for _ in range(int(count_tok))]
            for nm in names:
                if nm.lower() not in _CHANNELS:
                    raise MotionFormatError(
                        f"{where}: unknown channel {nm!r}; valid channels are Xposition, Yposition, "
                        "Zposition, Xrotation, Yrotation, Zrotation"
                    )
            if len({n.lower() for n in names}) != len(names):
                raise MotionFormatError(f"{where}: repeated channel in {' '.join(names)}")
            joints[int(stack[-1])].channels = [n.lower() for n in names]
        elif key == "MOTION":
            if stack or not joints:
                raise MotionFormatError(f"{where}: MOTION before the HIERARCHY is complete (unbalanced braces?)")
            return joints, ln - 1
        else:
            raise MotionFormatError(
                f"{where}: unexpected {tok!r} in the HIERARCHY (expected ROOT, JOINT, End Site, OFFSET, "
                "CHANNELS, braces or MOTION)"
            )


def _innermost_joint(stack: list[int | str]) -> int:
    for item in reversed(stack):
        if item != "end":
            return int(item)
    raise AssertionError("End Site without joint")


def _header_value(line: str, key: str, path: str, ln: int) -> str:
    head, sep, value = line.partition(":")
    if not sep or head.strip().lower().replace(" ", "") != key.lower().replace(" ", ""):
        raise MotionFormatError(f"{path}:{ln}: expected '{key}: <value>' after MOTION, found {line.strip()!r}")
    return value.strip()


def _diagnose_frames(data_lines: list[tuple[int, str]], n_channels: int, path: str) -> None:
    """Raise the MotionFormatError for the first bad frame line."""
    for ln, text in data_lines:
        toks = text.split()
        if len(toks) != n_channels:
            raise MotionFormatError(
                f"{path}:{ln}: frame line has {len(toks)} values but the CHANNELS of the hierarchy "
                f"need {n_channels}; the file is damaged, re-export or re-download it"
            )
        for t in toks:
            try:
                float(t)
            except ValueError:
                raise MotionFormatError(f"{path}:{ln}: {t!r} is not a number; the file is damaged") from None


def _snap_fps(fps: float) -> float:
    nearest = round(fps)
    return float(nearest) if nearest > 0 and abs(fps - nearest) <= 1e-4 * fps else fps


def _motion_header(lines: list[str], motion_idx: int, path: str):
    """The MOTION section's 'Frames:' and 'Frame Time:' lines: (the non-empty lines after MOTION as
    (line number, text), the declared frame count, the frame time in s, the 'Frames:' line number)."""
    rest = [(i, ln) for i, ln in enumerate(lines[motion_idx + 1 :], start=motion_idx + 2) if ln.strip()]
    if len(rest) < 2:
        raise MotionFormatError(f"{path}: the MOTION section lacks 'Frames:' and 'Frame Time:'; the file is truncated")
    (ln_frames, l_frames), (ln_time, l_time) = rest[0], rest[1]
    frames_str = _header_value(l_frames, "Frames", path, ln_frames)
    time_str = _header_value(l_time, "Frame Time", path, ln_time)
    if not frames_str.isdigit():
        raise MotionFormatError(f"{path}:{ln_frames}: 'Frames:' needs a whole number, got {frames_str!r}")
    n_declared = int(frames_str)
    try:
        frame_time_s = float(time_str)
    except ValueError:
        frame_time_s = float("nan")
    if not (math.isfinite(frame_time_s) and frame_time_s > 0):
        raise MotionFormatError(
            f"{path}:{ln_time}: 'Frame Time:' must be a positive number of seconds, got {time_str!r}"
        )
    if n_declared == 0:
        raise MotionFormatError(f"{path}:{ln_frames}: the file declares 0 frames; there is no motion to load")
    return rest, n_declared, frame_time_s, ln_frames


def _frame_values(rest, joints, n_declared: int, ln_frames: int, allow_truncated: bool, path: str):
    """The frame lines as an (N, channels) array and the warnings (a truncated file's cut frames)."""
    n_channels = sum(len(j.channels) for j in joints)
    data_lines = rest[2:]
    warnings: list[str] = []
    if len(data_lines) > n_declared:
        raise MotionFormatError(
            f"{path}:{data_lines[n_declared][0]}: the file declares {n_declared} frames but has "
            f"{len(data_lines)} frame lines; fix the 'Frames:' line (line {ln_frames})"
        )
    if n_channels == 0:
        raise MotionFormatError(f"{path}: no joint has CHANNELS, so the frames hold no motion")
    cut_line = None
    if data_lines and len(data_lines[-1][1].split()) < n_channels:  # last line cut off: truncated
        cut_line = data_lines[-1][0]
        data_lines = data_lines[:-1]
    if len(data_lines) < n_declared:
        msg = (
            f"{path}: declares {n_declared} frames but holds only {len(data_lines)} complete frame lines"
            + ("" if cut_line is None else f" (line {cut_line} is cut off)")
            + "; the file is truncated"
        )
        if not allow_truncated:
            raise MotionFormatError(
                msg + " (re-download it, or load it with allow_truncated=True to keep the complete frames)"
            )
        if not data_lines:
            raise MotionFormatError(msg + " and has no complete frame")
        warnings.append(msg + f"; kept the {len(data_lines)} complete frames")
    n = len(data_lines)
    try:
        values = np.loadtxt([ln for _, ln in data_lines], dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        values = None
    if values is None or values.shape != (n, n_channels):
        _diagnose_frames(data_lines, n_channels, path)
        raise MotionFormatError(f"{path}: cannot read the frame data as {n} lines of {n_channels} numbers")
    bad = ~np.all(np.isfinite(values), axis=1)
    if bad.any():
        ln = data_lines[int(np.argmax(bad))][0]
        raise MotionFormatError(f"{path}:{ln}: frame holds NaN or infinite values; the file is damaged")
    return values, warnings


def _local_transforms(joints, values: np.ndarray):
    """Per joint and frame, at once: the local rotations (N, J, 3, 3) from the rotation channels in
    their order, the translations (N, J, 3) (the offsets, replaced by position channels) and which
    joints have position channels (J,)."""
    n, J = len(values), len(joints)
    R_local = np.empty((n, J, 3, 3))
    translation = np.broadcast_to(np.stack([j.offset for j in joints]), (n, J, 3)).copy()
    translated = np.zeros(J, dtype=bool)
    col = 0
    for k, j in enumerate(joints):
        rot_cols, rot_axes = [], ""
        for ch in j.channels:
            kind, axis = _CHANNELS[ch]
            if kind == "rot":
                rot_cols.append(col)
                rot_axes += str(axis)
            else:
                translation[:, k, int(axis)] = values[:, col]
                translated[k] = True
            col += 1
        R_local[:, k] = euler_to_matrix(np.deg2rad(values[:, rot_cols]), rot_axes, intrinsic=True)
    return R_local, translation, translated


def parse_bvh(
    text: str,
    *,
    name: str = "bvh",
    source: str = "<string>",
    scale_m_per_unit: float | None = None,
    standing_height_m: float = DEFAULT_STANDING_HEIGHT_M,
    allow_truncated: bool = False,
    joint_map=None,
) -> MotionClip:
    """Parse BVH ``text`` into a :class:`MotionClip` (rules in the module docstring).

    ``source`` names the file in error messages; ``joint_map`` (a :class:`.joint_map.JointMap`)
    names joints the detection cannot find. Raises :class:`MotionFormatError`.
    """
    path = source
    lines = text.splitlines()
    joints, motion_idx = _parse_hierarchy(lines, path)
    for j in joints:
        if j.offset is None:
            raise MotionFormatError(f"{path}:{j.line}: joint {j.name!r} has no OFFSET")

    rest, n_declared, frame_time_s, ln_frames = _motion_header(lines, motion_idx, path)
    values, warnings = _frame_values(rest, joints, n_declared, ln_frames, allow_truncated, path)
    R_local, translation, translated = _local_transforms(joints, values)
    J = len(joints)

    names = [j.name for j in joints]
    parents = [j.parent for j in joints]
    offsets = np.stack([j.offset for j in joints])
    end_offsets = np.stack([np.full(3, np.nan) if j.end_offset is None else j.end_offset for j in joints])
    end_child = [j.children[0] if j.end_offset is None and len(j.children) == 1 else -1 for j in joints]
    offsets, end_offsets, R_local, translation = upright_rest(
        names, parents, offsets, end_offsets, end_child, R_local, translation, R_WORLD_MOCAP, joint_map, path)
    skeleton, naming_notes = make_skeleton(
        joint_names=names,
        parents=parents,
        offsets_m=offsets,
        end_offsets_m=end_offsets,
        end_child=end_child,
        conventions=BVH_CONVENTIONS,
        where=path,
        joint_map=joint_map,
    )
    warnings.extend(naming_notes)
    if scale_m_per_unit is None:
        height_units = skeleton.standing_height()
        if not height_units > 0:
            raise MotionFormatError(
                f"{path}: the T-pose of this skeleton has no height (head_top not above the feet); "
                "pass scale_m_per_unit to load it"
            )
        scale = (standing_height_m - SOLE_OFFSET_M) / height_units
    else:
        scale = float(scale_m_per_unit)
        if not (math.isfinite(scale) and scale > 0):
            raise MotionFormatError(f"{path}: scale_m_per_unit must be a positive number, got {scale_m_per_unit!r}")
    skeleton = skeleton.scaled(scale)
    root = skeleton.root_index
    joint_translation_m = None
    if translated[[k for k in range(J) if k != root]].any():
        joint_translation_m = translation * scale
    return clip_from_rotations(
        name=name,
        fps=_snap_fps(1.0 / frame_time_s),
        skeleton=skeleton,
        R_local=R_local,
        root_position_source_m=translation[:, root] * scale,
        joint_translation_m=joint_translation_m,
        warnings=warnings,
    )


def load_bvh(
    path: str | Path,
    *,
    scale_m_per_unit: float | None = None,
    standing_height_m: float = DEFAULT_STANDING_HEIGHT_M,
    allow_truncated: bool = False,
    joint_map=None,
) -> MotionClip:
    """Read a ``.bvh`` file into a :class:`MotionClip` named after the file's stem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MotionFormatError(f"{p}: no such BVH file; check the path") from None
    except OSError as exc:
        raise MotionFormatError(f"{p}: cannot read the BVH file ({exc})") from None
    return parse_bvh(
        text,
        name=p.stem,
        source=str(p),
        scale_m_per_unit=scale_m_per_unit,
        standing_height_m=standing_height_m,
        allow_truncated=allow_truncated,
        joint_map=joint_map,
    )
