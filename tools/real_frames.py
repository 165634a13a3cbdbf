"""Track the 12 real Kinect v1 frames of a person (``../shared/data/sensors/kinect_v1_people``) with
every method, check what can be checked without ground truth, and write the overlays a person can
look at into ``docs/real_frames/`` plus the table ``docs/real_frames.md``.

    .venv/dev/bin/python tools/real_frames.py [--data DIR] [--out docs]

The checks (the same functions ``tests/test_real_frames.py`` asserts) are in
:mod:`depth_mocap.core.evaluate_real`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "sensors" / "kinect_v1_people"))
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--methods", default="fused,features,lpicp,icp")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT.parent))
    from depth_mocap.core.evaluate_real import real_frame_report

    out = Path(a.out)
    text = real_frame_report(Path(a.data), out / "real_frames", tuple(a.methods.split(",")))
    (out / "real_frames.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
