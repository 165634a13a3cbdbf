"""The Track panel's Subject field: it maps to TrackConfig.subject both ways and a
bad value is the core's error (the operator reports it)."""
import pytest

from depth_mocap.core.errors import MocapError


def test_track_settings_carry_the_subject(blender):
    from depth_mocap.core.pipeline import TrackConfig

    s = blender.context.scene.depth_mocap.track_settings
    assert s.subject == "auto" and s.to_config().subject == "auto"
    for cfg in (TrackConfig(subject="nearest"), TrackConfig(subject="320,240")):
        s.from_config(cfg)
        assert s.subject == cfg.subject and s.to_config() == cfg
    s.subject = "tallest"
    with pytest.raises(MocapError, match="subject must be one of"):
        s.to_config()

