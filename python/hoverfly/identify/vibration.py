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
