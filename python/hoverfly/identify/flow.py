"""Optical-flow scale, axis mapping and latency.

Each report holds the raw counts of one frame (1/fps long) that ended `latency` before the report
time. The counts are compared with the flow the camera saw over that window (mm_flow.h's model):
    body rate  = ((v + w x r_flow)_xy / D) + (-w_y, +w_x)        D: distance along the camera axis
    raw counts = M  integral(body rate) over [t_report - latency - 1/fps, t_report - latency]
M (2 x 2) is the axis mapping over the true scale: raw = swap(sign * body) / rad_per_count. With
motion capture v and D come from it; without, the rotational part (the gyro) carries the
identification and the translational part is a nuisance regressor built from the flight
software's own flow-based velocity and altitude, with its own coefficients (its scale is the
calibration's, not the sensor's). The gyro is advanced by the IMU filter's group delay. The
latency minimises the residual over a 0.5 ms grid; signs and swap are read from M's dominant
pattern, rad_per_count = 1 / the mean magnitude of its dominant entries. 1 s block bootstrap."""
from __future__ import annotations

import numpy as np

from .model import Geometry, rotmat
from .stats import Estimate, NotIdentified, block_bootstrap, blocks, butterworth2_delay_s, delay, lowpass, parabola_min

LAT_GRID_S = np.arange(0.0, 15.01e-3, 0.5e-3)


def _cumint(t, x):
    c = np.zeros_like(x)
    c[1:] = np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t)[:, None], axis=0)
    return c


def _at(t_grid, C, t):
    return np.stack([np.interp(t, t_grid, C[:, i]) for i in range(C.shape[1])], axis=1)


def flow_calibration(fd, geo: Geometry, n_boot: int = 100):
    names = ("flow_rad_per_count", "flow_axes", "flow_latency_s")
    fs = 1.0 / fd.dt
    inp = fd.inputs
    rep = np.flatnonzero((inp["flow_new"] > 0.5) & fd.flying & (inp["flow_squal"] > 0))
    if fd.mocap is not None:
        rep = rep[fd.mocap.valid[rep]]
    if rep.size < 200:
        return [NotIdentified(n, "flow", f"{rep.size} flow reports in flight with tracking (need 200)") for n in names]
    t0 = int(inp["t_us"][0])
    t_rep = ((inp["flow_t_us"][rep].astype(np.int64) - t0) % (1 << 32)) * 1e-6
    counts = np.column_stack([inp["flow_dx"][rep], inp["flow_dy"][rep]]).astype(float)
    cal_scale = float(fd.params.get("cal.flow_rad_per_count", 2.13e-3))
    max_counts = float(fd.params.get("flow.max_rate_rads", 7.4)) / geo.flow_fps / cal_scale
    keep = np.all(np.abs(counts) < 0.9 * max(max_counts, 1.0), axis=1) if np.isfinite(max_counts) else np.ones(len(rep), bool)
    rep, t_rep, counts = rep[keep], t_rep[keep], counts[keep]
    d_imu = butterworth2_delay_s(geo.imu_lpf_hz)
    w = delay(lowpass(inp["gyro_rads"], 40.0, fs), -d_imu, fd.dt)
    rot = np.column_stack([-w[:, 1], w[:, 0]])
    r = geo.flow_pos_m
    if fd.mocap is not None:
        R = rotmat(fd.mocap.quat)
        vb = np.einsum("nji,nj->ni", R, fd.mocap.vel_ms)
        z = fd.mocap.pos_m[:, 2]
        src = "motion capture"
    else:
        R = rotmat(fd.out["q_thrust"])
        v = np.zeros((fd.n, 3))
        v[:, :2] = fd.out["lat.v_ms"]
        vb = np.einsum("nji,nj->ni", R, v)
        z = fd.out["alt.z_m"]
        src = "the gyro (translation from the flight software's estimates as a nuisance term)"
    hz = z + np.einsum("nij,j->ni", R, r)[:, 2]
    D = np.maximum(hz / np.maximum(R[:, 2, 2], 0.5), 0.01)
    trans = (vb + np.cross(w, r))[:, :2] / D[:, None]
    T = 1.0 / geo.flow_fps
    # the tick grid's times: row j at fd.t_s[j]
    Crot, Ctr = _cumint(fd.t_s, rot), _cumint(fd.t_s, trans)
    regs = []
    for lat in LAT_GRID_S:
        a, b = t_rep - lat - T, t_rep - lat
        pr = _at(fd.t_s, Crot, b) - _at(fd.t_s, Crot, a)
        pt = _at(fd.t_s, Ctr, b) - _at(fd.t_s, Ctr, a)
        regs.append(np.column_stack([pr + pt, pr, pt]))
    mocap = fd.mocap is not None

    def design(reg):
        return reg[:, :2] if mocap else np.column_stack([reg[:, 2:4], reg[:, 4:6]])

    def fit_one(rr, reg):
        A = design(reg[rr])
        c, *_ = np.linalg.lstsq(A, counts[rr], rcond=None)      # (n_reg, 2): counts = A c
        sse = float(((counts[rr] - A @ c) ** 2).sum())
        return c[:2].T, sse                                     # M (2 x 2): raw = M phi

    def fit(rr):
        sses = np.array([fit_one(rr, reg)[1] for reg in regs])
        lat = parabola_min(LAT_GRID_S, sses)
        j = int(np.argmin(np.abs(LAT_GRID_S - lat)))
        M, _ = fit_one(rr, regs[j])
        return np.concatenate([[lat], M.reshape(-1)])

    blks = blocks(np.arange(len(rep)), geo.flow_fps, 1.0)
    est, sd = block_bootstrap(fit, blks, n_boot)
    lat, M = est[0], est[1:].reshape(2, 2)
    sM = sd[1:].reshape(2, 2)
    swap = abs(M[0, 1]) + abs(M[1, 0]) > abs(M[0, 0]) + abs(M[1, 1])
    if not swap:
        dom, sdom = np.array([M[0, 0], M[1, 1]]), np.array([sM[0, 0], sM[1, 1]])
        sx, sy = np.sign(M[0, 0]), np.sign(M[1, 1])
        off = np.array([M[0, 1], M[1, 0]])
    else:  # raw_x = sy body_y / s, raw_y = sx body_x / s
        dom, sdom = np.array([M[1, 0], M[0, 1]]), np.array([sM[1, 0], sM[0, 1]])
        sx, sy = np.sign(M[1, 0]), np.sign(M[0, 1])
        off = np.array([M[0, 0], M[1, 1]])
    g = float(np.mean(np.abs(dom)))
    sg = float(np.sqrt(np.sum(sdom ** 2)) / 2)
    scale = 1.0 / g
    margin = float(np.min(np.abs(dom) / np.maximum(sdom, 1e-12)))
    res = []
    if mocap:
        res.append(Estimate("flow_rad_per_count", scale, scale * sg / g, "rad", "raw counts against the flow "
                            "over each frame's window", "flow", f"reference from {src}; {len(rep)} reports; cross "
                            f"terms {off[0] / g:+.3f}, {off[1] / g:+.3f} of the direct ones"))
    else:
        # the nuisance term is made from the same counts (the flight software's velocity is the
        # derotated flow), so it takes part of the rotational signal: on the perturbed twin the
        # scale came out 6-7 % low. The mapping's signs survive it; the scale needs motion capture.
        res.append(NotIdentified("flow_rad_per_count", "flow", "without motion capture the only independent "
                                 f"reference is the rotation, and the velocity nuisance term (from the same counts) "
                                 f"biases it (gyro-only fit {scale:.4g} rad): fly with motion capture"))
    if margin > 5:
        res.append(Estimate("flow_axes", [sx, sy, float(swap)], [0.0, 0.0, 0.0], "",
                            "signs and swap of the dominant entries of the count mapping", "flow",
                            f"sign_x, sign_y, swap_xy; the smallest dominant entry is {margin:.0f} sigma from 0"))
    else:
        res.append(NotIdentified("flow_axes", "flow", f"the count mapping's entries are within {margin:.1f} sigma of 0"))
    if margin <= 5:
        res.append(NotIdentified("flow_latency_s", "delays", f"the counts hardly follow the reference (the "
                                 f"mapping's entries within {margin:.1f} sigma of 0): no latency either"))
    elif LAT_GRID_S[0] < lat < LAT_GRID_S[-1]:
        # floor of one tick: the report stamp is quantised to the tick and the frames' phase against
        # the ticks is not modelled; on the perturbed twin the error reached 2-3 ms (docs/identify.md)
        res.append(Estimate("flow_latency_s", float(lat), float(np.hypot(sd[0], fd.dt)), "s", "frame window shift "
                            "that best matches the counts", "delays", "end of the frame to its report stamp; "
                            "sigma floored at one tick"))
    else:
        res.append(NotIdentified("flow_latency_s", "delays", "best latency on the edge of the 0-15 ms search"))
    return res
