/* loop.c — one 480 Hz tick of the simulated world and the trace (hfsim/loop.h). */
#include "hfsim/loop.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------------------------------------
 * the scene as the sensors see it: the plant's, with a ray counter
 * ------------------------------------------------------------------------------------------- */
static double counted_ray(void *ctx, const double origin[3], const double dir[3], double normal[3], int *geom) {
    hfsim_sim_t *s = (hfsim_sim_t *)ctx;
    s->n_rays++;
    hfsim_scene_t sc = hfsim_plant_scene(&s->plant);
    return sc.ray(sc.ctx, origin, dir, normal, geom);
}

static double plant_texture(void *ctx, int geom) {
    hfsim_sim_t *s = (hfsim_sim_t *)ctx;
    hfsim_scene_t sc = hfsim_plant_scene(&s->plant);
    return sc.texture(sc.ctx, geom);
}

uint32_t hfsim_clock_us(const hfsim_sim_t *s, double t_s) {
    long long us = llround(t_s * 1e6);
    return (uint32_t)((uint64_t)us + (uint64_t)s->clock_offset_us);
}

static void ring_store(hfsim_sim_t *s, uint64_t tick, const hfsim_truth_t *x) {
    size_t k = (size_t)(tick % HFSIM_RING);
    memcpy(s->ring_pos[k], x->pos_m, sizeof(s->ring_pos[k]));
    memcpy(s->ring_quat[k], x->quat, sizeof(s->ring_quat[k]));
}

/* Truth at t_d = now - latency, interpolated between the stored tick ends (linear in position,
 * normalised-linear in attitude); clamped to what the ring holds. */
static void delayed_truth(const hfsim_sim_t *s, hfsim_truth_t *xd) {
    const hfsim_truth_t *x = &s->plant.x;
    *xd = *x;
    double lat = s->p.mocap_latency_s > 0.0 ? s->p.mocap_latency_s : 0.0;
    if (lat == 0.0) return;
    double f = (double)s->ticks - lat * s->p.tick_hz; /* fractional tick index */
    double oldest = s->ticks >= HFSIM_RING - 1 ? (double)(s->ticks - (HFSIM_RING - 2)) : 0.0;
    if (f < oldest) f = oldest;
    double n0 = floor(f);
    double u = f - n0;
    uint64_t i0 = (uint64_t)n0, i1 = i0 + 1 <= s->ticks ? i0 + 1 : i0;
    size_t a = (size_t)(i0 % HFSIM_RING), b = (size_t)(i1 % HFSIM_RING);
    double dq = 0.0, qn = 0.0;
    for (int k = 0; k < 4; ++k) dq += s->ring_quat[a][k] * s->ring_quat[b][k];
    double sg = dq < 0.0 ? -1.0 : 1.0;
    for (int k = 0; k < 3; ++k) xd->pos_m[k] = (1.0 - u) * s->ring_pos[a][k] + u * s->ring_pos[b][k];
    for (int k = 0; k < 4; ++k) {
        xd->quat[k] = (1.0 - u) * s->ring_quat[a][k] + u * sg * s->ring_quat[b][k];
        qn += xd->quat[k] * xd->quat[k];
    }
    qn = sqrt(qn);
    for (int k = 0; k < 4; ++k) xd->quat[k] /= qn;
    xd->t_s = f / s->p.tick_hz;
}

/* ---------------------------------------------------------------------------------------------
 * lifecycle
 * ------------------------------------------------------------------------------------------- */
/* What the IMU senses at internal sample time t (body frame): the plant's interpolated truth plus
 * the ripple term of the mode */
static void imu_input(hfsim_sim_t *s, double t, double sf[3], double w[3]) {
    const hfsim_plant_t *pl = &s->plant;
    hfsim_plant_imu_truth(pl, t, sf, w);
    /* vibration at the IMU = vibration_gain x the ripple, in both modes: fast mode adds
     * gain x analytic ripple to stroke-averaged physics; reference mode's physics holds the ripple
     * already, so it adds (gain - 1) x the same analytic ripple (docs/model.md) */
    double c = pl->reference ? s->p.vibration_gain - 1.0 : s->p.vibration_gain;
    if (c != 0.0) {
        double rsf[3], rw[3];
        /* the drive phase at t as a phasor: exact at the tick's first sample, then rotated by the
         * constant step between samples (16 sincos -> 1 per tick; drift ~1e-15) */
        if (!s->rip_valid) {
            double ph = hfsim_plant_phase(pl, t);
            s->rip_c = cos(ph);
            s->rip_s = sin(ph);
            s->rip_valid = 1;
        } else {
            double c0 = s->rip_c;
            s->rip_c = c0 * s->rip_dc - s->rip_s * s->rip_ds;
            s->rip_s = s->rip_s * s->rip_dc + c0 * s->rip_ds;
        }
        hfsim_plant_ripple_cs(pl, s->rip_c, s->rip_s, rsf, rw);
        for (int k = 0; k < 3; ++k) {
            sf[k] += c * rsf[k];
            w[k] += c * rw[k];
        }
    }
}

/* The flight software gets what a board's driver computes from the sensor's register: the
 * integer count times the LSB in float32 (not the double value rounded to float), so a recorder on
 * the board can store the count and replay rebuilds the same float. Without quantisation
 * (lsb <= 0) the value passes as it is. */
static float driver_value(double x, double lsb) {
    if (!(lsb > 0.0)) return (float)x;
    return (float)floor(x / lsb + 0.5) * (float)lsb;
}

static void imu_output(hfsim_sim_t *s, double t, const double g[3], const double a[3], hf_input_t *in) {
    if (!in) return;
    in->imu_new = true;
    in->imu_t_us = hfsim_clock_us(s, t);
    for (int k = 0; k < 3; ++k) {
        in->gyro_rads[k] = driver_value(g[k], s->p.imu_lsb_gyro_rads);
        in->acc_ms2[k] = driver_value(a[k], s->p.imu_lsb_acc_ms2);
    }
}

static void imu_sample_at(hfsim_sim_t *s, double t, hf_input_t *in) {
    double sf[3], w[3], g[3], a[3];
    imu_input(s, t, sf, w);
    s->n_imu_internal++;
    if (hfsim_imu_sample(&s->imu, &s->p, t, sf, w, hfsim_plant_drive_frac(&s->plant), g, a)) {
        s->n_imu_out++;
        imu_output(s, t, g, a, in);
    }
}

/* Fast mode with the IMU noise at the output rate: the substep's samples as one closed-form block
 * (hfsim_imu_block). Within the substep the IMU's input is exactly a combination of a few basis
 * functions of the sample index: the interpolated truth of hfsim_plant_imu_truth, lerp(f0, f1) +
 * alpha x r + w x (w x r) with w = lerp(w0, w1) (so the last term is quadratic in u), and the
 * analytic ripple at the drive phase (hfsim_plant_ripple_cs), u and the phase advancing by a
 * constant step per sample. */
static void imu_substep_block(hfsim_sim_t *s, hf_input_t *in) {
    const hfsim_plant_t *pl = &s->plant;
    const double imu_hz = s->p.imu_internal_hz;
    const double lim = (double)pl->n_sub * imu_hz * (1.0 + 1e-12);
    const uint64_t k0 = s->imu_k;
    /* the samples k0 .. k0 + n - 1 with k physics_hz <= lim (estimated, then settled exactly) */
    double est = floor(lim / pl->physics_hz) - (double)k0 + 1.0;
    int n = est > 0.0 ? (est < 1e6 ? (int)est : 1000000) : 0;
    while (n > 0 && (double)(k0 + (uint64_t)n - 1u) * pl->physics_hz > lim) n--;
    while ((double)(k0 + (uint64_t)n) * pl->physics_hz <= lim) n++;
    if (n == 0) return;
    const hfsim_truth_t *xa = &pl->x_prev, *xb = &pl->x;
    const double span = xb->t_s - xa->t_s;
    hfsim_imu_block_t b;
    b.n = n;
    b.dt = 1.0 / imu_hz;
    b.t0 = (double)k0 / imu_hz;
    b.u0 = span > 0.0 ? (b.t0 - xa->t_s) / span : 1.0;
    b.du = span > 0.0 ? b.dt / span : 0.0;
    const double ph0 = hfsim_plant_phase(pl, b.t0);
    b.c0 = cos(ph0);
    b.s0 = sin(ph0);
    b.delta = 2.0 * 3.14159265358979323846 * s->p.flap_hz / imu_hz;
    const double *r = s->p.imu_pos_m, *w0 = xa->omega_rads;
    double dw[3], f0[3], df[3];
    for (int k = 0; k < 3; ++k) {
        dw[k] = xb->omega_rads[k] - w0[k];
        f0[k] = pl->imu_f0[k];
        df[k] = pl->imu_f1[k] - pl->imu_f0[k];
    }
    /* w x (w x r) = w (w.r) - r |w|^2 with w = w0 + u dw */
    const double w0r = w0[0] * r[0] + w0[1] * r[1] + w0[2] * r[2], dwr = dw[0] * r[0] + dw[1] * r[1] + dw[2] * r[2];
    const double w0w0 = w0[0] * w0[0] + w0[1] * w0[1] + w0[2] * w0[2];
    const double w0dw = w0[0] * dw[0] + w0[1] * dw[1] + w0[2] * dw[2];
    const double dwdw = dw[0] * dw[0] + dw[1] * dw[1] + dw[2] * dw[2];
    const double c = s->p.vibration_gain; /* fast mode: gain x the analytic ripple */
    for (int k = 0; k < 3; ++k) {
        double *gw = b.coef[k], *gf = b.coef[3 + k];
        gw[0] = w0[k];
        gw[1] = dw[k];
        gw[2] = 0.0;
        gw[3] = c * pl->rip_w_c1[k];
        gw[4] = 0.0;
        gw[5] = 0.0;
        gw[6] = c * pl->rip_w_s2[k];
        gf[0] = f0[k] + pl->imu_ar[k] + (w0[k] * w0r - r[k] * w0w0);
        gf[1] = df[k] + (dw[k] * w0r + w0[k] * dwr - 2.0 * r[k] * w0dw);
        gf[2] = dw[k] * dwr - r[k] * dwdw;
        gf[3] = 0.0;
        gf[4] = c * pl->rip_sf_s1[k];
        gf[5] = c * pl->rip_sf_c2[k];
        gf[6] = 0.0;
    }
    double g[3], a[3];
    int last = -1;
    const int outs = hfsim_imu_block(&s->imu, &s->p, &b, hfsim_plant_drive_frac(pl), g, a, &last);
    s->imu_k += (uint64_t)n;
    s->n_imu_internal += (uint64_t)n;
    if (outs > 0) {
        s->n_imu_out += (uint64_t)outs;
        imu_output(s, (double)(k0 + (uint64_t)last) / imu_hz, g, a, in);
    }
}

static void imu_substep_sampled(hfsim_sim_t *s, hf_input_t *in);

static void imu_substep(hfsim_sim_t *s, hf_input_t *in) {
    if (!s->plant.reference && s->p.imu_noise_at_output > 0.5) imu_substep_block(s, in);
    else imu_substep_sampled(s, in);
}

/* The IMU's internal samples t_j = j / imu_hz that fall in the substep just done (t_j <= its end;
 * cross-multiplied: exact for whole rates), in blocks: the same samples, the same order and the
 * same arithmetic as one hfsim_imu_sample per sample. */
#define IMU_BLOCK 64
static void imu_substep_sampled(hfsim_sim_t *s, hf_input_t *in) {
    const hfsim_plant_t *pl = &s->plant;
    const double imu_hz = s->p.imu_internal_hz;
    const double lim = (double)pl->n_sub * imu_hz * (1.0 + 1e-12);
    const double df = hfsim_plant_drive_frac(pl); /* constant over the substep */
    double t[IMU_BLOCK], sf[IMU_BLOCK][3], w[IMU_BLOCK][3];
    while ((double)s->imu_k * pl->physics_hz <= lim) {
        int n = 0;
        while (n < IMU_BLOCK && (double)s->imu_k * pl->physics_hz <= lim) {
            t[n] = (double)s->imu_k / imu_hz;
            imu_input(s, t[n], sf[n], w[n]);
            n++;
            s->imu_k++;
        }
        s->n_imu_internal += (uint64_t)n;
        double g[3], a[3];
        int last = -1;
        const int outs = hfsim_imu_samples(&s->imu, &s->p, n, t, (const double(*)[3])sf, (const double(*)[3])w, df,
                                           g, a, &last);
        if (outs > 0) {
            s->n_imu_out += (uint64_t)outs;
            imu_output(s, t[last], g, a, in);
        }
    }
}

void hfsim_reset(hfsim_sim_t *s, uint64_t seed) {
    s->seed = seed;
    hfsim_plant_reset(&s->plant);
    hfsim_plant_seed(&s->plant, seed);
    hfsim_imu_init(&s->imu, &s->p, seed);
    hfsim_tof_init(&s->tof, &s->p, seed);
    hfsim_flow_init(&s->flow, &s->p, seed);
    hfsim_mocap_init(&s->mocap, &s->p, seed);
    s->ticks = 0;
    s->imu_k = 0;
    memset(&s->out, 0, sizeof(s->out));
    memset(&s->in, 0, sizeof(s->in));
    memcpy(s->mocap_pos, s->plant.x.pos_m, sizeof(s->mocap_pos));
    memcpy(s->mocap_quat, s->plant.x.quat, sizeof(s->mocap_quat));
    s->n_imu_internal = s->n_imu_out = s->n_tof = s->n_flow = s->n_rays = 0;
    ring_store(s, 0, &s->plant.x);
    /* the IMU's sample k = 0 at t = 0, so that its outputs (every 16th internal sample) fall on
     * the tick instants; that first output precedes the first flight step and is dropped */
    if (s->p.imu_internal_hz > 0.0) {
        imu_sample_at(s, 0.0, NULL);
        s->imu_k = 1;
    }
}

int hfsim_init(hfsim_sim_t *s, const hfsim_params_t *p, const char *mjcf, const char *asset_dir,
               uint64_t seed, char *err, size_t err_size) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    if (hfsim_plant_init(&s->plant, p, mjcf, asset_dir, err, err_size) != 0) return 1;
    s->scene.ctx = s;
    s->scene.ray = counted_ray;
    s->scene.texture = plant_texture;
    if (p->imu_internal_hz > 0.0) {
        double d = 2.0 * 3.14159265358979323846 * p->flap_hz / p->imu_internal_hz;
        s->rip_dc = cos(d);
        s->rip_ds = sin(d);
    }
    hfsim_reset(s, seed);
    return 0;
}

void hfsim_free(hfsim_sim_t *s) { hfsim_plant_free(&s->plant); }

void hfsim_set_state(hfsim_sim_t *s, const double pos[3], const double quat[4], const double vel[3],
                     const double omega_body[3]) {
    hfsim_plant_set_state(&s->plant, pos, quat, vel, omega_body);
    ring_store(s, s->ticks, &s->plant.x);
    if (s->ticks == 0 && s->p.imu_internal_hz > 0.0) { /* the IMU starts from the new state */
        hfsim_imu_init(&s->imu, &s->p, s->seed);
        s->n_imu_internal = s->n_imu_out = 0;
        imu_sample_at(s, 0.0, NULL);
        s->imu_k = 1;
    }
    memcpy(s->mocap_pos, s->plant.x.pos_m, sizeof(s->mocap_pos));
    memcpy(s->mocap_quat, s->plant.x.quat, sizeof(s->mocap_quat));
}

void hfsim_set_output(hfsim_sim_t *s, const hf_output_t *out) {
    if (out) s->out = *out;
    else memset(&s->out, 0, sizeof(s->out));
}

/* ---------------------------------------------------------------------------------------------
 * the tick
 * ------------------------------------------------------------------------------------------- */
static int16_t sat16(int32_t v) { return (int16_t)(v > 32767 ? 32767 : (v < -32768 ? -32768 : v)); }

void hfsim_tick(hfsim_sim_t *s, const hf_output_t *out, hf_input_t *in) {
    hfsim_plant_t *pl = &s->plant;
    const hfsim_params_t *p = &s->p;
    if (out) s->out = *out;
    memset(in, 0, sizeof(*in));
    hfsim_plant_begin_tick(pl, &s->out);
    s->rip_valid = 0;
    const double imu_hz = p->imu_internal_hz;
    int32_t fdx = 0, fdy = 0;
    for (int k = 0; k < pl->substeps; ++k) {
        hfsim_plant_substep(pl);
        if (imu_hz > 0.0) imu_substep(s, in);
        int16_t dx = 0, dy = 0;
        uint8_t sq = 0;
        if (hfsim_flow_update(&s->flow, p, &s->scene, &pl->x, pl->h, &dx, &dy, &sq)) {
            /* two frames within one tick (not at <= 480 fps): the register sums them */
            fdx += dx;
            fdy += dy;
            in->flow_new = true;
            in->flow_t_us = hfsim_clock_us(s, pl->t_s);
            in->flow_squal = sq;
            s->n_flow++;
        }
    }
    if (in->flow_new) {
        in->flow_dx = sat16(fdx);
        in->flow_dy = sat16(fdy);
    }
    double dist = 0.0, tmid = 0.0;
    uint8_t rel = 0;
    if (hfsim_tof_update(&s->tof, p, &s->scene, &pl->x, &dist, &rel, &tmid)) {
        in->tof_new = true;
        in->tof_t_us = hfsim_clock_us(s, tmid);
        in->tof_distance_m = driver_value(dist, 1e-3); /* the TMF8806 reports whole mm */
        in->tof_reliability = rel;
        s->n_tof++;
    }
    s->ticks++;
    ring_store(s, s->ticks, &pl->x);
    hfsim_truth_t xd;
    delayed_truth(s, &xd);
    double mocap_next = s->mocap.next_s;
    hfsim_mocap_update(&s->mocap, p, &xd, s->mocap_pos, s->mocap_quat);
    if (!(s->mocap.next_s == mocap_next)) {
        /* a new mocap sample (next_s moved on): to the flight software as the external pose, in
         * the world frame as it is (z = 0 at the floor; the flight software takes the x/y origin
         * at the take-off request), stamped with its capture time (now - mocap_latency_s) */
        in->ext_new = true;
        in->ext_t_us = hfsim_clock_us(s, xd.t_s);
        for (int i = 0; i < 3; ++i) in->ext_pos_m[i] = (float)s->mocap_pos[i];
        for (int i = 0; i < 4; ++i) in->ext_quat[i] = (float)s->mocap_quat[i];
    }
    in->t_us = hfsim_clock_us(s, pl->t_s);
    s->in = *in;
}

/* ---------------------------------------------------------------------------------------------
 * trace
 * ------------------------------------------------------------------------------------------- */
static size_t columns(hf_struct_id_t id) {
    size_t n = 0, c = 0;
    const hf_field_t *f = hf_fields(id, &n);
    for (size_t i = 0; i < n; ++i) c += f[i].count;
    return c;
}

size_t hfsim_input_columns(void) { return columns(HF_STRUCT_INPUT); }
size_t hfsim_output_columns(void) { return columns(HF_STRUCT_OUTPUT); }

static void put(double *dst, size_t row, const double *v, size_t n) {
    if (!dst) return;
    memcpy(dst + row * n, v, n * sizeof(double));
}

static void put_struct(double *dst, size_t row, hf_struct_id_t id, const void *base) {
    if (!dst) return;
    size_t n = 0;
    const hf_field_t *f = hf_fields(id, &n);
    size_t cols = columns(id), c = 0;
    double *r = dst + row * cols;
    for (size_t i = 0; i < n; ++i)
        for (size_t k = 0; k < f[i].count; ++k) r[c++] = hf_field_get(base, &f[i], k);
}

/* The truth, motion-capture and module-force columns of a trace row (both record paths). */
static void record_truth(const hfsim_sim_t *s, hfsim_trace_t *tr, size_t row) {
    const hfsim_plant_t *pl = &s->plant;
    const hfsim_truth_t *x = &pl->x;
    if (tr->t_s) tr->t_s[row] = x->t_s;
    put(tr->pos_m, row, x->pos_m, 3);
    put(tr->quat, row, x->quat, 4);
    put(tr->vel_ms, row, x->vel_ms, 3);
    put(tr->omega_rads, row, x->omega_rads, 3);
    put(tr->acc_ms2, row, x->acc_ms2, 3);
    put(tr->mocap_pos_m, row, s->mocap_pos, 3);
    put(tr->mocap_quat, row, s->mocap_quat, 4);
    put(tr->amp_true_v, row, pl->amp_v, HFSIM_MODULES);
    put(tr->lift_true_n, row, pl->lift_n, HFSIM_MODULES);
    put(tr->ge_gain, row, pl->ge_gain, HFSIM_MODULES);
    if (tr->thrust_true_n) {
        double T = 0.0;
        for (int i = 0; i < HFSIM_MODULES; ++i) T += pl->lift_n[i];
        tr->thrust_true_n[row] = T;
    }
}

void hfsim_record(const hfsim_sim_t *s, hfsim_trace_t *tr, size_t row, const hf_input_t *in,
                  const hf_output_t *out, const hf_flight_t *flight) {
    if (!tr || row >= tr->rows) return;
    record_truth(s, tr, row);
    if (in) put_struct(tr->input, row, HF_STRUCT_INPUT, in);
    if (out) put_struct(tr->output, row, HF_STRUCT_OUTPUT, out);
    if (flight && tr->state) {
        for (size_t j = 0; j < tr->n_state; ++j) {
            const hf_field_t *f = tr->state[j].field;
            double *dst = tr->state[j].data;
            if (!f || !dst) continue;
            for (size_t k = 0; k < f->count; ++k) dst[row * f->count + k] = hf_field_get(flight, f, k);
        }
    }
}

/* hfsim_run's recording plan: every recorded element of the input, output and flight-state structs
 * as (source address, destination in row 0, row stride), the float32 elements first, so that a row
 * is one tight loop of float -> double stores plus a short typed loop, instead of walking the
 * introspection tables per element and row (hf_field_get). The structs hfsim_run records are
 * always at the same addresses during a run (its own input, the sim's output, the flight), so the
 * addresses are resolved once. Same values as hfsim_record (the conversions are exact: float,
 * integers and bool to double). */
typedef struct {
    const unsigned char *src;
    double *dst;    /* row 0 */
    size_t stride;  /* doubles per row */
    uint8_t type;   /* hf_field_type_t */
} rec_elem_t;

typedef struct {
    rec_elem_t *e;  /* n_f32 float32 elements, then the others */
    size_t n, n_f32, cap;
    int ok;         /* 0: record through hfsim_record */
} rec_plan_t;

static void plan_add(rec_plan_t *pl, const void *base, const hf_field_t *f, double *dst, size_t stride,
                     int pass) {
    if (!pl->ok || !base) return;
    if ((pass == 0) != (f->type == HF_T_F32)) return;
    size_t es = 1;
    switch (f->type) {
    case HF_T_F32: case HF_T_U32: case HF_T_I32: es = 4; break;
    case HF_T_U16: case HF_T_I16: es = 2; break;
    case HF_T_U8: case HF_T_BOOL: es = 1; break;
    default: pl->ok = 0; return;
    }
    for (size_t k = 0; k < f->count; ++k) {
        if (pl->n >= pl->cap) {
            pl->ok = 0;
            return;
        }
        rec_elem_t *e = &pl->e[pl->n++];
        e->src = (const unsigned char *)base + f->offset + k * es;
        e->dst = dst + k;
        e->stride = stride;
        e->type = f->type;
    }
}

static void plan_struct(rec_plan_t *pl, const void *base, hf_struct_id_t id, double *dst, int pass) {
    if (!dst) return;
    size_t n = 0, c = 0;
    const hf_field_t *f = hf_fields(id, &n);
    const size_t cols = columns(id);
    for (size_t i = 0; i < n; ++i) {
        plan_add(pl, base, &f[i], dst + c, cols, pass);
        c += f[i].count;
    }
}

static void plan_build(rec_plan_t *pl, const hfsim_trace_t *tr, const hf_input_t *in, const hf_output_t *out,
                       const hf_flight_t *flight) {
    memset(pl, 0, sizeof(*pl));
    pl->ok = 1;
    if (!tr) return;
    size_t cap = (tr->input ? hfsim_input_columns() : 0) + (tr->output ? hfsim_output_columns() : 0);
    if (flight && tr->state)
        for (size_t j = 0; j < tr->n_state; ++j)
            if (tr->state[j].field && tr->state[j].data) cap += tr->state[j].field->count;
    pl->cap = cap;
    pl->e = (rec_elem_t *)malloc((cap ? cap : 1) * sizeof(rec_elem_t));
    if (!pl->e) {
        pl->ok = 0;
        return;
    }
    for (int pass = 0; pass < 2; ++pass) {
        plan_struct(pl, in, HF_STRUCT_INPUT, tr->input, pass);
        plan_struct(pl, out, HF_STRUCT_OUTPUT, tr->output, pass);
        if (flight && tr->state) {
            for (size_t j = 0; j < tr->n_state; ++j) {
                const hf_field_t *f = tr->state[j].field;
                if (f && tr->state[j].data) plan_add(pl, flight, f, tr->state[j].data, f->count, pass);
            }
        }
        if (pass == 0) pl->n_f32 = pl->n;
    }
}

static void plan_record(const rec_plan_t *pl, size_t row) {
    const rec_elem_t *e = pl->e;
    for (size_t i = 0; i < pl->n_f32; ++i) {
        float v;
        memcpy(&v, e[i].src, 4);
        e[i].dst[row * e[i].stride] = (double)v;
    }
    for (size_t i = pl->n_f32; i < pl->n; ++i) {
        const unsigned char *b = e[i].src;
        double v;
        switch (e[i].type) {
        case HF_T_U32: { uint32_t x; memcpy(&x, b, 4); v = (double)x; break; }
        case HF_T_I32: { int32_t x; memcpy(&x, b, 4); v = (double)x; break; }
        case HF_T_U16: { uint16_t x; memcpy(&x, b, 2); v = (double)x; break; }
        case HF_T_I16: { int16_t x; memcpy(&x, b, 2); v = (double)x; break; }
        case HF_T_U8: v = (double)b[0]; break;
        default: v = b[0] != 0 ? 1.0 : 0.0; break; /* HF_T_BOOL */
        }
        e[i].dst[row * e[i].stride] = v;
    }
}

/* hfsim_record with the struct fields from the plan */
static void record_planned(const hfsim_sim_t *s, hfsim_trace_t *tr, const rec_plan_t *pl, size_t row) {
    record_truth(s, tr, row);
    plan_record(pl, row);
}

size_t hfsim_run(hfsim_sim_t *s, hf_flight_t *flight, const hf_command_t *commands, size_t n,
                 hfsim_trace_t *trace) {
    hf_input_t in;
    hf_command_t none;
    memset(&none, 0, sizeof(none));
    rec_plan_t plan; /* built once per run */
    plan_build(&plan, trace, &in, &s->out, flight);
    for (size_t i = 0; i < n; ++i) {
        hfsim_tick(s, NULL, &in);
        if (flight) {
            hf_flight_step(flight, &in, commands ? &commands[i] : &none, &s->out);
        } else {
            /* open loop: the held drive keeps flapping, its phase advancing as hf_drive_update's */
            double ph = fmod((double)s->out.phase_rad + 2.0 * 3.14159265358979323846 * s->p.flap_hz / s->p.tick_hz,
                             2.0 * 3.14159265358979323846);
            s->out.phase_rad = (float)ph;
        }
        if (!trace || i >= trace->rows) continue;
        if (plan.ok) record_planned(s, trace, &plan, i);
        else hfsim_record(s, trace, i, &in, &s->out, flight);
    }
    free(plan.e);
    return n;
}
