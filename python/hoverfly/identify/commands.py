"""`hoverfly identify` and `hoverfly sim2real` (registered by cli.py)."""
from __future__ import annotations

import json
import sys


def _cmd_identify(a) -> int:
    from . import identify
    from .stats import IdentifyError
    from .writer import write_fitted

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
    p.add_argument("log", help="flight-recorder dump (hoverfly fly --record, the board's hf_recorder_dump)")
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
