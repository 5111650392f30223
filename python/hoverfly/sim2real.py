"""hoverfly sim2real LOG MOCAP --robot FITTED.toml: how far the (fitted) twin is from the flight.

- open loop: from the motion-capture state at start times every second of the flight, the twin's
  plant is driven with the log's own drive outputs (the replayed flight software's amplitudes and
  phases, tick by tick; no flight software in the loop) for each horizon (0.1, 1, 5 s); the error
  is the distance between the twin's and the mocap position (and the attitude angle) at the end.
  The DEA state starts at zero amplitude (the simulator's set_state sets the pose only): a lift
  deficit over the first ~3 lags, ~1 mm at 0.1 s.
- closed loop: the twin flies the log's commands with the flight software's parameters from the
  dump (the calibration flown included), start to end; the trajectory error against motion capture
  over the flight and the sensor-prediction errors: ToF reading, gyro and accelerometer (20 Hz).
--plots DIR writes the error-vs-horizon figure and the closed-loop trajectories; --json the numbers."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

HORIZONS_S = (0.1, 1.0, 5.0)


class _LoggedDrive:
    """A 'computer' for the simulator's slow path that outputs the log's drive, row by row."""

    def __init__(self, out: dict, start: int):
        self.out, self.i = out, start

    def step(self, inp, cmd):
        i = min(self.i, len(self.out["mode"]) - 1)
        self.i += 1
        o = {k: (np.asarray(self.out[k][i]).tolist()) for k in ("amplitude_v", "offset_v", "lift_n")}
        o.update(phase_rad=float(self.out["phase_rad"][i]), mode=int(self.out["mode"][i]),
                 fault=int(self.out["fault"][i]), drive_enabled=int(self.out["drive_enabled"][i]))
        return o


def _angle_deg(q1, q2):
    d = np.abs(np.sum(q1 * q2, axis=-1))
    return np.degrees(2 * np.arccos(np.clip(d, 0, 1)))


def run(log_path, mocap_path, robot, config="with_mcu", seed=0, max_starts=8):
    from .identify import data
    from .robot import load_robot
    from .sim import Simulator

    rb = load_robot(robot, config)
    fd = data.load(log_path, mocap_path, imu_lpf_hz=float(rb.plant_params()["imu_lpf_hz"]))
    mo = fd.mocap
    out = fd.out   # the replayed flight software's outputs, row by row
    sim = Simulator(rb, seed=seed)
    fs = 1.0 / fd.dt
    w_gyro = fd.inputs["gyro_rads"]
    fly = fd.flying_rows(1.0)
    res = {"log": str(log_path), "mocap": str(mocap_path), "robot": str(rb.path), "open_loop": {}, "closed_loop": {}}
    curves = {}
    for H in HORIZONS_S:
        nH = int(round(H * fs))
        starts = [s for s in fly[:: int(fs)] if s + nH < fd.n and fd.flying[s + nH] and mo.valid[s + nH]][:max_starts]
        errs, aerr = [], []
        for s in starts:
            init = {"pos_m": mo.pos_m[s].tolist(), "quat": mo.quat[s].tolist(), "vel_ms": mo.vel_ms[s].tolist(),
                    "omega_rads": w_gyro[s].tolist()}
            f = sim.run(_LoggedDrive(out, s + 1), None, H, record=[], initial_state=init, heartbeat=False)
            errs.append(float(np.linalg.norm(f.pos_m[-1] - mo.pos_m[s + nH])))
            aerr.append(float(_angle_deg(f.quat[-1], mo.quat[s + nH])))
            if H == HORIZONS_S[-1] and len(curves) < 3:
                curves[s] = (f.time_s, np.linalg.norm(f.pos_m - mo.pos_m[s + 1:s + 1 + len(f.pos_m)], axis=1))
        if errs:
            res["open_loop"][f"{H:g}s"] = {"starts": len(errs), "position_error_cm_median": 100 * float(np.median(errs)),
                                           "position_error_cm_max": 100 * float(np.max(errs)),
                                           "attitude_error_deg_median": float(np.median(aerr))}
    # closed loop with the log's commands and parameters
    params = {k: v for k, v in fd.params.items() if k != "stack" and not isinstance(v, str)}
    st = fd.params.get("stack", 1.0)
    stack = st if isinstance(st, str) else ("hoverfly" if float(st) >= 0.5 else "paper")
    f = sim.run("onboard", data.commands_callable(fd), fd.n * fd.dt, stack=stack, flight_params=params,
                record=["alt.z_m"])
    n = min(len(f.pos_m), fd.n)
    m = mo.valid[:n] & fd.flying[:n]
    e = np.linalg.norm(f.pos_m[:n] - mo.pos_m[:n], axis=1)[m]
    s_tof = np.flatnonzero((fd.inputs["tof_new"][:n] > 0.5) & (f.sensors["tof_new"][:n] > 0.5) & m
                           & (fd.inputs["tof_distance_m"][:n] > 0) & (f.sensors["tof_distance_m"][:n] > 0))
    from .identify.stats import lowpass

    g_err = lowpass(f.sensors["gyro_rads"][:n] - w_gyro[:n], 20.0, fs)[m]
    a_err = lowpass(f.sensors["acc_ms2"][:n] - fd.inputs["acc_ms2"][:n], 20.0, fs)[m]
    res["closed_loop"] = {
        "position_error_cm_rms": 100 * float(np.sqrt(np.mean(e ** 2))), "position_error_cm_max": 100 * float(e.max()),
        "z_error_cm_rms": 100 * float(np.sqrt(np.mean((f.pos_m[:n, 2] - mo.pos_m[:n, 2])[m] ** 2))),
        "tof_error_mm_rms": 1e3 * float(np.sqrt(np.mean((f.sensors["tof_distance_m"][s_tof] - fd.inputs["tof_distance_m"][s_tof]) ** 2)))
        if s_tof.size else None,
        "gyro_error_rads_rms_20hz": float(np.sqrt(np.mean(g_err ** 2))),
        "acc_error_ms2_rms_20hz": float(np.sqrt(np.mean(a_err ** 2))),
    }
    res["_traj"] = (fd.t_s[:n], f.pos_m[:n], mo.pos_m[:n], curves)
    return res


def run_cli(log, mocap, robot, config, plots=None, as_json=False, seed=0) -> int:
    res = run(log, mocap, robot, config, seed)
    t, ps, pm, curves = res.pop("_traj")
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        d = Path(plots)
        d.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for i, lab in enumerate("xyz"):
            ax[i].plot(t, 100 * pm[:, i], label="motion capture")
            ax[i].plot(t, 100 * ps[:, i], "--", label="twin (closed loop)")
            ax[i].set_ylabel(f"{lab} (cm)")
        ax[0].legend()
        ax[-1].set_xlabel("t (s)")
        fig.tight_layout()
        fig.savefig(d / "sim2real_closed_loop.png", dpi=110)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(6, 4))
        for s, (tt, ee) in curves.items():
            ax.semilogy(tt, 100 * np.maximum(ee, 1e-6), label=f"start {s * 1.0 / 480:.1f} s")
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel("open-loop position error (cm)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(d / "sim2real_open_loop.png", dpi=110)
        plt.close(fig)
        res["plots"] = [str(d / "sim2real_closed_loop.png"), str(d / "sim2real_open_loop.png")]
    if as_json:
        json.dump(res, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"sim2real: {log} + {mocap} against {res['robot']}")
        for h, r in res["open_loop"].items():
            print(f"  open loop {h:>5}: position error median {r['position_error_cm_median']:.2f} cm "
                  f"(max {r['position_error_cm_max']:.2f}), attitude {r['attitude_error_deg_median']:.2f} deg, {r['starts']} starts")
        c = res["closed_loop"]
        print(f"  closed loop: position error {c['position_error_cm_rms']:.2f} cm rms (max {c['position_error_cm_max']:.2f}), "
              f"z {c['z_error_cm_rms']:.2f} cm; ToF {c['tof_error_mm_rms']:.2f} mm, gyro {c['gyro_error_rads_rms_20hz']:.4f} rad/s, "
              f"acc {c['acc_error_ms2_rms_20hz']:.3f} m/s^2 rms (20 Hz)")
    return 0
