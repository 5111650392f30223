"""The identification's inputs: a flight-recorder dump, re-run on the host to recover what the
flight software commanded, and (optional) a motion-capture CSV, synchronised to the log's clock.

Everything is put on the log's 480 Hz tick grid (FlightData). The recorder stores the sensor
inputs and the commands; the drive amplitudes, the commanded lifts and torques and the estimates
come from replay.replay (the host build of the flight software, bit-exact with the board)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Optional

import numpy as np

from .stats import IdentifyError

MODE_FLYING = 2
REPLAY_RECORD = ["att.q", "q_thrust", "alt.z_m", "lat.v_ms", "nav.yaw_rad", "thrust_cmd_n", "att_ctl.torque_nm",
                 "alloc.lift_n", "pos_ctl.integral", "cmd.sp.pos_m"]
MIN_FLYING_S = 3.0


@dataclasses.dataclass
class MocapOnTicks:
    """Motion capture on the log's tick grid (body origin = CoM, world z up, z = 0 at the floor)."""
    source: str
    offset_s: float          # t_log = t_mocap + offset_s (clock offset + the capture-to-file latency)
    sync_score: float
    marker_rot_deg: float    # marker-to-body rotation found from gyro vs mocap rate (applied)
    pos_m: np.ndarray        # (N, 3)
    quat: np.ndarray         # (N, 4) body-to-world, w-first
    vel_ms: np.ndarray       # (N, 3) world, zero-phase smoothed derivative
    acc_ms2: np.ndarray      # (N, 3) world, zero-phase smoothed second derivative
    valid: np.ndarray        # (N,) bool
    rate_hz: float


@dataclasses.dataclass
class FlightData:
    source: str
    dt: float
    t_s: np.ndarray
    inputs: dict             # decoded hf_input_t columns (gyro_rads (N,3) ...)
    params: dict             # the flight software's parameters (calibration included) from the dump
    out: dict                # replayed outputs and recorded state
    mode: np.ndarray
    flying: np.ndarray       # bool: FLYING
    mocap: Optional[MocapOnTicks]
    complete: bool
    stop: Optional[str]
    commands: Optional[dict] = None   # decoded command columns (Flight.run's), the replayed rows

    @property
    def n(self) -> int:
        return len(self.t_s)

    def flying_rows(self, settle_s: float = 1.0) -> np.ndarray:
        """Rows of every FLYING run without its first settle_s."""
        idx = []
        f = np.append(self.flying, False)
        start = None
        for i, m in enumerate(f):
            if m and start is None:
                start = i
            elif not m and start is not None:
                a = start + int(round(settle_s / self.dt))
                if i > a:
                    idx.append(np.arange(a, i))
                start = None
        return np.concatenate(idx) if idx else np.zeros(0, dtype=int)


def load(log_path, mocap_path=None, *, need_flying_s: float = MIN_FLYING_S, imu_lpf_hz: float = 120.0) -> FlightData:
    """Decode and replay a dump, read and synchronise the mocap file. IdentifyError (one line) on
    anything that cannot be used."""
    from .. import replay as rp

    p = Path(log_path)
    if not p.is_file():
        raise IdentifyError(f"{p}: no such file")
    try:
        d = rp.decode(p)
    except rp.DumpError as e:
        raise IdentifyError(f"{p}: not a readable flight-recorder dump ({e})") from None
    if d.n < 10:
        raise IdentifyError(f"{p}: only {d.n} ticks decoded ({d.stop or 'empty'}): too short to identify from")
    try:
        r = rp.replay(d, record=REPLAY_RECORD)
    except rp.DumpError as e:
        raise IdentifyError(f"{p}: {e}") from None
    k = r.start_tick - d.first_tick
    inputs = {key: np.asarray(v[k:]) for key, v in d.inputs.items()}
    t_us = inputs["t_us"].astype(np.int64)
    t = ((t_us - t_us[0]) % (1 << 32)) * 1e-6
    dt = d.config["tick_us"] * 1e-6
    out = {key: np.asarray(v) for key, v in r.result.items()}
    mode = np.asarray(out["mode"]).astype(int)
    fd = FlightData(str(p), dt, t, inputs, dict(d.params), out, mode, mode == MODE_FLYING, None,
                    d.stop is None, d.stop, {key: np.asarray(v[k:]) for key, v in d.commands.items()})
    fd.imu_lpf_hz = imu_lpf_hz
    fly_s = fd.flying.sum() * dt
    if fly_s < need_flying_s:
        raise IdentifyError(f"{p}: {fly_s:.2f} s of FLYING in {fd.n * dt:.2f} s of log: at least "
                            f"{need_flying_s:g} s of flight are needed to identify from")
    if mocap_path is not None:
        fd.mocap = _mocap_on_ticks(fd, mocap_path)
    return fd


def _mocap_on_ticks(fd: FlightData, mocap_path) -> MocapOnTicks:
    from ..analysis import align, mocap as M, quat as Q, sync
    from ..analysis._io import DataError
    from .stats import lowpass

    try:
        mo = M.read_mocap(mocap_path)
    except (DataError, OSError, ValueError) as e:
        raise IdentifyError(f"{mocap_path}: {e}") from None
    if len(mo) < 50:
        raise IdentifyError(f"{mocap_path}: {len(mo)} motion-capture rows: too short to use")
    ok = np.all(np.isfinite(mo.pos_m), axis=1)
    w_m = Q.body_rate(mo.time_s, mo.quat)
    gyro = fd.inputs["gyro_rads"]
    try:
        s = sync.cross_correlation(fd.t_s, np.linalg.norm(gyro, axis=1), mo.time_s,
                                   np.linalg.norm(np.nan_to_num(w_m), axis=1), max_lag_s=0.5, rate_hz=960.0,
                                   what="|gyro| vs |mocap rate|")
    except ValueError as e:
        raise IdentifyError(f"{mocap_path}: cannot synchronise with {fd.source}: {e}") from None
    tm = mo.time_s + s.offset_s
    # marker-to-body rotation from the rates (Kabsch), on the log clock
    g_at = np.stack([np.interp(tm, fd.t_s, gyro[:, i]) for i in range(3)], axis=1)
    air = np.interp(tm, fd.t_s, fd.flying.astype(float)) > 0.5
    q_mb = np.array([1.0, 0.0, 0.0, 0.0])
    rot_deg = 0.0
    if air.sum() > 100:
        try:
            w_lp = lowpass(np.nan_to_num(w_m), 20.0, mo.rate_hz)
            g_lp = lowpass(g_at, 20.0, mo.rate_hz)
            q_mb = align.estimate_rotation(g_lp[air], w_lp[air])
            rot_deg = float(np.degrees(2 * math.acos(min(1.0, abs(q_mb[0])))))
        except ValueError:
            pass
    # refine the clock offset on the attitude itself (rates differentiated from a noisy mocap
    # quaternion are mostly noise): the flight software's q_thrust against the mocap attitude,
    # the relative rotation high-passed (minus its 0.5 s moving mean: trim, drift), lags within
    # +-100 ms of the first search. q_thrust(t) shows the body at t - (d_imu + tick/2): the gyro's
    # low-pass group delay and half a tick of the filter's integration (measured on the twin: 2.9 ms).
    if fd.flying.sum() > 500:
        from .stats import butterworth2_delay_s, parabola_min

        rows_a = np.flatnonzero(fd.flying)
        qf = fd.out["q_thrust"][rows_a]
        tt = fd.t_s[rows_a]
        d_att = butterworth2_delay_s(float(fd.imu_lpf_hz)) + 0.5 * fd.dt
        qm_mb = Q.mul(mo.quat, np.broadcast_to(q_mb, mo.quat.shape))
        okm = np.all(np.isfinite(qm_mb), axis=1)
        k = max(2, int(round(0.5 / fd.dt)))

        def cost_at(L):
            qm = Q.slerp_rows(mo.time_s[okm], qm_mb[okm], tt - d_att - (s.offset_s + L))
            okq = np.all(np.isfinite(qm), axis=1) & np.all(np.isfinite(qf), axis=1)
            e = Q.mul(Q.conj(np.where(okq[:, None], qm, [1.0, 0, 0, 0])), np.where(okq[:, None], qf, [1.0, 0, 0, 0]))
            e = 2.0 * np.where(e[:, :1] < 0, -e, e)[:, 1:]
            c = np.cumsum(np.vstack([np.zeros((1, 3)), e]), axis=0)
            hp = e[k // 2:k // 2 + len(e) - k + 1] - (c[k:] - c[:-k]) / k
            return float((hp ** 2).sum())

        # +-100 ms at 2 ms (the magnitude correlation was off by up to 21 ms on the twin), then
        # +-3 ms at 0.1 ms around the best
        coarse = np.arange(-0.100, 0.1001, 0.002)
        c0 = coarse[int(np.argmin([cost_at(L) for L in coarse]))]
        fine = c0 + np.arange(-0.003, 0.00301, 0.0001)
        best = parabola_min(fine, np.array([cost_at(L) for L in fine]))
        if abs(best) < 0.0995:
            s = sync.SyncResult(s.offset_s + best, "attitude", s.score,
                                f"refined by {best * 1e3:+.2f} ms on the attitude")
    tm = mo.time_s + s.offset_s
    # q_wb = q_wm q_mb
    q = Q.mul(mo.quat, np.broadcast_to(q_mb, mo.quat.shape))
    qt = Q.slerp_rows(tm[ok], q[ok], fd.t_s)
    pos = np.stack([np.interp(fd.t_s, tm[ok], mo.pos_m[ok, i]) for i in range(3)], axis=1)
    valid = (fd.t_s >= tm[ok][0]) & (fd.t_s <= tm[ok][-1]) & np.all(np.isfinite(qt), axis=1)
    good = np.flatnonzero(valid)
    if good.size:  # hold the first / last pose outside the track (rows flagged invalid)
        near = good[np.clip(np.searchsorted(good, np.arange(fd.n)), 0, good.size - 1)]
        qt = np.where(valid[:, None], qt, qt[near])
    if valid.sum() < 50:
        raise IdentifyError(f"{mocap_path}: does not overlap the log {fd.source} after synchronisation")
    fs = 1.0 / fd.dt
    # smoothed derivatives: mocap noise (0.3 mm) differentiated twice needs a low cut (8 Hz)
    pos_f = lowpass(pos, 8.0, fs)
    vel = np.gradient(pos_f, fd.dt, axis=0)
    acc = np.gradient(vel, fd.dt, axis=0)
    return MocapOnTicks(str(mocap_path), float(s.offset_s), float(s.score), rot_deg, pos, qt, vel, acc, valid,
                        mo.rate_hz)


def write_mocap_csv(path, t_s: np.ndarray, pos_m: np.ndarray, quat: np.ndarray) -> None:
    """A motion-capture export in the format analysis.mocap reads (time_s, x, y, z, qw, qx, qy, qz),
    written atomically."""
    from ..calibrate import write_atomic

    lines = ["time_s,x,y,z,qw,qx,qy,qz"]
    for t, p, q in zip(t_s, pos_m, quat):
        lines.append(f"{t:.6f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{q[0]:.7f},{q[1]:.7f},{q[2]:.7f},{q[3]:.7f}")
    write_atomic(path, ("\n".join(lines) + "\n").encode())


def commands_callable(fd: FlightData):
    """The dump's command stream as a callable for Simulator.run (row i at t = (i + 1) / tick_hz):
    the command of every row that differs from the one before it (the heartbeat is re-added)."""
    from .. import firmware

    cols = [(name, count) for name, _t, count in firmware.fields("command")]
    C = fd.commands
    rows = {}
    prev = None
    for i in range(fd.n):
        cur = tuple(float(x) for name, c in cols if name != "fresh" for x in np.atleast_1d(C[name][i]))
        if cur != prev:
            d = {}
            for name, c in cols:
                if name == "fresh":
                    continue
                v = np.asarray(C[name][i], dtype=float)
                d[name] = v.tolist() if c > 1 else float(v)
            rows[i] = d
        prev = cur
    hz = 1.0 / fd.dt

    def f(t):
        return rows.get(int(round(t * hz)) - 1)

    return f
