"""Identification on recorded flights that are not our recorder dumps: the TinySense Crazyflie
flights (../shared/data/tinysense; docs/real-data.md has what each column is).

What a Crazyflie log with motion capture can excite, and how:
- ToF (VL53L1x `lz`): delay, offset and scale against the distance along body -z the mocap gives,
  D = z / R33 (the marker's height: the offset includes the marker-to-sensor height):
      lz(t) = s D(t - delay) + offset,   delay on a 1 ms grid (parabola), s and offset by least squares;
- optical flow (PMW3901 `of_x`, px per 10 ms read): against the flow the camera saw,
      of_x(t) = a (v_bx / h)(t - latency) + b w_y(t - latency) + c
  (mm_flow.h: of_x k / T = v/h - w_y): the translational and rotational gains, the sign, the
  latency; the scale k = T / a (rad per px) with T = 10 ms, the flow deck's read period (an
  assumption: the log does not give the integration time). v_bx from the mocap velocity in body
  axes (+-50 ms central difference), h = D, w_y the mocap body rate (low-passed 10 Hz: the log's
  own pitch gyro is a filtered, attenuated signal, docs/real-data.md);
- the clock: t_log = t_mocap + offset from |pitch rate| vs |mocap rate| (analysis.sync), the
  log's own (radio) latency included: every delay here is relative to the logged pitch rate.
Uncertainties: 1 s block bootstrap over the log samples."""
from __future__ import annotations

import math

import numpy as np

from .stats import Estimate, NotIdentified, block_bootstrap, blocks, lowpass, parabola_min

DELAY_GRID_S = np.arange(-0.050, 0.1501, 0.001)
READ_S = 0.010


def tinysense(directory, n_boot: int = 200) -> dict:
    from ..analysis import align, quat as Q, sync
    from ..analysis.tinysense import AIRBORNE_M, load_flight

    cf, mo, files = load_flight(directory)
    t = cf.time_s
    w_y = np.radians(np.asarray(cf["gyro_pitch_filtered"], float))
    lz = np.asarray(cf["lz"], float)
    of_x = np.asarray(cf["of_x"], float)
    w_m = mo.body_rate_rads()
    air_m = mo.pos_m[:, 2] > AIRBORNE_M
    air_l = lz > AIRBORNE_M
    s = sync.cross_correlation(t, np.where(air_l, np.abs(w_y), 0.0), mo.time_s, np.where(air_m, np.linalg.norm(w_m, axis=1), 0.0),
                               max_lag_s=1.0, rate_hz=200.0, what="|pitch rate| vs |mocap rate|, airborne")
    mt = mo.shifted(s.offset_s)
    wmi = np.stack([np.interp(t, mt.time_s, w_m[:, i], left=np.nan, right=np.nan) for i in range(3)], axis=1)
    ok = air_l & np.all(np.isfinite(wmi), axis=1)
    c, *_ = np.linalg.lstsq(wmi[ok][:, :2], w_y[ok], rcond=None)
    psi_mb = math.atan2(c[1], c[0]) - math.pi / 2
    body = align.marker_to_body(mt, Q.yaw_quat(np.array(psi_mb)))
    # mocap quantities on a uniform 1 kHz grid (for delayed look-ups)
    tg = np.arange(body.time_s[0], body.time_s[-1], 0.001)
    tr = body.at(tg)
    R33 = np.clip(1.0 - 2.0 * (tr.quat[:, 1] ** 2 + tr.quat[:, 2] ** 2), 0.5, 1.0)
    D = tr.pos_m[:, 2] / R33
    vel = body.velocity_ms(0.05)
    vw = np.stack([np.interp(tg, body.time_s, vel[:, i]) for i in range(3)], axis=1)
    vb = Q.rotate_inv(tr.quat, vw)
    wb = lowpass(np.nan_to_num(np.stack([np.interp(tg, body.time_s, Q.body_rate(body.time_s, body.quat)[:, i])
                                         for i in range(3)], axis=1)), 10.0, 1000.0)
    fx_t = vb[:, 0] / np.maximum(D, 0.05)
    # the flow read integrates over its 10 ms window: average the reference over it
    k = int(round(READ_S / 0.001))
    box = lambda x: np.convolve(x, np.ones(k) / k, mode="same")   # noqa: E731  (centred: shifted below)
    fx_t, wy_t = box(fx_t), box(wb[:, 1])
    est, nid = {}, []
    inside = (t > tg[0] + 0.2) & (t < tg[-1] - 0.2)
    air = inside & (np.interp(t, tg, tr.pos_m[:, 2]) > AIRBORNE_M)

    # --- ToF
    sel = np.flatnonzero(air & np.isfinite(lz) & (lz > 0))
    if sel.size > 60:
        refs = np.stack([np.interp(t[sel] - dl, tg, D) for dl in DELAY_GRID_S], axis=1)

        def fit_tof(rr):
            y = lz[sel][rr]
            sse = []
            for j in range(len(DELAY_GRID_S)):
                A = np.column_stack([refs[rr, j], np.ones(len(rr))])
                cc, *_ = np.linalg.lstsq(A, y, rcond=None)
                sse.append(float(((y - A @ cc) ** 2).sum()))
            dl = parabola_min(DELAY_GRID_S, np.array(sse))
            ref = np.interp(t[sel][rr] - dl, tg, D)
            cc, *_ = np.linalg.lstsq(np.column_stack([ref, np.ones(len(rr))]), y, rcond=None)
            return np.array([dl, cc[0], cc[1]])

        e, sd = block_bootstrap(fit_tof, blocks(np.arange(sel.size), 33.0, 1.0), n_boot)
        est["tof_delay_s"] = Estimate("tof_delay_s", e[0], sd[0], "s", "lz against the mocap distance along body -z",
                                      "delays", "relative to the logged pitch rate's clock")
        est["tof_scale"] = Estimate("tof_scale", e[1], sd[1], "1", "slope of lz on the mocap distance", "tof")
        est["tof_offset_m"] = Estimate("tof_offset_m", e[2], sd[2], "m", "intercept of lz on the mocap distance",
                                       "tof", "includes the height of the mocap marker origin above the sensor")
    else:
        nid.append(NotIdentified("tof", "tof", f"{sel.size} airborne ToF readings (need 60)"))

    # --- flow
    self_ = np.flatnonzero(air & np.isfinite(of_x))
    if self_.size > 60:
        # the box is centred: reference(t - lat) over the window [t - lat - T, t - lat] = centred at t - lat - T/2
        refs_t = np.stack([np.interp(t[self_] - dl - READ_S / 2, tg, fx_t) for dl in DELAY_GRID_S], axis=1)
        refs_w = np.stack([np.interp(t[self_] - dl - READ_S / 2, tg, wy_t) for dl in DELAY_GRID_S], axis=1)
        y_all = of_x[self_]

        def fit_flow(rr):
            y = y_all[rr]
            sse = []
            for j in range(len(DELAY_GRID_S)):
                A = np.column_stack([refs_t[rr, j], refs_w[rr, j], np.ones(len(rr))])
                cc, *_ = np.linalg.lstsq(A, y, rcond=None)
                sse.append(float(((y - A @ cc) ** 2).sum()))
            dl = parabola_min(DELAY_GRID_S, np.array(sse))
            j = int(np.argmin(np.abs(DELAY_GRID_S - dl)))
            A = np.column_stack([refs_t[rr, j], refs_w[rr, j], np.ones(len(rr))])
            cc, *_ = np.linalg.lstsq(A, y, rcond=None)
            return np.array([dl, cc[0], cc[1]])

        e, sd = block_bootstrap(fit_flow, blocks(np.arange(self_.size), 33.0, 1.0), n_boot)
        est["flow_latency_s"] = Estimate("flow_latency_s", e[0], sd[0], "s", "of_x against the mocap flow over the "
                                         "10 ms read", "delays", "end of the read to the log stamp, relative to the "
                                         "logged pitch rate's clock")
        est["flow_gain_translation"] = Estimate("flow_gain_translation", e[1], sd[1], "px per rad", "of_x per (v_x/h)", "flow",
                                                "= T / k; positive: of_x > 0 for forward motion (sign +1)")
        est["flow_gain_rotation"] = Estimate("flow_gain_rotation", e[2], sd[2], "px per rad", "of_x per w_y", "flow",
                                             "mm_flow.h predicts -T / k")
        a = e[1]
        est["flow_rad_per_px"] = Estimate("flow_rad_per_px", READ_S / a, READ_S / a * sd[1] / abs(a), "rad",
                                          "T / (translational gain), T = 10 ms assumed", "flow",
                                          f"PMW3901 nominal 42 deg / 35 px = {math.radians(42) / 35:.5f}")
        if abs(a) > 3 * sd[1]:
            est["flow_sign_x"] = Estimate("flow_sign_x", float(np.sign(a)), 0.0, "", "sign of the translational gain",
                                          "flow", f"the gain is {abs(a) / sd[1]:.1f} sigma from 0")
        else:
            nid.append(NotIdentified("flow_sign_x", "flow", f"the translational gain is {abs(a) / sd[1]:.1f} sigma from 0"))
    else:
        nid.append(NotIdentified("flow", "flow", f"{self_.size} airborne flow readings (need 60)"))
    nid += [NotIdentified("lift, trims, damping, inertia, actuator delay", "not excited",
                          "the Crazyflie log has no drive commands, no accelerometer and only the pitch gyro")]
    est["clock_offset_s"] = Estimate("clock_offset_s", s.offset_s, 1.0 / 33.0 / 4, "s", "analysis.sync", "delays",
                                     s.detail)
    return {"flight": str(directory), "estimates": est, "not_identified": nid, "marker_to_body_yaw_deg": math.degrees(psi_mb)}
