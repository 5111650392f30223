/* plant.c — MuJoCo rigid body + our module forces (equations in hfsim/plant.h; the model and
 * its assumptions in docs/model.md, "Plant and closed loop"). */
#include "hfsim/plant.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "sensors/sensor_util.h"

#define DIST_TAG 0x444953ull /* "DIS": the disturbances' stream, apart from the sensors' */

#define PI 3.14159265358979323846

/* ---------------------------------------------------------------------------------------------
 * small vector helpers (double)
 * ------------------------------------------------------------------------------------------- */
static void quat_to_mat(const double q[4], double R[9]) {
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1 - 2 * (y * y + z * z);
    R[1] = 2 * (x * y - w * z);
    R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z);
    R[4] = 1 - 2 * (x * x + z * z);
    R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y);
    R[7] = 2 * (y * z + w * x);
    R[8] = 1 - 2 * (x * x + y * y);
}

static inline void mat_vec(const double R[9], const double v[3], double out[3]) {
    const double x = R[0] * v[0] + R[1] * v[1] + R[2] * v[2];
    const double y = R[3] * v[0] + R[4] * v[1] + R[5] * v[2];
    const double z = R[6] * v[0] + R[7] * v[1] + R[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void mat_t_vec(const double R[9], const double v[3], double out[3]) {
    const double x = R[0] * v[0] + R[3] * v[1] + R[6] * v[2];
    const double y = R[1] * v[0] + R[4] * v[1] + R[7] * v[2];
    const double z = R[2] * v[0] + R[5] * v[1] + R[8] * v[2];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void cross(const double a[3], const double b[3], double out[3]) {
    const double x = a[1] * b[2] - a[2] * b[1];
    const double y = a[2] * b[0] - a[0] * b[2];
    const double z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline double dot(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void set_err(char *err, size_t n, const char *fmt, ...) {
    if (!err || !n) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, n, fmt, ap);
    va_end(ap);
}

/* ---------------------------------------------------------------------------------------------
 * the TRUE lift tables
 * ------------------------------------------------------------------------------------------- */
double hfsim_table_lift(const hfsim_params_t *p, int i, double a) {
    const double *v = p->lift_table_v[i], *n = p->lift_table_n[i];
    if (!(a >= v[0])) return 0.0; /* below the threshold point (and NaN): no lift */
    for (int k = 1; k < HFSIM_TABLE; ++k) {
        if (a <= v[k]) {
            if (v[k] > v[k - 1]) return n[k - 1] + (n[k] - n[k - 1]) * (a - v[k - 1]) / (v[k] - v[k - 1]);
            return n[k];
        }
    }
    return n[HFSIM_TABLE - 1]; /* held above the last point (saturation) */
}

double hfsim_table_amplitude(const hfsim_params_t *p, int i, double lift) {
    const double *v = p->lift_table_v[i], *n = p->lift_table_n[i];
    if (!(lift > n[0])) return v[0];
    for (int k = 1; k < HFSIM_TABLE; ++k) {
        if (lift <= n[k] && n[k] > n[k - 1])
            return v[k - 1] + (v[k] - v[k - 1]) * (lift - n[k - 1]) / (n[k] - n[k - 1]);
    }
    return v[HFSIM_TABLE - 1];
}

/* ---------------------------------------------------------------------------------------------
 * truth from mjData
 * ------------------------------------------------------------------------------------------- */
static void read_truth(hfsim_plant_t *pl, hfsim_truth_t *x) {
    const double *qp = pl->d->qpos + pl->qpos_adr, *qv = pl->d->qvel + pl->qvel_adr;
    const double *qa = pl->d->qacc + pl->qvel_adr;
    x->t_s = pl->t_s;
    double n = sqrt(qp[3] * qp[3] + qp[4] * qp[4] + qp[5] * qp[5] + qp[6] * qp[6]);
    if (!(n > 0.0)) n = 1.0;
    for (int i = 0; i < 3; ++i) {
        x->pos_m[i] = qp[i];
        x->vel_ms[i] = qv[i];       /* free joint: linear velocity in the world frame */
        x->omega_rads[i] = qv[3 + i]; /* free joint: angular velocity in the BODY frame */
        x->acc_ms2[i] = qa[i];      /* the acceleration the last step integrated (world) */
        x->alpha_rads2[i] = qa[3 + i]; /* body */
    }
    for (int i = 0; i < 4; ++i) x->quat[i] = qp[3 + i] / n;
}

/* ---------------------------------------------------------------------------------------------
 * scene callbacks
 * ------------------------------------------------------------------------------------------- */
static double scene_ray(void *ctx, const double origin[3], const double dir[3], double normal[3], int *geom) {
    hfsim_plant_t *pl = (hfsim_plant_t *)ctx;
    int gid = -1;
    double nrm[3] = {0, 0, 0};
    double d = mj_ray(pl->m, pl->d, origin, dir, pl->ray_groups, 1, pl->body, &gid, nrm);
    if (geom) *geom = d >= 0.0 ? gid : -1;
    if (normal) {
        normal[0] = nrm[0];
        normal[1] = nrm[1];
        normal[2] = nrm[2];
    }
    return d >= 0.0 ? d : -1.0;
}

static double scene_texture(void *ctx, int geom) {
    const hfsim_plant_t *pl = (const hfsim_plant_t *)ctx;
    if (geom < 0 || geom >= (int)pl->m->ngeom) return 0.0;
    if (pl->m->nuser_geom < 1) return 1.0;
    double t = pl->m->geom_user[(size_t)geom * (size_t)pl->m->nuser_geom];
    if (!(t >= 0.0)) return 0.0;
    return t > 1.0 ? 1.0 : t;
}

hfsim_scene_t hfsim_plant_scene(hfsim_plant_t *pl) {
    hfsim_scene_t s;
    s.ctx = pl;
    s.ray = scene_ray;
    s.texture = scene_texture;
    return s;
}

/* The substep's IMU interpolation ends (hfsim_plant_imu_truth). */
static void imu_prepare(hfsim_plant_t *pl) {
    const hfsim_truth_t *a = &pl->x_prev, *b = &pl->x;
    double R0[9], R1[9];
    quat_to_mat(a->quat, R0);
    quat_to_mat(b->quat, R1);
    double fw[3] = {b->acc_ms2[0] - pl->g[0], b->acc_ms2[1] - pl->g[1], b->acc_ms2[2] - pl->g[2]};
    mat_t_vec(R0, fw, pl->imu_f0);
    mat_t_vec(R1, fw, pl->imu_f1);
    cross(b->alpha_rads2, pl->p.imu_pos_m, pl->imu_ar);
}

/* ---------------------------------------------------------------------------------------------
 * MuJoCo work that cannot change the result (plant.h, dsbl_base and skip_*)
 * ------------------------------------------------------------------------------------------- */
static int is_under(const mjModel *m, int b, int root);

static int all_zero(const double *v, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (v[i] != 0.0) return 0;
    return 1;
}

static void skip_setup(hfsim_plant_t *pl) {
    const mjModel *m = pl->m;
    const mjData *d = pl->d;
    /* passive forces: none anywhere -> springs and dampers off (mj_passive would add zeros) */
    int passive = m->ntendon > 0 || m->nflex > 0 || m->opt.density != 0.0 || m->opt.viscosity != 0.0 ||
                  !all_zero(m->jnt_stiffness, (size_t)m->njnt) || !all_zero(m->dof_damping, (size_t)m->nv) ||
                  !all_zero(m->body_gravcomp, (size_t)m->nbody) ||
                  !all_zero(m->jnt_stiffnesspoly, (size_t)m->njnt * mjNPOLY) ||
                  !all_zero(m->dof_dampingpoly, (size_t)m->nv * mjNPOLY);
    pl->dsbl_base = m->opt.disableflags | mjDSBL_SENSOR | (passive ? 0 : (mjDSBL_SPRING | mjDSBL_DAMPER)) |
                    (m->nu == 0 ? mjDSBL_ACTUATION : 0);

    pl->skip_ok = 0;
    pl->n_skip_geom = 0;
    if (m->npair > 0 || m->nflex > 0 || mjcb_contactfilter ||
        (m->opt.enableflags & (mjENBL_OVERRIDE | mjENBL_SLEEP | mjENBL_SPECULATIVE)) ||
        (m->opt.disableflags & (mjDSBL_CONSTRAINT | mjDSBL_CONTACT)))
        return;
    /* the robot: rigid (no joints below its free joint), collidable geoms with a bounding sphere */
    const int b = pl->body;
    double R[9];
    for (int k = 0; k < 9; ++k) R[k] = d->xmat[9 * b + k];
    double radius = 0.0;
    int rtype = 0, raff = 0, nrobot = 0;
    for (int g = 0; g < (int)m->ngeom; ++g) {
        const int gb = m->geom_bodyid[g];
        if (!is_under(m, gb, b)) continue;
        if (gb != b && m->body_jntnum[gb] != 0) return;
        if (m->geom_contype[g] == 0 && m->geom_conaffinity[g] == 0) continue;
        if (!(m->geom_rbound[g] > 0.0)) return; /* a robot plane or an unbounded geom */
        double rel[3] = {d->geom_xpos[3 * g] - d->xpos[3 * b], d->geom_xpos[3 * g + 1] - d->xpos[3 * b + 1],
                         d->geom_xpos[3 * g + 2] - d->xpos[3 * b + 2]};
        double loc[3];
        mat_t_vec(R, rel, loc); /* body frame: fixed for a rigid robot */
        const double r = sqrt(dot(loc, loc)) + m->geom_rbound[g] + m->geom_margin[g] + m->geom_gap[g];
        if (r > radius) radius = r;
        rtype |= m->geom_contype[g];
        raff |= m->geom_conaffinity[g];
        nrobot++;
    }
    for (int bb = 1; bb < (int)m->nbody; ++bb)
        if (bb != b && is_under(m, bb, b) && m->body_jntnum[bb] != 0) return;
    pl->skip_radius_m = radius;
    /* the scene geoms that could touch it: static (welded to the world, not mocap) */
    int n = 0;
    for (int g = 0; g < (int)m->ngeom; ++g) {
        const int gb = m->geom_bodyid[g];
        if (is_under(m, gb, b)) continue;
        if (!(m->geom_contype[g] & raff) && !(rtype & m->geom_conaffinity[g])) continue;
        if (nrobot == 0) continue;
        if (m->body_weldid[gb] != 0 || m->body_mocapid[gb] >= 0) return; /* a moving scene geom */
        if (n >= HFSIM_SKIP_GEOMS) return;
        const int plane = m->geom_type[g] == mjGEOM_PLANE;
        if (!plane && !(m->geom_rbound[g] > 0.0)) return;
        for (int k = 0; k < 3; ++k) {
            pl->skip_p[n][k] = d->geom_xpos[3 * g + k];
            pl->skip_n[n][k] = d->geom_xmat[9 * g + 3 * k + 2]; /* the plane's local z in the world */
        }
        pl->skip_plane[n] = plane;
        pl->skip_r[n] = (plane ? 0.0 : m->geom_rbound[g]) + m->geom_margin[g] + m->geom_gap[g];
        n++;
    }
    pl->n_skip_geom = n;
    pl->skip_ok = 1;
}

/* 1 when no contact can be found at the current configuration (the robot's bounding sphere clear
 * of every scene geom's bounding sphere or plane, margins and gaps included, with 1 um to spare) */
static int contact_free(const hfsim_plant_t *pl) {
    if (!pl->skip_ok) return 0;
    const double *c = pl->d->qpos + pl->qpos_adr;
    const double rr = pl->skip_radius_m + 1e-6;
    for (int i = 0; i < pl->n_skip_geom; ++i) {
        const double dx = c[0] - pl->skip_p[i][0], dy = c[1] - pl->skip_p[i][1], dz = c[2] - pl->skip_p[i][2];
        if (pl->skip_plane[i]) {
            const double s = dx * pl->skip_n[i][0] + dy * pl->skip_n[i][1] + dz * pl->skip_n[i][2];
            if (!(s > rr + pl->skip_r[i])) return 0;
        } else {
            const double lim = rr + pl->skip_r[i];
            if (!(dx * dx + dy * dy + dz * dz > lim * lim)) return 0;
        }
    }
    return 1;
}

/* ---------------------------------------------------------------------------------------------
 * init / reset / state
 * ------------------------------------------------------------------------------------------- */
/* The physics copy of the MJCF leaves out what cannot act: the robot's visual-only geoms
 * (contype = conaffinity = 0: no contact; the plant sets the body's mass and inertia itself; the
 * rays exclude the robot), every site (mj_ray ignores sites; the plant takes its sensor positions
 * from the parameters), the cameras and the lights. MuJoCo would otherwise update their poses
 * every substep (a robot drawn from ~30 component boxes costs ~30 % of a fast-mode step). The
 * MJCF itself, with all of them, stays what viewers and renderers load. */
static void strip_visual_only(mjSpec *spec) {
    mjsBody *robot = mjs_findBody(spec, "robot");
    mjsElement *gone[1024];
    int n = 0;
    if (robot) {
        for (mjsElement *el = mjs_firstChild(robot, mjOBJ_GEOM, 1); el && n < 1024;
             el = mjs_nextChild(robot, el, 1)) {
            mjsGeom *g = mjs_asGeom(el);
            if (g && g->contype == 0 && g->conaffinity == 0) gone[n++] = el;
        }
    }
    const mjtObj kinds[3] = {mjOBJ_SITE, mjOBJ_CAMERA, mjOBJ_LIGHT};
    for (int k = 0; k < 3; ++k)
        for (mjsElement *el = mjs_firstElement(spec, kinds[k]); el && n < 1024; el = mjs_nextElement(spec, el))
            gone[n++] = el;
    for (int i = 0; i < n; ++i) mjs_delete(spec, gone[i]);
}

static int is_under(const mjModel *m, int b, int root) {
    while (b > 0) {
        if (b == root) return 1;
        b = m->body_parentid[b];
    }
    return 0;
}

int hfsim_plant_init(hfsim_plant_t *pl, const hfsim_params_t *p, const char *xml,
                     const char *asset_dir, char *err, size_t err_size) {
    memset(pl, 0, sizeof(*pl));
    if (err && err_size) err[0] = '\0';
    pl->p = *p;
    if (!(p->mass_kg > 0.0) || !(p->inertia_kgm2[0] > 0.0) || !(p->inertia_kgm2[1] > 0.0) ||
        !(p->inertia_kgm2[2] > 0.0)) {
        set_err(err, err_size, "plant: mass_kg and inertia_kgm2 must be positive (mass_kg %g)", p->mass_kg);
        return 1;
    }
    if (!(p->tick_hz > 0.0)) {
        set_err(err, err_size, "plant: tick_hz must be positive (got %g)", p->tick_hz);
        return 1;
    }
    pl->reference = p->mode > 0.5;
    pl->physics_hz = pl->reference ? p->physics_hz_reference : p->physics_hz_fast;
    const char *which = pl->reference ? "physics_hz_reference" : "physics_hz_fast";
    double ratio = pl->physics_hz / p->tick_hz;
    double sub = floor(ratio + 0.5);
    if (!(sub >= 1.0) || fabs(ratio - sub) > 1e-9 * ratio || sub > 1e6) {
        set_err(err, err_size, "plant: %s must be a whole multiple of tick_hz (ratio %g)", which, ratio);
        return 1;
    }
    pl->substeps = (int)sub;
    pl->h = 1.0 / pl->physics_hz;

    char mjerr[1000] = "";
    mjSpec *spec = mj_parseXMLString(xml ? xml : "", NULL, mjerr, (int)sizeof(mjerr));
    if (!spec) {
        set_err(err, err_size, "MJCF parse error: %s", mjerr);
        return 1;
    }
    if (asset_dir && asset_dir[0]) mjs_setString(spec->modelfiledir, asset_dir);
    strip_visual_only(spec);
    mjModel *m = mj_compile(spec, NULL);
    if (!m) {
        /* something referred to a stripped element (a sensor on a site, say): the full model */
        mj_deleteSpec(spec);
        spec = mj_parseXMLString(xml, NULL, mjerr, (int)sizeof(mjerr));
        if (spec && asset_dir && asset_dir[0]) mjs_setString(spec->modelfiledir, asset_dir);
        m = spec ? mj_compile(spec, NULL) : NULL;
        if (!m) {
            set_err(err, err_size, "MJCF compile error: %s", spec ? mjs_getError(spec) : mjerr);
            if (spec) mj_deleteSpec(spec);
            return 1;
        }
    }
    mj_deleteSpec(spec);

    int body = mj_name2id(m, mjOBJ_BODY, "robot");
    if (body < 0) {
        set_err(err, err_size, "MJCF: no body named 'robot'");
        mj_deleteModel(m);
        return 1;
    }
    int jnt = m->body_jntadr[body];
    if (jnt < 0 || m->body_jntnum[body] != 1 || m->jnt_type[jnt] != mjJNT_FREE || m->body_parentid[body] != 0) {
        set_err(err, err_size, "MJCF: body 'robot' must be a child of the world with exactly one free joint");
        mj_deleteModel(m);
        return 1;
    }
    for (int b = 1; b < (int)m->nbody; ++b) {
        if (b != body && is_under(m, b, body) && m->body_mass[b] > 1e-12) {
            const char *nm = mj_id2name(m, mjOBJ_BODY, b);
            set_err(err, err_size,
                    "MJCF: body '%s' under 'robot' has mass %g; the plant takes mass and inertia from the "
                    "parameters (mass_kg, inertia_kgm2): give the robot's sub-bodies no mass",
                    nm ? nm : "?", m->body_mass[b]);
            mj_deleteModel(m);
            return 1;
        }
    }
    pl->mjcf_mass_kg = m->body_subtreemass[body];
    /* the parameters are the truth: CoM at the body origin, principal axes = body axes */
    m->body_mass[body] = p->mass_kg;
    for (int i = 0; i < 3; ++i) {
        m->body_inertia[3 * body + i] = p->inertia_kgm2[i];
        m->body_ipos[3 * body + i] = 0.0;
    }
    m->body_iquat[4 * body] = 1.0;
    m->body_iquat[4 * body + 1] = m->body_iquat[4 * body + 2] = m->body_iquat[4 * body + 3] = 0.0;
    /* the plant's own timestep and integrator (semi-implicit Euler: the scheme the plant tests
     * bound; the forces are explicit anyway and a free body has no joint damping for the implicit
     * integrators to treat); the scene's <option> is for interactive viewing */
    m->opt.timestep = pl->h;
    m->opt.integrator = mjINT_EULER;

    mjData *d = mj_makeData(m);
    if (!d) {
        set_err(err, err_size, "MuJoCo: mj_makeData failed");
        mj_deleteModel(m);
        return 1;
    }
    mj_setConst(m, d);
    mj_forward(m, d); /* poses for skip_setup */

    /* rays see every geom group except one the robot owns alone */
    int robot_uses[6] = {0}, other_uses[6] = {0};
    for (int g = 0; g < (int)m->ngeom; ++g) {
        int grp = m->geom_group[g];
        if (grp < 0 || grp >= 6) continue;
        if (is_under(m, m->geom_bodyid[g], body)) robot_uses[grp] = 1;
        else other_uses[grp] = 1;
    }
    for (int g = 0; g < 6; ++g) pl->ray_groups[g] = (unsigned char)!(robot_uses[g] && !other_uses[g]);

    pl->m = m;
    pl->d = d;
    pl->body = body;
    pl->qpos_adr = m->jnt_qposadr[jnt];
    pl->qvel_adr = m->jnt_dofadr[jnt];
    skip_setup(pl);
    m->opt.disableflags = pl->dsbl_base;
    for (int i = 0; i < 3; ++i) pl->g[i] = m->opt.gravity[i];
    double gn = sqrt(dot(pl->g, pl->g));
    pl->hover_lift_n = p->mass_kg * (gn > 0.0 ? gn : 9.80665) / HFSIM_MODULES;
    pl->lift_max_n = 0.0;
    for (int i = 0; i < HFSIM_MODULES; ++i) pl->lift_max_n += p->lift_table_n[i][HFSIM_TABLE - 1];
    /* the disturbances' per-tick AR(1) coefficients (off: sigma <= 0 or tau <= 0) */
    const double dt_tick = 1.0 / p->tick_hz;
    pl->lift_noise_phi = pl->lift_noise_kick = 0.0;
    pl->gust_phi = pl->gust_kick = 0.0;
    if (p->lift_noise_frac > 0.0 && p->lift_noise_tau_s > 0.0) {
        pl->lift_noise_phi = exp(-dt_tick / p->lift_noise_tau_s);
        pl->lift_noise_kick = p->lift_noise_frac * sqrt(-expm1(-2.0 * dt_tick / p->lift_noise_tau_s));
    }
    if (p->gust_force_n > 0.0 && p->gust_tau_s > 0.0) {
        pl->gust_phi = exp(-dt_tick / p->gust_tau_s);
        pl->gust_kick = p->gust_force_n * sqrt(-expm1(-2.0 * dt_tick / p->gust_tau_s));
    }
    pl->dist_seed = 0;
    pl->lag_k = p->dea_tau_s > 0.0 ? -expm1(-pl->h / p->dea_tau_s) : 1.0;
    pl->lag_mean_k = p->dea_tau_s > 0.0 ? pl->lag_k * p->dea_tau_s / pl->h : 0.0;
    hfsim_plant_reset(pl);
    return 0;
}

void hfsim_plant_free(hfsim_plant_t *pl) {
    if (pl->d) mj_deleteData(pl->d);
    if (pl->m) mj_deleteModel(pl->m);
    pl->d = NULL;
    pl->m = NULL;
}

void hfsim_plant_reset(hfsim_plant_t *pl) {
    pl->m->opt.disableflags = pl->dsbl_base;
    mj_resetData(pl->m, pl->d);
    mj_forward(pl->m, pl->d);
    pl->n_sub = 0;
    pl->n_sub_contact_free = 0;
    pl->t_s = 0.0;
    for (int i = 0; i < HFSIM_MODULES; ++i) {
        pl->amp_cmd_v[i] = pl->amp_v[i] = pl->lift0_n[i] = pl->lift_n[i] = 0.0;
        pl->ge_gain[i] = 1.0;
        pl->ge_height_m[i] = -1.0;
    }
    pl->phase_tick_rad = 0.0;
    pl->t_tick_s = 0.0;
    pl->drive_on = 0;
    memset(pl->force_w, 0, sizeof(pl->force_w));
    memset(pl->torque_w, 0, sizeof(pl->torque_w));
    memset(pl->rip_sf_c2, 0, sizeof(pl->rip_sf_c2));
    memset(pl->rip_sf_s1, 0, sizeof(pl->rip_sf_s1));
    memset(pl->rip_w_s2, 0, sizeof(pl->rip_w_s2));
    memset(pl->rip_w_c1, 0, sizeof(pl->rip_w_c1));
    memset(pl->d->qacc, 0, sizeof(double) * (size_t)pl->m->nv);
    read_truth(pl, &pl->x);
    pl->x_prev = pl->x;
    imu_prepare(pl);
    hfsim_plant_seed(pl, pl->dist_seed);
}

void hfsim_plant_seed(hfsim_plant_t *pl, uint64_t seed) {
    const hfsim_params_t *p = &pl->p;
    pl->dist_seed = seed;
    hfsim_sensor_seed(&pl->dist_rng, seed, DIST_TAG);
    /* stationary start: the process has run forever before t = 0 (a zero start would make the
     * first ~3 tau of every flight quieter than the rest) */
    const int lift_on = pl->lift_noise_kick > 0.0, gust_on = pl->gust_kick > 0.0;
    for (int i = 0; i < HFSIM_MODULES; ++i)
        pl->lift_noise[i] = lift_on ? p->lift_noise_frac * hfsim_rng_normal(&pl->dist_rng) : 0.0;
    for (int k = 0; k < 2; ++k) pl->gust_n[k] = gust_on ? p->gust_force_n * hfsim_rng_normal(&pl->dist_rng) : 0.0;
}

/* One tick of the disturbances (exact AR(1) of the Gauss-Markov processes over 1 / tick_hz). The
 * draws are made whether or not the drive is on, so the realisation does not depend on when the
 * robot takes off. */
static void disturbance_tick(hfsim_plant_t *pl) {
    if (pl->lift_noise_kick > 0.0)
        for (int i = 0; i < HFSIM_MODULES; ++i)
            pl->lift_noise[i] = pl->lift_noise_phi * pl->lift_noise[i] + pl->lift_noise_kick * hfsim_rng_normal(&pl->dist_rng);
    if (pl->gust_kick > 0.0)
        for (int k = 0; k < 2; ++k)
            pl->gust_n[k] = pl->gust_phi * pl->gust_n[k] + pl->gust_kick * hfsim_rng_normal(&pl->dist_rng);
}

void hfsim_plant_set_state(hfsim_plant_t *pl, const double pos[3], const double quat[4],
                           const double vel[3], const double omega_body[3]) {
    double *qp = pl->d->qpos + pl->qpos_adr, *qv = pl->d->qvel + pl->qvel_adr;
    if (pos) memcpy(qp, pos, 3 * sizeof(double));
    if (quat) {
        double n = sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3]);
        for (int i = 0; i < 4; ++i) qp[3 + i] = n > 0.0 ? quat[i] / n : (i == 0);
    }
    if (vel) memcpy(qv, vel, 3 * sizeof(double));
    if (omega_body) memcpy(qv + 3, omega_body, 3 * sizeof(double));
    pl->m->opt.disableflags = pl->dsbl_base;
    mj_forward(pl->m, pl->d);
    memset(pl->d->qacc, 0, sizeof(double) * (size_t)pl->m->nv);
    read_truth(pl, &pl->x);
    pl->x_prev = pl->x;
    imu_prepare(pl);
}

/* ---------------------------------------------------------------------------------------------
 * forces
 * ------------------------------------------------------------------------------------------- */
double hfsim_plant_phase(const hfsim_plant_t *pl, double t_s) {
    return pl->phase_tick_rad + 2.0 * PI * pl->p.flap_hz * (t_s - pl->t_tick_s);
}

void hfsim_plant_begin_tick(hfsim_plant_t *pl, const hf_output_t *out) {
    for (int i = 0; i < HFSIM_MODULES; ++i) {
        double a = out && out->drive_enabled ? (double)out->amplitude_v[i] : 0.0;
        pl->amp_cmd_v[i] = a > 0.0 ? a : 0.0; /* NaN and negative: no drive */
    }
    double ph = out ? (double)out->phase_rad : 0.0;
    pl->phase_tick_rad = isfinite(ph) ? ph : 0.0;
    pl->t_tick_s = pl->t_s;
    pl->drive_on = out && out->drive_enabled;
    disturbance_tick(pl);

    /* ground effect: one downward ray per module lift centre, once per tick (the height changes
     * by < 0.2 mm per tick at 10 cm/s; docs/model.md) */
    const hfsim_params_t *p = &pl->p;
    if (p->ge_radius_m > 0.0) {
        double R[9], down[3] = {0.0, 0.0, -1.0};
        quat_to_mat(pl->x.quat, R);
        hfsim_scene_t sc = hfsim_plant_scene(pl);
        for (int i = 0; i < HFSIM_MODULES; ++i) {
            double rw[3], o[3];
            mat_vec(R, p->module_pos_m[i], rw);
            for (int k = 0; k < 3; ++k) o[k] = pl->x.pos_m[k] + rw[k];
            int geom = -1;
            double hgt = sc.ray(sc.ctx, o, down, NULL, &geom);
            pl->ge_height_m[i] = hgt;
            double gain = 1.0;
            if (hgt > 0.0) {
                double r = p->ge_radius_m / (4.0 * hgt);
                double den = 1.0 - r * r;
                double cap = p->ge_max_gain > 1.0 ? p->ge_max_gain : 1.0;
                gain = den > 1.0 / cap ? 1.0 / den : cap;
            } else if (hgt == 0.0) {
                gain = p->ge_max_gain > 1.0 ? p->ge_max_gain : 1.0;
            }
            pl->ge_gain[i] = gain;
        }
    } else {
        for (int i = 0; i < HFSIM_MODULES; ++i) pl->ge_gain[i] = 1.0;
    }
}

static void ripple_coefficients(hfsim_plant_t *pl) {
    const hfsim_params_t *p = &pl->p;
    double Fc2[3] = {0, 0, 0}, Fs1[3] = {0, 0, 0}, Tc2[3] = {0, 0, 0}, Ts1[3] = {0, 0, 0};
    for (int i = 0; i < HFSIM_MODULES; ++i) {
        double L = pl->lift_n[i];
        if (L == 0.0) continue;
        double fl[3], fd[3] = {p->ripple_drag_frac * L, 0.0, 0.0}, t[3];
        for (int k = 0; k < 3; ++k) fl[k] = -p->ripple_lift_frac * L * p->module_axis[i][k];
        cross(p->module_pos_m[i], fl, t);
        for (int k = 0; k < 3; ++k) {
            Fc2[k] += fl[k];
            Tc2[k] += t[k];
            Fs1[k] += fd[k];
        }
        cross(p->module_pos_m[i], fd, t);
        for (int k = 0; k < 3; ++k) Ts1[k] += t[k];
    }
    double ac2[3], as1[3], wf = 2.0 * PI * p->flap_hz;
    for (int k = 0; k < 3; ++k) {
        ac2[k] = Tc2[k] / p->inertia_kgm2[k];
        as1[k] = Ts1[k] / p->inertia_kgm2[k];
    }
    double x1[3], x2[3];
    cross(ac2, p->imu_pos_m, x1);
    cross(as1, p->imu_pos_m, x2);
    for (int k = 0; k < 3; ++k) {
        pl->rip_sf_c2[k] = Fc2[k] / p->mass_kg + x1[k];
        pl->rip_sf_s1[k] = Fs1[k] / p->mass_kg + x2[k];
        pl->rip_w_s2[k] = wf > 0.0 ? ac2[k] / (2.0 * wf) : 0.0;
        pl->rip_w_c1[k] = wf > 0.0 ? -as1[k] / wf : 0.0;
    }
}

void hfsim_plant_ripple(const hfsim_plant_t *pl, double t_s, double sf[3], double w[3]) {
    double ph = hfsim_plant_phase(pl, t_s);
    hfsim_plant_ripple_cs(pl, cos(ph), sin(ph), sf, w);
}

void hfsim_plant_ripple_cs(const hfsim_plant_t *pl, double c1, double s1, double sf[3], double w[3]) {
    const double c2 = c1 * c1 - s1 * s1, s2 = 2.0 * s1 * c1;
    for (int k = 0; k < 3; ++k) {
        sf[k] = pl->rip_sf_c2[k] * c2 + pl->rip_sf_s1[k] * s1;
        w[k] = pl->rip_w_s2[k] * s2 + pl->rip_w_c1[k] * c1;
    }
}

void hfsim_plant_substep(hfsim_plant_t *pl) {
    const hfsim_params_t *p = &pl->p;
    const double *qp = pl->d->qpos + pl->qpos_adr, *qv = pl->d->qvel + pl->qvel_adr;
    double q[4] = {qp[3], qp[4], qp[5], qp[6]}, R[9];
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int i = 0; i < 4; ++i) q[i] /= n > 0.0 ? n : 1.0;
    quat_to_mat(q, R);
    const double v[3] = {qv[0], qv[1], qv[2]}, wb[3] = {qv[3], qv[4], qv[5]};
    double ww[3];
    mat_vec(R, wb, ww);

    /* DEA lag (exact for the command held over the substep) and the lift over the substep: the
     * table at the substep's MEAN amplitude, cmd + (A0 - cmd) tau/h (1 - exp(-h/tau)) (exact
     * impulse while the amplitude stays on one linear piece of the table; the end value would
     * lead the lift by h/2: 1 ms at 480 Hz) */
    for (int i = 0; i < HFSIM_MODULES; ++i) {
        const double a0 = pl->amp_v[i], cmd = pl->amp_cmd_v[i];
        const double mean = cmd + (a0 - cmd) * pl->lag_mean_k;
        pl->amp_v[i] = a0 + (cmd - a0) * pl->lag_k;
        pl->lift0_n[i] = hfsim_table_lift(p, i, mean);
        const double gain = 1.0 + pl->lift_noise[i]; /* at 0 for e_i < -1 (1/sigma sigmas): no negative lift */
        pl->lift_n[i] = pl->lift0_n[i] * pl->ge_gain[i] * (gain > 0.0 ? gain : 0.0);
    }
    ripple_coefficients(pl);

    double s1 = 0.0, c2 = 0.0;
    if (pl->reference) {
        double ph = hfsim_plant_phase(pl, pl->t_s + 0.5 * pl->h); /* midpoint rule over the substep */
        s1 = sin(ph);
        c2 = cos(2.0 * ph);
    }
    double F[3] = {0, 0, 0}, T[3] = {0, 0, 0};
    const double ex_b[3] = {1.0, 0.0, 0.0};
    double ex_w[3];
    mat_vec(R, ex_b, ex_w);
    for (int i = 0; i < HFSIM_MODULES; ++i) {
        double rw[3], aw[3], f[3], vw[3], t[3];
        mat_vec(R, p->module_pos_m[i], rw);
        mat_vec(R, p->module_axis[i], aw);
        double L = pl->lift_n[i];
        double Lax = pl->reference ? L * (1.0 - p->ripple_lift_frac * c2) : L;
        double Ld = pl->reference ? p->ripple_drag_frac * L * s1 : 0.0;
        cross(ww, rw, vw);
        for (int k = 0; k < 3; ++k) vw[k] += v[k];
        double va = dot(vw, aw);
        double b = 0.0;
        if (pl->lift0_n[i] > 0.0 && pl->hover_lift_n > 0.0)
            b = p->drag_n_s_per_m / HFSIM_MODULES * sqrt(pl->lift0_n[i] / pl->hover_lift_n);
        for (int k = 0; k < 3; ++k) f[k] = Lax * aw[k] + Ld * ex_w[k] - b * (vw[k] - va * aw[k]);
        cross(rw, f, t);
        for (int k = 0; k < 3; ++k) {
            F[k] += f[k];
            T[k] += t[k];
        }
    }
    /* extra rotational damping (body) */
    double td_b[3], td_w[3];
    for (int k = 0; k < 3; ++k) td_b[k] = -p->rot_damping_nms[k] * wb[k];
    mat_vec(R, td_b, td_w);
    for (int k = 0; k < 3; ++k) T[k] += td_w[k];
    /* tether */
    F[0] += -p->tether_k_n_per_m * (qp[0] - p->tether_anchor_m[0]) - p->tether_c_n_s_per_m * v[0];
    F[1] += -p->tether_k_n_per_m * (qp[1] - p->tether_anchor_m[1]) - p->tether_c_n_s_per_m * v[1];
    F[2] += -p->tether_weight_n;
    /* gust (world horizontal), while the drive is on */
    if (pl->drive_on) {
        F[0] += pl->gust_n[0];
        F[1] += pl->gust_n[1];
    }

    /* the wrench as the free joint's generalized force: the force (world) on its translational
     * dofs, the torque about the body origin = CoM in BODY axes on its rotational ones: what
     * xfrc_applied at the CoM becomes through the body Jacobian, without MuJoCo computing that
     * Jacobian every substep (mj_xfrcAccumulate: ~10 % of mj_step here) */
    double *qf = pl->d->qfrc_applied + pl->qvel_adr, Tb[3];
    mat_t_vec(R, T, Tb);
    for (int k = 0; k < 3; ++k) {
        qf[k] = F[k];
        qf[3 + k] = Tb[k];
        pl->force_w[k] = F[k];
        pl->torque_w[k] = T[k];
    }
    const int free = contact_free(pl);
    pl->m->opt.disableflags = free ? (pl->dsbl_base | mjDSBL_CONSTRAINT | mjDSBL_ISLAND) : pl->dsbl_base;
    if (free) pl->n_sub_contact_free++;
    mj_step(pl->m, pl->d);
    pl->n_sub++;
    pl->t_s = (double)pl->n_sub / pl->physics_hz;
    pl->x_prev = pl->x;
    read_truth(pl, &pl->x);
    imu_prepare(pl);
}

/* ---------------------------------------------------------------------------------------------
 * IMU truth
 * ------------------------------------------------------------------------------------------- */
void hfsim_plant_imu_truth(const hfsim_plant_t *pl, double t_s, double sf[3], double w[3]) {
    const hfsim_truth_t *a = &pl->x_prev, *b = &pl->x;
    double span = b->t_s - a->t_s;
    double u = span > 0.0 ? (t_s - a->t_s) / span : 1.0;
    if (u < 0.0) u = 0.0;
    if (u > 1.0) u = 1.0;
    const double v = 1.0 - u;
    for (int k = 0; k < 3; ++k) w[k] = v * a->omega_rads[k] + u * b->omega_rads[k];
    const double *r = pl->p.imu_pos_m;
    double wr[3], wwr[3];
    cross(w, r, wr);
    cross(w, wr, wwr);
    for (int k = 0; k < 3; ++k) sf[k] = v * pl->imu_f0[k] + u * pl->imu_f1[k] + pl->imu_ar[k] + wwr[k];
}

double hfsim_plant_drive_frac(const hfsim_plant_t *pl) {
    if (!(pl->lift_max_n > 0.0)) return 0.0;
    double s = 0.0;
    for (int i = 0; i < HFSIM_MODULES; ++i) s += pl->lift0_n[i];
    double f = s / pl->lift_max_n;
    return f < 0.0 ? 0.0 : (f > 1.0 ? 1.0 : f);
}
