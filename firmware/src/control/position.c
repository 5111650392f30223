/* position.c — position loop (position_control.h). */
#include "hoverfly/position_control.h"

#include <string.h>

HF_COLD void hf_position_control_params_default(hf_position_control_params_t *p) {
    p->mass_kg = 1.29e-3f;    /* paper: 1.29 g with the MCU board */
    /* Gains: ours (the paper publishes none). Lateral ~3 rad/s closed-loop bandwidth, below the
     * ~30 rad/s attitude loop; vertical faster since thrust acts directly. */
    p->kp_xy = 12.0f;
    p->kd_xy = 6.0f;
    p->ki_xy = 3.0f;
    p->i_limit_xy_ms2 = 1.5f; /* ~9 deg of trim tilt */
    p->kp_z = 60.0f;
    p->kd_z = 14.0f;
    p->ki_z = 30.0f;
    p->i_limit_z_ms2 = 3.0f;  /* +-30 % of weight: module lift mismatch */
    p->max_tilt_rad = 0.35f;  /* 20 deg */
    p->max_accel_xy_ms2 = 4.0f;
    p->max_accel_z_ms2 = 8.0f;
    p->drag_per_s = 1.5f;     /* assumption: flapping counter-force b/m (see docs/model.md) */
    p->max_thrust_n = 4.0f * 600e-6f * HF_GRAVITY_MS2; /* 4 modules x 600 mg */
}

HF_COLD void hf_position_control_init(hf_position_control_t *s, const hf_position_control_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    s->q_des = hf_q_identity();
    hf_sincosf(p->max_tilt_rad, &s->sin_max_tilt, &s->cos_max_tilt);
    s->yaw_sp_rad = 0.0f;
    hf_sincosf(0.5f * s->yaw_sp_rad, &s->sin_half_yaw, &s->cos_half_yaw);
}

static bool same_bits(float a, float b) {
    uint32_t ua, ub;
    memcpy(&ua, &a, sizeof ua);
    memcpy(&ub, &b, sizeof ub);
    return ua == ub;
}

void hf_position_control_reset(hf_position_control_t *s) {
    #pragma GCC unroll 3
    for (int i = 0; i < 3; ++i) {
        s->integral[i] = 0.0f;
        s->acc_des_ms2[i] = 0.0f;
    }
    s->thrust_n = 0.0f;
    s->saturated = false;
    s->f_des = hf_v3(0.0f, 0.0f, 0.0f);
}

void hf_position_control_thrust(hf_position_control_t *s, const hf_setpoint_t *sp, const hf_nav_t *nav,
                                hf_vec3_t bz) {
    const hf_position_control_params_t *p = &s->p;
    float az = sp->acc_ms2[2] + p->kp_z * (sp->pos_m[2] - nav->pos_m[2]) + p->kd_z * (sp->vel_ms[2] - nav->vel_ms[2]) +
               s->integral[2];
    az = hf_clampf(az, -p->max_accel_z_ms2, p->max_accel_z_ms2);
    float fz = az + HF_GRAVITY_MS2;
    if (fz < 0.1f * HF_GRAVITY_MS2) fz = 0.1f * HF_GRAVITY_MS2;
    const float thrust = p->mass_kg * (s->f_des.x * bz.x + s->f_des.y * bz.y + fz * bz.z);
    s->thrust_n = hf_clampf(thrust, 0.0f, p->max_thrust_n);
}

void hf_position_control_update(hf_position_control_t *s, const hf_setpoint_t *sp, const hf_nav_t *nav,
                                hf_quat_t q, bool lateral, bool integrate, float dt) {
    const hf_position_control_params_t *p = &s->p;
    float e[3], ev[3];
    #pragma GCC unroll 3
    for (int i = 0; i < 3; ++i) {
        e[i] = sp->pos_m[i] - nav->pos_m[i];
        ev[i] = sp->vel_ms[i] - nav->vel_ms[i];
    }
    /* conditional integration: only in flight and not while the last output saturated */
    if (integrate && !s->saturated) {
        #pragma GCC unroll 2
        for (int i = 0; i < 2; ++i)
            s->integral[i] = hf_clampf(s->integral[i] + p->ki_xy * e[i] * dt, -p->i_limit_xy_ms2, p->i_limit_xy_ms2);
        s->integral[2] = hf_clampf(s->integral[2] + p->ki_z * e[2] * dt, -p->i_limit_z_ms2, p->i_limit_z_ms2);
    }
    float a[3];
    if (lateral) {
        #pragma GCC unroll 2
        for (int i = 0; i < 2; ++i)
            a[i] = sp->acc_ms2[i] + p->kp_xy * e[i] + p->kd_xy * ev[i] + s->integral[i] + p->drag_per_s * sp->vel_ms[i];
    } else {
        a[0] = 0.0f;
        a[1] = 0.0f;
        s->integral[0] = 0.0f;
        s->integral[1] = 0.0f;
    }
    a[2] = sp->acc_ms2[2] + p->kp_z * e[2] + p->kd_z * ev[2] + s->integral[2];
    bool sat = false;
    float ah = hf_sqrtf(a[0] * a[0] + a[1] * a[1]);
    if (ah > p->max_accel_xy_ms2) {
        float k = p->max_accel_xy_ms2 / ah;
        a[0] *= k;
        a[1] *= k;
        sat = true;
    }
    if (a[2] > p->max_accel_z_ms2 || a[2] < -p->max_accel_z_ms2) {
        a[2] = hf_clampf(a[2], -p->max_accel_z_ms2, p->max_accel_z_ms2);
        sat = true;
    }
    #pragma GCC unroll 3
    for (int i = 0; i < 3; ++i) s->acc_des_ms2[i] = a[i];
    hf_vec3_t f = hf_v3(a[0], a[1], a[2] + HF_GRAVITY_MS2);
    if (f.z < 0.1f * HF_GRAVITY_MS2) { /* never ask to fly upside down */
        f.z = 0.1f * HF_GRAVITY_MS2;
        sat = true;
    }
    /* tilt limit: |f_h| <= f_z tan(max_tilt) */
    const float st = s->sin_max_tilt, ct = s->cos_max_tilt;
    float fh = hf_sqrtf(f.x * f.x + f.y * f.y);
    float fh_max = f.z * st / ct;
    if (fh > fh_max) {
        float k = fh_max / fh;
        f.x *= k;
        f.y *= k;
        sat = true;
    }
    s->f_des = f;
    hf_vec3_t bz = hf_q_body_z_in_world(q);
    float thrust = p->mass_kg * hf_v3_dot(f, bz);
    if (thrust > p->max_thrust_n || thrust < 0.0f) {
        thrust = hf_clampf(thrust, 0.0f, p->max_thrust_n);
        sat = true;
    }
    s->thrust_n = thrust;
    s->saturated = sat;
    /* desired attitude: yaw about world z, then the shortest tilt taking e_z to f (in yaw frame) */
    if (!same_bits(sp->yaw_rad, s->yaw_sp_rad)) {
        s->yaw_sp_rad = sp->yaw_rad;
        hf_sincosf(0.5f * sp->yaw_rad, &s->sin_half_yaw, &s->cos_half_yaw);
    }
    const float sy = s->sin_half_yaw, cy = s->cos_half_yaw;
    /* b3 = hf_q_rotate_inv(q_yaw, f / |f|) and q_des = hf_q_mul(q_yaw, q_tilt) for q_yaw = (cy, 0, 0,
     * sy) and q_tilt's zero z, with the products of the zero components left out: the same values
     * (a zero result may differ in its sign only; v.z > 0, so the rotation keeps it) */
    const hf_vec3_t v = hf_v3_scale(f, 1.0f / hf_v3_norm(f));
    const float tx = 2.0f * (sy * v.y), ty = 2.0f * -(sy * v.x); /* t = 2 u x v, u = (0, 0, -sy) */
    const hf_vec3_t b3 = hf_v3((v.x + tx * cy) + sy * ty, (v.y + ty * cy) - sy * tx, v.z);
    const hf_quat_t qt = hf_q_normalize((hf_quat_t){1.0f + b3.z, -b3.y, b3.x, 0.0f});
    s->q_des = (hf_quat_t){cy * qt.w, cy * qt.x - sy * qt.y, cy * qt.y + sy * qt.x, sy * qt.w};
}
