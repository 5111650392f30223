"""The plant's stroke-averaged module model on the log's tick grid, as the simulator computes it
(sim/src/plant.c): the DEA lag on the commanded amplitude, the lift table, ground effect, and the
wrench of the four modules' lift and counter-force about the CoM in body axes."""
from __future__ import annotations

import math

import numpy as np

G0 = 9.80665


class Geometry:
    """What the description gives: module positions and axes about the CoM (body), the nominal
    lift table, mass, tether weight, sensor lever arms, ground-effect radius and cap."""

    def __init__(self, robot):
        p = robot.plant_params()
        self.robot = robot
        self.plant = p
        self.mass_kg = float(p["mass_kg"])
        self.r = np.asarray(p["module_pos_m"]).reshape(4, 3)
        self.a = np.asarray(p["module_axis"]).reshape(4, 3)
        tv, tn = robot.nominal_lift_table()
        self.table_v, self.table_n = np.asarray(tv, float), np.asarray(tn, float)
        self.tether_weight_n = float(p["tether_weight_n"])
        self.ge_radius_m = float(p["ge_radius_m"])
        self.ge_max_gain = float(p["ge_max_gain"])
        self.imu_pos_m = np.asarray(p["imu_pos_m"], float)
        self.tof_pos_m = np.asarray(p["tof_pos_m"], float)
        self.flow_pos_m = np.asarray(p["flow_pos_m"], float)
        self.imu_lpf_hz = float(p["imu_lpf_hz"])
        self.flow_fps = float(p["flow_fps"])
        self.gear_height_m = float(p["gear_height_m"])
        self.inertia_kgm2 = np.asarray(p["inertia_kgm2"], float)
        self.drag_n_s_per_m = float(p["drag_n_s_per_m"])
        self.rot_damping_nms = np.asarray(p["rot_damping_nms"], float)
        self.dea_tau_s = float(p["dea_tau_s"])
        # the modules' lift noise the description states (0 where it has none): an unmodelled
        # torque the closed loop answers (damping.rotational's systematic floor)
        self.lift_noise_frac = float(p.get("lift_noise_frac", 0.0))
        self.lift_noise_tau_s = float(p.get("lift_noise_tau_s", 0.0))
        # torque per unit lift along each axis
        self.arm = np.cross(self.r, self.a)
        # hover lift per module along its axis (the plant's hover_lift_n: the weight shared)
        self.hover_lift_n = (self.mass_kg * G0 + self.tether_weight_n) / (4.0 * float(self.a[:, 2].mean()))

    def table(self, amp_v: np.ndarray) -> np.ndarray:
        """Nominal table lift (N) at amplitudes amp_v (any shape): piecewise linear, 0 below the
        first point, held above the last (hfsim_table_lift)."""
        x = np.asarray(amp_v, float)
        y = np.interp(x, self.table_v, self.table_n, left=0.0, right=self.table_n[-1])
        return np.where(x < self.table_v[0], 0.0, y)

    def ge_gain(self, z_com_m: np.ndarray, R33: np.ndarray | float = 1.0) -> np.ndarray:
        """(N, 4) ground-effect gain at each module's lift centre height (flat floor)."""
        h = np.asarray(z_com_m, float)[:, None] + self.r[None, :, 2] * np.asarray(R33, float).reshape(-1, 1)
        h = np.maximum(h, 1e-3)
        with np.errstate(divide="ignore"):
            g = 1.0 / (1.0 - (self.ge_radius_m / (4.0 * h)) ** 2)
        return np.where((g > 0) & (g < self.ge_max_gain), g, self.ge_max_gain)


def lagged_amplitude(amp_out: np.ndarray, tau_s: float, dt: float) -> np.ndarray:
    """The mean lagged amplitude over each tick, as the plant integrates it.

    Row i of the replayed outputs is computed at the end of tick i and drives the plant over tick
    i + 1 (held); the IMU sample of row i + 1 ends that tick. Returns (N, 4): row j = the mean
    amplitude over the tick that ends at row j's IMU sample (cmd = amp_out[j - 1])."""
    amp_out = np.asarray(amp_out, float)
    n = amp_out.shape[0]
    cmd = np.vstack([amp_out[:1] * 0.0, amp_out[:-1]])
    if tau_s <= 1e-6:
        return cmd
    k = 1.0 - math.exp(-dt / tau_s)
    km = tau_s / dt * k  # mean factor: mean = cmd + (a0 - cmd) * km
    # a_{j+1} = a_j + (cmd_j - a_j) k: the state at the start of each tick
    a_start = np.empty_like(cmd)
    a = np.zeros(cmd.shape[1])
    for j in range(n):
        a_start[j] = a
        a = a + (cmd[j] - a) * k
    return cmd + (a_start - cmd) * km


def module_lifts(geo: Geometry, amp_out: np.ndarray, tau_s: float, dt: float, scale=None,
                 z_com_m=None, R33=None) -> np.ndarray:
    """(N, 4) lift along each module axis over each tick: scale_i x table(lagged amplitude) x ground effect."""
    L = geo.table(lagged_amplitude(amp_out, tau_s, dt))
    if scale is not None:
        L = L * np.asarray(scale, float)[None, :]
    if z_com_m is not None:
        L = L * geo.ge_gain(z_com_m, 1.0 if R33 is None else R33)
    return L


def drag_wrench(geo: Geometry, L: np.ndarray, v_body: np.ndarray, w_body: np.ndarray):
    """Counter-force per unit b (drag_n_s_per_m): force (N, 3) and torque (N, 3) in body axes,
    each module b/4 sqrt(L_i / L_hover) (v_lc - (v_lc . a) a) at its lift centre (plant.c)."""
    n = L.shape[0]
    F = np.zeros((n, 3))
    T = np.zeros((n, 3))
    s = np.sqrt(np.maximum(L, 0.0) / geo.hover_lift_n)
    for i in range(4):
        v = v_body + np.cross(w_body, geo.r[i][None, :])
        v_perp = v - (v @ geo.a[i])[:, None] * geo.a[i][None, :]
        f = -0.25 * s[:, i:i + 1] * v_perp
        F += f
        T += np.cross(geo.r[i][None, :], f)
    return F, T


def rotmat(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body-to-world rotation matrices of w-first quaternions."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R
