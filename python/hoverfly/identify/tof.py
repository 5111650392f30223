"""ToF range offset, scale and delay.

With motion capture: every valid reading (in flight) is compared with the distance along the
sensor axis the pose gives, D = (z + (R r_tof)_z) / R33 over a flat floor at z = 0, at the reading's
time stamp minus a delay: reading = D(t_stamp - delay) + offset; the delay minimises the residual
(1 ms grid, parabola), the offset is the mean residual there, the scale a free fit beside it.
Without motion capture: the mean reading on the ground before take-off minus the geometric
distance (CoM height at rest + the sensor's lever arm; calibrate.estimate_tof_offset).
1 s block bootstrap (flight), standard error of 0.5 s block means (ground)."""
from __future__ import annotations

import math

import numpy as np

from .. import calibrate
from .model import Geometry, rotmat
from .stats import Estimate, NotIdentified, block_bootstrap, blocks, parabola_min

DELAY_GRID_S = np.arange(-0.030, 0.0601, 0.001)


def tof_ground_offset(fd, geo: Geometry):
    inp = fd.inputs
    expected = geo.gear_height_m + geo.tof_pos_m[2]
    first = np.flatnonzero(fd.mode != 0)
    stop = int(first[0]) if first.size else fd.n
    sel = np.flatnonzero((inp["tof_new"][:stop] > 0.5) & (inp["tof_distance_m"][:stop] > 0))
    if sel.size < 5:
        return NotIdentified("tof_offset_ground_m", "tof", f"{sel.size} valid ToF readings on the ground before take-off (need 5)")
    d = inp["tof_distance_m"][sel]
    lo = float(geo.plant.get("tof_min_m", 0.0))
    noise = float(geo.plant.get("tof_noise_m", 0.001))
    if d.mean() - 3 * max(noise, d.std()) < lo:
        return NotIdentified("tof_offset_ground_m", "tof", f"ground readings ({d.mean() * 1e3:.1f} mm mean) within "
                             f"3 sigma of the sensor's {lo * 1e3:.0f} mm minimum range: readings below it are "
                             "dropped, so their mean is biased high")
    n_blk = max(2, sel.size // 15)
    means = np.array([x.mean() for x in np.array_split(d, n_blk)])
    # floor: the 1 mm register of the readings and the short-range histogram peak (on the perturbed
    # twin the ground value was off by up to 0.7 mm while the readings' spread said 0.07 mm)
    lsb = 0.001
    return Estimate("tof_offset_ground_m", float(d.mean() - expected), float(np.hypot(means.std(ddof=1) / math.sqrt(n_blk), lsb)),
                    "m", "ground readings before take-off minus the geometric distance", "tof",
                    f"{sel.size} readings; expected {expected * 1e3:.2f} mm (CoM height at rest + lever arm)")


def tof_flight(fd, geo: Geometry, n_boot: int = 100):
    names = ("tof_offset_m", "tof_delay_s")
    if fd.mocap is None:
        return [NotIdentified(n, "tof", "no motion capture: no reference distance in flight") for n in names]
    inp = fd.inputs
    sel = np.flatnonzero((inp["tof_new"] > 0.5) & (inp["tof_distance_m"] > 0) & fd.flying & fd.mocap.valid)
    if sel.size < 60:
        return [NotIdentified(n, "tof", f"{sel.size} valid ToF readings in flight with motion capture (need 60)") for n in names]
    t0 = int(inp["t_us"][0])
    ts = ((inp["tof_t_us"][sel].astype(np.int64) - t0) % (1 << 32)) * 1e-6
    R = rotmat(fd.mocap.quat)
    hz = fd.mocap.pos_m[:, 2] + np.einsum("nij,j->ni", R, geo.tof_pos_m)[:, 2]
    D = hz / np.maximum(R[:, 2, 2], 0.5)
    d = inp["tof_distance_m"][sel]
    span = float(np.ptp(D[sel]))
    refs = np.stack([np.interp(ts - dl, fd.t_s, D) for dl in DELAY_GRID_S], axis=1)

    def fit(rr):
        res = d[rr, None] - refs[rr]
        sse = ((res - res.mean(axis=0)) ** 2).sum(axis=0)
        dl = parabola_min(DELAY_GRID_S, sse)
        ref = np.array([np.interp(ts[i] - dl, fd.t_s, D) for i in rr])
        A = np.column_stack([ref, np.ones_like(ref)])
        c, *_ = np.linalg.lstsq(A, d[rr], rcond=None)
        return np.array([dl, (d[rr] - ref).mean(), c[0]])

    blks = blocks(np.arange(len(sel)), 30.0, 1.0)
    est, sd = block_bootstrap(fit, blks, n_boot)
    out = [Estimate("tof_offset_m", float(est[1]), float(sd[1]), "m", "readings against the motion-capture "
                    "distance along the sensor axis", "tof",
                    f"{len(sel)} readings over {span * 100:.1f} cm of height; fitted scale {est[2]:.4f}+-{sd[2]:.4f}")]
    if span < 0.02:
        out.append(NotIdentified("tof_delay_s", "delays", f"height varied by {span * 100:.1f} cm only: no excitation of the delay"))
    elif DELAY_GRID_S[0] < est[0] < DELAY_GRID_S[-1]:
        out.append(Estimate("tof_delay_s", float(est[0]), float(sd[0]), "s", "shift of the readings against "
                            "motion capture that minimises the residual", "delays",
                            "relative to the reading's time stamp (the window middle)"))
    else:
        out.append(NotIdentified("tof_delay_s", "delays", "best delay on the edge of the -30..60 ms search"))
    return out
