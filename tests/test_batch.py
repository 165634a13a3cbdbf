"""core.batch: finding the clips of a folder and running one worker process per clip."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

from depth_mocap.core.batch import find_clips, is_single_clip, output_names, parse_rig_spec, run_batch
from depth_mocap.core.errors import ClipFormatError, ConfigError
from depth_mocap.core.progress import drain


def test_clips_of_a_folder(tmp_path, tiny_clip):
    d = tmp_path / "batch"
    d.mkdir()
    (d / "a").symlink_to(tiny_clip, target_is_directory=True)
    (d / "walk.npz").write_bytes(b"PK\x03\x04 not really")
    (d / "walk.mkv").write_bytes(b"")
    (d / "notes.txt").write_text("not a clip")
    (d / ".hidden").mkdir()
    (d / "logs").mkdir()
    clips = find_clips(d)
    assert [p.name for p in clips] == ["a", "walk.mkv", "walk.npz"]
    assert output_names(clips) == ["a", "walk_mkv", "walk_npz"]
    assert is_single_clip(tiny_clip) and is_single_clip(tiny_clip / "camera.json") and not is_single_clip(d)
    with pytest.raises(ClipFormatError):
        is_single_clip(d / "notes.txt")  # a file that is no clip says why
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ClipFormatError, match="holds no clips"):
        find_clips(empty)


def test_rig_spec(tmp_path):
    rig = tmp_path / "char.blend"
    rig.write_bytes(b"BLENDER")
    spec = parse_rig_spec(f"{rig}:mixamorig_rig")
    assert Path(spec.blend_path) == rig.resolve() and spec.armature == "mixamorig_rig"
    for bad in ("char.blend", f"{rig}:", "x.fbx:Armature"):
        with pytest.raises(ConfigError, match="RIG.blend:ARMATURE"):
            parse_rig_spec(bad)
    with pytest.raises(ClipFormatError, match="does not exist"):
        parse_rig_spec(f"{tmp_path / 'missing.blend'}:Armature")


def test_batch_runs_every_clip_carries_on_past_failures_and_logs_each(tmp_path):
    clips = [tmp_path / n for n in ("good1", "bad", "good2", "crash")]
    script = (
        "import sys, pathlib\n"
        "clip, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])\n"
        "print('working on', clip.name)\n"
        "if clip.name == 'bad':\n"
        "    print('error: the clip is truncated', file=sys.stderr); sys.exit(2)\n"
        "if clip.name == 'crash':\n"
        "    raise RuntimeError('boom')\n"
        "out.mkdir(parents=True); (out / 'done').write_text(clip.name)\n"
    )
    seen = []
    report = drain(run_batch(clips, tmp_path / "out", lambda c, o: [sys.executable, "-c", script, str(c), str(o)],
                             jobs=2), lambda p: seen.append((p.done, p.total)))
    assert seen[0] == (0, 4) and seen[-1] == (4, 4)
    assert [o.ok for o in report.outcomes] == [True, False, True, False]
    assert (tmp_path / "out" / "good1" / "done").read_text() == "good1"
    assert (tmp_path / "out" / "good2" / "done").read_text() == "good2"
    bad = report.failed
    assert bad[0].status == 2 and bad[0].message == "the clip is truncated"
    assert bad[1].status == 1 and "RuntimeError: boom" in bad[1].message
    for name in ("good1", "bad", "good2", "crash"):
        log = (tmp_path / "out" / "logs" / f"{name}.log").read_text()
        assert f"working on {name}" in log
    text = report.summary()
    assert text.startswith("converted 2 of 4 clips") and "bad: the clip is truncated" in text and "crash" in text
    with pytest.raises(ConfigError):
        drain(run_batch([], tmp_path / "o2", lambda c, o: ["true"]))
