"""Per-module lift scale: the true table of module i is the description's nominal table times k_i.

Over steady flight the robot neither climbs nor spins on average, so the mean of the vertical force
and of the three body torques of the four modules balances the weight and zero:
    sum_i k_i <L_i (R a_i)_z>  = m (g + <a_z>) + W_tether
    sum_i k_i <L_i (r_i x a_i)_j> = 0          (j = roll, pitch, yaw)
with L_i the nominal table at the lagged, replayed drive amplitude times the ground-effect gain
(plant model, identify.model), R the attitude (motion capture, else the flight software's q_thrust)
and <a_z> the mean vertical acceleration (motion capture; else 0). Four equations, four unknowns
(the allocation matrix: always invertible); the mass is the description's (only lift / mass is
observable). Uncertainty: 1 s block bootstrap. A constant disturbance torque (a CoM offset, which
the twin does not have) would be read as lift mismatch: a hover at one thrust cannot separate them."""
from __future__ import annotations

import numpy as np

from .model import G0, Geometry, module_lifts, rotmat
from .stats import Estimate, NotIdentified, block_bootstrap, blocks


def lift_rows(fd, geo: Geometry, tau: float):
    """Lift per module (nominal table, ground effect) and the attitude used."""
    q = fd.mocap.quat if fd.mocap is not None else fd.out["q_thrust"]
    z = fd.mocap.pos_m[:, 2] if fd.mocap is not None else fd.out["alt.z_m"]
    R = rotmat(q)
    L = module_lifts(geo, fd.out["amplitude_v"], tau, fd.dt, z_com_m=z, R33=R[:, 2, 2])
    return L, R


def lift_scale(fd, geo: Geometry, tau: float, n_boot: int = 200):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    if rows.size < 2 * fs:
        return NotIdentified("lift_scale", "lift", "less than 2 s of steady flight"), None
    L, R = lift_rows(fd, geo, tau)
    az_world = np.einsum("nij,kj->nki", R, geo.a)[:, :, 2]  # (N, 4) world z of each axis
    Fz = L * az_world
    Tq = L[:, :, None] * geo.arm[None, :, :]                # (N, 4, 3)
    acc_z = fd.mocap.acc_ms2[:, 2] if fd.mocap is not None else np.zeros(fd.n)

    def fit(rr):
        A = np.vstack([Fz[rr].mean(axis=0), Tq[rr].mean(axis=0).T])
        b = np.array([geo.mass_kg * (G0 + acc_z[rr].mean()) + geo.tether_weight_n, 0.0, 0.0, 0.0])
        return np.linalg.solve(A, b)

    blks = blocks(rows, fs, 1.0)
    k, sd = block_bootstrap(fit, blks, n_boot)
    src = "motion capture" if fd.mocap is not None else "the flight software's attitude and altitude"
    return Estimate("lift_scale", k, sd, "1", f"force and torque balance of the mean replayed lifts ({src})",
                    "lift", f"{len(blks)} blocks of 1 s; mass {geo.mass_kg * 1e3:.4f} g from the description"), L
