"""System identification of the twin from flight logs (docs/identify.md).

    from hoverfly.identify import identify
    res = identify("rec.bin", "mocap.csv", robot="hsiao2026", config="with_mcu")
    res.estimates["lift_scale"].value, res.not_identified, res.report()

One file per quantity group: delays.py (actuator lag), lift.py (per-module lift scale), trims.py
(attitude and torque trim, gyro bias at rest and in flight), damping.py (counter-force, rotational
damping, inertia), flow.py (flow scale, axes, latency), tof.py (ToF offset, delay), vibration.py
(spectrum at the IMU); report.py (the report), writer.py (the fitted robot description),
twin.py (the proof on a perturbed twin)."""
from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional

import numpy as np

from .stats import Estimate, IdentifyError, NotIdentified

__all__ = ["identify", "Identification", "IdentifyError", "Estimate", "NotIdentified"]


@dataclasses.dataclass
class Identification:
    source: str
    mocap_source: Optional[str]
    robot: object
    estimates: Dict[str, Estimate]
    not_identified: List[NotIdentified]
    info: dict

    def value(self, name):
        e = self.estimates.get(name)
        return None if e is None else e.value

    def as_dict(self) -> dict:
        return {"log": self.source, "mocap": self.mocap_source, "info": self.info,
                "estimates": {k: e.as_dict() for k, e in self.estimates.items()},
                "not_identified": [n.as_dict() for n in self.not_identified]}

    def report(self) -> str:
        from .report import text_report

        return text_report(self)


def identify(log_path, mocap_path=None, *, robot="hsiao2026", config: str = "with_mcu",
             n_boot: int = 100, twin_vibration: bool = True) -> Identification:
    """Everything the log (and mocap) can excite, each with a 1-sigma uncertainty."""
    from ..robot import load_robot
    from . import damping, data, delays, flow, lift, tof, trims, vibration
    from .model import Geometry

    rb = load_robot(robot, config) if not hasattr(robot, "plant_params") else robot
    geo = Geometry(rb)
    fd = data.load(log_path, mocap_path, imu_lpf_hz=geo.imu_lpf_hz)
    fd.walk_rads = float(geo.plant.get("gyro_bias_walk", 0.0))
    est: Dict[str, Estimate] = {}
    nid: List[NotIdentified] = []

    def put(x):
        for e in (x if isinstance(x, list) else [x]):
            if e is None:
                continue
            (est.__setitem__(e.name, e) if isinstance(e, Estimate) else nid.append(e))

    tau_e = delays.actuator_delay(fd, geo, n_boot)
    put(tau_e)
    tau = tau_e.value if isinstance(tau_e, Estimate) else geo.dea_tau_s
    k_e, L = lift.lift_scale(fd, geo, tau, n_boot)
    put(k_e)
    put(trims.attitude_trim(fd, n_boot))
    put(trims.torque_trim(fd, n_boot))
    put(trims.rest_gyro_bias(fd))
    put(trims.flight_gyro_bias(fd, n_boot))
    if isinstance(k_e, Estimate):
        k = np.asarray(k_e.value, float)
        b_e, b = damping.translational(fd, geo, L, k, n_boot)
        put(b_e)
        put(damping.rotational(fd, geo, L, k, b if b is not None else geo.drag_n_s_per_m, n_boot))
    put(flow.flow_calibration(fd, geo, n_boot))
    put(tof.tof_ground_offset(fd, geo))
    put(tof.tof_flight(fd, geo, n_boot))
    lines = vibration.spectrum(fd)
    put(lines)
    if twin_vibration:
        ov = {}
        if isinstance(k_e, Estimate):
            ov["lift_table_n"] = np.outer(np.asarray(k_e.value, float), geo.table_n).reshape(-1).tolist()
        if isinstance(tau_e, Estimate):
            ov["dea_tau_s"] = float(tau_e.value)
        if "inertia_kgm2" in est:   # the ripple's angular part reaches the IMU as alpha x r_imu
            ov["inertia_kgm2"] = [float(x) for x in est["inertia_kgm2"].value]
        # and what the flight software needs to fly the prediction like the log (the dump's
        # calibration undoes the identified mounting, not the description's)
        if "drag_n_s_per_m" in est:
            ov["drag_n_s_per_m"] = float(est["drag_n_s_per_m"].value)
        if "flow_axes" in est:
            sx, sy, sw = (float(x) for x in est["flow_axes"].value)
            ov.update(flow_sign_x=sx, flow_sign_y=sy, flow_swap_xy=sw)
        if "flow_rad_per_count" in est:
            ov["flow_rad_per_count"] = float(est["flow_rad_per_count"].value)
        tof_e = est.get("tof_offset_m") or est.get("tof_offset_ground_m")
        if tof_e is not None:
            ov["tof_offset_m"] = float(tof_e.value)
        put(vibration.twin_gain(fd, rb, lines, ov))
    if fd.mocap is None:
        nid.append(NotIdentified("mocap_latency_s", "delays", "no motion capture"))
    else:
        est["mocap_clock_offset_s"] = Estimate(
            "mocap_clock_offset_s", fd.mocap.offset_s, fd.dt, "s",
            "cross-correlation of |gyro| and |mocap rate| (analysis.sync)", "delays",
            "t_log = t_mocap + offset: clock offset plus the capture-to-file latency (the two cannot be told "
            f"apart); refined on the attitude; sigma one tick (the cost has tick-spaced local minima); peak correlation {fd.mocap.sync_score:.3f}; marker-to-body rotation {fd.mocap.marker_rot_deg:.2f} deg applied")
    for name, why in (
        ("mass_kg", "only lift / mass is observable: the lift scales are relative to the description's mass"),
        ("acc_bias_ms2, imu_rot_rpy_rad (apart)", "a tilted IMU and an accelerometer bias give the same mean "
                                                  "specific force: identified together as the attitude trim"),
        ("gyro_scale_err, acc_scale_err", "no independent rate or acceleration reference of 1 % accuracy"),
        ("imu yaw mounting", "no calibration or log signal undoes or shows a yaw of the IMU board"),
        ("ripple_lift_frac (apart from vibration_gain)", "only the product reaches the IMU: the 2f line gives "
                                                         "vibration_gain with the description's ripple_lift_frac kept"),
        ("ge_max_gain, tether", "the flight stays above 2 cm lift-centre height and near the anchor: neither "
                                "is excited"),
    ):
        nid.append(NotIdentified(name, "not excited", why))
    info = {"ticks": fd.n, "seconds": round(fd.n * fd.dt, 3), "flying_s": round(float(fd.flying.sum() * fd.dt), 3),
            "dump_complete": fd.complete, "dump_stop": fd.stop, "robot": rb.name, "config": rb.config,
            "robot_path": str(rb.path)}
    return Identification(str(log_path), None if mocap_path is None else str(mocap_path), rb, est, nid, info)
