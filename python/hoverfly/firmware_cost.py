"""hoverfly firmware cost — what the flight software costs on a Cortex-M4F, measured on QEMU.

    hoverfly firmware cost [--json] [--chart tick.png] [--seconds 14] [--no-trace]

One closed-loop flight on the C test plant (take-off, hover, a 5 cm move, landing; IMU counts with
flapping vibration, whole-mm ToF, 50 Hz radio; firmware/ports/cortex-m4/host/plant_stream.c) is
replayed on the emulated M4 and on the host:

- bit_exact_with_host: every output and every hf_flight_t field on every tick, M4 vs host float32;
- instructions per tick (QEMU -icount, SysTick resolving single instructions): mean and worst tick
  of hf_flight_step + hf_recorder_log_tick, per stage (the HF_STAGE marks of the profiled build);
  the ticks where a ToF sample, a flow frame and a recorder flush (a block sealed) coincide;
- cycles_bound_per_tick: an upper bound for the worst tick on a 150 MHz PSoC 6 CM4 from its
  executed instruction mix (QEMU instruction trace) and a stated timing model (CYCLE_MODEL);
- bus: bytes and transfer time per sensor (BUS_ASSUMPTIONS);
- flash and static RAM of the footprint image (hf_m4_min.elf: startup, flight software, recorder,
  a minimal port, newlib-nano memset/memcpy), the recorder buffer apart, and the stack high-water;
- recorder_seconds_in_200kb: from the bytes per tick of the simulator's hover_5cm flight (the
  MuJoCo plant with its IMU vibration and sensor noise; hoverfly fly hover_5cm --record), or, where
  the simulator is not built, of a long closed-loop flight on the test plant (snapshots included).

run() returns the JSON dict; chart() draws the worst tick's computation sequence within the
2.083 ms period (like Fig. 8F of Hsiao et al.).
"""
from __future__ import annotations

import bisect
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Optional

import numpy as np

from . import m4

TICK_HZ = 480.0
CPU_HZ = 150e6  # PSoC 6 CM4
REC_BYTES_200K = 200 * 1024

CYCLE_MODEL = {
    "cpu_hz": CPU_HZ,
    "source": "Cortex-M4 TRM r0p1 instruction timings, upper ends of each range",
    "vdiv_vsqrt": 14, "vmla_family": 3, "fp_other": 1, "vldr_vstr": 2, "vldm_vstm_push_pop": "1+N",
    "vmov_two_core_regs": 2, "ldr": 2, "str": 2, "ldrd_strd": 3, "ldm_stm_push_pop": "1+N (+3 with pc)",
    "branch_taken": 4, "branch_not_taken": 1, "bl_blx_bx": 4, "tbb_tbh": 5, "mul": 1, "mla_mls": 2,
    "long_mul": 1, "sdiv_udiv": 12, "it": 1, "other": 1,
    "flash": "code in flash behind the CM4's 8 KB instruction cache; 4 wait states at 150 MHz "
             "(PSoC 6 LP mode: 0 WS up to 29 MHz, 1 to 58, 2 to 87, 3 to 120, 4 to 150 MHz); cold-cache "
             "bound: every distinct 16-byte line the tick executes misses once and pays the 4 wait states",
    "data": "SRAM, 0 wait states; no bus contention from DMA counted",
}
FLASH_WS = 4
LINE_BYTES = 16

BUS_ASSUMPTIONS = {
    # sensor: bytes read per sample, overhead bytes, bus, clock Hz, rate Hz, bits per byte
    "imu": {"part": "ICM-42688-class 6-axis IMU", "data_bytes": 12, "overhead_bytes": 1, "bus": "SPI",
            "clock_hz": 10e6, "bits_per_byte": 8, "rate_hz": 480.0,
            "note": "burst read of accel+gyro registers: 1 address byte + 12 data bytes"},
    "tof": {"part": "TMF8806 ToF", "data_bytes": 12, "overhead_bytes": 6, "bus": "I2C", "clock_hz": 1e6,
            "bits_per_byte": 9, "rate_hz": 30.0,
            "note": "result block read (address, register, repeated-start address = 3 bytes + 12 data) and a "
                    "3-byte interrupt-clear write; 9 bit-times per byte (ACK), Fast-mode Plus 1 MHz"},
    "flow": {"part": "PAA3905 optical flow", "data_bytes": 12, "overhead_bytes": 1, "bus": "SPI", "clock_hz": 2e6,
             "bits_per_byte": 8, "rate_hz": 100.0,
             "note": "motion burst: 1 address byte + 12 bytes (motion, dx, dy, squal, shutter, ...); 2 MHz max SCLK"},
}


# --- sizes ------------------------------------------------------------------------------------------


def footprint(elf: Path) -> dict:
    """Flash and static RAM of an image from its section table."""
    out = subprocess.run([m4.CROSS + "size", "-A", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    sec = {}
    for line in out.splitlines():
        p = line.split()
        if len(p) >= 3 and p[0].startswith("."):
            sec[p[0]] = int(p[1])
    flash_secs = [".isr_vector", ".text", ".rodata", ".ARM.extab", ".ARM.exidx", ".preinit_array", ".init_array",
                  ".fini_array", ".data"]
    flash = sum(sec.get(s, 0) for s in flash_secs)
    ram = sec.get(".data", 0) + sec.get(".bss", 0)
    return {"flash_bytes": flash, "static_ram_bytes": ram, "recorder_buffer_bytes": sec.get(".recorder", 0),
            "sections": {k: v for k, v in sec.items() if v and not k.startswith((".debug", ".comment", ".ARM.attr"))}}


def flash_by_source(elf: Path) -> dict:
    """Code + read-only data and static RAM per source file of the footprint image, from its symbols
    (size and, from the debug information, the source file of each). The image is linked with
    link-time optimisation, so the linker map names one LTO partition, not the objects; a function
    inlined into another counts where it was inlined. Code without a source line (the start-up
    assembly) by name; data without one (the port's globals, constants) together."""
    out = subprocess.run([m4.CROSS + "nm", "-S", "-l", "--defined-only", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    secs = subprocess.run([m4.CROSS + "size", "-A", "-d", str(elf)], capture_output=True, text=True,
                          check=True).stdout
    rec = None
    for line in secs.splitlines():
        p = line.split()
        if len(p) >= 3 and p[0] == ".recorder":
            rec = (int(p[2]), int(p[2]) + int(p[1]))
    sizes: dict = {}
    for line in out.splitlines():
        head, _tab, where = line.partition("\t")
        p = head.split()
        if len(p) != 4:
            continue
        addr, size, kind, name = int(p[0], 16), int(p[1], 16), p[2], p[3]
        if kind not in "TtWwRrDdBb" or size == 0:
            continue
        if rec and rec[0] <= addr < rec[1]:
            continue  # the recorder's buffer (its own section, reported apart)
        if where:
            key = Path(where.rsplit(":", 1)[0]).name
        elif kind in "TtWw":
            key = name + " (no source line)"
        else:
            key = "data without a source line"
        d = sizes.setdefault(key, {"flash": 0, "ram": 0})
        if kind in "Bb":
            d["ram"] += size
        elif kind in "Dd":
            d["flash"] += size
            d["ram"] += size
        else:
            d["flash"] += size
    return dict(sorted(sizes.items(), key=lambda kv: (-kv[1]["flash"], -kv[1]["ram"])))


def check_no_libm(elf: Path) -> list:
    """Function symbols of libm in the image (must be empty: sqrtf is VSQRT, trig is hf_math's)."""
    out = subprocess.run([m4.CROSS + "nm", str(elf)], capture_output=True, text=True, check=True).stdout
    pat = re.compile(r"^(__ieee754_.*|__kernel_.*|__math_.*|(sqrt|sin|cos|tan|asin|acos|atan|atan2|exp|log|log10|pow|"
                     r"floor|ceil|round|lround|lrint|rint|fmod|trunc|hypot|sincos)f?)$")
    return [p[2] for p in (l.split() for l in out.splitlines()) if len(p) == 3 and p[1] in "TtWw" and pat.match(p[2])]


def disasm_counts(elf: Path) -> dict:
    """How often a few instructions of interest occur in the image's code (static)."""
    out = subprocess.run([m4.CROSS + "objdump", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    c = {"vsqrt": 0, "vdiv": 0, "vfma": 0, "vfms": 0, "vfnma": 0, "vfnms": 0, "bl sqrtf": 0}
    for line in out.splitlines():
        p = line.split("\t")
        if len(p) >= 3:
            mn = p[2].strip().split(".")[0]
            if mn in c:
                c[mn] += 1
            if "<sqrtf>" in line:
                c["bl sqrtf"] += 1
    return c


# --- the instruction trace and the cycle bound ------------------------------------------------------

_BRANCH = {"b", "bl", "blx", "bx", "cbz", "cbnz"}
_CONDS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


def _base(mn: str) -> str:
    m = mn.split(".")[0]
    for known in ("vldmia", "vldmdb", "vstmia", "vstmdb", "ldmia", "ldmdb", "stmia", "stmdb"):
        if m.startswith(known):
            return known
    if m in _BRANCH or m.startswith("it"):
        return m
    if len(m) > 2 and m[-2:] in _CONDS:
        b = m[:-2]
        if b in _BRANCH or b in ("mov", "add", "sub", "ldr", "str", "vmov", "orr", "and", "eor", "cmp", "mvn",
                                 "lsl", "lsr", "asr", "rsb", "neg", "bic", "movs", "adds", "subs", "vadd", "vsub",
                                 "vmul", "vneg", "vabs", "ldrb", "strb", "ldrh", "strh", "pop", "push", "movw",
                                 "movt", "ubfx", "uxtb", "sxth", "vstr", "vldr", "vcvt", "mul", "mla", "tst", "cmn"):
            return b
    return m


def _nregs(ops: str) -> int:
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 1
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(re.sub(r"\D", "", b)) - int(re.sub(r"\D", "", a)) + 1
        elif part:
            n += 1
    return n


def insn_cycles(mn: str, ops: str, taken: bool) -> int:
    """Upper-bound cycles of one executed instruction (CYCLE_MODEL)."""
    b = _base(mn)
    writes_pc = re.match(r"\s*pc\b", ops) is not None or ("pc}" in ops or ", pc}" in ops)
    if b in ("vdiv", "vsqrt"):
        return 14
    if b in ("vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"):
        return 3
    if b in ("vldr", "vstr"):
        return 2
    if b in ("vldmia", "vldmdb", "vstmia", "vstmdb", "vpush", "vpop", "vldm", "vstm"):
        return 1 + _nregs(ops)
    if b == "vmov":
        return 2 if len(re.findall(r"\b(r\d+|ip|lr|sl|fp|sb)\b", ops)) >= 2 and "s" in ops else 1
    if b.startswith("v"):
        return 1
    if b in ("ldrd", "strd"):
        return 3
    if b in ("ldmia", "ldmdb", "ldm", "pop"):
        return 1 + _nregs(ops) + (3 if "pc" in ops else 0)
    if b in ("stmia", "stmdb", "stm", "push"):
        return 1 + _nregs(ops)
    if b.startswith("ldr"):
        return 2 + (3 if writes_pc else 0)
    if b.startswith("str"):
        return 2
    if b in ("bl", "blx", "bx"):
        return 4
    if b in ("b", "cbz", "cbnz") or (b.startswith("b") and b[1:] in _CONDS):
        return 4 if taken else 1
    if b in ("tbb", "tbh"):
        return 5
    if b in ("sdiv", "udiv"):
        return 12
    if b in ("mla", "mls"):
        return 2
    if b in ("mov", "add") and writes_pc:
        return 4
    return 1


def _symbols(elf: Path) -> list:
    out = subprocess.run([m4.CROSS + "nm", "-S", "--defined-only", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    syms = []
    for line in out.splitlines():
        p = line.split()
        if len(p) == 4 and p[2] in "TtWw":
            syms.append((int(p[0], 16), int(p[1], 16), p[3]))
    return sorted(syms)


def trace_tick(stream: m4.Stream, tick: int, workdir: Path, build_dir: Path = m4.BUILD_DIR) -> dict:
    """Run the footprint image up to `tick` under QEMU's instruction trace and return that tick's
    executed instructions (flight step + recorder), their cycle bound and the code lines touched."""
    elf = (Path(build_dir) / "hf_m4_min.elf").resolve()
    syms = _symbols(elf)
    port = set(subprocess.run([m4.CROSS + "nm", "--defined-only", str(Path(build_dir) / "port_min.o")],
                              capture_output=True, text=True).stdout.split())
    step = next(a for a, _s, n in syms if n == "hf_flight_step")
    mark = next(a for a, _s, n in syms if n == "hf_port_tick_mark")
    ranges = [(a, a + s) for a, s, n in syms if s and (n not in port or n == "hf_port_tick_mark")]
    ranges.sort()
    merged = []
    for a, b in ranges:
        if merged and a <= merged[-1][1] + 64:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    dfilter = ",".join(f"0x{a:x}..0x{b - 1:x}" for a, b in merged)
    # the stream up to and including the tick
    raw = bytearray(Path(stream.path).read_bytes())
    raw[8:12] = int(tick + 1).to_bytes(4, "little")
    cut = Path(workdir) / "m4_trace_in.bin"
    pb = len(m4.params_bytes(stream.params))
    cut.write_bytes(bytes(raw[:m4.HDR_BYTES + pb + (tick + 1) * m4.RECORD_BYTES]))
    cmd = m4.qemu_command(elf, preload=cut.resolve(), extra=["-d", "in_asm,exec,nochain", "-dfilter", dfilter,
                                                             "-D", "/dev/stderr"])
    proc = subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            bufsize=1 << 20)
    tbs, pending, current, seen = {}, None, [], 0
    in_tick = False
    line_re = re.compile(r"^0x([0-9a-f]+):\s+([0-9a-f]{4}(?: [0-9a-f]{4})?)\s+(\S+)\s*(.*)$")
    for line in proc.stderr:
        if line.startswith("IN:"):
            pending = []
            continue
        if pending is not None and line.startswith("0x"):
            m = line_re.match(line)
            if m:
                pending.append((int(m.group(1), 16), len(m.group(2).replace(" ", "")) // 2, m.group(3), m.group(4)))
            continue
        if line.startswith("Trace"):
            host = line.split()[2]
            pc = int(line.split("[")[1].split("/")[1], 16)
            if pending is not None:
                tbs[host] = pending
                pending = None
            if pc == step:
                seen += 1
                in_tick = seen == tick + 1
                current = [] if in_tick else current
            elif pc == mark:
                if in_tick:
                    in_tick = False
            if in_tick:
                current.append(tbs[host])
    proc.wait()
    # cycles: each TB's instructions; a TB's last instruction is a taken branch when the next TB
    # does not start right after it
    cyc, insns, lines = 0, 0, set()
    classes: dict = {}
    for i, tb in enumerate(current):
        nxt = current[i + 1][0][0] if i + 1 < len(current) else None
        for j, (pc, size, mn, ops) in enumerate(tb):
            taken = True
            if j == len(tb) - 1 and nxt is not None:
                taken = nxt != pc + size
            c = insn_cycles(mn, ops, taken)
            cyc += c
            insns += 1
            b = _base(mn)
            key = ("vdiv/vsqrt" if b in ("vdiv", "vsqrt") else "fp" if b.startswith("v") and b not in
                   ("vldr", "vstr", "vldmia", "vstmia", "vpush", "vpop") else "fp load/store" if b.startswith("v")
                   else "load/store" if b.startswith(("ldr", "str", "ldm", "stm", "push", "pop")) else
                   "branch" if b in _BRANCH or (b.startswith("b") and b[1:] in _CONDS) or b in ("tbb", "tbh")
                   else "other")
            d = classes.setdefault(key, [0, 0])
            d[0] += 1
            d[1] += c
            lines.add(pc // LINE_BYTES)
            lines.add((pc + size - 1) // LINE_BYTES)
    return {"tick": tick, "instructions": insns, "cycles_warm": cyc, "code_lines": len(lines),
            "cycles_cold": cyc + FLASH_WS * len(lines),
            "mix": {k: {"instructions": v[0], "cycles": v[1]} for k, v in sorted(classes.items())}}


# --- bus --------------------------------------------------------------------------------------------


def bus_budget() -> dict:
    out, mean_us, worst_us = {}, 0.0, 0.0
    for name, a in BUS_ASSUMPTIONS.items():
        us = (a["data_bytes"] + a["overhead_bytes"]) * a["bits_per_byte"] / a["clock_hz"] * 1e6
        per_tick = a["rate_hz"] / TICK_HZ
        out[name] = {"bytes_per_sample": a["data_bytes"], "rate_hz": a["rate_hz"],
                     "bytes_per_tick": round(a["data_bytes"] * per_tick, 3), "bus": a["bus"],
                     "clock_hz": a["clock_hz"], "us_per_sample": round(us, 1),
                     "us_per_tick_mean": round(us * per_tick, 2), "assumption": a["part"] + ": " + a["note"]}
        mean_us += us * per_tick
        worst_us += us
    period = 1e6 / TICK_HZ
    out["mean_us_per_tick"] = round(mean_us, 1)
    out["worst_tick_us"] = round(worst_us, 1)
    out["worst_tick_fraction_if_blocking"] = round(worst_us / period, 4)
    out["note"] = ("bus time is CPU time only if the driver polls the bus; with DMA (SCB/SPI and I2C on the "
                   "PSoC 6 have DMA triggers) the CPU only starts transfers and reads the result")
    return out


# --- the measurement --------------------------------------------------------------------------------


def run(workdir: Optional[Path] = None, *, seconds: float = 14.0, long_seconds: float = 40.0,
        vibration: float = 1.0, trace: bool = True, build_dir: Path = m4.BUILD_DIR) -> dict:
    m4.build(build_dir)
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="hf_m4_cost_")
        workdir = Path(tmp.name)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        return _run(workdir, seconds, long_seconds, vibration, trace, Path(build_dir))
    finally:
        if tmp is not None:
            tmp.cleanup()


def _run(workdir: Path, seconds: float, long_seconds: float, vibration: float, trace: bool, build_dir: Path) -> dict:
    s = m4.plant_stream(workdir / "stream.bin", seconds=seconds, vibration=vibration,
                        flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST | m4.FLAG_STATE, build_dir=build_dir)
    prod = m4.run(workdir / "prod", s, image="hf_m4.elf", build_dir=build_dir)
    host = m4.host_run(s)
    diffs = m4.compare(prod, host, m4.layout(build_dir))
    prof = m4.run(workdir / "prof", s, image="hf_m4_prof.elf", build_dir=build_dir)
    prof_same = not m4.compare(prof, host, m4.layout(build_dir))
    mini = m4.run_min(workdir / "min", s, build_dir=build_dir)

    step = prod.instructions(prod.step_counts)
    rec = prod.instructions(prod.rec_counts)
    total = step + rec
    worst = int(np.argmax(total))
    stages = m4.stage_instructions(prof)
    tof, flow = s.inputs["tof_new"].astype(bool), s.inputs["flow_new"].astype(bool)
    flush = (prod.rec_events & 1).astype(bool)
    coincide = np.nonzero(tof & flow & flush)[0]
    # The flush (a block sealed, sometimes with a snapshot) rarely falls on a tick with both a ToF
    # sample and a flow frame with the default 2 KB blocks; the same stream with blocks of
    # 47..49 ticks flushes every ~48 ticks and puts flushes on such ticks. (The ticks that open a
    # block or copy a snapshot are counted as flushes here too: rec_events 1 seal, 2 open, 4
    # snapshot.)
    co_best = (None, -1, None)
    short_worst = (-1, None)  # the worst tick of any kind in the short-block streams
    for bt in (47, 48, 49):
        rc = m4.RecorderConfig(**{**s.recorder.__dict__, "block_ticks": bt, "block_bytes": 40000})
        s2 = m4.write_stream(workdir / f"co{bt}.bin", s.inputs, s.commands, s.params,
                             flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST, recorder=rc)
        r2 = m4.run(workdir / f"co{bt}", s2, image="hf_m4.elf", build_dir=build_dir)
        t2 = r2.instructions(r2.step_counts) + r2.instructions(r2.rec_counts)
        k_any = int(np.argmax(t2))
        if int(t2[k_any]) > short_worst[0]:
            short_worst = (int(t2[k_any]), {"tick": k_any, "block_ticks": bt, "instructions": int(t2[k_any]),
                                            "flight_step": int(r2.instructions(r2.step_counts)[k_any]),
                                            "recorder": int(r2.instructions(r2.rec_counts)[k_any]),
                                            "tof": bool(tof[k_any]), "flow": bool(flow[k_any]),
                                            "recorder_events": int(r2.rec_events[k_any])})
        sel = np.nonzero(tof & flow & (r2.rec_events & 7).astype(bool))[0]
        if len(sel) and t2[sel].max() > co_best[1]:
            k = sel[np.argmax(t2[sel])]
            co_best = (bt, int(t2[k]), {"tick": int(k), "block_ticks": bt, "count": int(len(sel)),
                                        "flight_step": int(r2.instructions(r2.step_counts)[k]),
                                        "recorder": int(r2.instructions(r2.rec_counts)[k]),
                                        "snapshot": bool(r2.rec_events[k] & 4)})
    stage_out = {}
    for i, name in enumerate(m4.STAGES):
        col = stages[:, i]
        stage_out[name] = {"mean": round(float(col.mean()), 1), "max": int(col.max()),
                           "worst_tick": int(col[worst])}
    mark_overhead = float((stages.sum(axis=1) - total).mean())

    sim_costs = {name: simulator_stream_cost(workdir, build_dir, name) for name in SIM_COST_EXPERIMENTS}
    measured = [c for c in sim_costs.values() if "worst" in c]
    sim_cost = max(measured, key=lambda c: max(c["worst"], c.get("footprint_image_worst", -1))) \
        if measured else next(iter(sim_costs.values()))
    mini_worst = min_image_worst(mini, prod)
    result = {
        # the larger of the two images' worst ticks (footprint_image below: why they differ)
        "instructions_per_tick": int(max(total.max(), mini_worst, co_best[1], short_worst[0], sim_cost.get("worst", -1),
                                         sim_cost.get("footprint_image_worst", -1))),
        "mean_instructions_per_tick": round(float(total.mean()), 1),
        "worst_tick": {"tick": worst, "tof": bool(tof[worst]), "flow": bool(flow[worst]),
                       "recorder_flush": bool(flush[worst]), "recorder_events": int(prod.rec_events[worst]),
                       "flight_step": int(step[worst]), "recorder": int(rec[worst])},
        "flight_step": {"mean": round(float(step.mean()), 1), "max": int(step.max())},
        "recorder": {"mean": round(float(rec.mean()), 1), "max": int(rec.max())},
        "coincident_ticks": {"with_default_blocks": int(len(coincide)),
                             "max_instructions": co_best[1] if co_best[2] else None, **(co_best[2] or {})},
        "short_block_streams_worst_tick": short_worst[1],
        "simulator_stream": sim_cost,  # the worst of simulator_streams
        "simulator_streams": sim_costs,
        "stages": stage_out,
        "stage_mark_overhead_instructions": round(mark_overhead, 1),
        "goal_instructions_per_tick": 3000,
        "counting": {"qemu_icount_shift": prod.shift, "counts_per_instruction": round(prod.counts_per_instruction, 5),
                     "expected": 2 ** prod.shift / 40.0, "calibration": prod.calibration,
                     "footprint_image": {"worst": mini_worst, "worst_tick": int(mini["worst_tick"]),
                                         "production_image_worst": int(total.max())}},
    }
    if trace:
        tr = trace_tick(s, worst, workdir, build_dir)
        result["cycles_bound_per_tick"] = int(tr["cycles_cold"])
        result["cycle_bound"] = {**tr, "model": CYCLE_MODEL,
                                 "fraction_of_core_at_480hz": round(tr["cycles_cold"] * TICK_HZ / CPU_HZ, 4),
                                 "us_at_150mhz": round(tr["cycles_cold"] / CPU_HZ * 1e6, 1)}
    else:
        result["cycles_bound_per_tick"] = None
    result["bus"] = bus_budget()

    fp = footprint(build_dir / "hf_m4_min.elf")
    result["flash_bytes"] = fp["flash_bytes"]
    result["static_ram_bytes"] = fp["static_ram_bytes"]
    result["footprint"] = {**fp, "stack_high_water_bytes": mini["stack"],
                           "by_source": flash_by_source(build_dir / "hf_m4_min.elf"),
                           "libm_symbols": check_no_libm(build_dir / "hf_m4_min.elf"),
                           "instructions_in_image": disasm_counts(build_dir / "hf_m4_min.elf"),
                           "goals": {"flash_bytes": 32 * 1024, "static_ram_bytes": 16 * 1024}}
    result["bit_exact_with_host"] = not diffs and prof_same and all(
        c.get("outputs_bit_exact_with_host", True) for c in sim_costs.values())
    if diffs:
        result["first_differences"] = [[f, t, str(a), str(b), n] for f, t, a, b, n in diffs[:10]]

    # the recorder on a long flight of the test plant: bytes per tick with snapshots, and 200 KB in
    # seconds; then on the simulator's hover_5cm flight, which replaces these figures when it runs
    ls = m4.plant_stream(workdir / "long.bin", seconds=long_seconds, vibration=vibration,
                         flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST, build_dir=build_dir)
    lr = m4.run(workdir / "long", ls, image="hf_m4.elf", build_dir=build_dir)
    dump = lr.trailer["dump_bytes"]
    from . import replay

    d = replay.decode(lr.workdir / "m4_rec.bin")
    params_block = d.blocks[0].offset + 16 + len(d.blocks[0].payload)
    bpt = (dump - params_block) / ls.n
    result["recorder_bytes_per_tick"] = round(bpt, 3)
    result["recorder_seconds_in_200kb"] = round((REC_BYTES_200K - params_block) / bpt / TICK_HZ, 1)
    plant = f"plant_stream {long_seconds:g} s, vibration x{vibration:g}, noise 1"
    result["recorder"]["stream"] = plant
    result["recorder"]["plant_stream"] = {"stream": plant, "bytes_per_tick": result["recorder_bytes_per_tick"],
                                          "seconds_in_200kb": result["recorder_seconds_in_200kb"],
                                          "dump_bytes": dump, "ticks": ls.n, "escapes": lr.trailer["rec_escapes"],
                                          "snapshots": len(d.snapshots), "complete": d.stop is None}
    sim = simulator_recorder(workdir)
    result["recorder"]["simulator"] = sim
    if "bytes_per_tick" in sim:
        result["recorder_bytes_per_tick"] = sim["bytes_per_tick"]
        result["recorder_seconds_in_200kb"] = sim["seconds_in_200kb"]
        result["recorder"]["stream"] = f"simulator {sim['experiment']} (seed {sim['seed']}, {sim['computer']})"
    result["_stage_worst"] = {name: int(stages[worst, i]) for i, name in enumerate(m4.STAGES)}
    return result


# the simulator's flights whose streams are measured: a hover and the three that move (a goto's
# steps, a figure eight, a circle with yaw: the commander's trajectories and their requests)
SIM_COST_EXPERIMENTS = ("hover_5cm", "setpoint_40cm", "figure8", "circle")


def min_image_worst(mini: dict, prod: m4.Run) -> int:
    """The footprint image's (hf_m4_min.elf) own worst tick in instructions (its summary's SysTick
    counts, converted with the production image's calibration, less the stamps' own two reads).
    The images run the same flight software, compiled in two link-time units (each with its
    port), so the inliner's choices and the instruction counts differ a little: the cost is
    reported as the larger of the two."""
    return int(round(mini["tick_max"] / prod.counts_per_instruction - 2 * prod.calibration["empty"]
                     / prod.counts_per_instruction))


def simulator_stream(workdir: Path, experiment: str = "hover_5cm", seed: int = 0,
                     flags: int = m4.FLAG_RECORDER | m4.FLAG_DIGEST) -> m4.Stream:
    """The experiment flown with the C flight software (onboard) on the MuJoCo plant, written as an
    M4 stream: its sensor samples as a board's driver makes them (replay.driver_grid), its commands
    as the simulator sends them, its flight parameters, the recorder configured for its IMU."""
    from . import experiments, replay
    from . import firmware as fw

    flight, _metrics = experiments.run(experiment, seed=seed, computer="onboard")
    cfg = replay.recorder_config_for(flight.plant_params, flight.tick_hz)
    # the matrices' columns by name ("field" / "field[i]"), as write_stream takes them
    inputs = dict(zip(fw.input_columns(), replay.driver_grid(flight.raw["input"], cfg).T))
    commands = dict(zip(fw.command_columns(), np.asarray(flight.commands).T))
    rc = m4.RecorderConfig(**{k: v for k, v in cfg.items() if k in m4.RecorderConfig.__dataclass_fields__})
    return m4.write_stream(Path(workdir) / f"sim_{experiment}.bin", inputs, commands, flight.meta["flight_params"],
                           flags=flags, recorder=rc)


def simulator_stream_cost(workdir: Path, build_dir: Path, experiment: str = "hover_5cm", seed: int = 0) -> dict:
    """Instructions per tick on the simulator's stream: the experiment flown with the C flight
    software (onboard) on the MuJoCo plant, its sensor samples as a board's driver makes them
    (replay.driver_grid) and its commands as the simulator sends them (a heartbeat on every tick,
    where the plant stream's radio sends at 50 Hz: every tick then carries the recorder's compare
    of the command), run on the M4 with the recorder. {"error": ...} where the simulator is not
    available."""
    try:
        st = simulator_stream(workdir, experiment, seed)
        r = m4.run(Path(workdir) / f"sim_{experiment}", st, image="hf_m4.elf", build_dir=build_dir)
        same = not m4.compare(r, m4.host_run(st, record=[]))  # every output, bit for bit
        mini = m4.run_min(Path(workdir) / f"sim_{experiment}_min", st, build_dir=build_dir)
    except Exception as e:  # the simulator is not built, or the robot description does not load
        return {"experiment": experiment, "error": f"{type(e).__name__}: {e}"}
    step, rec = r.instructions(r.step_counts), r.instructions(r.rec_counts)
    total = step + rec
    k = int(np.argmax(total))
    fresh = st.commands["fresh"].astype(bool)
    return {"experiment": experiment, "seed": seed, "ticks": int(r.n), "worst": int(total[k]),
            "footprint_image_worst": min_image_worst(mini, r),
            "mean": round(float(total.mean()), 1),
            "command_packets_per_tick": round(float(fresh.mean()), 3), "outputs_bit_exact_with_host": same,
            "worst_tick": {"tick": k, "flight_step": int(step[k]), "recorder": int(rec[k]),
                           "tof": bool(st.inputs["tof_new"][k]), "flow": bool(st.inputs["flow_new"][k]),
                           "recorder_events": int(r.rec_events[k])}}


def simulator_recorder(workdir: Path, experiment: str = "hover_5cm", seed: int = 0) -> dict:
    """Bytes per tick of the flight recorder on the simulator's stream: the experiment flown with
    the C flight software (onboard) on the MuJoCo plant (its IMU vibration model and sensor noise),
    recorded as ``hoverfly fly NAME --record`` records it. Two figures: the simulator's samples as
    the flight software received them, and the same samples as a board's driver makes them from
    the sensor counts ((float)count * lsb in float32; the simulator rounds count * lsb in double,
    so part of its samples are off that grid by one ulp and go to the recorder's escape path).
    {"error": ...} where the simulator is not available."""
    try:
        from . import experiments, replay

        flight, _metrics = experiments.run(experiment, seed=seed, computer="onboard")
        a = replay.record_flight(flight, Path(workdir) / "sim.rec")
        b = replay.record_flight(flight, Path(workdir) / "sim_driver.rec", driver_floats=True)
        d = replay.decode(Path(workdir) / "sim.rec")
        ok = replay.verify_digests(replay.replay(d))
    except Exception as e:  # the simulator is not built, or the robot description does not load
        return {"experiment": experiment, "error": f"{type(e).__name__}: {e}"}
    return {"experiment": experiment, "seed": seed, "computer": "onboard", "ticks": a["ticks"],
            "seconds": round(a["ticks"] / TICK_HZ, 2), "dump_bytes": a["bytes"],
            "bytes_per_tick": a["bytes_per_tick"], "seconds_in_200kb": a["seconds_in_200kb"],
            "replay_bit_identical": bool(ok.digest_checked > 0 and not ok.digest_failed),
            "driver_floats": {"bytes_per_tick": b["bytes_per_tick"], "seconds_in_200kb": b["seconds_in_200kb"]},
            "config": a["config"]}


# --- the chart --------------------------------------------------------------------------------------

STAGE_COLORS = {"attitude": "#1f77b4", "altitude": "#ff7f0e", "lateral": "#2ca02c", "commander": "#d62728",
                "position": "#9467bd", "attitude_control": "#8c564b", "allocation": "#e377c2", "output": "#7f7f7f",
                "port": "#bcbd22", "recorder": "#17becf"}


def chart(result: dict, path) -> None:
    """The worst tick's computation sequence within the 2.083 ms tick (cf. Fig. 8F): the bus
    transfers of that tick, then each stage for its share of the cycle bound, then idle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    period_us = 1e6 / TICK_HZ
    st = result["_stage_worst"]
    total_insn = max(sum(st.values()), 1)
    cyc = result.get("cycles_bound_per_tick") or 2 * total_insn
    scale = cyc / total_insn / CPU_HZ * 1e6  # us per instruction in this tick
    bus = result["bus"]
    w = result["worst_tick"]
    transfers = [("IMU SPI", bus["imu"]["us_per_sample"])]
    if w["tof"]:
        transfers.append(("ToF I2C", bus["tof"]["us_per_sample"]))
    if w["flow"]:
        transfers.append(("flow SPI", bus["flow"]["us_per_sample"]))
    fig, axes = plt.subplots(2, 1, figsize=(11, 4.6), gridspec_kw={"height_ratios": [1, 1.3]})
    for ax, zoom in zip(axes, (False, True)):
        t = 0.0
        for name, us in transfers:
            ax.barh(1, us, left=t, color="#bbbbbb", edgecolor="k", lw=0.5)
            if zoom or us > 40:
                ax.text(t + us / 2, 1, name, ha="center", va="center", fontsize=7)
            t += us
        t_bus = t
        t = t_bus if not zoom else t_bus
        for name in m4.STAGES:
            us = st.get(name, 0) * scale
            if us <= 0:
                continue
            ax.barh(0, us, left=t, color=STAGE_COLORS[name], edgecolor="k", lw=0.3,
                    label=name.replace("_", " ") if zoom else None)
            t += us
        end = t
        ax.set_yticks([0, 1])
        ax.set_yticklabels(["CPU (CM4)", "sensor buses"])
        if zoom:
            ax.set_xlim(0, end * 1.05)
            ax.set_title(f"zoom: computation {end - t_bus:.1f} us ({sum(st.values())} instructions, "
                         f"<= {cyc} cycles at 150 MHz)", fontsize=9)
            ax.legend(ncol=5, fontsize=7, loc="upper right")
        else:
            ax.axvline(period_us, color="k", ls="--", lw=0.8)
            ax.set_xlim(0, period_us * 1.02)
            ax.text(period_us, 1.45, "next IMU sample (2.083 ms)", ha="right", fontsize=8)
            ax.set_title(f"worst tick {w['tick']}: bus {t_bus:.0f} us (if polled) + computation "
                         f"{end - t_bus:.0f} us = {100 * end / period_us:.1f} % of the 480 Hz period", fontsize=9)
        ax.set_xlabel("time from the IMU data-ready (us)")
        ax.set_ylim(-0.6, 1.7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- command line ---------------------------------------------------------------------------------


def jsonable(o):
    """json.dump default=: numpy scalars and arrays as Python values."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def main_cost(json_out: bool = False, chart_path: Optional[str] = None, seconds: float = 14.0,
              trace: bool = True, workdir: Optional[str] = None, out=sys.stdout) -> int:
    """`hoverfly firmware cost`: print the figures (JSON or a table); exit 0 when measured (goals
    are reported, not enforced)."""
    r = run(Path(workdir) if workdir else None, seconds=seconds, trace=trace)
    if chart_path:
        chart(r, chart_path)
        r["chart"] = str(chart_path)
    public = {k: v for k, v in r.items() if not k.startswith("_")}
    if json_out:
        json.dump(public, out, indent=2, default=jsonable)
        out.write("\n")
        return 0
    print(f"bit-exact with host: {r['bit_exact_with_host']}", file=out)
    sw = r.get("simulator_stream", {})
    where = (f"the simulator's {sw['experiment']} stream, tick {sw['worst_tick']['tick']}"
             if max(sw.get("worst", -1), sw.get("footprint_image_worst", -1)) == r["instructions_per_tick"]
             else (f"the short-block plant stream (block_ticks {sb['block_ticks']}), tick {sb['tick']}"
                   if (sb := r.get("short_block_streams_worst_tick") or {}).get("instructions") == r["instructions_per_tick"]
                   else f"the plant stream, tick {r['worst_tick']['tick']}"))
    print(f"instructions per tick: worst {r['instructions_per_tick']} ({where}), "
          f"mean {r['mean_instructions_per_tick']} on the plant stream (goal <= 3000)", file=out)
    for name, sc in r.get("simulator_streams", {}).items():
        if "worst" in sc:
            print(f"  on the simulator's {name} stream ({sc['command_packets_per_tick']:g} command packets a tick): "
                  f"worst {sc['worst']} (footprint image {sc['footprint_image_worst']}), mean {sc['mean']}", file=out)
    for name, v in r["stages"].items():
        print(f"  {name:<17} mean {v['mean']:7.1f}  max {v['max']:5d}  in the worst tick {v['worst_tick']:5d}", file=out)
    if r.get("cycles_bound_per_tick"):
        cb = r["cycle_bound"]
        print(f"cycle bound (worst tick, cold cache): {r['cycles_bound_per_tick']} cycles = {cb['us_at_150mhz']} us "
              f"= {100 * cb['fraction_of_core_at_480hz']:.2f} % of a 150 MHz core at 480 Hz", file=out)
    b = r["bus"]
    print(f"bus: {b['mean_us_per_tick']} us/tick mean, {b['worst_tick_us']} us in a tick with every sensor", file=out)
    print(f"flash {r['flash_bytes']} B (goal 32768), static RAM {r['static_ram_bytes']} B (goal 16384) + recorder "
          f"{r['footprint']['recorder_buffer_bytes']} B, stack {r['footprint']['stack_high_water_bytes']} B", file=out)
    print(f"recorder: {r['recorder_bytes_per_tick']} bytes/tick -> {r['recorder_seconds_in_200kb']} s in 200 KB "
          f"({r['recorder']['stream']})", file=out)
    sim = r["recorder"].get("simulator", {})
    if "driver_floats" in sim:
        print(f"  with the IMU/ToF samples as a board's driver makes them: {sim['driver_floats']['bytes_per_tick']} "
              f"bytes/tick -> {sim['driver_floats']['seconds_in_200kb']} s; test plant: "
              f"{r['recorder']['plant_stream']['bytes_per_tick']} bytes/tick", file=out)
    return 0


def add_arguments(p) -> None:
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--chart", help="write the worst tick's computation-sequence chart (PNG)")
    p.add_argument("--seconds", type=float, default=14.0, help="length of the closed-loop flight (default 14)")
    p.add_argument("--no-trace", action="store_true", help="skip the instruction trace (no cycle bound)")
    p.add_argument("--workdir", help="keep the streams and QEMU outputs here")


def from_args(a) -> int:
    return main_cost(a.json, a.chart, a.seconds, not a.no_trace, a.workdir)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="hoverfly firmware cost")
    add_arguments(ap)
    sys.exit(from_args(ap.parse_args()))
