"""hoverfly.replay — decode a flight-recorder dump, re-run the flight software on the host, verify
that it computes what the robot computed, bit for bit, and export CSV / Parquet / MAT and plots.

The dump format is firmware/include/hoverfly/recorder.h (blocks) and firmware/src/record/recorder.c
(the coding); this decoder mirrors recorder.c line by line. A dump is read block by block; the
first block that is cut short, fails its CRC or does not follow its predecessor stops decoding,
and Dump.stop says where and why in one line. What was decoded before it is kept.

    hoverfly replay rec.bin                       summary (ticks, seconds, bytes/tick, events)
    hoverfly replay rec.bin --verify              re-run and check every block's digest of
                                                  outputs and estimates (exit 0 only if identical)
    hoverfly replay rec.bin --verify --truth m4_out.bin
                                                  ... and every output and state field on every
                                                  tick against what the M4 harness wrote
    hoverfly replay rec.bin --csv f.csv --parquet f.parquet --mat f.mat --plot f.png
"""
from __future__ import annotations

import dataclasses
import json
import sys
import zlib
from pathlib import Path
from typing import Optional

import numpy as np

MAGIC = b"HR"
VERSION = 4  # recorder.h HF_REC_VERSION (4: the last command in the state header; 3: byte-aligned tick coding)
T_PARAMS, T_DATA, T_SNAPSHOT, T_END = 1, 2, 3, 4
TYPE_NAMES = {T_PARAMS: "PARAMS", T_DATA: "DATA", T_SNAPSHOT: "SNAPSHOT", T_END: "END"}
STATE_BYTES = 120  # 11 words of coder state, then the last fresh command's 19 words (hf_command_t)
ESC8 = 0x80  # recorder.c: a residual byte that announces the value in the next bytes
# recorder.c: the flags byte (bits 5-7: the tick time's residual + DT_BIAS, DT_ESC: it follows), the
# second flags byte (F_EXT) shifted by 8, the first byte of a ToF sample and of a flow frame
F_IMU, F_TOF, F_FLOW, F_FRESH, F_EXT = 1, 2, 4, 8, 16
F_IMU_OFF, F_IMU_RAW, F_CMD, F_EVENT = 1 << 8, 1 << 9, 1 << 10, 1 << 11
DT_SHIFT, DT_BIAS, DT_ESC = 5, 3, 7
TOF_COUNT, TOF_OFF, TOF_REL = 1, 2, 4
FLOW_OFF, FLOW_SQUAL = 1, 2
DIGEST_SEED, DIGEST_MUL = 2166136261, 16777619
EVENTS = {1: "start", 2: "overrun", 3: "sensor_error", 4: "link", 5: "user"}
# recorder.c cmd_field_off/cmd_field_size: (field, element, bits)
COMMAND_FIELDS = ([("request", None, 8)] + [("target_m", i, 32) for i in range(3)] +
                  [("target_yaw_rad", None, 32), ("traj_kind", None, 8)] +
                  [("traj_a_m", i, 32) for i in range(3)] + [("traj_b_m", i, 32) for i in range(3)] +
                  [("traj_period_s", None, 32), ("traj_transition_s", None, 32), ("traj_yaw_per_rev", None, 32)] +
                  [("rate", i, 32) for i in range(4)])
# digest_tick() in recorder.c: the outputs, then these state fields (element or None)
DIGEST_STATE = [("att.q", 0), ("att.q", 1), ("att.q", 2), ("att.q", 3), ("att.bias_int_rads", 0),
                ("att.bias_int_rads", 1), ("alt.z_m", None), ("alt.zdot_ms", None), ("lat.v_ms", 0),
                ("lat.v_ms", 1), ("lat.pos_m", 0), ("lat.pos_m", 1), ("thrust_cmd_n", None),
                ("cmd.sp.pos_m", 2)]


class DumpError(ValueError):
    pass


def _i32(u: int) -> int:
    u &= 0xFFFFFFFF
    return u - (1 << 32) if u & 0x80000000 else u


def _f32(bits: int) -> float:
    return float(np.array([bits], dtype="<u4").view("<f4")[0])


def _f32_of(u) -> np.ndarray:
    return np.asarray(u, dtype="<u4").view("<f4")


class _Bytes:
    """Reader over a block's tick bytes (mirror of recorder.c's byte writer)."""

    def __init__(self, data: bytes):
        self.d = data
        self.pos = 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.d):
            raise DumpError("tick bytes end inside a tick")
        b = self.d[self.pos:self.pos + n]
        self.pos += n
        return b

    def u(self, n: int) -> int:
        return int.from_bytes(self.take(n), "little")

    def s8e(self) -> int:
        """put_s8e: a signed byte in [-127, 127], or ESC8 and a 32-bit value."""
        v = self.u(1)
        if v == ESC8:
            return _i32(self.u(4))
        return v - 256 if v & 0x80 else v


@dataclasses.dataclass
class Block:
    offset: int
    type: int
    seq: int
    n_ticks: int
    payload: bytes
    first_tick: int = 0
    digest: Optional[int] = None


@dataclasses.dataclass
class Dump:
    """A decoded dump. inputs/commands: Flight.run columns for ticks first_tick .. first_tick + n - 1."""
    params: dict
    config: dict
    blocks: list
    first_tick: int
    n: int
    inputs: dict
    commands: dict
    events: list                   # (tick, name, value)
    snapshots: list                # (next_tick, raw hf_flight_t bytes)
    end: Optional[dict]            # the END block's counts, if the dump has it
    stop: Optional[str]            # why decoding stopped early (None: complete)
    bytes_total: int
    bytes_good: int

    @property
    def seconds(self) -> float:
        return self.n * self.config["tick_us"] * 1e-6

    @property
    def bytes_per_tick(self) -> float:
        return self.bytes_good / max(self.n, 1)

    @property
    def data_blocks(self) -> list:
        return [b for b in self.blocks if b.type == T_DATA]


def _scan(raw: bytes):
    """Yield (Block or None, stop reason) in file order, stopping at the first bad block."""
    off, seq_prev = 0, None
    while off < len(raw):
        if len(raw) - off < 16:
            yield None, f"stopped at byte {off}: {len(raw) - off} trailing bytes, too short for a block (truncated dump)"
            return
        hdr = raw[off:off + 12]
        if hdr[:2] != MAGIC:
            yield None, f"stopped at byte {off}: no block header (bad magic {hdr[:2].hex()}): corrupted or not a recorder dump"
            return
        typ, ver = hdr[2], hdr[3]
        seq = int.from_bytes(hdr[4:8], "little")
        w2 = int.from_bytes(hdr[8:12], "little")
        n_ticks, plen = w2 & 0xFFFF, w2 >> 16
        if ver != VERSION or typ not in TYPE_NAMES:
            yield None, f"stopped at byte {off} (block seq {seq}): unknown block type {typ} / version {ver}"
            return
        end = off + 12 + plen
        if end + 4 > len(raw):
            yield None, (f"stopped at byte {off} (block seq {seq}, {TYPE_NAMES[typ]}): block needs {plen + 16} bytes, "
                         f"{len(raw) - off} left (truncated dump)")
            return
        payload = raw[off + 12:end]
        crc = int.from_bytes(raw[end:end + 4], "little")
        if zlib.crc32(payload + hdr) != crc:
            yield None, f"stopped at byte {off} (block seq {seq}, {TYPE_NAMES[typ]}): CRC mismatch (corrupted block)"
            return
        if seq_prev is not None and typ != T_END and seq <= seq_prev:
            yield None, f"stopped at byte {off}: block seq {seq} after seq {seq_prev} (blocks out of order)"
            return
        seq_prev = seq
        yield Block(off, typ, seq, n_ticks, payload), None
        off = end + 4
        if typ == T_END:
            if off != len(raw):
                yield None, f"stopped at byte {off}: {len(raw) - off} bytes after the END block"
            return


def _params_block(b: Block) -> tuple:
    from . import m4

    p = b.payload
    w = np.frombuffer(p[:40], dtype="<u4")
    cfg = {"version": int(w[0]), "digest": bool(w[1] & 1),
           "gyro_lsb_rads": float(_f32_of(w[2])), "acc_lsb_ms2": float(_f32_of(w[3])),
           "tof_lsb_m": float(_f32_of(w[4])), "tick_us": int(w[5]), "season": int(w[6] & 0xFFFF),
           "snapshot_every": int(w[6] >> 16), "sizeof_params": int(w[7] & 0xFFFF),
           "sizeof_flight": int(w[7] >> 16), "sizeof_input": int(w[8] & 0xFFFF),
           "sizeof_command": int(w[8] >> 16), "block_bytes": int(w[9] & 0xFFFF), "block_ticks": int(w[9] >> 16)}
    params = m4.params_from_bytes(p[40:40 + cfg["sizeof_params"]])
    return cfg, params


class _Decoder:
    """State and output columns of the tick decoder (recorder.c hf_recorder_log_tick, inverted)."""

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.lsb = np.float32([cfg["gyro_lsb_rads"]] * 3 + [cfg["acc_lsb_ms2"]] * 3)
        self.tof_lsb = np.float32(cfg["tof_lsb_m"])
        self.rows = {k: [] for k in ("t_us", "imu_new", "imu_t_us", "imu_count", "imu_raw", "imu_bits", "tof_new",
                                     "tof_t_us", "tof_count", "tof_bits", "tof_raw", "tof_reliability", "flow_new",
                                     "flow_t_us", "flow_dx", "flow_dy", "flow_squal", "fresh", "cmd")}
        self.events = []

    def block(self, b: Block) -> None:
        p = b.payload
        if len(p) < STATE_BYTES + 4:
            raise DumpError("data block shorter than its state header")
        w = np.frombuffer(p[:STATE_BYTES], dtype="<u4").astype(np.int64)
        b.first_tick = int(w[0])
        t_prev = int(w[1])
        imu_off, tof_off, flow_off = _i32(int(w[2])), _i32(int(w[3])), _i32(int(w[4]))
        last = [int(np.int16(np.uint16((int(w[5 + c // 2]) >> (16 * (c % 2))) & 0xFFFF))) for c in range(6)]
        tof_prev, rel_prev, squal_prev = int(w[8]) & 0xFFFF, (int(w[8]) >> 16) & 0xFF, (int(w[8]) >> 24) & 0xFF
        fresh_prev, pred_mask, season = int(w[9]) & 0xFF, (int(w[9]) >> 8) & 0xFF, (int(w[9]) >> 16) & 0xFFFF
        has_digest = bool(int(w[10]) & 1)
        b.digest = int.from_bytes(p[-4:], "little") if has_digest else None
        by = _Bytes(p[STATE_BYTES:-4])
        hist = [[0] * max(season, 1) for _ in range(6)]
        hpos, count = 0, 0
        cmd = {name: [0] * 4 for name, _e, _b in COMMAND_FIELDS}  # body as raw field bits
        cw = np.frombuffer(p[44:STATE_BYTES], dtype="<u4")  # field j is word j: the u8s in their byte
        for j, (name, el, nb) in enumerate(COMMAND_FIELDS):
            x = int(cw[j])
            cmd[name][el or 0] = (x >> 8) & 0xFF if name == "request" else x & 0xFF if nb == 8 else x
        R = self.rows
        tick_us = self.cfg["tick_us"]
        for i in range(b.n_ticks):
            tick = b.first_tick + i
            f0 = by.u(1)
            flags = (f0 & 0x1F) | ((by.u(1) & 0x0F) << 8 if f0 & F_EXT else 0)
            dt_code = f0 >> DT_SHIFT
            if dt_code == 0:  # never written: a zero byte where a tick should start
                raise DumpError("a tick that starts with a zero byte (the block claims more ticks than it holds)")
            dt = by.s8e() if dt_code == DT_ESC else dt_code - DT_BIAS
            fresh = 1 if flags & F_FRESH else 0
            fresh_prev = fresh
            t = (t_prev + dt + tick_us) & 0xFFFFFFFF
            t_prev = t
            R["t_us"].append(t)
            R["fresh"].append(fresh)
            if flags & F_IMU:
                if flags & F_IMU_OFF:
                    imu_off = _i32(imu_off + by.s8e())
                rawmask = by.u(1) if flags & F_IMU_RAW else 0
                warm = season > 0 and count >= season
                use = pred_mask if warm else 0
                xs, raws = [0] * 6, [0] * 6
                res = by.take(6)  # six residual bytes, then the raw floats and wide counts in channel order
                for c in range(6):
                    old = hist[c][hpos] if season > 0 else last[c]
                    pred = old if use & (1 << c) else last[c]
                    v = res[c]
                    if rawmask & (1 << c):
                        raws[c] = by.u(4)
                        x = pred
                    elif v == ESC8:
                        x = by.u(2)  # the count itself
                    else:
                        x = pred + (v - 256 if v & 0x80 else v)
                    x = ((x + 32768) & 0xFFFF) - 32768  # (int16_t)x
                    xs[c] = x
                    last[c] = x
                    hist[c][hpos] = x
                hpos = hpos + 1 if season > 0 and hpos + 1 < season else 0
                count += 1
                R["imu_new"].append(1)
                R["imu_t_us"].append((t + imu_off) & 0xFFFFFFFF)
                R["imu_count"].append(xs)
                R["imu_raw"].append(rawmask)
                R["imu_bits"].append(raws)
            else:
                R["imu_new"].append(0)
                R["imu_t_us"].append(0)
                R["imu_count"].append([0] * 6)
                R["imu_raw"].append(0)
                R["imu_bits"].append([0] * 6)
            if flags & F_TOF:
                tag = by.u(1)
                if tag & ~(TOF_COUNT | TOF_OFF | TOF_REL):
                    raise DumpError(f"invalid ToF tag {tag:#x}")
                if tag & TOF_OFF:
                    tof_off = _i32(tof_off + by.s8e())
                R["tof_t_us"].append((t + tof_off) & 0xFFFFFFFF)
                if tag & TOF_COUNT:
                    tof_prev = by.u(2)
                    R["tof_count"].append(tof_prev)
                    R["tof_raw"].append(0)
                    R["tof_bits"].append(0)
                else:
                    R["tof_count"].append(0)
                    R["tof_raw"].append(1)
                    R["tof_bits"].append(by.u(4))
                if tag & TOF_REL:
                    rel_prev = by.u(1)
                R["tof_new"].append(1)
                R["tof_reliability"].append(rel_prev)
            else:
                for key in ("tof_t_us", "tof_count", "tof_raw", "tof_bits", "tof_new", "tof_reliability"):
                    R[key].append(0)
            if flags & F_FLOW:
                tag = by.u(1)
                if tag & ~(FLOW_OFF | FLOW_SQUAL):
                    raise DumpError(f"invalid flow tag {tag:#x}")
                if tag & FLOW_OFF:
                    flow_off = _i32(flow_off + by.s8e())
                R["flow_t_us"].append((t + flow_off) & 0xFFFFFFFF)
                R["flow_dx"].append(by.s8e())
                R["flow_dy"].append(by.s8e())
                if tag & FLOW_SQUAL:
                    squal_prev = by.u(1)
                R["flow_squal"].append(squal_prev)
                R["flow_new"].append(1)
            else:
                for key in ("flow_t_us", "flow_dx", "flow_dy", "flow_squal", "flow_new"):
                    R[key].append(0)
            if flags & F_CMD:
                mask = by.u(3)
                if mask >> len(COMMAND_FIELDS):
                    raise DumpError(f"invalid command field mask {mask:#x}")
                for j, (name, el, nb) in enumerate(COMMAND_FIELDS):
                    if mask & (1 << j):
                        cmd[name][el or 0] = by.u(nb // 8)
            R["cmd"].append({name: list(v) for name, v in cmd.items()})
            if flags & F_EVENT:
                for _ in range(by.u(1) + 1):
                    code, value = by.u(1), by.u(4)
                    self.events.append((tick, EVENTS.get(code, f"code{code}"), value))
        if len(by.d) - by.pos > 3 or any(by.d[by.pos:]):
            raise DumpError(f"{len(by.d) - by.pos} bytes after the block's last tick are not its zero padding")

    def columns(self) -> tuple:
        from . import m4

        R = self.rows
        n = len(R["t_us"])
        cnt = np.asarray(R["imu_count"], dtype=np.int64).reshape(n, 6)
        vals = (cnt.astype(np.float32) * self.lsb).astype(np.float32)  # the driver's (float)count * lsb
        raw = np.asarray(R["imu_raw"], dtype=np.int64)
        rawbits = np.asarray(R["imu_bits"], dtype=np.uint32).reshape(n, 6)
        for c in range(6):
            sel = (raw >> c) & 1 == 1
            vals[sel, c] = rawbits[sel, c].view(np.float32)
        imu_new = np.asarray(R["imu_new"], dtype=np.uint8)
        vals[imu_new == 0] = 0.0
        tof = (np.asarray(R["tof_count"], dtype=np.int64).astype(np.float32) * self.tof_lsb).astype(np.float32)
        traw = np.asarray(R["tof_raw"], dtype=bool)
        tof[traw] = np.asarray(R["tof_bits"], dtype=np.uint32)[traw].view(np.float32)
        tof[np.asarray(R["tof_new"]) == 0] = 0.0
        inputs = {
            "t_us": np.asarray(R["t_us"], dtype=np.uint32), "imu_new": imu_new,
            "imu_t_us": np.asarray(R["imu_t_us"], dtype=np.uint32), "gyro_rads": vals[:, :3].copy(),
            "acc_ms2": vals[:, 3:].copy(), "tof_new": np.asarray(R["tof_new"], dtype=np.uint8),
            "tof_t_us": np.asarray(R["tof_t_us"], dtype=np.uint32), "tof_distance_m": tof,
            "tof_reliability": np.asarray(R["tof_reliability"], dtype=np.uint8),
            "flow_new": np.asarray(R["flow_new"], dtype=np.uint8),
            "flow_t_us": np.asarray(R["flow_t_us"], dtype=np.uint32),
            "flow_dx": np.asarray(R["flow_dx"], dtype=np.int16), "flow_dy": np.asarray(R["flow_dy"], dtype=np.int16),
            "flow_squal": np.asarray(R["flow_squal"], dtype=np.uint8)}
        commands = {"fresh": np.asarray(R["fresh"], dtype=np.uint8)}
        for name, _t, count in m4.COMMAND_FIELDS:
            if name == "fresh":
                continue
            bits = np.asarray([[row[name][i] for i in range(count)] for row in R["cmd"]], dtype=np.uint32).reshape(n, count)
            if name in ("request", "traj_kind"):
                arr = bits.astype(np.uint8)
            else:
                arr = bits.view(np.float32)
            commands[name] = arr[:, 0].copy() if count == 1 else arr.copy()
        return inputs, commands


def decode(source) -> Dump:
    """Decode a dump (path or bytes) up to its last good block."""
    raw = Path(source).read_bytes() if not isinstance(source, (bytes, bytearray)) else bytes(source)
    blocks, stop, cfg, params, end = [], None, None, None, None
    dec = None
    snapshots = []
    good = 0
    expect_tick = None
    for b, why in _scan(raw):
        if b is None:
            stop = why
            break
        if not blocks and b.type != T_PARAMS:
            stop = f"stopped at byte {b.offset}: the dump must start with a PARAMS block, found {TYPE_NAMES[b.type]}"
            break
        if b.type == T_PARAMS:
            if blocks:
                stop = f"stopped at byte {b.offset}: a second PARAMS block"
                break
            cfg, params = _params_block(b)
            dec = _Decoder(cfg)
        elif b.type == T_DATA:
            first = int.from_bytes(b.payload[:4], "little")
            if expect_tick is not None and first != expect_tick:
                stop = (f"stopped at byte {b.offset} (block seq {b.seq}): starts at tick {first}, expected "
                        f"{expect_tick} (a gap in the recording)")
                break
            n_before, ev_before = len(dec.rows["t_us"]), len(dec.events)
            try:
                dec.block(b)
            except DumpError as e:
                stop = f"stopped at byte {b.offset} (block seq {b.seq}): {e}"
                for v in dec.rows.values():  # drop the block's partly decoded ticks
                    del v[n_before:]
                del dec.events[ev_before:]
                break
            expect_tick = first + b.n_ticks
        elif b.type == T_SNAPSHOT:
            nxt = int.from_bytes(b.payload[:4], "little")
            size = int.from_bytes(b.payload[4:8], "little")
            snapshots.append((nxt, b.payload[12:12 + size]))
        elif b.type == T_END:
            w = np.frombuffer(b.payload[:20], dtype="<u4")
            end = dict(zip(["blocks", "ticks_in_dump", "ticks_logged", "evicted_blocks", "dropped_events"], map(int, w)))
        blocks.append(b)
        good = b.offset + 16 + len(b.payload)
    if cfg is None:
        raise DumpError(stop or "empty dump")
    if stop is None and end is None:
        stop = f"stopped at byte {len(raw)}: no END block (the dump may be truncated after its last block)"
    inputs, commands = dec.columns()
    data = [b for b in blocks if b.type == T_DATA]
    first_tick = data[0].first_tick if data else 0
    return Dump(params, cfg, blocks, first_tick, len(inputs["t_us"]), inputs, commands, dec.events, snapshots, end,
                stop, len(raw), good)


# --- replay ---------------------------------------------------------------------------------------

RECORD = ["att.q", "att.bias_int_rads", "att.rate_rads", "euler_rad", "alt.z_m", "alt.zdot_ms", "lat.v_ms",
          "lat.pos_m", "thrust_cmd_n", "pos_ctl.thrust_n", "cmd.sp.pos_m", "cmd.mode", "fault", "att_ctl.torque_nm",
          "alloc.lift_n", "tof_meas.z_m", "tof_meas.status", "flow_meas.v_body_ms", "flow_meas.status"]


@dataclasses.dataclass
class Replay:
    dump: Dump
    start_tick: int           # first tick re-run (0, or a snapshot's next tick)
    from_snapshot: bool
    result: dict              # Flight.run output for ticks start_tick .. (outputs + recorded state)
    digest_checked: int = 0   # blocks whose digest was compared
    digest_failed: list = dataclasses.field(default_factory=list)   # (seq, first_tick)
    truth_diffs: Optional[list] = None


def replay(dump: Dump, record=RECORD, state: bool = False) -> Replay:
    """Re-run the flight software (host float32 build) on the decoded ticks: from the parameters
    when the dump starts at tick 0, else from the first snapshot inside it."""
    from . import firmware

    flight = firmware.Flight(dump.params)
    start, snap = dump.first_tick, False
    if dump.first_tick != 0:
        usable = [(t, s) for t, s in dump.snapshots if dump.first_tick <= t < dump.first_tick + dump.n]
        if not usable:
            raise DumpError(f"the ring wrapped (the dump starts at tick {dump.first_tick}) and no snapshot lies "
                            f"inside it: the raw samples decode, the estimates cannot be recomputed")
        start, raw = usable[0]
        flight._flight.load_state(raw)
        snap = True
    k = start - dump.first_tick
    rec = list(record)
    if state:
        rec = [name for name, _t, _c in firmware.fields("state")]
    for name, _el in DIGEST_STATE:
        if name not in rec:
            rec.append(name)
    ins = {key: v[k:] for key, v in dump.inputs.items()}
    cmds = {key: v[k:] for key, v in dump.commands.items()}
    result = flight.run(ins, cmds, record=rec) if len(ins["t_us"]) else {}
    return Replay(dump, start, snap, result)


def _digest_words(result: dict) -> np.ndarray:
    """(N, 24) uint32: the words digest_tick() folds per tick."""
    n = len(result["mode"])
    cols = [np.asarray(result["amplitude_v"], dtype=np.float32).view(np.uint32),
            np.asarray(result["phase_rad"], dtype=np.float32).view(np.uint32).reshape(n, 1),
            np.asarray(result["lift_n"], dtype=np.float32).view(np.uint32),
            (np.asarray(result["mode"]).astype(np.uint32) | (np.asarray(result["fault"]).astype(np.uint32) << 8) |
             (np.asarray(result["drive_enabled"]).astype(np.uint32) << 16)).reshape(n, 1)]
    for name, el in DIGEST_STATE:
        a = np.asarray(result[name], dtype=np.float32)
        a = a[:, el] if el is not None else a
        cols.append(a.view(np.uint32).reshape(n, 1))
    return np.concatenate(cols, axis=1).astype(np.uint64)


def block_digest(words: np.ndarray) -> int:
    """h = h * 16777619 + w over the block's words (mod 2^32), from the seed: vectorised."""
    w = words.reshape(-1).astype(np.uint64)
    L = len(w)
    powers = np.ones(L + 1, dtype=np.uint64)
    m = np.uint64(DIGEST_MUL)
    for i in range(1, L + 1):
        powers[i] = (powers[i - 1] * m) & np.uint64(0xFFFFFFFF)
    acc = (np.uint64(DIGEST_SEED) * powers[L]) & np.uint64(0xFFFFFFFF)
    s = np.sum((w * powers[L - 1::-1][:L]) & np.uint64(0xFFFFFFFF), dtype=np.uint64)
    return int((acc + s) & np.uint64(0xFFFFFFFF))


def verify_digests(rp: Replay) -> Replay:
    if not rp.result:
        return rp
    words = _digest_words(rp.result)
    for b in rp.dump.data_blocks:
        if b.digest is None or b.first_tick < rp.start_tick:
            continue
        a = b.first_tick - rp.start_tick
        rp.digest_checked += 1
        if block_digest(words[a:a + b.n_ticks]) != b.digest:
            rp.digest_failed.append((b.seq, b.first_tick))
    return rp


def verify_truth(rp: Replay, truth_path) -> Replay:
    """Every output (and, with a state dump, every state field) on every re-run tick against the M4
    harness's per-tick file (HFO1). The replay must have recorded the whole state (replay(state=True))."""
    from . import m4

    truth = m4.read_output(truth_path)
    n = len(rp.result.get("mode", []))
    a, b = rp.start_tick, rp.start_tick + n
    if truth.n < b:
        raise DumpError(f"{truth_path}: has {truth.n} ticks, the replay reaches tick {b}")
    cut = dataclasses.replace(truth, n=n, outputs={k: v[a:b] for k, v in truth.outputs.items()},
                              state_raw=None if truth.state_raw is None else truth.state_raw[a:b])
    rp.truth_diffs = m4.compare(cut, rp.result)
    return rp


# --- exports --------------------------------------------------------------------------------------


def table(rp: Replay) -> dict:
    """One row per re-run tick: time, inputs, command, outputs and the main estimates (flat columns)."""
    d, res = rp.dump, rp.result
    k = rp.start_tick - d.first_tick
    t_us = d.inputs["t_us"][k:].astype(np.int64)
    out = {"tick": np.arange(rp.start_tick, rp.start_tick + len(t_us)),
           "t_s": (((t_us - t_us[0]) % (1 << 32)) * 1e-6) if len(t_us) else t_us.astype(float)}

    def add(prefix, name, arr):
        arr = np.asarray(arr)
        if arr.ndim == 1:
            out[prefix + name] = arr
        else:
            for i in range(arr.shape[1]):
                out[f"{prefix}{name}[{i}]"] = arr[:, i]

    for name, v in d.inputs.items():
        add("in.", name, v[k:])
    for name, v in d.commands.items():
        add("cmd.", name, v[k:])
    from . import firmware

    outputs = {name for name, _t, _c in firmware.fields("output")}
    for name, v in res.items():
        add("out." if name in outputs else "", name, v)
    return out


def export_csv(rp: Replay, path) -> None:
    t = table(rp)
    cols = list(t)
    data = np.column_stack([np.asarray(t[c], dtype=np.float64) for c in cols])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")


def export_parquet(rp: Replay, path) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RuntimeError("Parquet export needs pyarrow (pip install pyarrow)") from None
    t = table(rp)
    pq.write_table(pa.table({c: np.asarray(v) for c, v in t.items()}), str(path))


def _mat_name(c: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in c).strip("_")[:63]


def export_mat(rp: Replay, path) -> None:
    """MATLAB .mat: one variable per column (dots and brackets become underscores)."""
    t = {_mat_name(c): np.asarray(v, dtype=np.float64).reshape(-1, 1) for c, v in table(rp).items()}
    try:
        from scipy.io import savemat
    except ImportError:
        _savemat_v4(path, t)
        return
    savemat(str(path), t, do_compression=True)


def _savemat_v4(path, variables: dict) -> None:
    """Level-4 MAT file (double, column-major), which every MATLAB reads."""
    with open(path, "wb") as f:
        for name, a in variables.items():
            a = np.asarray(a, dtype="<f8")
            rows, cols = a.shape
            nm = name.encode() + b"\0"
            f.write(np.asarray([0, rows, cols, 0, len(nm)], dtype="<i4").tobytes())
            f.write(nm)
            f.write(a.T.tobytes())


def plot(rp: Replay, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = table(rp)
    ts = t["t_s"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(ts, 100 * t["alt.z_m"], label="z estimate")
    ax[0].plot(ts, 100 * t["cmd.sp.pos_m[2]"], "--", label="z setpoint")
    ax[0].set_ylabel("height (cm)")
    for i, lab in enumerate(("roll", "pitch", "yaw")):
        ax[1].plot(ts, np.degrees(t[f"euler_rad[{i}]"]), label=lab)
    ax[1].set_ylabel("attitude (deg)")
    for i, lab in enumerate("xy"):
        ax[2].plot(ts, 100 * t[f"lat.pos_m[{i}]"], label=f"{lab} estimate")
    ax[2].set_ylabel("position (cm)")
    for i in range(4):
        ax[3].plot(ts, t[f"out.amplitude_v[{i}]"], lw=0.8, label=f"module {i}")
    ax[3].set_ylabel("drive amplitude (V)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        a.legend(loc="upper right", fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle(f"replay: {rp.dump.n} ticks, {rp.dump.seconds:.1f} s, {rp.dump.bytes_per_tick:.2f} bytes/tick")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- command line ---------------------------------------------------------------------------------


# --- recording a simulated flight (hoverfly fly NAME --record FILE) ---------------------------------

REC_BYTES = 200 * 1024  # the CY8C6245's recorder buffer (firmware/ports/cortex-m4/port_min.c)


def recorder_config_for(plant_params, tick_hz: float) -> dict:
    """The recorder configuration of a simulated robot: its IMU's LSBs as the driver's scales
    (imu_lsb_*; 0 in the plant: the recorder's defaults), the ToF's whole millimetres, its tick."""
    cfg = {"tof_lsb_m": 0.001, "tick_us": int(round(1e6 / float(tick_hz)))}
    if float(plant_params.get("imu_lsb_gyro_rads", 0.0)) > 0.0:
        cfg["gyro_lsb_rads"] = float(plant_params["imu_lsb_gyro_rads"])
    if float(plant_params.get("imu_lsb_acc_ms2", 0.0)) > 0.0:
        cfg["acc_lsb_ms2"] = float(plant_params["imu_lsb_acc_ms2"])
    return cfg


def driver_grid(inputs: np.ndarray, cfg: dict) -> np.ndarray:
    """The input matrix with every IMU and ToF sample as a board's driver makes it from the
    sensor's count, (float)count * lsb in float32, the count being the sample / lsb rounded. (The
    simulator quantises in double, (float)(count * lsb): a third of its gyro samples differ from
    the driver's float in the last bit, and the recorder stores those samples raw.)"""
    from . import firmware

    cols = firmware.input_columns()
    out = np.array(inputs, dtype=np.float64, copy=True)
    d = firmware.recorder_config_default()
    d.update(cfg)
    for name, lsb in (("gyro_rads[{}]", d["gyro_lsb_rads"]), ("acc_ms2[{}]", d["acc_lsb_ms2"]),
                      ("tof_distance_m", d["tof_lsb_m"])):
        for i in range(3 if "{}" in name else 1):
            j = cols.index(name.format(i))
            n = np.rint(out[:, j] / lsb)
            ok = np.isfinite(n) & (np.abs(n) < 32767.0) if "{}" in name else np.isfinite(n) & (n >= 0) & (n < 65534)
            out[ok, j] = (n[ok].astype(np.float32) * np.float32(lsb)).astype(np.float64)
    return out


def record_flight(flight, path, *, bytes: int = REC_BYTES, config=None, driver_floats: bool = False) -> dict:
    """The flight recorder's dump of a simulated flight, written to path atomically (a temporary
    file beside it, then renamed). The C flight software and its recorder run, as on the board,
    on the flight's sensor stream (flight.sensors: every hf_input_t field of every tick) and
    command matrix (flight.commands) with the flight's parameters: for an onboard flight the
    flight software computes exactly what flew (replay --verify then checks that). config:
    recorder settings over recorder_config_for(flight). driver_floats: the IMU/ToF samples as a
    board's driver makes them (driver_grid) instead of the simulator's floats. Returns a summary:
    ticks, dump bytes, bytes_per_tick and seconds_in_200kb (without the PARAMS block)."""
    import os
    import tempfile

    from . import firmware

    params = flight.meta.get("flight_params")
    commands = getattr(flight, "commands", None)
    if params is None or commands is None:
        raise ValueError("record: the flight has no flight-software parameters or commands (fly it with "
                         "computer 'onboard' or 'offboard' through hoverfly.sim.Simulator.run)")
    cfg = recorder_config_for(flight.plant_params, flight.tick_hz)
    cfg.update(config or {})
    inputs = flight.raw["input"]
    if driver_floats:
        inputs = driver_grid(inputs, cfg)
    path = Path(path)
    if not path.parent.resolve().is_dir():
        raise FileNotFoundError(f"record: {path}: no directory {path.parent}")
    dump = firmware.record_stream(params, inputs, commands, bytes, cfg)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=str(path.parent.resolve()))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(dump)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    d = decode(dump)
    pb = d.blocks[0].offset + 16 + len(d.blocks[0].payload)
    n_in = len(inputs)
    bpt = (len(dump) - pb) / max(d.n, 1)
    seconds = (REC_BYTES - pb) / bpt * 1e-6 * cfg["tick_us"]
    return {"file": str(path), "ticks": d.n, "ticks_flown": n_in, "bytes": len(dump), "params_block_bytes": pb,
            "bytes_per_tick": round(bpt, 3), "seconds_in_200kb": round(seconds, 1),
            "complete": d.stop is None and d.n == n_in, "config": cfg, "driver_floats": bool(driver_floats)}


def summary(d: Dump) -> dict:
    return {"ticks": d.n, "first_tick": d.first_tick, "seconds": round(d.seconds, 3),
            "bytes": d.bytes_total, "bytes_decoded": d.bytes_good, "bytes_per_tick": round(d.bytes_per_tick, 3),
            "blocks": {TYPE_NAMES[t]: sum(1 for b in d.blocks if b.type == t) for t in TYPE_NAMES},
            "snapshots": [t for t, _ in d.snapshots], "events": [list(e) for e in d.events], "end": d.end,
            "complete": d.stop is None, "stop": d.stop}


def run_cli(path, *, verify: bool = False, truth=None, csv=None, parquet=None, mat=None, plot_path=None,
            as_json: bool = False, out=sys.stdout, err=sys.stderr) -> int:
    d = decode(path)
    info = summary(d)
    if d.stop:
        print(f"hoverfly replay: {d.stop}; decoded ticks {d.first_tick}..{d.first_tick + d.n - 1} "
              f"({len(d.data_blocks)} data blocks)", file=err)
    need_run = verify or truth or csv or parquet or mat or plot_path
    status = 0
    if need_run:
        rp = replay(d, state=bool(truth))
        info["replayed_from_tick"] = rp.start_tick
        info["from_snapshot"] = rp.from_snapshot
        if verify or truth:
            verify_digests(rp)
            info["digest_blocks_checked"] = rp.digest_checked
            info["digest_blocks_failed"] = [list(x) for x in rp.digest_failed]
            if truth:
                verify_truth(rp, truth)
                info["truth_fields_differing"] = [[f, t, str(a), str(b), n] for f, t, a, b, n in rp.truth_diffs]
            identical = not rp.digest_failed and not rp.truth_diffs and (rp.digest_checked > 0 or truth)
            info["bit_identical"] = bool(identical)
            if not identical:
                status = 1
            elif d.stop:
                status = 2
        if csv:
            export_csv(rp, csv)
        if parquet:
            export_parquet(rp, parquet)
        if mat:
            export_mat(rp, mat)
        if plot_path:
            plot(rp, plot_path)
    if as_json:
        json.dump(info, out, indent=2)
        out.write("\n")
    else:
        print(f"{path}: {d.n} ticks ({d.seconds:.2f} s) from tick {d.first_tick}, {d.bytes_good} bytes, "
              f"{d.bytes_per_tick:.2f} bytes/tick, {len(d.data_blocks)} data blocks, {len(d.snapshots)} snapshots, "
              f"{len(d.events)} events{'' if d.stop is None else ' (incomplete)'}", file=out)
        if "bit_identical" in info:
            what = f"{info['digest_blocks_checked']} block digests"
            if truth:
                what += " and every output/state field on every tick"
            verdict = "bit-identical" if info["bit_identical"] else "DIFFERENT"
            print(f"verify: {what}: {verdict}", file=out)
            for seq, t in info.get("digest_blocks_failed", [])[:5]:
                print(f"  digest mismatch: block seq {seq} (ticks from {t})", file=out)
            for row in info.get("truth_fields_differing", [])[:10]:
                print(f"  {row[0]}: first differs at tick {row[1]} (m4 {row[2]}, host {row[3]}), {row[4]} ticks", file=out)
    return status


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="hoverfly replay", description=__doc__.split("\n")[0])
    add_arguments(ap)
    a = ap.parse_args(argv)
    return from_args(a)


def add_arguments(ap) -> None:
    ap.add_argument("file", help="recorder dump (hf_recorder_dump output)")
    ap.add_argument("--verify", action="store_true", help="re-run and check the digests (exit 0 only if identical)")
    ap.add_argument("--truth", help="M4 harness output (m4_out.bin): also compare every output/state field")
    ap.add_argument("--csv")
    ap.add_argument("--parquet")
    ap.add_argument("--mat")
    ap.add_argument("--plot", help="PNG of height, attitude, position and drive")
    ap.add_argument("--json", action="store_true")


def from_args(a) -> int:
    return run_cli(a.file, verify=a.verify, truth=a.truth, csv=a.csv, parquet=a.parquet, mat=a.mat,
                   plot_path=a.plot, as_json=a.json)


if __name__ == "__main__":
    sys.exit(main())
