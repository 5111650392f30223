/* port_min.c — the smallest port.h on mps2-an386: what a board image holds, for the footprint.
 *
 * No C library beyond memset/memcpy, no stdio, no heap. The "sensor bus" is the recorded stream
 * (stream_format.h) that QEMU preloads into PSRAM (-device loader,file=m4_in.bin,addr=0x21000000),
 * standing in for the DMA buffers a board's drivers fill. At the end one semihosting call prints a
 * summary line (instruction stamps, stack high-water mark, recorder use) and one exits.
 */
#include <string.h>

#include "cm4.h"
#include "hoverfly/flight.h"
#include "hoverfly/port.h"
#include "hoverfly/recorder.h"
#include "stream_format.h"

#define STREAM_ADDR 0x21000000u
#define REC_BYTES (200u * 1024u)

extern uint32_t _estack, _stack_size;

static hf_flight_params_t g_params;
static hf_flight_t g_flight;
static hf_recorder_t g_rec;
static hf_recorder_config_t g_rec_cfg;
static uint32_t g_rec_mem[REC_BYTES / 4u] __attribute__((section(".recorder"), aligned(8)));
static const uint8_t *g_stream;
static uint32_t g_n_ticks, g_tick, g_flags, g_ring_bytes;
static hf_command_t g_cmd_in;

/* ---- semihosting: two calls ------------------------------------------------------------- */
static int semihost(int op, const void *arg) {
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void hf_port_exit(int code) {
    /* SYS_EXIT: ADP_Stopped_ApplicationExit (QEMU exits 0) or RunTimeErrorUnknown (exits 1) */
    semihost(0x18, (const void *)(uintptr_t)(code == 0 ? 0x20026u : 0x20023u));
    for (;;) {
    }
}

HF_COLD void hf_port_fault(void) {
    semihost(0x04, "hf_m4_min: FAULT\n");
    hf_port_exit(3);
}

HF_COLD static char *put_text(char *p, const char *s) {
    while (*s) *p++ = *s++;
    return p;
}
HF_COLD static char *put_u32(char *p, uint32_t v) {
    char tmp[10];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) *p++ = tmp[--n];
    return p;
}

/* ---- port.h ------------------------------------------------------------------------------- */
HF_COLD void hf_port_init(void) {
    cm4_systick_start();
    g_stream = (const uint8_t *)(uintptr_t)STREAM_ADDR;
    if (memcmp(g_stream, STREAM_MAGIC, 4) != 0 || rd32(g_stream + 4) != FMT_VERSION ||
        rd32(g_stream + 16) != sizeof(hf_flight_params_t) || rd32(g_stream + 20) != RECORD_BYTES) {
        semihost(0x04, "hf_m4_min: no HFS1 stream at 0x21000000\n");
        hf_port_exit(2);
    }
    g_n_ticks = rd32(g_stream + 8);
    g_flags = rd32(g_stream + 12);
    decode_rec_config(g_stream, &g_rec_cfg, &g_ring_bytes);
    if (g_ring_bytes == 0u || g_ring_bytes > REC_BYTES) g_ring_bytes = REC_BYTES;
    memcpy(&g_params, g_stream + HDR_BYTES, sizeof g_params);
}

/* The stream's record of the tick (a board reads its sensors here instead): outside the measured
 * interval, so compiled for size (this image is the footprint's). */
HF_COLD __attribute__((noinline)) bool hf_port_wait_tick(hf_input_t *in) {
    if (g_tick >= g_n_ticks) return false;
    decode_record(g_stream + HDR_BYTES + sizeof(hf_flight_params_t) + (size_t)g_tick * RECORD_BYTES, in, &g_cmd_in);
    return true;
}
uint32_t hf_port_time_us(void) { return 0u; }
void hf_port_read_sensors(hf_input_t *in) { (void)in; }
void hf_port_read_command(hf_command_t *cmd) { *cmd = g_cmd_in; }
void hf_port_drive(const hf_output_t *out) {
    /* a board writes the HV stage here; keep the output alive for the compiler */
    __asm__ volatile("" ::"r"(out) : "memory");
}
void *hf_port_recorder_memory(size_t *bytes) {
    *bytes = g_ring_bytes;
    return g_rec_mem;
}
void hf_port_storage_write(void *ctx, const uint8_t *data, size_t n) {
    uint32_t *sum = ctx;
    (void)data;
    *sum += (uint32_t)n;
}
uint32_t hf_port_cycles(void) { return SYST_MASK - SYST_CVR; }

HF_COLD static uint32_t stack_used_bytes(void) {
    const uint32_t *lo = (const uint32_t *)((uintptr_t)&_estack - (uintptr_t)&_stack_size);
    const uint32_t *hi = (const uint32_t *)(uintptr_t)&_estack;
    const uint32_t *p = lo;
    while (p < hi && *p == 0x5A5A5A5Au) ++p;
    return (uint32_t)((uintptr_t)hi - (uintptr_t)p);
}

/* Called after each tick's recorder call: firmware_cost.py's instruction trace ends a tick here. */
void __attribute__((noinline)) hf_port_tick_mark(void);
void __attribute__((noinline)) hf_port_tick_mark(void) { __asm__ volatile(""); }

int hf_port_start(void) {
    hf_port_init();
    (void)hf_flight_init(&g_flight, &g_params);
    size_t bytes = 0;
    void *mem = hf_port_recorder_memory(&bytes);
    bool rec = (g_flags & FLAG_RECORDER) != 0u && hf_recorder_init(&g_rec, mem, bytes, &g_rec_cfg, &g_flight);
    hf_input_t in;
    hf_command_t cmd;
    hf_output_t out;
    uint32_t step_max = 0u, rec_max = 0u, tick_max = 0u, worst = 0u;
    uint64_t step_sum = 0u, rec_sum = 0u;
    while (hf_port_wait_tick(&in)) {
        hf_port_read_sensors(&in);
        hf_port_read_command(&cmd);
        uint32_t c0 = SYST_CVR;
        hf_flight_step(&g_flight, &in, &cmd, &out);
        uint32_t c1 = SYST_CVR;
        if (rec) hf_recorder_log_tick(&g_rec, &in, &cmd, &out);
        uint32_t c2 = SYST_CVR;
        hf_port_tick_mark();
        hf_port_drive(&out);
        uint32_t s = cm4_systick_elapsed(c0, c1), r = cm4_systick_elapsed(c1, c2);
        step_sum += s;
        rec_sum += r;
        if (s > step_max) step_max = s;
        if (r > rec_max) rec_max = r;
        if (s + r > tick_max) {
            tick_max = s + r;
            worst = g_tick;
        }
        g_tick++;
    }
    uint32_t dumped = 0u;
    if (rec) {
        hf_recorder_finish(&g_rec);
        (void)hf_recorder_dump(&g_rec, hf_port_storage_write, &dumped);
    }
    uint32_t a = SYST_CVR, b = SYST_CVR;
    /* the summary line, "HFMIN ticks=N step_max=N ...": labels and values from one table */
    static const char *const label[] = {"HFMIN ticks=", " step_max=", " rec_max=", " tick_max=", " worst_tick=",
                                        " step_sum=", " rec_sum=", " empty=", " stack=", " dump="};
    const uint32_t value[] = {g_tick, step_max, rec_max, tick_max, worst, (uint32_t)step_sum, (uint32_t)rec_sum,
                              cm4_systick_elapsed(a, b), stack_used_bytes(), dumped};
    static char line[256];
    char *p = line;
    for (unsigned i = 0; i < sizeof value / sizeof value[0]; ++i) p = put_u32(put_text(p, label[i]), value[i]);
    p = put_text(p, "\n");
    *p = '\0';
    semihost(0x04, line);
    return 0;
}
