/* recorder.c — the flight recorder (recorder.h): predictors, byte-aligned tick coding (format v4),
 * the block ring.
 *
 * One tick's bytes, in this order (replay.py _Decoder.block reads them):
 *   flags byte: F_IMU F_TOF F_FLOW F_FRESH F_EXT in bits 0-4, bits 5-7 the tick-time residual + 3
 *     for a residual in [-2, 3] (7: the residual follows as put_s8e; 0 is never written, so a zero
 *     byte is not a tick: a block's zero padding cannot pass for one); F_EXT: a second byte, F_IMU_OFF F_IMU_RAW F_CMD F_EVENT
 *   [F_IMU_OFF] put_s8e: change of imu_t_us - t_us      [F_IMU_RAW] the raw-channel mask byte
 *   [F_IMU] six residual bytes (ESC8: raw channel or a residual outside [-127, 127]), then in
 *     channel order a raw channel's float bits (4 bytes) and a wide residual's count (2 bytes)
 *   [F_TOF] tag byte (TOF_*), [put_s8e offset change], u16 count or the float's 4 bytes, [reliability]
 *   [F_FLOW] tag byte (FLOW_*), [put_s8e offset change], dx and dy (put_s8e), [squal]
 *   [F_CMD] 3-byte field mask, the changed fields (1 byte for the u8s, 4 for the floats)
 *   [F_EVENT] count - 1, then per event its code byte and 4-byte value
 *
 * The byte format is decoded by python/hoverfly/replay.py; any change here is a change there
 * (and of HF_REC_VERSION). Everything is integer arithmetic except the float -> count inversion,
 * which is checked bit-exactly before a count is used (else the float's bits are stored).
 */
#include "hoverfly/recorder.h"

#include <string.h>

#define REC_HDR 12u          /* magic, type, version, seq, n_ticks, payload_len */
#define REC_STATE 120u       /* a data block's state header (the decoder's starting point: 11 words of
                                coder state, the last fresh command's 19 words) */
/* bytes one tick can add at most: flags 2, tick time 5; IMU offset 5, raw mask 1, residuals 6,
 * floats 24; ToF 11; flow 17; a full command 3 + 2 + 17 x 4 = 73; 4 events 21: 165 */
#define REC_TICK_MAX 176u
_Static_assert(HF_REC_MAX_EVENTS == 4 && sizeof(hf_command_t) == 76u, "REC_TICK_MAX counts these");
#define REC_SEAL_WAIT_MAX 16u /* ticks a pending seal waits at most for a tick with room for a step */
#define REC_CRC_WORDS 2u     /* words of CRC lag worked off per tick, besides the tick's own words */
#define REC_CLOSE_WAIT_MAX 32u /* ticks a full block's close waits at most for a tick with room (data_need) */
_Static_assert(HF_REC_BLOCK_BYTES_MAX == 0xFFFFu - REC_STATE - (1u + REC_CLOSE_WAIT_MAX) * REC_TICK_MAX - 16u,
               "recorder.h's HF_REC_BLOCK_BYTES_MAX: a block's payload length is a u16");
#define REC_SNAP_WAIT_MAX 480u /* ticks a reserved snapshot's copy waits at most for a tick with room (1 s) */
#define REC_SEAL_WORDS 2u   /* words of a closed block's CRC a seal step that waited too long does */
#define REC_SNAP_HDR 12u     /* next tick, state size, reserved */
#define ESC8 0x80u           /* a residual byte that announces the value in the next bytes */
#define DIGEST_SEED 2166136261u
#define DIGEST_MUL 16777619u

/* The flags byte that starts every tick: bits 0-4 below, bits 5-7 the tick time's residual
 * (t_us - previous t_us - tick_us) + DT_BIAS when it is in [-2, 3], else DT_ESC and the residual
 * follows (put_s8e); code 0 is never written. F_EXT: a second byte follows with the rare flags (bits 8-11 here, bits 0-3
 * there). A usual tick: one byte (F_IMU, F_FRESH as the command says, the jitter) and six. */
enum {
    F_IMU = 1u << 0,
    F_TOF = 1u << 1,
    F_FLOW = 1u << 2,
    F_FRESH = 1u << 3,
    F_EXT = 1u << 4,
    F_IMU_OFF = 1u << 8,
    F_IMU_RAW = 1u << 9,
    F_CMD = 1u << 10,
    F_EVENT = 1u << 11,
};
#define DT_SHIFT 5u
#define DT_BIAS 3
#define DT_ESC 7u
/* a residual the flags byte holds: [-2, 3], codes 1..6 (code 0 is never written) */
#define dt_codable(dt) ((uint32_t)((dt) + DT_BIAS - 1) < DT_ESC - 1u)
/* The first byte of a ToF sample / flow frame: what follows it */
enum {
    TOF_COUNT = 1u << 0,   /* the distance as a u16 count (else the float's 4 bytes) */
    TOF_OFF = 1u << 1,     /* the change of tof_t_us - t_us follows (put_s8e) */
    TOF_REL = 1u << 2,     /* the reliability byte follows (else as before) */
    FLOW_OFF = 1u << 0,    /* the change of flow_t_us - t_us follows */
    FLOW_SQUAL = 1u << 1,  /* the squal byte follows (else as before); dx, dy: put_s8e each */
};

/* CRC-32/IEEE (reflected 0xEDB88320), byte table: the same CRC as hf_crc32 and zlib.crc32. The
 * 1 KB table lives in the recorder's state (RAM), built once by hf_recorder_init, not in flash:
 * the same lookups per byte, and flash is the scarcer of the two on this MCU (docs/firmware-port.md). */
HF_COLD static void crc_table_build(uint32_t t[256]) {
    for (uint32_t i = 0; i < 256u; ++i) {
        uint32_t c = i;
        for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
        t[i] = c;
    }
}

HF_INLINE uint32_t crc_word(const uint32_t *t, uint32_t crc, uint32_t w) { /* the CRC's inner step: inlined */
    crc ^= w; /* a little-endian word is its four bytes, lowest first */
    crc = t[crc & 0xFFu] ^ (crc >> 8);
    crc = t[crc & 0xFFu] ^ (crc >> 8);
    crc = t[crc & 0xFFu] ^ (crc >> 8);
    crc = t[crc & 0xFFu] ^ (crc >> 8);
    return crc;
}

static uint32_t crc_bytes(const uint32_t *t, uint32_t crc, const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; ++i) crc = t[(crc ^ p[i]) & 0xFFu] ^ (crc >> 8);
    return crc;
}

/* a little-endian word at any byte address (one STR on the M4, which allows unaligned STR) */
static inline void put32(uint8_t *p, uint32_t v) { memcpy(p, &v, sizeof v); }

static uint32_t fbits(float f) {
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    return u;
}

/* --- configuration ------------------------------------------------------------------------ */

HF_COLD void hf_recorder_config_default(hf_recorder_config_t *c) {
    memset(c, 0, sizeof(*c));
    /* assumption: an ICM-42688-class 16-bit IMU at +-2000 deg/s and +-16 g (flapping vibration
     * needs the range), a TMF8806 reporting whole millimetres */
    c->gyro_lsb_rads = (2000.0f / 32768.0f) * (HF_PI / 180.0f);
    c->acc_lsb_ms2 = (16.0f / 32768.0f) * HF_GRAVITY_MS2;
    c->tof_lsb_m = 0.001f;
    c->tick_us = 2083u;
    c->block_bytes = 2048u;
    c->block_ticks = 1024u;
    c->season = 16u;
    c->snapshot_every = 16u;
    c->snapshot_chunk = 32u;
    c->digest = true;
}

static uint32_t align4(uint32_t n) { return (n + 3u) & ~3u; }

static uint32_t params_block_bytes(void) { return REC_HDR + align4(40u + (uint32_t)sizeof(hf_flight_params_t)) + 4u; }
static uint32_t data_need(const hf_recorder_config_t *c) {
    /* the block closes after the tick that fills it, or up to REC_CLOSE_WAIT_MAX ticks later */
    return REC_HDR + REC_STATE + (uint32_t)c->block_bytes + (1u + REC_CLOSE_WAIT_MAX) * REC_TICK_MAX + 8u + 4u;
}
static uint32_t snap_need(void) { return REC_HDR + REC_SNAP_HDR + align4((uint32_t)sizeof(hf_flight_t)) + 4u; }

size_t hf_recorder_min_bytes(const hf_recorder_config_t *c) {
    /* room for at least two data blocks and a snapshot next to each other */
    return (size_t)params_block_bytes() + 2u * data_need(c) + snap_need() + 4u;
}

/* --- the block ring ----------------------------------------------------------------------- */

#define RW(r, off) ((r)->ring[(off) >> 2]) /* the ring word at byte offset off */

static uint32_t block_size_at(const hf_recorder_t *r, uint32_t off) {
    uint32_t w2 = RW(r, off + 8u);
    return REC_HDR + (w2 >> 16) + 4u;
}

static void snapshot_crc_step(hf_recorder_t *r, uint32_t max_bytes);
static void seal_step(hf_recorder_t *r, uint32_t max_words);

/* Drop the oldest block. */
HF_COLD static void evict_one(hf_recorder_t *r) {
    /* a block whose CRC is still being worked is dropped unsealed: nobody will read it */
    if ((r->snap_pending || r->snap_copy_due) && r->tail == r->snap_blk) r->snap_pending = r->snap_copy_due = false;
    if (r->seal_pending && r->tail == r->seal_blk) r->seal_pending = false;
    r->tail += block_size_at(r, r->tail);
    r->nblocks--;
    r->evicted_blocks++;
    if (r->nblocks == 0u) {
        r->tail = r->head;
    } else if (r->tail >= r->wrap_end) {
        r->tail = 0u; /* the upper segment is used up: the oldest block is now at the start */
    }
}

/* Make [head, head + need) free. If it does not fit before the end, wrap to the start (after
 * dropping the blocks above head that the wrap would cut off); then drop the oldest blocks that
 * lie in the way. Live blocks are [tail, head), or [tail, wrap_end) + [0, head) when tail >= head. */
static void ring_reserve(hf_recorder_t *r, uint32_t need) {
    if (r->head + need > r->cap) {
        while (r->nblocks > 0u && r->tail >= r->head) evict_one(r);
        r->wrap_end = r->head;
        r->head = 0u;
        if (r->nblocks == 0u) r->tail = 0u;
    }
    while (r->nblocks > 0u && r->tail >= r->head && r->tail < r->head + need) evict_one(r);
}

static uint32_t header_w0(uint32_t type) {
    return (uint32_t)'H' | ((uint32_t)'R' << 8) | (type << 16) | (HF_REC_VERSION << 24);
}

/* Finish a block whose payload [blk + 12, end) is written and CRC'd into crc: header, CRC. */
static void block_seal(hf_recorder_t *r, uint32_t blk, uint32_t end, uint32_t type, uint32_t seq,
                       uint32_t n_ticks, uint32_t crc) {
    uint32_t len = end - (blk + REC_HDR);
    uint32_t w0 = header_w0(type), w2 = (n_ticks & 0xFFFFu) | (len << 16);
    RW(r, blk) = w0;
    RW(r, blk + 4u) = seq;
    RW(r, blk + 8u) = w2;
    crc = crc_word(r->crc_table, crc, w0);
    crc = crc_word(r->crc_table, crc, seq);
    crc = crc_word(r->crc_table, crc, w2);
    RW(r, end) = crc ^ 0xFFFFFFFFu;
}

/* --- byte writer ---------------------------------------------------------------------------- */

#define HF_REC_INLINE static inline __attribute__((always_inline))

/* The block's bytes are written through a byte pointer into the ring (a word-aligned block start);
 * the CRC runs behind the writer over the completed words (crc_catch_up), closing the block pads
 * its last word with zero bytes. */
HF_REC_INLINE void put_u16(uint8_t *p, uint32_t v) {
    const uint16_t h = (uint16_t)v;
    memcpy(p, &h, sizeof h); /* one STRH */
}

/* v in [-127, 127]: one byte; else ESC8 and v in 4 bytes (the time offsets and the tick time). */
HF_REC_INLINE uint8_t *put_s8e(uint8_t *p, int32_t v, uint32_t *escapes) {
    if ((uint32_t)(v + 127) <= 254u) {
        *p = (uint8_t)v;
        return p + 1;
    }
    *p = ESC8;
    put32(p + 1, (uint32_t)v);
    ++*escapes;
    return p + 5;
}

/* CRC the open block's whole words [crc_wp, wp & ~3), at most max_words of them: each tick does
 * its own words and REC_CRC_WORDS more, closing the block does the rest, so the words of a block's
 * state header are spread over the next ticks instead of making a spike on the opening tick. */
static void crc_catch_up(hf_recorder_t *r, uint32_t max_words) {
    uint32_t p = r->crc_wp;
    uint32_t n = ((r->wp & ~3u) - p) >> 2;
    if (n > max_words) n = max_words;
    const uint32_t *w = r->ring + (p >> 2);
    uint32_t crc = r->crc;
    for (uint32_t i = 0; i < n; ++i) crc = crc_word(r->crc_table, crc, w[i]);
    r->crc = crc;
    r->crc_wp = p + 4u * n;
}

/* The count c with (float)c * lsb == x bit-exactly, if there is one with |c| < limit (limit <=
 * 32767; ToF counts are unsigned, so the bias trick covers [0, 65534] with limit 0: see to_ucount). */
HF_REC_INLINE bool to_count(float x, float inv_lsb, float lsb, int32_t *c) {
    float y = x * inv_lsb;
    float ay = fabsf(y);
    if (!(ay < 32767.0f)) return false;                   /* also NaN */
    int32_t n = (int32_t)(y + 32768.5f) - 32768;           /* round half up (y + bias > 0) */
    if (fbits((float)n * lsb) != fbits(x)) return false;   /* off the grid (or -0.0) */
    *c = n;
    return true;
}

HF_REC_INLINE bool to_ucount(float x, float inv_lsb, float lsb, int32_t *c) {
    float y = x * inv_lsb;
    if (!(y > -0.5f && y < 65534.0f)) return false;        /* also NaN */
    int32_t n = (int32_t)(y + 0.5f);
    if (fbits((float)n * lsb) != fbits(x)) return false;
    *c = n;
    return true;
}

/* --- PARAMS block ------------------------------------------------------------------------- */

HF_COLD static void write_params(hf_recorder_t *r) {
    uint8_t *b = r->mem;
    uint32_t n = (uint32_t)sizeof(hf_flight_params_t);
    uint32_t len = align4(40u + n);
    memset(b, 0, r->params_bytes);
    uint8_t *p = b + REC_HDR;
    put32(p + 0, HF_REC_VERSION);
    put32(p + 4, r->cfg.digest ? 1u : 0u);
    put32(p + 8, fbits(r->cfg.gyro_lsb_rads));
    put32(p + 12, fbits(r->cfg.acc_lsb_ms2));
    put32(p + 16, fbits(r->cfg.tof_lsb_m));
    put32(p + 20, r->cfg.tick_us);
    put32(p + 24, (uint32_t)r->cfg.season | ((uint32_t)r->cfg.snapshot_every << 16));
    put32(p + 28, (uint32_t)sizeof(hf_flight_params_t) | ((uint32_t)sizeof(hf_flight_t) << 16));
    put32(p + 32, (uint32_t)sizeof(hf_input_t) | ((uint32_t)sizeof(hf_command_t) << 16));
    put32(p + 36, (uint32_t)r->cfg.block_bytes | ((uint32_t)r->cfg.block_ticks << 16));
    memcpy(p + 40, &r->flight->params, n); /* all float32: the same bytes on every little-endian target */
    uint32_t w0 = header_w0(HF_REC_PARAMS), w2 = len << 16;
    put32(b, w0);
    put32(b + 4, 0u);
    put32(b + 8, w2);
    uint32_t crc = crc_bytes(r->crc_table, 0xFFFFFFFFu, p, len);
    crc = crc_bytes(r->crc_table, crc, b, REC_HDR);
    put32(p + len, crc ^ 0xFFFFFFFFu);
}

HF_COLD bool hf_recorder_init(hf_recorder_t *r, void *mem, size_t bytes, const hf_recorder_config_t *c,
                      const hf_flight_t *f) {
    memset(r, 0, sizeof(*r));
    crc_table_build(r->crc_table);
    const uint32_t one = 1u;
    if (*(const uint8_t *)&one != 1u) return false; /* the format is little-endian words */
    if (!mem || !c || !f || ((uintptr_t)mem & 3u) != 0u) return false;
    /* a block's payload length is a u16: block_bytes plus the state header and one tick's worst case */
    if (c->season > HF_REC_SEASON_MAX || c->block_bytes < 64u ||
        (uint32_t)c->block_bytes > HF_REC_BLOCK_BYTES_MAX || c->block_ticks == 0u ||
        (c->snapshot_chunk & 3u) != 0u || (c->snapshot_every > 0u && c->snapshot_chunk == 0u))
        return false;
    if (!(c->gyro_lsb_rads > 0.0f) || !(c->acc_lsb_ms2 > 0.0f) || !(c->tof_lsb_m > 0.0f)) return false;
    if (bytes < hf_recorder_min_bytes(c) || bytes > 0x7FFFFFF0u) return false;
    r->cfg = *c;
    r->flight = f;
    r->inv_gyro_lsb = 1.0f / c->gyro_lsb_rads;
    r->inv_acc_lsb = 1.0f / c->acc_lsb_ms2;
    r->inv_tof_lsb = 1.0f / c->tof_lsb_m;
    r->mem = (uint8_t *)mem;
    r->params_bytes = params_block_bytes();
    r->ring = (uint32_t *)(void *)(r->mem + r->params_bytes);
    r->cap = (uint32_t)(bytes - r->params_bytes) & ~3u;
    r->wrap_end = r->cap;
    r->need_data = data_need(c);
    r->need_snap = snap_need();
    r->seq = 1u;
    write_params(r);
    r->ok = true;
    return true;
}

/* hf_command_t as the words the change test compares; the fresh byte is masked out. */
#define CMD_WORDS (sizeof(hf_command_t) / 4u)
_Static_assert(sizeof(hf_command_t) % 4u == 0u, "hf_command_t is compared as words");

/* Word copy (both 4-byte aligned): on the M4 48 words per pass, four LDM/STM pairs of twelve
 * registers, then 12 per pass (a snapshot, ~3.2 KB: 16 + 2 passes, ~200 instructions; measured
 * ~285 with 24 words per pass). */

static void copy_words(void *dst, const void *src, uint32_t n) {
    uint32_t *d = dst;
    const uint32_t *s = src;
#if defined(__arm__) && defined(__thumb2__)
#define HF_LDM12 "ldmia %1!, {r2, r3, r4, r5, r6, r7, r8, r9, r10, r11, r12, lr}\n\t"
#define HF_STM12 "stmia %0!, {r2, r3, r4, r5, r6, r7, r8, r9, r10, r11, r12, lr}\n\t"
    for (; n >= 48u; n -= 48u) /* the loop's own 3 instructions once per 48 words */
        __asm__ volatile(HF_LDM12 HF_STM12 HF_LDM12 HF_STM12 HF_LDM12 HF_STM12 HF_LDM12 HF_STM12
                         : "+r"(d), "+r"(s)
                         :
                         : "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "lr", "memory");
    for (; n >= 12u; n -= 12u)
        __asm__ volatile(HF_LDM12 HF_STM12
                         : "+r"(d), "+r"(s)
                         :
                         : "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "lr", "memory");
#undef HF_LDM12
#undef HF_STM12
#endif
    while (n--) *d++ = *s++;
}

/* Zero n words (4-byte aligned): on the M4 four words per STM (the block state that restarts
 * with each data block, ~45 words: newlib-nano's memset took ~115 instructions). */
static void zero_words(void *dst, uint32_t n) {
#if defined(__arm__) && defined(__thumb2__)
    uint32_t *d = dst;
    uint32_t q = n / 4u;
    if (q)
        __asm__ volatile("movs r2, #0\n\tmovs r3, #0\n\tmovs r4, #0\n\tmovs r5, #0\n"
                         "1:\n\tstmia %0!, {r2, r3, r4, r5}\n\tsubs %1, %1, #1\n\tbne 1b"
                         : "+r"(d), "+r"(q)
                         :
                         : "r2", "r3", "r4", "r5", "cc", "memory");
    for (n &= 3u; n; --n) *d++ = 0u;
#else
    memset(dst, 0, 4u * n);
#endif
}

/* --- data blocks -------------------------------------------------------------------------- */

static void open_data_block(hf_recorder_t *r) {
    ring_reserve(r, r->need_data);
    r->blk = r->head;
    r->wp = r->blk + REC_HDR;
    r->crc_wp = r->wp;
    r->crc = 0xFFFFFFFFu;
    r->n_ticks = 0u;
    r->digest_h = DIGEST_SEED;
    /* the state the decoder starts this block from (REC_STATE bytes = 11 words) */
    uint32_t *w = r->ring + (r->wp >> 2);
    w[0] = r->tick_index;
    w[1] = r->t_prev;
    w[2] = (uint32_t)r->imu_off_prev;
    w[3] = (uint32_t)r->tof_off_prev;
    w[4] = (uint32_t)r->flow_off_prev;
    for (int c = 0; c < HF_REC_IMU_CH; c += 2)
        w[5 + c / 2] = (uint32_t)(uint16_t)r->imu_last[c] | ((uint32_t)(uint16_t)r->imu_last[c + 1] << 16);
    w[8] = (uint32_t)r->tof_prev | ((uint32_t)r->rel_prev << 16) | ((uint32_t)r->squal_prev << 24);
    w[9] = (uint32_t)r->fresh_prev | ((uint32_t)r->pred_mask << 8) | ((uint32_t)r->cfg.season << 16);
    w[10] = r->cfg.digest ? 1u : 0u;
    copy_words(w + 11, &r->cmd_prev, CMD_WORDS); /* the body the block's command changes are against */
    r->wp += REC_STATE;
    zero_words(&r->bs, (uint32_t)sizeof(r->bs) / 4u); /* predictor costs, IMU count */
    r->open = true;
}

static void reserve_snapshot(hf_recorder_t *r);

/* Finish a closed data block's CRC: its remaining words, at most max_words of them, then (when
 * they are done) its header words and the CRC word, as block_seal does. */
__attribute__((noinline)) static void seal_step(hf_recorder_t *r, uint32_t max_words) {
    uint32_t p = r->seal_crc_wp;
    uint32_t n = (r->seal_end - p) >> 2;
    if (n > max_words) n = max_words;
    const uint32_t *w = r->ring + (p >> 2);
    uint32_t crc = r->seal_crc;
    for (uint32_t i = 0; i < n; ++i) crc = crc_word(r->crc_table, crc, w[i]);
    r->seal_crc = crc;
    r->seal_crc_wp = p + 4u * n;
    if (r->seal_crc_wp == r->seal_end) {
        const uint32_t blk = r->seal_blk;
        block_seal(r, blk, r->seal_end, HF_REC_DATA, RW(r, blk + 4u), RW(r, blk + 8u) & 0xFFFFu, crc);
        r->seal_pending = false;
    }
}

/* Close the open data block: pad, digest, a provisional header (the block's size is readable by
 * the ring and the dump at once); the CRC's rest and the final header wait for seal_step. When a
 * snapshot is due, its block is reserved after this one (the copy waits for a tick with room). */
static void close_data_block(hf_recorder_t *r) {
    if (r->seal_pending) seal_step(r, 0xFFFFFFFFu); /* never two at once */
    uint8_t *p = (uint8_t *)r->ring + r->wp;
    while (r->wp & 3u) { /* pad the last word */
        *p++ = 0u;
        r->wp++;
    }
    RW(r, r->wp) = r->cfg.digest ? r->digest_h : 0u;
    r->wp += 4u;
    const uint32_t blk = r->blk;
    RW(r, blk) = header_w0(HF_REC_DATA);
    RW(r, blk + 4u) = r->seq;
    RW(r, blk + 8u) = (r->n_ticks & 0xFFFFu) | ((r->wp - (blk + REC_HDR)) << 16);
    RW(r, r->wp) = 0u;
    r->seal_blk = blk;
    r->seal_end = r->wp;
    r->seal_crc_wp = r->crc_wp;
    r->seal_crc = r->crc;
    r->seal_pending = true;
    r->seal_deferred = 0u;
    r->head = r->wp + 4u;
    r->nblocks++;
    r->seq++;
    r->open = false;
    /* next block: the predictor that cost less on this one's samples (after the warm-up) */
    uint32_t m = 0u;
    if (r->cfg.season > 0u) {
#pragma GCC unroll 6
        for (int c = 0; c < HF_REC_IMU_CH; ++c) m |= (uint32_t)(r->bs.cost_season[c] < r->bs.cost_prev[c]) << c;
    }
    r->pred_mask = (uint8_t)m;
    /* a snapshot when due, once the previous one's CRC is done (tick_tail works it off in the
     * ticks' spare room; until then the snapshot waits a block) */
    if (r->cfg.snapshot_every > 0u && ++r->blocks_since_snap >= r->cfg.snapshot_every && !r->snap_pending &&
        !r->snap_copy_due) {
        r->blocks_since_snap = 0u;
        reserve_snapshot(r); /* its copy on a later tick with room (tick_tail) */
    }
}

/* --- snapshots ---------------------------------------------------------------------------- */

static void snapshot_crc_step(hf_recorder_t *r, uint32_t max_bytes) {
    uint32_t n = r->snap_len - r->snap_done;
    if (n > max_bytes) n = max_bytes;
    const uint32_t *p = r->ring + ((r->snap_blk + REC_HDR + r->snap_done) >> 2);
    uint32_t crc = r->snap_crc;
    for (uint32_t i = 0; i < n / 4u; ++i) crc = crc_word(r->crc_table, crc, p[i]);
    r->snap_crc = crc;
    r->snap_done += n;
    if (r->snap_done >= r->snap_len) {
        block_seal(r, r->snap_blk, r->snap_blk + REC_HDR + r->snap_len, HF_REC_SNAPSHOT, RW(r, r->snap_blk + 4u),
                   0u, r->snap_crc);
        r->snap_pending = false;
    }
}

/* A snapshot block after the block just closed: its provisional header (the block's size is
 * readable by the ring and the dump at once) and its place; the state is copied into it on a later
 * tick (copy_snapshot), whose next tick it names. The close and the copy together are more than
 * a tick has room for; replay starts from the snapshot's tick wherever the block lies. */
HF_COLD static void reserve_snapshot(hf_recorder_t *r) {
    ring_reserve(r, r->need_snap);
    const uint32_t blk = r->head;
    const uint32_t len = REC_SNAP_HDR + align4((uint32_t)sizeof(hf_flight_t));
    uint32_t *p = r->ring + ((blk + REC_HDR) >> 2);
    p[0] = 0xFFFFFFFFu; /* no tick yet */
    p[1] = (uint32_t)sizeof(hf_flight_t);
    p[2] = 0u;
    RW(r, blk) = header_w0(HF_REC_SNAPSHOT);
    RW(r, blk + 4u) = r->seq;
    RW(r, blk + 8u) = len << 16;
    RW(r, blk + REC_HDR + len) = 0u;
    r->snap_blk = blk;
    r->snap_len = len;
    r->snap_copy_due = true;
    r->snap_copy_wait = 0u;
    r->head = blk + REC_HDR + len + 4u;
    r->nblocks++;
    r->seq++;
}

/* The state after the tick just logged into the reserved snapshot block: replay loads it and
 * continues with the next tick. Its CRC follows in the ticks' spare room (snapshot_crc_step). */
HF_COLD static void copy_snapshot(hf_recorder_t *r) {
    const uint32_t size = (uint32_t)sizeof(hf_flight_t);
    uint32_t *p = r->ring + ((r->snap_blk + REC_HDR) >> 2);
    p[0] = r->tick_index;
    copy_words(p + 3, r->flight, size / 4u);
    if (size & 3u) {
        uint32_t w = 0u;
        memcpy(&w, (const uint8_t *)r->flight + (size & ~3u), size & 3u);
        p[3 + size / 4u] = w;
    }
    r->snap_done = 0u;
    r->snap_crc = 0xFFFFFFFFu;
    r->snap_copy_due = false;
    r->snap_pending = true;
}

/* --- one tick ----------------------------------------------------------------------------- */

_Static_assert(REC_SNAP_HDR + sizeof(hf_flight_t) + 3u < 0x10000u, "a snapshot's payload length is a u16");


static uint32_t cmd_word(const hf_command_t *c, size_t i) {
    uint32_t w;
    memcpy(&w, (const uint8_t *)c + 4u * i, sizeof w);
    return w;
}

/* The command's fields in declaration order (replay.py: COMMAND_FIELDS) are its words in order:
 * field k is word k, a float, except fields 0 (request, byte 1 of word 0; byte 0 is fresh) and 5
 * (traj_kind, byte 0 of word 5), u8s alone in their words with padding. So the field-by-field
 * comparison is a masked comparison of words. */
_Static_assert(sizeof(hf_command_t) == 19u * 4u && offsetof(hf_command_t, request) == 1u &&
                   offsetof(hf_command_t, target_m) == 4u && offsetof(hf_command_t, target_yaw_rad) == 16u &&
                   offsetof(hf_command_t, traj_kind) == 20u && offsetof(hf_command_t, traj_a_m) == 24u &&
                   offsetof(hf_command_t, traj_b_m) == 36u && offsetof(hf_command_t, traj_period_s) == 48u &&
                   offsetof(hf_command_t, traj_transition_s) == 52u &&
                   offsetof(hf_command_t, traj_yaw_per_rev) == 56u && offsetof(hf_command_t, rate) == 60u,
               "hf_command_t: field k is word k (the recorder's command coding)");
#define CMD_REQUEST_MASK 0x0000FF00u /* word 0: request */
#define CMD_KIND_MASK 0x000000FFu    /* word 5: traj_kind */

/* The fields that changed (mask: bit k, field k's word; command_mask): a 19-bit mask in 3 bytes,
 * then each changed field, 1 byte for the u8s, 4 for the floats (replay.py decodes it). */
__attribute__((noinline)) static uint8_t *write_command(hf_recorder_t *r, uint8_t *p, const hf_command_t *c, uint32_t mask) {
    put_u16(p, mask);
    p[2] = (uint8_t)(mask >> 16);
    p += 3;
    for (uint32_t m = mask; m; m &= m - 1u) {
        uint32_t k = (uint32_t)__builtin_ctz(m), w = cmd_word(c, k);
        if (k == 0u) {
            *p++ = (uint8_t)((w & CMD_REQUEST_MASK) >> 8);
        } else if (k == 5u) {
            *p++ = (uint8_t)(w & CMD_KIND_MASK);
        } else {
            put32(p, w);
            p += 4;
        }
    }
    copy_words(&r->cmd_prev, c, CMD_WORDS); /* all its bytes, as an assignment copied them */
    return p;
}

/* Which fields of c differ from the previous command: bit k for word k, words 0 and 5 masked to
 * their u8 field (the padding is not a field). Only until the recorder is in step with the flight's
 * own compare (hf_flight_t.cmd_changed): its first fresh tick. */
HF_COLD __attribute__((noinline)) static uint32_t command_mask(const hf_recorder_t *r, const hf_command_t *c) {
    uint32_t mask = 0u;
    for (uint32_t k = 0; k < CMD_WORDS; ++k) {
        uint32_t d = cmd_word(c, k) ^ cmd_word(&r->cmd_prev, k);
        if (k == 0u) d &= CMD_REQUEST_MASK;
        if (k == 5u) d &= CMD_KIND_MASK;
        mask |= (uint32_t)(d != 0u) << k;
    }
    return mask;
}

static uint32_t dg(uint32_t h, uint32_t w) { return h * DIGEST_MUL + w; }

/* Outputs and the main estimates of the tick (replay.py: digest_words). */
static uint32_t digest_tick(uint32_t h, const hf_flight_t *f, const hf_output_t *o) {
    if (o) {
        #pragma GCC unroll 4
        for (int i = 0; i < HF_NUM_MODULES; ++i) h = dg(h, fbits(o->amplitude_v[i]));
        h = dg(h, fbits(o->phase_rad));
        #pragma GCC unroll 4
        for (int i = 0; i < HF_NUM_MODULES; ++i) h = dg(h, fbits(o->lift_n[i]));
        h = dg(h, (uint32_t)o->mode | ((uint32_t)o->fault << 8) | ((uint32_t)(o->drive_enabled ? 1u : 0u) << 16));
    }
    h = dg(h, fbits(f->att.q.w));
    h = dg(h, fbits(f->att.q.x));
    h = dg(h, fbits(f->att.q.y));
    h = dg(h, fbits(f->att.q.z));
    h = dg(h, fbits(f->att.bias_int_rads.x));
    h = dg(h, fbits(f->att.bias_int_rads.y));
    h = dg(h, fbits(f->alt.z_m));
    h = dg(h, fbits(f->alt.zdot_ms));
    h = dg(h, fbits(f->lat.v_ms[0]));
    h = dg(h, fbits(f->lat.v_ms[1]));
    h = dg(h, fbits(f->lat.pos_m[0]));
    h = dg(h, fbits(f->lat.pos_m[1]));
    h = dg(h, fbits(f->thrust_cmd_n));
    h = dg(h, fbits(f->cmd.sp.pos_m[2]));
    return h;
}

/* The recorder's deferred work in the room a tick has left: HF_TICK_BUDGET (flight.h) less the
 * flight's load for the tick (hf_flight_t.tick_load: its scheduled items and this function's
 * coding of what arrived). Costs are instructions on the Cortex-M4 beyond a usual tick's
 * (docs/firmware-port.md, measured); the work that does not fit waits. */
#define REC_COST_PREDICT 20u   /* costing the two predictors on a sample (the next block's choice) */
#define REC_COST_CATCH_UP 100u  /* the CRC's catch-up of a tick */
#define REC_COST_CLOSE 350u    /* a full block's close and the next one's open */
#define REC_COST_SNAPSHOT 340u /* a snapshot's copy, with a close */
#define REC_COST_SEAL_STEP 30u   /* a seal step's own */
#define REC_COST_SEAL_FINISH 70u /* and the header's seal with its last words */
#define REC_COST_CRC_STEP 90u /* a snapshot CRC step's own (the block's seal with its last words) */
#define REC_COST_CRC_WORD 18u  /* a CRC word (seal or snapshot) */

static int32_t tick_room(const hf_recorder_t *r) {
    return (int32_t)HF_TICK_BUDGET - (r->flight ? (int32_t)r->flight->tick_load : 0);
}

/* The room a tick needs for the CRC's catch-up: its cost, and a pending seal's smallest step
 * besides (the seal goes first: a seal starved by the catch-ups would be finished whole by the
 * next close). */
static int32_t catch_up_room(const hf_recorder_t *r) {
    return (int32_t)REC_COST_CATCH_UP + (r->seal_pending ? (int32_t)(REC_COST_SEAL_STEP + 2u * REC_COST_CRC_WORD) : 0);
}

/* the open block is full or fills on this tick by its tick count: its close goes first, and the
 * predictor costing and CRC catch-up leave it their room */
static bool close_due(const hf_recorder_t *r) {
    return r->wp - (r->blk + REC_HDR) >= r->cfg.block_bytes || r->n_ticks + 1u >= r->cfg.block_ticks;
}

/* The end of every tick: count it; a full block's close, then a pending seal step, then a
 * reserved snapshot's copy or as much of its CRC as fits. Each waits for a tick with room for it;
 * a close at most REC_CLOSE_WAIT_MAX ticks (data_need has room for the ticks in between), a seal
 * REC_SEAL_WAIT_MAX, a snapshot's copy REC_SNAP_WAIT_MAX (then they run anyway); a snapshot's CRC has no
 * deadline (the next snapshot is reserved only after it). room: what is left of the tick (tick_room, less this
 * tick's own long coding); block_work: a block was opened on this tick. */
static void tick_tail(hf_recorder_t *r, int32_t room, bool block_work) {
    r->n_ticks++;
    r->tick_index++;
    uint32_t bytes = r->wp - (r->blk + REC_HDR);
    if (bytes >= r->cfg.block_bytes || r->n_ticks >= r->cfg.block_ticks) {
        /* (not while the previous block's seal is pending: that goes first, else the close
         * would finish it whole) */
        if ((room >= (int32_t)REC_COST_CLOSE && !r->seal_pending) || r->close_deferred >= REC_CLOSE_WAIT_MAX) {
            close_data_block(r); /* and a snapshot's block reserved after it when one is due */
            open_data_block(r);
            r->close_deferred = 0u;
            room -= (int32_t)REC_COST_CLOSE;
            block_work = true;
        } else {
            r->close_deferred++;
        }
    }
    if (r->seal_pending && !block_work) {
        /* as many words as fit (the header's seal with the last of them, when that fits too), or
         * REC_SEAL_WORDS when it waited too long */
        const uint32_t left = (r->seal_end - r->seal_crc_wp) >> 2;
        const int32_t avail = room - (int32_t)REC_COST_SEAL_STEP;
        uint32_t words = avail > 0 ? (uint32_t)avail / REC_COST_CRC_WORD : 0u;
        bool step = words > 0u;
        if (words >= left) { /* all of them: only with the header's seal too (else one is kept) */
            const bool finish = avail >= (int32_t)(left * REC_COST_CRC_WORD + REC_COST_SEAL_FINISH);
            words = finish ? left : (left > 0u ? left - 1u : 0u);
            step = finish || words > 0u;
        }
        if (step) {
            seal_step(r, words);
            r->seal_deferred = 0u;
            room -= (int32_t)(REC_COST_SEAL_STEP + words * REC_COST_CRC_WORD +
                              (r->seal_pending ? 0u : REC_COST_SEAL_FINISH));
        } else if (r->seal_deferred >= REC_SEAL_WAIT_MAX) {
            seal_step(r, REC_SEAL_WORDS);
            r->seal_deferred = 0u;
            room = 0;
        } else {
            r->seal_deferred++;
        }
    }
    if (r->snap_copy_due && !block_work) {
        /* the state into the reserved snapshot block: on a tick with room (nothing waits for it
         * but the next snapshot), or anyway once it waited REC_SNAP_WAIT_MAX ticks */
        if (room >= (int32_t)REC_COST_SNAPSHOT || r->snap_copy_wait >= REC_SNAP_WAIT_MAX) {
            copy_snapshot(r);
            room -= (int32_t)REC_COST_SNAPSHOT;
        } else {
            r->snap_copy_wait++;
        }
        return; /* its CRC from the next tick */
    }
    if (r->snap_pending && room >= (int32_t)(REC_COST_CRC_STEP + REC_COST_CRC_WORD)) {
        /* as many words as fit */
        const uint32_t fit = 4u * (((uint32_t)room - REC_COST_CRC_STEP) / REC_COST_CRC_WORD);
        snapshot_crc_step(r, fit < r->cfg.snapshot_chunk ? fit : r->cfg.snapshot_chunk);
    }
}

/* The six IMU channels as counts (gyro x y z, acc x y z); bit c of the result: channel c is off
 * the count grid (its float is stored instead). Shared by both paths below (out of line: once in
 * flash). */
__attribute__((noinline)) static uint32_t imu_counts(const hf_recorder_t *r, const hf_input_t *in,
                                                     int32_t cnt[HF_REC_IMU_CH]) {
    const float ig = r->inv_gyro_lsb, lg = r->cfg.gyro_lsb_rads, ia = r->inv_acc_lsb, la = r->cfg.acc_lsb_ms2;
    uint32_t rawmask = 0u;
#pragma GCC unroll 3
    for (int c = 0; c < 3; ++c) {
        if (!to_count(in->gyro_rads[c], ig, lg, &cnt[c])) rawmask |= 1u << c;
        if (!to_count(in->acc_ms2[c], ia, la, &cnt[3 + c])) rawmask |= 8u << c;
    }
    return rawmask;
}

/* The next block's predictor choice: the two predictors' costs of one channel a sample, the
 * channels in turn (a sixth of the work of costing all six); a raw channel (bit in rawmask) adds
 * nothing. Not on a flow frame's step (the flight's heaviest ticks): the callers test that. */
HF_REC_INLINE void cost_predictors(hf_recorder_t *r, const int32_t cnt[HF_REC_IMU_CH], uint32_t hpos, uint32_t rawmask) {
    const uint32_t k = r->bs.cost_ch;
    if (!(rawmask & (1u << k))) {
        const int32_t d1 = cnt[k] - r->imu_last[k], ds = cnt[k] - r->hist[k][hpos];
        r->bs.cost_prev[k] += (uint32_t)(d1 < 0 ? -d1 : d1);
        r->bs.cost_season[k] += (uint32_t)(ds < 0 ? -ds : ds);
    }
    r->bs.cost_ch = k + 1u < HF_REC_IMU_CH ? k + 1u : 0u;
}

/* The change of a sample's time offset from the tick (t_us - in->t_us) against the previous one:
 * put_s8e'd after the tag when it changed, flag set in *tag_bits. */
HF_REC_INLINE uint8_t *code_offset(uint8_t *p, uint32_t t_us, uint32_t tick_t_us, int32_t *prev, uint32_t flag,
                                   uint32_t *tag_bits, uint32_t *esc) {
    const int32_t off = (int32_t)(t_us - tick_t_us);
    const int32_t doff = (int32_t)((uint32_t)off - (uint32_t)*prev);
    if (doff) {
        *tag_bits |= flag;
        p = put_s8e(p, doff, esc);
    }
    *prev = off;
    return p;
}

/* A sample whose six channels are all counts: the next block's predictor costing (one channel a
 * sample, not on a tick without room for it), six residual bytes (ESC8 for a
 * residual outside [-127, 127]), then each wide residual's count (2 bytes), and the predictors'
 * state. Returns the next byte. */
__attribute__((noinline)) static uint8_t *code_imu_counts(hf_recorder_t *r, uint8_t *p, const int32_t cnt[HF_REC_IMU_CH],
                                                          bool no_costing, uint32_t *escapes) {
    const uint32_t season = r->cfg.season;
    const uint32_t count = r->bs.imu_count, hpos = r->bs.hpos;
    const bool warm = season > 0u && count >= season;
    const uint32_t use_season = warm ? r->pred_mask : 0u;
    if (warm && !no_costing) cost_predictors(r, cnt, hpos, 0u);
    uint32_t wide = 0u; /* residuals outside [-127, 127] (bit c) */
#pragma GCC unroll 6
    for (int c = 0; c < HF_REC_IMU_CH; ++c) {
        const int32_t pred = (use_season & (1u << c)) ? r->hist[c][hpos] : r->imu_last[c];
        const int32_t v = cnt[c] - pred;
        const uint32_t w = (uint32_t)(v + 127) > 254u;
        p[c] = w ? (uint8_t)ESC8 : (uint8_t)v;
        wide |= w << c;
        r->imu_last[c] = (int16_t)cnt[c];
        r->hist[c][hpos] = (int16_t)cnt[c];
    }
    p += HF_REC_IMU_CH;
    for (uint32_t m = wide; m; m &= m - 1u) {
        put_u16(p, (uint32_t)cnt[__builtin_ctz(m)]);
        p += 2;
        ++*escapes;
    }
    r->bs.hpos = (season > 0u && hpos + 1u < season) ? hpos + 1u : 0u;
    r->bs.imu_count = count + 1u;
    return p;
}

/* A ToF sample: tag byte (TOF_*), [put_s8e offset change], u16 count or the float's 4 bytes,
 * [reliability]. Returns the next byte. */
__attribute__((noinline)) static uint8_t *code_tof(hf_recorder_t *r, uint8_t *p, const hf_input_t *in, uint32_t *esc) {
    uint8_t *tag = p++;
    uint32_t t = 0u;
    p = code_offset(p, in->tof_t_us, in->t_us, &r->tof_off_prev, TOF_OFF, &t, esc);
    int32_t d;
    if (to_ucount(in->tof_distance_m, r->inv_tof_lsb, r->cfg.tof_lsb_m, &d)) {
        t |= TOF_COUNT;
        put_u16(p, (uint32_t)d);
        p += 2;
        r->tof_prev = (uint16_t)d;
    } else {
        put32(p, fbits(in->tof_distance_m));
        p += 4;
    }
    if (in->tof_reliability != r->rel_prev) {
        t |= TOF_REL;
        *p++ = in->tof_reliability;
        r->rel_prev = in->tof_reliability;
    }
    *tag = (uint8_t)t;
    return p;
}

/* A flow frame: tag byte (FLOW_*), [put_s8e offset change], dx and dy (put_s8e), [squal]. */
__attribute__((noinline)) static uint8_t *code_flow(hf_recorder_t *r, uint8_t *p, const hf_input_t *in, uint32_t *esc) {
    uint8_t *tag = p++;
    uint32_t t = 0u;
    p = code_offset(p, in->flow_t_us, in->t_us, &r->flow_off_prev, FLOW_OFF, &t, esc);
    p = put_s8e(p, in->flow_dx, esc);
    p = put_s8e(p, in->flow_dy, esc);
    if (in->flow_squal != r->squal_prev) {
        t |= FLOW_SQUAL;
        *p++ = in->flow_squal;
        r->squal_prev = in->flow_squal;
    }
    *tag = (uint8_t)t;
    return p;
}

/* The lean paths: a tick coded apart from the general path below (the same bytes, fewer
 * instructions: no tests for what cannot occur, and a small function's registers). Both need the
 * block open, an IMU sample whose time offset did not change and whose six channels are all on the
 * count grid, the tick time's residual within [-3, 3], and no event; false, having changed
 * nothing, on any other tick. `arrivals` is a constant at the two call sites below (this is
 * inlined into each): false, the usual tick (the caller has checked that no ToF sample or flow
 * frame came; a fresh command whose body did not change, a heartbeat, is only its flag); true, a
 * tick with a ToF sample or a flow frame, with or without such a command (the caller has compared
 * the body). */
HF_REC_INLINE bool log_lean_tick(hf_recorder_t *r, const hf_input_t *in, const hf_command_t *cmd, uint32_t cmask,
                                 bool fresh, const hf_output_t *out, const bool arrivals) {
    const int32_t imu_off = (int32_t)(in->imu_t_us - in->t_us);
    const int32_t dt = (int32_t)(in->t_us - r->t_prev - r->cfg.tick_us);
    if (!r->open || !in->imu_new || r->n_events || imu_off != r->imu_off_prev || !dt_codable(dt))
        return false;
    int32_t cnt[HF_REC_IMU_CH];
    if (imu_counts(r, in, cnt) != 0u) return false;
    const bool tof = arrivals && in->tof_new, flow = arrivals && in->flow_new;
    /* a changed command: its coding is beyond what a usual tick's budget holds (the recorder's
     * deferred work waits for the next ticks) */
    int32_t room = arrivals && cmask ? 0 : tick_room(r);
    const bool tight = room < (int32_t)REC_COST_PREDICT || close_due(r); /* no predictor costing */
    if (!tight) room -= (int32_t)REC_COST_PREDICT;
    uint8_t *const p0 = (uint8_t *)r->ring + r->wp;
    const uint32_t flags = F_IMU | (tof ? F_TOF : 0u) | (flow ? F_FLOW : 0u) | (fresh ? F_FRESH : 0u);
    p0[0] = (uint8_t)(flags | ((uint32_t)(dt + DT_BIAS) << DT_SHIFT));
    r->t_prev = in->t_us;
    r->fresh_prev = fresh ? 1u : 0u;
    uint32_t esc = r->escapes; /* (in a register where the ToF and flow coders may add to it) */
    uint8_t *p = p0 + 1;
    if (arrivals && cmask) {
        p0[0] |= (uint8_t)F_EXT;
        p0[1] = (uint8_t)(F_CMD >> 8);
        p++;
    }
    p = code_imu_counts(r, p, cnt, tight, arrivals ? &esc : &r->escapes);
    if (arrivals) {
        if (tof) p = code_tof(r, p, in, &esc);
        if (flow) p = code_flow(r, p, in, &esc);
        if (cmask) p = write_command(r, p, cmd, cmask);
        r->escapes = esc;
    }
    const uint32_t new_bytes = (uint32_t)(p - p0);
    r->wp += new_bytes;
    if (room >= catch_up_room(r) && !close_due(r)) {
        crc_catch_up(r, (new_bytes >> 2) + 1u + REC_CRC_WORDS);
        room -= (int32_t)REC_COST_CATCH_UP;
    }
    if (r->cfg.digest && r->flight) r->digest_h = digest_tick(r->digest_h, r->flight, out);
    tick_tail(r, room, false);
    return true;
}

__attribute__((noinline)) static bool log_usual_tick(hf_recorder_t *r, const hf_input_t *in, bool fresh,
                                                     const hf_output_t *out) {
    return log_lean_tick(r, in, NULL, 0u, fresh, out, false);
}

__attribute__((noinline)) static bool log_arrival_tick(hf_recorder_t *r, const hf_input_t *in, bool fresh,
                                                       const hf_output_t *out) {
    return log_lean_tick(r, in, NULL, 0u, fresh, out, true);
}

__attribute__((noinline)) static bool log_command_tick(hf_recorder_t *r, const hf_input_t *in, const hf_command_t *cmd,
                                                       uint32_t cmask, const hf_output_t *out) {
    return log_lean_tick(r, in, cmd, cmask, true, out, true);
}

/* noinline: as hf_flight_step (flight.c), between a port's two timer reads */
__attribute__((noinline)) void hf_recorder_log_tick(hf_recorder_t *r, const hf_input_t *in, const hf_command_t *cmd,
                                                   const hf_output_t *out) {
    if (!r->ok || !in) return;
    static const hf_command_t zero_cmd;
    if (!cmd) cmd = &zero_cmd;
    const uint8_t fresh = cmd->fresh ? 1u : 0u;
    uint32_t cmask = 0u;
    if (fresh) {
        /* The command's body is what the flight software reads only on a fresh tick
         * (hf_commander_update): it is stored when it changed on a fresh tick (the changed
         * fields), and replay feeds the last stored body on the other ticks (the digest proves
         * that is all it read). The flight compared it with the last fresh body already
         * (hf_flight_t.cmd_changed, the same fields): once cmd_prev is that body (after the
         * first fresh tick) its mask is the recorder's (~110 instructions saved). */
        cmask = r->cmd_synced && r->flight ? r->flight->cmd_changed : command_mask(r, cmd);
        r->cmd_synced = r->flight != NULL; /* after this tick cmd_prev is this body, as cmd_last is */
    }
    if (cmask ? log_command_tick(r, in, cmd, cmask, out)
              : !in->tof_new && !in->flow_new ? log_usual_tick(r, in, fresh != 0u, out)
                                              : log_arrival_tick(r, in, fresh != 0u, out))
        return;
    /* The general path: a tick the lean paths do not code (the block's first, events, raw
     * samples, a changed IMU time offset or tick-time escape). The work that is not this tick's
     * own (the CRC's catch-up, a close, a seal step, a snapshot's copy or CRC) fits into the
     * room the flight's tick_load leaves (tick_tail); none on a tick whose own coding is long. */
    int32_t room = tick_room(r);
    bool block_work = !r->open; /* the first block opens on this tick */
    if (block_work) open_data_block(r);

    /* what is unusual about this tick */
    uint32_t flags = 0u;
    int32_t cnt[HF_REC_IMU_CH] = {0}; /* every entry is written unless its bit in rawmask is set */
    uint32_t rawmask = 0u;
    int32_t imu_off = 0;
    if (in->imu_new) {
        flags |= F_IMU;
        imu_off = (int32_t)(in->imu_t_us - in->t_us);
        if (imu_off != r->imu_off_prev) flags |= F_IMU_OFF;
        rawmask = imu_counts(r, in, cnt);
        if (rawmask) flags |= F_IMU_RAW;
    }
    if (in->tof_new) flags |= F_TOF;
    if (in->flow_new) flags |= F_FLOW;
    if (fresh) flags |= F_FRESH;
    if (cmask) flags |= F_CMD;
    if (r->n_events) flags |= F_EVENT;
    /* a long coding (raw samples, a changed command, events): beyond what the flight counted */
    if (flags & (F_IMU_RAW | F_CMD | F_EVENT)) room = 0;
    const bool tight = room < (int32_t)REC_COST_PREDICT || close_due(r); /* no predictor costing */
    if (!tight) room -= (int32_t)REC_COST_PREDICT;

    uint8_t *const p0 = (uint8_t *)r->ring + r->wp;
    uint8_t *p = p0;
    uint32_t esc = r->escapes;
    const int32_t dt = (int32_t)(in->t_us - r->t_prev - r->cfg.tick_us);
    r->t_prev = in->t_us;
    const uint32_t dt_code = dt_codable(dt) ? (uint32_t)(dt + DT_BIAS) : DT_ESC;
    if (flags >> 8) {
        p[0] = (uint8_t)(flags | F_EXT | (dt_code << DT_SHIFT));
        p[1] = (uint8_t)(flags >> 8);
        p += 2;
    } else {
        *p++ = (uint8_t)(flags | (dt_code << DT_SHIFT));
    }
    if (dt_code == DT_ESC) p = put_s8e(p, dt, &esc);
    r->fresh_prev = fresh;

    /* the IMU residuals: one signed byte each (ESC8 + the count when wider) */
    if (in->imu_new) {
        if (flags & F_IMU_OFF) {
            p = put_s8e(p, (int32_t)((uint32_t)imu_off - (uint32_t)r->imu_off_prev), &esc);
            r->imu_off_prev = imu_off;
        }
        if (!rawmask) {
            p = code_imu_counts(r, p, cnt, tight, &esc); /* the usual sample */
        } else {
            /* raw channels (off the count grid): the costing of the counted ones, ESC8 for each raw
             * channel and a wide residual, then in channel order a raw channel's float (4 bytes)
             * and a wide residual's count (2 bytes) */
            const uint32_t season = r->cfg.season;
            const uint32_t count = r->bs.imu_count, hpos = r->bs.hpos;
            const bool warm = season > 0u && count >= season;
            const uint32_t use_season = warm ? r->pred_mask : 0u;
            if (warm && !tight) cost_predictors(r, cnt, hpos, rawmask);
            uint32_t wide = 0u;
            *p++ = (uint8_t)rawmask;
            for (int c = 0; c < HF_REC_IMU_CH; ++c) {
                const int32_t pred = (use_season & (1u << c)) ? r->hist[c][hpos] : r->imu_last[c];
                int32_t x = pred; /* a raw channel's count is unknown: its predictors carry on from pred */
                p[c] = (uint8_t)ESC8;
                if (!(rawmask & (1u << c))) {
                    x = cnt[c];
                    const int32_t v = x - pred;
                    const uint32_t w = (uint32_t)(v + 127) > 254u;
                    if (!w) p[c] = (uint8_t)v;
                    wide |= w << c;
                }
                r->imu_last[c] = (int16_t)x;
                r->hist[c][hpos] = (int16_t)x;
            }
            p += HF_REC_IMU_CH;
            for (int c = 0; c < HF_REC_IMU_CH; ++c) {
                if (rawmask & (1u << c)) {
                    put32(p, fbits(c < 3 ? in->gyro_rads[c] : in->acc_ms2[c - 3]));
                    p += 4;
                } else if (wide & (1u << c)) {
                    put_u16(p, (uint32_t)cnt[c]);
                    p += 2;
                    esc++;
                }
            }
            r->bs.hpos = (season > 0u && hpos + 1u < season) ? hpos + 1u : 0u;
            r->bs.imu_count = count + 1u;
        }
    }

    if (in->tof_new) p = code_tof(r, p, in, &esc);
    if (in->flow_new) p = code_flow(r, p, in, &esc);

    if (flags & F_CMD) p = write_command(r, p, cmd, cmask);

    if (flags & F_EVENT) {
        *p++ = (uint8_t)(r->n_events - 1u);
        for (uint32_t i = 0; i < r->n_events; ++i) {
            *p = r->ev_code[i];
            put32(p + 1, r->ev_value[i]);
            p += 5;
        }
        r->n_events = 0u;
    }

    r->escapes = esc;
    const uint32_t new_bytes = (uint32_t)(p - p0);
    r->wp += new_bytes;
    /* this tick's words and some of the lag, where the tick has room for it (not on a tick whose
     * own coding was long: a command change, events, raw samples, up to REC_TICK_MAX bytes), leaving
     * a pending seal its step's room first (catch_up_room): the next ticks catch up (REC_CRC_WORDS
     * more than their own each) */
    if (room >= catch_up_room(r) && !close_due(r)) {
        crc_catch_up(r, (new_bytes >> 2) + 1u + REC_CRC_WORDS);
        room -= (int32_t)REC_COST_CATCH_UP;
    }

    if (r->cfg.digest && r->flight) r->digest_h = digest_tick(r->digest_h, r->flight, out);

    tick_tail(r, room, block_work);
}

void hf_recorder_event(hf_recorder_t *r, uint8_t code, uint32_t value) {
    if (!r->ok) return;
    if (r->n_events >= HF_REC_MAX_EVENTS) {
        r->dropped_events++;
        return;
    }
    r->ev_code[r->n_events] = code;
    r->ev_value[r->n_events] = value;
    r->n_events++;
}

void hf_recorder_finish(hf_recorder_t *r) {
    if (!r->ok) return;
    if (r->open && r->n_ticks > 0u) close_data_block(r);
    if (r->snap_copy_due) copy_snapshot(r);
    if (r->seal_pending) seal_step(r, 0xFFFFFFFFu);
    if (r->snap_pending) snapshot_crc_step(r, 0xFFFFFFFFu);
}

uint32_t hf_recorder_used_bytes(const hf_recorder_t *r) {
    if (!r->ok || r->nblocks == 0u) return 0u;
    if (r->tail < r->head) return r->head - r->tail;
    return (r->wrap_end - r->tail) + r->head;
}

HF_COLD size_t hf_recorder_dump(const hf_recorder_t *r, void (*write)(void *ctx, const uint8_t *data, size_t n),
                        void *ctx) {
    if (!r->ok || !write) return 0u;
    size_t total = 0u;
    write(ctx, r->mem, r->params_bytes);
    total += r->params_bytes;
    uint32_t off = r->tail, ticks = 0u;
    for (uint32_t i = 0; i < r->nblocks; ++i) {
        if (off >= r->wrap_end && r->tail >= r->head) off = 0u; /* end of the upper segment */
        uint32_t size = block_size_at(r, off);
        uint32_t type = (RW(r, off) >> 16) & 0xFFu;
        if (type == HF_REC_DATA) ticks += RW(r, off + 8u) & 0xFFFFu;
        write(ctx, (const uint8_t *)r->ring + off, size);
        total += size;
        off += size;
    }
    /* END: what the recorder knows about the whole flight (a truncated dump lacks it) */
    uint8_t e[REC_HDR + 20u + 4u];
    uint8_t *p = e + REC_HDR;
    put32(p, r->nblocks);
    put32(p + 4, ticks);
    put32(p + 8, r->tick_index);
    put32(p + 12, r->evicted_blocks);
    put32(p + 16, r->dropped_events);
    put32(e, header_w0(HF_REC_END));
    put32(e + 4, r->seq);
    put32(e + 8, 20u << 16);
    uint32_t crc = crc_bytes(r->crc_table, 0xFFFFFFFFu, p, 20u);
    crc = crc_bytes(r->crc_table, crc, e, REC_HDR);
    put32(p + 20, crc ^ 0xFFFFFFFFu);
    write(ctx, e, sizeof e);
    total += sizeof e;
    return total;
}
