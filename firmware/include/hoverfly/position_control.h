/* position_control.h — position loop: setpoint + estimate -> collective thrust and desired attitude.
 *
 * hoverfly's own controller (the paper publishes none). Per axis, a PID on position with the
 * trajectory's velocity and acceleration as feed-forward, and the flapping counter-force drag
 * compensated on the desired velocity:
 *   a_des = a_ff + kp (p_sp - p) + kd (v_sp - v) + ki int(p_sp - p) + c_drag v_sp  (c_drag: x, y)
 * The integral terms are trims against module mismatch and attitude trim error; they run only
 * while `integrate` is set (in flight, above the engage height), clamp at i_limit (anti-windup),
 * and freeze while the output saturates. Lateral terms are zero until lateral feedback engages.
 *   f = m (a_des + g e_z);  tilt limited to max_tilt;  T = f . (R e_z)  clamped to [0, max_thrust]
 * The desired attitude has body z along f and the setpoint yaw.
 */
#ifndef HOVERFLY_POSITION_CONTROL_H
#define HOVERFLY_POSITION_CONTROL_H

#include "hoverfly/commander.h"
#include "hoverfly/hf_math.h"

typedef struct {
    float mass_kg;
    float kp_xy, kd_xy, ki_xy, i_limit_xy_ms2;
    float kp_z, kd_z, ki_z, i_limit_z_ms2;
    float max_tilt_rad;
    float max_accel_xy_ms2;
    float max_accel_z_ms2;
    float drag_per_s;          /* c_drag, the same counter-force damping the lateral filter uses */
    float max_thrust_n;
} hf_position_control_params_t;

typedef struct {
    hf_position_control_params_t p;
    float integral[3];         /* m/s^2 */
    float acc_des_ms2[3];
    float thrust_n;
    hf_quat_t q_des;
    bool saturated;
    float sin_max_tilt, cos_max_tilt; /* of p.max_tilt_rad, computed once at init */
    /* sin and cos of half the yaw setpoint yaw_sp_rad, recomputed only when the setpoint's bits
     * change (it is constant while hovering: ~75 instructions a tick on the M4) */
    float yaw_sp_rad, sin_half_yaw, cos_half_yaw;
    hf_vec3_t f_des;          /* the last update's desired specific force after its limits (m/s^2,
                                 world): hf_position_control_thrust projects it between updates */
} hf_position_control_t;

void hf_position_control_params_default(hf_position_control_params_t *p);
void hf_position_control_init(hf_position_control_t *s, const hf_position_control_params_t *p);
void hf_position_control_reset(hf_position_control_t *s);
/* Between updates (the budgeted schedule runs the controller every few ticks): the vertical
 * loop on this tick's estimate (its PD and the update's integral, the update's limits) and the
 * thrust for the current attitude, mass * (f_des x, f_des y, that vertical force) . body z (bz),
 * clamped to [0, max_thrust]; the horizontal force and q_des stay the update's (~35
 * instructions: the vertical loop is the faster one, ~2 Hz, and the thrust acts at once). */
void hf_position_control_thrust(hf_position_control_t *s, const hf_setpoint_t *sp, const hf_nav_t *nav,
                                hf_vec3_t bz);
void hf_position_control_update(hf_position_control_t *s, const hf_setpoint_t *sp,
                                const hf_nav_t *nav, hf_quat_t q, bool lateral, bool integrate,
                                float dt_s);

#endif
