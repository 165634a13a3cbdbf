"""``blender --command depth_mocap ...``: the registered command's code, run inside this Blender."""
import pytest


def test_extension_registers_the_cli_command(blender):
    import depth_mocap
    from depth_mocap.addon import compat

    assert compat.cli_commands_supported()
    assert depth_mocap._cli_handle is not None


def test_blender_command_imports_into_the_running_scene(blender, tiny_clip, capsys):
    from depth_mocap import cli

    assert cli.blender_command(["import", str(tiny_clip)]) == 0
    assert "Imported tiny: 6 frames 64x48" in capsys.readouterr().out
    assert sum(1 for o in blender.data.objects if "depth_mocap_clip" in o) == 1


def test_blender_command_errors_return_status(blender, tmp_path, capsys):
    from depth_mocap import cli

    assert cli.blender_command(["info", str(tmp_path / "missing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert cli.blender_command(["nonsense"]) == 2  # argparse usage error, no exception
