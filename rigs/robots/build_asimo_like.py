"""Writes ``asimo_like.urdf`` and ``asimo_like.xml``: one ASIMO-like humanoid in both formats.

Run: ``.venv/dev/bin/python rigs/robots/build_asimo_like.py`` (the two files are committed;
rerun after editing the table below).

A 1.27 m, 27-DOF humanoid of primitives (boxes, spheres, capsules): waist yaw, neck yaw and
pitch, per arm shoulder pitch / roll / yaw, elbow, wrist yaw and pitch, per leg hip yaw / roll
/ pitch, knee, ankle pitch and roll. x forward, y left, z up; the pelvis frame is 0.67 m above
the soles in the zero pose (legs straight, arms hanging). Limits are in the range of ASIMO's
published joint ranges; velocity limits (rad/s) and efforts (N m) are plausible for a 48 kg
robot (not ASIMO's exact figures). The URDF gives angles in radians; the MJCF uses
``<compiler angle="degree">``, default classes and ``fromto`` capsules, so the test that
loads both and compares them exercises both loaders.
"""
from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
D = math.degrees

WHITE = (0.92, 0.92, 0.92, 1.0)
DARK = (0.25, 0.25, 0.3, 1.0)

# link: (parent, joint name, joint type, origin xyz in the parent, axis, (lower, upper) rad,
#        velocity rad/s, effort N m, mass kg, geometry list)
# geometry: ("box", (sx, sy, sz) full size, centre xyz, rpy) | ("sphere", r, centre)
#           | ("capsule", r, from xyz, to xyz)
LINKS: dict[str, tuple] = {}


def _add(name, parent, joint, jtype, xyz, axis, limits, vel, eff, mass, geoms):
    LINKS[name] = (parent, joint, jtype, xyz, axis, limits, vel, eff, mass, geoms)


_add("pelvis", None, None, None, None, None, None, None, None, 6.0,
     [("box", (0.16, 0.24, 0.09), (0.0, 0.0, 0.015), (0, 0, 0), DARK)])
_add("torso", "pelvis", "waist_yaw", "revolute", (0, 0, 0.06), (0, 0, 1), (-0.79, 0.79), 3.0, 60, 12.0,
     [("box", (0.20, 0.26, 0.27), (-0.01, 0.0, 0.155), (0, 0, 0), WHITE),
      ("box", (0.12, 0.22, 0.22), (-0.16, 0.0, 0.17), (0, math.radians(10.0), 0), WHITE)])   # backpack
_add("neck", "torso", "neck_yaw", "revolute", (0, 0, 0.30), (0, 0, 1), (-1.4, 1.4), 4.0, 10, 0.3, [])
_add("head", "neck", "neck_pitch", "revolute", (0, 0, 0.03), (0, 1, 0), (-0.4, 0.6), 4.0, 10, 3.0,
     [("sphere", 0.11, (0.01, 0.0, 0.10), WHITE)])
for side, sy in (("left", 1.0), ("right", -1.0)):
    s = side
    _add(f"{s}_shoulder_pitch_link", "torso", f"{s}_shoulder_pitch", "revolute", (0, 0.17 * sy, 0.25), (0, 1, 0),
         (-3.1, 1.0), 5.0, 40, 0.4, [])
    _add(f"{s}_shoulder_roll_link", f"{s}_shoulder_pitch_link", f"{s}_shoulder_roll", "revolute",
         (0, 0.04 * sy, 0), (1, 0, 0), (-0.3, 2.8) if sy > 0 else (-2.8, 0.3), 5.0, 40, 0.6,
         [("sphere", 0.05, (0, 0, 0), DARK)])
    _add(f"{s}_upper_arm", f"{s}_shoulder_roll_link", f"{s}_shoulder_yaw", "revolute", (0, 0, 0), (0, 0, 1),
         (-1.6, 1.6), 5.0, 20, 1.5, [("capsule", 0.045, (0, 0, -0.18), (0, 0, -0.06), WHITE)])
    _add(f"{s}_forearm", f"{s}_upper_arm", f"{s}_elbow", "revolute", (0, 0, -0.22), (0, 1, 0),
         (-2.5, 0.0), 6.0, 30, 1.0, [("capsule", 0.04, (0, 0, -0.14), (0, 0, -0.04), WHITE)])
    _add(f"{s}_wrist_yaw_link", f"{s}_forearm", f"{s}_wrist_yaw", "revolute", (0, 0, -0.19), (0, 0, 1),
         (-1.6, 1.6), 6.0, 5, 0.1, [])
    _add(f"{s}_hand", f"{s}_wrist_yaw_link", f"{s}_wrist_pitch", "revolute", (0, 0, 0), (0, 1, 0),
         (-1.0, 1.0), 6.0, 5, 0.4, [("box", (0.04, 0.07, 0.10), (0, 0, -0.06), (0, 0, 0), DARK)])
    _add(f"{s}_hip_yaw_link", "pelvis", f"{s}_hip_yaw", "revolute", (0, 0.085 * sy, -0.06), (0, 0, 1),
         (-0.6, 0.8) if sy > 0 else (-0.8, 0.6), 5.0, 80, 0.5, [])
    _add(f"{s}_hip_roll_link", f"{s}_hip_yaw_link", f"{s}_hip_roll", "revolute", (0, 0, 0), (1, 0, 0),
         (-0.4, 0.8) if sy > 0 else (-0.8, 0.4), 5.0, 120, 0.5, [])
    _add(f"{s}_thigh", f"{s}_hip_roll_link", f"{s}_hip_pitch", "revolute", (0, 0, 0), (0, 1, 0),
         (-2.0, 0.5), 6.0, 150, 4.0, [("capsule", 0.06, (0, 0, -0.21), (0, 0, -0.07), WHITE)])
    _add(f"{s}_shank", f"{s}_thigh", f"{s}_knee", "revolute", (0, 0, -0.27), (0, 1, 0),
         (0.0, 2.4), 8.0, 150, 2.5, [("capsule", 0.05, (0, 0, -0.22), (0, 0, -0.04), WHITE)])
    _add(f"{s}_ankle_pitch_link", f"{s}_shank", f"{s}_ankle_pitch", "revolute", (0, 0, -0.27), (0, 1, 0),
         (-1.0, 0.7), 6.0, 80, 0.3, [])
    _add(f"{s}_foot", f"{s}_ankle_pitch_link", f"{s}_ankle_roll", "revolute", (0, 0, 0), (1, 0, 0),
         (-0.4, 0.4), 6.0, 40, 1.2, [("box", (0.22, 0.11, 0.04), (0.03, 0, -0.05), (0, 0, 0), DARK)])


def _f(v) -> str:
    return " ".join(f"{x:.10g}" for x in v)


def _inertia(mass, geoms):
    """Diagonal inertia (kg m^2) of a uniform box around the link's geometry (a plausible figure)."""
    if not geoms:
        return (mass * 1e-3,) * 3
    g = geoms[0]
    if g[0] == "box":
        sx, sy, sz = g[1]
    elif g[0] == "sphere":
        sx = sy = sz = 2 * g[1]
    else:
        sx = sy = 2 * g[1]
        sz = math.dist(g[2], g[3]) + 2 * g[1]
    return (mass * (sy * sy + sz * sz) / 12, mass * (sx * sx + sz * sz) / 12, mass * (sx * sx + sy * sy) / 12)


def _centre(g):
    if g[0] == "box" or g[0] == "sphere":
        return g[2]
    return tuple(0.5 * (a + b) for a, b in zip(g[2], g[3]))


def _depth_first() -> list[str]:
    """Link names parents first, children in table order: MJCF's body order, used for both files."""
    children: dict[str | None, list[str]] = {}
    for name, row in LINKS.items():
        children.setdefault(row[0], []).append(name)
    order: list[str] = []

    def walk(n):
        order.append(n)
        for c in children.get(n, []):
            walk(c)

    for top in children[None]:
        walk(top)
    return order


def urdf() -> str:
    out = ['<?xml version="1.0"?>',
           "<!-- Generated by build_asimo_like.py: an ASIMO-like 27-DOF humanoid of primitives. -->",
           '<robot name="asimo_like">']
    for name in _depth_first():
        parent, joint, jtype, xyz, axis, lim, vel, eff, mass, geoms = LINKS[name]
        out.append(f'  <link name="{name}">')
        ixx, iyy, izz = _inertia(mass, geoms)
        c = _centre(geoms[0]) if geoms else (0, 0, 0)
        out.append(f'    <inertial><origin xyz="{_f(c)}"/><mass value="{mass}"/>'
                   f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')
        for g in geoms:
            rgba = g[-1]
            if g[0] == "box":
                geo, org = f'<box size="{_f(g[1])}"/>', f'<origin xyz="{_f(g[2])}" rpy="{_f(g[3])}"/>'
            elif g[0] == "sphere":
                geo, org = f'<sphere radius="{g[1]}"/>', f'<origin xyz="{_f(g[2])}"/>'
            else:  # capsules of this rig run along z
                geo = f'<capsule radius="{g[1]}" length="{math.dist(g[2], g[3]):.10g}"/>'
                org = f'<origin xyz="{_f(_centre(g))}"/>'
            for tag in ("visual", "collision"):
                mat = f'<material name="c{name}"><color rgba="{_f(rgba)}"/></material>' if tag == "visual" else ""
                out.append(f"    <{tag}>{org}<geometry>{geo}</geometry>{mat}</{tag}>")
        out.append("  </link>")
        if parent is not None:
            out += [f'  <joint name="{joint}" type="{jtype}">',
                    f'    <parent link="{parent}"/>', f'    <child link="{name}"/>',
                    f'    <origin xyz="{_f(xyz)}" rpy="0 0 0"/>', f'    <axis xyz="{_f(axis)}"/>',
                    f'    <limit lower="{lim[0]}" upper="{lim[1]}" velocity="{vel}" effort="{eff}"/>',
                    "  </joint>"]
    out.append("</robot>")
    return "\n".join(out) + "\n"


def mjcf() -> str:
    children: dict[str | None, list[str]] = {}
    for name, row in LINKS.items():
        children.setdefault(row[0], []).append(name)
    out = ['<mujoco model="asimo_like">',
           "  <!-- Generated by build_asimo_like.py: the same robot as asimo_like.urdf. -->",
           '  <compiler angle="degree" autolimits="true"/>',
           "  <default>",
           '    <default class="asimo">',
           '      <joint type="hinge" damping="0.5" armature="0.01"/>',
           '      <geom contype="1" conaffinity="1" group="0" rgba="0.92 0.92 0.92 1"/>',
           '      <default class="limb">',
           '        <geom type="capsule"/>',
           "      </default>",
           '      <default class="dark">',
           '        <geom rgba="0.25 0.25 0.3 1"/>',
           "      </default>",
           "    </default>",
           "  </default>",
           "  <worldbody>",
           '    <geom name="floor" type="plane" size="5 5 0.1" pos="0 0 0"/>']

    def body(name, indent):
        parent, joint, jtype, xyz, axis, lim, vel, eff, mass, geoms = LINKS[name]
        pad = " " * indent
        pos = (0.0, 0.0, 0.67) if parent is None else xyz
        cls = ' childclass="asimo"' if parent is None else ""
        out.append(f'{pad}<body name="{name}" pos="{_f(pos)}"{cls}>')
        if parent is None:
            out.append(f'{pad}  <freejoint name="floating_base"/>')
        else:
            out.append(f'{pad}  <joint name="{joint}" axis="{_f(axis)}" range="{D(lim[0]):.10g} {D(lim[1]):.10g}" '
                       f'actuatorfrcrange="{-eff} {eff}"/>')
        ixx, iyy, izz = _inertia(mass, geoms)
        c = _centre(geoms[0]) if geoms else (0, 0, 0)
        out.append(f'{pad}  <inertial pos="{_f(c)}" mass="{mass}" diaginertia="{ixx:.6g} {iyy:.6g} {izz:.6g}"/>')
        for g in geoms:
            dark = g[-1] == DARK
            klass = ' class="dark"' if dark else ""
            if g[0] == "box":
                half = tuple(0.5 * s for s in g[1])
                rot = f' euler="{_f(D(a) for a in g[3])}"' if any(g[3]) else ""
                out.append(f'{pad}  <geom type="box" size="{_f(half)}" pos="{_f(g[2])}"{rot}{klass}/>')
            elif g[0] == "sphere":
                out.append(f'{pad}  <geom type="sphere" size="{g[1]}" pos="{_f(g[2])}"{klass}/>')
            else:
                out.append(f'{pad}  <geom class="{"dark" if dark else "limb"}" size="{g[1]}" '
                           f'fromto="{_f(g[2])} {_f(g[3])}"{" type=" + chr(34) + "capsule" + chr(34) if dark else ""}/>')
        for c in children.get(name, []):
            body(c, indent + 2)
        out.append(f"{pad}</body>")

    body("pelvis", 4)
    out.append("  </worldbody>")
    out.append("  <custom>")
    for name, row in LINKS.items():
        if row[1] is not None:
            out.append(f'    <numeric name="velocity_limit:{row[1]}" data="{row[6]}"/>')
    out.append("  </custom>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


def main() -> None:
    (HERE / "asimo_like.urdf").write_text(urdf())
    (HERE / "asimo_like.xml").write_text(mjcf())
    n = sum(1 for r in LINKS.values() if r[1] is not None)
    print(f"wrote asimo_like.urdf and asimo_like.xml: {len(LINKS)} links, {n} joints")


if __name__ == "__main__":
    main()
