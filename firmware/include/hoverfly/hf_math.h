/* hf_math.h — small float32 vector/quaternion algebra and our own elementary functions.
 *
 * Why our own sin/cos/atan2/asin: newlib (Cortex-M) and glibc (host) implement sinf, atan2f, ...
 * differently, so the same flight software would produce different bits on the MCU and on the
 * host. Everything here is built from +, -, *, / and sqrtf only; IEEE 754 makes those (and sqrtf,
 * which both libms and the M4F's VSQRT compute correctly rounded) identical everywhere, as long as
 * no build contracts a*b+c into an FMA (-ffp-contract=off) or reorders (-ffast-math is banned).
 *
 * Conventions: quaternions are w-first [w, x, y, z] and rotate body vectors into the world frame
 * (v_world = q * v_body * q^-1). World frame: x forward, y left, z up. Body frame: FLU.
 */
#ifndef HOVERFLY_HF_MATH_H
#define HOVERFLY_HF_MATH_H

#include <math.h>
#include <stdbool.h>
#include <stdint.h>

/* Code that runs once (init, a dump) or only to restart: optimised for size and placed off the
 * tick's path (flash is the tighter of the M4's budgets). The same IEEE arithmetic either way. */
#define HF_COLD __attribute__((cold))
/* The vector and quaternion helpers below: always inlined. With link-time optimisation (the
 * Cortex-M4 image) the inliner weighs the whole program's growth and emitted hf_q_mul,
 * hf_q_rotate, hf_q_normalize, ... out of line, called from the tick (docs/firmware-port.md, the
 * eighth round). hf_sqrtf, hf_clampf and hf_isfinitef keep plain static inline: the planner
 * (Cortex-M0 build) uses only those, so its code does not depend on this. */
#define HF_INLINE static inline __attribute__((always_inline))

#define HF_PI 3.14159265358979323846f
#define HF_GRAVITY_MS2 9.80665f

typedef struct { float x, y, z; } hf_vec3_t;
typedef struct { float w, x, y, z; } hf_quat_t;

/* Elementary functions (float32, bit-identical on every IEEE 754 target). Max error: sin/cos
 * 2 ulp on [-pi, pi] growing slowly with |x| after range reduction; atan2 and asin about 2e-7 rad. */
float hf_sinf(float x);
float hf_cosf(float x);
void hf_sincosf(float x, float *s, float *c);
float hf_atan2f(float y, float x);
float hf_asinf(float x);
float hf_wrap_pi(float a); /* wrap an angle to [-pi, pi) */

/* Quaternions (w-first, body-to-world) */
/* Rotation by the rotation vector (axis * angle) w, exactly (exponential map). */
hf_quat_t hf_q_from_rotvec(hf_vec3_t w);
/* Roll-pitch-yaw (ZYX intrinsic: yaw about z, then pitch about y, then roll about x). */
hf_quat_t hf_q_from_euler(float roll, float pitch, float yaw);
void hf_q_to_euler(hf_quat_t q, float *roll, float *pitch, float *yaw);
/* The yaw of hf_q_to_euler alone (the same bits): one atan2 instead of three and an asin. */
float hf_q_yaw(hf_quat_t q);

/* The small helpers are defined here, inline: called a hundred times a tick, a call costs more
 * than their body on the M4 (measured: 18 % of the tick's instructions). Inlining cannot change a
 * result: the same +, -, *, / and sqrtf in the same order, and no build contracts or reorders. */
static inline float hf_sqrtf(float x) { return sqrtf(x); } /* the M4F's VSQRT with -fno-math-errno */
static inline float hf_clampf(float x, float lo, float hi) {
    if (!(x > lo)) return lo; /* also maps NaN to lo */
    if (x > hi) return hi;
    return x;
}
static inline bool hf_isfinitef(float x) { return (x - x) == 0.0f; } /* NaN and +-inf give NaN */
/* x - x: +0 for a finite x, NaN for +-inf and NaN. A NaN stays NaN through a sum, so a sum of these
 * is 0 exactly when every term is finite: one compare for several values (not a sum of the values
 * themselves, which could overflow). */
HF_INLINE float hf_fin_d(float x) { return x - x; }

/* Vectors */
HF_INLINE hf_vec3_t hf_v3(float x, float y, float z) {
    hf_vec3_t v = {x, y, z};
    return v;
}
HF_INLINE hf_vec3_t hf_v3_add(hf_vec3_t a, hf_vec3_t b) { return hf_v3(a.x + b.x, a.y + b.y, a.z + b.z); }
HF_INLINE hf_vec3_t hf_v3_sub(hf_vec3_t a, hf_vec3_t b) { return hf_v3(a.x - b.x, a.y - b.y, a.z - b.z); }
HF_INLINE hf_vec3_t hf_v3_scale(hf_vec3_t a, float s) { return hf_v3(a.x * s, a.y * s, a.z * s); }
HF_INLINE float hf_v3_dot(hf_vec3_t a, hf_vec3_t b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
HF_INLINE hf_vec3_t hf_v3_cross(hf_vec3_t a, hf_vec3_t b) {
    return hf_v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline float hf_v3_norm(hf_vec3_t a) { return hf_sqrtf(hf_v3_dot(a, a)); }
HF_INLINE float hf_v3_fin_d(hf_vec3_t a) { return hf_fin_d(a.x) + hf_fin_d(a.y) + hf_fin_d(a.z); }
HF_INLINE bool hf_v3_isfinite(hf_vec3_t a) { return hf_v3_fin_d(a) == 0.0f; }

/* Quaternions */
HF_INLINE hf_quat_t hf_q_identity(void) {
    hf_quat_t q = {1.0f, 0.0f, 0.0f, 0.0f};
    return q;
}
HF_INLINE hf_quat_t hf_q_mul(hf_quat_t a, hf_quat_t b) {
    hf_quat_t r;
    r.w = a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z;
    r.x = a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y;
    r.y = a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x;
    r.z = a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w;
    return r;
}
HF_INLINE hf_quat_t hf_q_conj(hf_quat_t q) {
    hf_quat_t r = {q.w, -q.x, -q.y, -q.z};
    return r;
}
HF_INLINE hf_quat_t hf_q_normalize(hf_quat_t q) {
    float n = hf_sqrtf(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
    if (!(n > 1e-12f) || !hf_isfinitef(n)) return hf_q_identity();
    float inv = 1.0f / n;
    hf_quat_t r = {q.w * inv, q.x * inv, q.y * inv, q.z * inv};
    return r;
}
HF_INLINE float hf_q_fin_d(hf_quat_t q) { return hf_fin_d(q.w) + hf_fin_d(q.x) + hf_fin_d(q.y) + hf_fin_d(q.z); }
HF_INLINE bool hf_q_isfinite(hf_quat_t q) { return hf_q_fin_d(q) == 0.0f; }
/* Rotate a body vector into the world frame, and back: v' = v + 2 w (u x v) + 2 u x (u x v),
 * u = (x, y, z): two cross products, no matrix. */
HF_INLINE hf_vec3_t hf_q_rotate(hf_quat_t q, hf_vec3_t v) {
    hf_vec3_t u = hf_v3(q.x, q.y, q.z);
    hf_vec3_t t = hf_v3_scale(hf_v3_cross(u, v), 2.0f);
    return hf_v3_add(hf_v3_add(v, hf_v3_scale(t, q.w)), hf_v3_cross(u, t));
}
HF_INLINE hf_vec3_t hf_q_rotate_inv(hf_quat_t q, hf_vec3_t v) { return hf_q_rotate(hf_q_conj(q), v); }
/* hf_q_rotate(q, e_x) and hf_q_rotate(q, e_y) (the body x and y axes in the world frame) with the
 * products of the unit vector's zeros left out: the same operations on the other terms in the same
 * order, so the same values (a zero result may differ in its sign only). t = 2 u x e. */
HF_INLINE hf_vec3_t hf_q_body_x_in_world(hf_quat_t q) {
    const float ty = q.z * 2.0f, tz = -q.y * 2.0f;
    return hf_v3(1.0f + (q.y * tz - q.z * ty), ty * q.w - q.x * tz, tz * q.w + q.x * ty);
}
HF_INLINE hf_vec3_t hf_q_body_y_in_world(hf_quat_t q) {
    const float tx = -q.z * 2.0f, tz = q.x * 2.0f;
    return hf_v3(tx * q.w + q.y * tz, 1.0f + (q.z * tx - q.x * tz), tz * q.w - q.y * tx);
}
/* hf_q_rotate_inv(q, (0, 0, vz)) the same way: u = -(x, y, z), t = 2 u x (0, 0, vz). */
HF_INLINE hf_vec3_t hf_q_rotate_inv_z(hf_quat_t q, float vz) {
    const float ux = -q.x, uy = -q.y, uz = -q.z;
    const float tx = (uy * vz) * 2.0f, ty = -(ux * vz) * 2.0f;
    return hf_v3(tx * q.w - uz * ty, ty * q.w + uz * tx, vz + (ux * ty - uy * tx));
}
/* Row 3 of the rotation matrix: the world z axis seen in the body frame (body "up"),
 * and column 3: the body z axis in the world frame. R33 = cos(tilt). */
HF_INLINE hf_vec3_t hf_q_world_up_in_body(hf_quat_t q) {
    return hf_v3(2.0f * (q.x * q.z - q.w * q.y), 2.0f * (q.y * q.z + q.w * q.x),
                 q.w * q.w - q.x * q.x - q.y * q.y + q.z * q.z);
}
HF_INLINE hf_vec3_t hf_q_body_z_in_world(hf_quat_t q) {
    return hf_v3(2.0f * (q.x * q.z + q.w * q.y), 2.0f * (q.y * q.z - q.w * q.x),
                 q.w * q.w - q.x * q.x - q.y * q.y + q.z * q.z);
}

#endif
