"""core's errors name API settings (``MocapError.setting``); the command line adds its own flag."""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from depth_mocap import cli
from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.clip import undistort_clip
from depth_mocap.core.clip.memory import MemoryClip
from depth_mocap.core.errors import CalibrationError, ConfigError, MotionFormatError
from depth_mocap.core.motion import load_motion

ROOT = Path(__file__).resolve().parents[1]


def _settings_named_in_core() -> dict[str, list[str]]:
    """``setting="..."`` keyword values of the calls in core's files -> where they are."""
    found: dict[str, list[str]] = {}
    for path in sorted((ROOT / "core").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                for kw in node.keywords:
                    if kw.arg == "setting" and isinstance(kw.value, ast.Constant):
                        found.setdefault(kw.value.value, []).append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_every_setting_core_names_has_a_command_line_flag():
    found = _settings_named_in_core()
    assert {"overwrite", "undistort", "joint_map", "noise", "correspondence"} <= set(found)
    unknown = {k: v for k, v in found.items() if k not in cli.SETTING_FLAGS}
    assert not unknown, f"settings named by core's errors that cli.SETTING_FLAGS does not translate: {unknown}"


def test_error_text_adds_the_flag_only_for_a_named_setting():
    assert cli.error_text(ConfigError("plain")) == "plain"
    assert cli.error_text(ConfigError("keep noise=True", setting="noise")) == \
        "keep noise=True [command line: leave out --no-noise]"
    assert cli.error_text(ConfigError("x", setting="not_a_setting")) == "x"


def test_the_command_line_names_its_flag_for_a_missing_joint_map(tmp_path, capsys):
    missing = tmp_path / "missing_map.json"
    with pytest.raises(MotionFormatError) as info:
        load_motion(tmp_path / "walk.bvh", joint_map=missing)
    assert info.value.setting == "joint_map" and "--" not in str(info.value)
    status = cli.main(["simulate", str(tmp_path / "walk.bvh"), "--out", str(tmp_path / "out"),
                       "--map", str(missing)])
    err = capsys.readouterr().err
    assert status == 2
    assert f"error: joint map {missing} does not exist; check its path [command line: --map MAP.json]" in err


def test_turning_undistortion_off_tracks_a_clip_whose_calibration_is_corrupt():
    intr = Intrinsics(width=64, height=48, fx=60.0, fy=60.0, cx=32.0, cy=24.0)
    clip = MemoryClip([np.full((48, 64), 2.0, np.float32)] * 2, intr,
                      distortion={"model": "brown_conrady", "k1": float("nan")})
    with pytest.raises(CalibrationError, match="undistort=False") as info:
        undistort_clip(clip)
    assert info.value.setting == "undistort" and "--" not in str(info.value)
    same, report = undistort_clip(clip, enabled=False)
    assert same is clip and not report.applied and report.model == "brown_conrady"
    assert "undistortion turned off" in report.reason
