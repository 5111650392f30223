"""The vibration spectrum at the IMU: dominant lines of the gyro and accelerometer in flight.

Welch PSD (2 s Hann segments, 0.5 Hz) of each axis over the flying rows (mean removed); a line is a
local maximum above 20 Hz at least 20x the channel's median PSD; its amplitude (of the sinusoid)
sqrt(2 sum PSD df) over +-1 Hz around it. The three strongest lines per sensor are reported with
the standard error of their amplitude over four consecutive quarters of the flight. (In the 480 Hz
output the flapping at f and 2f appears aliased: 330 Hz at 150 Hz, 660 Hz at 180 Hz.)"""
from __future__ import annotations

import math

import numpy as np

from .stats import Estimate, NotIdentified


def _psd(x, fs):
    from .stats import welch

    return welch(x, fs, int(2 * fs))


def spectrum(fd, n_lines: int = 3):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    rows = rows[fd.inputs["imu_new"][rows] > 0.5]
    if rows.size < 4 * fs:
        return [NotIdentified("vibration", "vibration", "less than 4 s of flight")]
    cuts = np.flatnonzero(np.diff(rows) != 1)
    run = max(np.split(rows, cuts + 1), key=len)
    out = []
    for sensor, key, unit in (("gyro", "gyro_rads", "rad/s"), ("acc", "acc_ms2", "m/s^2")):
        x = fd.inputs[key][run]
        f, P = _psd(x, fs)
        df = f[1] - f[0]
        quarters = [_psd(q, fs)[1] for q in np.array_split(x, 4) if len(q) >= 2 * fs]
        lines = []
        for ax in range(3):
            p = P[:, ax]
            med = np.median(p[f > 5])
            for i in range(1, len(f) - 1):
                if f[i] > 20 and p[i] >= p[i - 1] and p[i] >= p[i + 1] and p[i] > 20 * med:
                    band = (f >= f[i] - 1.0) & (f <= f[i] + 1.0)
                    amp = math.sqrt(2 * p[band].sum() * df)
                    qa = [math.sqrt(2 * qq[band, ax].sum() * df) for qq in quarters]
                    s = float(np.std(qa, ddof=1) / math.sqrt(len(qa))) if len(qa) > 1 else float("nan")
                    lines.append((amp, float(f[i]), ax, s))
        lines.sort(reverse=True)
        if not lines:
            out.append(NotIdentified(f"vibration_{sensor}", "vibration", "no line 20x above the noise floor"))
            continue
        for amp, fr, ax, s in lines[:n_lines]:
            out.append(Estimate(f"vibration_{sensor}_{'xyz'[ax]}_{fr:.1f}hz", amp, s, unit,
                                "Welch PSD line amplitude", "vibration", f"{fr:.1f} Hz, axis {'xyz'[ax]}"))
    return out


def _line_amp(x, fs, f0, ax):
    f, P = _psd(x, fs)
    df = f[1] - f[0]
    band = (f >= f0 - 1.0) & (f <= f0 + 1.0)
    q = [math.sqrt(2 * _psd(qq, fs)[1][band, ax].sum() * df) for qq in np.array_split(x, 4) if len(qq) >= 2 * fs]
    return math.sqrt(2 * P[band, ax].sum() * df), (float(np.std(q, ddof=1) / math.sqrt(len(q))) if len(q) > 1 else float("nan"))


def twin_gain(fd, robot, lines, plant_overrides, seed: int = 0):
    """The twin's own vibration at the log's accelerometer lines: fly the log's commands on the
    description (with the lift and lag identified before) at vibration_gain 1 and the same
    flight-software parameters; each line's measured / predicted amplitude is the factor the
    twin's IMU vibration path is off by. The 2f line (z) gives vibration_gain x ripple_lift_frac
    relative to the description, the f line (x) vibration_gain x ripple_drag_frac: with the
    description's ripple fractions kept, vibration_gain is the z ratio and ripple_drag_frac is
    scaled by the x ratio over it."""
    from ..sim import Simulator
    from .data import commands_callable

    # the flapping lines only (aliased f and 2f: above 60 Hz), not the flight's own motion
    acc_lines = [e for e in lines if isinstance(e, Estimate) and e.name.startswith("vibration_acc_")
                 and float(e.detail.split(" Hz")[0]) > 60.0]
    if not acc_lines:
        return [NotIdentified("vibration_gain", "vibration", "no accelerometer line in the log")]
    ov = dict(plant_overrides)
    ov["vibration_gain"] = 1.0
    sim = Simulator(robot, seed=seed, plant_overrides=ov)
    params = {k: v for k, v in fd.params.items() if k != "stack" and not isinstance(v, str)}
    st = fd.params.get("stack", 1.0)
    stack = st if isinstance(st, str) else ("hoverfly" if float(st) >= 0.5 else "paper")
    f = sim.run("onboard", commands_callable(fd), fd.n * fd.dt, stack=stack, flight_params=params, record=[])
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    n = min(fd.n, len(f.mode))
    fly_t = (np.asarray(f.mode[:n]) == 2)
    rows = rows[(rows < n) & fly_t[np.minimum(rows, n - 1)]]
    cuts = np.flatnonzero(np.diff(rows) != 1)
    run = max(np.split(rows, cuts + 1), key=len)
    x_meas = fd.inputs["acc_ms2"][run]
    x_pred = np.asarray(f.sensors["acc_ms2"])[run]
    ratios = {}
    out = []
    for e in acc_lines:
        ax = "xyz".index(e.name.split("_")[2])
        f0 = float(e.detail.split(" Hz")[0])
        am, sm = _line_amp(x_meas, fs, f0, ax)
        ap, sp = _line_amp(x_pred, fs, f0, ax)
        if ap <= 0 or not np.isfinite(ap) or not np.isfinite(sp):
            continue
        r = am / ap
        # + 1 % floor: the accelerometer's scale tolerance (the prediction flies the fitted lifts,
        # lag, inertia and sensor mounting; on 16 perturbed twins the ratio was within 0.3 %)
        sr = r * math.sqrt((sm / am if am > 0 else 0.0) ** 2 + (sp / ap) ** 2 + 0.01 ** 2)
        ratios[(ax, round(f0))] = (r, sr)
        out.append(Estimate(f"vibration_ratio_{'xyz'[ax]}_{f0:.1f}hz", r, sr, "1", "measured / twin-predicted line "
                            "amplitude (twin at vibration_gain 1)", "vibration",
                            f"predicted {ap:.4g} m/s^2 at {f0:.1f} Hz"))
    if not ratios:
        return out + [NotIdentified("vibration_gain", "vibration", "the twin's prediction flight has no steady "
                                    "4 s of flight to measure its lines on")]
    z = [v for (ax, fr), v in ratios.items() if ax == 2]
    xs = [v for (ax, fr), v in ratios.items() if ax == 0]
    if z:
        r, sr = max(z, key=lambda v: v[0] / max(v[1], 1e-12))
        out.append(Estimate("vibration_gain", r, sr, "1", "the 2f line (accelerometer z) over the twin's at gain 1",
                            "vibration", "vibration_gain x (ripple_lift_frac / the description's)"))
        if xs:
            rx, sx = max(xs, key=lambda v: v[0] / max(v[1], 1e-12))
            out.append(Estimate("ripple_drag_scale", rx / r, (rx / r) * math.hypot(sx / rx, sr / r), "1",
                                "the f line (accelerometer x) ratio over the 2f line's", "vibration",
                                "ripple_drag_frac relative to the description's, at the fitted vibration_gain"))
    else:
        out.append(NotIdentified("vibration_gain", "vibration", "no accelerometer z line at 2f (aliased) in the log"))
    return out
