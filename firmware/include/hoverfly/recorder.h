/* recorder.h — the on-board flight recorder: a RAM ring of compact, CRC-checked blocks holding
 * exactly what a bit-exact replay of the flight software needs.
 *
 * What is stored: every tick's input (hf_input_t: raw sensor samples with their times) and
 * command (hf_command_t), the parameters once (the whole hf_flight_params_t, calibration
 * included), port events, and optionally a state snapshot every few blocks. Estimates and outputs
 * are NOT stored: replay recomputes them (python/hoverfly/replay.py). A 32-bit digest of each
 * tick's outputs and estimates is folded into its block so replay can prove the recomputation is
 * bit-identical to what the robot computed.
 *
 * Why it is small and cheap (docs/firmware-port.md has the numbers; format version 3): sensor values
 * are stored as the integer counts the sensors produced (the drivers make floats as
 * (float)count * lsb, so the recorder inverts that and checks it is exact, else it stores the
 * float bits: always lossless), the IMU's as residuals of a predictor (the previous sample, or the
 * sample one flapping period ago, chosen per channel and block), all byte-aligned: a flags byte
 * that also carries the tick-time jitter (-3..3 us), one signed byte per IMU residual (an escape
 * byte and the 16-bit count when it is wider), and ToF/flow/command/event fields only when new.
 * A usual tick (IMU sample only, the usual jitter, the command unchanged) is 7 bytes. Version 2
 * coded the same values with adaptive Rice codes (~8 B/tick on the plant stream instead of ~10,
 * ~300 instructions a tick more).
 *
 * Memory: [PARAMS block][ring of DATA / SNAPSHOT blocks]. When the ring is full the oldest blocks
 * are dropped. Blocks are never split at the ring's end. Each block is self-contained (its first
 * bytes carry the predictor state), so a dump whose oldest blocks were overwritten still decodes;
 * replay then restarts from the first SNAPSHOT.
 *
 * Block layout (little-endian; total 16 + payload_len bytes, a multiple of 4):
 *   u8 'H', u8 'R', u8 type (1 PARAMS, 2 DATA, 3 SNAPSHOT, 4 END), u8 version (HF_REC_VERSION),
 *   u32 seq (0 = PARAMS, then one per block), u16 n_ticks, u16 payload_len, payload,
 *   u32 crc = CRC-32/IEEE of (payload, then the 12 header bytes)  [zlib.crc32(payload + hdr)]
 *
 * A DATA block's payload: a 120-byte state header (the decoder's starting point: the coder's state
 * and the last fresh command's body), the ticks' bytes
 * (recorder.c documents them; replay.py decodes them), zero bytes to a whole word, the digest word.
 *
 * Cost: all per-tick work is incremental (the CRC runs a few words behind the writer, the tick's
 * words and 3 more a tick, none on a flow frame's step, so neither opening a block, whose state
 * header is written at once, nor closing one costs a pass over the block); a snapshot is a copy of
 * hf_flight_t, its CRC spread over the following ticks (at most snapshot_chunk bytes each).
 */
#ifndef HOVERFLY_RECORDER_H
#define HOVERFLY_RECORDER_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hoverfly/flight.h"

#define HF_REC_VERSION 4u /* 4: the last command in the block's state header, tick-time code 0 unused (3: byte-aligned tick coding; 2: adaptive Rice) */
#define HF_REC_PARAMS 1u
#define HF_REC_DATA 2u
#define HF_REC_SNAPSHOT 3u
#define HF_REC_END 4u

/* the largest block_bytes: a block's payload length is a u16, with its state header and the
 * ticks its close may wait (recorder.c checks the sum) */
#define HF_REC_BLOCK_BYTES_MAX 59591u
#define HF_REC_IMU_CH 6     /* gyro x y z, acc x y z */
#define HF_REC_SEASON_MAX 32
#define HF_REC_MAX_EVENTS 4

/* Event codes (hf_recorder_event); replay lists them, the flight software never sees them. */
enum {
    HF_EVENT_START = 1,       /* value: port-defined (e.g. firmware build id) */
    HF_EVENT_OVERRUN = 2,     /* value: microseconds the tick started late */
    HF_EVENT_SENSOR_ERROR = 3,/* value: sensor id << 16 | error code */
    HF_EVENT_LINK = 4,        /* value: radio link state */
    HF_EVENT_USER = 5,
};

typedef struct {
    float gyro_lsb_rads;      /* the IMU driver's scale: gyro = (float)count * gyro_lsb_rads */
    float acc_lsb_ms2;        /* acc = (float)count * acc_lsb_ms2 */
    float tof_lsb_m;          /* distance = (float)count * tof_lsb_m */
    uint32_t tick_us;         /* nominal tick period (time residuals are taken against it) */
    uint16_t block_bytes;     /* a data block closes once its payload reaches this many bytes */
    uint16_t block_ticks;     /* ... or holds this many ticks */
    uint16_t season;          /* IMU seasonal predictor lag in samples: flapping repeats every
                                 16 ticks at 330 Hz / 480 Hz (11 strokes); 0 = previous sample only */
    uint16_t snapshot_every;  /* a state snapshot after every N data blocks; 0 = never */
    uint16_t snapshot_chunk;  /* snapshot bytes CRC'd per tick at most (multiple of 4; fewer where
                                 the tick has less room) */
    bool digest;              /* fold a digest of outputs and estimates into each data block */
} hf_recorder_config_t;

typedef struct {
    hf_recorder_config_t cfg;
    const hf_flight_t *flight;  /* the instance recorded: snapshots and digests read it */
    float inv_gyro_lsb, inv_acc_lsb, inv_tof_lsb;
    uint8_t *mem;               /* [PARAMS block][ring] */
    uint32_t params_bytes;      /* size of the PARAMS block at mem */
    uint32_t *ring;             /* written in 32-bit words (offsets below are in bytes) */
    uint32_t cap;               /* ring bytes (multiple of 4) */
    uint32_t head, tail, wrap_end, nblocks;
    uint32_t seq;
    uint32_t need_data, need_snap;
    bool ok, open;
    /* the open data block */
    uint32_t blk, wp;           /* offsets in the ring: block start, next byte */
    uint32_t crc, crc_wp;       /* CRC of the block's words before crc_wp (it runs behind wp) */
    uint32_t n_ticks;
    uint32_t digest_h;
    /* coder state (carried across blocks through each block's state header) */
    uint32_t tick_index;        /* ticks logged since init */
    uint32_t t_prev;
    int32_t imu_off_prev, tof_off_prev, flow_off_prev;
    int16_t imu_last[HF_REC_IMU_CH];
    int16_t hist[HF_REC_IMU_CH][HF_REC_SEASON_MAX];
    uint16_t tof_prev;
    uint8_t rel_prev, squal_prev, fresh_prev;
    uint8_t pred_mask;          /* bit c: IMU channel c uses the seasonal predictor this block */
    /* coder state that restarts with each block (zeroed at once when a block opens) */
    struct {
        uint32_t cost_prev[HF_REC_IMU_CH], cost_season[HF_REC_IMU_CH];
        uint32_t hpos, imu_count;
        uint32_t cost_ch;       /* the IMU channel whose predictor costs this sample adds to */
    } bs;
    hf_command_t cmd_prev;      /* the last fresh command's body as coded (each block's state header
                                   starts from it) */
    /* a snapshot block reserved at a block's close, its copy of the state waiting for a tick with
     * room (snap_copy_wait: ticks waited), then its CRC still being computed (snap_pending) */
    bool snap_copy_due;
    uint32_t snap_copy_wait;
    bool snap_pending;
    uint32_t snap_blk, snap_done, snap_len, snap_crc;
    uint32_t blocks_since_snap;
    /* a closed data block whose CRC is still being finished (its words [seal_crc_wp, seal_end)
     * and its header: on a later quiet tick, not on the tick that closes it and opens the next) */
    bool seal_pending;
    uint32_t seal_blk, seal_end, seal_crc_wp, seal_crc;
    /* ticks a due block close / pending seal has waited for a tick with room */
    uint32_t close_deferred, seal_deferred;
    bool cmd_synced;            /* cmd_prev is the flight's last fresh command (hf_flight_t.cmd_last):
                                   its cmd_changed then says which fields of a fresh command changed */
    /* events queued for the next tick */
    uint8_t n_events;
    uint8_t ev_code[HF_REC_MAX_EVENTS];
    uint32_t ev_value[HF_REC_MAX_EVENTS];
    /* statistics */
    uint32_t evicted_blocks, dropped_events, escapes;
    /* CRC-32 byte table, built by hf_recorder_init (in RAM rather than flash) */
    uint32_t crc_table[256];
} hf_recorder_t;

/* 200 KB ring, 480 Hz, an ICM-42688-class IMU at +-2000 deg/s and +-16 g, a mm ToF. */
void hf_recorder_config_default(hf_recorder_config_t *c);
/* Bytes of memory the recorder needs at least for this configuration. */
size_t hf_recorder_min_bytes(const hf_recorder_config_t *c);
/* Lay out the PARAMS block (from f->params) and an empty ring in mem (4-byte aligned, best declared
 * as uint32_t[]: the ring is written in 32-bit words; little-endian targets only). The
 * recorder reads *f at every tick (digest) and snapshot; f must outlive it. false: too small or
 * an invalid configuration (then every other call does nothing). */
bool hf_recorder_init(hf_recorder_t *r, void *mem, size_t bytes, const hf_recorder_config_t *c,
                      const hf_flight_t *f);
/* Log one tick: call right after hf_flight_step with the same input and command (cmd may be NULL:
 * all zero) and its output (NULL: no digest of the outputs). */
void hf_recorder_log_tick(hf_recorder_t *r, const hf_input_t *in, const hf_command_t *cmd,
                          const hf_output_t *out);
/* Queue an event for the next logged tick (up to HF_REC_MAX_EVENTS; more are counted as dropped). */
void hf_recorder_event(hf_recorder_t *r, uint8_t code, uint32_t value);
/* Close the open block and finish a pending snapshot (before a dump; logging may continue). */
void hf_recorder_finish(hf_recorder_t *r);
/* Write the PARAMS block, every complete block oldest first, and an END block through write().
 * Returns the bytes written. */
size_t hf_recorder_dump(const hf_recorder_t *r, void (*write)(void *ctx, const uint8_t *data, size_t n),
                        void *ctx);
/* Bytes of ring in use (complete blocks). */
uint32_t hf_recorder_used_bytes(const hf_recorder_t *r);

#endif
