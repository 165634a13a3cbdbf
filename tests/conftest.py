"""Test harness.

- Blender's user folders point into a temporary directory before anything imports ``bpy``,
  so the suite never touches ``~/.config/blender``.
- Tests are marked by file name: ``test_blender_*`` -> blender, ``test_zip_*`` -> smoke,
  everything else -> core. Core tests run first and assert that ``bpy`` is not loaded.
- The ``blender`` fixture registers the extension from the checkout once and resets the file
  to an empty factory scene for every test.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
_USER_DIR = Path(tempfile.mkdtemp(prefix="depth_mocap_blender_user_"))
for _var, _sub in (("BLENDER_USER_RESOURCES", "resources"), ("BLENDER_USER_CONFIG", "config"),
                   ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_EXTENSIONS", "extensions"),
                   ("BLENDER_USER_DATAFILES", "datafiles")):
    os.environ[_var] = str(_USER_DIR / _sub)

_ORDER = {"core": 0, "blender": 1, "smoke": 2}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = Path(str(item.fspath)).name
        kind = "blender" if name.startswith("test_blender_") else "smoke" if name.startswith("test_zip_") else "core"
        item.add_marker(getattr(pytest.mark, kind))
        item.user_properties.append(("kind", kind))
    items.sort(key=lambda it: _ORDER[dict(it.user_properties)["kind"]])


@pytest.fixture(autouse=True)
def _core_runs_without_bpy(request):
    if request.node.get_closest_marker("core") is not None:
        assert "bpy" not in sys.modules, "a core test ran after bpy was imported: core must not need Blender"
    yield


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """A 'what ran' section: outcomes per kind of test (core / blender / smoke)."""
    counts: dict[str, dict[str, int]] = {}
    for outcome, reports in terminalreporter.stats.items():
        for rep in reports:
            kind = dict(getattr(rep, "user_properties", ())).get("kind")
            if kind is None or not outcome or (outcome == "passed" and rep.when != "call"):
                continue
            counts.setdefault(kind, {}).setdefault(outcome, 0)
            counts[kind][outcome] += 1
    terminalreporter.section("what ran")
    for kind in ("core", "blender", "smoke"):
        c = counts.get(kind)
        terminalreporter.write_line(f"{kind:8s} " + (", ".join(f"{v} {k}" for k, v in sorted(c.items())) if c else "none"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = SHARED / "data"
    if not d.is_dir():
        pytest.fail(f"shared data folder {d} is missing (the checkout must sit beside ../shared)")
    return d


@pytest.fixture(scope="session")
def cmu_takes() -> Path:
    """The CMU takes' folder (``core.sim.scenarios.cmu_dir``: beside the checkout, or
    ``$DEPTH_MOCAP_CMU_DIR``); a test that needs them skips, saying where they were looked for."""
    from depth_mocap.core.errors import ConfigError
    from depth_mocap.core.sim.scenarios import cmu_dir

    try:
        return cmu_dir()
    except ConfigError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def azure_recording(shared_data) -> Path:
    """The shared Azure Kinect DK recording (``sensors/azure_kinect/recording.mkv``, its
    ``calibration.json`` beside it); a test that needs it skips when it is absent."""
    p = shared_data / "sensors" / "azure_kinect" / "recording.mkv"
    if not p.is_file():
        pytest.skip(f"the Azure Kinect recording {p} is not present")
    return p


@pytest.fixture(scope="session")
def kinect_v1_frames(shared_data) -> Path:
    """The shared real Kinect v1 frames (``sensors/kinect_v1_people/<clip>/frames/*.png``); a test
    that needs them skips when they are absent."""
    d = shared_data / "sensors" / "kinect_v1_people"
    if not d.is_dir():
        pytest.skip(f"the Kinect v1 frames {d} are not present")
    return d


@pytest.fixture(scope="session")
def sample_clip() -> Path:
    p = ROOT / "sample_depth" / "clip"
    assert (p / "camera.json").is_file(), "sample_depth/clip is missing; run tools/make_sample.py"
    return p


@pytest.fixture
def tiny_clip(tmp_path) -> Path:
    """A 6-frame 64x48 canonical clip: a disc moving right at 1.5 m before a wall at 3 m."""
    from depth_mocap.core.camera import Intrinsics
    from depth_mocap.core.clip import write_canonical_clip

    intr = Intrinsics(64, 48, 60.0, 62.0, 30.5, 24.0)
    yy, xx = np.mgrid[:48, :64]
    frames = []
    for i in range(6):
        d = np.full((48, 64), 3.0, np.float32)
        d[(xx - 20 - 4 * i) ** 2 + (yy - 24) ** 2 < 100] = 1.5
        d[:3, :] = 0.0  # a band with no measurement
        frames.append(d)
    path = tmp_path / "tiny"
    write_canonical_clip(path, frames, intr, fps=30.0)
    return path


@pytest.fixture(scope="session")
def _bpy_registered():
    import bpy

    import depth_mocap

    bpy.ops.wm.read_factory_settings(use_empty=True)
    depth_mocap.register()
    yield bpy
    depth_mocap.unregister()


@pytest.fixture
def blender(_bpy_registered):
    """pip ``bpy`` with the extension registered from the checkout and an empty scene."""
    bpy = _bpy_registered
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert hasattr(bpy.types.Scene, "depth_mocap"), "extension properties were lost on file reset"
    yield bpy


def pytest_sessionfinish(session, exitstatus):
    session.config._depth_mocap_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # pip bpy 4.2 segfaults in interpreter teardown after classes were registered
    # (addon.compat.module_crashes_at_exit); end the process with pytest's own status instead.
    if "bpy" in sys.modules:
        from depth_mocap.addon import compat

        compat.exit_process(getattr(config, "_depth_mocap_exitstatus", 1))
