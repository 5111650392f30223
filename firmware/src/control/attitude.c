/* attitude.c (control) — attitude loop (attitude_control.h). */
#include "hoverfly/attitude_control.h"

#include <string.h>

HF_COLD void hf_attitude_control_params_default(hf_attitude_control_params_t *p) {
    /* assumption until the robot description sets them: inertia of a ~4 cm, 1.29 g robot
     * (derived in robots/hsiao2026.toml from its mass layout) */
    p->inertia_kgm2[0] = 1.5e-7f;
    p->inertia_kgm2[1] = 1.5e-7f;
    p->inertia_kgm2[2] = 2.5e-7f;
    p->k_att_rp = 900.0f;  /* ~30 rad/s natural frequency */
    p->k_rate_rp = 45.0f;  /* damping ratio ~0.75 */
    p->k_att_yaw = 100.0f;
    p->k_rate_yaw = 20.0f;
    p->damping_nms[0] = 0.0f;
    p->damping_nms[1] = 0.0f;
    p->damping_nms[2] = 0.0f;
    p->max_torque_rp_nm = 6e-5f;   /* ~ one module's full lift at 1 cm */
    p->max_yaw_torque_nm = 1e-5f;
}

HF_COLD void hf_attitude_control_init(hf_attitude_control_t *s, const hf_attitude_control_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
}

void hf_attitude_control_update(hf_attitude_control_t *s, hf_quat_t q, hf_vec3_t w, hf_quat_t q_des,
                                hf_vec3_t w_des) {
    const hf_attitude_control_params_t *p = &s->p;
    hf_quat_t qe = hf_q_mul(hf_q_conj(q), q_des);
    float sgn = qe.w < 0.0f ? -2.0f : 2.0f;
    hf_vec3_t e = hf_v3(sgn * qe.x, sgn * qe.y, sgn * qe.z);
    s->error_rad = e;
    hf_vec3_t ew = hf_v3_sub(w_des, w);
    float tx = p->inertia_kgm2[0] * (p->k_att_rp * e.x + p->k_rate_rp * ew.x) + p->damping_nms[0] * w_des.x;
    float ty = p->inertia_kgm2[1] * (p->k_att_rp * e.y + p->k_rate_rp * ew.y) + p->damping_nms[1] * w_des.y;
    float tz = p->inertia_kgm2[2] * (p->k_att_yaw * e.z + p->k_rate_yaw * ew.z) + p->damping_nms[2] * w_des.z;
    float trp = hf_sqrtf(tx * tx + ty * ty);
    if (trp > p->max_torque_rp_nm) {
        float k = p->max_torque_rp_nm / trp;
        tx *= k;
        ty *= k;
    }
    tz = hf_clampf(tz, -p->max_yaw_torque_nm, p->max_yaw_torque_nm);
    s->torque_nm = hf_v3(tx, ty, tz);
}
