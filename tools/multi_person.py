"""Measure the detector on the scenarios with other people (``docs/multi_person.md``'s table).

    .venv/dev/bin/python tools/multi_person.py [--seeds 0,1,2,3,4] [--subject auto]

Each scenario is rendered once (with its label images) and tracked with the default detector,
its template sampling seeded with every seed; per scenario the table gives, over the seeds, the
focus key-points found and their median error during the event frames, the same over the whole
clip, the key-points pulled onto another person and the frames whose segmented person was
someone else (both must be 0) or nobody (the subject hidden). The measures are
:mod:`depth_mocap.core.evaluate_people`'s, which ``tests/test_multi_person.py`` asserts.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("second_person_behind", "two_people_crossing", "three_people_crossing", "person_stops_in_front")


def _span(vals, fmt):
    lo, hi = min(vals), max(vals)
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)}-{fmt(hi)}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2,3,4", help="detector seeds (comma-separated)")
    ap.add_argument("--subject", default="auto", help="DetectConfig.subject")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT.parent))
    from depth_mocap.core.detect import DetectConfig
    from depth_mocap.core.evaluate_people import render_people_scenario, run_people_scenario
    from depth_mocap.core.sim import scenarios as S

    seeds = [int(s) for s in a.seeds.split(",")]
    cfg = DetectConfig(subject=a.subject)
    pct = lambda v: f"{100 * v:.1f} %"  # noqa: E731
    cm = lambda v: f"{100 * v:.1f} cm"  # noqa: E731
    lines = ["| scenario | event frames | event: focus found | event: median | clip: found | clip: median | "
             "pulled key-points | frames on another person | frames with nobody |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in a.scenarios.split(","):
        pc = render_people_scenario(S.build_scenario(name))
        rows = [run_people_scenario(pc, cfg, s).row() for s in seeds]
        for r in rows:
            print(r, file=sys.stderr, flush=True)
        g = lambda k: [r[k] for r in rows]  # noqa: E731
        lines.append(f"| {name} | {rows[0]['event_frames']} of {rows[0]['n_frames']} | {_span(g('event_found'), pct)} | "
                     f"{_span(g('event_median_m'), cm)} | {_span(g('clip_found'), pct)} | {_span(g('clip_median_m'), cm)} | "
                     f"{sum(g('pulled'))} | {sum(g('frames_other_person'))} | {_span(g('frames_nobody'), str)} |")
    print(f"seeds {a.seeds}, subject {cfg.subject!r} (ranges over the seeds; pulled / another person: totals)")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
