"""A small, self-contained robot for the simulator tests (the Python twin of
sim/tests/sim_fixture.h): plant parameters consistent with the flight software's defaults
(1.29 g, modules at (+-11, +-11) mm with a 10 deg tangential stroke-plane tilt = the default
2.7 mm yaw arm, the default lift table as the true table, drag = the default 1.5 /s), ideal-ish
sensors at datasheet rates, and a minimal MJCF (floor plane + a box on four gear spheres).
Not the paper's robot: these tests must not move when robots/hsiao2026.toml changes."""
from __future__ import annotations

import math

from hoverfly.sim import RobotSpec

G = 9.80665


def plant_params(**overrides) -> dict:
    xs, ys, sgn = [0.011, -0.011, -0.011, 0.011], [0.011, 0.011, -0.011, -0.011], [1, -1, 1, -1]
    r = math.hypot(0.011, 0.011)
    s_t = 0.0027 / r
    c_t = math.sqrt(1 - s_t * s_t)
    pos, axis = [], []
    for i in range(4):
        pos += [xs[i], ys[i], 0.004]
        axis += [-sgn[i] * s_t * ys[i] / r, sgn[i] * s_t * xs[i] / r, c_t]
    tv = [400, 500, 600, 700, 800, 900, 950, 1000]
    tn = [0.0, 0.00044129926, 0.00117679802, 0.00210842979, 0.0031871614, 0.00436395966,
          0.00509945815, 0.00588398986]
    d2r = math.pi / 180
    p = dict(
        mass_kg=0.00129, inertia_kgm2=[1.5e-7, 1.5e-7, 2.5e-7], module_pos_m=pos, module_axis=axis,
        lift_table_v=tv * 4, lift_table_n=tn * 4, dea_tau_s=0.003, flap_hz=330.0,
        drag_n_s_per_m=1.5 * 0.00129, rot_damping_nms=[2e-8] * 3, ripple_lift_frac=0.5,
        ripple_drag_frac=0.5, ge_radius_m=0.012, ge_max_gain=1.5, tether_anchor_m=[0, 0, 1.0],
        tether_k_n_per_m=0.0, tether_c_n_s_per_m=0.0, tether_weight_n=0.0, gear_height_m=0.012,
        imu_pos_m=[0.002, -0.001, 0.003], imu_internal_hz=7680.0, imu_lpf_hz=100.0, imu_out_hz=480.0,
        gyro_noise_density=2.8e-3 * d2r, acc_noise_density=60e-6 * G, gyro_bias_rads=[0.0] * 3,
        gyro_bias_flap_rads=[0.0] * 3, gyro_bias_walk=0.0, acc_bias_ms2=[0.0] * 3,
        gyro_scale_err=[0.0] * 3, acc_scale_err=[0.0] * 3, gyro_range_rads=4000 * d2r,
        acc_range_ms2=16 * G, vibration_gain=1.0, imu_lsb_gyro_rads=0.140 * d2r,
        imu_lsb_acc_ms2=0.488e-3 * G,
        tof_pos_m=[0, 0, -0.006], tof_fov_rad=24 * d2r, tof_rays=16, tof_hz=30.0,
        tof_integration_s=0.030, tof_noise_m=0.001, tof_noise_per_m=0.005, tof_dropout_prob=0.0,
        tof_min_m=0.001, tof_max_m=2.5, tof_bin_m=0.005,
        flow_pos_m=[0, 0, -0.006], flow_fps=100.0, flow_latency_s=0.004, flow_rad_per_count=2.13e-3,
        flow_max_rate_rads=7.4, flow_saturation=0.0, flow_min_height_m=0.0, flow_noise_rads=0.02,
        flow_squal_nominal=100.0,
        mocap_hz=240.0, mocap_pos_noise_m=2e-4, mocap_att_noise_rad=0.01, mocap_latency_s=0.005,
        mode=0.0, physics_hz_fast=1920.0, physics_hz_reference=26400.0, tick_hz=480.0,
        imu_noise_at_output=1.0, imu_rot_rpy_rad=[0.0] * 3, flow_sign_x=1.0, flow_sign_y=1.0,
        flow_swap_xy=0.0, tof_offset_m=0.0,
        # the stochastic disturbances off, as in sim_fixture.h: these tests bound deterministic
        # physics; test_disturbances_seeded_and_on_in_the_description turns them on
        lift_noise_frac=0.0, lift_noise_tau_s=0.0, gust_force_n=0.0, gust_tau_s=0.0,
    )
    for k, v in overrides.items():
        assert k in p, k
        p[k] = v
    return p


def mjcf(gravity: bool = True, floor: bool = True) -> str:
    g = "-9.80665" if gravity else "0"
    fl = "<geom name='floor' type='plane' size='5 5 0.1' user='1'/>" if floor else ""
    feet = "".join(
        f"<geom name='gear{i}' type='sphere' size='0.001' pos='{x} {y} -0.011' mass='0.00005' group='3'/>"
        for i, (x, y) in enumerate([(0.008, 0.008), (-0.008, 0.008), (-0.008, -0.008), (0.008, -0.008)]))
    return (f"<mujoco model='hfsim-fixture'><option gravity='0 0 {g}'/><size nuser_geom='1'/>"
            f"<worldbody>{fl}<body name='robot' pos='0 0 0.012'><freejoint/>"
            f"<geom name='frame' type='box' size='0.012 0.012 0.002' mass='0.001' group='3'/>{feet}"
            f"</body></worldbody></mujoco>")


def robot(gravity: bool = True, floor: bool = True, **overrides) -> RobotSpec:
    return RobotSpec(plant_params(**overrides), mjcf(gravity, floor), {}, name="fixture")
