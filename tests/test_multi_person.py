"""Several people in view: whom the detector follows, and that it stays on them.

- ``DetectConfig.subject`` / ``TrackConfig.subject`` / ``--subject``: each rule picks the person it
  names on a simulated frame with three people, a bad value is a clear error;
- the scenarios with other people (``second_person_behind``, ``two_people_crossing``,
  ``three_people_crossing``, ``person_stops_in_front``) with the default detector, its template
  sampling seeded 0-4: no key-point is ever pulled onto another person and the segmented person is
  never someone else (:mod:`depth_mocap.core.evaluate_people`); the figures are printed
  (``pytest -s``) and tabulated in ``docs/multi_person.md`` (``tools/multi_person.py``).

The Blender panel's field is tested in ``test_blender_subject.py``.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.detect import DetectConfig, KeypointDetector
from depth_mocap.core.detect.config import parse_subject
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.evaluate_people import (body_centroids_cam_m, pulled_keypoints, render_people_scenario,
                                              run_people_scenario, subject_identity)
from depth_mocap.core.keypoints import read_keypoints_json
from depth_mocap.core.sim import BodyShape, SecondPerson
from depth_mocap.core.sim import scenarios as S

from cmu_data import CMU_MISSING as _CMU_MISSING, needs_cmu

BIN = Path(sys.executable).parent / "depth-mocap"
SEEDS = (0, 1, 2, 3, 4)


# ============================================================================================
# the setting
# ============================================================================================
def test_subject_setting_is_parsed_and_checked():
    assert DetectConfig().subject == "auto"
    for mode in ("auto", "nearest", "largest", "center"):
        assert DetectConfig(subject=mode).subject_pick == (mode, None)
    assert DetectConfig(subject=" Nearest ").subject == "nearest"
    c = DetectConfig(subject="320, 240.5")
    assert c.subject == "320,240.5" and c.subject_pick == ("pixel", (320.0, 240.5))
    assert parse_subject("0,0") == ("pixel", (0.0, 0.0))
    for bad in ("left", "", "1,2,3", "-1,3", "nan,2", "inf,1", "a,b", 5, None, (1, 2)):
        with pytest.raises(ConfigError, match="subject must be one of auto, nearest, largest, center or a pixel"):
            DetectConfig(subject=bad)
    from depth_mocap.core.pipeline import TrackConfig

    assert TrackConfig(subject="Largest").subject == "largest"
    with pytest.raises(ConfigError, match="U,V"):
        TrackConfig(subject="tallest")


# ============================================================================================
# each rule picks the person it names
# ============================================================================================
def _three_people(n_frames: int = 1, **config):
    """A frame (or a few still ones) with three people standing apart, facing the camera: A the
    1.75 m subject in the middle; B a 1.30 m child 1.0 m nearer the camera and 0.6 m to its right;
    C a tall, broad 1.95 m adult 1.5 m farther and 1.1 m to its left."""
    m = S.cmu_window("02_10", 2190, 2190 + 4 * n_frames)
    walker = S.cmu_motion("02_01")
    still = 100.0  # s: they hold their first pose
    b = SecondPerson(walker, BodyShape.from_height(1.30, 0.85), behind_m=-1.0, side_m=0.6, delay_s=still)
    c = SecondPerson(walker, BodyShape.from_height(1.95, 1.25), behind_m=1.5, side_m=-1.1, delay_s=still)
    config.setdefault("tpose_hold_s", 0.0)
    config.setdefault("noise", False)
    cfg = S._config(subject=BodyShape.from_height(1.75), other_people=(b, c), **config)
    return S.Scenario("three_standing", "three people standing apart", cfg, m, "02_10 + 02_01 twice", (0, m.n_frames))


@pytest.fixture(scope="module")
def three_people():
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    pc = render_people_scenario(_three_people())
    res = pc.result
    people = [body_centroids_cam_m(res.standard_positions_world_m, res.T_world_cam)[0]]
    people += [body_centroids_cam_m(P, res.T_world_cam)[0] for P in res.other_people_positions_world_m]
    return pc, np.array(people)


def _project(intr, p):
    return np.array([intr.fx * p[0] / p[2] + intr.cx, intr.fy * p[1] / p[2] + intr.cy])


def _picked(pc, people, subject: str) -> int:
    """Index (0 = A, 1 = B, 2 = C) of the person the detector segments on the first frame."""
    det = KeypointDetector(pc.result.intrinsics, DetectConfig(subject=subject))
    fk = det.process(pc.clip.depth_m(0), 0.0, 0)
    assert fk.person_found, subject
    _, seg = det.last_segmentation()
    d = np.linalg.norm(people - seg.centroid_cam_m, axis=1)
    assert d.min() < 0.4, (subject, d)
    return int(np.argmin(d))


@needs_cmu
def test_the_three_people_stand_apart_in_the_image(three_people):
    pc, people = three_people
    res = pc.result
    from depth_mocap.core.sim import SCENE_LABELS

    assert people[1, 2] < people[0, 2] - 0.8 and people[2, 2] > people[0, 2] + 1.2  # B nearer, C farther
    lab = pc.labels[0]
    intr = res.intrinsics
    for p in people:  # everyone is in view, and the pixel of each one's centroid shows a body
        u, v = np.rint(_project(intr, p)).astype(int)
        assert 0 <= u < intr.width and 0 <= v < intr.height and lab[v, u] >= 0
    assert np.count_nonzero(lab == SCENE_LABELS["person"]) > 400


@needs_cmu
@pytest.mark.parametrize("subject, expected", [("auto", 0), ("center", 0), ("nearest", 1), ("largest", 2)])
def test_each_subject_rule_picks_the_person_it_names(three_people, subject, expected):
    pc, people = three_people
    assert _picked(pc, people, subject) == expected


@needs_cmu
def test_a_pixel_picks_the_person_on_it_or_nearest_to_it(three_people):
    pc, people = three_people
    intr = pc.result.intrinsics
    for k in range(3):
        u, v = _project(intr, people[k])
        assert _picked(pc, people, f"{u:.0f},{v:.0f}") == k
    # off any body: the image's right border on the row of the child B (the rightmost person), the
    # left border on the row of C (the leftmost): the person nearest in the image is taken
    from depth_mocap.core.sim import SCENE_LABELS

    lab = pc.labels[0]
    for k, u in ((1, intr.width - 1), (2, 0)):
        v = int(round(_project(intr, people[k])[1]))
        assert lab[v, u] < 0 or lab[v, u] in (SCENE_LABELS["floor"], SCENE_LABELS["wall"]), "the probe must miss bodies"
        assert _picked(pc, people, f"{u},{v}") == k


# ============================================================================================
# the measures themselves
# ============================================================================================
def test_pulled_keypoints_needs_the_other_persons_pixel_and_depth():
    from depth_mocap.core.camera import Intrinsics

    intr = Intrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    lab = np.full((1, 6, 8), -1, np.int8)
    dep = np.zeros((1, 6, 8))
    lab[0, 2, 3], dep[0, 2, 3] = 17, 2.0  # another person's surface at 2 m on pixel (3, 2)
    p = np.full((1, 14, 3), np.nan)
    p[0, 0] = [-0.5 * 2.1 / 10.0, -0.5 * 2.1 / 10.0, 2.1]  # on that pixel, 10 cm behind its surface: pulled
    p[0, 1] = [-0.5 * 3.0 / 10.0, -0.5 * 3.0 / 10.0, 3.0]  # the same pixel, 1 m behind it: not pulled
    p[0, 2] = [0.0, 0.0, 2.0]                               # another pixel
    vis = np.zeros((1, 14), bool)
    vis[0, :3] = True
    r = pulled_keypoints(p, vis, lab, dep, intr, 17)
    assert r.pulled[0].tolist()[:3] == [True, False, False] and r.n_pulled == 1 and r.n_observed == 3
    assert r.on_person_pixel[0, :2].all() and r.frames_with_pull.tolist() == [0]
    vis[0, 0] = False  # a predicted key-point is never "pulled"
    assert pulled_keypoints(p, vis, lab, dep, intr, 17).n_pulled == 0
    with pytest.raises(ConfigError):
        pulled_keypoints(p[:, :5], vis, lab, dep, intr, 17)


def test_subject_identity_per_frame():
    sub = np.array([[0, 0, 3.0]] * 3)
    other = np.array([[0, 0, 2.0]] * 3)
    seg = np.array([[0.05, 0, 2.95], [np.nan] * 3, [0, 0, 2.1]])
    assert subject_identity(seg, sub, [other]).tolist() == [1, 0, -1]


# ============================================================================================
# the scenarios with other people
# ============================================================================================
PEOPLE_SCENARIOS = ("second_person_behind", "two_people_crossing", "three_people_crossing", "person_stops_in_front")


@pytest.fixture(scope="module")
def people_runs():
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    runs = {}
    for name in PEOPLE_SCENARIOS:
        pc = render_people_scenario(S.build_scenario(name))
        runs[name] = [run_people_scenario(pc, DetectConfig(), s) for s in SEEDS]
    return runs


@needs_cmu
@pytest.mark.parametrize("name", PEOPLE_SCENARIOS)
def test_other_people_never_pull_keypoints_nor_take_the_subjects_place(people_runs, name):
    runs = people_runs[name]
    for r in runs:
        row = r.row()
        print(f"\n{name} seed {r.seed}: event frames {row['event_frames']}: focus found "
              f"{100 * row['event_found']:.1f} %, median {100 * row['event_median_m']:.1f} cm; clip found "
              f"{100 * row['clip_found']:.1f} %, median {100 * row['clip_median_m']:.1f} cm; pulled {row['pulled']}, "
              f"frames on another person {row['frames_other_person']}, with nobody {row['frames_nobody']}")
        assert r.pulls.n_pulled == 0, f"seed {r.seed}: pulled in frames {r.pulls.frames_with_pull.tolist()}"
        assert not np.any(r.identity < 0), f"seed {r.seed}: another person in frames {np.flatnonzero(r.identity < 0)}"
        a, b = r.event
        # before the crossing and after it the subject is there and followed (identity kept)
        assert np.all(r.identity[:a] == 1)
        assert np.all(r.identity[min(b + 10, len(r.identity) - 10):] == 1)


@needs_cmu
def test_the_subject_hidden_for_longer_than_lost_after_is_reacquired_as_itself(people_runs):
    """person_stops_in_front: the other stands in front for 1.2 s (lost_after_s is 0.5 s): without
    the subject rule the detector would switch to the other person once the subject counts as lost;
    on every seed it waits and takes the subject up again, and what it reports during the event is
    the subject (median within 6 cm, closer to the subject than any other body)."""
    for r in people_runs["person_stops_in_front"]:
        hidden = np.flatnonzero(r.identity == 0)
        assert len(hidden) > 15 * DetectConfig().lost_after_s  # lost for longer than lost_after_s (30 fps)
        assert np.all(r.identity[hidden[-1] + 1:] == 1) and hidden[-1] + 1 < len(r.identity) - 20
        assert r.event_errors.median_m < 0.06  # what it reports of the subject during the event is the subject


# ============================================================================================
# the command line
# ============================================================================================
@pytest.fixture(scope="module")
def three_people_clip(tmp_path_factory):
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    d = tmp_path_factory.mktemp("three_people") / "clip"
    sc = _three_people(n_frames=3)
    res = S.write_scenario(sc, d)
    people = [body_centroids_cam_m(res.standard_positions_world_m, res.T_world_cam)]
    people += [body_centroids_cam_m(P, res.T_world_cam) for P in res.other_people_positions_world_m]
    return d, np.stack(people), res.intrinsics


def _track_cli(clip, out, *extra):
    assert BIN.exists(), f"{BIN} missing: run tools/setup_env.sh"
    return subprocess.run([str(BIN), "track", str(clip), "--out", str(out), "--no-solve", *extra],
                          capture_output=True, text=True, timeout=600)


@needs_cmu
def test_track_subject_flag_end_to_end(three_people_clip, tmp_path):
    clip, people, intr = three_people_clip
    for i, (flag, expected) in enumerate(((None, 0), ("nearest", 1), ("largest", 2), ("{u:.0f},{v:.0f}", 1))):
        extra = ()
        if flag is not None:
            u, v = _project(intr, people[1, 0])
            extra = ("--subject", flag.format(u=u, v=v))
        out = tmp_path / f"out{i}"
        r = _track_cli(clip, out, *extra)
        assert r.returncode == 0, r.stderr
        track = read_keypoints_json(out / "keypoints.json")
        waist = track.points()[:, 1]
        assert np.isfinite(waist).all()
        d = np.linalg.norm(waist[:, None] - people.transpose(1, 0, 2), axis=2)  # (frames, people)
        assert (np.argmin(d, axis=1) == expected).all(), (flag, d)


@needs_cmu
def test_bad_subject_flag_is_a_one_line_error(three_people_clip, tmp_path):
    clip, _, _ = three_people_clip
    r = _track_cli(clip, tmp_path / "bad", "--subject", "tallest")
    assert r.returncode == 2
    assert "subject must be one of auto, nearest, largest, center or a pixel 'U,V'" in r.stderr
    assert not (tmp_path / "bad" / "keypoints.json").exists()


def test_convert_batch_passes_the_subject_on(tmp_path):
    from depth_mocap.cli import _worker_argv, build_parser

    args = build_parser().parse_args(["convert", str(tmp_path), "--out", str(tmp_path / "o"), "--subject", "12,34"])
    argv = _worker_argv(args, False, tmp_path / "c", tmp_path / "o" / "c")
    assert argv[argv.index("--subject") + 1] == "12,34"
    args = build_parser().parse_args(["convert", str(tmp_path), "--out", str(tmp_path / "o")])
    assert "--subject" not in _worker_argv(args, False, tmp_path / "c", tmp_path / "o" / "c")
    assert build_parser().parse_args(["track", "x", "--out", "y", "--subject", "center"]).subject == "center"

