"""Batches of autonomous missions (AutoPlanner) on randomized courses: success rate, landing error
RMS, failures by cause. Prints; not a test.

    .venv/bin/python bench/bench_planner_batch.py --course course1 --runs 100 --seed 0 [--air draft|still] [--json FILE]

The course layout of run i comes from np.random.default_rng([seed, i]) and the simulator's seed is
seed * 1000 + i (hoverfly.mission.fly_batch). Missions are flown for AutoPlanner.DURATION_S.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

from hoverfly.mission import AIRS, fly_batch
from hoverfly.planners.auto import AutoPlanner


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="course1", choices=["course1", "course2"])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--air", choices=list(AIRS), default="still", help="still (default) or the arena draft")
    ap.add_argument("--json", help="write the whole summary (every run) to this file")
    a = ap.parse_args()
    t0 = time.time()
    s = fly_batch(a.course, AutoPlanner, a.runs, a.seed, duration_s=AutoPlanner.DURATION_S,
                  plant_overrides=AIRS[a.air])
    e = s["landing_error_rms_cm"]
    times = [r["time_s"] for r in s["results"] if r["success"]]
    print(f"{a.course} ({a.air} air): {a.runs} randomized runs from seed {a.seed}: success_rate {s['success_rate']:.2f}, "
          f"landing_error_rms_cm {'n/a' if e is None else f'{e:.2f}'} (landed on the head), "
          f"touched-down RMS {s['landing_error_rms_touched_down_cm'] or float('nan'):.2f} cm, "
          f"failures {s['failures'] or 'none'}, mission time {sum(times) / max(len(times), 1):.1f} s mean, "
          f"{time.time() - t0:.0f} s wall")
    for r in s["results"]:
        if not r["success"]:
            print(f"  seed {r['seed']}: {r['failure']} (error {r['landing_error_cm']:.1f} cm, "
                  f"collided_with {r['collided_with']}, flower {[round(v, 3) for v in r['flower_pos_m']]})")
    if a.json:
        d = os.path.dirname(os.path.abspath(a.json))
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(s, fh, indent=1)
        os.replace(tmp, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
