"""`hoverfly identify` and `hoverfly sim2real` (registered by cli.py)."""
from __future__ import annotations

import json
import sys


def _cmd_tinysense(a) -> int:
    from ..analysis._io import DataError
    from . import real
    from .report import _fmt

    if a.out or a.mocap:
        print(f"hoverfly identify: {a.log}: a TinySense flight directory carries its own mocap file and no robot "
              "description to fit (--out and MOCAP do not apply)", file=sys.stderr)
        return 2
    try:
        r = real.tinysense(a.log, n_boot=a.boot)
    except (DataError, ValueError) as e:
        print(f"hoverfly identify: {e}", file=sys.stderr)
        return 2
    if a.json:
        json.dump({"flight": r["flight"], "marker_to_body_yaw_deg": r["marker_to_body_yaw_deg"],
                   "estimates": {k: e.as_dict() for k, e in r["estimates"].items()},
                   "not_identified": [n.as_dict() for n in r["not_identified"]]}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"identified from the TinySense flight {r['flight']} (marker-to-body yaw {r['marker_to_body_yaw_deg']:.2f} deg)")
    for e in r["estimates"].values():
        print(f"  {e.name} = {_fmt(e.value, e.sigma)} {e.unit}    ({e.method}{'; ' + e.detail if e.detail else ''})")
    print("not identified:")
    for n in r["not_identified"]:
        print(f"  {n.name}: {n.reason}")
    return 0


def _cmd_identify(a) -> int:
    from pathlib import Path

    from . import identify
    from .stats import IdentifyError
    from .writer import write_fitted

    if Path(a.log).is_dir():
        return _cmd_tinysense(a)

    try:
        res = identify(a.log, a.mocap, robot=a.robot, config=a.config, n_boot=a.boot)
    except IdentifyError as e:
        print(f"hoverfly identify: {e}", file=sys.stderr)
        return 2
    written = write_fitted(res, a.out) if a.out else []
    if a.json:
        d = res.as_dict()
        d["written"] = {"file": a.out, "keys": written} if a.out else None
        json.dump(d, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(res.report())
        if a.out:
            print(f"\nwrote {a.out} ({len(written)} values: {', '.join(written)})")
    return 0


def _cmd_sim2real(a) -> int:
    from .. import sim2real
    from .stats import IdentifyError

    try:
        return sim2real.run_cli(a.log, a.mocap, a.robot, a.config, plots=a.plots, as_json=a.json)
    except IdentifyError as e:
        print(f"hoverfly sim2real: {e}", file=sys.stderr)
        return 2


def add_parsers(sub) -> None:
    p = sub.add_parser("identify", help="fit the twin to a flight-recorder dump (and motion capture)")
    p.add_argument("log", help="flight-recorder dump (hoverfly fly --record, the board's hf_recorder_dump), "
                               "or a TinySense flight directory (cf_*.csv + mocap_*.csv)")
    p.add_argument("mocap", nargs="?", help="motion-capture CSV (time, position, quaternion by name)")
    p.add_argument("--robot", default="hsiao2026", help="the robot description the fit starts from")
    p.add_argument("--config", default="with_mcu", help="mass configuration (default with_mcu)")
    p.add_argument("--out", help="write the fitted description (a normal robot TOML) here")
    p.add_argument("--boot", type=int, default=100, help="bootstrap resamples (default 100)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_identify)
    p = sub.add_parser("sim2real", help="open- and closed-loop prediction errors of the twin against a flight")
    p.add_argument("log")
    p.add_argument("mocap")
    p.add_argument("--robot", default="hsiao2026", help="the (fitted) robot description")
    p.add_argument("--config", default="with_mcu")
    p.add_argument("--plots", help="write the figures into this directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_sim2real)
