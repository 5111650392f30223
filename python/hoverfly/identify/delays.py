"""Actuator delay: the DEA's first-order lag from the commanded amplitude to the lift.

The accelerometer's body-z specific force is the modules' collective lift over the mass (the
counter-force has no body-z part to first order), so the measured f_z(t) is compared with the
collective lift the plant model computes from the replayed drive amplitudes through a lag tau:
    f_z(t) = c1 * LPF_imu[ sum_i L_i(t; tau) a_iz / m ] + c0
(c1 takes the collective lift scale and the accelerometer's z scale, c0 its bias). Both sides are
low-passed alike (20 Hz, zero phase: removes the aliased flapping ripple); the IMU's own 2nd-order
Butterworth low-pass is taken as its low-frequency group delay sqrt(2) / (2 pi fc), less half a
tick (the lift is held over a tick, the sample is taken at its end). tau minimises the residual over
a 0.25 ms grid (parabola refinement); its uncertainty is the spread over a 1 s block bootstrap."""
from __future__ import annotations

import numpy as np

from .model import Geometry, module_lifts
from .stats import Estimate, NotIdentified, blocks, butterworth2_delay_s, delay, lowpass, parabola_min

TAU_GRID_S = np.arange(0.0, 12.01e-3, 0.25e-3)
LP_HZ = 20.0
PREWHITEN = True


def _collective(fd, geo: Geometry, tau: float) -> np.ndarray:
    L = module_lifts(geo, fd.out["amplitude_v"], tau, fd.dt)
    return (L * geo.a[None, :, 2]).sum(axis=1) / geo.mass_kg


def actuator_delay(fd, geo: Geometry, n_boot: int = 100):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    rows = rows[fd.inputs["imu_new"][rows] > 0.5]
    if rows.size < 2 * fs:
        return NotIdentified("actuator_delay_s", "delays", "less than 2 s of steady flight with IMU samples")
    y = lowpass(fd.inputs["acc_ms2"][:, 2], LP_HZ, fs)
    d_imu = butterworth2_delay_s(geo.imu_lpf_hz) - 0.5 * fd.dt
    X = np.stack([lowpass(delay(_collective(fd, geo, tau), d_imu, fd.dt), LP_HZ, fs) for tau in TAU_GRID_S], axis=1)
    excitation = float(np.std(X[rows, 12]))
    if excitation < 0.05:
        return NotIdentified("actuator_delay_s", "delays",
                             f"the collective lift hardly varies ({excitation:.3f} m/s^2 rms): no excitation of the lag")

    def fit(rr):
        yy = y[rr] - y[rr].mean()
        XX = X[rr] - X[rr].mean(axis=0)
        c1 = (XX * yy[:, None]).sum(axis=0) / (XX * XX).sum(axis=0)
        sse = ((yy[:, None] - XX * c1[None, :]) ** 2).sum(axis=0)
        return np.array([parabola_min(TAU_GRID_S, sse), c1[int(np.argmin(sse))]])

    if PREWHITEN:
        # the residual is not white: the modules' lift fluctuates slowly (tens of ms) and the
        # closed loop answers it, so the commanded lift correlates with the residual's past and
        # least squares reads a longer lag. Cochrane-Orcutt: fit, estimate the residual's AR(1)
        # coefficient, refit on the quasi-differenced series (white residual: consistent)
        tau0, c10 = fit(rows)
        k0 = int(np.argmin(np.abs(TAU_GRID_S - tau0)))
        r = (y - y[rows].mean()) - c10 * (X[:, k0] - X[rows, k0].mean())
        rr = rows[rows > 0]
        rr = rr[np.isin(rr - 1, rows)]
        phi = float(np.clip(np.dot(r[rr], r[rr - 1]) / np.dot(r[rr - 1], r[rr - 1]), 0.0, 0.999))
        y = y - phi * np.concatenate([y[:1], y[:-1]])
        X = X - phi * np.concatenate([X[:1], X[:-1]], axis=0)
        rows = rr
    blks = blocks(rows, fs, 1.0)
    from .stats import block_bootstrap

    est, sd = block_bootstrap(fit, blks, n_boot)
    tau = float(est[0])
    if tau <= TAU_GRID_S[0] + 1e-9 or tau >= TAU_GRID_S[-1] - 1e-9:
        return NotIdentified("actuator_delay_s", "delays", f"the best lag lies on the edge of the searched "
                             f"0-{TAU_GRID_S[-1] * 1e3:.0f} ms range (model mismatch)")
    # floor: the IMU low-pass taken as a pure delay biases tau by 0.1-0.2 ms on the perturbed twin
    return Estimate("actuator_delay_s", tau, float(np.hypot(sd[0], 0.2e-3)), "s",
                    "lag of the body-z accelerometer behind the replayed collective lift", "delays",
                    f"collective gain {est[1]:.4f} (lift scale x accelerometer z scale); excitation "
                    f"{excitation:.2f} m/s^2 rms; {len(blks)} blocks")
