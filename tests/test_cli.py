"""The depth-mocap command: real subprocesses of the installed launcher."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent / "depth-mocap"


def run(*args, **kw):
    assert BIN.exists(), f"{BIN} missing: run tools/setup_env.sh"
    return subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True, timeout=300, **kw)


def test_info_canonical(tiny_clip):
    r = run("info", tiny_clip)
    assert r.returncode == 0, r.stderr
    assert "64x48" in r.stdout and "depth_mocap.clip/1" in r.stdout and "fx=60.000" in r.stdout
    r = run("info", tiny_clip, "--json")
    d = json.loads(r.stdout)
    assert d["frames"] == 6 and d["fps"] == 30.0
    assert d["depth_range_m"][0] == pytest.approx(1.5, abs=1e-3) and d["depth_range_m"][1] == pytest.approx(3.0, abs=1e-3)


def test_info_azure_kinect_recording(azure_recording):
    mkv = azure_recording
    r = run("info", mkv, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert (d["width"], d["height"]) == (640, 576)
    # intrinsics come from the calibration attached inside the file, not a preset
    calib = json.loads((azure_recording.parent / "calibration.json").read_text())
    depth_cam = next(c for c in calib["CalibrationInformation"]["Cameras"] if c["Location"] == "CALIBRATION_CameraLocationD0")
    fx_norm = depth_cam["Intrinsics"]["ModelParameters"][2]
    assert d["fx"] == pytest.approx(fx_norm * 1024, rel=1e-6), "NFOV unbinned keeps the 1024-px sensor's focal length"
    text = run("info", mkv).stdout
    assert "640x576" in text and f"fx={d['fx']:.3f}" in text


@pytest.mark.parametrize("make", ["missing", "garbage", "empty_dir"])
def test_errors_exit_nonzero_without_traceback(tmp_path, make):
    target = tmp_path / "x"
    if make == "garbage":
        target = tmp_path / "x.mkv"
        target.write_bytes(b"\x00garbage" * 100)
    elif make == "empty_dir":
        target.mkdir()
    r = run("info", target)
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and "Traceback" not in r.stderr
    assert str(target.name) in r.stderr


def test_import_saves_blend(tiny_clip, tmp_path):
    out = tmp_path / "scene.blend"
    r = run("import", tiny_clip, "--save", out)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.stat().st_size > 10000
    assert f"saved {out}" in r.stdout
    r2 = run("import", tiny_clip, "--save", out)  # never silently overwrite
    assert r2.returncode == 2 and "--overwrite" in r2.stderr


def test_simulate_writes_clip_and_ground_truth(tmp_path, cmu_takes):
    out = tmp_path / "sim"
    amc = cmu_takes / "02_01.amc"
    r = run("simulate", amc, "--out", out, "--camera", "sr3000", "--seconds", "0.5", "--tpose-hold", "0.2",
            "--subject", "height=1.8,girth=1.1", "--seed", "3")
    assert r.returncode == 0, r.stderr
    info = json.loads(run("info", out, "--json").stdout)
    assert (info["width"], info["height"]) == (176, 144)
    assert info["frames"] >= 20  # 0.2 s hold + blend + 0.5 s at 30 fps
    assert (out / "ground_truth.npz").is_file() and (out / "ground_truth_keypoints.json").is_file()
    from depth_mocap.core.keypoints import read_keypoints_json

    gt = read_keypoints_json(out / "ground_truth_keypoints.json")
    assert len(gt.frames) == info["frames"]
    r2 = run("simulate", amc, "--out", out, "--seconds", "0.2")  # existing folder: refused, kept
    assert r2.returncode == 2 and "exists" in r2.stderr
    assert len(list((out / "frames").glob("*.png"))) == info["frames"]


def test_simulate_bad_subject_lists_valid_keys(tmp_path, cmu_takes):
    r = run("simulate", cmu_takes / "01_01.bvh", "--out", tmp_path / "x", "--subject", "wings=2")
    assert r.returncode == 2 and "valid keys" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()
