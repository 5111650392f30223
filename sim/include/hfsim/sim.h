/* hfsim/sim.h — the simulated robot (plant), its sensors and the closed loop with the flight
 * software, in compiled code (C11, double precision; MuJoCo for rigid body, contacts, rays).
 *
 * One 480 Hz tick:
 *   outputs (hf_output_t, last tick) -> DEA lag -> module lifts (+ ripple, ground effect)
 *   -> physics substeps (MuJoCo) -> truth -> sensor models (IMU at its internal rate, ToF, flow,
 *   mocap) -> hf_input_t -> hf_flight_step -> trace row.
 *
 * Everything numeric comes from hfsim_params_t, filled by name from Python (the robot
 * description, robots/hsiao2026.toml, through python/hoverfly/robot.py); see hfsim_param_fields().
 * Units SI; world z up; body FLU; quaternions w-first body-to-world (the flight software's).
 */
#ifndef HFSIM_SIM_H
#define HFSIM_SIM_H

#include <stddef.h>
#include <stdint.h>

#include "hoverfly/flight.h"

#define HFSIM_MODULES 4
#define HFSIM_TABLE 8
#define HFSIM_MAX_RAYS 64

/* ---------------------------------------------------------------------------------------------
 * Parameters (all double; every field is listed in the name table, sim/src/params.c)
 * ------------------------------------------------------------------------------------------- */
typedef struct {
    /* body */
    double mass_kg;
    double inertia_kgm2[3];          /* principal, body axes */
    /* modules: lift centre (wing centre of pressure) and thrust direction in the body frame */
    double module_pos_m[HFSIM_MODULES][3];
    double module_axis[HFSIM_MODULES][3];   /* unit vectors, near +z, tilted for yaw */
    double lift_table_v[HFSIM_MODULES][HFSIM_TABLE]; /* TRUE amplitude -> lift (with mismatch) */
    double lift_table_n[HFSIM_MODULES][HFSIM_TABLE];
    double dea_tau_s;                /* first-order lag from drive amplitude to lift */
    double flap_hz;
    /* flapping counter-force: horizontal drag at each module's wing centre, -b v_wing,
     * b = drag_n_s_per_m / 4 * sqrt(L_i / L_hover_i) */
    double drag_n_s_per_m;
    double rot_damping_nms[3];       /* extra body rotational damping (besides the wing drag) */
    /* flapping ripple: lift (1 - ripple_lift_frac cos(2 phase)) along the module axis, and a
     * stroke-drag force ripple_drag_frac * L sin(phase) along body x (both wings of a module
     * stroke together in the same phase; modules share the drive phase) */
    double ripple_lift_frac;
    double ripple_drag_frac;
    /* ground effect (Cheeseman-Bennett form): L_ge = L / (1 - (ge_radius_m / (4 h))^2),
     * h = height of the module's lift centre above the surface below, capped at ge_max_gain */
    double ge_radius_m;
    double ge_max_gain;
    /* tether: anchor above, spring-damper on the horizontal offset, constant downward pull */
    double tether_anchor_m[3];
    double tether_k_n_per_m;
    double tether_c_n_s_per_m;
    double tether_weight_n;
    /* landing gear: contact geoms below the body origin (generated into the MJCF) */
    double gear_height_m;

    /* IMU (LSM6DSV80X-class): internal sampling, digital LPF, decimation to the output rate */
    double imu_pos_m[3];
    double imu_internal_hz;          /* 7680 */
    double imu_lpf_hz;               /* digital low-pass corner before decimation (assumption) */
    double imu_out_hz;               /* 480 */
    double gyro_noise_density;       /* rad/s/sqrt(Hz) */
    double acc_noise_density;        /* m/s^2/sqrt(Hz) */
    double gyro_bias_rads[3];        /* static bias */
    double gyro_bias_flap_rads[3];   /* extra bias while flapping, scaled by drive fraction */
    double gyro_bias_walk;           /* rad/s/sqrt(s) random walk */
    double acc_bias_ms2[3];
    double gyro_scale_err[3];        /* fractional */
    double acc_scale_err[3];
    double gyro_range_rads;
    double acc_range_ms2;
    double vibration_gain;           /* ripple acceleration/rotation reaching the IMU (PCB) */
    double imu_lsb_gyro_rads;        /* output quantisation */
    double imu_lsb_acc_ms2;

    /* ToF (TMF8806-class) */
    double tof_pos_m[3];
    double tof_fov_rad;
    double tof_rays;                 /* rays per reading over the cone (<= HFSIM_MAX_RAYS) */
    double tof_hz;
    double tof_integration_s;
    double tof_noise_m;
    double tof_noise_per_m;
    double tof_dropout_prob;
    double tof_min_m;
    double tof_max_m;
    double tof_bin_m;                /* histogram bin width of the peak finder */

    /* optical flow (PAA3905-class) */
    double flow_pos_m[3];
    double flow_fps;
    double flow_latency_s;           /* exposure centre to report */
    double flow_rad_per_count;       /* TRUE scale (the calibration's may differ) */
    double flow_max_rate_rads;       /* above it the sensor saturates (behaviour: flow_saturation) */
    double flow_saturation;          /* 0: clamp counts at the max rate; 1: report garbage/zero with squal 0 */
    double flow_min_height_m;        /* below it the image defocuses: squal falls, noise rises */
    double flow_noise_rads;          /* 1-sigma per frame on the flow rate */
    double flow_squal_nominal;       /* surface quality on a textured surface in focus */

    /* motion capture (Vicon-class) */
    double mocap_hz;
    double mocap_pos_noise_m;
    double mocap_att_noise_rad;
    double mocap_latency_s;

    /* simulation */
    double mode;                     /* 0 fast (stroke-averaged physics, analytic ripple at the
                                        IMU), 1 reference (stroke-resolved physics) */
    double physics_hz_fast;
    double physics_hz_reference;
    double tick_hz;                  /* flight-software rate, 480 */

    /* appended later (the name table follows the declaration order; new fields go at the end) */
    /* fast mode only: 1 draws the IMU's white noise at the output instants with the exact joint
     * statistics the internal-rate noise has after the low-pass and the decimation (imu.c);
     * 0, and reference mode always, draws it per internal sample and filters it */
    double imu_noise_at_output;
    /* TRUE mounting rotation of the IMU board relative to the body (thrust-axis) frame, roll,
     * pitch, yaw: R_bi = Rz(yaw) Ry(pitch) Rx(roll) holds the IMU axes in body coordinates; the
     * IMU measures R_bi^T f and R_bi^T w (the calibration's cal.trim_roll/pitch_rad undo it) */
    double imu_rot_rpy_rad[3];
    /* TRUE raw-axis mapping of the flow sensor, in the calibration's convention (the same three
     * values in cal.flow_sign_x/y, cal.flow_swap_xy undo it exactly): raw = swap(sign (.) body),
     * i.e. (sx cx, sy cy), then exchanged if flow_swap_xy > 0.5; a sign < 0 reverses the axis,
     * anything else (0 included) keeps it */
    double flow_sign_x;
    double flow_sign_y;
    double flow_swap_xy;
    double tof_offset_m;             /* TRUE range offset added to every valid ToF reading (the
                                        calibration's cal.tof_offset_m subtracts its estimate) */
    /* stochastic disturbances (plant.h, "disturbances"): first-order Gauss-Markov processes,
     * stationary from t = 0, advanced once per tick (zero-order hold over the tick's substeps, so
     * fast and reference mode see the same realisation), from the simulator seed.
     * Lift: module i's lift is L_i (1 + e_i), e_i independent per module, stationary SD
     * lift_noise_frac, correlation time lift_noise_tau_s (0 or a non-positive tau: off).
     * Gust: a horizontal force (world x, y, independent) on the CoM, stationary SD gust_force_n
     * per axis, correlation time gust_tau_s; applied only while the drive is on (a flow the
     * robot's own wake and the arena's air make, not a push on a resting robot). */
    double lift_noise_frac;
    double lift_noise_tau_s;
    double gust_force_n;
    double gust_tau_s;
} hfsim_params_t;

typedef struct {
    const char *name;
    uint32_t offset; /* bytes into hfsim_params_t */
    uint16_t count;  /* doubles */
} hfsim_field_t;

const hfsim_field_t *hfsim_param_fields(size_t *count);
const hfsim_field_t *hfsim_param_find(const char *name);

/* ---------------------------------------------------------------------------------------------
 * Truth the sensor models see
 * ------------------------------------------------------------------------------------------- */
typedef struct {
    double t_s;
    double pos_m[3];      /* body origin (CoM), world */
    double quat[4];       /* body-to-world, w-first */
    double vel_ms[3];     /* world */
    double omega_rads[3]; /* body */
    double acc_ms2[3];    /* world linear acceleration of the CoM (without gravity) */
    double alpha_rads2[3];/* body angular acceleration */
} hfsim_truth_t;

/* Scene queries the sensor models need, as callbacks (MuJoCo in the simulator, analytic
 * surfaces in the sensor tests). */
typedef struct {
    void *ctx;
    /* distance along unit dir from origin to the first surface (-1: none); normal out (world)
     * and the hit geom id */
    double (*ray)(void *ctx, const double origin[3], const double dir[3], double normal[3], int *geom);
    /* texture quality of a geom in [0, 1] (1: rich texture, 0: featureless) */
    double (*texture)(void *ctx, int geom);
} hfsim_scene_t;

/* ---------------------------------------------------------------------------------------------
 * Sensor models (sim/src/sensors/). Each keeps its own state and random stream.
 * ------------------------------------------------------------------------------------------- */
typedef struct {
    uint64_t s[2]; /* xoroshiro128+ */
} hfsim_rng_t;
void hfsim_rng_seed(hfsim_rng_t *r, uint64_t seed);
double hfsim_rng_uniform(hfsim_rng_t *r); /* [0, 1) */
double hfsim_rng_normal(hfsim_rng_t *r);

#define HFSIM_IMU_TABLE 32 /* longest block hfsim_imu_block computes in closed form */

typedef struct {
    hfsim_rng_t rng;
    double z[6][2];             /* the low-pass filter's memories per channel (gyro xyz, accel xyz) */
    double nz[6][2];            /* output-rate noise: the noise part of each channel's filter state */
    double bias_walk[3];
    double next_internal_s, next_out_s;
    uint32_t internal_count;
    double last_gyro[3], last_acc[3];
    /* what the parameters imply (imu.c: refreshed when a parameter it depends on changes) */
    double key[6];              /* imu_lpf_hz, imu_internal_hz, imu_out_hz, imu_rot_rpy_rad */
    double b0, b1, b2, a1, a2;  /* the biquad */
    double sig_per_nd;          /* per-internal-sample sigma per unit noise density: sqrt(fs / 2) */
    uint32_t ratio;             /* decimation ratio R */
    double AR[2][2];            /* A^R of the filter's state recursion */
    double L[6];                /* Cholesky factor (lower, row-major packed) of one output period's
                                   noise covariance per unit sigma^2 */
    double P0[3];               /* Cholesky factor of the stationary state covariance (2x2) */
    double rot[9];              /* R_bi (imu_rot_rpy_rad), row-major */
    int rotate;                 /* R_bi != I */
    /* closed-form blocks: the filter's response from rest to the raw sequences 1, k, k^2,
     * cos k delta, sin k delta, cos 2k delta, sin 2k delta (k = 0, 1, ...): after m samples
     * tab_G[m][r], the sequences' values tab_raw[k][r], and A^m */
    int tab_ok;
    double tab_delta;
    double tab_A[HFSIM_IMU_TABLE + 1][2][2];
    double tab_G[HFSIM_IMU_TABLE + 1][7][2];
    double tab_raw[HFSIM_IMU_TABLE + 1][7];
} hfsim_imu_t;

/* A block of consecutive internal samples whose true input is a known combination of basis
 * functions (what the fast-mode plant gives within one physics substep: the truth interpolated
 * linearly, its w x (w x r) term quadratic, the analytic ripple at the drive phase). Sample k
 * (0 <= k < n) is at t0 + k dt, with u_k = u0 + k du and drive phase phi_k = phi_0 + k delta
 * (cos, sin of phi_0 in c0, s0). coef[ch][b]: channel ch (body rate x y z, then specific force
 * x y z at the IMU, body frame) on the basis b = (1, u, u^2, cos phi, sin phi, cos 2phi,
 * sin 2phi). */
typedef struct {
    int n;
    double t0, dt;
    double u0, du;
    double c0, s0, delta;
    double coef[6][7];
} hfsim_imu_block_t;

/* The block's n samples: the result of hfsim_imu_samples over its sampled inputs (same model,
 * same random draws), computed in closed form through the linear filter when that is exact (noise
 * at the output rate, no saturation reachable in the block, at most one output in it, not the
 * first sample after init); otherwise sample by sample. Returns the number of outputs; gyro/acc
 * and *last (the sample index) as hfsim_imu_samples. */
int hfsim_imu_block(hfsim_imu_t *s, const hfsim_params_t *p, const hfsim_imu_block_t *b, double drive_frac,
                    double gyro_out[3], double acc_out[3], int *last);
/* The same block always sample by sample (the inputs evaluated from the basis): for tests. */
int hfsim_imu_block_sampled(hfsim_imu_t *s, const hfsim_params_t *p, const hfsim_imu_block_t *b,
                            double drive_frac, double gyro_out[3], double acc_out[3], int *last);

void hfsim_imu_init(hfsim_imu_t *s, const hfsim_params_t *p, uint64_t seed);
/* Feed one internal-rate sample (specific force at the IMU and body rate, both body frame,
 * vibration included); returns 1 when an output sample is ready in gyro/acc (then timestamped t). */
int hfsim_imu_sample(hfsim_imu_t *s, const hfsim_params_t *p, double t_s, const double sf_body[3],
                     const double omega_body[3], double drive_frac, double gyro_out[3], double acc_out[3]);
/* n consecutive internal samples at once (times t[k], inputs sf[k], w[k]; one drive fraction):
 * exactly hfsim_imu_sample called n times, without the per-call overheads. Returns the number
 * of outputs; gyro/acc hold the last one and *last its sample index (unchanged if none). */
int hfsim_imu_samples(hfsim_imu_t *s, const hfsim_params_t *p, int n, const double *t,
                      const double (*sf)[3], const double (*w)[3], double drive_frac,
                      double gyro_out[3], double acc_out[3], int *last);

typedef struct {
    hfsim_rng_t rng;
    double next_start_s;
    double window_start_s;
    double hist_sum_w[HFSIM_MAX_RAYS]; /* implementation-defined accumulators */
    int n_acc;
    double acc_dist[HFSIM_MAX_RAYS];
    double acc_weight[HFSIM_MAX_RAYS];
    /* the ray pattern of (tof_rays, tof_fov_rad), refreshed when they change (tof.c) */
    double pat_key[2];
    int pat_n, pat_stride;
    double pat_kcal;
    double pat_dir[HFSIM_MAX_RAYS][3];
} hfsim_tof_t;

void hfsim_tof_init(hfsim_tof_t *s, const hfsim_params_t *p, uint64_t seed);
/* Called every tick with the truth; casts the cone's rays during the integration window and, when
 * a reading completes, fills distance/reliability/t_mid and returns 1. */
int hfsim_tof_update(hfsim_tof_t *s, const hfsim_params_t *p, const hfsim_scene_t *scene,
                     const hfsim_truth_t *x, double *distance_m, uint8_t *reliability, double *t_mid_s);

typedef struct {
    hfsim_rng_t rng;
    double acc_rad[2];        /* flow angle accumulated in the current frame */
    double carry[2];          /* sub-count remainder kept by the sensor */
    double next_frame_s;
    double squal_acc;
    int n_acc;
    /* a small delay line to apply the latency */
    double pending_t[8];
    int16_t pending_dx[8], pending_dy[8];
    uint8_t pending_squal[8];
    int n_pending;
    /* the flow rate and quality at the end of the previous call (trapezoid rule) */
    double prev_rate[2], prev_q, prev_t;
    int have_prev;
} hfsim_flow_t;

void hfsim_flow_init(hfsim_flow_t *s, const hfsim_params_t *p, uint64_t seed);
/* Called every physics substep (dt) with the truth at its end; returns 1 when a frame is reported
 * now. */
int hfsim_flow_update(hfsim_flow_t *s, const hfsim_params_t *p, const hfsim_scene_t *scene,
                      const hfsim_truth_t *x, double dt, int16_t *dx, int16_t *dy, uint8_t *squal);

typedef struct {
    hfsim_rng_t rng;
    double next_s;
    double hold_pos[3], hold_quat[4];
} hfsim_mocap_t;

void hfsim_mocap_init(hfsim_mocap_t *s, const hfsim_params_t *p, uint64_t seed);
/* Called every tick; keeps the latest (latency-delayed, noisy) sample in pos/quat. */
void hfsim_mocap_update(hfsim_mocap_t *s, const hfsim_params_t *p, const hfsim_truth_t *x_delayed,
                        double pos[3], double quat[4]);

#endif
