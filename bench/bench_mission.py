"""Wall time of a mission (the C flight software on the simulator's slow path with a Python
planner above it, plus the truth judging: collision envelope, path, landing) and the operator
flights' outcomes over simulator seeds. Prints figures; no thresholds (docs/missions.md).

    .venv/bin/python bench/bench_mission.py [--seeds N]
"""
import argparse
import math
import time

import numpy as np

from hoverfly import mission as M
from hoverfly.planners.operator import OperatorPlanner
from hoverfly.robot import repo_root


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    a = ap.parse_args()
    for course in M.COURSES:
        script = repo_root() / "missions" / f"{course}_operator.csv"
        rows = []
        for seed in range(a.seeds):
            t0 = time.perf_counter()
            r = M.fly_mission(course, OperatorPlanner.from_file(script), seed=seed)
            rows.append((r, time.perf_counter() - t0))
        ok = [r for r, _ in rows if r.success]
        err = [r.landing_error_cm for r in ok]
        sim_s = rows[0][0].flight.duration_s
        wall = np.array([w for _, w in rows])
        print(f"{course}: operator script, seeds 0..{a.seeds - 1}: landed on the head and still {len(ok)}/{a.seeds}; "
              f"landing error RMS {math.sqrt(np.mean(np.square(err))) if err else float('nan'):.2f} cm "
              f"(max {max(err) if err else float('nan'):.2f}); time {np.mean([r.time_s for r, _ in rows]):.1f} s; "
              f"path {np.mean([r.path_length_m for r, _ in rows]):.2f} m; failures "
              f"{sorted({r.failure for r, _ in rows if r.failure}) or 'none'}")
        print(f"  wall per mission {wall.mean():.2f} s (min {wall.min():.2f}) for {sim_s:.0f} s simulated "
              f"({sim_s / wall.mean():.0f}x real time)")


if __name__ == "__main__":
    main()
