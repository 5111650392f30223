#!/usr/bin/env python3
"""Real-data benchmark (prints; not a test).

    python bench/bench_real_data.py [--data DIR] [--peers grid|default|none] [--json FILE]

1. BROAD: every trial, BROAD's inclination RMSE (deg): the flight software's attitude filter with
   the hoverfly stack's defaults (what the robot flies) and the paper's, VQF (6D) and ahrs'
   Mahony and Madgwick at their best common parameters from a small grid, in the same run.
2. TinySense: both Crazyflie flights, the C altitude and lateral filters against motion capture,
   next to the Crazyflie's own estimate scored the same way, and the published onboard numbers.
Data: --data, else HOVERFLY_DATA, else ../shared/data from the repository root.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("HOVERFLY_DATA", str(ROOT.parent / "shared" / "data")))
    ap.add_argument("--peers", choices=["grid", "default", "none"], default="grid")
    ap.add_argument("--json", help="also write every number as JSON here")
    args = ap.parse_args()
    data = Path(args.data)
    if not data.is_dir():
        print(f"bench_real_data: no data directory {data} (set --data or HOVERFLY_DATA)")
        return 0
    from hoverfly.analysis import broad, tinysense
    from hoverfly.analysis.commands import _jsonable

    out = {}
    if (data / "broad").is_dir():
        t0 = time.perf_counter()
        res = broad.validate(data / "broad", peers=args.peers)
        dt = time.perf_counter() - t0
        print(f"== BROAD inclination RMSE (deg), {len(res['trials'])} trials, one parameter set each "
              f"({dt:.0f} s)")
        print(broad.table(res))
        for pn, pr in res["peers"].items():
            grid = ", ".join(f"{tuple(g['params'].values())}: {g['mean_inclination_rmse_deg']:.3f}" for g in pr["grid"])
            print(f"  {pn} grid ({', '.join(pr['params'])}): {grid}")
        print("  published (BROAD paper, 9D): Mahony 3.70, Madgwick 2.71; VQF about 0.7")
        out["broad"] = res
    else:
        print(f"(no {data / 'broad'})")
    ts = data / "tinysense"
    flights = sorted(p for p in ts.glob("exp*") if p.is_dir()) if ts.is_dir() else []
    if flights:
        print("\n== TinySense Crazyflie flights: RMSE against motion capture over the airborne window")
        print("   (ours: the vehicle's tilt gain and lateral process noise identified on the OTHER flight,")
        print("    held out; uncalibrated: physics gain 1 and the stack's process noise)")
        print(f"{'flight':<8}{'altitude m':>12}{'onboard':>10}{'fwd vel m/s':>13}{'onboard':>10}"
              f"{'uncalibrated':>14}{'calibrated on':>15}{'offset ms':>11}")
        out["tinysense"] = {}
        for f in flights:
            others = [o for o in flights if o != f]
            r = tinysense.validate(f, calibration=others[0] if others else None)
            d = r["detail"]
            cal = d["calibration"]["flight"] if d["calibration"] else "-"
            print(f"{f.name:<8}{r['altitude_rmse_m']:12.4f}{r['onboard_altitude_rmse_m']:10.4f}"
                  f"{r['velocity_rmse_mps']:13.4f}{r['onboard_velocity_rmse_mps']:10.4f}"
                  f"{d['velocity_rmse_mps_uncalibrated']:14.4f}{Path(cal).name:>15}{1e3 * r['time_offset_s']:11.1f}")
            out["tinysense"][f.name] = r
        print(f"{'published':<8}{'':>12}{0.021:10.3f}{'':>13}{0.075:10.3f}   (the Crazyflie's onboard filter)")
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(out), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
