"""The ``hoverfly`` command line.

    hoverfly params [--stack paper|hoverfly] [--json]   the parameter table (defaults of a stack)
    hoverfly fields {params,input,command,output,state}  a struct's field table
    hoverfly calibrate LOG.npz [--out cal.bin] [--expected-tof-m D] [--json]
                                                        calibration store from a logged flight
    hoverfly fly NAME [--seed N] [--repeats N] [--stack S] [--computer C] [--plots DIR] [--json]
                 [--record FILE]                        fly a named experiment, print its metrics
                                                        (--record: the flight recorder's dump of it)
    hoverfly firmware cost [--json] [--chart PNG]      the flight software on an emulated Cortex-M4F:
                                                        instructions, cycle bound, bus, flash/RAM, recorder
    hoverfly replay DUMP [--verify] [--truth OUT] [--csv/--parquet/--mat/--plot F]
                                                        decode a flight-recorder dump and re-run it
    hoverfly report [--repeats N] [--out DIR] [--json FILE] [--short]
                                                        every experiment, both stacks: the paper's table beside ours
    hoverfly budget [ROBOT.toml] [--whatif all|NAME,..] [--figure PNG] [--json]
                                                        mass, lift-to-weight, power, rates vs the paper's criteria
    hoverfly analyze LOG MOCAP [--json] [--out DIR]     a logged flight against motion capture (sync, align, score)
    hoverfly estimate-attitude IN.npz OUT.npz           the C attitude filter over an IMU recording
    hoverfly validate broad DIR [--json]                BROAD trials: ours, the paper's, VQF, ahrs Mahony/Madgwick
    hoverfly validate tinysense DIR [--calibrate-on OTHER] [--json]   a Crazyflie flight: altitude, fwd velocity
    hoverfly mission COURSE --planner operator|auto [--script FILE] [--runs N --seed S] [--air still|draft] [--plots DIR] [--json]
                                                        an obstacle course to the sunflower (docs/missions.md)
    hoverfly teleop COURSE [--keys FILE]                fly the twin live from the keyboard
    hoverfly identify LOG [MOCAP] --robot R --out FITTED.toml   fit the twin to a flight log (docs/identify.md)
    hoverfly sim2real LOG MOCAP --robot FITTED.toml [--plots DIR] [--json]   twin vs flight prediction errors
    hoverfly version
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Optional, Sequence

from . import __version__


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not the usage block
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _f32_text(value: float) -> str:
    import numpy as np

    return str(np.float32(value))


def _f32_json(value):
    # The shortest decimal that reads back to the same float32.
    if isinstance(value, list):
        return [_f32_json(v) for v in value]
    return float(_f32_text(value))


def _cmd_params(args) -> int:
    from . import firmware

    params = firmware.default_params(args.stack)
    if args.json:
        json.dump({k: _f32_json(v) for k, v in params.items()}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    width = max(len(k) for k in params)
    for name, value in params.items():
        if isinstance(value, list):
            text = "[" + ", ".join(_f32_text(v) for v in value) + "]"
        else:
            text = _f32_text(value)
        print(f"{name:<{width}}  {text}")
    return 0


def _cmd_fields(args) -> int:
    from . import firmware

    for name, type_name, count in firmware.fields(args.struct):
        print(f"{name:<32} {type_name:<5} {count}")
    return 0


def _cmd_calibrate(args) -> int:
    from . import calibrate

    return calibrate.run_cli(args.log, args.out, args.stack, args.expected_tof_m, args.net_yaw_rad, args.json)


def _cmd_fly(args) -> int:
    import math

    from . import experiments

    kwargs = {"stack": args.stack, "mode": args.mode}
    if args.computer:
        kwargs["computer"] = args.computer
    if getattr(args, "short", False):  # experiments: the CI-length version
        kwargs["short"] = True
    if args.name not in experiments.EXPERIMENTS:
        raise ValueError(f"unknown experiment {args.name!r}: one of {', '.join(experiments.EXPERIMENTS)}")
    rows = []
    for i in range(args.repeats):
        seed = args.seed + i
        flight, metrics = experiments.run(args.name, seed=seed, **kwargs)
        rows.append(metrics)
        if args.plots and i == 0:
            from .plots import plot_flight

            files = plot_flight(flight, args.plots, f"{args.name}_{args.stack}_seed{seed}",
                                title=f"{args.name}, {args.stack} stack, {metrics['computer']} computer, seed {seed}")
            for f in files:
                print(f"wrote {f}", file=sys.stderr)
        if getattr(args, "record", None) and i == 0:  # the flight recorder's dump (hoverfly replay reads it)
            from .replay import record_flight

            r = record_flight(flight, args.record)
            print(f"wrote {r['file']}: flight recorder dump, {r['ticks']} ticks, {r['bytes']} bytes, "
                  f"{r['bytes_per_tick']} bytes/tick ({r['seconds_in_200kb']} s in 200 KB)", file=sys.stderr)
    if args.json:
        json.dump(rows if args.repeats > 1 else rows[0], sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
        return 0
    first = rows[0]
    print(f"{args.name}: {args.stack} stack, {first['computer']} computer, {first.get('config')}, "
          f"{args.mode} mode, seeds {args.seed}..{args.seed + args.repeats - 1}")
    keys = [k for k, v in first.items() if isinstance(v, float)]
    width = max(len(k) for k in keys)

    def line(k: str) -> None:
        vals = [r[k] for r in rows]
        mean = sum(vals) / len(vals)
        sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
        print(f"  {k:<{width}}  {mean:9.3f}" + (f" ± {sd:.3f}" if len(vals) > 1 else ""))

    for k in keys:
        if not k.startswith("diag_"):
            line(k)
    print(f"  {'crashed':<{width}}  {sum(bool(r['crashed']) for r in rows)} of {len(rows)}")
    diag = [k for k in keys if k.startswith("diag_")]
    if diag:  # what the report's "why" rests on (hoverfly.analysis.misses), not metrics
        print("diagnostics (hoverfly.analysis.misses):")
        for k in diag:
            line(k)
    return 0


def _cmd_firmware_cost(args) -> int:
    from . import firmware_cost

    return firmware_cost.from_args(args)


def _cmd_replay(args) -> int:
    from . import replay

    return replay.from_args(args)


def _cmd_report(args) -> int:
    from . import report

    return report.from_args(args)


def _cmd_budget(args) -> int:
    from . import budget

    return budget.from_args(args)


def _cmd_version(args) -> int:
    print(f"hoverfly {__version__}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hoverfly", description="hoverfly flight software tools")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("params", help="print the default parameter table of a stack")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly",
                   help="which configuration's defaults (default: hoverfly)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_params)

    p = sub.add_parser("fields", help="print a struct's field table (name, type, count)")
    p.add_argument("struct", choices=["params", "input", "command", "output", "state"])
    p.set_defaults(func=_cmd_fields)

    p = sub.add_parser("calibrate", help="gyro bias (in flight), attitude trim, ToF offset from a log")
    p.add_argument("log", help="flight log (.npz with the input columns and 'mode')")
    p.add_argument("--out", help="write the CRC-checked calibration blob here")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly",
                   help="defaults for the fields the log does not determine")
    p.add_argument("--expected-tof-m", type=float, default=None,
                   help="true ToF distance at rest (from the robot's geometry); enables the offset")
    p.add_argument("--net-yaw-rad", type=float, default=0.0,
                   help="net yaw over the flight segment (motion capture); 0 for a hover")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("fly", help="fly a named experiment in the simulator and print its metrics")
    p.add_argument("name", help="experiment name (e.g. hover_5cm)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=1, help="fly seeds seed..seed+N-1; mean ± SD")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly")
    p.add_argument("--computer", choices=["onboard", "offboard"], default=None,
                   help="flight software as the MCU's C code (onboard) or the float64 twin (offboard);"
                        " default: the experiment's")
    p.add_argument("--mode", choices=["fast", "reference"], default="fast", help="plant mode")
    p.add_argument("--plots", metavar="DIR", help="write figures of the first flight here")
    p.add_argument("--json", action="store_true")
    p.add_argument("--short", action="store_true", help="the experiment's short (CI) duration")
    p.add_argument("--record", metavar="FILE",
                   help="write the flight recorder's dump of the first flight (the C flight software and its "
                        "recorder on the flight's sensor and command stream; hoverfly replay FILE --verify)")
    p.set_defaults(func=_cmd_fly)

    # --- firmware on the M4 and the flight recorder (hoverfly.firmware_cost, hoverfly.replay) ---
    p = sub.add_parser("firmware", help="the flight software cross-built for a Cortex-M4F (QEMU)")
    fsub = p.add_subparsers(dest="firmware_command", metavar="WHAT", parser_class=_Parser)
    fsub.required = True
    fp = fsub.add_parser("cost", help="instructions per tick, cycle bound, bus budget, flash/RAM, recorder")
    fp.add_argument("--json", action="store_true", help="print the figures as JSON")
    fp.add_argument("--chart", help="write the worst tick's computation-sequence chart (PNG)")
    fp.add_argument("--seconds", type=float, default=14.0, help="length of the closed-loop flight (default 14)")
    fp.add_argument("--no-trace", action="store_true", help="skip the instruction trace (no cycle bound)")
    fp.add_argument("--workdir", help="keep the streams and QEMU outputs here")
    fp.set_defaults(func=_cmd_firmware_cost)
    p = sub.add_parser("replay", help="decode a flight-recorder dump, re-run the flight software, verify, export")
    p.add_argument("file", help="recorder dump (hf_recorder_dump output)")
    p.add_argument("--verify", action="store_true",
                   help="re-run and check every block's digest (exit 0 only if bit-identical)")
    p.add_argument("--truth", help="M4 harness output (m4_out.bin): also compare every output/state field")
    p.add_argument("--csv", help="write one row per tick (inputs, command, outputs, estimates)")
    p.add_argument("--parquet", help="the same table as Parquet (needs pyarrow)")
    p.add_argument("--mat", help="the same table as a MATLAB .mat file")
    p.add_argument("--plot", help="PNG of height, attitude, position and drive")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_replay)
    # --- end firmware / replay ---

    # --- the paper's experiments: report and design budget (hoverfly.report, hoverfly.budget) ---
    p = sub.add_parser("report", help="fly every experiment with both stacks: the paper's table beside ours")
    p.add_argument("--repeats", type=int, default=5, help="seeds 0..N-1 per experiment and variant (default 5)")
    p.add_argument("--out", default="out/report", help="write DIR/report.md and its figures (default out/report)")
    p.add_argument("--json", metavar="FILE", help="write {'experiments': {name: {'paper': ..., 'hoverfly': ...}}}")
    p.add_argument("--short", action="store_true", help="shortened durations (what the tests run)")
    p.add_argument("--experiments", help="comma-separated subset (default: all)")
    p.add_argument("--no-sensitivity", action="store_true", help="skip the +-50 %% sensitivity table")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_report)
    p = sub.add_parser("budget", help="design budget: mass, lift-to-weight, power, rates vs the paper's criteria")
    p.add_argument("robot", nargs="?", default="hsiao2026", help="robot name or ROBOT.toml (default hsiao2026)")
    p.add_argument("--config", default="with_mcu", help="mass configuration (default with_mcu)")
    p.add_argument("--whatif", help="'all' or comma-separated [whatif.*] names (lateral_tof, battery)")
    p.add_argument("--figure", metavar="PNG", help="write the budget figure")
    p.add_argument("--estimation-seeds", type=int, default=3, help="hover_5cm seeds for the estimation criterion")
    p.add_argument("--no-estimation", action="store_true", help="skip the hover_5cm flights")
    p.add_argument("--short", action="store_true", help="short hover_5cm flights for the estimation criterion")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_budget)
    # --- end report / budget ---

    # --- real data: analyze, estimate-attitude, validate (hoverfly/analysis/commands.py) ---
    from .analysis import commands as _analysis_commands

    _analysis_commands.add_parsers(sub)
    # --- end real data ---

    # --- missions: obstacle courses, operator flights, teleop (hoverfly/mission.py, teleop.py) ---
    from . import mission as _mission

    _mission.add_parser(sub)
    # --- end missions ---

    # --- identification: identify, sim2real (hoverfly/identify/commands.py) ---
    from .identify import commands as _identify_commands

    _identify_commands.add_parsers(sub)
    # --- end identification ---

    p = sub.add_parser("version", help="print the version")
    p.set_defaults(func=_cmd_version)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # e.g. `hoverfly params | head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        return 130
    except Exception as e:  # one clear line, no traceback
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"hoverfly: error: {msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
