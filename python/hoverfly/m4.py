"""hoverfly.m4 — the flight software cross-built for a Cortex-M4F and run on QEMU's mps2-an386.

Build (firmware/ports/cortex-m4/Makefile), write the input/command stream the bare-metal harness
reads (HFS1), run QEMU, read back every tick's outputs, instruction stamps and (optionally) the
whole hf_flight_t (HFO1), and compare all of it bit for bit with the host float32 build (the
binding, hoverfly.firmware.Flight.run) on the same stream.

    from hoverfly import m4
    m4.build()
    s = m4.plant_stream("/tmp/s.bin", seconds=14)        # closed loop on firmware/tests/plant.h
    run = m4.run("/tmp/work", s, image="hf_m4.elf")       # QEMU -icount shift=6
    diffs = m4.compare(run, m4.host_run(s))               # [] when bit-identical

Instruction counting: QEMU's -icount shift=S advances virtual time by 2^S ns per executed
instruction; SysTick on the processor clock (25 MHz on mps2) then counts 2^S / 40 per instruction
(shift 0: one count per 40 instructions; shift 6: 1.6 counts per instruction, so every instruction
is resolved). The harness times loops of known length at start-up; counts_per_instruction() checks
the ratio instead of assuming it.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PORT_DIR = ROOT / "firmware" / "ports" / "cortex-m4"
BUILD_DIR = ROOT / "build" / "m4"

QEMU = "qemu-system-arm"
CROSS = "arm-none-eabi-"
DEFAULT_SHIFT = 6
APT_PACKAGES = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"

FLAG_STATE, FLAG_RECORDER, FLAG_DIGEST = 1, 2, 4
HDR_BYTES = 64
RECORD_BYTES = 157
STAGES = ["attitude", "altitude", "lateral", "commander", "position", "attitude_control", "allocation",
          "output", "port", "recorder"]  # port.h hf_stage_t 0..9; "port" = HF_STAGE_STEP_END .. RECORDER
N_STAGE_STAMPS = 11  # HF_STAGE_COUNT
COST_WORDS = 3 + N_STAGE_STAMPS

# The stream record's field order (firmware/ports/cortex-m4/stream_format.h decode_record): must be
# the binding's field tables in declaration order. If a field is added to hf_input_t/hf_command_t,
# both this list and decode_record/encode_record need it (checked by check_stream_format()).
INPUT_FIELDS = [("t_us", "u32", 1), ("imu_new", "bool", 1), ("imu_t_us", "u32", 1), ("gyro_rads", "f32", 3),
                ("acc_ms2", "f32", 3), ("tof_new", "bool", 1), ("tof_t_us", "u32", 1),
                ("tof_distance_m", "f32", 1), ("tof_reliability", "u8", 1), ("flow_new", "bool", 1),
                ("flow_t_us", "u32", 1), ("flow_dx", "i16", 1), ("flow_dy", "i16", 1), ("flow_squal", "u8", 1),
                ("ext_new", "bool", 1), ("ext_t_us", "u32", 1), ("ext_pos_m", "f32", 3), ("ext_quat", "f32", 4)]
COMMAND_FIELDS = [("fresh", "bool", 1), ("request", "u8", 1), ("target_m", "f32", 3), ("target_yaw_rad", "f32", 1),
                  ("traj_kind", "u8", 1), ("traj_a_m", "f32", 3), ("traj_b_m", "f32", 3),
                  ("traj_period_s", "f32", 1), ("traj_transition_s", "f32", 1), ("traj_yaw_per_rev", "f32", 1),
                  ("rate", "f32", 4)]
_NP = {"f32": "<f4", "u32": "<u4", "i32": "<i4", "u16": "<u2", "i16": "<i2", "u8": "u1", "bool": "u1"}
_TYPE_CODE = {0: "f32", 1: "u32", 2: "i32", 3: "u16", 4: "i16", 5: "u8", 6: "bool"}


class ToolchainMissing(RuntimeError):
    pass


def toolchain_missing() -> Optional[str]:
    """None when arm-none-eabi-gcc, newlib and qemu-system-arm are installed, else what is missing."""
    missing = [t for t in (CROSS + "gcc", QEMU) if shutil.which(t) is None]
    if not missing and not Path("/usr/lib/arm-none-eabi/lib/rdimon.specs").exists():
        if not any(Path(p).exists() for p in ("/usr/lib/arm-none-eabi/newlib", "/usr/lib/arm-none-eabi/lib")):
            missing.append("libnewlib-arm-none-eabi")
    if not missing:
        return None
    return f"{', '.join(missing)} not found (apt-get install {APT_PACKAGES})"


def _require_toolchain() -> None:
    msg = toolchain_missing()
    if msg:
        raise ToolchainMissing(msg)
    if not PORT_DIR.is_dir():
        raise ToolchainMissing(f"{PORT_DIR} not found: the M4 port needs the source tree")


def build(build_dir: Path | str = BUILD_DIR, jobs: Optional[int] = None) -> Path:
    """Build every M4 image and the host stream tool (make -C firmware/ports/cortex-m4)."""
    _require_toolchain()
    build_dir = Path(build_dir).resolve()  # make runs in PORT_DIR: a relative path would land there
    cmd = ["make", "-s", "-C", str(PORT_DIR), f"BUILD={build_dir}", f"-j{jobs or os.cpu_count() or 2}", "all"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"M4 build failed:\n{r.stdout}\n{r.stderr}")
    return build_dir


def build_host_tools(build_dir: Path | str = BUILD_DIR, jobs: Optional[int] = None) -> Path:
    """Only the host tools (plant_stream, hf_layout_host): a C compiler, no ARM toolchain."""
    build_dir = Path(build_dir).resolve()  # as in build()
    if shutil.which("make") is None or shutil.which(os.environ.get("HOSTCC", "cc")) is None:
        raise ToolchainMissing("make and a host C compiler (cc) are needed")
    targets = [str(build_dir / "plant_stream"), str(build_dir / "hf_layout_host")]
    r = subprocess.run(["make", "-s", "-C", str(PORT_DIR), f"BUILD={build_dir}", f"-j{jobs or os.cpu_count() or 2}",
                        *targets], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"host tool build failed:\n{r.stdout}\n{r.stderr}")
    return build_dir


def host_record(stream: "Stream", dump_path, build_dir: Path | str = BUILD_DIR) -> Path:
    """Run the host flight software and recorder open loop on a stream; write the recorder dump."""
    tool = Path(build_dir) / "plant_stream"
    if not tool.exists():
        build_host_tools(build_dir)
    r = subprocess.run([str(tool), "--from", str(stream.path), "--record", str(dump_path)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise RuntimeError(f"plant_stream --from failed: {r.stderr.strip()}")
    return Path(dump_path)


# --- the field tables ----------------------------------------------------------------------------


def check_stream_format() -> None:
    """The stream record order must be the binding's field tables (raises if a field was added)."""
    from . import firmware

    for struct, expected in (("input", INPUT_FIELDS), ("command", COMMAND_FIELDS)):
        got = [tuple(f) for f in firmware.fields(struct)]
        if got != expected:
            raise RuntimeError(
                f"hf_{struct}_t changed ({got} != {expected}): update stream_format.h "
                f"(decode_record/encode_record) and hoverfly.m4.{struct.upper()}_FIELDS")


def _dtype(fields) -> np.dtype:
    return np.dtype([(n, _NP[t]) if c == 1 else (n, _NP[t], (c,)) for n, t, c in fields])


RECORD_DTYPE = np.dtype([("in", _dtype(INPUT_FIELDS)), ("cmd", _dtype(COMMAND_FIELDS))])
assert RECORD_DTYPE.itemsize == RECORD_BYTES


@dataclasses.dataclass
class RecorderConfig:
    """hf_recorder_config_t (recorder.h); defaults = hf_recorder_config_default."""
    gyro_lsb_rads: float = float(np.float32(2000.0 / 32768.0) * (np.float32(np.pi) / np.float32(180.0)))
    acc_lsb_ms2: float = float(np.float32(16.0 / 32768.0) * np.float32(9.80665))
    tof_lsb_m: float = float(np.float32(0.001))
    tick_us: int = 2083
    ring_bytes: int = 0            # 0: the whole 200 KB buffer
    block_bytes: int = 2048
    block_ticks: int = 1024
    season: int = 16
    snapshot_every: int = 16
    snapshot_chunk: int = 64


@dataclasses.dataclass
class Stream:
    """A recorded input/command stream (what the harness replays) and where it is on disk."""
    path: Path
    n: int
    flags: int
    params: dict
    inputs: dict
    commands: dict
    recorder: RecorderConfig


def params_bytes(params: Mapping) -> bytes:
    """hf_flight_params_t as its raw bytes: every field float32, in table order, no padding."""
    from . import firmware

    vals = []
    for name, _t, count in firmware.fields("params"):
        v = params[name]
        vals.extend([v] if count == 1 else list(np.asarray(v, dtype=np.float64).reshape(-1)))
    return np.asarray(vals, dtype="<f4").tobytes()


def params_from_bytes(raw: bytes) -> dict:
    from . import firmware

    f = np.frombuffer(raw, dtype="<f4").astype(np.float64)
    out, i = {}, 0
    for name, _t, count in firmware.fields("params"):
        out[name] = float(f[i]) if count == 1 else f[i:i + count].tolist()
        i += count
    if i != len(f):
        raise ValueError(f"params blob has {len(f)} floats, the table {i}")
    return out


def _columns(data: Mapping, fields, n: int) -> np.ndarray:
    rec = np.zeros(n, dtype=_dtype(fields))
    for key, value in (data or {}).items():
        name, _, idx = key.partition("[")
        if name not in rec.dtype.names:
            raise KeyError(f"unknown field {key!r}")
        arr = np.asarray(value)
        if idx:
            rec[name][:, int(idx[:-1])] = arr
        else:
            rec[name] = arr
    return rec


def write_stream(path, inputs: Mapping, commands: Optional[Mapping], params: Mapping, *,
                 flags: int = FLAG_RECORDER | FLAG_DIGEST, recorder: Optional[RecorderConfig] = None) -> Stream:
    """Write an HFS1 stream from Flight.run-style columns ({field: (N,) or (N, k) array})."""
    rc = recorder or RecorderConfig()
    n = len(np.asarray(inputs["t_us"]))
    rec = np.zeros(n, dtype=RECORD_DTYPE)
    rec["in"] = _columns(inputs, INPUT_FIELDS, n)
    rec["cmd"] = _columns(commands or {}, COMMAND_FIELDS, n)
    hdr = bytearray(HDR_BYTES)
    hdr[0:4] = b"HFS1"
    np.frombuffer(hdr, dtype="<u4")[1:6] = [1, n, flags, len(params_bytes(params)), RECORD_BYTES]
    hdr[24:36] = np.asarray([rc.gyro_lsb_rads, rc.acc_lsb_ms2, rc.tof_lsb_m], dtype="<f4").tobytes()
    hdr[36:44] = np.asarray([rc.tick_us, rc.ring_bytes], dtype="<u4").tobytes()
    hdr[44:54] = np.asarray([rc.block_bytes, rc.block_ticks, rc.season, rc.snapshot_every, rc.snapshot_chunk],
                            dtype="<u2").tobytes()
    path = Path(path)
    with open(path, "wb") as f:
        f.write(bytes(hdr))
        f.write(params_bytes(params))
        f.write(rec.tobytes())
    return read_stream(path)


def read_stream(path) -> Stream:
    """Read an HFS1 stream (written by write_stream or by the plant_stream tool)."""
    path = Path(path)
    raw = path.read_bytes()
    if raw[:4] != b"HFS1":
        raise ValueError(f"{path}: not an HFS1 stream")
    h = np.frombuffer(raw[:HDR_BYTES], dtype="<u4")
    if h[1] != 1 or h[5] != RECORD_BYTES:
        raise ValueError(f"{path}: unsupported stream version/record size")
    n, flags, pbytes = int(h[2]), int(h[3]), int(h[4])
    f32 = np.frombuffer(raw[24:36], dtype="<f4")
    u16 = np.frombuffer(raw[44:54], dtype="<u2")
    rc = RecorderConfig(float(f32[0]), float(f32[1]), float(f32[2]), int(h[9]), int(h[10]), *map(int, u16))
    params = params_from_bytes(raw[HDR_BYTES:HDR_BYTES + pbytes])
    rec = np.frombuffer(raw, dtype=RECORD_DTYPE, count=n, offset=HDR_BYTES + pbytes)
    inputs = {name: rec["in"][name].copy() for name in rec["in"].dtype.names}
    commands = {name: rec["cmd"][name].copy() for name in rec["cmd"].dtype.names}
    return Stream(path, n, flags, params, inputs, commands, rc)


def plant_stream(path, *, seconds: float = 14.0, stack: str = "hoverfly", noise: float = 1.0,
                 vibration: float = 1.0, mismatch: float = 0.05, seed: int = 1, link_hz: float = 50.0,
                 flags: int = FLAG_RECORDER | FLAG_DIGEST, ring_bytes: int = 0,
                 snapshot_every: Optional[int] = None, record: Optional[Path] = None,
                 build_dir: Path | str = BUILD_DIR) -> Stream:
    """A closed-loop flight on the small C test plant written as a stream (host/plant_stream.c:
    take-off, hover, a 5 cm move, landing; IMU counts with flapping vibration, whole-mm ToF)."""
    tool = Path(build_dir) / "plant_stream"
    if not tool.exists():
        build_host_tools(build_dir)
    cmd = [str(tool), str(path), "--seconds", str(seconds), "--stack", stack, "--noise", str(noise),
           "--vibration", str(vibration), "--mismatch", str(mismatch), "--seed", str(seed),
           "--link-hz", str(link_hz), "--flags", str(flags), "--ring", str(ring_bytes)]
    if snapshot_every is not None:
        cmd += ["--snapshot-every", str(snapshot_every)]
    if record is not None:
        cmd += ["--record", str(record)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"plant_stream failed: {r.stderr.strip()}")
    return read_stream(path)


# --- QEMU -----------------------------------------------------------------------------------------


def qemu_command(elf, *, shift: int = DEFAULT_SHIFT, preload: Optional[Path] = None,
                 extra: Sequence[str] = ()) -> list:
    cmd = [QEMU, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
           "-semihosting-config", "enable=on,target=native", "-icount", f"shift={shift}", "-kernel", str(elf)]
    if preload is not None:
        cmd += ["-device", f"loader,file={preload},addr=0x21000000"]
    return cmd + list(extra)


@dataclasses.dataclass
class Run:
    """What the harness wrote: per-tick outputs, counts, stamps and state, and its summary."""
    n: int
    flags: int
    profiled: bool
    outputs: dict                # output field -> (N,) or (N, k) array (float32 / uint8)
    step_counts: np.ndarray      # SysTick counts per tick: hf_flight_step, hf_recorder_log_tick
    rec_counts: np.ndarray
    rec_events: np.ndarray       # per tick: 1 sealed a block (flush), 2 opened one, 4 snapshot, 8 snapshot CRC
    stamps: np.ndarray           # (N, 11) stage stamps (0xFFFFFFFF: stage not reached)
    state_raw: Optional[np.ndarray]  # (N, sizeof(hf_flight_t)) uint8
    calibration: dict            # {"insns": [...], "counts": [...], "empty": counts}
    trailer: dict
    workdir: Path
    stdout: str
    shift: int

    @property
    def counts_per_instruction(self) -> float:
        c = self.calibration
        return (c["counts"][1] - c["counts"][0]) / (c["insns"][1] - c["insns"][0])

    def instructions(self, counts) -> np.ndarray:
        """SysTick counts of a measured interval -> instructions, minus the stamp's own (the
        back-to-back read of the calibration; one load)."""
        k = self.counts_per_instruction
        return np.rint(np.asarray(counts, dtype=np.float64) / k - self.calibration["empty"] / k)


OUT_DTYPE = np.dtype([("amplitude_v", "<f4", (4,)), ("offset_v", "<f4", (4,)), ("phase_rad", "<f4"),
                      ("lift_n", "<f4", (4,)), ("mode", "u1"), ("fault", "u1"), ("drive_enabled", "u1"),
                      ("pad", "u1"), ("cost", "<u4", (3,)), ("stamps", "<u4", (N_STAGE_STAMPS,))])


def read_output(path, workdir=None, stdout: str = "", shift: int = DEFAULT_SHIFT) -> Run:
    raw = Path(path).read_bytes()
    if raw[:4] != b"HFO1":
        raise ValueError(f"{path}: not an HFO1 harness output")
    h = np.frombuffer(raw[:HDR_BYTES], dtype="<u4")
    n, flags, state_size, cost_words, profiled = int(h[2]), int(h[3]), int(h[4]), int(h[6]), bool(h[7])
    if cost_words != COST_WORDS:
        raise ValueError(f"{path}: {cost_words} cost words, this reader knows {COST_WORDS}")
    per = OUT_DTYPE.itemsize + (state_size if flags & FLAG_STATE else 0)
    body = raw[HDR_BYTES:HDR_BYTES + n * per]
    if len(body) != n * per:
        raise ValueError(f"{path}: truncated ({len(body)} of {n * per} bytes of ticks)")
    full = np.frombuffer(body, dtype=np.uint8).reshape(n, per)
    out = np.frombuffer(full[:, :OUT_DTYPE.itemsize].tobytes(), dtype=OUT_DTYPE)
    state = full[:, OUT_DTYPE.itemsize:].copy() if flags & FLAG_STATE else None
    t = raw[HDR_BYTES + n * per:]
    trailer = {}
    if t[:4] == b"HFOE":
        w = np.frombuffer(t[4:32], dtype="<u4")
        trailer = dict(zip(["stack_bytes", "rec_used_bytes", "rec_blocks", "rec_evicted", "rec_escapes",
                            "dump_bytes", "ticks"], map(int, w)))
    outputs = {k: out[k].copy() for k in ("amplitude_v", "offset_v", "phase_rad", "lift_n", "mode", "fault",
                                          "drive_enabled")}
    cal = {"insns": [int(h[8]), int(h[10])], "counts": [int(h[9]), int(h[11])], "empty": int(h[12])}
    return Run(n, flags, profiled, outputs, out["cost"][:, 0].copy(), out["cost"][:, 1].copy(),
               out["cost"][:, 2].copy(), out["stamps"].copy(), state, cal, trailer,
               Path(workdir or Path(path).parent), stdout, shift)


def run(workdir, stream: Stream, *, image: str = "hf_m4.elf", shift: int = DEFAULT_SHIFT,
        timeout: float = 600.0, build_dir: Path | str = BUILD_DIR) -> Run:
    """Run a harness image (hf_m4.elf or hf_m4_prof.elf) on a stream in workdir (QEMU's cwd)."""
    _require_toolchain()
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    elf = Path(build_dir) / image
    if not elf.exists():
        build(build_dir)
    src = Path(stream.path).resolve()
    dst = (workdir / "m4_in.bin").resolve()
    if src != dst:
        shutil.copyfile(src, dst)
    for stale in ("m4_out.bin", "m4_rec.bin"):
        (workdir / stale).unlink(missing_ok=True)
    r = subprocess.run(qemu_command(elf.resolve(), shift=shift), cwd=workdir, capture_output=True, text=True,
                       timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"QEMU {image} exited {r.returncode}: {r.stdout.strip()} {r.stderr.strip()}")
    return read_output(workdir / "m4_out.bin", workdir, r.stdout, shift)


def run_min(workdir, stream: Stream, *, shift: int = DEFAULT_SHIFT, timeout: float = 600.0,
            build_dir: Path | str = BUILD_DIR, extra: Sequence[str] = ()) -> dict:
    """Run the footprint image (stream preloaded in PSRAM, no stdio); its one summary line."""
    _require_toolchain()
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    src = Path(stream.path).resolve()
    dst = (workdir / "m4_in.bin").resolve()
    if src != dst:
        shutil.copyfile(src, dst)
    elf = (Path(build_dir) / "hf_m4_min.elf").resolve()
    r = subprocess.run(qemu_command(elf, shift=shift, preload=dst, extra=extra), cwd=workdir,
                       capture_output=True, text=True, timeout=timeout)
    line = next((l for l in (r.stdout + "\n" + r.stderr).splitlines() if l.startswith("HFMIN")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"QEMU hf_m4_min.elf exited {r.returncode}: {r.stdout.strip()} {r.stderr.strip()}")
    return {k: int(v) for k, v in (kv.split("=") for kv in line.split()[1:])}


# --- layout and state -----------------------------------------------------------------------------


def layout(build_dir: Path | str = BUILD_DIR) -> dict:
    """{struct id: {"size": n, "fields": {name: (offset, type, count)}}} from hf_layout_host (the
    M4 build prints the same: test_m4 checks it)."""
    tool = Path(build_dir) / "hf_layout_host"
    if not tool.exists():
        build_host_tools(build_dir)
    return parse_layout(subprocess.run([str(tool)], capture_output=True, text=True, check=True).stdout)


def parse_layout(text: str) -> dict:
    structs, cur = {}, None
    for line in text.splitlines():
        parts = line.split()
        if parts[0] == "struct":
            cur = {"size": int(parts[3]), "fields": {}}
            structs[int(parts[1])] = cur
        else:
            cur["fields"][parts[0]] = (int(parts[1]), _TYPE_CODE[int(parts[2])], int(parts[3]))
    return structs


def decode_state(raw: np.ndarray, lay: dict) -> dict:
    """(N, sizeof(hf_flight_t)) bytes -> {state field: (N,) or (N, k) array of its C type}."""
    st = lay[4]
    if raw.shape[1] != st["size"]:
        raise ValueError(f"state is {raw.shape[1]} bytes, hf_flight_t is {st['size']}")
    out = {}
    for name, (off, typ, count) in st["fields"].items():
        dt = np.dtype(_NP[typ])
        a = np.ascontiguousarray(raw[:, off:off + dt.itemsize * count]).view(dt)
        out[name] = a[:, 0] if count == 1 else a
    return out


# --- the host twin and the comparison -------------------------------------------------------------


def host_run(stream: Stream, record: Optional[Sequence[str]] = None) -> dict:
    """The same stream through the host float32 build (hoverfly.firmware.Flight.run), recording
    every state field by default."""
    from . import firmware

    if record is None:
        record = [name for name, _t, _c in firmware.fields("state")]
    return firmware.Flight(stream.params).run(stream.inputs, stream.commands, record=list(record))


def _bits(a, typ: str) -> np.ndarray:
    a = np.asarray(a)
    if typ == "f32":
        return np.asarray(a, dtype=np.float32).view(np.uint32)
    return np.asarray(a, dtype=np.float64).astype(np.int64)


def compare(m4run: Run, host: Mapping, lay: Optional[dict] = None, limit: int = 20) -> list:
    """Every output (and, if the run carries it, every state field) on every tick, bit for bit.
    Returns [(field, first differing tick, m4 value, host value, ticks that differ)]; [] = identical."""
    from . import firmware

    diffs = []
    out_types = {n: t for n, t, _c in firmware.fields("output")}
    for name, arr in m4run.outputs.items():
        a, b = _bits(arr, out_types[name]), _bits(host[name], out_types[name])
        bad = np.nonzero((a != b).reshape(len(a), -1).any(axis=1))[0]
        if len(bad):
            diffs.append((name, int(bad[0]), arr[bad[0]], host[name][bad[0]], len(bad)))
    if m4run.state_raw is not None:
        lay = lay or layout()
        st = decode_state(m4run.state_raw, lay)
        for name, (_off, typ, _count) in lay[4]["fields"].items():
            key = f"state.{name}" if f"state.{name}" in host else name
            if key not in host:
                continue
            a, b = _bits(st[name], typ), _bits(host[key], typ)
            bad = np.nonzero((a != b).reshape(len(a), -1).any(axis=1))[0]
            if len(bad):
                diffs.append((name, int(bad[0]), st[name][bad[0]], host[key][bad[0]], len(bad)))
            if len(diffs) >= limit:
                break
    return diffs


def stage_instructions(m4run: Run) -> np.ndarray:
    """(N, len(STAGES)) instructions per stage per tick from a profiled run (0 where a stage was
    not reached). A stage lasts from its mark to the next mark reached in the tick."""
    if not m4run.profiled:
        raise ValueError("stage stamps need the profiled image (hf_m4_prof.elf)")
    s = m4run.stamps.astype(np.int64)
    n, m = s.shape
    out = np.zeros((n, m - 1))
    k = m4run.counts_per_instruction
    for t in range(n):
        idx = [i for i in range(m) if s[t, i] != 0xFFFFFFFF]
        for a, b in zip(idx[:-1], idx[1:]):
            out[t, a] = ((s[t, a] - s[t, b]) & 0xFFFFFF) / k
    return np.rint(out)
