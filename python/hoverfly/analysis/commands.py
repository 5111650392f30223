"""The real-data subcommands of ``hoverfly`` (wired in by cli.py's analysis block):

    hoverfly analyze LOG MOCAP [--json] [--out DIR]      a logged flight scored against mocap
    hoverfly estimate-attitude IN.npz OUT.npz            the C attitude filter over an IMU file
    hoverfly validate broad DIR [--json]                 BROAD trials: ours, paper, VQF, ahrs
    hoverfly validate tinysense DIR [--calibrate-on OTHER] [--json]   a TinySense Crazyflie flight

Errors are one line naming the file and the field (cli.main prints them); outputs are written
to a temporary file next to the target and renamed, so a failure leaves nothing half-written.
"""
from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["add_parsers"]


def _jsonable(x):
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def _dump(obj) -> None:
    json.dump(_jsonable(obj), sys.stdout, indent=2)
    sys.stdout.write("\n")


def _overrides(items) -> dict:
    out = {}
    for it in items or []:
        key, sep, val = it.partition("=")
        if not sep:
            raise ValueError(f"--set {it!r}: expected NAME=VALUE")
        try:
            v = json.loads(val)
        except json.JSONDecodeError:
            raise ValueError(f"--set {it!r}: VALUE must be a number or a JSON list") from None
        out[key.strip()] = v
    return out


def _atomic_write_npz(path: Path, **arrays) -> None:
    import numpy as np

    path = Path(path)
    if not path.parent.exists():
        raise FileNotFoundError(f"{path}: the directory {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=str(path.parent))
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _cmd_estimate_attitude(args) -> int:
    import numpy as np

    from ._io import DataError
    from .estimators import estimate_attitude

    src = Path(args.input)
    try:
        with np.load(src, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DataError(f"{src}: no such file") from None
    except Exception as e:
        raise DataError(f"{src}: not a readable .npz ({e})") from None
    for k in ("gyr", "acc", "rate_hz"):
        if k not in d:
            raise DataError(f"{src}: no field {k!r} (expected gyr (N,3) rad/s, acc (N,3) m/s^2, rate_hz)")
    gyr, acc = np.asarray(d["gyr"], dtype=float), np.asarray(d["acc"], dtype=float)
    if gyr.ndim != 2 or gyr.shape[1] != 3:
        raise DataError(f"{src}: field 'gyr' has shape {gyr.shape}, expected (N, 3)")
    if acc.shape != gyr.shape:
        raise DataError(f"{src}: field 'acc' has shape {acc.shape}, expected {gyr.shape} (as gyr)")
    try:
        rate = float(np.asarray(d["rate_hz"]).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise DataError(f"{src}: field 'rate_hz' is not a number") from None
    if not (rate > 0 and math.isfinite(rate)):
        raise DataError(f"{src}: field 'rate_hz' must be a positive number, got {rate}")
    bad = ~(np.all(np.isfinite(gyr), axis=1) & np.all(np.isfinite(acc), axis=1))
    res = estimate_attitude(gyr, acc, rate, stack=args.stack, overrides=_overrides(args.set))
    _atomic_write_npz(Path(args.output), quat=res["quat"], rate_hz=np.float64(rate), bias_rads=res["bias_rads"])
    msg = (f"wrote {args.output}: quat ({len(gyr)}, 4), w-first IMU-to-world, world z up; {args.stack} stack"
           f" at {rate:g} Hz")
    if bad.any():
        msg += f"; {int(bad.sum())} non-finite samples skipped by the filter (their rows hold the last estimate)"
    print(msg, file=sys.stderr)
    return 0


def _cmd_validate_broad(args) -> int:
    from . import broad

    res = broad.validate(args.dir, peers=args.peers, stack=args.stack, overrides=_overrides(args.set))
    if args.json:
        _dump(res)
    else:
        print(broad.table(res))
    return 0


def _cmd_validate_tinysense(args) -> int:
    from . import tinysense

    res = tinysense.validate(args.dir, overrides=_overrides(args.set), stack=args.stack,
                             calibration=args.calibrate_on)
    if args.json:
        _dump(res)
    else:
        d = res["detail"]
        print(f"flight {d['flight']}: window {d['window']}")
        print(f"  clock: {d['clock']}, time_offset_s {res['time_offset_s'] * 1e3:+.1f} ms ({d['sync']})")
        print(f"  marker-to-body yaw {d['marker_to_body_yaw_deg']:.1f} deg; mocap {d['mocap']['retimed']}")
        cal = d["calibration"]
        if cal:
            print(f"  vehicle calibrated on {cal['flight']}: tilt gain {cal['tilt_gain']:.3f} "
                  f"+- {cal['tilt_gain_sigma']:.3f}, lateral process noise {cal['lateral_accel_noise_ms2']:g} m/s^2")
        else:
            print(f"  uncalibrated: tilt gain {d['tilt_gain']:g} (physics), lateral process noise "
                  f"{d['lateral_accel_noise_ms2']:g} m/s^2 (the stack's); --calibrate-on OTHER_FLIGHT fits both")
        print(f"  {'':<22}{'ours':>10}{'onboard':>10}{'published':>11}")
        print(f"  {'altitude RMSE (m)':<22}{res['altitude_rmse_m']:10.4f}{res['onboard_altitude_rmse_m']:10.4f}{0.021:11.3f}")
        print(f"  {'fwd velocity RMSE (m/s)':<22}{res['velocity_rmse_mps']:10.4f}"
              f"{res['onboard_velocity_rmse_mps']:10.4f}{0.075:11.3f}")
    return 0


def _cmd_analyze(args) -> int:
    from . import report

    window = tuple(args.window) if args.window else None
    res, lf = report.analyze(args.log, args.mocap, sync_method=args.sync, max_lag_s=args.max_lag,
                             event_height_m=args.event_height, marker=args.marker, quat_order=args.quat_order,
                             settle_s=args.settle, window=window, stack=args.stack)
    if args.out:
        out = Path(args.out)
        # figures into a fresh temporary directory beside OUT, moved in place when all are written
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-analyze-", dir=str(out.parent)))
        try:
            files = report.figures(lf, tmp, Path(args.log).stem)
            (tmp / "analysis.json").write_text(json.dumps(_jsonable(res), indent=2) + "\n")
            out.mkdir(parents=True, exist_ok=True)
            moved = []
            for f in list(files) + [tmp / "analysis.json"]:
                dst = out / Path(f).name
                os.replace(f, dst)
                moved.append(str(dst))
            res["files"] = moved
        finally:
            for f in tmp.iterdir():
                f.unlink()
            tmp.rmdir()
    if args.json:
        _dump(res)
    else:
        st = res["steps"]
        print(f"log {st['log']['source']} ({st['log']['rows']} rows, {st['log']['rate_hz']:.1f} Hz), "
              f"mocap {st['mocap']['source']} ({st['mocap']['rate_hz']:.1f} Hz, quaternion {st['mocap']['quat_order']})")
        print(f"sync: {st['sync']['method']}, offset {st['sync']['offset_s'] * 1e3:+.1f} ms (t_log = t_mocap + offset)"
              f" — {st['sync']['detail']}")
        print(f"marker-to-body: {st['marker_to_body']['how']}; yaw offset {st['yaw_offset_deg']:.2f} deg; "
              f"origin at {st['origin']['how']}; window {st['window']}")
        for k, v in res["scores"].items():
            print(f"  {k:<26} {v:.4g}" if isinstance(v, float) else f"  {k:<26} {v}")
        for f in res.get("files", []):
            print(f"  wrote {f}")
    return 0


def add_parsers(sub) -> None:
    """Add analyze, estimate-attitude and validate {broad,tinysense} to cli.py's subparsers."""
    p = sub.add_parser("analyze", help="score a logged flight against a motion-capture export")
    p.add_argument("log", help="flight log: .npz (input columns, recorded state) or .csv (named columns)")
    p.add_argument("mocap", help="motion-capture CSV: time, position, quaternion (components by name)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", help="write figures and analysis.json into this directory")
    p.add_argument("--sync", choices=["auto", "xcorr", "event"], default="auto",
                   help="clock sync: gyro/mocap rate cross-correlation, or the height event (auto: xcorr if the log has a gyro)")
    p.add_argument("--max-lag", type=float, default=2.0, help="cross-correlation lag range, s (default 2)")
    p.add_argument("--event-height", type=float, default=0.02, help="height of the sync event, m (default 0.02)")
    p.add_argument("--marker", choices=["estimate", "identity"], default="estimate",
                   help="marker-to-body rotation: from the gyro and the mocap rate, or none")
    p.add_argument("--quat-order", choices=["wxyz", "xyzw"], default=None,
                   help="only for mocap quaternion columns without component names")
    p.add_argument("--settle", type=float, default=2.0, help="window start after take-off, s (default 2)")
    p.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"), help="window from the log's start, s")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly",
                   help="attitude filter configuration when the log has IMU samples but no att.q")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("estimate-attitude", help="run the C attitude filter over an IMU .npz (gyr, acc, rate_hz)")
    p.add_argument("input", metavar="IN.npz", help="gyr (N,3) rad/s, acc (N,3) m/s^2, rate_hz")
    p.add_argument("output", metavar="OUT.npz", help="quat (N,4) w-first IMU-to-world, world z up")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="a parameter override (repeatable)")
    p.set_defaults(func=_cmd_estimate_attitude)

    p = sub.add_parser("validate", help="the estimators on public recorded data sets")
    vsub = p.add_subparsers(dest="dataset", metavar="DATASET", parser_class=type(p))
    vsub.required = True
    b = vsub.add_parser("broad", help="BROAD: ours, the paper's and VQF / ahrs Mahony / Madgwick, every trial")
    b.add_argument("dir", help="directory of BROAD trials (NN_name.npz)")
    b.add_argument("--json", action="store_true")
    b.add_argument("--peers", choices=["grid", "default", "none"], default="grid",
                   help="peers at their best common parameters from a small grid (default), at their defaults, or none")
    b.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly")
    b.add_argument("--set", action="append", metavar="NAME=VALUE", help="a parameter override (repeatable)")
    b.set_defaults(func=_cmd_validate_broad)
    t = vsub.add_parser("tinysense", help="a TinySense Crazyflie flight: altitude and forward velocity vs mocap")
    t.add_argument("dir", help="one flight's directory (cf_*.csv, mocap_*.csv, ts_*.csv)")
    t.add_argument("--json", action="store_true")
    t.add_argument("--calibrate-on", metavar="OTHER_DIR",
                   help="identify the vehicle's tilt gain and lateral process noise on another flight's "
                        "log and mocap, and score this one with them (held out)")
    t.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly")
    t.add_argument("--set", action="append", metavar="NAME=VALUE", help="a parameter override (repeatable)")
    t.set_defaults(func=_cmd_validate_tinysense)
