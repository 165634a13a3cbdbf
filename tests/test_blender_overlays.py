"""Track with overlays: the detector's overlay of every frame behind the clip's camera view."""
from pathlib import Path

import numpy as np


def test_track_with_overlays_shows_them_behind_the_clip_camera(blender, sample_clip, tmp_path):
    bpy = blender
    from depth_mocap.addon import api

    assert bpy.ops.mocap.import_clip(filepath=str(sample_clip)) == {"FINISHED"}
    s = bpy.context.scene.depth_mocap
    s.track_settings.overlays = True
    out = tmp_path / "t"
    assert bpy.ops.mocap.track(out_dir=str(out)) == {"FINISHED"}
    pngs = sorted((out / api.OVERLAY_FOLDER).glob("*.png"))
    with np.load(out / "poses.npz") as z:
        n = len(z["time_s"])
    assert len(pngs) == n and pngs[0].name == "000000.png"
    cams = api.clip_cameras(str(sample_clip))
    assert len(cams) == 1
    bgs = cams[0].data.background_images
    assert len(bgs) == 2  # the depth image sequence of the import, then the overlays
    ov = bgs[1]
    assert ov.image.source == "SEQUENCE" and Path(ov.image.filepath).name == "000000.png"
    assert ov.image_user.frame_duration == n
    # Blender reads the overlay PNGs (the detector's working-grid size)
    assert ov.image.size[0] > 0 and ov.image.size[1] > 0 and ov.image.channels >= 3
    # the panel's default method is the fused tracker: its detector draws the overlays
    assert s.track_settings.method == "fused"
    with np.load(out / "poses.npz") as z:
        assert str(z["method"]) == "fused"


def test_cancelled_track_leaves_no_overlays(blender, sample_clip, tmp_path):
    from depth_mocap.addon import api
    from depth_mocap.core.pipeline import TrackConfig

    out = tmp_path / "c"
    job = api.track_job(str(sample_clip), TrackConfig(), out, overlays=True)
    for _ in range(5):
        next(job)
    job.close()
    assert not out.exists() or not any(out.iterdir())
