"""ASF/AMC reader: real CMU subject 02, synthetic files with exact answers, malformed files."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depth_mocap.core.errors import MotionFormatError
from depth_mocap.core.motion import (
    R_WORLD_MOCAP,
    SOLE_OFFSET_M,
    STANDARD_INDEX,
    find_asf_for_amc,
    heading_yaw_rad,
    load_motion,
)
from depth_mocap.core.motion.asf_amc import parse_amc, parse_asf

FEET = [STANDARD_INDEX[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
INCH = 0.0254


@pytest.fixture(scope="module")
def cmu(cmu_takes):
    return cmu_takes


@pytest.fixture(scope="module")
def clip_0201(cmu):
    return load_motion(cmu / "02_01.amc")  # finds 02.asf by itself


# ------------------------------------------------------------------------------------------
# synthetic CMU-named skeleton: arms along +-x, legs down, spine up, feet forward (+z)
# ------------------------------------------------------------------------------------------


def _side(s, sign):
    return [  # name, direction, length, dofs
        (f"{s}hipjoint", (sign, 0, 0), 1.0, ""),
        (f"{s}femur", (0, -1, 0), 4.0, "rx ry rz"),
        (f"{s}tibia", (0, -1, 0), 4.0, "rx"),
        (f"{s}foot", (0, 0, 1), 1.5, "rx rz"),
        (f"{s}toes", (0, 0, 1), 0.5, "rx"),
        (f"{s}clavicle", (sign, 0, 0), 1.5, "ry rz"),
        (f"{s}humerus", (sign, 0, 0), 2.0, "rx ry rz"),
        (f"{s}radius", (sign, 0, 0), 2.0, "rx"),
        (f"{s}wrist", (sign, 0, 0), 1.0, "ry"),
        (f"{s}hand", (sign, 0, 0), 0.5, "rx rz"),
        (f"{s}fingers", (sign, 0, 0), 0.5, "rx"),
    ]


BONES = _side("l", 1) + _side("r", -1) + [
    (n, (0, 1, 0), 1.0, "rx ry rz") for n in ("lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head")
]
HIERARCHY = """root lhipjoint rhipjoint lowerback
lhipjoint lfemur
lfemur ltibia
ltibia lfoot
lfoot ltoes
rhipjoint rfemur
rfemur rtibia
rtibia rfoot
rfoot rtoes
lowerback upperback
upperback thorax
thorax lowerneck lclavicle rclavicle
lowerneck upperneck
upperneck head
lclavicle lhumerus
lhumerus lradius
lradius lwrist
lwrist lhand
lhand lfingers
rclavicle rhumerus
rhumerus rradius
rradius rwrist
rwrist rhand
rhand rfingers"""


def make_asf(*, axes=None, dofs=None, length_unit="1.0", angle="deg", root_order="TX TY TZ RX RY RZ", drop=(),
             hierarchy=HIERARCHY):
    axes, dofs = axes or {}, dofs or {}
    out = [":version 1.10", ":name test", ":units", "  mass 1.0", f"  length {length_unit}", f"  angle {angle}",
           ":documentation", "  synthetic", ":root", f"   order {root_order}", "   axis XYZ",
           "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for i, (name, direction, length, dof) in enumerate(BONES, start=1):
        if name in drop:
            continue
        dof = dofs.get(name, dof)
        out += ["  begin", f"     id {i}", f"     name {name}", "     direction {} {} {}".format(*direction),
                f"     length {length}", f"     axis {axes.get(name, '0 0 0 XYZ')}"]
        if dof:
            out += [f"    dof {dof}", "    limits " + "\n           ".join(["(-180.0 180.0)"] * len(dof.split()))]
        out.append("  end")
    out += [":hierarchy", "  begin", *("    " + ln for ln in hierarchy.splitlines()), "  end"]
    return "\r\n".join(out) + "\r\n"  # CRLF, like the CMU files


def make_amc(frames, *, dofs=None, header=(":FULLY-SPECIFIED", ":DEGREES"), root=(0.0, 20.0, 0.0, 0.0, 0.0, 0.0)):
    """``frames``: list of {bone: values}; missing bones get zeros, root gets ``root``."""
    dofs = dofs or {}
    out = ["# synthetic", *header]
    for k, fr in enumerate(frames, start=1):
        out.append(str(k))
        out.append("root " + " ".join(str(v) for v in fr.get("root", root)))
        for name, _, _, dof in BONES:
            n = len(dofs.get(name, dof).split())
            if n:
                vals = fr.get(name, [0.0] * n)
                out.append(name + " " + " ".join(str(v) for v in vals))
    return "\n".join(out) + "\n"


def parse(frames, *, asf_kw=None, amc_kw=None, **kw):
    asf = parse_asf(make_asf(**(asf_kw or {})), source="t.asf")
    return parse_amc(make_amc(frames, **(amc_kw or {})), asf, source="t.amc", **kw)


def start(clip, name):
    return clip.positions_m[:, clip.joint_names.index(name)]


# ------------------------------------------------------------------------------------------
# real data
# ------------------------------------------------------------------------------------------


def test_cmu_0201_header(clip_0201):
    c = clip_0201
    assert c.n_frames == 343 and c.fps == 120.0 and c.name == "02_01"
    assert len(c.joint_names) == 31 and c.joint_names[0] == "root" and c.parents[0] == -1
    assert c.skeleton.convention == "cmu_asf"
    assert all(p < j for j, p in enumerate(c.parents))
    for arr in (c.local_quat_wxyz, c.positions_m, c.standard_positions_m, c.root_position_m):
        assert np.all(np.isfinite(arr))


@pytest.mark.parametrize("take,frames", [("02_05.amc", 1854), ("02_10.amc", 2645), ("02_03.amc", 173)])
def test_cmu_other_takes(cmu, take, frames):
    c = load_motion(cmu / take, asf=cmu / "02.asf")
    assert c.n_frames == frames and c.warnings == ()
    assert np.all(np.isfinite(c.standard_positions_m))


def test_cmu_units_and_height(clip_0201):
    c = clip_0201
    femur = np.linalg.norm(start(c, "ltibia") - start(c, "lfemur"), axis=-1)
    np.testing.assert_allclose(femur, 7.59371 / 0.45 * INCH, rtol=1e-9)  # ASF length 0.45 -> inches -> m
    s = c.standard_positions_m
    height = s[:10, STANDARD_INDEX["head_top"], 2] - s[:10][:, FEET, 2].min(axis=1) + SOLE_OFFSET_M
    print(f"02_01 height over the first frames: {height.min():.3f}..{height.max():.3f} m; "
          f"T-pose standing height {c.skeleton.standing_height() + SOLE_OFFSET_M:.3f} m")
    assert np.all((height > 1.5) & (height < 2.0))
    assert 1.5 < c.skeleton.standing_height() + SOLE_OFFSET_M < 2.0
    assert np.all(np.abs(s[:10][:, FEET, 2].min(axis=1)) < 0.1)  # feet near the floor


def test_cmu_bone_lengths_constant(clip_0201):
    c = clip_0201
    par = np.array(c.parents[1:])
    lengths = np.linalg.norm(c.positions_m[:, 1:] - c.positions_m[:, par], axis=-1)
    assert np.abs(lengths - lengths[0]).max() < 1e-9


def test_cmu_subject_left_and_anatomy(clip_0201):
    """Feet point along the hip-derived heading, knees bend backward, elbows forward.

    The elbow test fails if the ASF ``axis`` Euler order is read the wrong way round.
    """
    s = clip_0201.standard_positions_m
    i = STANDARD_INDEX
    yaw = heading_yaw_rad(s)
    fwd = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    left_axis = np.cross([0.0, 0.0, 1.0], fwd)

    def angle(u, v):
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    for side in ("left", "right"):
        foot = s[:, i[f"{side}_toe"]] - s[:, i[f"{side}_ankle"]]
        foot[:, 2] = 0
        assert np.median(np.sum(foot * fwd, -1) / np.linalg.norm(foot, axis=-1)) > 0.8
        thigh = s[:, i[f"{side}_knee"]] - s[:, i[f"{side}_hip"]]
        shank = s[:, i[f"{side}_ankle"]] - s[:, i[f"{side}_knee"]]
        bent = angle(thigh, shank) > 25
        assert bent.sum() > 50 and (np.sum(np.cross(thigh, shank) * left_axis, -1)[bent] > 0).mean() > 0.95
        upper = s[:, i[f"{side}_elbow"]] - s[:, i[f"{side}_shoulder"]]
        fore = s[:, i[f"{side}_wrist"]] - s[:, i[f"{side}_elbow"]]
        ebent = angle(upper, fore) > 40
        assert ebent.sum() > 50 and (np.sum(np.cross(upper, fore) * left_axis, -1)[ebent] < 0).mean() > 0.95
    assert np.all(np.sum((s[:, i["left_hip"]] - s[:, i["right_hip"]]) * left_axis, -1) > 0)


def test_find_asf_for_real_take(cmu):
    assert find_asf_for_amc(cmu / "02_07.amc").name == "02.asf"


# ------------------------------------------------------------------------------------------
# synthetic files with exact answers
# ------------------------------------------------------------------------------------------


def test_bone_rotated_90_degrees_gives_exact_position():
    c = parse([{"lhumerus": [0.0, 0.0, 90.0]}])
    d = start(c, "lradius")[0] - start(c, "lhumerus")[0]
    np.testing.assert_allclose(d, [0.0, 0.0, 2.0 * INCH], atol=1e-15)  # (2,0,0) -> file (0,2,0) -> world z
    # rest geometry: root at file (0, 20, 0) inches -> world z = 20 in; left shoulder 1.5 in right of the thorax end
    np.testing.assert_allclose(c.root_position_m[0], [0, 0, 20 * INCH], atol=1e-15)
    np.testing.assert_allclose(start(c, "lhumerus")[0], [1.5 * INCH, 0, 23 * INCH], atol=1e-15)
    np.testing.assert_allclose(c.standard_positions_m[0, STANDARD_INDEX["left_hand"]],
                               start(c, "lhumerus")[0] + [0, 0, 6 * INCH], atol=1e-15)


def test_axis_frame_C_M_Cinv():
    """``axis 0 0 90``: rx turns about the bone frame's x axis, which is the file's y axis."""
    c = parse([{"lhumerus": [90.0, 0.0, 0.0]}], asf_kw={"axes": {"lhumerus": "0 0 90 XYZ"}})
    d = start(c, "lradius")[0] - start(c, "lhumerus")[0]
    np.testing.assert_allclose(d, R_WORLD_MOCAP @ [0.0, 0.0, -2.0 * INCH], atol=1e-15)


@pytest.mark.parametrize("axis", ["30 -40 75 XYZ", "180 -30 -90 XYZ", "10 20 30 ZYX", "-90 45 5 YXZ"])
@pytest.mark.parametrize("dof", ["rx ry rz", "rz rx", "ry"])
def test_euler_orders_are_extrinsic(axis, dof):
    vals = [25.0, -60.0, 40.0][: len(dof.split())]
    asf_kw = {"axes": {"lhumerus": axis}, "dofs": {"lhumerus": dof}}
    c = parse([{"lhumerus": vals}], asf_kw=asf_kw, amc_kw={"dofs": {"lhumerus": dof}})
    a = axis.split()
    order = a[3].lower()
    C = Rotation.from_euler(order, [float(x) for x in a[:3]], degrees=True).as_matrix()  # lower case: extrinsic
    M = Rotation.from_euler("".join(d[1] for d in dof.split()), vals, degrees=True).as_matrix().reshape(3, 3)
    L = C @ M @ C.T
    d = start(c, "lradius")[0] - start(c, "lhumerus")[0]
    np.testing.assert_allclose(d, R_WORLD_MOCAP @ L @ [2.0 * INCH, 0, 0], atol=1e-14)
    q = c.local_quat_wxyz[0, c.joint_names.index("lhumerus")]
    xyzw = Rotation.from_matrix(L).as_quat()
    assert abs(abs(np.dot(q, [xyzw[3], *xyzw[:3]])) - 1.0) < 1e-12


def test_root_order_units_and_radians():
    frames = [{"root": (0.2, 0.3, 1.0, 0.5, 10.0, -2.0)}]  # ry tz ty rx tx rz, per the :root order
    c = parse(frames, asf_kw={"root_order": "RY TZ TY RX TX RZ", "length_unit": "0.5", "angle": "rad"},
              amc_kw={"header": (":FULLY-SPECIFIED",)})
    s = INCH / 0.5  # ':units length 0.5': one unit is 2 inches
    np.testing.assert_allclose(c.root_position_m[0], R_WORLD_MOCAP @ [10.0 * s, 1.0 * s, 0.3 * s], atol=1e-15)
    R = Rotation.from_euler("yxz", [0.2, 0.5, -2.0]).as_matrix()  # applied in the listed order
    W = R_WORLD_MOCAP @ R
    d = start(c, "lowerback")[0] - c.root_position_m[0]
    np.testing.assert_allclose(d, 0.0, atol=1e-15)
    d = start(c, "upperback")[0] - start(c, "lowerback")[0]
    np.testing.assert_allclose(d, W @ [0, 1.0 * s, 0], atol=1e-15)


def test_amc_radians_header_overrides_asf_degrees():
    c = parse([{"lhumerus": [0.0, 0.0, np.pi / 2]}], amc_kw={"header": (":FULLY-SPECIFIED", ":RADIANS")})
    d = start(c, "lradius")[0] - start(c, "lhumerus")[0]
    np.testing.assert_allclose(d, [0.0, 0.0, 2.0 * INCH], atol=1e-15)


def test_standard_mapping_of_synthetic_skeleton():
    c = parse([{}])
    s = {n: c.standard_positions_m[0, i] / INCH for n, i in STANDARD_INDEX.items()}
    np.testing.assert_allclose(s["pelvis"], [0, 0, 20], atol=1e-12)
    np.testing.assert_allclose(s["spine"], [0, 0, 21], atol=1e-12)  # upperback start
    np.testing.assert_allclose(s["chest"], [0, 0, 22], atol=1e-12)  # thorax start
    np.testing.assert_allclose(s["neck"], [0, 0, 23], atol=1e-12)  # lowerneck start
    np.testing.assert_allclose(s["head"], [0, 0, 25.5], atol=1e-12)  # head middle
    np.testing.assert_allclose(s["head_top"], [0, 0, 26], atol=1e-12)  # head end
    np.testing.assert_allclose(s["left_wrist"], [5.5, 0, 23], atol=1e-12)  # lwrist start
    np.testing.assert_allclose(s["left_hand"], [7.5, 0, 23], atol=1e-12)  # lfingers end
    np.testing.assert_allclose(s["right_hip"], [-1, 0, 20], atol=1e-12)
    np.testing.assert_allclose(s["right_ankle"], [-1, 0, 12], atol=1e-12)
    np.testing.assert_allclose(s["right_toe"], [-1, -2, 12], atol=1e-12)  # forward = file +z = world -y


def test_find_asf_rules(tmp_path):
    (tmp_path / "07_02.amc").write_text("")
    (tmp_path / "07.asf").write_text("")
    (tmp_path / "0.asf").write_text("")  # "0" is not followed by a separator in "07_02"
    assert find_asf_for_amc(tmp_path / "07_02.amc").name == "07.asf"
    (tmp_path / "07_02.asf").write_text("")
    assert find_asf_for_amc(tmp_path / "07_02.amc").name == "07_02.asf"  # exact stem wins
    (tmp_path / "07_02.asf").unlink()
    (tmp_path / "07-x.asf").write_text("")
    (tmp_path / "07_02-x.amc").write_text("")
    (tmp_path / "07_02.asf").write_text("")
    with pytest.raises(MotionFormatError, match="several .asf files"):
        find_asf_for_amc(tmp_path / "07_02-x.amc")


# ------------------------------------------------------------------------------------------
# malformed files
# ------------------------------------------------------------------------------------------


def _files(tmp_path, asf_text=None, amc_text=None, stem="05_01"):
    (tmp_path / "05.asf").write_text(make_asf() if asf_text is None else asf_text)
    amc = tmp_path / f"{stem}.amc"
    amc.write_text(make_amc([{}, {}, {}]) if amc_text is None else amc_text)
    return amc


def test_load_motion_finds_asf(tmp_path):
    c = load_motion(_files(tmp_path))
    assert c.n_frames == 3 and c.name == "05_01" and c.fps == 120.0


def test_amc_bone_not_in_asf(tmp_path):
    amc = make_amc([{}, {}]).replace("lradius 0.0", "lelbow 0.0")
    with pytest.raises(MotionFormatError, match=r"05_01\.amc:\d+: bone 'lelbow' is not in the ASF"):
        load_motion(_files(tmp_path, amc_text=amc))


def test_amc_wrong_value_count(tmp_path):
    lines = make_amc([{}, {}, {}]).splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("lfemur"))
    lines[k] += " 1.0"
    with pytest.raises(MotionFormatError, match=rf"05_01\.amc:{k + 1}: bone 'lfemur' has 4 values .* need 3"):
        load_motion(_files(tmp_path, amc_text="\n".join(lines)))


@pytest.mark.parametrize("bad", ["nan", "x1"])
def test_amc_bad_value_names_the_line(tmp_path, bad):
    lines = make_amc([{}, {}, {}]).splitlines()
    k = [i for i, ln in enumerate(lines) if ln.startswith("thorax")][1]
    lines[k] = f"thorax 0 {bad} 0"
    with pytest.raises(MotionFormatError, match=rf"05_01\.amc:{k + 1}:"):
        load_motion(_files(tmp_path, amc_text="\n".join(lines)))


def test_amc_truncated(tmp_path):
    text = make_amc([{}, {}, {}])
    cut = text[: text.rindex("ltibia")]  # the last frame loses its last bones
    amc = _files(tmp_path, amc_text=cut)
    with pytest.raises(MotionFormatError, match=r"last AMC frame \(3\) is incomplete.*truncated.*allow_truncated"):
        load_motion(amc)
    c = load_motion(amc, allow_truncated=True)
    assert c.n_frames == 2 and "truncated" in c.warnings[0]
    cut_mid_line = text.rstrip().rsplit(" ", 1)[0]  # the last value of the last line cut off
    c = load_motion(_files(tmp_path, amc_text=cut_mid_line), allow_truncated=True)
    assert c.n_frames == 2


def test_amc_frame_lacking_a_bone_and_frame_numbers(tmp_path):
    lines = make_amc([{}, {}, {}]).splitlines()
    k = [i for i, ln in enumerate(lines) if ln.startswith("head ")][0]
    with pytest.raises(MotionFormatError, match=r"AMC frame 1 lacks values for \['head'\]"):
        load_motion(_files(tmp_path, amc_text="\n".join(lines[:k] + lines[k + 1:])))
    text = make_amc([{}, {}, {}]).replace("\n2\n", "\n5\n")
    with pytest.raises(MotionFormatError, match="frame number 5 follows 1"):
        load_motion(_files(tmp_path, amc_text=text))
    with pytest.raises(MotionFormatError, match="has no frames"):
        load_motion(_files(tmp_path, amc_text="# nothing\n:FULLY-SPECIFIED\n"))


def test_missing_asf(tmp_path):
    amc = tmp_path / "09_01.amc"
    amc.write_text(make_amc([{}]))
    with pytest.raises(MotionFormatError, match=r"no skeleton file found.*pass asf="):
        load_motion(amc)
    with pytest.raises(MotionFormatError, match="no such ASF file"):
        load_motion(amc, asf=tmp_path / "09.asf")
    with pytest.raises(MotionFormatError, match="an .asf holds only a skeleton"):
        load_motion(tmp_path / "09.asf")
    with pytest.raises(MotionFormatError, match="no such AMC file"):
        load_motion(tmp_path / "10_01.amc")


@pytest.mark.parametrize(
    "mutate,pattern",
    [
        (lambda t: t.replace(":hierarchy", ":hierarchx"), "no ':hierarchy' section"),
        (lambda t: t.replace("lfemur ltibia", "lfemur lshin"), "names 'lshin', which is not a bone"),
        (lambda t: t.replace("lhipjoint lfemur", "lhipjoint"),
         r"not connected: \['lfemur', 'lfoot', 'ltibia', 'ltoes'\]"),
        (lambda t: t.replace("rfemur rtibia", "rfemur rtibia ltibia"), "more than one parent"),
        (lambda t: t.replace("dof rx ry rz", "dof rx ty rz", 1), "translation/length dof 'ty'"),
        (lambda t: t.replace("dof rx ry rz", "dof rx rw rz", 1), "unknown dof 'rw'"),
        (lambda t: t.replace("angle deg", "angle grad"), "must be 'deg' or 'rad'"),
        (lambda t: t.replace("axis 0 0 0 XYZ", "axis 0 0 0 XXZ", 1), "permutation of XYZ"),
        (lambda t: t.replace("direction 1 0 0", "direction 1 zero 0", 1), "'direction' needs 3 numbers"),
        (lambda t: t[: t.rindex("  end", 0, t.index(":hierarchy"))], "no 'end'"),
    ],
)
def test_malformed_asf(tmp_path, mutate, pattern):
    with pytest.raises(MotionFormatError, match=pattern):
        load_motion(_files(tmp_path, asf_text=mutate(make_asf())))


def test_unknown_bone_naming(tmp_path):
    asf = make_asf().replace("lhumerus", "lupperarm")
    amc = make_amc([{}]).replace("lhumerus", "lupperarm")
    with pytest.raises(MotionFormatError) as err:
        load_motion(_files(tmp_path, asf_text=asf, amc_text=amc))
    msg = str(err.value)
    assert "unknown joint naming" in msg and "left_shoulder" in msg and "lupperarm" in msg and "cmu_asf" in msg
