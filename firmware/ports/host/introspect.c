/* introspect.c — name/offset/type tables over the flight software's structs (host builds only).
 *
 * Every table is written once, as an X-macro list of (kind, member path) in declaration order,
 * and expanded three times:
 *   1. the hf_field_t table itself (offsetof / sizeof-derived counts);
 *   2. one _Static_assert per entry that the declared kind matches the member's C type;
 *   3. one _Static_assert per struct over a fold of the whole list in declaration order: each
 *      member must start at most its own alignment minus one byte after the end of the previous
 *      one, and the struct must end less than its alignment after the last one. A member added
 *      to a header but not here (other than a small one hidden in padding) breaks the build.
 *      Members deliberately left out (hf_flight_t's params and every sub-struct's copy of its
 *      params, p) are listed as SKIP so the fold still sees them.
 * firmware/tests/test_introspect.c checks the rest at run time, byte-exactly (padding included).
 *
 * Kinds: F float, FA float[n], FA2 float[n][m] (one entry, row-major), V3 hf_vec3_t (count 3),
 * V3A hf_vec3_t[n] (count 3n), Q hf_quat_t (count 4: w, x, y, z), U32, U32A uint32_t[n], I16,
 * U8, B bool, E an enum stored as its enum type (unsigned code of the enum's size), SKIP.
 */
#include "hoverfly/introspect.h"

#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "hoverfly/flight.h"

/* ---- layout assumptions the kinds rely on ------------------------------------------------- */

_Static_assert(sizeof(float) == 4, "float must be IEEE 754 binary32");
_Static_assert(sizeof(bool) == 1, "bool is read and written as one byte");
_Static_assert(sizeof(hf_vec3_t) == 3 * sizeof(float) && offsetof(hf_vec3_t, x) == 0 &&
                   offsetof(hf_vec3_t, y) == 4 && offsetof(hf_vec3_t, z) == 8,
               "hf_vec3_t is exposed as float[3] {x, y, z}");
_Static_assert(sizeof(hf_quat_t) == 4 * sizeof(float) && offsetof(hf_quat_t, w) == 0 &&
                   offsetof(hf_quat_t, x) == 4 && offsetof(hf_quat_t, y) == 8 &&
                   offsetof(hf_quat_t, z) == 12,
               "hf_quat_t is exposed as float[4] {w, x, y, z}");
/* Enums stored in structs as their enum type: 4 bytes on every target we build for (no
 * -fshort-enums). The E kind adapts to 1 or 2 bytes anyway. */
_Static_assert(sizeof(hf_mode_t) == 4, "hf_mode_t size");
_Static_assert(sizeof(hf_tof_status_t) == 4, "hf_tof_status_t size");
_Static_assert(sizeof(hf_flow_status_t) == 4, "hf_flow_status_t size");

/* ---- per-kind properties ------------------------------------------------------------------ */

#define HF_M(T, m) (((T *)0)->m)

#define HF_TYPE_F(T, m) HF_T_F32
#define HF_TYPE_FA(T, m) HF_T_F32
#define HF_TYPE_FA2(T, m) HF_T_F32
#define HF_TYPE_V3(T, m) HF_T_F32
#define HF_TYPE_V3A(T, m) HF_T_F32
#define HF_TYPE_Q(T, m) HF_T_F32
#define HF_TYPE_U32(T, m) HF_T_U32
#define HF_TYPE_U32A(T, m) HF_T_U32
#define HF_TYPE_I16(T, m) HF_T_I16
#define HF_TYPE_U16(T, m) HF_T_U16
#define HF_TYPE_U8(T, m) HF_T_U8
#define HF_TYPE_B(T, m) HF_T_BOOL
#define HF_TYPE_E(T, m)                                                                            \
    (sizeof(HF_M(T, m)) == 4 ? HF_T_U32 : sizeof(HF_M(T, m)) == 2 ? HF_T_U16 : HF_T_U8)

#define HF_ELEM_F(T, m) (sizeof(float))
#define HF_ELEM_FA(T, m) (sizeof(float))
#define HF_ELEM_FA2(T, m) (sizeof(float))
#define HF_ELEM_V3(T, m) (sizeof(float))
#define HF_ELEM_V3A(T, m) (sizeof(float))
#define HF_ELEM_Q(T, m) (sizeof(float))
#define HF_ELEM_U32(T, m) (sizeof(uint32_t))
#define HF_ELEM_U32A(T, m) (sizeof(uint32_t))
#define HF_ELEM_I16(T, m) (sizeof(int16_t))
#define HF_ELEM_U16(T, m) (sizeof(uint16_t))
#define HF_ELEM_U8(T, m) (sizeof(uint8_t))
#define HF_ELEM_B(T, m) (sizeof(bool))
#define HF_ELEM_E(T, m) (sizeof(HF_M(T, m)))
#define HF_ELEM_SKIP(T, m) ((size_t)1)

#define HF_IS(x, type) _Generic((x), type: 1, default: 0)
#define HF_CHECK_F(T, m) HF_IS(HF_M(T, m), float)
#define HF_CHECK_FA(T, m) (HF_IS(HF_M(T, m)[0], float) && sizeof(HF_M(T, m)) > sizeof(float))
#define HF_CHECK_FA2(T, m) HF_IS(HF_M(T, m)[0][0], float)
#define HF_CHECK_V3(T, m) HF_IS(HF_M(T, m), hf_vec3_t)
#define HF_CHECK_V3A(T, m) HF_IS(HF_M(T, m)[0], hf_vec3_t)
#define HF_CHECK_Q(T, m) HF_IS(HF_M(T, m), hf_quat_t)
#define HF_CHECK_U32(T, m) HF_IS(HF_M(T, m), uint32_t)
#define HF_CHECK_U32A(T, m) HF_IS(HF_M(T, m)[0], uint32_t)
#define HF_CHECK_I16(T, m) HF_IS(HF_M(T, m), int16_t)
#define HF_CHECK_U16(T, m) HF_IS(HF_M(T, m), uint16_t)
#define HF_CHECK_U8(T, m) HF_IS(HF_M(T, m), uint8_t)
#define HF_CHECK_B(T, m) HF_IS(HF_M(T, m), bool)
#define HF_CHECK_E(T, m)                                                                           \
    (_Generic((HF_M(T, m)), float: 0, bool: 0, default: 1) &&                                      \
     (sizeof(HF_M(T, m)) == 1 || sizeof(HF_M(T, m)) == 2 || sizeof(HF_M(T, m)) == 4))
#define HF_CHECK_SKIP(T, m) 1

/* ---- the three expansions ----------------------------------------------------------------- */

#define HF_ENTRY_ONE(T, k, m)                                                                      \
    {#m, (uint32_t)offsetof(T, m), (uint16_t)(sizeof(HF_M(T, m)) / HF_ELEM_##k(T, m)),             \
     (uint8_t)(HF_TYPE_##k(T, m))},
#define HF_ENTRY_F HF_ENTRY_ONE
#define HF_ENTRY_FA HF_ENTRY_ONE
#define HF_ENTRY_FA2 HF_ENTRY_ONE
#define HF_ENTRY_V3 HF_ENTRY_ONE
#define HF_ENTRY_V3A HF_ENTRY_ONE
#define HF_ENTRY_Q HF_ENTRY_ONE
#define HF_ENTRY_U32 HF_ENTRY_ONE
#define HF_ENTRY_U32A HF_ENTRY_ONE
#define HF_ENTRY_I16 HF_ENTRY_ONE
#define HF_ENTRY_U16 HF_ENTRY_ONE
#define HF_ENTRY_U8 HF_ENTRY_ONE
#define HF_ENTRY_B HF_ENTRY_ONE
#define HF_ENTRY_E HF_ENTRY_ONE
#define HF_ENTRY_SKIP(T, k, m)

#define HF_ENTRY(T, k, m) HF_ENTRY_##k(T, k, m)
#define HF_TYPECHECK(T, k, m)                                                                      \
    _Static_assert(HF_CHECK_##k(T, m) && sizeof(HF_M(T, m)) / HF_ELEM_##k(T, m) <= UINT16_MAX,     \
                   #T "." #m ": the table's kind " #k " does not match the member's type");

/* Layout fold. state = end of the previous member, plus HF_BAD once any member started too far
 * from it (or before it). With prefix "(((size_t)0 - (" per member and this suffix, the list
 * expands to a linear expression: ((0 - state + off >= align) * HF_BAD + off + size). */
#define HF_BAD ((size_t)1 << 30)
#define HF_FOLD_OPEN(T, k, m) (((size_t)0 - (
#define HF_FOLD_CLOSE(T, k, m)                                                                     \
    ) + offsetof(T, m) >= __alignof__(HF_M(T, m))) * HF_BAD + offsetof(T, m) + sizeof(HF_M(T, m)))
#define HF_LAYOUT_END(T, LIST) (LIST(T, HF_FOLD_OPEN)(size_t)0 LIST(T, HF_FOLD_CLOSE))
#define HF_CHECK_LAYOUT(T, LIST)                                                                   \
    _Static_assert((size_t)0 - HF_LAYOUT_END(T, LIST) + sizeof(T) < __alignof__(T),                \
                   "the field list of " #T " does not cover the struct: a member was added, "      \
                   "removed or reordered in the header; update introspect.c");

#define HF_TABLE(T, LIST, name)                                                                    \
    LIST(T, HF_TYPECHECK)                                                                          \
    HF_CHECK_LAYOUT(T, LIST)                                                                       \
    static const hf_field_t name[] = {LIST(T, HF_ENTRY)};

/* ---- hf_flight_params_t ------------------------------------------------------------------- */

#define HF_PARAMS_LIST(T, X)                                                                       \
    X(T, F, stack)                                                                                 \
    X(T, F, attitude.kp) X(T, F, attitude.ki) X(T, F, attitude.kp_startup)                         \
    X(T, F, attitude.startup_s) X(T, F, attitude.bias_limit_rads)                                  \
    X(T, F, attitude.acc_gate_g_frac) X(T, F, attitude.acc_gate_thrust_frac)                       \
    X(T, F, attitude.acc_lpf_hz) X(T, F, attitude.max_dt_s) X(T, F, attitude.acc_world_lpf_hz)     \
    X(T, F, attitude.rest_lpf_hz) X(T, F, attitude.rest_gyro_rads) X(T, F, attitude.rest_acc_ms2)  \
    X(T, F, attitude.rest_min_s) X(T, F, attitude.rest_bias_hz)                                    \
    X(T, FA, tof.lever_m) X(T, F, tof.fov_rad) X(T, F, tof.tilt_model)                             \
    X(T, F, tof.min_range_m) X(T, F, tof.max_range_m) X(T, F, tof.max_tilt_rad)                    \
    X(T, F, tof.min_reliability) X(T, F, tof.noise_m) X(T, F, tof.noise_per_m)                     \
    X(T, F, altitude.accel_noise_ms2) X(T, F, altitude.gate_sigma)                                 \
    X(T, F, altitude.step_confirm) X(T, F, altitude.step_tolerance_m)                              \
    X(T, F, altitude.stale_s) X(T, F, altitude.use_lag) X(T, F, altitude.p0_z_m2)                  \
    X(T, F, altitude.p0_v_m2s2)                                                                    \
    X(T, FA, flow.lever_m) X(T, F, flow.latency_s) X(T, F, flow.min_squal)                         \
    X(T, F, flow.max_rate_rads) X(T, F, flow.min_height_m) X(T, F, flow.max_height_m)              \
    X(T, F, flow.max_tilt_rad) X(T, F, flow.max_window_s) X(T, F, flow.noise_rads)                 \
    X(T, F, flow.use_lever_arm) X(T, F, flow.use_window) X(T, F, flow.sat_frac)                    \
    X(T, F, lateral.accel_noise_ms2) X(T, F, lateral.drag_per_s) X(T, F, lateral.gate_sigma)       \
    X(T, F, lateral.stale_s) X(T, F, lateral.p0_v_m2s2) X(T, F, lateral.gate_reset_after)          \
    X(T, F, lateral.bias_noise_ms2) X(T, F, lateral.p0_bias_ms2) X(T, F, lateral.max_bias_ms2) X(T, F, lateral.cov_lazy)     \
    X(T, F, lateral.release_thrust_frac)                                                           \
    X(T, F, commander.takeoff_height_m) X(T, F, commander.takeoff_s)                               \
    X(T, F, commander.lateral_engage_m) X(T, F, commander.liftoff_m)                               \
    X(T, F, commander.takeoff_abort_s) X(T, F, commander.takeoff_tolerance_m)                      \
    X(T, F, commander.land_speed_ms) X(T, F, commander.land_detect_m)                              \
    X(T, F, commander.land_detect_speed_ms) X(T, F, commander.land_detect_s)                       \
    X(T, F, commander.goto_speed_ms) X(T, F, commander.ramp_s) X(T, F, commander.max_rate_ms)      \
    X(T, F, commander.max_yaw_rate_rads) X(T, F, commander.link_hold_s)                            \
    X(T, F, commander.link_land_s) X(T, F, commander.min_height_m)                                 \
    X(T, F, commander.max_height_m)                                                                \
    X(T, F, position.mass_kg) X(T, F, position.kp_xy) X(T, F, position.kd_xy)                      \
    X(T, F, position.ki_xy) X(T, F, position.i_limit_xy_ms2) X(T, F, position.kp_z)                \
    X(T, F, position.kd_z) X(T, F, position.ki_z) X(T, F, position.i_limit_z_ms2)                  \
    X(T, F, position.max_tilt_rad) X(T, F, position.max_accel_xy_ms2)                              \
    X(T, F, position.max_accel_z_ms2) X(T, F, position.drag_per_s)                                 \
    X(T, F, position.max_thrust_n)                                                                 \
    X(T, FA, attitude_control.inertia_kgm2) X(T, F, attitude_control.k_att_rp)                     \
    X(T, F, attitude_control.k_rate_rp) X(T, F, attitude_control.k_att_yaw)                        \
    X(T, F, attitude_control.k_rate_yaw) X(T, FA, attitude_control.damping_nms)                    \
    X(T, F, attitude_control.max_torque_rp_nm) X(T, F, attitude_control.max_yaw_torque_nm)         \
    X(T, FA, allocate.module_x_m) X(T, FA, allocate.module_y_m) X(T, FA, allocate.yaw_arm_m)       \
    X(T, F, allocate.min_lift_n) X(T, F, allocate.max_lift_n)                                      \
    X(T, F, drive.flap_hz) X(T, F, drive.max_peak_v) X(T, F, drive.slew_v_per_s)                   \
    X(T, F, safety.max_tilt_rad) X(T, F, safety.max_dt_s) X(T, F, safety.thrust_min_airborne)      \
    X(T, FA, cal.gyro_bias_rads) X(T, F, cal.trim_roll_rad) X(T, F, cal.trim_pitch_rad)            \
    X(T, FA2, cal.lift_table_v) X(T, FA2, cal.lift_table_n) X(T, FA, cal.torque_trim_nm)           \
    X(T, F, cal.flow_rad_per_count) X(T, F, cal.flow_sign_x) X(T, F, cal.flow_sign_y)              \
    X(T, F, cal.flow_swap_xy) X(T, F, cal.tof_offset_m) X(T, F, nav_source) X(T, F, outer_ticks)

/* The parameters are all float32: the table must account for every byte. */
#define HF_SIZE_SUM(T, k, m) +sizeof(HF_M(T, m))
_Static_assert(0 HF_PARAMS_LIST(hf_flight_params_t, HF_SIZE_SUM) == sizeof(hf_flight_params_t),
               "hf_flight_params_t has a member the parameter table does not list");

HF_TABLE(hf_flight_params_t, HF_PARAMS_LIST, k_params)

/* ---- hf_input_t, hf_command_t, hf_output_t ------------------------------------------------ */

#define HF_INPUT_LIST(T, X)                                                                        \
    X(T, U32, t_us)                                                                                \
    X(T, B, imu_new) X(T, U32, imu_t_us) X(T, FA, gyro_rads) X(T, FA, acc_ms2)                     \
    X(T, B, tof_new) X(T, U32, tof_t_us) X(T, F, tof_distance_m) X(T, U8, tof_reliability)         \
    X(T, B, flow_new) X(T, U32, flow_t_us) X(T, I16, flow_dx) X(T, I16, flow_dy)                   \
    X(T, U8, flow_squal)                                                                           \
    X(T, B, ext_new) X(T, U32, ext_t_us) X(T, FA, ext_pos_m) X(T, FA, ext_quat)
HF_TABLE(hf_input_t, HF_INPUT_LIST, k_input)

#define HF_COMMAND_LIST(T, X)                                                                      \
    X(T, B, fresh) X(T, U8, request) X(T, FA, target_m) X(T, F, target_yaw_rad)                    \
    X(T, U8, traj_kind) X(T, FA, traj_a_m) X(T, FA, traj_b_m) X(T, F, traj_period_s)               \
    X(T, F, traj_transition_s) X(T, F, traj_yaw_per_rev) X(T, FA, rate)
HF_TABLE(hf_command_t, HF_COMMAND_LIST, k_command)
/* the same fields of an hf_command_t member m of another struct ("m.field") */
#define HF_COMMAND_IN(T, X, m)                                                                     \
    X(T, B, m.fresh) X(T, U8, m.request) X(T, FA, m.target_m) X(T, F, m.target_yaw_rad)            \
    X(T, U8, m.traj_kind) X(T, FA, m.traj_a_m) X(T, FA, m.traj_b_m) X(T, F, m.traj_period_s)       \
    X(T, F, m.traj_transition_s) X(T, F, m.traj_yaw_per_rev) X(T, FA, m.rate)

#define HF_OUTPUT_LIST(T, X)                                                                       \
    X(T, FA, amplitude_v) X(T, FA, offset_v) X(T, F, phase_rad) X(T, FA, lift_n)                   \
    X(T, U8, mode) X(T, U8, fault) X(T, B, drive_enabled)
HF_TABLE(hf_output_t, HF_OUTPUT_LIST, k_output)

/* ---- hf_flight_t -------------------------------------------------------------------------- */

#define HF_STATE_LIST(T, X)                                                                        \
    /* attitude */                                                                                 \
    X(T, SKIP, att.p) X(T, Q, att.q) X(T, V3, att.rate_rads) X(T, V3, att.bias_int_rads)           \
    X(T, V3, att.bias_prior_rads) X(T, V3, att.acc_filt_ms2) X(T, V3, att.error)                   \
    X(T, F, att.acc_weight) X(T, F, att.time_s) X(T, U32, att.last_t_us)                           \
    X(T, U32, att.rejected_samples) X(T, B, att.initialized) X(T, B, att.has_last_t)               \
    X(T, B, att.at_rest) X(T, V3, att.acc_world_ms2) X(T, V3, att.gyro_lp_rads)                    \
    X(T, V3, att.acc_lp_ms2) X(T, V3, att.bias_rest_rads) X(T, F, att.rest_s)                      \
    /* altitude */                                                                                 \
    X(T, SKIP, alt.p) X(T, F, alt.z_m) X(T, F, alt.zdot_ms) X(T, FA2, alt.P)                       \
    X(T, F, alt.last_innovation_m) X(T, F, alt.last_accel_ms2) X(T, F, alt.step_sum_m)             \
    X(T, F, alt.step_min_m) X(T, F, alt.step_max_m) X(T, F, alt.since_update_s)                    \
    X(T, U32, alt.accepted) X(T, U32, alt.rejected) X(T, U32, alt.surface_steps)                   \
    X(T, U32, alt.step_count) X(T, U8, alt.last_status) X(T, B, alt.valid)                          \
    X(T, F, tof_meas.z_m) X(T, F, tof_meas.sigma_m) X(T, U8, tof_meas.status)                       \
    X(T, SKIP, tof_meas.reserved)                                                                  \
    /* lateral */                                                                                  \
    X(T, SKIP, lat.p) X(T, FA, lat.v_ms) X(T, FA, lat.pos_m) X(T, FA2, lat.P)                      \
    X(T, FA, lat.last_innovation_ms) X(T, F, lat.since_update_s) X(T, U32, lat.accepted)           \
    X(T, U32, lat.rejected) X(T, U8, lat.last_status) X(T, B, lat.valid)                            \
    X(T, U32, lat.gate_run) X(T, U32, lat.gate_resets) X(T, FA, lat.bias_ms2)                      \
    X(T, FA2, lat.Pvb) X(T, FA2, lat.Pbb) X(T, FA, lat.heading_cs) X(T, F, lat.cov_dt_s) X(T, F, lat.cov_q2)                                 \
    X(T, FA, flow_meas.v_body_ms) X(T, F, flow_meas.sigma_ms) X(T, FA, flow_meas.rate_rads)        \
    X(T, FA, flow_meas.derot_rads) X(T, U8, flow_meas.status) X(T, U8, flow_meas.bound_axes)        \
    /* commander */                                                                                \
    X(T, SKIP, cmd.p) X(T, U8, cmd.mode) X(T, U8, cmd.activity) X(T, FA, cmd.sp.pos_m)              \
    X(T, FA, cmd.sp.vel_ms) X(T, FA, cmd.sp.acc_ms2) X(T, F, cmd.sp.yaw_rad)                       \
    X(T, F, cmd.sp.yaw_rate_rads) HF_COMMAND_IN(T, X, cmd.traj)                                    \
    X(T, F, cmd.t_activity_s) X(T, F, cmd.traj_phase) X(T, FA, cmd.start_m)                        \
    X(T, F, cmd.start_yaw_rad) X(T, F, cmd.goto_dur_s) X(T, F, cmd.goto_dyaw_rad) X(T, F, cmd.ground_z_m) X(T, F, cmd.since_fresh_s)                  \
    X(T, U32, cmd.now_us) X(T, U32, cmd.activity_start_us) X(T, U32, cmd.last_fresh_us)           \
    X(T, B, cmd.has_time)                                                                          \
    X(T, F, cmd.land_timer_s) X(T, FA, cmd.operator_rate) X(T, B, cmd.deferred) X(T, U32, cmd.op_t_us) X(T, FA, cmd.op_pending) X(T, B, cmd.lateral_engaged)             \
    X(T, B, cmd.link_hold) X(T, B, cmd.airborne) X(T, U32, cmd.takeoff_aborts)                     \
    /* controllers, allocation, drive */                                                           \
    X(T, SKIP, pos_ctl.p) X(T, FA, pos_ctl.integral) X(T, FA, pos_ctl.acc_des_ms2)                 \
    X(T, F, pos_ctl.thrust_n) X(T, Q, pos_ctl.q_des) X(T, B, pos_ctl.saturated)                    \
    X(T, F, pos_ctl.sin_max_tilt) X(T, F, pos_ctl.cos_max_tilt) X(T, F, pos_ctl.yaw_sp_rad)        \
    X(T, F, pos_ctl.sin_half_yaw) X(T, F, pos_ctl.cos_half_yaw) X(T, V3, pos_ctl.f_des)                                    \
    X(T, SKIP, att_ctl.p) X(T, V3, att_ctl.error_rad) X(T, V3, att_ctl.torque_nm)                  \
    X(T, SKIP, alloc.p) X(T, FA2, alloc.Minv) X(T, FA, alloc.lift_n) X(T, FA, alloc.achieved)      \
    X(T, U8, alloc.saturation) X(T, B, alloc.ok)                                                   \
    X(T, SKIP, drive.p) X(T, FA, drive.amplitude_v) X(T, FA, drive.offset_v)                       \
    X(T, F, drive.phase_rad) X(T, U8, drive.rising)                                                \
    /* flight */                                                                                   \
    X(T, FA, nav.pos_m) X(T, FA, nav.vel_ms) X(T, F, nav.yaw_rad)                                  \
    X(T, Q, q_thrust) X(T, Q, q_trim) X(T, F, tof_trig.cos_max_tilt)                               \
    X(T, F, tof_trig.sin_half_fov) X(T, F, tof_trig.cos_half_fov) X(T, F, flow_trig.cos_max_tilt)  \
    X(T, F, cos_max_tilt) X(T, F, thrust_cmd_n) X(T, F, time_s)                                    \
    X(T, F, dt_s) X(T, U32, last_t_us) X(T, U32, last_flow_t_us) X(T, U32, ticks)                  \
    X(T, U32, nonfinite_inputs) X(T, U8, fault) X(T, B, has_last_t) X(T, B, has_last_flow) \
    X(T, U8, flow_stage) X(T, U8, flow_wait) X(T, U8, pending_flow_squal) X(T, I16, pending_flow_dx)                   \
    X(T, I16, pending_flow_dy) X(T, U32, pending_flow_t_us) X(T, F, pending_flow_window_s)         \
    X(T, V3, pending_flow_w_int) X(T, B, tof_pending) X(T, U8, tof_wait)                        \
    X(T, U8, pending_tof_reliability)            \
    X(T, U32, pending_tof_t_us) X(T, F, pending_tof_distance_m) X(T, U8, tick_work) X(T, U16, tick_load) X(T, U8, outer_every) X(T, U8, outer_since) X(T, F, outer_dt_s) \
    X(T, B, pos_due) X(T, U8, pos_wait) X(T, F, pos_dt_s) \
    X(T, B, req_pending) X(T, U8, req_wait) X(T, U32, req_t_us) HF_COMMAND_IN(T, X, req_cmd)       \
    HF_COMMAND_IN(T, X, cmd_last) X(T, U8, chg_run) X(T, U32, cmd_changed)                         \
    X(T, FA, ext_pos_m) X(T, Q, ext_quat) X(T, FA, ext_origin_m) X(T, FA, ext_vel_ms)            \
    X(T, Q, ext_q_now) X(T, U32, ext_t_us) X(T, B, has_ext)                                       \
    /* gyro history */                                                                             \
    X(T, U32A, gyro_hist.t_us) X(T, FA, gyro_hist.dt_s) X(T, V3A, gyro_hist.rate)                  \
    X(T, V3A, gyro_hist.angle_rad)                                                                 \
    X(T, U32, gyro_hist.head) X(T, U32, gyro_hist.count)                                           \
    X(T, SKIP, params)
HF_TABLE(hf_flight_t, HF_STATE_LIST, k_state)

/* ---- access ------------------------------------------------------------------------------- */

#define HF_COUNT_OF(a) (sizeof(a) / sizeof((a)[0]))

typedef struct {
    const hf_field_t *fields;
    size_t count;
    size_t size;
} hf_table_t;

static const hf_table_t k_tables[HF_STRUCT_COUNT] = {
    [HF_STRUCT_PARAMS] = {k_params, HF_COUNT_OF(k_params), sizeof(hf_flight_params_t)},
    [HF_STRUCT_INPUT] = {k_input, HF_COUNT_OF(k_input), sizeof(hf_input_t)},
    [HF_STRUCT_COMMAND] = {k_command, HF_COUNT_OF(k_command), sizeof(hf_command_t)},
    [HF_STRUCT_OUTPUT] = {k_output, HF_COUNT_OF(k_output), sizeof(hf_output_t)},
    [HF_STRUCT_STATE] = {k_state, HF_COUNT_OF(k_state), sizeof(hf_flight_t)},
};

const hf_field_t *hf_fields(hf_struct_id_t id, size_t *count) {
    if ((unsigned)id >= (unsigned)HF_STRUCT_COUNT) {
        if (count) *count = 0;
        return NULL;
    }
    if (count) *count = k_tables[id].count;
    return k_tables[id].fields;
}

size_t hf_struct_size(hf_struct_id_t id) {
    return (unsigned)id < (unsigned)HF_STRUCT_COUNT ? k_tables[id].size : 0;
}

const hf_field_t *hf_field_find(hf_struct_id_t id, const char *name) {
    size_t n = 0;
    const hf_field_t *t = hf_fields(id, &n);
    if (!t || !name) return NULL;
    for (size_t i = 0; i < n; i++) {
        if (strcmp(t[i].name, name) == 0) return &t[i];
    }
    return NULL;
}

static size_t elem_size(uint8_t type) {
    switch (type) {
    case HF_T_F32: case HF_T_U32: case HF_T_I32: return 4;
    case HF_T_U16: case HF_T_I16: return 2;
    case HF_T_U8: case HF_T_BOOL: return 1;
    default: return 0;
    }
}

static unsigned char *elem_ptr(const void *base, const hf_field_t *f, size_t i) {
    size_t es = f ? elem_size(f->type) : 0;
    if (!base || es == 0 || i >= f->count) return NULL;
    return (unsigned char *)(uintptr_t)base + f->offset + i * es;
}

double hf_field_get(const void *base, const hf_field_t *f, size_t i) {
    const unsigned char *p = elem_ptr(base, f, i);
    if (!p) return (double)NAN;
    switch (f->type) {
    case HF_T_F32: { float v; memcpy(&v, p, sizeof v); return (double)v; }
    case HF_T_U32: { uint32_t v; memcpy(&v, p, sizeof v); return (double)v; }
    case HF_T_I32: { int32_t v; memcpy(&v, p, sizeof v); return (double)v; }
    case HF_T_U16: { uint16_t v; memcpy(&v, p, sizeof v); return (double)v; }
    case HF_T_I16: { int16_t v; memcpy(&v, p, sizeof v); return (double)v; }
    case HF_T_U8: return (double)p[0];
    case HF_T_BOOL: return p[0] != 0 ? 1.0 : 0.0;
    default: return (double)NAN;
    }
}

/* Nearest integer in [lo, hi] (halves away from zero); NaN -> 0. */
static double to_int_range(double v, double lo, double hi) {
    if (isnan(v)) return 0.0;
    v = round(v);
    return v < lo ? lo : v > hi ? hi : v;
}

void hf_field_set(void *base, const hf_field_t *f, size_t i, double value) {
    unsigned char *p = elem_ptr(base, f, i);
    if (!p) return;
    switch (f->type) {
    case HF_T_F32: { float v = (float)value; memcpy(p, &v, sizeof v); break; }
    case HF_T_U32: {
        uint32_t v = (uint32_t)to_int_range(value, 0.0, (double)UINT32_MAX);
        memcpy(p, &v, sizeof v);
        break;
    }
    case HF_T_I32: {
        int32_t v = (int32_t)to_int_range(value, (double)INT32_MIN, (double)INT32_MAX);
        memcpy(p, &v, sizeof v);
        break;
    }
    case HF_T_U16: {
        uint16_t v = (uint16_t)to_int_range(value, 0.0, (double)UINT16_MAX);
        memcpy(p, &v, sizeof v);
        break;
    }
    case HF_T_I16: {
        int16_t v = (int16_t)to_int_range(value, (double)INT16_MIN, (double)INT16_MAX);
        memcpy(p, &v, sizeof v);
        break;
    }
    case HF_T_U8: p[0] = (unsigned char)to_int_range(value, 0.0, (double)UINT8_MAX); break;
    case HF_T_BOOL: { bool v = !isnan(value) && value != 0.0; memcpy(p, &v, sizeof v); break; }
    default: break;
    }
}
