"""Cut a BVH file down to a few seconds: the HIERARCHY and the MOTION header are kept as they are,
only the ``Frames:`` count changes, and the frame lines kept are copied byte for byte.

    .venv/dev/bin/python tools/trim_bvh.py IN.bvh OUT.bvh --seconds 3 [--start 0]

Used to make the small real-set files the tests read (tests/test_motion_naming.py); keep each
set's licence beside them.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path


def trim_bvh_text(text: str, start_s: float, seconds: float) -> str:
    """``text`` with only the frames from ``start_s`` for ``seconds`` (at least one frame)."""
    lines = text.splitlines(keepends=True)
    try:
        m = next(i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION")
    except StopIteration:
        raise SystemExit("no MOTION line: not a BVH file") from None
    frames_i, time_i = m + 1, m + 2
    if not re.match(r"\s*Frames\s*:", lines[frames_i]) or not re.match(r"\s*Frame\s*Time\s*:", lines[time_i]):
        raise SystemExit("expected 'Frames:' and 'Frame Time:' after MOTION")
    dt = float(lines[time_i].split(":", 1)[1])
    data = [ln for ln in lines[time_i + 1:] if ln.strip()]
    first = int(round(start_s / dt))
    count = max(1, int(round(seconds / dt)) + 1)
    kept = data[first:first + count]
    if not kept:
        raise SystemExit(f"the file has {len(data)} frames; nothing from {start_s} s on")
    head = lines[:frames_i]
    sep = re.match(r"(\s*Frames\s*:\s*)", lines[frames_i]).group(1)
    eol = "\r\n" if lines[frames_i].endswith("\r\n") else "\n"
    return "".join(head) + f"{sep}{len(kept)}{eol}" + lines[time_i] + "".join(kept)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--start", type=float, default=0.0)
    a = ap.parse_args(argv)
    with open(a.src, encoding="utf-8", errors="replace", newline="") as fh:   # keep the file's line ends
        text = fh.read()
    out = trim_bvh_text(text, a.start, a.seconds)
    Path(a.dst).parent.mkdir(parents=True, exist_ok=True)
    Path(a.dst).write_text(out, encoding="utf-8", newline="")
    print(f"wrote {a.dst}: {out.count(chr(10))} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
