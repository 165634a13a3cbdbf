"""Build the linux-x64 extension zips and install each into a clean pip bpy (no other packages):
Blender 4.2 LTS and 5.0 on Python 3.11, Blender 5.3 on Python 3.13."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENVS = [("bpy-4.2", "blender-4.2", "4.2"), ("bpy-5.0", "blender-4.2", "5.0"), ("bpy-5.3", "blender-5.1", "5.3")]


@pytest.fixture(scope="session")
def built_zips(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    cache = tmp_path_factory.mktemp("wheels")
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform", "linux-x64",
                           "--out", str(out), "--wheel-cache", str(cache)], capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    zips = {line: sorted((out / line).glob("*.zip")) for line in ("blender-4.2", "blender-5.1")}
    for line, zs in zips.items():
        assert [z.name for z in zs] == ["depth_mocap-0.1.0-linux_x64.zip"], (line, zs)
    return {line: zs[0] for line, zs in zips.items()}


def test_zips_bundle_wheels_for_their_python_only(built_zips):
    import zipfile

    for line, tag in (("blender-4.2", "cp311"), ("blender-5.1", "cp313")):
        with zipfile.ZipFile(built_zips[line]) as zf:
            wheels = [n for n in zf.namelist() if n.endswith(".whl")]
            manifest = zf.read("blender_manifest.toml").decode()
        assert wheels, line
        assert not any("numpy-" in w for w in wheels), "numpy must not be bundled"
        binary = [w for w in wheels if "-none-any" not in w and "abi3" not in w]
        assert binary and all(f"-{tag}-" in w for w in binary), (line, binary)
        assert 'platforms = ["linux-x64"]' in manifest
        if line == "blender-4.2":
            assert 'blender_version_max = "5.1.0"' in manifest


@pytest.mark.parametrize("env,line,version", ENVS, ids=[e[2] for e in ENVS])
def test_zip_installs_enables_and_imports_in_blender(built_zips, sample_clip, tmp_path, env, line, version):
    py = ROOT / ".venv" / env / "bin" / "python"
    assert py.exists(), f"{py} missing: run tools/setup_env.sh"
    free = shutil.disk_usage(tmp_path).free
    # the extension unpacks about 0.45 GB of wheels (the smoke stage peaks at 0.85 GB under pytest's
    # folder, the zips and their wheel cache included): 1 GB free is the least it needs
    assert free > 1e9, f"only {free / 1e9:.2f} GB free under {tmp_path}: installing the extension needs about 0.5 GB"
    try:
        proc = subprocess.run([str(py), str(ROOT / "tools" / "zip_smoke.py"), str(built_zips[line]), str(sample_clip),
                               str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    finally:  # the installed extension and its unpacked wheels, whatever the outcome
        shutil.rmtree(tmp_path / "extensions", ignore_errors=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("SMOKE_RESULT ")]
    assert lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads(lines[-1][len("SMOKE_RESULT "):])
    anim = res.get("anim", {})
    print(json.dumps({k: res.get(k) for k in ("blender", "python", "cloud_vertices", "compat", "selfcheck")}))
    print(json.dumps({"anim": {k: v for k, v in anim.items() if k != "trace"}}))
    assert res["blender"].startswith(version)
    assert res["enabled"]
    failed = {k: v for k, v in res["modules"].items() if not v["ok"]}
    assert not failed, failed
    assert res["bundled_from_extension"], "dependencies must load from the extension's bundled wheels"
    assert res["fcl_distance"] == pytest.approx(1.0)
    assert res["kernel_backend"] == "numba"  # the bundled numba runs the detector's compiled kernels
    # the LP-ICP labeling LP solved by the bundled highspy inside this Blender
    assert res["labeling"]["ok"], res["labeling"]
    assert res["import_operator"] == ["FINISHED"]
    assert res["cloud_objects"] == 1 and min(res["cloud_vertices"]) > 100
    assert "SEQUENCE" in res["images_sequence"]
    assert res["selfcheck"]["ok"], res["selfcheck"]
    # the animation workflow through the operators on this Blender line (legacy F-curves on 4.2,
    # slotted actions + channelbags on 5.x): baked keys equal core's curves
    assert anim.get("ok"), anim
    assert anim["max_key_difference"] < 1e-5 and anim["fcurves"][0] == anim["fcurves"][1] > 20
    assert (anim["slot"] is None) == (version == "4.2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not (Path.home() / ".config" / "blender" / version / "extensions" / "smoke").exists()
