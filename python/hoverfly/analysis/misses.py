"""misses — why a goal of the report was missed, measured on the report's own flights.

The issue's goals (docs/experiments.md, "Goals") are ratios; a missed ratio alone does not say
whether the twin lacks something, the stack does, or five seeds cannot tell. Two parts:

- ``flight_diagnostics(flight, w, takeoff_s)``: per flight, over the metric window w, the
  quantities that the usual causes leave in a flight (``DIAG_KEYS``, defined below). The
  experiments add them to every flight's metrics, so the report has them per seed, mean ± SD.
- ``explain(goals, summary, ...)``: for every missed goal, the causes whose evidence is in the
  run (a rule per cause, each stating the numbers it rests on), or ``unexplained``.

Causes (``Reason.cause``):
- ``within_spread``: the goal's limit is within one standard error of the ratio (n seeds; the
  two stacks' SDs combined as if unpaired, which overstates it for common seeds).
- ``flow_clamp``: the true image motion exceeded the flow sensor's clamp (plant
  ``flow_max_rate_rads``) on a share of the window; with the report's x2-clamp flights, the ratio
  there.
- ``heading``: the heading estimate drifted (yawing flights: the gyro's z scale error, no heading
  reference on board).
- ``gust_fit``: a lateral figure above the band whose twin without the stochastic disturbances is
  at or below the band's top: the disturbance level fitted on hover_5cm is stronger than this
  flight saw.
- ``hover_altitude``: an altitude figure below the band on a moving flight where the paper's
  figure is well above its own hover figure and the twin's is not above its own.
- ``rate_offset``: over half the body-rate error's power is its steady part (a scale error times
  a steady rate: the circle's yaw).
- ``rate_lag``: the body-rate error is mostly the estimate's lag: taken one tick later it is a
  fraction of itself; its size follows the body's angular acceleration.
- ``mocap_floor``: the attitude figure is scored against motion capture, whose own noise is most
  of it.
- ``start_offset``: a position estimate error that is mostly the offset the estimate carried
  into the window (flow measures velocity: an offset is never corrected).
- ``vertical_velocity``: the velocity error is mostly its vertical part (the altitude filter's
  rate, the same model in both stacks).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from .metrics import estimated_euler, quat_to_euler, rms, rms_norm, takeoff_origin, wrap_angle

__all__ = ["DIAG_KEYS", "Reason", "flight_diagnostics", "explain", "format_reasons"]

DIAG_KEYS = (
    "diag_flow_over_clamp_frac",   # share of the window's rows with |true flow| > the clamp, either axis
    "diag_flow_rate_max_rads",     # the largest true image-motion rate in the window, either axis
    "diag_heading_drift_deg",      # |change of (estimated - true) yaw| from the window's start to its end
                                   # (the estimate: the per-tick attitude, metrics.estimated_euler)
    "diag_yaw_turns",              # true yaw turned in the window / 360 deg
    "diag_rate_lag_dps",           # body-rate error RMS with the estimate taken one tick later
    "diag_rate_mean_dps",          # its steady part: the window's mean error per axis, pooled as the RMS is
    "diag_ang_acc_rms_dps2",       # RMS of the true angular acceleration (3 axes pooled)
    "diag_est_vel_vertical_cms",   # RMS of the vertical velocity-estimate error
    "diag_est_vel_horizontal_cms",  # RMS of the horizontal one (|.|)
    "diag_est_lat_start_cm",       # |lateral estimate error| over the window's first 0.1 s
    "diag_est_lat_change_cm",      # RMS of |error - that start error| over the window
    "diag_mocap_att_noise_deg",    # the motion-capture model's attitude noise (plant parameter)
)

_NAN = float("nan")


def _rot(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body-to-world rotation matrices of w-first quaternions."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


def true_flow_rate(flight: Any) -> np.ndarray:
    """(N, 2) the image-motion rate (rad/s) a downward camera at the plant's ``flow_pos_m`` sees on
    its two axes, from the plant's truth (mm_flow's model, docs/sensors.md):
    rate_x = (v_x + (w x r)_x) / D - w_y,  rate_y = (v_y + (w x r)_y) / D + w_x, body frame,
    D = camera height / R33. NaN where the camera is not above the floor."""
    pp = getattr(flight, "plant_params", {}) or {}
    r = np.asarray(pp.get("flow_pos_m", [0.0, 0.0, 0.0]), dtype=float)
    R = _rot(np.asarray(flight.quat, dtype=float))
    v_b = np.einsum("nji,nj->ni", R, np.asarray(flight.vel_ms, dtype=float))  # R^T v
    w = np.asarray(flight.omega_rads, dtype=float)
    wxr = np.cross(w, r)
    h = np.asarray(flight.pos_m, dtype=float)[:, 2] + R[:, 2, :] @ r
    r33 = R[:, 2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        D = np.where((h > 0) & (r33 > 0), h / r33, np.nan)
        rx = (v_b[:, 0] + wxr[:, 0]) / D - w[:, 1]
        ry = (v_b[:, 1] + wxr[:, 1]) / D + w[:, 0]
    return np.column_stack([rx, ry])


def flight_diagnostics(flight: Any, w: np.ndarray, takeoff_s: float) -> Dict[str, float]:
    """DIAG_KEYS over the window mask w of one flight (NaN where the flight lacks a record)."""
    out = {k: _NAN for k in DIAG_KEYS}
    if not np.any(w):
        return out
    pp = getattr(flight, "plant_params", {}) or {}
    est = getattr(flight, "estimates", {}) or {}
    idx = np.flatnonzero(w)

    lim = float(pp.get("flow_max_rate_rads", _NAN))
    fr = np.abs(true_flow_rate(flight)[w])
    peak = np.nanmax(fr, axis=1) if np.any(np.isfinite(fr)) else np.full(len(fr), np.nan)
    if np.any(np.isfinite(peak)):
        out["diag_flow_rate_max_rads"] = float(np.nanmax(peak))
        if math.isfinite(lim):
            out["diag_flow_over_clamp_frac"] = float(np.mean(peak[np.isfinite(peak)] > lim))

    yaw_true = quat_to_euler(flight.quat)[:, 2]
    # the per-tick attitude estimate (the thrust frame; with the controller on motion capture the
    # estimator's own, experiments._EstimatorView), not nav.yaw_rad: the budgeted schedule
    # refreshes that only on the outer loop's ticks (up to 10 deg behind on the circle)
    e = estimated_euler(flight)
    yaw_est = e[:, 2] if e is not None else est.get("nav.yaw_rad")
    if yaw_est is not None:
        d = wrap_angle(np.asarray(yaw_est, dtype=float).reshape(-1) - yaw_true)
        out["diag_heading_drift_deg"] = abs(math.degrees(float(wrap_angle(d[idx[-1]] - d[idx[0]]))))
    yu = np.unwrap(yaw_true[w])
    out["diag_yaw_turns"] = abs(float(yu[-1] - yu[0])) / (2.0 * math.pi)

    omega = np.asarray(flight.omega_rads, dtype=float)
    rate = est.get("att.rate_rads")
    if rate is not None and len(idx) > 1:
        rate = np.asarray(rate, dtype=float)
        k = idx[idx + 1 < len(rate)]
        out["diag_rate_lag_dps"] = math.degrees(rms(rate[k + 1] - omega[k]))
        out["diag_rate_mean_dps"] = math.degrees(rms((rate[w] - omega[w]).mean(axis=0)))
    t = np.asarray(flight.time_s, dtype=float)
    if len(t) > 2:
        acc = np.gradient(omega, t, axis=0)
        out["diag_ang_acc_rms_dps2"] = math.degrees(rms(acc[w]))

    vel = est.get("nav.vel_ms")
    if vel is not None:
        v = np.asarray(vel, dtype=float)
        zd = est.get("alt.zdot_ms")
        vz = np.asarray(zd, dtype=float).reshape(-1) if zd is not None else (v[:, 2] if v.shape[1] > 2 else None)
        ev = v[w, :2] - flight.vel_ms[w, :2]
        out["diag_est_vel_horizontal_cms"] = 100.0 * rms_norm(ev)
        if vz is not None:
            out["diag_est_vel_vertical_cms"] = 100.0 * rms(vz[w] - flight.vel_ms[w, 2])

    nav = est.get("nav.pos_m")
    if nav is not None:
        rel = np.asarray(flight.mocap_pos_m, dtype=float)[:, :2] - takeoff_origin(flight, takeoff_s)
        e = np.asarray(nav, dtype=float)[w, :2] - rel[w]
        t_w = t[w]
        first = t_w <= t_w[0] + 0.1
        e0 = e[first].mean(axis=0)
        out["diag_est_lat_start_cm"] = 100.0 * float(np.linalg.norm(e0))
        out["diag_est_lat_change_cm"] = 100.0 * rms_norm(e - e0)

    if "mocap_att_noise_rad" in pp:
        out["diag_mocap_att_noise_deg"] = math.degrees(float(pp["mocap_att_noise_rad"]))
    return out


@dataclass(frozen=True)
class Reason:
    experiment: str
    question: str   # "fidelity" or "improvement"
    metric: str
    ratio: float
    cause: str      # a tag of the module docstring's list
    text: str


def _g(s: Mapping[str, Any], k: str) -> float:
    v = s.get(k, _NAN) if s else _NAN
    try:
        return float(v)
    except (TypeError, ValueError):
        return _NAN


def _ratio_se(a: float, sa: float, b: float, sb: float, n: int) -> float:
    """Standard error of b / a from two means with SDs over n flights each (unpaired)."""
    if not (a > 0 and b >= 0 and n > 1):
        return _NAN
    r = b / a
    rel = math.hypot(sa / a, sb / b if b > 0 else 0.0)
    return r * rel / math.sqrt(n)


LATERAL = ("lateral_rms_cm", "est_lateral_rms_cm", "est_position_rms_cm", "est_position_max_cm")
# where a clamped flow sensor or a drifting heading shows: the lateral errors and the velocity's
MOVING = LATERAL + ("est_velocity_rms_cms",)
# a share of the window above which a cause counts as present
CLAMP_SHARE = 0.05       # 5 % of the window with the flow sensor clamped
HEADING_DEG = 5.0        # a heading drift that moves a 10 cm position by ~1 cm
LAG_SHARE = 0.6          # one tick later the rate error falls below 60 % of itself
OFFSET_POWER = 0.5       # the steady part is over half the rate error's power
FLOOR_SHARE = 0.7        # the reference's noise is over 70 % of the attitude figure
OFFSET_SHARE = 0.5       # the carried-in offset is over half the estimate error
VERTICAL_SHARE = 0.5     # the vertical part is over half the velocity error (in power)


def explain(goals: Mapping[str, Any], summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
            paper: Mapping[str, Mapping[str, float]], n: int,
            without: Optional[Mapping[str, Mapping[str, Any]]] = None,
            flow_range: Optional[Mapping[str, Mapping[str, Mapping[str, Any]]]] = None,
            band: tuple = (0.67, 1.5)) -> Dict[str, List[Reason]]:
    """Every missed goal of ``goals`` (hoverfly.report.goals) with its causes. summary: per
    experiment {"paper": stats, "hoverfly": stats} (report.summarise: metric, metric_sd, diag_*);
    paper: the paper's figures; n: seeds; without: the paper stack's stats without the stochastic
    disturbances; flow_range: per experiment {"paper", "hoverfly"} stats with the clamp at x2."""
    lo, hi = band
    out: Dict[str, List[Reason]] = {}
    for name, gg in goals.items():
        P, H = summary[name]["paper"], summary[name]["hoverfly"]
        reasons: List[Reason] = []

        def add(question: str, metric: str, ratio: float, cause: str, text: str) -> None:
            reasons.append(Reason(name, question, metric, ratio, cause, text))

        def clamp_text(s: Mapping[str, Any]) -> Optional[str]:
            frac = _g(s, "diag_flow_over_clamp_frac")
            if not frac > CLAMP_SHARE:
                return None
            return (f"the true image motion exceeded the flow sensor's clamp on {100 * frac:.0f} % of the window "
                    f"(up to {_g(s, 'diag_flow_rate_max_rads'):.1f} rad/s): the sensor under-reads, the estimate "
                    "follows")

        def heading_text(s: Mapping[str, Any]) -> Optional[str]:
            d = _g(s, "diag_heading_drift_deg")
            if not d > HEADING_DEG:
                return None
            return (f"the heading estimate drifted {d:.0f} deg over {_g(s, 'diag_yaw_turns'):.1f} yaw turns "
                    "(the gyro's z scale error; no heading reference on board)")

        def lag_text(s: Mapping[str, Any], metric_v: float) -> Optional[str]:
            lag = _g(s, "diag_rate_lag_dps")
            if not (metric_v > 0 and lag < LAG_SHARE * metric_v):
                return None
            return (f"the rate estimate lags the truth: taken one tick later its error is {lag:.2f} of "
                    f"{metric_v:.2f} deg/s, and the lag's error grows with the body's angular acceleration "
                    f"({_g(s, 'diag_ang_acc_rms_dps2'):.0f} deg/s^2 RMS)")

        def rate_offset_text(s: Mapping[str, Any], metric_v: float) -> Optional[str]:
            mean = _g(s, "diag_rate_mean_dps")
            if not (metric_v > 0 and mean * mean > OFFSET_POWER * metric_v * metric_v):
                return None
            return (f"{mean:.2f} of its {metric_v:.2f} deg/s is steady (the window's mean error): the gyro's scale "
                    f"error times a steady rate ({_g(s, 'diag_yaw_turns'):.1f} yaw turns)")

        def offset_text(s: Mapping[str, Any], metric_v: float) -> Optional[str]:
            e0 = _g(s, "diag_est_lat_start_cm")
            if not (metric_v > 0 and e0 > OFFSET_SHARE * metric_v):
                return None
            return (f"the estimate carried a {e0:.2f} cm offset into the window (the climb's), then changed by "
                    f"{_g(s, 'diag_est_lat_change_cm'):.2f} cm RMS: flow measures velocity, an offset stays")

        # --- fidelity ---
        for k, v in gg["fidelity"].items():
            if v["met"]:
                continue
            r = v["ratio"]
            found = False
            se = _g(P, k + "_sd") / math.sqrt(n) / paper[name][k] if n > 1 and paper[name][k] else _NAN
            if math.isfinite(se) and (r - hi <= se if r > hi else lo - r <= se):
                add("fidelity", k, r, "within_spread", f"the band's edge is within one standard error "
                    f"(±{se:.2f}) of the ratio at {n} seeds")
                found = True
            if k in MOVING:
                fr = (flow_range or {}).get(name, {}).get("paper")
                for cause, text in (("flow_clamp", clamp_text(P)), ("heading", heading_text(P))):
                    if text:
                        if cause == "flow_clamp" and fr:
                            text += f"; with the clamp at x2 the twin's figure is {_g(fr, k):.2f} " \
                                    f"({_g(fr, k) / paper[name][k]:.2f}x the paper's)"
                        add("fidelity", k, r, cause, text)
                        found = True
                wo = (without or {}).get(name)
                if k == "lateral_rms_cm" and r > hi and wo and _g(wo, k) / paper[name][k] <= hi:
                    add("fidelity", k, r, "gust_fit",
                        f"without the stochastic disturbances the ratio is {_g(wo, k) / paper[name][k]:.2f}: "
                        "the disturbance level fitted on hover_5cm is stronger than this flight saw "
                        "(a prediction; not refitted)")
                    found = True
                if k == "est_position_rms_cm" and r > hi:
                    t = offset_text(P, _g(P, k))
                    if t:
                        add("fidelity", k, r, "start_offset", t)
                        found = True
            if k == "altitude_rms_cm" and r < lo and "hover_5cm" in summary and name != "hover_5cm":
                ph, th = paper.get("hover_5cm", {}).get(k), _g(summary["hover_5cm"]["paper"], k)
                if ph and th > 0 and paper[name][k] / ph > 1.5 and _g(P, k) / th < 1.5:
                    add("fidelity", k, r, "hover_altitude",
                        f"the paper's figure is {paper[name][k] / ph:.1f}x its own hover_5cm figure, the twin's "
                        f"{_g(P, k) / th:.1f}x its own: what the real robot lost in altitude while moving the "
                        "plant does not have")
                    found = True
            if k == "est_attitude_rms_deg":
                fl = _g(P, "diag_mocap_att_noise_deg")
                if fl > FLOOR_SHARE * _g(P, k):
                    add("fidelity", k, r, "mocap_floor",
                        f"scored against motion capture, whose noise ({fl:.2f} deg) is most of the twin's "
                        f"{_g(P, k):.2f} deg; the paper's {paper[name][k]:g} has a source the twin lacks")
                    found = True
            if k == "est_rate_rms_dps":
                for cause, t in (("rate_offset", rate_offset_text(P, _g(P, k))), ("rate_lag", lag_text(P, _g(P, k)))):
                    if t:
                        add("fidelity", k, r, cause, t)
                        found = True
            if not found:
                add("fidelity", k, r, "unexplained", "not diagnosed by the report (docs/experiments.md)")

        # --- improvement ---
        for k, v in gg["improvement"].items():
            if v["met"]:
                continue
            r, limit = v["ratio"], v["limit"]
            found = False
            se = _ratio_se(_g(P, k), _g(P, k + "_sd"), _g(H, k), _g(H, k + "_sd"), n)
            if math.isfinite(se) and r - limit <= se:
                add("improvement", k, r, "within_spread", f"the limit {limit:g} is within one standard error "
                    f"(±{se:.2f}) of the ratio at {n} seeds")
                found = True
            if k in MOVING:
                t = clamp_text(H)
                if t:
                    fr = (flow_range or {}).get(name)
                    if fr and _g(fr.get("paper", {}), k) > 0:
                        t += (f"; with the clamp at x2 the ratio is "
                              f"{_g(fr['hoverfly'], k) / _g(fr['paper'], k):.2f}")
                    add("improvement", k, r, "flow_clamp", t)
                    found = True
                t = heading_text(H)
                if t:
                    add("improvement", k, r, "heading", t)
                    found = True
                if k in LATERAL and k != "lateral_rms_cm":
                    t = offset_text(H, _g(H, k))
                    if t:
                        add("improvement", k, r, "start_offset",
                            t + f" (paper stack: {_g(P, 'diag_est_lat_start_cm'):.2f} cm)")
                        found = True
            if k == "est_rate_rms_dps":
                t = rate_offset_text(H, _g(H, k))
                if t:
                    add("improvement", k, r, "rate_offset", t + f" (paper stack: {_g(P, 'diag_rate_mean_dps'):.2f})")
                    found = True
                t = lag_text(H, _g(H, k))
                if t:
                    add("improvement", k, r, "rate_lag",
                        t + f" (paper stack: {_g(P, 'diag_ang_acc_rms_dps2'):.0f} deg/s^2, error "
                            f"{_g(P, 'diag_rate_lag_dps'):.2f} one tick later)")
                    found = True
            if k == "est_attitude_rms_deg":
                fl = _g(H, "diag_mocap_att_noise_deg")
                if fl > FLOOR_SHARE * _g(H, k):
                    add("improvement", k, r, "mocap_floor",
                        f"both stacks are scored against motion capture's own {fl:.2f} deg noise (hoverfly "
                        f"{_g(H, k):.2f}, paper {_g(P, k):.2f} deg): half would be below the reference's noise")
                    found = True
            if k == "est_velocity_rms_cms":
                vz, vh = _g(H, "diag_est_vel_vertical_cms"), _g(H, "diag_est_vel_horizontal_cms")
                if vz * vz > VERTICAL_SHARE * (vz * vz + vh * vh):
                    add("improvement", k, r, "vertical_velocity",
                        f"{vz:.2f} cm/s of it is vertical (horizontal {vh:.2f}): the altitude filter's rate, "
                        "the same model in both stacks")
                    found = True
            if not found:
                add("improvement", k, r, "unexplained", "not diagnosed by the report (docs/experiments.md)")
        if reasons:
            out[name] = reasons
    return out


def format_reasons(reasons: Mapping[str, List[Reason]]) -> List[str]:
    """One line per missed goal: experiment, question, metric, ratio, then its causes."""
    lines: List[str] = []
    for name, rs in reasons.items():
        seen: Dict[tuple, List[Reason]] = {}
        for r in rs:
            seen.setdefault((r.question, r.metric), []).append(r)
        for (q, k), group in seen.items():
            causes = "; ".join(f"[{r.cause}] {r.text}" for r in group)
            lines.append(f"{name} {q} {k} {group[0].ratio:.2f}: {causes}")
    return lines
