"""The fitted robot description: the input description with the identified values put in place
(each with `<key>_source = "identified from LOG: ..."`), validated by load_robot, written atomically.

What goes where (the description keeps the truth in [modules]/[aero]/[sensors] and the lab's
belief in [calibration]; a fitted twin holds the identified value in both):
  lift_scale           -> modules.lift_mismatch_frac (k - 1)
  actuator_delay_s     -> modules.dea_tau_s
  drag_n_s_per_m       -> aero.counter_force_ref_b_n_s_per_m (rescaled so the derived b is the fit)
  gyro_bias_rest_rads  -> sensors.imu.gyro_bias_rads; flight - rest over the hover drive fraction ->
                          sensors.imu.gyro_bias_flap_rads (axes identified); calibration.gyro_bias_residual_rads = 0
  attitude_trim_rad    -> calibration.trim_roll_rad / trim_pitch_rad
  torque_trim_nm       -> calibration.torque_trim_nm
  flow_rad_per_count   -> sensors.flow.rad_per_count and calibration.flow_rad_per_count
  flow_axes            -> sensors.flow.sign_x/sign_y/swap_xy and calibration.flow_sign_x/...
  flow_latency_s       -> sensors.flow.latency_s (minus half a tick: the stamp's mean wait)
  tof_offset_m (or the ground value) -> sensors.tof.range_offset_m and calibration.tof_offset_m
  vibration_gain       -> sensors.imu.vibration_gain; ripple_drag_scale -> modules.ripple_drag_frac
  inertia_kgm2         -> identified.inertia_kgm2 (replaces the components' diagonal)
  rot_damping_nms (yaw)-> identified.rot_damping_extra_nms (the total minus the counter-force's share)
The spectrum's lines are reported, not written (no field for them)."""
from __future__ import annotations

import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from .model import G0


class WriteError(ValueError):
    pass


def _val(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return repr(float(v))


def _edit(lines, table: str, key: str, value, source: str, integer=False):
    cur = None
    hit_v = hit_s = None
    for i, ln in enumerate(lines):
        m = re.match(r"^\s*\[([^\[\]]+)\]\s*$", ln)
        if m:
            cur = m.group(1).strip()
            continue
        if re.match(r"^\s*\[\[", ln):
            cur = None
            continue
        if cur != table:
            continue
        if re.match(rf"^\s*{re.escape(key)}\s*=", ln):
            hit_v = i
        elif re.match(rf"^\s*{re.escape(key)}_source\s*=", ln):
            hit_s = i
    if hit_v is None or hit_s is None:
        raise WriteError(f"[{table}] {key}: not in the description (cannot place the identified value)")
    lines[hit_v] = f"{key} = {str(int(value)) if integer else _val(value)}"
    lines[hit_s] = f"{key}_source = {json.dumps(source)}"


def _set_or_add(lines, table: str, key: str, value, source: str):
    """_edit, or add the key (and the table at the end) when the description has none."""
    try:
        _edit(lines, table, key, value, source)
        return
    except WriteError:
        pass
    head = next((i for i, ln in enumerate(lines) if re.match(rf"^\s*\[{re.escape(table)}\]\s*$", ln)), None)
    new = [f"{key} = {_val(value)}", f"{key}_source = {json.dumps(source)}"]
    if head is None:
        lines += ["", "# " + "-" * 96, "# Identified from a flight log (hoverfly identify): values the description otherwise derives",
                  "# " + "-" * 96, f"[{table}]"] + new
    else:
        lines[head + 1:head + 1] = new


def fitted_lines(res, log_name: str):
    rb = res.robot
    text = Path(rb.path).read_text()
    lines = text.splitlines()
    est = res.estimates
    written = []

    def src(e, extra=""):
        s = np.atleast_1d(np.asarray(e.sigma, float))
        return (f"measurement: identified from {log_name}: {e.method}; 1-sigma {', '.join(f'{x:.3g}' if np.isfinite(x) else 'n/a' for x in s)} {e.unit}"
                + (f"; {extra}" if extra else "") + " (hoverfly identify)")

    def put(table, key, value, e, extra="", integer=False):
        _edit(lines, table, key, value, src(e, extra), integer)
        written.append(f"{table}.{key}")

    if "lift_scale" in est:
        k = np.asarray(est["lift_scale"].value, float)
        put("modules", "lift_mismatch_frac", np.clip(k - 1.0, -0.3, 0.3), est["lift_scale"],
            "the true table = modules.lift_table_n x (1 + this)")
    if "actuator_delay_s" in est:
        put("modules", "dea_tau_s", est["actuator_delay_s"].value, est["actuator_delay_s"])
    if "drag_n_s_per_m" in est:
        a = rb.data["aero"]
        b_desc = float(rb.plant_params()["drag_n_s_per_m"])
        put("aero", "counter_force_ref_b_n_s_per_m", a["counter_force_ref_b_n_s_per_m"] * est["drag_n_s_per_m"].value / b_desc,
            est["drag_n_s_per_m"], f"rescaled so the derived counter-force b = {est['drag_n_s_per_m'].value:.4g} N s/m")
    rest = est.get("gyro_bias_rest_rads")
    if rest is not None:
        put("sensors.imu", "gyro_bias_rads", rest.value, rest)
        fl = est.get("gyro_bias_flight_rads")
        if fl is not None:
            tn = np.outer(1.0 + np.asarray(rb.data["modules"]["lift_mismatch_frac"]), rb.nominal_lift_table()[1])
            if "lift_scale" in est:
                tn = np.outer(np.asarray(est["lift_scale"].value, float), rb.nominal_lift_table()[1])
            frac = min(1.0, (rb.mass_kg * G0 + float(rb.plant_params()["tether_weight_n"])) / tn[:, -1].sum())
            old = np.asarray(rb.data["sensors"]["imu"]["gyro_bias_flap_rads"], float)
            fv = np.asarray(fl.value, float)
            flap = np.where(np.isfinite(fv), (fv - np.asarray(rest.value, float)) / frac, old)
            put("sensors.imu", "gyro_bias_flap_rads", flap, fl,
                f"(flight bias - rest bias) / drive fraction {frac:.3f}" +
                ("; yaw kept from the description (not identified)" if not np.all(np.isfinite(fv)) else ""))
            put("calibration", "gyro_bias_residual_rads", [0.0, 0.0, 0.0], fl,
                "0: the flight software's bias is then the identified flight bias")
    if "attitude_trim_rad" in est:
        e = est["attitude_trim_rad"]
        put("calibration", "trim_roll_rad", float(np.asarray(e.value)[0]), e)
        put("calibration", "trim_pitch_rad", float(np.asarray(e.value)[1]), e)
    if "torque_trim_nm" in est:
        put("calibration", "torque_trim_nm", est["torque_trim_nm"].value, est["torque_trim_nm"])
    if "flow_rad_per_count" in est:
        e = est["flow_rad_per_count"]
        put("sensors.flow", "rad_per_count", e.value, e)
        put("calibration", "flow_rad_per_count", e.value, e)
    if "flow_axes" in est:
        e = est["flow_axes"]
        sx, sy, sw = (float(x) for x in e.value)
        put("sensors.flow", "sign_x", sx, e)
        put("sensors.flow", "sign_y", sy, e)
        put("sensors.flow", "swap_xy", int(sw), e, integer=True)
        put("calibration", "flow_sign_x", sx, e)
        put("calibration", "flow_sign_y", sy, e)
        put("calibration", "flow_swap_xy", int(sw), e, integer=True)
    if "flow_latency_s" in est:
        e = est["flow_latency_s"]
        tick = 1.0 / float(rb.plant_params()["tick_hz"])
        put("sensors.flow", "latency_s", max(0.0, e.value - 0.5 * tick), e,
            f"the fitted {e.value * 1e3:.2f} ms to the report stamp minus half a tick (the stamp's mean wait)")
    if "vibration_gain" in est:
        put("sensors.imu", "vibration_gain", est["vibration_gain"].value, est["vibration_gain"])
    if "ripple_drag_scale" in est:
        e = est["ripple_drag_scale"]
        put("modules", "ripple_drag_frac", float(np.clip(rb.data["modules"]["ripple_drag_frac"] * e.value, 0.0, 3.0)), e,
            "the description's value times the fitted scale")
    if "inertia_kgm2" in est:
        e = est["inertia_kgm2"]
        _set_or_add(lines, "identified", "inertia_kgm2", [float(x) for x in e.value], src(e))
        written.append("identified.inertia_kgm2")
    if "rot_damping_nms" in est:
        e = est["rot_damping_nms"]
        D = np.asarray(e.value, float)
        if np.isfinite(D[2]):
            from .model import Geometry, drag_wrench

            geo = Geometry(rb)
            b = float(est["drag_n_s_per_m"].value) if "drag_n_s_per_m" in est else geo.drag_n_s_per_m
            _, t1 = drag_wrench(geo, np.full((1, 4), geo.hover_lift_n), np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
            extra = max(0.0, float(D[2] + b * t1[0, 2]))
            _set_or_add(lines, "identified", "rot_damping_extra_nms", [0.0, 0.0, extra],
                        src(e, f"yaw: the fitted total {D[2]:.4g} N m s minus the counter-force's "
                               f"{-b * t1[0, 2]:.4g}; roll/pitch 0 (not identified: the counter-force's b h^2 alone)"))
            written.append("identified.rot_damping_extra_nms")
    tof = est.get("tof_offset_m") or est.get("tof_offset_ground_m")
    if tof is not None:
        v = float(np.clip(tof.value, -0.05, 0.05))
        put("sensors.tof", "range_offset_m", v, tof)
        put("calibration", "tof_offset_m", v, tof)
    return "\n".join(lines) + "\n", written


def write_fitted(res, out_path, log_name: str = None) -> list:
    """Write the fitted description; returns the dotted keys written. Raises WriteError / RobotError."""
    from ..robot import load_robot

    out = Path(out_path)
    if not out.parent.resolve().is_dir():
        raise WriteError(f"{out}: no directory {out.parent}")
    text, written = fitted_lines(res, log_name or Path(res.source).name)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".toml", dir=str(out.parent.resolve()))
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        load_robot(tmp, res.robot.config)   # a normal description, or nothing is written
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return written
