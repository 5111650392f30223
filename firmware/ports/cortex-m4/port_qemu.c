/* port_qemu.c — port.h on QEMU's mps2-an386 (Cortex-M4F): the bare-metal harness.
 *
 * The "sensors" are a recorded stream read over semihosting (m4_in.bin in QEMU's working
 * directory: the input and command of every tick, written by python/hoverfly/m4.py); the "drive"
 * is a file (m4_out.bin: every tick's output, its instruction stamps and optionally the whole
 * hf_flight_t); the recorder's RAM is a 200 KB section (.recorder), dumped to m4_rec.bin at the
 * end. SysTick on the processor clock is the stamp: under `-icount shift=S` QEMU advances it by
 * 2^S ns per executed instruction and the mps2 clock is 25 MHz, so one count = 40 / 2^S
 * instructions (shift 6: 0.625, i.e. every instruction is resolved). The harness measures its own
 * calibration loops so the host can check that ratio. File formats: python/hoverfly/m4.py.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cm4.h"
#include "hoverfly/flight.h"
#include "hoverfly/port.h"
#include "hoverfly/recorder.h"
#include "stream_format.h"

#define OUT_MAGIC "HFO1"
#define REC_BYTES (200u * 1024u)

#ifndef HF_M4_PROFILED
#define HF_M4_PROFILED 0
#endif

extern void initialise_monitor_handles(void);
extern uint32_t _estack, _stack_size;

/* ---- state (static: the flight software itself never allocates) --------------------------- */
static hf_flight_params_t g_params;
static hf_flight_t g_flight;
static hf_recorder_t g_rec;
static hf_recorder_config_t g_rec_cfg;
static uint32_t g_rec_mem[REC_BYTES / 4u] __attribute__((section(".recorder"), aligned(8)));
static FILE *g_in, *g_out, *g_dump;
static uint32_t g_n_ticks, g_tick, g_flags, g_ring_bytes;
static hf_command_t g_cmd_in;
static uint32_t g_cost[3];       /* counts: step, recorder; recorder events (bits) */
volatile uint32_t hf_stage_stamp[HF_STAGE_COUNT];

static void die(const char *msg) {
    printf("hf_m4: %s\n", msg);
    exit(2);
}

void hf_port_fault(void) {
    printf("hf_m4: FAULT cfsr=%08lx hfsr=%08lx bfar=%08lx tick=%lu\n", (unsigned long)SCB_CFSR,
           (unsigned long)SCB_HFSR, (unsigned long)SCB_BFAR, (unsigned long)g_tick);
    exit(3);
}

void hf_port_exit(int code) { exit(code); }

/* ---- calibration of the stamp: loops of a known instruction count ------------------------- */
static uint32_t __attribute__((noinline)) stamp_loop(uint32_t n) {
    uint32_t a = SYST_CVR;
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b\n" : "+r"(n)::"cc");
    uint32_t b = SYST_CVR;
    return cm4_systick_elapsed(a, b);
}
static uint32_t __attribute__((noinline)) stamp_empty(void) {
    uint32_t a = SYST_CVR;
    uint32_t b = SYST_CVR;
    return cm4_systick_elapsed(a, b);
}

static uint32_t stack_used_bytes(void) {
    const uint32_t *lo = (const uint32_t *)((uintptr_t)&_estack - (uintptr_t)&_stack_size);
    const uint32_t *hi = (const uint32_t *)(uintptr_t)&_estack;
    const uint32_t *p = lo;
    while (p < hi && *p == 0x5A5A5A5Au) ++p;
    return (uint32_t)((uintptr_t)hi - (uintptr_t)p);
}

/* ---- port.h ------------------------------------------------------------------------------- */
static uint8_t g_hdr[HDR_BYTES];

void hf_port_init(void) {
    cm4_systick_start();
    g_in = fopen("m4_in.bin", "rb");
    if (!g_in) die("cannot open m4_in.bin");
    if (fread(g_hdr, 1, HDR_BYTES, g_in) != HDR_BYTES || memcmp(g_hdr, STREAM_MAGIC, 4) != 0)
        die("m4_in.bin: not an HFS1 stream");
    if (rd32(g_hdr + 4) != FMT_VERSION) die("m4_in.bin: unsupported version");
    g_n_ticks = rd32(g_hdr + 8);
    g_flags = rd32(g_hdr + 12);
    if (rd32(g_hdr + 16) != sizeof(hf_flight_params_t)) die("m4_in.bin: params size differs from this build");
    if (rd32(g_hdr + 20) != RECORD_BYTES) die("m4_in.bin: record size differs from this build");
    decode_rec_config(g_hdr, &g_rec_cfg, &g_ring_bytes);
    if (g_ring_bytes == 0u || g_ring_bytes > REC_BYTES) g_ring_bytes = REC_BYTES;
    uint8_t *pp = (uint8_t *)&g_params;
    if (fread(pp, 1, sizeof g_params, g_in) != sizeof g_params) die("m4_in.bin: short params");

    g_out = fopen("m4_out.bin", "wb");
    if (!g_out) die("cannot open m4_out.bin");
    uint8_t h[HDR_BYTES];
    memset(h, 0, sizeof h);
    memcpy(h, OUT_MAGIC, 4);
    wr32(h + 4, FMT_VERSION);
    wr32(h + 8, g_n_ticks);
    wr32(h + 12, g_flags);
    wr32(h + 16, (uint32_t)sizeof(hf_flight_t));
    wr32(h + 20, (uint32_t)sizeof(hf_output_t));
    wr32(h + 24, 3u + (uint32_t)HF_STAGE_COUNT);
    wr32(h + 28, HF_M4_PROFILED);
    (void)stamp_loop(16u); /* warm up: the first SysTick read after arming reads 0 */
    wr32(h + 32, 2000u);
    wr32(h + 36, stamp_loop(1000u));
    wr32(h + 40, 20000u);
    wr32(h + 44, stamp_loop(10000u));
    wr32(h + 48, stamp_empty());
    wr32(h + 52, (uint32_t)sizeof(hf_flight_params_t));
    wr32(h + 56, (uint32_t)sizeof(hf_input_t) | ((uint32_t)sizeof(hf_command_t) << 16));
    if (fwrite(h, 1, sizeof h, g_out) != sizeof h) die("write m4_out.bin");
}

bool hf_port_wait_tick(hf_input_t *in) {
    static uint8_t rec[RECORD_BYTES];
    if (g_tick >= g_n_ticks) return false;
    if (fread(rec, 1, RECORD_BYTES, g_in) != RECORD_BYTES) die("m4_in.bin: short record");
    decode_record(rec, in, &g_cmd_in);
    return true;
}

uint32_t hf_port_time_us(void) { return 0u; /* the stream carries every time */ }
void hf_port_read_sensors(hf_input_t *in) { (void)in; /* decoded with the tick */ }
void hf_port_read_command(hf_command_t *cmd) { *cmd = g_cmd_in; }

void hf_port_drive(const hf_output_t *o) {
    static uint8_t b[56 + 4 * (3 + HF_STAGE_COUNT)];
    uint8_t *p = b;
    for (int i = 0; i < 4; ++i, p += 4) wrf(p, o->amplitude_v[i]);
    for (int i = 0; i < 4; ++i, p += 4) wrf(p, o->offset_v[i]);
    wrf(p, o->phase_rad); p += 4;
    for (int i = 0; i < 4; ++i, p += 4) wrf(p, o->lift_n[i]);
    *p++ = o->mode;
    *p++ = o->fault;
    *p++ = o->drive_enabled ? 1u : 0u;
    *p++ = 0u;
    for (int i = 0; i < 3; ++i, p += 4) wr32(p, g_cost[i]);
    for (int i = 0; i < HF_STAGE_COUNT; ++i, p += 4) wr32(p, hf_stage_stamp[i]);
    if (fwrite(b, 1, sizeof b, g_out) != sizeof b) die("write m4_out.bin");
    if (g_flags & FLAG_STATE)
        if (fwrite(&g_flight, 1, sizeof g_flight, g_out) != sizeof g_flight) die("write m4_out.bin");
}

void *hf_port_recorder_memory(size_t *bytes) {
    *bytes = g_ring_bytes;
    return g_rec_mem;
}

void hf_port_storage_write(void *ctx, const uint8_t *data, size_t n) {
    if (fwrite(data, 1, n, (FILE *)ctx) != n) die("write m4_rec.bin");
}

uint32_t hf_port_cycles(void) { return SYST_MASK - SYST_CVR; }

/* ---- the loop (port.h) --------------------------------------------------------------------- */
int hf_port_start(void) {
    initialise_monitor_handles();
    hf_port_init();
    if (!hf_flight_init(&g_flight, &g_params)) printf("hf_m4: hf_flight_init: degenerate allocation\n");
    bool rec = (g_flags & FLAG_RECORDER) != 0u;
    if (rec) {
        size_t bytes = 0;
        void *mem = hf_port_recorder_memory(&bytes);
        if (!hf_recorder_init(&g_rec, mem, bytes, &g_rec_cfg, &g_flight)) die("hf_recorder_init failed");
        hf_recorder_event(&g_rec, HF_EVENT_START, 0x4D340001u);
    }
    hf_input_t in;
    hf_command_t cmd;
    hf_output_t out;
    while (hf_port_wait_tick(&in)) {
        hf_port_read_sensors(&in);
        hf_port_read_command(&cmd);
        memset(&out, 0, sizeof out);
        for (int i = 0; i < HF_STAGE_COUNT; ++i) hf_stage_stamp[i] = 0xFFFFFFFFu; /* not reached */
        const bool open0 = g_rec.open;
        const uint32_t seq0 = g_rec.seq, nblocks0 = g_rec.nblocks + g_rec.evicted_blocks, blk0 = g_rec.blk,
                       snap_done0 = g_rec.snap_pending ? g_rec.snap_done : 0xFFFFFFFFu;
        uint32_t c0 = SYST_CVR;
        hf_flight_step(&g_flight, &in, &cmd, &out);
        uint32_t c1 = SYST_CVR;
        if (rec) hf_recorder_log_tick(&g_rec, &in, &cmd, &out);
        uint32_t c2 = SYST_CVR;
        g_cost[0] = cm4_systick_elapsed(c0, c1);
        g_cost[1] = cm4_systick_elapsed(c1, c2);
        /* what the recorder did this tick: 1 sealed a data block (the "flush"), 2 opened one,
         * 4 copied a snapshot, 8 advanced a snapshot's CRC */
        const bool sealed = g_rec.nblocks + g_rec.evicted_blocks != nblocks0;
        g_cost[2] = rec ? ((sealed ? 1u : 0u) | (!open0 || g_rec.blk != blk0 ? 2u : 0u) |
                           (g_rec.seq - seq0 >= 2u ? 4u : 0u) |
                           (snap_done0 != 0xFFFFFFFFu && (!g_rec.snap_pending || g_rec.snap_done != snap_done0) ? 8u : 0u))
                        : 0u;
        if (HF_M4_PROFILED) {
            hf_stage_stamp[HF_STAGE_RECORDER] = c1;
            hf_stage_stamp[HF_STAGE_END] = c2;
        }
        hf_port_drive(&out);
        g_tick++;
    }
    uint32_t dump_bytes = 0u;
    if (rec) {
        hf_recorder_finish(&g_rec);
        g_dump = fopen("m4_rec.bin", "wb");
        if (!g_dump) die("cannot open m4_rec.bin");
        dump_bytes = (uint32_t)hf_recorder_dump(&g_rec, hf_port_storage_write, g_dump);
        fclose(g_dump);
    }
    uint8_t t[32];
    memcpy(t, "HFOE", 4);
    wr32(t + 4, stack_used_bytes());
    wr32(t + 8, rec ? hf_recorder_used_bytes(&g_rec) : 0u);
    wr32(t + 12, rec ? g_rec.nblocks : 0u);
    wr32(t + 16, rec ? g_rec.evicted_blocks : 0u);
    wr32(t + 20, rec ? g_rec.escapes : 0u);
    wr32(t + 24, dump_bytes);
    wr32(t + 28, g_tick);
    if (fwrite(t, 1, sizeof t, g_out) != sizeof t) die("write m4_out.bin");
    fclose(g_out);
    fclose(g_in);
    printf("hf_m4: %lu ticks, stack %lu B, recorder %lu B\n", (unsigned long)g_tick,
           (unsigned long)stack_used_bytes(), (unsigned long)dump_bytes);
    return 0;
}
