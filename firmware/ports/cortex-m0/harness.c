/* harness.c — the planner (planner.h) on a recorded observation stream, one hf_planner_update per
 * record, every output written out. Built twice from this one file:
 *   ARM (QEMU microbit, Cortex-M0, soft float, semihosting): also stamps each update with SysTick
 *     under -icount (instructions; calibrated by loops of known length, as the M4 harness does);
 *   host (the host compiler, the flight software's flags): the reference the ARM run must match.
 * Stream formats: python/hoverfly/planner_m0.py. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hoverfly/planner.h"

#if defined(__arm__)
#define M0_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#define SYST_CSR M0_REG(0xE000E010u)
#define SYST_RVR M0_REG(0xE000E014u)
#define SYST_CVR M0_REG(0xE000E018u)
#define SYST_MASK 0x00FFFFFFu
extern void initialise_monitor_handles(void);
extern uint32_t _estack, _stack_size;
static void stamp_start(void) {
    SYST_CSR = 0u;
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock */
    (void)SYST_CVR;
}
static inline uint32_t stamp(void) { return SYST_CVR; }
static inline uint32_t elapsed(uint32_t a, uint32_t b) { return (a - b) & SYST_MASK; }
/* a loop of 2n + a few instructions (subs, bne) */
static uint32_t __attribute__((noinline)) stamp_loop(uint32_t n) {
    uint32_t a = SYST_CVR;
    __asm__ volatile(".syntax unified\n1: subs %0, %0, #1\n\tbne 1b\n" : "+l"(n)::"cc");
    uint32_t b = SYST_CVR;
    return elapsed(a, b);
}
static uint32_t stack_used_bytes(void) {
    const uint32_t *lo = (const uint32_t *)((uintptr_t)&_estack - (uintptr_t)&_stack_size);
    const uint32_t *hi = (const uint32_t *)(uintptr_t)&_estack;
    const uint32_t *p = lo;
    while (p < hi && *p == 0x5A5A5A5Au) ++p;
    return (uint32_t)((uintptr_t)hi - (uintptr_t)p);
}
void hf_m0_fault(void);
void hf_m0_fault(void) {
    printf("hf_m0: FAULT\n");
    exit(3);
}
#else
static void stamp_start(void) {}
static inline uint32_t stamp(void) { return 0u; }
static inline uint32_t elapsed(uint32_t a, uint32_t b) { return a - b; }
static uint32_t stamp_loop(uint32_t n) { return n - n; }
static uint32_t stack_used_bytes(void) { return 0u; }
#endif

static hf_planner_t g_planner;
static hf_planner_input_t g_in;

static void die(const char *msg) {
    printf("hf_m0: %s\n", msg);
    exit(2);
}

static uint32_t rd32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static float rdf(const uint8_t *p) {
    uint32_t u = rd32(p);
    float f;
    memcpy(&f, &u, 4);
    return f;
}
static void wr32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static void wrf(uint8_t *p, float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    wr32(p, u);
}

static void read_exact(FILE *f, uint8_t *buf, size_t n, const char *what) {
    if (fread(buf, 1, n, f) != n) die(what);
}

#define REC_FIXED 64u  /* bytes of a record before its ToF samples */
#define OUT_BYTES 80u

int main(void) {
#if defined(__arm__)
    initialise_monitor_handles();
#endif
    stamp_start();
    FILE *in = fopen("m0_in.bin", "rb");
    if (!in) die("cannot open m0_in.bin");
    uint8_t h[16];
    read_exact(in, h, 16, "m0_in.bin: short header");
    if (memcmp(h, "HFP1", 4) != 0) die("m0_in.bin: not an HFP1 stream");
    uint32_t n = rd32(h + 4), n_params = rd32(h + 8);
    if (n_params * 4u != (uint32_t)sizeof(hf_planner_params_t)) die("m0_in.bin: params size differs from this build");
    hf_planner_params_t params;
    float *pp = (float *)(void *)&params;
    uint8_t b[REC_FIXED];
    for (uint32_t i = 0; i < n_params; ++i) {
        read_exact(in, b, 4, "m0_in.bin: short params");
        pp[i] = rdf(b);
    }
    hf_flower_prior_t prior;
    read_exact(in, b, 20, "m0_in.bin: short prior");
    for (int i = 0; i < 3; ++i) prior.pos_m[i] = rdf(b + 4 * i);
    prior.sigma_m = rdf(b + 12);
    prior.head_radius_m = rdf(b + 16);
    hf_planner_init(&g_planner, &params, &prior);

    FILE *out = fopen("m0_out.bin", "wb");
    if (!out) die("cannot open m0_out.bin");
    uint8_t oh[32];
    memset(oh, 0, sizeof oh);
    memcpy(oh, "HFQ1", 4);
    wr32(oh + 4, n);
    (void)stamp_loop(16u); /* warm up */
    wr32(oh + 8, 2000u);
    wr32(oh + 12, stamp_loop(1000u));
    wr32(oh + 16, 20000u);
    wr32(oh + 20, stamp_loop(10000u));
    wr32(oh + 24, (uint32_t)sizeof(hf_planner_t));
    wr32(oh + 28, (uint32_t)sizeof(hf_planner_input_t));
    if (fwrite(oh, 1, sizeof oh, out) != sizeof oh) die("write m0_out.bin");

    for (uint32_t k = 0; k < n; ++k) {
        read_exact(in, b, REC_FIXED, "m0_in.bin: short record");
        memset(&g_in, 0, sizeof g_in);
        g_in.t_s = rdf(b);
        for (int i = 0; i < 3; ++i) {
            g_in.nav_pos_m[i] = rdf(b + 4 + 4 * i);
            g_in.nav_vel_ms[i] = rdf(b + 16 + 4 * i);
            g_in.sp_pos_m[i] = rdf(b + 48 + 4 * i);
        }
        g_in.nav_yaw_rad = rdf(b + 28);
        g_in.alt_z_m = rdf(b + 32);
        g_in.alt_zdot_ms = rdf(b + 36);
        g_in.alt_valid = b[40] != 0u;
        g_in.lat_valid = b[41] != 0u;
        g_in.mode = b[42];
        g_in.airborne = b[43];
        uint32_t nt = rd32(b + 44);
        if (nt > HF_PLANNER_MAX_TOF) die("m0_in.bin: more ToF samples than HF_PLANNER_MAX_TOF");
        /* b + 60: reserved */
        g_in.n_tof = nt;
        for (uint32_t j = 0; j < nt; ++j) {
            uint8_t t[12];
            read_exact(in, t, 12, "m0_in.bin: short ToF sample");
            g_in.tof[j].t_s = rdf(t);
            g_in.tof[j].range_m = rdf(t + 4);
            g_in.tof[j].status = rdf(t + 8);
        }
        hf_planner_output_t o;
        uint32_t c0 = stamp();
        hf_planner_update(&g_planner, &g_in, &o);
        uint32_t c1 = stamp();
        uint8_t r[OUT_BYTES];
        memset(r, 0, sizeof r);
        r[0] = o.send ? 1u : 0u;
        r[1] = o.cmd.request;
        r[2] = o.phase;
        r[3] = o.done ? 1u : 0u;
        uint8_t *p = r + 4;
        for (int i = 0; i < 3; ++i, p += 4) wrf(p, o.cmd.target_m[i]);
        wrf(p, o.cmd.target_yaw_rad); p += 4;
        for (int i = 0; i < 4; ++i, p += 4) wrf(p, o.cmd.rate[i]);
        wrf(p, g_planner.head_m[0]); p += 4;
        wrf(p, g_planner.head_m[1]); p += 4;
        wrf(p, g_planner.elev_m); p += 4;
        wrf(p, g_planner.drift_u); p += 4;
        wrf(p, g_planner.drift_w); p += 4;
        wrf(p, g_planner.ht_ms); p += 4;
        wr32(p, g_planner.steps); p += 4;
        wr32(p, g_planner.chords); p += 4;
        wr32(p, elapsed(c0, c1)); p += 4;
        wr32(p, nt); p += 4;
        if (fwrite(r, 1, sizeof r, out) != sizeof r) die("write m0_out.bin");
    }
    uint8_t t[16];
    memcpy(t, "HFQE", 4);
    wr32(t + 4, stack_used_bytes());
    wr32(t + 8, n);
    wr32(t + 12, 0u);
    if (fwrite(t, 1, sizeof t, out) != sizeof t) die("write m0_out.bin");
    fclose(out);
    fclose(in);
    printf("hf_m0: %lu updates, stack %lu B\n", (unsigned long)n, (unsigned long)stack_used_bytes());
    return 0;
}
