"""The proof without a robot: a twin with hidden, perturbed plant parameters flies an
identification flight; its recorder dump and a motion-capture export are all identify() sees.

perturbation(seed) draws the hidden set (by hfsim_params_t name): per-module lift mismatch +-8 %,
IMU board rotation +-1 deg (roll, pitch), counter-force b x0.5..1.5, extra yaw damping
x0.5..1.5 of the nominal, inertia x0.8..1.2 per axis, DEA lag 1.5-6 ms, flow latency 2-8 ms,
flow scale +-5 % and a random axis mapping, ToF offset +-5 mm, flapping gyro-bias shift +-0.5 dps,
vibration gain 0.5-2. The flight software flies with the description's beliefs (nominal tables,
no trims), except the flow axis mapping: a lab sets that up before a robot can fly at all, so its
calibration matches the hidden mapping (identify() reads the mapping from the raw counts, never
from the calibration). truth(...) gives the hidden values in identify()'s quantity names."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .model import G0, Geometry

ROBOT, CONFIG = "hsiao2026", "with_mcu"


def identification_commands(duration_s: float):
    """Take-off to 10 cm, fast setpoint moves (min-jerk, x and y), yaw and altitude steps."""
    cmds = [(0.5, {"request": "takeoff", "target_m": [0.0, 0.0, 0.10]}),
            (2.5, {"request": "trajectory", "traj_kind": "setpoints", "traj_a_m": [0.0, 0.0, 0.0],
                   "traj_b_m": [0.20, 0.15, 0.0], "traj_period_s": 3.0, "traj_transition_s": 0.9})]
    t, k = 2.5 + 6.0, 0
    steps = [([0.0, 0.0, 0.07], 0.6), ([0.05, -0.05, 0.12], -0.3), ([0.0, 0.0, 0.09], 0.2), ([0.0, 0.05, 0.06], -0.5)]
    while t < duration_s - 1.0:
        p, yaw = steps[k % len(steps)]
        cmds.append((t, {"request": "goto", "target_m": p, "target_yaw_rad": yaw}))
        t += 2.0
        k += 1
    return cmds


def perturbation(seed: int, robot=None) -> dict:
    from ..robot import load_robot

    rb = robot or load_robot(ROBOT, CONFIG)
    p = rb.plant_params()
    rng = np.random.default_rng(seed)
    tv, tn = rb.nominal_lift_table()
    mism = rng.uniform(-0.08, 0.08, 4)
    flow_signs = rng.choice([-1.0, 1.0], 2)
    b = p["drag_n_s_per_m"] * rng.uniform(0.5, 1.5)
    rot = list(p["rot_damping_nms"])
    rot[2] = rot[2] * rng.uniform(0.5, 1.5)
    return {
        "lift_table_n": np.outer(1.0 + mism, tn).reshape(-1).tolist(),
        "imu_rot_rpy_rad": [float(x) for x in np.radians(rng.uniform(-1.0, 1.0, 2))] + [0.0],
        "drag_n_s_per_m": float(b),
        "rot_damping_nms": rot,
        "inertia_kgm2": (np.asarray(p["inertia_kgm2"]) * rng.uniform(0.8, 1.2, 3)).tolist(),
        "dea_tau_s": float(rng.uniform(1.5e-3, 6e-3)),
        "flow_latency_s": float(rng.uniform(2e-3, 8e-3)),
        "flow_rad_per_count": float(p["flow_rad_per_count"] * rng.uniform(0.95, 1.05)),
        "flow_sign_x": float(flow_signs[0]), "flow_sign_y": float(flow_signs[1]),
        "flow_swap_xy": float(rng.integers(0, 2)),
        "tof_offset_m": float(rng.uniform(-0.005, 0.005)),
        "gyro_bias_flap_rads": (np.asarray(p["gyro_bias_flap_rads"]) + np.radians(rng.uniform(-0.5, 0.5, 3))).tolist(),
        "vibration_gain": float(rng.uniform(0.5, 2.0)),
        # the identification flight is flown in still air: the arena draft the twin is calibrated
        # to (aero.gust_force_n 0.35 mN) is ~3x the counter-force of this flight's ~0.1 m/s moves,
        # and a 12 s flight cannot tell it from drag (b off by up to 50 %, its bootstrap spread
        # 4x too small: docs/identify.md). The modules' lift noise is the robot's: it stays.
        "gust_force_n": 0.0,
    }


def fly(hidden: dict, log_path, mocap_path, *, duration_s: float = 16.0, seed: int = 0, robot=None):
    """Fly the hidden twin (onboard C flight software: the dump replays bit for bit), write the
    recorder dump and the motion-capture CSV (200 Hz samples as they arrive: time = arrival on the
    log's clock, so the mocap latency shows as the clock offset). Returns the Flight."""
    from .. import replay
    from ..robot import load_robot
    from ..sim import Simulator
    from .data import write_mocap_csv

    rb = robot or load_robot(ROBOT, CONFIG)
    sim = Simulator(rb, seed=seed, plant_overrides=hidden)
    fp = {"cal.flow_sign_x": hidden.get("flow_sign_x", 1.0), "cal.flow_sign_y": hidden.get("flow_sign_y", 1.0),
          "cal.flow_swap_xy": hidden.get("flow_swap_xy", 0.0)}
    f = sim.run("onboard", identification_commands(duration_s), duration_s, flight_params=fp)
    replay.record_flight(f, log_path)
    s = f.sensors
    new = np.flatnonzero(s["ext_new"] > 0.5)
    t_us = s["t_us"].astype(np.int64)
    t = ((t_us[new] - t_us[0]) % (1 << 32)) * 1e-6
    write_mocap_csv(mocap_path, t, s["ext_pos_m"][new], s["ext_quat"][new])
    return f


def truth(hidden: dict, robot=None) -> dict:
    """The hidden values in identify()'s names (what a perfect identification returns)."""
    from ..robot import load_robot

    rb = robot or load_robot(ROBOT, CONFIG)
    p = dict(rb.plant_params())
    p.update(hidden)
    geo = Geometry(rb)
    tn = np.asarray(p["lift_table_n"]).reshape(4, -1)
    k = tn[:, -1] / geo.table_n[-1]
    W = geo.mass_kg * G0 + geo.tether_weight_n
    frac = float(np.clip(W / tn[:, -1].sum(), 0, 1))
    b = float(p["drag_n_s_per_m"])
    # total rotational damping: the counter-force at the lift centres (unit rates) + the extra term
    D = np.zeros(3)
    for j in range(3):
        w = np.zeros(3)
        w[j] = 1.0
        for i in range(4):
            v = np.cross(w, geo.r[i])
            vp = v - (v @ geo.a[i]) * geo.a[i]
            D[j] -= np.cross(geo.r[i], -0.25 * b * vp)[j]
    D += np.asarray(p["rot_damping_nms"])
    # attitude trim: the direction of the mean specific force the IMU reads in a hover
    rr, pp, yy = p["imu_rot_rpy_rad"]
    Rx = np.array([[1, 0, 0], [0, math.cos(rr), -math.sin(rr)], [0, math.sin(rr), math.cos(rr)]])
    Ry = np.array([[math.cos(pp), 0, math.sin(pp)], [0, 1, 0], [-math.sin(pp), 0, math.cos(pp)]])
    Rz = np.array([[math.cos(yy), -math.sin(yy), 0], [math.sin(yy), math.cos(yy), 0], [0, 0, 1]])
    Rbi = Rz @ Ry @ Rx
    f_body = np.array([0.0, 0.0, W / geo.mass_kg])
    u = (1 + np.asarray(p["acc_scale_err"])) * (Rbi.T @ f_body) + np.asarray(p["acc_bias_ms2"])
    u = u / np.linalg.norm(u)
    trim = [-math.asin(u[1]), math.atan2(u[0], u[2])]
    # torque trim: the torque command that makes the true modules (k_i x the nominal) hold zero
    # torque at hover through the flight software's allocation, [T, tau] = M diag(1/k) M^-1 [W, 0, 0, 0]
    fw = rb.firmware_overrides("hoverfly")
    M = np.vstack([np.ones(4), np.asarray(fw["allocate.module_y_m"]), -np.asarray(fw["allocate.module_x_m"]),
                   np.asarray(fw["allocate.yaw_arm_m"])])
    u = M @ np.diag(1.0 / k) @ np.linalg.solve(M, np.array([W, 0.0, 0.0, 0.0]))
    return {
        "lift_scale": k.tolist(),
        "torque_trim_nm": u[1:].tolist(),
        "actuator_delay_s": float(p["dea_tau_s"]),
        "drag_n_s_per_m": b,
        "rot_damping_nms": D.tolist(),
        "inertia_kgm2": list(p["inertia_kgm2"]),
        # relative to the report stamp (what flow.latency_s must be): the sensor's latency plus the
        # mean wait for the tick that reads the report (half a tick)
        "flow_latency_s": float(p["flow_latency_s"]) + 0.5 / float(p["tick_hz"]),
        "flow_rad_per_count": float(p["flow_rad_per_count"]),
        "flow_axes": [float(p["flow_sign_x"]), float(p["flow_sign_y"]), float(p["flow_swap_xy"])],
        "tof_offset_m": float(p["tof_offset_m"]),
        "tof_offset_ground_m": float(p["tof_offset_m"]),
        "tof_delay_s": 0.0,
        "vibration_gain": float(p["vibration_gain"]),
        "ripple_drag_scale": 1.0,   # the ToF's stamp is its window middle
        "mocap_clock_offset_s": -float(p["mocap_latency_s"]),   # file time = arrival = capture + latency
        "attitude_trim_rad": trim,
        "gyro_bias_rest_rads": list(p["gyro_bias_rads"]),
        "gyro_bias_flight_rads": (np.asarray(p["gyro_bias_rads"]) + frac * np.asarray(p["gyro_bias_flap_rads"])).tolist(),
    }


def compare(res, tru: dict, n_sigma: float = 3.0) -> list:
    """Rows (name, element, true, estimate, sigma, within n_sigma) for every truth the estimate has."""
    rows = []
    for name, tv in tru.items():
        e = res.estimates.get(name)
        if e is None:
            continue
        t = np.atleast_1d(np.asarray(tv, float))
        v = np.atleast_1d(np.asarray(e.value, float))
        s = np.atleast_1d(np.asarray(e.sigma, float))
        if s.size == 1 and v.size > 1:
            s = np.full(v.size, s[0])
        for i in range(min(t.size, v.size)):
            if not np.isfinite(v[i]):
                continue
            ok = bool(abs(v[i] - t[i]) <= n_sigma * s[i]) if s[i] > 0 else bool(v[i] == t[i])
            rows.append((name, i, float(t[i]), float(v[i]), float(s[i]), ok))
    return rows
