"""Batch conversion: many clips, one worker process per clip, every core busy, one log per clip.

:func:`find_clips` lists the clips of a folder; :func:`run_batch` runs a command per clip in
parallel worker processes (each writes its own log and output folder), carries on past a clip
that fails, and returns a :class:`BatchReport`. It is a generator yielding :class:`Progress`
("convert", clips finished, clips). Workers are separate processes because Blender's module
holds one scene per process, and so that a crash in one clip cannot take the others down.
"""
from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from .errors import ClipFormatError, ConfigError
from .progress import Job, Progress

__all__ = ["CLIP_SUFFIXES", "RigSpec", "parse_rig_spec", "find_clips", "is_single_clip", "output_names", "ClipOutcome", "BatchReport", "run_batch"]

#: file types a folder of clips may hold beside clip folders (canonical, TUM)
CLIP_SUFFIXES = (".npz", ".mkv", ".bag")


@dataclass(frozen=True)
class RigSpec:
    """``RIG.blend:ARMATURE``: a .blend file and the name of the armature object in it."""

    blend_path: str
    armature: str


def parse_rig_spec(text: str) -> RigSpec:
    path, sep, name = str(text).rpartition(":")
    if not sep or not path.lower().endswith(".blend") or not name:
        raise ConfigError(f"a rig is given as RIG.blend:ARMATURE (the .blend file and the armature object's name); "
                          f"got {text!r}", setting="rig")
    p = Path(path).expanduser().resolve()
    if not p.is_file():
        raise ClipFormatError(f"rig file {p} does not exist")
    return RigSpec(str(p), name)


def is_single_clip(path: str | os.PathLike) -> bool:
    """True when ``path`` is itself a clip (a clip file, or a folder in a clip format)."""
    from .clip import detect_format

    p = Path(path)
    if p.is_file() and p.name in ("camera.json", "depth.txt"):
        return True
    try:
        detect_format(p)
        return True
    except ClipFormatError:
        if p.is_dir():
            return False
        raise


def find_clips(folder: str | os.PathLike) -> list[Path]:
    """The clips of a folder, sorted: every sub-folder (a clip folder, or a broken one that then
    fails with its own message) and every ``.npz`` / ``.mkv`` / ``.bag`` file. Hidden entries and
    the output folders of an earlier batch (``logs/``) are skipped."""
    d = Path(folder)
    if not d.is_dir():
        raise ClipFormatError(f"{d}: no such folder")
    clips = [p for p in sorted(d.iterdir()) if not p.name.startswith(".") and p.name != "logs"
             and (p.is_dir() or p.suffix.lower() in CLIP_SUFFIXES)]
    if not clips:
        raise ClipFormatError(f"{d} holds no clips (sub-folders in a clip format, or {', '.join(CLIP_SUFFIXES)} "
                              "files)")
    return clips


def output_names(clips: Sequence[Path]) -> list[str]:
    """A distinct output folder name per clip: the stem, with the extension added where two clips
    share a stem (``walk.npz`` and ``walk.mkv`` -> ``walk_npz``, ``walk_mkv``)."""
    stems = [p.stem if p.is_file() else p.name for p in clips]
    names = []
    for p, s in zip(clips, stems):
        names.append(f"{s}_{p.suffix.lstrip('.').lower()}" if stems.count(s) > 1 and p.suffix else s)
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0)
        seen[n] = k + 1
        out.append(n if k == 0 else f"{n}_{k + 1}")
    return out


@dataclass(frozen=True)
class ClipOutcome:
    """One clip of a batch: ``status`` 0 = converted; ``message`` the worker's last error line."""

    clip: str
    out_dir: str
    log: str
    status: int
    seconds: float
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == 0


@dataclass(frozen=True)
class BatchReport:
    outcomes: tuple[ClipOutcome, ...]
    seconds: float
    jobs: int

    @property
    def failed(self) -> list[ClipOutcome]:
        return [o for o in self.outcomes if not o.ok]

    def summary(self) -> str:
        n, bad = len(self.outcomes), self.failed
        text = (f"converted {n - len(bad)} of {n} clips in {self.seconds:.1f} s with {self.jobs} worker"
                f"{'s' if self.jobs != 1 else ''}")
        if bad:
            text += "; failed:\n" + "\n".join(f"  {o.clip}: {o.message or f'exit status {o.status}'} (log: {o.log})"
                                              for o in bad)
        return text


def _last_error(log: Path) -> str:
    try:
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    for line in reversed(lines):
        if line.startswith("error: "):
            return line[len("error: "):]
    tail = [ln for ln in lines if ln.strip()]
    return tail[-1].strip() if tail else ""


def run_batch(clips: Sequence[Path], out_root: str | os.PathLike, command: Callable[[Path, Path], list[str]],
              jobs: int | None = None, env: dict | None = None) -> "Job[BatchReport]":
    """Run ``command(clip, out_dir)`` (an argv list) for every clip, ``jobs`` at a time (default:
    every core), with output and errors of each in ``out_root/logs/<name>.log``. Closing the
    generator stops the running workers."""
    clips = [Path(c) for c in clips]
    if not clips:
        raise ConfigError("no clips to convert")
    jobs = max(1, min(int(jobs or os.cpu_count() or 1), len(clips)))
    root = Path(out_root)
    logs = root / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    names = output_names(clips)
    worker_env = dict(os.environ if env is None else env)
    # each worker gets one core's worth of BLAS threads: the cores are shared by the workers
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        worker_env[var] = "1"
    pending = list(range(len(clips)))
    running: dict[int, tuple[subprocess.Popen, float, object]] = {}
    outcomes: dict[int, ClipOutcome] = {}
    t0 = time.perf_counter()
    try:
        yield Progress("convert", 0, len(clips))
        while pending or running:
            while pending and len(running) < jobs:
                i = pending.pop(0)
                log = logs / f"{names[i]}.log"
                fh = open(log, "w", encoding="utf-8")
                argv = command(clips[i], root / names[i])
                fh.write("$ " + " ".join(str(a) for a in argv) + "\n")
                fh.flush()
                proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        env=worker_env)
                running[i] = (proc, time.perf_counter(), fh)
            time.sleep(0.05)
            for i in [k for k, (p, _, _) in running.items() if p.poll() is not None]:
                proc, t_start, fh = running.pop(i)
                fh.close()
                log = logs / f"{names[i]}.log"
                status = proc.returncode
                outcomes[i] = ClipOutcome(str(clips[i]), str(root / names[i]), str(log), status,
                                          time.perf_counter() - t_start, "" if status == 0 else _last_error(log))
                yield Progress("convert", len(outcomes), len(clips))
    finally:
        for proc, _, fh in running.values():
            proc.kill()
            proc.wait()
            fh.close()
    return BatchReport(tuple(outcomes[i] for i in range(len(clips))), time.perf_counter() - t0, jobs)
