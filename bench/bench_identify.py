"""Identification on perturbed twins: hidden parameter sets (seeds), identification flight, recorder
dump + motion capture, identify() from the files alone; recovered vs true with the 1-sigma
uncertainty and whether each lies within 3 sigma.

    .venv/bin/python bench/bench_identify.py [--seeds 1,2,3,4,5] [--duration 16] [--boot 100]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from hoverfly.identify import identify, twin


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--duration", type=float, default=16.0)
    ap.add_argument("--boot", type=int, default=100)
    a = ap.parse_args()
    tot, ok_n = 0, 0
    per = {}
    with tempfile.TemporaryDirectory() as d:
        for seed in [int(s) for s in a.seeds.split(",")]:
            h = twin.perturbation(seed)
            log, mo = Path(d) / f"s{seed}.bin", Path(d) / f"s{seed}.csv"
            t0 = time.time()
            twin.fly(h, log, mo, duration_s=a.duration, seed=seed)
            res = identify(log, mo, n_boot=a.boot)
            rows = twin.compare(res, twin.truth(h))
            print(f"\n=== hidden set {seed} ({time.time() - t0:.1f} s) ===")
            print(f"{'quantity':<24}{'el':>3}{'true':>14}{'recovered':>14}{'sigma':>12}{'err/sigma':>10}  within 3 sigma")
            for name, i, tv, v, s, ok in rows:
                z = abs(v - tv) / s if s > 0 else (0.0 if ok else float("inf"))
                print(f"{name:<24}{i:>3}{tv:>14.6g}{v:>14.6g}{s:>12.3g}{z:>10.2f}  {'yes' if ok else 'NO'}")
                tot += 1
                ok_n += ok
                p = per.setdefault(name, [0, 0, []])
                p[0] += 1
                p[1] += ok
                p[2].append((tv, v, s, z))
            print("not identified: " + "; ".join(n.name for n in res.not_identified))
    print(f"\nsummary: {ok_n} of {tot} recovered values within 3 sigma of the hidden truth")
    print(f"  {'quantity':<24} within  {'hidden range':>24}  {'median |err|':>12} {'max |err|':>10} {'median sigma':>12} {'max err/sigma':>13}")
    for name, (n, k, vals) in per.items():
        t = np.array([x[0] for x in vals])
        e = np.abs(np.array([x[1] - x[0] for x in vals]))
        sg = np.array([x[2] for x in vals])
        z = np.array([x[3] for x in vals])
        print(f"  {name:<24} {k:>2}/{n:<3} {t.min():>11.4g} .. {t.max():<11.4g} {np.median(e):>12.3g} {e.max():>10.3g} "
              f"{np.median(sg):>12.3g} {z.max():>13.2f}")


if __name__ == "__main__":
    main()
