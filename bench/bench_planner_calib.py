"""The planner's twin-measured calibrations, with the simulator's truth (which the planner never
sees): nav's lead along the way in when the first raster line starts (along_lead_fraction), over
the final descent (descent_lead_per_m), the chord fixes' bias along their out leg (edge_lag_s),
the drift prediction from the latest fix to the drive cut against what nav did (drift_fraction),
and where the robot was at the cut. Prints; not a test.

    .venv/bin/python bench/bench_planner_calib.py --course course1 --runs 30 --seed 7 [--air draft] [--param edge_lag_s=0]

Run i flies the layout and simulator seed of bench_planner_batch.py's run i. Runs with a second
take-off are left out of the fix and cut figures (their nav frame moved). The axes: u is +x, w
+y (both courses fly in along +x from the pad at the origin).
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Dict, List

import numpy as np

from hoverfly.mission import AIRS, course_spec, fly_mission
from hoverfly.planners.auto import AutoPlanner


class _Logged(AutoPlanner):
    """AutoPlanner that keeps the C planner's state after every update (for the figures only)."""

    def update(self, obs):
        out = super().update(obs)
        st = self._c.state
        self.log[-1].update(ht=st["ht_ms"], fix_u=st["fix_u"], fix_w=st["fix_w"], drift_u=st["drift_u"],
                            drift_w=st["drift_w"], head_m=st["head_m"], takeoffs=st["takeoffs"])
        return out


def _at(flight, t: float) -> int:
    return int(min(np.searchsorted(flight.time_s, t), len(flight.time_s) - 1))


def measure(course: str, seed: int, i: int, params: Dict[str, float], air: str) -> Dict[str, float]:
    spec = course_spec(course, np.random.default_rng([seed, i]))
    p = _Logged(params)
    r = fly_mission(spec, p, seed=seed * 1000 + i, duration_s=AutoPlanner.DURATION_S, plant_overrides=AIRS[air])
    f, fl, prior = r.flight, spec.flower, spec.flower_prior().pos_m
    nav = f.estimates["nav.pos_m"]
    err = lambda k, ax: float(nav[k, ax] - f.pos_m[k, ax])  # noqa: E731  nav minus truth
    d: Dict[str, float] = {"success": float(r.success)}
    speed = p.params["search_speed_ms"]
    for e in p.log:  # the first raster line under way: operator rates along -x at search speed
        if e["phase"] == "search" and e["request"] == "operator" and e["rate"][0] < -0.9 * speed and e["rate"][2] == 0.0:
            d["lead_first_line_cm"] = 100 * err(_at(f, e["t_s"]), 0)
            break
    cut = [e for e in p.log if e["request"] == "disarm"]
    if not cut or cut[0]["takeoffs"] != 1:
        return d
    e = cut[0]
    k = _at(f, e["t_s"])
    starts = [j for j in range(1, len(p.log)) if p.log[j]["phase"] == "descend" and p.log[j - 1]["phase"] != "descend"]
    if starts:
        k0 = _at(f, p.log[starts[-1]]["t_s"])
        d["descent_lead_mm"] = 1000 * (err(k, 0) - err(k0, 0))
        d["descent_m"] = float(f.pos_m[k0, 2] - f.pos_m[k, 2])
    d["cut_u_cm"] = 100 * float(f.pos_m[k, 0] - fl.x_m)
    d["cut_w_cm"] = 100 * float(f.pos_m[k, 1] - fl.y_m)
    hts = np.array([x["ht"] for x in p.log])
    ts = np.array([x["t_s"] for x in p.log])
    head = (fl.x_m - prior[0], fl.y_m - prior[1])
    for name, ax, out_sign in (("u", 0, -1.0), ("w", 1, 1.0)):  # u lines fly out along -x, w lines along +y
        v = e["fix_" + name]
        for j in (0, 1):
            if v[2 * j + 1] <= 0.0:
                continue
            tf = float(np.interp(v[2 * j + 1], hts, ts))
            # where the head was in nav at the fix's time, against the fix, along the out leg
            d[f"fix_{name}{j}_out_cm"] = 100 * out_sign * (v[2 * j] - (head[ax] + err(_at(f, tf), ax)))
        if v[3] > 0.0:
            tf = float(np.interp(v[3], hts, ts))
            d[f"drift_pred_{name}_cm"] = 100 * e["drift_" + name] * (e["ht"] - v[3])
            d[f"drift_true_{name}_cm"] = 100 * (err(k, ax) - err(_at(f, tf), ax))
    return d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="course1", choices=["course1", "course2"])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--air", choices=list(AIRS), default="still")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE: a planner parameter (repeatable)")
    a = ap.parse_args()
    if a.runs < 1:
        print(f"bench_planner_calib: --runs must be at least 1, got {a.runs}", file=sys.stderr)
        return 2
    params: Dict[str, float] = {}
    for kv in a.param:
        name, _, value = kv.partition("=")
        try:
            params[name] = float(value)
            AutoPlanner(params)
        except (ValueError, KeyError) as exc:
            print(f"bench_planner_calib: --param {kv!r}: {exc}", file=sys.stderr)
            return 2
    rows: List[Dict[str, float]] = [measure(a.course, a.seed, i, params, a.air) for i in range(a.runs)]
    ok = sum(r["success"] for r in rows)
    print(f"{a.course} ({a.air} air), {a.runs} runs from seed {a.seed} {params or ''}: landed {ok:.0f} / {a.runs}; "
          "nav minus truth / fixes against the head in nav (runs with one take-off and a cut):")

    def show(key: str, what: str, unit: str) -> None:
        v = [r[key] for r in rows if key in r]
        if v:
            print(f"  {what:58s} n {len(v):3d}  mean {np.mean(v):+6.2f}  std {np.std(v):5.2f}  "
                  f"min {np.min(v):+6.2f}  max {np.max(v):+6.2f} {unit}")

    show("lead_first_line_cm", "nav lead along u as the first raster line starts", "cm")
    show("descent_lead_mm", "nav lead along u over the final descent", "mm")
    show("descent_m", "  ... over a descent of", "m")
    for name in ("u", "w"):
        show(f"fix_{name}0_out_cm", f"first {name} fix along its out leg", "cm")
        show(f"fix_{name}1_out_cm", f"latest {name} fix along its out leg", "cm")
        show(f"drift_pred_{name}_cm", f"the fixes' rate x height-time along {name}, latest fix -> cut", "cm")
        show(f"drift_true_{name}_cm", f"nav's error change along {name}, latest fix -> cut", "cm")
    pairs = [(r["drift_pred_u_cm"], r["drift_true_u_cm"]) for r in rows if "drift_pred_u_cm" in r]
    if len(pairs) > 2:
        c = np.corrcoef(np.array(pairs).T)[0, 1]
        print(f"  {'correlation of predicted and true drift along u':58s} {c if math.isfinite(c) else float('nan'):+.2f}")
    show("cut_u_cm", "the robot at the drive cut minus the head centre, x", "cm")
    show("cut_w_cm", "the robot at the drive cut minus the head centre, y", "cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
