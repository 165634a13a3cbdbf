"""Named, deterministic test scenarios for the key-point detector, built from CMU takes.

Each builder returns a :class:`Scenario`: the motion (already cut from its take and resampled to
the clip's rate), the :class:`SimulationConfig` to render it with, and what happens when
(``event_frames``, measured on the motion with the situation tests below). A scenario unpacks
as ``config, motion = crossing_legs()``; :meth:`Scenario.to_clip` / :func:`write_scenario`
render it into a canonical clip folder with ground truth.

Situations are measured on the standard joint positions (world, z up) in the *camera's* body
frame: the subject's left / forward / up axes at the heading of the motion's first frame
(the camera faces that heading, ``SimulationConfig.yaw_deg = 0``), centred on the chest:

- :func:`feet_crossed`: the left ankle lies right of the right ankle (seen from the camera);
- :func:`wrists_crossed_in_front`: the left wrist lies right of the right wrist, both at least
  8 cm in front of the chest centre and below the neck;
- :func:`wrist_behind_torso`: a wrist at least 6 cm behind the chest centre and within 15 cm
  of the midline sideways (behind the back, hidden by the torso);
- :func:`hands_over_head_together`: both wrists above the top of the head and under 12 cm apart;
- :func:`akimbo`: both hands on the hips, elbows out;
- :func:`trunk_lean_deg`: the angle of the pelvis-to-neck line from upright.

What the eleven CMU takes in ``../shared/data/mocap/cmu`` contain (measured with these tests over
every window of 1.5-2 s whose heading stays within 35-40 degrees of its start, so the camera keeps
seeing the front): crossed feet only as walking's mid-stride pass (02_01 / 02_02 put one ankle
past the other by at most 4 cm; 02_05 / 02_07 / 02_08 cross them by up to 17 cm, but only inside
70-140 degree turns); crossed wrists in front only during 105-120 degree turns (02_07 frames
1532-1599 and 1801-1850 at 120 Hz); a wrist behind the back only in passing (28 frames of 01_01's
window from frame 1160, while the subject moves at 0.7 m/s); both hands together over the head
never (02_07 frames 68-121 raise a sword with both wrists up to 7 cm above the head centre, but
19 cm apart). Those four situations are therefore *synthesised* by editing a real take
(:func:`edit_limb`): two-bone inverse kinematics gives the wanted elbow / knee and wrist /
ankle positions, the shoulder (hip) and elbow (knee) local rotations of the source skeleton
are turned by the smallest rotations that aim the bones there, slerped with the original
rotations by a smooth weight, and forward kinematics recomputes every joint, so bone lengths
and the rest of the body stay those of the real take.

Take windows (frame numbers at the take's 120 Hz):

- base for the synthesised limb edits: 02_10 ("wash self") frames 2190-2550, the calmest 3 s of
  the eleven takes (pelvis within 3 cm, heading within 16 degrees; left arm hanging, right hand
  near the face; the arm-behind-the-back scenario runs on to frame 2610 to see the hand return);
- hands over head: 02_07 ("swordplay") frames 0-300, edited while the real sword raise lifts
  the wrists (frames ~40-140);
- second person: subject 02_05 ("punch / strike") frames 210-570 (pelvis within 5 cm, turning
  65 degrees), second person 02_01 ("walk") from frame 0, turned to walk across the view behind;
- cluttered room: 02_09 ("wash self") frames 240-600 (pelvis within 15 cm, turning 50 degrees);
- starts mid motion: 02_07 frames 180-450, starting mid-swing with the arms low in front, no T-pose;
- deep forward bend: 02_10 frames 0-400, bending down to a suitcase and up again, facing the camera;
- single frames: :data:`SINGLE_FRAME_POSES`, nine frames of 02_01, 02_03, 02_04, 02_05, 02_06 (two),
  02_07, 02_09 and 01_01.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Generator, Iterator

import numpy as np

from ..errors import ConfigError
from ..motion import STANDARD_INDEX, MotionClip, forward_kinematics, heading_yaw_rad, load_motion, \
    standard_positions
from ..kin.so3 import quat_wxyz_to_matrix
from ..progress import drain
from ..frames import look_at_T_world_cam
from .body import BodyShape, estimate_source_height_m
from .scene import SceneConfig, SecondPerson
from .motion_edit import _ramp, edit_limb
from .simulate import SimulationConfig, SimulationFrame, SimulationResult, place_people, simulate_to_clip
from .situations import (_span, akimbo, body_axes, feet_crossed, hands_over_head_together, trunk_lean_deg,
                         wrist_behind_torso, wrists_crossed_in_front)

__all__ = [
    "Scenario", "SCENARIO_NAMES", "CMU_DIR_ENV", "cmu_dir", "cmu_motion", "cmu_window", "build_scenario",
    "write_scenario", "SINGLE_FRAME_POSES", "edit_limb", "body_axes", "feet_crossed", "wrists_crossed_in_front", "wrist_behind_torso",
    "hands_over_head_together", "crossing_legs", "arms_crossing_in_front", "arm_behind_back_reappears",
    "hands_over_head_touching", "akimbo", "hands_on_hips",
    "second_person_behind", "two_people_crossing", "three_people_crossing",
    "person_stops_in_front",
    "cluttered_room_with_floor", "starts_mid_motion",
    "deep_forward_bend", "trunk_lean_deg", "single_frames", "subject_near_border", "close_range_kinect_v1",
    "close_range_azure_wfov",
]

#: environment variable naming the folder of the CMU takes (default: ``../shared/data/mocap/cmu``
#: beside the checkout)
CMU_DIR_ENV = "DEPTH_MOCAP_CMU_DIR"
_J = STANDARD_INDEX


def cmu_dir(path: str | os.PathLike | None = None) -> Path:
    """Folder of the CMU takes: ``path``, else ``$DEPTH_MOCAP_CMU_DIR``, else beside the checkout."""
    if path is not None:
        d = Path(path)
    elif os.environ.get(CMU_DIR_ENV):
        d = Path(os.environ[CMU_DIR_ENV])
    else:
        d = Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap" / "cmu"
    if not (d / "02_07.amc").is_file():
        raise ConfigError(f"the CMU takes (02.asf, 02_01.amc ... 02_10.amc, 01_01.bvh) are not in {d}; "
                          f"set {CMU_DIR_ENV} or pass cmu_dir=")
    return d


@functools.lru_cache(maxsize=16)
def _load(path: str) -> MotionClip:
    m = load_motion(path)
    if Path(path).suffix.lower() == ".bvh":  # CMU BVH conversions: frame 0 is a conversion artefact
        m = m.slice(1, m.n_frames)
    return m


def cmu_motion(take: str, cmu: str | os.PathLike | None = None) -> MotionClip:
    """A whole CMU take (``"02_07"`` or ``"01_01"``); 01_01.bvh without its frame 0 (an artefact)."""
    d = cmu_dir(cmu)
    for ext in (".amc", ".bvh"):
        p = d / f"{take}{ext}"
        if p.is_file():
            return _load(str(p))
    raise ConfigError(f"no CMU take {take!r} (.amc or .bvh) in {d}")


def cmu_window(take: str, start_frame: int, stop_frame: int, fps: float = 30.0,
               cmu: str | os.PathLike | None = None) -> MotionClip:
    """Frames ``start_frame .. stop_frame-1`` (take's own rate) of a CMU take, resampled to ``fps``."""
    m = cmu_motion(take, cmu).slice(int(start_frame), int(stop_frame))
    m = m.resample(fps) if abs(m.fps - fps) > 1e-9 else m
    return dataclasses.replace(m, name=f"{take}[{start_frame}:{stop_frame}]")


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Scenario:
    """A named test scenario (module notes).

    motion: the cut, resampled (and possibly edited) clip at ``config.fps``; config: how to render
    it (``start_s`` 0, whole motion); event_frames: [first, last + 1) motion frames where the
    situation holds (``(0, n)`` when it lasts throughout); focus: the key-points it is about;
    source: take and window; synthesised: whether the situation was made by editing the take.
    Unpacks as ``config, motion = scenario``.
    """

    name: str
    description: str
    config: SimulationConfig
    motion: MotionClip
    source: str
    event_frames: tuple[int, int]
    focus: tuple[str, ...] = ()
    synthesised: bool = False

    def __iter__(self) -> Iterator:
        return iter((self.config, self.motion))

    @property
    def n_tpose_frames(self) -> int:
        """Frames of T-pose hold + blend the simulator prepends (clip frame = this + motion frame)."""
        c, fps = self.config, float(self.config.fps or self.motion.fps)
        return 0 if c.tpose_hold_s <= 0 else int(round(c.tpose_hold_s * fps)) + int(round(c.tpose_blend_s * fps))

    @property
    def n_frames(self) -> int:
        """Frames of the rendered clip."""
        return self.n_tpose_frames + self.motion.n_frames

    @property
    def clip_event_frames(self) -> tuple[int, int]:
        """event_frames in the rendered clip's numbering."""
        return self.event_frames[0] + self.n_tpose_frames, self.event_frames[1] + self.n_tpose_frames

    def replace(self, **config_changes) -> "Scenario":
        """The same scenario rendered with other settings (camera, subject, noise, seed ...)."""
        return dataclasses.replace(self, config=self.config.replace(**config_changes))

    def to_clip(self, out_dir: str | os.PathLike, overwrite: bool = False, write_labels: bool = False
                ) -> Generator[SimulationFrame, None, SimulationResult]:
        """:func:`simulate_to_clip` of this scenario into ``out_dir`` (a generator; drain it)."""
        return simulate_to_clip(self.motion, out_dir, self.config, overwrite=overwrite, write_labels=write_labels)


def write_scenario(scenario: Scenario, out_dir: str | os.PathLike, overwrite: bool = False,
                   write_labels: bool = False) -> SimulationResult:
    """Render ``scenario`` into the clip folder ``out_dir`` (with ground truth); returns the result."""
    return drain(scenario.to_clip(out_dir, overwrite=overwrite, write_labels=write_labels))


def _config(*, camera="kinect_v1", scale=0.5, subject: BodyShape | None = None, noise=True, seed=0,
            tpose_hold_s=0.5, tpose_blend_s=0.5, scene: SceneConfig | None = None, **more) -> SimulationConfig:
    return SimulationConfig(camera=camera, scale=scale, fps=30.0, tpose_hold_s=tpose_hold_s,
                            tpose_blend_s=tpose_blend_s, subject=subject, noise=noise, seed=seed,
                            scene=SceneConfig() if scene is None else scene, **more)


_CALM = ("02_10", 2190, 2550)  # the calmest 3 s of the eleven takes (module notes)


def _calm_base(cmu, seconds: float = 3.0) -> MotionClip:
    """``seconds`` of 02_10 from frame 2190 (3 s: the calm window; 3.5 s reaches frame 2610)."""
    take, a, _ = _CALM
    return cmu_window(take, a, a + int(round(seconds * 120)), cmu=cmu)


# --------------------------------------------------------------------------------------------
# the scenarios
def crossing_legs(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """The left foot steps across in front of the right, back, then the right across the left.

    Synthesised on 02_10 frames 2190-2550: each ankle is aimed 12 cm in front of and 8 cm beyond
    the other ankle (knee bending forward), 0.4 s in, 0.6 s held, 0.4 s out.
    """
    base = _calm_base(cmu_dir)
    P = base.standard_positions_m
    ax = body_axes(P)
    left, fwd = ax[0], ax[1]
    n, fps = base.n_frames, base.fps
    m = base
    for limb, other, sign, t0 in (("left_leg", "right_ankle", -1.0, 0.2), ("right_leg", "left_ankle", 1.0, 1.6)):
        tgt = P[:, _J[other]] + 0.12 * fwd + sign * 0.08 * left
        m = edit_limb(m, limb, tgt, np.broadcast_to(fwd, (n, 3)), _ramp(n, fps, t0, 0.6, 0.4))
    ev = _span(feet_crossed(m.standard_positions_m), "crossed feet")
    return Scenario("crossing_legs", crossing_legs.__doc__.strip().splitlines()[0], _config(**config),
                    dataclasses.replace(m, name="crossing_legs"), f"02_10.amc frames {_CALM[1]}-{_CALM[2]}", ev,
                    ("left_knee", "right_knee", "left_ankle", "right_ankle"), True)


def arms_crossing_in_front(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """Both forearms cross in front of the belly (left wrist on the right side), held 1 s.

    Synthesised on 02_10 frames 2190-2550: left wrist aimed 12 cm right of the chest centre,
    25 cm in front and 15 cm below it, right wrist 12 cm left, 32 cm in front, 12 cm below
    (so the forearms pass one over the other), elbows bending out and down; 0.5 s in, 1 s held.
    """
    base = _calm_base(cmu_dir)
    P = base.standard_positions_m
    ax = body_axes(P)
    left, fwd, up = ax
    n, fps = base.n_frames, base.fps
    chest = P[:, _J["chest"]]
    w = _ramp(n, fps, 0.3, 1.0, 0.5)
    m = edit_limb(base, "left_arm", chest - 0.12 * left + 0.25 * fwd - 0.15 * up,
                  np.broadcast_to(left - up, (n, 3)), w)
    m = edit_limb(m, "right_arm", chest + 0.12 * left + 0.32 * fwd - 0.12 * up,
                  np.broadcast_to(-left - up, (n, 3)), w)
    ev = _span(wrists_crossed_in_front(m.standard_positions_m), "crossed wrists")
    return Scenario("arms_crossing_in_front", arms_crossing_in_front.__doc__.strip().splitlines()[0],
                    _config(**config), dataclasses.replace(m, name="arms_crossing_in_front"),
                    f"02_10.amc frames {_CALM[1]}-{_CALM[2]}", ev,
                    ("left_elbow", "right_elbow", "left_wrist", "right_wrist"), True)


def arm_behind_back_reappears(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """The right hand goes behind the lower back for 0.8 s, then comes back to the side.

    Synthesised on 02_10 frames 2190-2610: the right wrist aimed 18 cm behind the pelvis,
    on the midline, 8 cm above it, elbow bending out and back; 0.5 s in, 0.8 s held, 0.5 s out,
    then 1.5 s of the take's own motion to see the hand reappear.
    """
    base = _calm_base(cmu_dir, 3.5)
    P = base.standard_positions_m
    left, fwd, up = body_axes(P)
    n, fps = base.n_frames, base.fps
    tgt = P[:, _J["pelvis"]] - 0.18 * fwd + 0.08 * up
    m = edit_limb(base, "right_arm", tgt, np.broadcast_to(-left - fwd, (n, 3)), _ramp(n, fps, 0.2, 0.8, 0.5))
    ev = _span(wrist_behind_torso(m.standard_positions_m, "right"), "a wrist behind the back")
    return Scenario("arm_behind_back_reappears", arm_behind_back_reappears.__doc__.strip().splitlines()[0],
                    _config(**config), dataclasses.replace(m, name="arm_behind_back_reappears"),
                    f"02_10.amc frames {_CALM[1]}-{_CALM[1] + 420}", ev, ("right_elbow", "right_wrist"), True)


def hands_over_head_touching(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """Both hands raised above the head and touching (02_07's sword raise, taken further).

    02_07 frames 0-300: the real raise lifts both wrists to ~7 cm above the head centre, 19 cm
    apart; while the real wrists are above the chest, the edit (weight rising with their height)
    aims them 12 cm above the head top, 3.5 cm either side of the midline (the forearms touch),
    elbows out.
    """
    take, a, b = "02_07", 0, 300
    base = cmu_window(take, a, b, cmu=cmu_dir)
    P = base.standard_positions_m
    left, fwd, up = body_axes(P)
    n = base.n_frames
    lift = np.minimum(P[:, _J["left_wrist"], 2], P[:, _J["right_wrist"], 2]) - P[:, _J["chest"], 2]
    x = np.clip((lift - 0.15) / 0.2, 0.0, 1.0)
    w = x * x * (3 - 2 * x)
    top = P[:, _J["head_top"]] + 0.12 * up + 0.03 * fwd
    m = edit_limb(base, "left_arm", top + 0.035 * left, np.broadcast_to(left, (n, 3)), w)
    m = edit_limb(m, "right_arm", top - 0.035 * left, np.broadcast_to(-left, (n, 3)), w)
    ev = _span(hands_over_head_together(m.standard_positions_m), "hands over the head")
    return Scenario("hands_over_head_touching", hands_over_head_touching.__doc__.strip().splitlines()[0],
                    _config(**config), dataclasses.replace(m, name="hands_over_head_touching"),
                    f"02_07.amc frames {a}-{b}", ev, ("left_elbow", "right_elbow", "left_wrist", "right_wrist"), True)


def hands_on_hips(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """Both hands on the hips, elbows out (akimbo: each arm closes a loop with the trunk), 1.5 s.

    Synthesised on 02_10 frames 2190-2550: each wrist aimed at the side of the pelvis, 16 cm out,
    5 cm above and 2 cm in front of its centre, the elbow bending out sideways and a little back;
    0.5 s in, 1.5 s held, 0.5 s out.
    """
    base = _calm_base(cmu_dir)
    P = base.standard_positions_m
    left, fwd, up = body_axes(P)
    n, fps = base.n_frames, base.fps
    pel = P[:, _J["pelvis"]]
    w = _ramp(n, fps, 0.2, 1.5, 0.5)
    m = base
    for limb, sign in (("left_arm", 1.0), ("right_arm", -1.0)):
        m = edit_limb(m, limb, pel + sign * 0.16 * left + 0.05 * up + 0.02 * fwd,
                      np.broadcast_to(sign * left - 0.3 * fwd, (n, 3)), w)
    ev = _span(akimbo(m.standard_positions_m), "hands on the hips")
    return Scenario("hands_on_hips", hands_on_hips.__doc__.strip().splitlines()[0], _config(**config),
                    dataclasses.replace(m, name="hands_on_hips"), f"02_10.amc frames {_CALM[1]}-{_CALM[2]}", ev,
                    ("left_elbow", "right_elbow", "left_wrist", "right_wrist"), True)


def second_person_behind(cmu_dir: str | os.PathLike | None = None, behind_m: float = 1.3, side_m: float = 0.5,
                         second_subject: BodyShape | None = None, **config) -> Scenario:
    """Subject punching (02_05) while a second person walks across the view behind them.

    Subject: 02_05 frames 210-570. Second person: 02_01 (walk) from frame 0, a 1.80 m,
    girth 1.15 body (``second_subject``), its path centred ``behind_m`` behind the subject and
    ``side_m`` to the camera's right, turned to walk across the view (facing 90 degrees from
    the camera); it passes behind the subject in the image. Ground truth: the subject's only.
    """
    take, a, b = "02_05", 210, 570
    m = cmu_window(take, a, b, cmu=cmu_dir)
    walker = cmu_motion("02_01", cmu_dir)
    sp = SecondPerson(walker, second_subject if second_subject is not None else BodyShape.from_height(1.80, 1.15),
                      behind_m=behind_m, side_m=side_m, facing_deg=90.0)
    return Scenario("second_person_behind", second_person_behind.__doc__.strip().splitlines()[0],
                    _config(second_person=sp, **config), dataclasses.replace(m, name="second_person_behind"),
                    f"02_05.amc frames {a}-{b} + 02_01.amc (second person)", (0, m.n_frames), ())


def _walker(cmu, height_m: float, girth: float, behind_m: float, side_m: float, facing_deg: float,
            delay_s: float) -> SecondPerson:
    """A person walking 02_01 (3.4 m in 2.85 s, then standing) across the view."""
    return SecondPerson(cmu_motion("02_01", cmu), BodyShape.from_height(height_m, girth), behind_m=behind_m,
                        side_m=side_m, facing_deg=facing_deg, delay_s=delay_s)


def _crossing_frames(motion: MotionClip, cfg: SimulationConfig) -> tuple[int, int]:
    """[first, last + 1) motion frames in which another person's image overlaps the subject's
    (the horizontal spans of their projected joints, 10 cm of body to spare each side)."""
    T, P, others = place_people(motion, cfg)
    T_cam_world = np.linalg.inv(T)
    intr = cfg.intrinsics

    def span(Pw):
        pc = Pw @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        u = intr.fx * pc[..., 0] / pc[..., 2] + intr.cx
        pad = intr.fx * 0.1 / pc[..., 2]
        return (u - pad).min(axis=1), (u + pad).max(axis=1)

    lo, hi = span(P)
    over = np.zeros(len(P), bool)
    for Q in others:
        a, b = span(Q)
        over |= (a < hi) & (b > lo)
    n_tpose = len(P) - motion.n_frames
    return _span(over[n_tpose:], "another person crossing the subject")


#: the crossing scenarios' subject: 02_10 frames 2190-2550 (the calm window), on the floor
_CROSS_SUBJECT_H = 1.75


def two_people_crossing(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """A second, shorter person walks across in front of the subject, hiding it for a moment.

    Subject: 02_10 frames 2190-2550 (the calm window), a 1.75 m body. Second person: 02_01
    (walk), a 1.60 m, girth 0.9 body, its path 1.1 m in front of the subject, across the whole
    view (facing 90 degrees from the camera), standing still for the first 1.0 s; it passes in
    front of the subject about 2.2 s into the clip and hides most of it for a few frames. The
    situation (``event_frames``): the motion frames while it overlaps the subject in the image.
    """
    m = _calm_base(cmu_dir)
    walker = _walker(cmu_dir, 1.60, 0.9, -1.1, 0.0, 90.0, 1.0)
    config.setdefault("subject", BodyShape.from_height(_CROSS_SUBJECT_H))
    cfg = _config(other_people=(walker,), **config)
    return Scenario("two_people_crossing", two_people_crossing.__doc__.strip().splitlines()[0], cfg,
                    dataclasses.replace(m, name="two_people_crossing"),
                    f"02_10.amc frames {_CALM[1]}-{_CALM[2]} + 02_01.amc (in front)",
                    _crossing_frames(m, cfg), ())


def three_people_crossing(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """A child passes in front of the subject (hiding its legs) while a tall adult walks behind.

    Subject: 02_10 frames 2190-2550 (the calm window), a 1.75 m body. In front: 02_01 (walk) on
    a 1.25 m, girth 0.85 body, its path 1.0 m in front of the subject, walking to the camera's
    left (facing -90 degrees), standing for the first 0.9 s: it hides the subject's legs and
    belly, the head and shoulders stay in view. Behind: 02_01 on a 1.90 m, girth 1.15 body,
    1.2 m behind the subject, walking to the camera's right from the first frame, its path
    0.3 m to the right. ``event_frames``: the motion frames while either overlaps the subject in
    the image.
    """
    m = _calm_base(cmu_dir)
    child = _walker(cmu_dir, 1.25, 0.85, -1.0, 0.0, -90.0, 0.9)
    tall = _walker(cmu_dir, 1.90, 1.15, 1.2, 0.3, 90.0, 0.0)
    config.setdefault("subject", BodyShape.from_height(_CROSS_SUBJECT_H))
    cfg = _config(other_people=(child, tall), **config)
    return Scenario("three_people_crossing", three_people_crossing.__doc__.strip().splitlines()[0], cfg,
                    dataclasses.replace(m, name="three_people_crossing"),
                    f"02_10.amc frames {_CALM[1]}-{_CALM[2]} + 02_01.amc twice (in front, behind)",
                    _crossing_frames(m, cfg), ())


def _walk_with_stop(cmu, hold_s: float) -> MotionClip:
    """02_01 (walk) with a stop of ``hold_s`` seconds half-way along its path (the frame whose pelvis
    is nearest the middle of the path is held, then the walk goes on)."""
    w = cmu_motion("02_01", cmu)
    P = w.standard_positions_m[:, _J["pelvis"], :2]
    d = P[-1] - P[0]
    prog = (P - P[0]) @ (d / np.linalg.norm(d))
    k = int(np.argmin(np.abs(prog - 0.5 * (prog.min() + prog.max()))))
    idx = np.r_[np.arange(k), np.full(int(round(hold_s * w.fps)), k), np.arange(k, w.n_frames)]
    return dataclasses.replace(
        w, name=f"{w.name} (stops {hold_s:g} s)", local_quat_wxyz=w.local_quat_wxyz[idx],
        root_position_m=w.root_position_m[idx], positions_m=w.positions_m[idx],
        standard_positions_m=w.standard_positions_m[idx],
        joint_translation_m=None if w.joint_translation_m is None else w.joint_translation_m[idx])


def person_stops_in_front(cmu_dir: str | os.PathLike | None = None, hold_s: float = 1.2, **config) -> Scenario:
    """A second person walks in front of the subject, stops there (hiding nearly all of it), walks on.

    Subject: 02_10 frames 2190-2670 (the calm window, 4 s), a 1.75 m body. Second person: 02_01
    (walk) with a stop of ``hold_s`` seconds half-way (:func:`_walk_with_stop`), a 1.80 m, girth 1.2
    body, its path 1.3 m in front of the subject, across the view (facing 90 degrees from the
    camera), standing for the first 0.5 s. While it stands in front about an eighth of the subject's
    pixels stay in view (slivers of the arms), for longer than ``DetectConfig.lost_after_s``: the
    subject is lost and must be re-acquired as itself when the other walks on, not as the nearer,
    central person in front. ``event_frames``: the motion frames while it overlaps the subject.
    """
    m = dataclasses.replace(_calm_base(cmu_dir, 4.0), name="person_stops_in_front")
    stopper = SecondPerson(_walk_with_stop(cmu_dir, hold_s), BodyShape.from_height(1.80, 1.2), behind_m=-1.3,
                           side_m=0.0, facing_deg=90.0, delay_s=0.5)
    config.setdefault("subject", BodyShape.from_height(_CROSS_SUBJECT_H))
    cfg = _config(other_people=(stopper,), **config)
    return Scenario("person_stops_in_front", person_stops_in_front.__doc__.strip().splitlines()[0], cfg, m,
                    f"02_10.amc frames {_CALM[1]}-{_CALM[1] + 480} + 02_01.amc with a {hold_s:g} s stop (in front)",
                    _crossing_frames(m, cfg), ())


def cluttered_room_with_floor(cmu_dir: str | os.PathLike | None = None, clutter: int = 6, **config) -> Scenario:
    """Subject washing (02_09) in a room: floor, back and side walls, seeded clutter.

    02_09 frames 240-600; ``SceneConfig(floor=True, back_wall=True, side_walls=True,
    wall_gap_m=0.8, clutter=6)``, clutter seeded by the simulation seed.
    """
    take, a, b = "02_09", 240, 600
    m = cmu_window(take, a, b, cmu=cmu_dir)
    scene = SceneConfig(floor=True, back_wall=True, side_walls=True, wall_gap_m=0.8, clutter=int(clutter))
    return Scenario("cluttered_room_with_floor", cluttered_room_with_floor.__doc__.strip().splitlines()[0],
                    _config(scene=scene, **config), dataclasses.replace(m, name="cluttered_room_with_floor"),
                    f"02_09.amc frames {a}-{b}", (0, m.n_frames), ())


def _tpose_distance_m(clip: MotionClip) -> float:
    """Largest distance (m) of frame 0's wrists, elbows, knees, ankles from the clip's T-pose,
    both with the pelvis at the origin and the same heading."""
    sk = clip.skeleton
    _, starts, ends = forward_kinematics(sk, quat_wxyz_to_matrix(sk.tpose_local_quat_wxyz)[None], np.zeros((1, 3)))
    T = standard_positions(sk, starts, ends)[0]
    P = clip.standard_positions_m[0]
    yt, yp = float(heading_yaw_rad(T)), float(heading_yaw_rad(P))
    c, s = math.cos(yp - yt), math.sin(yp - yt)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T = (T - T[_J["pelvis"]]) @ Rz.T
    P = P - P[_J["pelvis"]]
    idx = [_J[n] for s_ in ("left", "right") for n in (f"{s_}_wrist", f"{s_}_elbow", f"{s_}_knee", f"{s_}_ankle")]
    return float(np.max(np.linalg.norm(P[idx] - T[idx], axis=1)))


def starts_mid_motion(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """No T-pose: the clip starts mid sword-swing (02_07 frames 180-450), arms low in front.

    ``tpose_hold_s = 0``. Among the 2.5 s windows whose heading stays within 45 degrees (02_05,
    the punching take, has none), one that starts far from the T-pose: frame 0's wrists / elbows
    / knees / ankles lie up to 93 cm from where the T-pose puts them (stated in
    :attr:`Scenario.source`).
    """
    take, a, b = "02_07", 180, 450
    m = cmu_window(take, a, b, cmu=cmu_dir)
    d = _tpose_distance_m(m)
    if d < 0.4:
        raise ConfigError(f"internal: {take} frame {a} is only {d:.2f} m from the T-pose")  # pragma: no cover
    config.setdefault("tpose_hold_s", 0.0)
    return Scenario("starts_mid_motion", starts_mid_motion.__doc__.strip().splitlines()[0], _config(**config),
                    dataclasses.replace(m, name="starts_mid_motion"),
                    f"{take}.amc frames {a}-{b} (frame 0 is {100 * d:.0f} cm from the T-pose)", (0, m.n_frames), ())


def deep_forward_bend(cmu_dir: str | os.PathLike | None = None, **config) -> Scenario:
    """Bending far forward to a suitcase and up again, facing the camera (02_10 frames 0-400).

    The trunk leans up to about 100 degrees from upright, towards the camera: in the image the head
    drops to the hips' height and below, half a metre nearer than them, and the back hides the
    belly. The situation: the frames whose trunk leans more than 60 degrees (:func:`trunk_lean_deg`).
    The head-neck-trunk template of Sec. 3.2.3 assumes a roughly upright trunk.
    """
    take, a, b = "02_10", 0, 400
    m = cmu_window(take, a, b, cmu=cmu_dir)
    lean = trunk_lean_deg(m.standard_positions_m)
    ev = _span(lean > 60.0, "a trunk leaning more than 60 degrees")
    return Scenario("deep_forward_bend", deep_forward_bend.__doc__.strip().splitlines()[0], _config(**config),
                    dataclasses.replace(m, name="deep_forward_bend"),
                    f"{take}.amc frames {a}-{b} (trunk lean up to {lean.max():.0f} degrees)", ev,
                    ("head", "waist", "left_shoulder", "right_shoulder"))


#: the poses of :func:`single_frames`: (take, frame at 120 Hz, what it shows)
SINGLE_FRAME_POSES: tuple[tuple[str, int, str], ...] = (
    ("02_01", 150, "mid-stride walking"),
    ("02_03", 90, "running, one foot off the floor"),
    ("02_04", 142, "knees tucked mid-jump (a one-frame clip is put on the floor)"),
    ("02_05", 700, "punching, turned to the side"),
    ("02_06", 150, "bent over, head 0.75 m above the floor"),
    ("02_06", 900, "one arm raised"),
    ("02_07", 100, "sword raised over the head with both hands"),
    ("02_09", 400, "washing, hands in front of the chest"),
    ("01_01", 1400, "playground"),
)


def _border_pan_deg(motion: MotionClip, cfg: SimulationConfig, side: str, margin_px: float) -> float:
    """The camera pan that brings the subject's outermost joint over the clip to ``margin_px`` pixels
    from the image's ``side`` border (through the lens; bisection on :func:`place_people`)."""
    from ..frames import transform_points
    from ..lens import distort_pixels

    intr, sign = cfg.intrinsics, (1.0 if side == "right" else -1.0)

    def outer(pan: float) -> float:
        T, P, _ = place_people(motion, cfg.replace(pan_deg=sign * pan))
        pc = transform_points(np.linalg.inv(T), P.reshape(-1, 3))
        uv = np.stack((intr.fx * pc[:, 0] / pc[:, 2] + intr.cx, intr.fy * pc[:, 1] / pc[:, 2] + intr.cy), 1)
        u = distort_pixels(uv, intr, cfg.lens_model)[:, 0]
        return float(u.max() if sign > 0 else intr.width - 1 - u.min())

    lo, hi = 0.0, 60.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if outer(mid) < intr.width - 1 - margin_px else (lo, mid)
    return round(sign * lo, 2)


def subject_near_border(cmu_dir: str | os.PathLike | None = None, side: str = "right", margin_px: float = 14.0,
                        **config) -> Scenario:
    """The subject at the image's border through the Azure Kinect's distorting lens (NFOV 2x2 binned).

    02_10 frames 2190-2370 (the calm window's first 1.5 s), a 1.75 m body 3 m from an Azure Kinect
    NFOV camera at half resolution (320x288, the NFOV_2X2BINNED mode) whose frames are rendered
    through the factory lens model (``lens="azure_kinect"``). The camera is panned (``pan_deg``,
    found by :func:`_border_pan_deg`) so that the subject's outermost joint comes ``margin_px``
    pixels from the ``side`` border: the key-points lie 20-37 degrees off the optical axis, where the
    lens moves them by 6-20 px (back-projected as a pinhole: 6-20 cm at 3 m). ``docs/distortion.md``
    measures the tracker on it with and without undistortion (``tools/distortion.py``).
    """
    if side not in ("left", "right"):
        raise ConfigError(f"side must be 'left' or 'right', got {side!r}")
    m = cmu_window(_CALM[0], _CALM[1], _CALM[1] + 180, cmu=cmu_dir)
    config.setdefault("subject", BodyShape.from_height(_CROSS_SUBJECT_H))
    config.setdefault("lens", "azure_kinect")
    config.setdefault("distance_m", 3.0)
    config.setdefault("camera", "azure_nfov")
    pan = config.pop("pan_deg", None)
    cfg = _config(**config)
    cfg = cfg.replace(pan_deg=_border_pan_deg(m, cfg, side, margin_px) if pan is None else pan)
    return Scenario("subject_near_border", subject_near_border.__doc__.strip().splitlines()[0], cfg,
                    dataclasses.replace(m, name="subject_near_border"),
                    f"{_CALM[0]}.amc frames {_CALM[1]}-{_CALM[1] + 180}, camera panned {cfg.pan_deg:g} deg",
                    (0, m.n_frames), ())


#: the close-range scenarios' approach: seconds at the far distance, of the approach, at the near one
_CLOSE_TIMING_S = (0.5, 2.0, 0.5)


def _close_range(name: str, doc: str, cmu, camera: str, near_m: float, far_m: float, lens: str | None,
                 pitch_deg: float, config: dict) -> Scenario:
    """The close-range scenarios (:func:`close_range_kinect_v1`, :func:`close_range_azure_wfov`)."""
    if not (0.1 <= near_m <= far_m <= 3.0):
        raise ConfigError(f"close range needs 0.1 <= near_m <= far_m <= 3 m, got near_m={near_m!r}, far_m={far_m!r}")
    if "T_world_cam" in config or "distance_m" in config:
        raise ConfigError(f"{name} places its own camera (near_m / far_m); do not pass T_world_cam or distance_m")
    hold0, ramp, hold1 = _CLOSE_TIMING_S
    base = _calm_base(cmu, sum(_CLOSE_TIMING_S))
    # the right hand hangs beside the hip, as the left one does (the take brings it to the face:
    # nearer the camera than the chest, below the sensor's minimum when the chest is at it)
    Q = base.standard_positions_m
    left, fwd, up = body_axes(Q)
    base = edit_limb(base, "right_arm", Q[:, _J["right_shoulder"]] - 0.5 * up + 0.06 * fwd - 0.05 * left,
                     np.broadcast_to(-fwd - 0.3 * left, (base.n_frames, 3)), np.ones(base.n_frames))
    config.setdefault("subject", BodyShape.from_height(_CROSS_SUBJECT_H))
    config.setdefault("tpose_hold_s", 0.0)
    config.setdefault("camera", camera)
    if lens is not None:
        config.setdefault("lens", lens)
    cfg = _config(**config)
    shape = cfg.subject
    _, P, _ = place_people(base, cfg)  # retargeted joints (world); the camera of that call is not used
    yaw = float(heading_yaw_rad(P[0]))
    out = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # from the subject towards the camera
    chest0 = P[0, _J["chest"]]
    # the body's front along the view: the nearer of the head and chest surfaces (joint centre plus
    # the part's half depth; the hands hang below the image); g(t): how far it lies in front of
    # frame 0's chest joint
    parts = (("head", shape.head_half_depth_m), ("chest", shape.chest_half_depth_m))
    g = np.max(np.stack([(P[:, _J[j]] - chest0) @ out + r for j, r in parts]), axis=0)
    t = np.arange(base.n_frames) / base.fps
    first, last = t < hold0, t >= hold0 + ramp
    reach = far_m + float(g[first].max(initial=g[0]))  # camera to frame 0's chest joint, along the view
    # the subject steps towards the camera (the take translated along the view) so that its front
    # is far_m away at the nearest in the first hold and near_m in the last
    amount = reach - near_m - float(g[last].max(initial=g[-1]))
    step = amount * _ramp(base.n_frames, base.fps, hold0, 0.0, ramp)
    step = np.where(last, amount, step)
    ratio = shape.height_m / estimate_source_height_m(np.asarray(base.standard_positions_m))
    shift = (step / ratio)[:, None] * out  # the simulator scales the take's translation by ``ratio``
    m = dataclasses.replace(
        base, name=name, root_position_m=base.root_position_m + shift,
        positions_m=base.positions_m + shift[:, None], standard_positions_m=base.standard_positions_m + shift[:, None])
    eye = chest0 + out * reach
    eye[2] = P[0, _J["neck"]][2] + 0.05  # between the shoulders and the head's centre
    p = math.radians(pitch_deg)
    T = look_at_T_world_cam(eye, eye + np.r_[-out[:2] * math.cos(p), -math.sin(p)])
    cfg = cfg.replace(T_world_cam=T)
    return Scenario(name, doc.strip().splitlines()[0], cfg, m,
                    f"{_CALM[0]}.amc frames {_CALM[1]}-{_CALM[1] + int(round(sum(_CLOSE_TIMING_S) * 120))}, "
                    f"translated: the body's front {far_m:g} -> {near_m:g} m from the camera",
                    (0, m.n_frames), ("head", "left_shoulder", "right_shoulder"), True)


def close_range_kinect_v1(cmu_dir: str | os.PathLike | None = None, near_m: float = 0.5, far_m: float = 0.8,
                          **config) -> Scenario:
    """A person steps up to a Kinect v1, from 0.8 m to its 0.5 m minimum: head and shoulders only.

    02_10 frames 2190-2550 (the calm window) with the right arm hanging beside the hip like the
    left one (edited: the take brings the right hand to the face), a 1.75 m body, no T-pose. The take is translated along the view so the body's front (the nearest
    of the head, chest and arm surfaces: the hand when it is at the face) is ``far_m`` from the
    camera at its nearest in the first 0.5 s, comes to ``near_m`` over 2 s (smooth step) and is
    ``near_m`` at its nearest in the last 0.5 s. The camera (Kinect v1 at half size, 320x240, 57 x 43
    degrees) looks horizontally from 5 cm above the neck: at 0.5 m it sees
    about 0.55 x 0.4 m at the chest, the head cut by the top edge, the shoulders and upper arms by
    the sides and the trunk by the bottom edge; surfaces nearer than 0.5 m would read 0, as the
    sensor returns nothing there. ``focus``: the key-points always in view.
    """
    return _close_range("close_range_kinect_v1", close_range_kinect_v1.__doc__, cmu_dir, "kinect_v1",
                        near_m, far_m, None, 0.0, config)


def close_range_azure_wfov(cmu_dir: str | os.PathLike | None = None, near_m: float = 0.25, far_m: float = 0.5,
                           **config) -> Scenario:
    """A person steps up to an Azure Kinect (WFOV), from 0.5 m to its 0.25 m minimum, through its lens.

    As :func:`close_range_kinect_v1` (02_10's calm window, 1.75 m body, the body's front ``far_m``
    -> ``near_m``), seen by an Azure Kinect WFOV 2x2 binned at half size (256x256, fx 126 px)
    rendered through the factory lens model (``lens="azure_kinect"``: the tracker undistorts it,
    and the undistorted image has an invalid band outside the sensor's round field). At 0.25 m
    the wide lens sees the head and the trunk down to about the waist; the shoulders and arms run
    out of the round field; only the bottom of the field cuts the body. The sensor reads nothing
    nearer than 0.25 m.
    """
    return _close_range("close_range_azure_wfov", close_range_azure_wfov.__doc__, cmu_dir, "azure_wfov",
                        near_m, far_m, "azure_kinect", 0.0, config)


def single_frames(cmu_dir: str | os.PathLike | None = None, **config) -> tuple[Scenario, ...]:
    """One-frame clips of varied poses (:data:`SINGLE_FRAME_POSES`), without T-pose."""
    config.setdefault("tpose_hold_s", 0.0)
    out = []
    for take, frame, what in SINGLE_FRAME_POSES:
        m = cmu_window(take, frame, frame + 1, cmu=cmu_dir)
        out.append(Scenario(f"single_frame_{take}_{frame}", f"one frame: {what}", _config(**config),
                            dataclasses.replace(m, name=f"single_{take}_{frame}"),
                            f"{take} frame {frame}", (0, 1), ()))
    return tuple(out)


_BUILDERS = {f.__name__: f for f in (crossing_legs, arms_crossing_in_front, arm_behind_back_reappears,
                                     hands_over_head_touching, hands_on_hips,
                                     second_person_behind, two_people_crossing,
                                     three_people_crossing, person_stops_in_front,
                                     cluttered_room_with_floor, starts_mid_motion,
                                     deep_forward_bend, subject_near_border, close_range_kinect_v1,
                                     close_range_azure_wfov, single_frames)}
#: every scenario builder's name
SCENARIO_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def build_scenario(name: str, **kwargs):
    """The scenario (a tuple of them for ``single_frames``) of builder ``name`` (:data:`SCENARIO_NAMES`)."""
    if name not in _BUILDERS:
        raise ConfigError(f"unknown scenario {name!r}; choose one of: {', '.join(SCENARIO_NAMES)}")
    return _BUILDERS[name](**kwargs)
