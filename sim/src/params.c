/* params.c — the name table over hfsim_params_t (sim.h): every field, by its C name, with its
 * byte offset and number of doubles (2-D arrays row-major, one entry). Python fills the struct by
 * name from the robot description (python/hoverfly/robot.py: plant_params()). */
#include <stddef.h>
#include <string.h>

#include "hfsim/sim.h"

#define F(name) \
    { #name, (uint32_t)offsetof(hfsim_params_t, name), \
      (uint16_t)(sizeof(((hfsim_params_t *)0)->name) / sizeof(double)) }

static const hfsim_field_t fields[] = {
    F(mass_kg),
    F(inertia_kgm2),
    F(module_pos_m),
    F(module_axis),
    F(lift_table_v),
    F(lift_table_n),
    F(dea_tau_s),
    F(flap_hz),
    F(drag_n_s_per_m),
    F(rot_damping_nms),
    F(ripple_lift_frac),
    F(ripple_drag_frac),
    F(ge_radius_m),
    F(ge_max_gain),
    F(tether_anchor_m),
    F(tether_k_n_per_m),
    F(tether_c_n_s_per_m),
    F(tether_weight_n),
    F(gear_height_m),

    F(imu_pos_m),
    F(imu_internal_hz),
    F(imu_lpf_hz),
    F(imu_out_hz),
    F(gyro_noise_density),
    F(acc_noise_density),
    F(gyro_bias_rads),
    F(gyro_bias_flap_rads),
    F(gyro_bias_walk),
    F(acc_bias_ms2),
    F(gyro_scale_err),
    F(acc_scale_err),
    F(gyro_range_rads),
    F(acc_range_ms2),
    F(vibration_gain),
    F(imu_lsb_gyro_rads),
    F(imu_lsb_acc_ms2),

    F(tof_pos_m),
    F(tof_fov_rad),
    F(tof_rays),
    F(tof_hz),
    F(tof_integration_s),
    F(tof_noise_m),
    F(tof_noise_per_m),
    F(tof_dropout_prob),
    F(tof_min_m),
    F(tof_max_m),
    F(tof_bin_m),

    F(flow_pos_m),
    F(flow_fps),
    F(flow_latency_s),
    F(flow_rad_per_count),
    F(flow_max_rate_rads),
    F(flow_saturation),
    F(flow_min_height_m),
    F(flow_noise_rads),
    F(flow_squal_nominal),

    F(mocap_hz),
    F(mocap_pos_noise_m),
    F(mocap_att_noise_rad),
    F(mocap_latency_s),

    F(mode),
    F(physics_hz_fast),
    F(physics_hz_reference),
    F(tick_hz),

    F(imu_noise_at_output),
    F(imu_rot_rpy_rad),
    F(flow_sign_x),
    F(flow_sign_y),
    F(flow_swap_xy),
    F(tof_offset_m),
    F(lift_noise_frac),
    F(lift_noise_tau_s),
    F(gust_force_n),
    F(gust_tau_s),
};

const hfsim_field_t *hfsim_param_fields(size_t *count) {
    if (count) *count = sizeof(fields) / sizeof(fields[0]);
    return fields;
}

const hfsim_field_t *hfsim_param_find(const char *name) {
    if (!name) return NULL;
    for (size_t i = 0; i < sizeof(fields) / sizeof(fields[0]); ++i)
        if (strcmp(fields[i].name, name) == 0) return &fields[i];
    return NULL;
}
