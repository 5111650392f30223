/* hfsim/plant.h — the simulated robot's body: MuJoCo rigid body and contacts, our module forces.
 *
 * One free body named "robot" in an MJCF scene (the robot description's MJCF inside a scene).
 * Mass, inertia (principal, body axes) and the centre of mass (= the body origin) come from
 * hfsim_params_t, overriding whatever the MJCF's geoms imply, so the parameters are the one
 * source of truth; the MJCF supplies the geometry for contacts and rays.
 *
 * Per physics substep (1/physics_hz_fast or 1/physics_hz_reference), all forces explicit from
 * the state at the start of the substep, applied as one wrench about the CoM (the free joint's
 * generalized force, mjData.qfrc_applied: the force in world axes, the torque in body axes --
 * what xfrc_applied at the CoM would become, without MuJoCo's Jacobian every substep):
 *
 *   DEA lag:         A_i <- A_i + (A_cmd_i - A_i)(1 - exp(-h / dea_tau_s)),
 *                    A_cmd_i = amplitude_v[i] if drive_enabled else 0 (exact: the command is held)
 *   free-air lift:   L0_i = table_i(Abar_i)   (piecewise-linear in lift_table_v/n, 0 below the first
 *                    point, held above the last) at the substep's mean amplitude
 *                    Abar_i = A_cmd_i + (A_i,start - A_cmd_i) (tau/h)(1 - exp(-h/tau)), so the
 *                    impulse over the substep is exact on a linear piece of the table
 *   ground effect:   L_i = L0_i * G_i,  G_i = 1 / (1 - (ge_radius_m / (4 h_i))^2) capped at
 *                    ge_max_gain, h_i from a downward ray from the lift centre (once per tick)
 *   module force:    F_i = L_i a_i  at  r_i          (a_i = R module_axis_i, r_i = R module_pos_i)
 *     reference mode also: L_i -> L_i (1 - ripple_lift_frac cos 2 phi) along a_i and
 *                    ripple_drag_frac L_i sin(phi) along body x, phi = drive phase at the
 *                    substep midpoint (the ripple resolved by 40 substeps per 660 Hz cycle)
 *   counter-force:   -b_i v_perp at r_i, v_perp = wing-centre velocity (v + w x r_i) without its
 *                    component along a_i, b_i = drag_n_s_per_m / 4 * sqrt(L0_i / (m g / 4))
 *   damping:         -rot_damping_nms (.) w (body), rotated to world
 *   tether:          -k (p - anchor)_xy - c v_xy horizontally, -tether_weight_n vertically
 *   disturbances:    L_i -> L_i (1 + e_i) (lift noise, after the ground effect; the counter-force
 *                    keeps the noise-free L0_i), and a horizontal gust force g (world x, y) while
 *                    the drive is on; e_i and g are first-order Gauss-Markov processes
 *                    x <- phi x + sigma sqrt(1 - phi^2) N(0, 1), phi = exp(-1 / (tick_hz tau)),
 *                    advanced at each tick start (hfsim_plant_begin_tick) and held over its
 *                    substeps, started from their stationary distribution N(0, sigma^2), drawn
 *                    from their own random stream (hfsim_plant_seed: the simulator seed)
 * torque about the CoM = sum r_i x F_i + the damping.
 *
 * In fast mode the ripple is not integrated; hfsim_plant_ripple() gives its analytic steady-state
 * effect at the IMU instead (see docs/model.md, "Plant and closed loop").
 */
#ifndef HFSIM_PLANT_H
#define HFSIM_PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "hfsim/sim.h"

#define HFSIM_SKIP_GEOMS 64 /* scene geoms the contact-free test handles (more: no skipping) */

typedef struct mjModel_ mjModel;
typedef struct mjData_ mjData;

typedef struct {
    hfsim_params_t p;
    mjModel *m;
    mjData *d;
    int body;              /* robot body id */
    int qpos_adr, qvel_adr;/* of its free joint */
    unsigned char ray_groups[6]; /* geom groups the scene rays see (robot group(s) off) */
    int reference;         /* 1: stroke-resolved physics */
    int substeps;          /* physics steps per tick */
    double physics_hz;
    double h;              /* physics step (s) */
    double mjcf_mass_kg;   /* what the MJCF's own inertials said (before the override) */
    double g[3];           /* model gravity (world) */
    double hover_lift_n;   /* m |g| / 4: the reference for the counter-force scaling */
    double lift_max_n;     /* sum over modules of the table's top lift */
    uint64_t n_sub;        /* substeps done since reset: t = n_sub / physics_hz */
    double t_s;

    /* drive and module state */
    double amp_cmd_v[HFSIM_MODULES];
    double amp_v[HFSIM_MODULES];    /* DEA effective amplitude (lagged) */
    double lift0_n[HFSIM_MODULES];  /* free-air stroke-averaged lift, table(amp_v) */
    double ge_gain[HFSIM_MODULES];
    double ge_height_m[HFSIM_MODULES]; /* -1: nothing below */
    double lift_n[HFSIM_MODULES];   /* lift0 * ge_gain: stroke-averaged lift applied */
    double phase_tick_rad;          /* drive phase at the current tick's start */
    double t_tick_s;                /* that tick's start */
    double lag_k;                   /* 1 - exp(-h / tau) */
    double lag_mean_k;              /* (tau / h) (1 - exp(-h / tau)): the substep mean's weight of A0 - cmd */

    /* stochastic disturbances (sim.h lift_noise_*, gust_*): their stream, the current values
     * (lift_noise[i]: fractional; gust_n: world x, y force) and the per-tick AR(1) coefficients */
    hfsim_rng_t dist_rng;
    uint64_t dist_seed;
    double lift_noise[HFSIM_MODULES];
    double gust_n[2];
    double lift_noise_phi, lift_noise_kick;
    double gust_phi, gust_kick;
    int drive_on;                   /* the current tick's drive_enabled (the gust acts only then) */

    /* last applied wrench (world, about the CoM), for logs and tests */
    double force_w[3], torque_w[3];

    /* analytic ripple at the IMU for the current substep's lifts (body frame):
     * sf(t) = sf_c2 cos 2phi + sf_s1 sin phi,  w(t) = w_s2 sin 2phi + w_c1 cos phi */
    double rip_sf_c2[3], rip_sf_s1[3], rip_w_s2[3], rip_w_c1[3];

    /* MuJoCo work skipped where it cannot change the result (docs/model.md, "Speed"):
     * dsbl_base = the scene's disable flags | sensors (the plant reads no MuJoCo sensor) | springs
     * and dampers when the model has none. Contact-free substeps: when the robot's bounding
     * sphere (every collidable robot geom, with margins and gaps) is clear of every scene geom
     * that could touch it, MuJoCo's collision detection would find nothing, so the constraint
     * stage (collision, constraint assembly, solver) is switched off for that substep
     * (mjDSBL_CONSTRAINT): the same qacc bit for bit. Only where this is provably so: static scene
     * geoms, no explicit pairs, no flexes, no contact override, speculative contacts or sleeping,
     * no contact-filter callback; otherwise skip_ok = 0 and every substep runs it. */
    int dsbl_base;
    int skip_ok;
    double skip_radius_m;            /* robot bounding sphere about the body origin, margins in */
    int n_skip_geom;
    double skip_p[HFSIM_SKIP_GEOMS][3]; /* scene geom centre (plane: its origin) */
    double skip_n[HFSIM_SKIP_GEOMS][3]; /* plane normal (unused otherwise) */
    double skip_r[HFSIM_SKIP_GEOMS];    /* bounding radius + margin + gap (plane: margin + gap) */
    int skip_plane[HFSIM_SKIP_GEOMS];
    uint64_t n_sub_contact_free;     /* substeps run without the constraint stage */

    /* truth at the end of the last substep and at its start (for interpolation) */
    hfsim_truth_t x, x_prev;
    /* IMU interpolation over the last substep (body frame): R^T (a - g) at its two ends (a is the
     * step's constant acceleration), and alpha x r_imu */
    double imu_f0[3], imu_f1[3], imu_ar[3];
} hfsim_plant_t;

/* Load the MJCF (a complete <mujoco> document; asset_dir, may be NULL, is where relative asset
 * paths resolve) and set everything up from the parameters. Returns 0 on success; otherwise a
 * message in err and nonzero (and nothing to free). */
int hfsim_plant_init(hfsim_plant_t *pl, const hfsim_params_t *p, const char *xml,
                     const char *asset_dir, char *err, size_t err_size);
void hfsim_plant_free(hfsim_plant_t *pl);
/* Back to the model's initial configuration, at rest, drive off, t = 0 (the disturbances
 * restart from the last seed: hfsim_plant_seed). */
void hfsim_plant_reset(hfsim_plant_t *pl);
/* Seed the disturbances' random stream and draw their stationary initial values (init seeds 0;
 * hfsim_reset seeds the simulator's seed). */
void hfsim_plant_seed(hfsim_plant_t *pl, uint64_t seed);
/* Set the free body's state (any argument may be NULL: kept); velocity world, rate body. */
void hfsim_plant_set_state(hfsim_plant_t *pl, const double pos[3], const double quat[4],
                           const double vel[3], const double omega_body[3]);
/* Start a tick: the flight software's outputs (held for the tick), the drive phase at the tick
 * start, the ground-effect rays. */
void hfsim_plant_begin_tick(hfsim_plant_t *pl, const hf_output_t *out);
/* One physics substep (forces, mj_step, truth). */
void hfsim_plant_substep(hfsim_plant_t *pl);
/* The drive phase at time t (within the current tick). */
double hfsim_plant_phase(const hfsim_plant_t *pl, double t_s);
/* Analytic ripple at the IMU at time t (body frame), for the current substep's lifts. */
void hfsim_plant_ripple(const hfsim_plant_t *pl, double t_s, double sf[3], double w[3]);
/* The same from cos/sin of the drive phase (the loop rotates a phasor instead of calling sincos
 * 16 times a tick). */
void hfsim_plant_ripple_cs(const hfsim_plant_t *pl, double c1, double s1, double sf[3], double w[3]);
/* Specific force and rate at the IMU (body frame) at time t in [x_prev.t_s, x.t_s], from the
 * truth interpolated within the last substep, without any ripple correction:
 *   f = lerp(R0^T (a - g), R1^T (a - g)) + alpha x r + w x (w x r),  w = lerp(w0, w1)
 * (a, alpha: the substep's constant accelerations; lerp of the rotated vector instead of the
 * rotation: second order in the rotation over one substep, < 1e-7 relative at 1 rad/s). */
void hfsim_plant_imu_truth(const hfsim_plant_t *pl, double t_s, double sf[3], double w[3]);
/* Drive fraction for the IMU's flapping bias: sum L0 / sum of the tables' top lift, in [0, 1]. */
double hfsim_plant_drive_frac(const hfsim_plant_t *pl);
/* Scene queries over the MuJoCo model (rays skip the robot body and its geom group). */
hfsim_scene_t hfsim_plant_scene(hfsim_plant_t *pl);
/* Lift of module i's TRUE table at amplitude a (exposed for tests and the trim). */
double hfsim_table_lift(const hfsim_params_t *p, int module, double amplitude_v);
/* The amplitude at which module i's TRUE table gives `lift_n` (inverse; for trims). */
double hfsim_table_amplitude(const hfsim_params_t *p, int module, double lift_n);

#endif
