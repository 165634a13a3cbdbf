"""The ``depth-mocap`` command line (plain Python) and ``blender --command depth_mocap`` (Blender).

Sub-commands:
  info CLIP                     format, frames, resolution, intrinsics, fps, depth range
  simulate MOTION --out CLIP    render a depth clip + ground truth from BVH / ASF+AMC motion
  track CLIP --out DIR          detect key-points, fit the human model: keypoints.json, detections.json,
                                poses.npz, animation.bvh in DIR
  import CLIP --save OUT.blend  import a clip into a new scene and save it (needs bpy)
  convert CLIP|FOLDER --out DIR track, bake onto the human rig (or --rig RIG.blend:ARMATURE) and write
                                scene.blend, animation.bvh, keypoints.json, poses.npz; a folder of clips
                                is converted in parallel, one log per clip (needs bpy)

Errors exit with status 2 and a one-line message, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from .core.errors import MocapError
from .core.progress import Progress

__all__ = ["main", "blender_command", "build_parser"]


class ProgressBar:
    """A one-line progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = (None, -1)
        self._t0 = time.perf_counter()

    def __call__(self, p: Progress) -> None:
        frac = p.fraction
        if self.tty:
            n = int(frac * self.width)
            rate = p.done / max(1e-9, time.perf_counter() - self._t0)
            self.stream.write(f"\r{p.stage:>10} [{'#' * n}{'.' * (self.width - n)}] {p.done}/{p.total} {rate:6.1f}/s")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if (p.stage, decile) != self._last:
                self._last = (p.stage, decile)
                self.stream.write(f"{p.stage}: {p.done}/{p.total}\n")

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _run(job):
    from .core.progress import drain

    bar = ProgressBar()
    try:
        return drain(job, bar)
    finally:
        job.close()  # a no-op after the end; on an error or Ctrl-C it runs the job's clean-up now
        bar.close()


def _fmt_info(d: dict) -> str:
    lo, hi = d["depth_range_m"]
    rng = "no valid depth" if math.isnan(lo) else f"{lo:.3f} - {hi:.3f} m"
    lines = [
        f"clip:        {d['path']}",
        f"format:      {d['format']}",
        f"frames:      {d['frames']} ({d['duration_s']:.2f} s at {d['fps']:g} fps)",
        f"resolution:  {d['width']}x{d['height']}",
        f"intrinsics:  fx={d['fx']:.3f} fy={d['fy']:.3f} cx={d['cx']:.3f} cy={d['cy']:.3f} (pixels)",
        f"depth unit:  {d['depth_unit_m']:g} m",
        f"depth range: {rng} (sampled frames)",
    ]
    if d.get("fps_assumed"):
        lines.append("fps:         not in the file; 30 assumed")
    if d.get("distortion"):
        lines.append(f"distortion:  {d['distortion']} ({d.get('undistortion', 'not applied')})")
    for note in d.get("notes") or ():
        lines.append(f"note:        {note}")
    for k, v in d.items():
        if k not in {"path", "format", "frames", "duration_s", "fps", "width", "height", "fx", "fy", "cx", "cy",
                     "depth_unit_m", "depth_range_m", "fps_assumed", "distortion", "undistortion", "notes"}:
            lines.append(f"{k + ':':<13}{v}")
    return "\n".join(lines)


def _undistortion_text(clip) -> str:
    """What tracking will do with the clip's lens distortion, for ``info``."""
    import warnings

    from .core.clip import undistort_clip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reason below says it
        _, report = undistort_clip(clip)
    if report.applied:
        return f"applied when tracking: {report.reason}; --no-undistort turns it off"
    return f"not applied: {report.reason}"


def cmd_info(args) -> int:
    from .core.clip import open_clip

    with open_clip(args.clip) as clip:
        d = clip.describe()
        d["undistortion"] = _undistortion_text(clip)
    print(json.dumps(d, indent=2) if args.json else _fmt_info(d))
    return 0


def _load_mocap(path, asf=None, joint_map=None, in_blender: bool = False):
    """A mocap file as a MotionClip: .bvh / .amc (core), .fbx through Blender's importer."""
    from .core.motion import load_motion

    p = Path(path)
    if p.suffix.lower() == ".fbx":
        if asf:
            raise MocapError("--asf goes with an .amc motion, not an .fbx")
        _ensure_blender(in_blender)
        from .addon.fbx_motion import load_fbx_motion

        return load_fbx_motion(p, joint_map=joint_map)
    if asf is not None and not Path(asf).is_file():
        raise MocapError(f"{asf}: no such ASF file; check the --asf path")
    return load_motion(p, asf=asf, joint_map=joint_map)


def cmd_simulate(args) -> int:
    from .core import sim

    motion = _load_mocap(args.motion, args.asf, args.map) if args.map or args.motion.lower().endswith(".fbx") \
        else args.motion
    job = sim.simulate_cli(
        motion, args.out, camera=args.camera, subject_spec=args.subject, asf=args.asf, fps=args.fps,
        seconds=args.seconds, start_s=args.start, tpose_hold_s=args.tpose_hold, noise=not args.no_noise,
        floor=not args.no_floor, walls=args.walls, clutter=args.clutter, seed=args.seed, scale=args.scale,
        overwrite=args.overwrite, lens=args.lens, body=args.body, artefacts=args.artefacts,
    )
    result = _run(job)
    summary = getattr(result, "summary", None)
    print(summary() if callable(summary) else f"wrote {args.out}")
    return 0


def _single_thread_blas() -> None:
    import os

    # The solver's small (25 x 25) solves run 3-7 times faster with single-threaded BLAS than with
    # OpenBLAS's threads fighting over a busy machine (measured; benchmarks/bench_clik.py does the
    # same). Only effective when numpy is not imported yet, i.e. for the depth-mocap command.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _track_config(args):
    from .core.pipeline import TrackConfig

    no_solve = getattr(args, "no_solve", False)
    if no_solve and args.method not in (None, "features"):
        raise MocapError(f"--no-solve is detection only; it does not combine with --method {args.method}")
    return TrackConfig(method=args.method, body=args.body, solve=not no_solve, solver_rate_hz=args.solver_rate,
                       collision=not args.no_collision, height_m=args.height,
                       undistort=not getattr(args, "no_undistort", False),
                       subject=args.subject)


def cmd_track(args) -> int:
    _single_thread_blas()
    from .core.pipeline import TRACK_OUTPUTS, track_job

    out = Path(args.out)
    cfg = _track_config(args)
    names = TRACK_OUTPUTS if cfg.solve else ("keypoints.json",)
    existing = [out / n for n in names if (out / n).exists()]
    if existing and not args.overwrite:
        raise MocapError(f"{existing[0]} exists; pass --overwrite or choose another --out folder")
    outputs = _run(track_job(args.clip, cfg, debug_dir=out / "debug" if args.debug else None))
    written = outputs.write(out, overwrite=args.overwrite)
    if len(written) == 1:
        print(f"wrote {written[0]}: {outputs.summary()}")
    else:
        print(f"wrote {out}/{{{','.join(p.name for p in written)}}}: {outputs.summary()}")
    return 0


def _ensure_blender(in_blender: bool):
    try:
        import bpy  # noqa: F401
    except ImportError:
        raise MocapError(
            "this command needs Blender's Python module; run it from the project environment "
            "(.venv/dev/bin/depth-mocap, see README) or as 'blender --background --command depth_mocap ...'"
        ) from None
    import bpy

    if not in_blender:
        from . import register

        bpy.ops.wm.read_factory_settings(use_empty=True)
        if not hasattr(bpy.types.Scene, "depth_mocap"):
            register()
    return bpy


def cmd_import(args, in_blender: bool = False) -> int:
    bpy = _ensure_blender(in_blender)
    from .addon import api
    from .core.preview import ImportConfig, PreviewConfig

    config = ImportConfig(preview=PreviewConfig(stride=args.stride), cache_dir=args.cache or "")
    prepared = _run(api.import_clip_job(args.clip, config))
    result = api.create_clip_objects(bpy.context, prepared, config)
    print(result.summary())
    if args.save:
        out = Path(args.save).resolve()
        if out.exists() and not args.overwrite:
            raise MocapError(f"{out} exists; pass --overwrite or choose another path")
        out.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(out), check_existing=False)
        print(f"saved {out}")
    return 0


def _convert_configs(args):
    from .core.anim.cleanup import CleanupConfig

    cleanup = CleanupConfig(smoothing=args.smooth > 0, smoothing_amount=args.smooth if args.smooth > 0 else 0.5,
                            foot_lock=not args.no_foot_lock, heading=args.heading)
    retarget = None
    if args.rig:
        from .core.anim.retarget import RetargetConfig

        retarget = RetargetConfig(root_motion=args.root_motion)
    return _track_config(args), cleanup, retarget


def _convert_one(args, in_blender: bool) -> int:
    bpy = _ensure_blender(in_blender)
    from .addon.convert import convert_clip_job
    from .core.batch import parse_rig_spec

    track_cfg, cleanup, retarget_cfg = _convert_configs(args)
    rig = parse_rig_spec(args.rig) if args.rig else None
    bone_map = None
    if args.bone_map:
        from .core.anim.bonemap import load_bone_map

        bone_map = load_bone_map(args.bone_map)
    report = _run(convert_clip_job(args.clip, args.out, rig=rig, track_config=track_cfg, cleanup=cleanup,
                                   retarget_config=retarget_cfg, bone_map=bone_map, frame_start=args.frame_start,
                                   overwrite=args.overwrite, with_clip=args.with_clip))
    del bpy
    print(report.summary())
    return 0


def _worker_argv(args, in_blender: bool, clip: Path, out: Path) -> list[str]:
    """The command line converting one clip of a batch in its own process."""
    opts = ["convert", str(clip), "--out", str(out), "--body", args.body,
            "--solver-rate", str(args.solver_rate), "--smooth", str(args.smooth), "--heading", args.heading,
            "--root-motion", args.root_motion, "--frame-start", str(args.frame_start)]
    for flag, on in (("--no-foot-lock", args.no_foot_lock), ("--no-collision", args.no_collision),
                     ("--no-undistort", args.no_undistort),
                     ("--overwrite", args.overwrite), ("--with-clip", args.with_clip)):
        if on:
            opts.append(flag)
    for flag, val in (("--method", args.method), ("--rig", args.rig), ("--bone-map", args.bone_map),
                      ("--height", args.height),
                      ("--subject", None if args.subject == "auto" else args.subject)):
        if val is not None:
            opts += [flag, str(val)]
    if in_blender:
        import bpy

        return [bpy.app.binary_path, "--background", "--command", "depth_mocap", *opts]
    package = __name__.rpartition(".")[0] or "depth_mocap"
    boot = f"import sys; sys.argv[0] = 'depth-mocap'; from {package}.cli import main; sys.exit(main())"
    return [sys.executable, "-c", boot, *opts]


def cmd_convert(args, in_blender: bool = False) -> int:
    from .core.batch import find_clips, is_single_clip, run_batch

    _single_thread_blas()
    if is_single_clip(args.clip):
        return _convert_one(args, in_blender)
    clips = find_clips(args.clip)
    _convert_configs(args)  # refuse bad settings before starting any worker
    if args.rig:
        from .core.batch import parse_rig_spec

        parse_rig_spec(args.rig)
    out = Path(args.out)
    print(f"converting {len(clips)} clips from {args.clip} into {out} ({args.jobs or os.cpu_count()} at a time; "
          f"logs in {out / 'logs'})", file=sys.stderr)
    report = _run(run_batch(clips, out, lambda c, o: _worker_argv(args, in_blender, c, o), jobs=args.jobs))
    print(report.summary())
    return 1 if report.failed else 0


def cmd_retarget(args, in_blender: bool = False) -> int:
    """Retarget a tracked clip or a mocap file onto a humanoid robot (thesis Sec. 7.1, App. A)."""
    _single_thread_blas()
    from .core.robot.motion_files import ROBOT_OUTPUTS, write_robot_outputs
    from .core.robot.named import collision_for, load_robot
    from .core.robot.retarget import RobotRetargetConfig, retarget_job
    from .core.robot.source import load_source

    out = Path(args.out)
    existing = [out / n for n in ROBOT_OUTPUTS if (out / n).exists()]
    if existing and not args.overwrite:
        raise MocapError(f"{existing[0]} exists; pass --overwrite or choose another --out folder")
    if args.asf and not args.motion:
        raise MocapError("--asf goes with --motion FILE.amc")
    src_path = args.keypoints or args.motion
    joint_map, robot_map = _split_maps(args.map or [])
    if joint_map and not args.motion:
        raise MocapError("a joint map (--map) goes with --motion FILE (it names the mocap file's joints)")
    if args.motion:
        from .core.robot.source import source_from_motion_clip

        clip = _load_mocap(args.motion, args.asf, joint_map, in_blender)
        source = source_from_motion_clip(clip, kind=Path(args.motion).suffix.lower()[1:])
    else:
        source = load_source(src_path)
    if args.start or args.seconds:
        source = source.window(args.start, args.seconds)
    cfg = RobotRetargetConfig(rate_hz=args.rate, collision=not args.no_collision)
    from .core.robot.correspondence import load_correspondence
    model = load_robot(args.robot)
    corr = load_correspondence(model, robot_map)
    for note in model.notices + corr.notes:
        print(f"note: {note}", file=sys.stderr)
    collision = collision_for(model)
    result = _run(retarget_job(model, source, cfg, correspondence=corr, collision=collision))
    write_robot_outputs(result, out, overwrite=args.overwrite,
                        extra={"source": str(src_path), "robot_model": str(args.robot)})
    print(f"wrote {out}/{{{','.join(ROBOT_OUTPUTS)}}}: {result.summary()}")
    if args.no_blend:
        return 0
    try:
        import bpy  # noqa: F401
    except ImportError:
        print("(robot.blend skipped: it needs Blender's Python module; run from the project environment or "
              "as 'blender --background --command depth_mocap retarget ...')", file=sys.stderr)
        return 0
    _ensure_blender(in_blender)
    from .addon.robot import write_robot_blend

    path = write_robot_blend(model, result, out / "robot.blend")
    print(f"wrote {path}: the robot armature with its meshes and the motion baked as its action")
    return 0


def _split_maps(paths) -> tuple[str | None, str | None]:
    """--map files by their "format": (a mocap joint map, a robot correspondence), each at most once."""
    import json

    from .core.robot.correspondence import CORRESPONDENCE_FORMAT_ID
    joint_map = robot_map = None
    for p in paths:
        try:
            fmt = json.loads(Path(p).read_text()).get("format")
        except (OSError, ValueError, AttributeError) as exc:
            raise MocapError(f"--map {p}: cannot read it as a JSON map ({exc}); see docs/formats.md") from None
        if fmt == CORRESPONDENCE_FORMAT_ID:
            if robot_map is not None:
                raise MocapError(f"--map: two robot correspondence files ({robot_map}, {p}); give one")
            robot_map = p
        else:
            if joint_map is not None:
                raise MocapError(f"--map: two joint maps ({joint_map}, {p}); give one")
            joint_map = p           # the joint-map reader checks its own format and says what is wrong
    return joint_map, robot_map


#: --subject of track and convert
SUBJECT_HELP = ("whom to follow when several people are in view, chosen on the first frame with a person: auto "
                "(default: the person-like one nearest the camera and the image centre), nearest (to the camera), "
                "largest (body surface, m^2), center (nearest the image centre) or U,V (the person at, or nearest to, "
                "that full-image pixel); the same person is then followed through the clip (docs/multi_person.md)")


MAP_HELP = ("a joint map (JSON, docs/formats.md) naming the mocap file's joints where the automatic detection "
            "cannot: e.g. {\"format\": \"depth_mocap.jointmap/1\", \"joints\": {\"left_shoulder\": \"Bone07\"}}")
ROBOT_MAP_HELP = (MAP_HELP + "; or a robot correspondence (\"format\": \"depth_mocap.robot_correspondence/1\", "
                  "rigs/robots/*.json) placing the 14 key-points on the robot's links instead of finding them from "
                  "its structure; give --map twice for both")


def build_parser(prog: str = "depth-mocap") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="DepthMocap: markerless motion capture from depth clips")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="describe a depth clip")
    p.add_argument("clip")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("simulate", help="render a depth clip with ground truth from motion capture")
    p.add_argument("motion", help=".bvh, .fbx (through Blender's importer), or .amc (with --asf or the .asf beside it)")
    p.add_argument("--out", required=True, help="new clip folder")
    p.add_argument("--asf", default=None)
    p.add_argument("--map", default=None, metavar="MAP.json", help=MAP_HELP)
    p.add_argument("--camera", default="kinect_v1", help="sr3000, kinect_v1, kinect_v2, azure_nfov, azure_wfov")
    p.add_argument("--lens", default=None, metavar="PRESET",
                   help="render through a distorting lens: azure_kinect (the Azure Kinect depth camera's factory "
                        "model); the clip states it, so tracking undistorts (default: ideal pinhole)")
    p.add_argument("--scale", type=float, default=1.0, help="resolution scale of the camera preset (0.5: half)")
    p.add_argument("--subject", default=None, help="body shape, e.g. 'height=1.8,girth=1.1' (see docs/simulator.md)")
    p.add_argument("--body", default=None, metavar="NAME",
                   help="a skinned human mesh instead of the capsule body: a name from docs/bodies.md "
                        "(e.g. woman_163) or a .npz body file")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--seconds", type=float, default=None, help="length of motion to render (default: all)")
    p.add_argument("--start", type=float, default=0.0, help="start time in the motion, seconds")
    p.add_argument("--tpose-hold", type=float, default=1.0, help="T-pose hold prepended, seconds (0: none)")
    p.add_argument("--no-noise", action="store_true", help="exact depth, no sensor model")
    p.add_argument("--artefacts", action="store_true",
                   help="the camera's own artefacts too: shadows, multipath, masks, stereo holes (docs/sensors.md)")
    p.add_argument("--no-floor", action="store_true")
    p.add_argument("--walls", action="store_true")
    p.add_argument("--clutter", type=int, default=0, help="number of clutter objects")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("track", help="detect the 14 key-points in every frame of a clip")
    p.add_argument("clip")
    p.add_argument("--out", required=True, help="folder for keypoints.json (created)")
    p.add_argument("--body", choices=("full", "upper"), default="full")
    p.add_argument("--debug", action="store_true", help="also write overlay PNGs to OUT/debug/")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-solve", action="store_true",
                   help="detection only: write the raw detections as keypoints.json (no model fit)")
    p.add_argument("--solver-rate", type=float, default=100.0, metavar="HZ",
                   help="C-CLIK solver rate between frames (default 100)")
    p.add_argument("--height", type=float, default=None, metavar="M",
                   help="subject's stature, used for the model when neither a T-pose calibration nor the key-points "
                        "give the segment lengths")
    p.add_argument("--no-collision", action="store_true", help="solve without self-collision avoidance")
    p.add_argument("--no-undistort", action="store_true",
                   help="track on the pinhole model even when the clip states lens distortion (default: undistort)")
    p.add_argument("--method", choices=("features", "lpicp", "icp", "fused"), default=None,
                   help="fused: Bayesian fusion of key-point IK and dense fitting (thesis Ch. 6; the default, the "
                        "most accurate); features: key-points + C-CLIK (about 3x faster; the only one with "
                        "--no-solve); lpicp: LP body-part labeling + dense fitting (Ch. 5); icp: its plain-ICP "
                        "baseline")
    p.add_argument("--subject", default="auto", metavar="auto|nearest|largest|center|U,V",
                   help=SUBJECT_HELP)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("import", help="import a clip into a new Blender scene and save it")
    p.add_argument("clip")
    p.add_argument("--save", default=None, help="write the scene to this .blend")
    p.add_argument("--stride", type=int, default=2, help="point-cloud preview stride")
    p.add_argument("--cache", default=None, help="folder for converted clips")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("convert", help="track a clip (or every clip of a folder) and bake it into scene.blend")
    p.add_argument("clip", help="a clip, or a folder of clips (sub-folders and .npz/.mkv/.bag files)")
    p.add_argument("--out", required=True, help="output folder (a folder of clips: one sub-folder per clip + logs/)")
    p.add_argument("--rig", default=None, metavar="RIG.blend:ARMATURE",
                   help="retarget onto this armature of a .blend (default: the DepthMocap human rig)")
    p.add_argument("--bone-map", default=None, metavar="MAP.json", help="bone map for --rig (default: detected)")
    p.add_argument("--method", choices=("features", "lpicp", "icp", "fused"), default=None,
                   help="tracking method (default: fused; see 'depth-mocap track --help')")
    p.add_argument("--body", choices=("full", "upper"), default="full")
    p.add_argument("--subject", default="auto", metavar="auto|nearest|largest|center|U,V",
                   help=SUBJECT_HELP)
    p.add_argument("--solver-rate", type=float, default=100.0, metavar="HZ")
    p.add_argument("--height", type=float, default=None, metavar="M")
    p.add_argument("--no-collision", action="store_true")
    p.add_argument("--no-undistort", action="store_true", help="do not remove the clip's lens distortion")
    p.add_argument("--smooth", type=float, default=0.5, metavar="AMOUNT",
                   help="smoothing amount 0-1 (0: off; default 0.5)")
    p.add_argument("--no-foot-lock", action="store_true", help="do not pin the feet during floor contacts")
    p.add_argument("--heading", choices=("keep", "face_camera", "face_-y"), default="keep",
                   help="keep (default), face_camera (turn the subject to face the camera) or face_-y (to face -Y, Blender's front view)")
    p.add_argument("--root-motion", choices=("root_bone", "in_place", "object"), default="root_bone")
    p.add_argument("--frame-start", type=int, default=1, help="scene frame of the clip's first frame")
    p.add_argument("--with-clip", action="store_true",
                   help="also import the clip into scene.blend (depth camera + animated point cloud over the rig)")
    p.add_argument("--jobs", type=int, default=None, help="clips converted at a time (default: every core)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("retarget", help="retarget a tracked clip or a mocap file onto a humanoid robot")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--keypoints", metavar="FILE_OR_TRACK_DIR",
                     help="a 'depth-mocap track' output folder, its keypoints.json or poses.npz")
    src.add_argument("--motion", metavar="FILE",
                     help="a .bvh, an .fbx (through Blender's importer), or a CMU .amc (with --asf or the .asf beside it)")
    p.add_argument("--asf", default=None, help="skeleton of an .amc motion")
    p.add_argument("--map", action="append", default=None, metavar="MAP.json", help=ROBOT_MAP_HELP)
    p.add_argument("--robot", required=True, metavar="MODEL",
                   help="a .urdf, .xacro or MJCF .xml as its maker ships it, or g1 / talos (example-robot-data) / "
                        "asimo_like (ours)")
    p.add_argument("--out", required=True, help="folder for robot_motion.npz, robot_motion.csv, report.json")
    p.add_argument("--no-collision", action="store_true", help="retarget without self-collision avoidance")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="solver and output rate (default 100)")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="start time in the source, seconds")
    p.add_argument("--seconds", type=float, default=None, metavar="S", help="length to retarget (default: all)")
    p.add_argument("--no-blend", action="store_true", help="do not write robot.blend (the baked robot armature)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_retarget)
    return ap


#: core's errors name the config field or argument their advice is about (``MocapError.setting``);
#: the command line's own way to set it, added to the message
SETTING_FLAGS = {
    "overwrite": "--overwrite",
    "out_dir": "--out",
    "undistort": "--no-undistort (track, convert)",
    "noise": "leave out --no-noise",
    "joint_map": "--map MAP.json",
    "correspondence": "--map MAP.json (retarget)",
    "rig": "--rig RIG.blend:ARMATURE",
    "debug_dir": "--no-solve --debug (track)",
    "asf": "--asf ASF (retarget)",
}


def error_text(exc: MocapError) -> str:
    """``exc``'s message, with the command line's flag for the setting it names (``SETTING_FLAGS``)."""
    flag = SETTING_FLAGS.get(getattr(exc, "setting", None))
    return f"{exc} [command line: {flag}]" if flag else str(exc)


def _dispatch(argv, prog: str, in_blender: bool) -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        if args.func in (cmd_import, cmd_convert, cmd_retarget):
            return args.func(args, in_blender)
        return args.func(args)
    except MocapError as exc:
        print(f"error: {error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def main(argv=None) -> int:
    """Entry of the ``depth-mocap`` command."""
    try:
        status = _dispatch(sys.argv[1:] if argv is None else argv, "depth-mocap", in_blender=False)
    except SystemExit as exc:  # argparse
        status = int(exc.code or 0)
    if "bpy" in sys.modules and argv is None:  # the command, not a call from Python code
        from .addon import compat

        compat.exit_process(status)
    return status


def blender_command(argv) -> int:
    """Entry of ``blender --command depth_mocap ...`` (registered by the extension)."""
    try:
        return _dispatch(list(argv), "blender --command depth_mocap", in_blender=True)
    except SystemExit as exc:
        return int(exc.code or 0)
