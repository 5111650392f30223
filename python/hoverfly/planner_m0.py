"""The onboard planner on an emulated Cortex-M0 (firmware/ports/cortex-m0, QEMU microbit), against
the host build of the same harness, on a recorded observation stream.

    from hoverfly import planner_m0
    b = planner_m0.build()                                    # make -C firmware/ports/cortex-m0
    stream = planner_m0.record_mission("course1", seed=0)     # AutoPlanner inputs from a mission
    arm = planner_m0.run(b / "planner_m0.elf", stream, "/tmp/m0")   # QEMU -icount
    host = planner_m0.run_host(b / "planner_host", stream, "/tmp/m0h")
    planner_m0.compare(arm, host)   # [] when every output and state word is bit-identical

Stream (m0_in.bin, little-endian): "HFP1", u32 n_updates, u32 n_params, u32 0; n_params f32
(hf_planner_params_t in declaration order); prior: 5 f32 (pos_m[3], sigma_m, head_radius_m); then
per update a 64-byte record (f32 t_s, nav_pos_m[3], nav_vel_ms[3], nav_yaw_rad, alt_z_m,
alt_zdot_ms; u8 alt_valid, lat_valid, mode, airborne; u32 n_tof; f32 sp_pos_m[3]; 4 reserved) and
n_tof x (f32 t_s, range_m, status).
Output (m0_out.bin): "HFQ1", u32 n, calibration (u32 insns, counts) x 2, u32 sizeof(hf_planner_t),
sizeof(hf_planner_input_t); per update 80 bytes (u8 send, request, phase, done; f32 target_m[3],
target_yaw_rad, rate[4], head_m[2], elev_m, drift_u, drift_w, ht_ms; u32 steps, chords,
SysTick counts, n_tof; pad); trailer "HFQE", u32 stack bytes, n.

Instructions: under `-icount shift=S` QEMU advances virtual time by 2^S ns per instruction and
SysTick runs on the core clock, so counts per instruction is a constant the harness measures with
two loops of known length (2 instructions per iteration); figures are counts / that slope.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import struct
import subprocess
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from .robot import repo_root

CROSS = os.environ.get("HOVERFLY_CROSS", "arm-none-eabi-")
QEMU = os.environ.get("HOVERFLY_QEMU", "qemu-system-arm")
PORT_DIR = repo_root() / "firmware" / "ports" / "cortex-m0"
BUILD_DIR = repo_root() / "build" / "m0"
DEFAULT_SHIFT = 6
APT_PACKAGES = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"
OUT_FIELDS = ["target_m0", "target_m1", "target_m2", "target_yaw_rad", "rate0", "rate1", "rate2", "rate3",
              "head_m0", "head_m1", "elev_m", "drift_u", "drift_w", "ht_ms"]


def toolchain_missing() -> Optional[str]:
    """None when arm-none-eabi-gcc (with newlib) and qemu-system-arm are installed, else what is missing."""
    missing = [t for t in (CROSS + "gcc", QEMU) if shutil.which(t) is None]
    if not missing:
        r = subprocess.run([CROSS + "gcc", "-mcpu=cortex-m0", "-mthumb", "-print-file-name=librdimon.a"],
                           capture_output=True, text=True)
        if r.returncode != 0 or not Path(r.stdout.strip()).is_absolute():
            missing.append("libnewlib-arm-none-eabi (librdimon.a for v6-m)")
    if not missing:
        return None
    return f"{', '.join(missing)} not found (apt-get install {APT_PACKAGES})"


def build(build_dir: Path | str = BUILD_DIR) -> Path:
    msg = toolchain_missing()
    if msg:
        raise RuntimeError(msg)
    build_dir = Path(build_dir).resolve()
    r = subprocess.run(["make", "-s", "-C", str(PORT_DIR), f"BUILD={build_dir}"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"make -C {PORT_DIR} failed:\n{r.stdout}\n{r.stderr}")
    return build_dir


@dataclasses.dataclass
class Stream:
    params: dict
    prior: tuple            # (pos_m[3], sigma_m, head_radius_m)
    inputs: List[tuple]     # AutoPlanner.inputs rows


def record_mission(course: str = "course1", seed: int = 0, duration_s: Optional[float] = None) -> Stream:
    """Fly a mission with AutoPlanner and keep every input it gave the C planner."""
    from .mission import fly_mission
    from .planners.auto import AutoPlanner

    p = AutoPlanner()
    fly_mission(course, p, seed=seed, duration_s=duration_s or AutoPlanner.DURATION_S)
    pr = p.prior
    return Stream(dict(p.params), (tuple(pr.pos_m), pr.sigma_m, pr.head_radius_m), list(p.inputs))


def write_stream(path: Path | str, s: Stream) -> Path:
    from . import _planner

    names = _planner.param_names()
    if set(names) != set(s.params):
        raise ValueError("stream params: not the planner's parameter set")
    b = bytearray(b"HFP1" + struct.pack("<III", len(s.inputs), len(names), 0))
    b += struct.pack(f"<{len(names)}f", *[s.params[n] for n in names])
    pos, sig, rad = s.prior
    b += struct.pack("<5f", *pos, sig, rad)
    for (t, pos_m, vel, yaw, z, zdot, zv, lv, mode, air, sp, tof) in s.inputs:
        tof = np.asarray(tof, dtype=float).reshape(-1, 3)[-_planner.MAX_TOF:]  # as the binding: the newest
        b += struct.pack("<10f4BI3f4x", t, *pos_m, *vel, yaw, z, zdot, int(zv), int(lv), int(mode), int(air),
                         len(tof), *sp)
        for row in tof:
            b += struct.pack("<3f", *row)
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(bytes(b))
    os.replace(tmp, path)
    return path


@dataclasses.dataclass
class Result:
    n: int
    head: np.ndarray         # (n, 4) u8: send, request, phase, done
    values: np.ndarray       # (n, 14) f32
    counts: np.ndarray       # (n, 3) u32: steps, chords, SysTick counts
    n_tof: np.ndarray
    calibration: dict
    sizes: dict
    stack_bytes: int
    stdout: str = ""

    @property
    def counts_per_instruction(self) -> float:
        c = self.calibration
        return (c["counts"][1] - c["counts"][0]) / (c["insns"][1] - c["insns"][0])

    @property
    def instructions(self) -> np.ndarray:
        """Instructions per hf_planner_update (the stamp pair's own cost, ~4, included)."""
        return self.counts[:, 2] / self.counts_per_instruction


def read_output(path: Path | str, stdout: str = "") -> Result:
    d = Path(path).read_bytes()
    if d[:4] != b"HFQ1":
        raise ValueError(f"{path}: not an HFQ1 output")
    n, i1, c1, i2, c2, s_pl, s_in = struct.unpack_from("<7I", d, 4)
    rec = np.frombuffer(d, dtype=np.uint8, count=80 * n, offset=32).reshape(n, 80)
    head = rec[:, :4].copy()
    values = rec[:, 4:60].copy().view("<f4").reshape(n, 14)
    u = rec[:, 60:76].copy().view("<u4").reshape(n, 4)
    tr = d[32 + 80 * n:]
    if tr[:4] != b"HFQE":
        raise ValueError(f"{path}: no trailer (the run stopped early)")
    stack, = struct.unpack_from("<I", tr, 4)
    return Result(n, head, values, u[:, :3].copy(), u[:, 3].copy(), {"insns": (i1, i2), "counts": (c1, c2)},
                  {"planner_t": s_pl, "input_t": s_in}, stack, stdout)


def qemu_command(elf, shift: int = DEFAULT_SHIFT) -> list:
    return [QEMU, "-M", "microbit", "-nographic", "-monitor", "none", "-serial", "none",
            "-semihosting-config", "enable=on,target=native", "-icount", f"shift={shift}", "-kernel", str(elf)]


def _prepare(workdir, stream: Stream) -> Path:
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    write_stream(workdir / "m0_in.bin", stream)
    return workdir


def run(elf, stream: Stream, workdir, shift: int = DEFAULT_SHIFT, timeout: float = 600.0) -> Result:
    w = _prepare(workdir, stream)
    r = subprocess.run(qemu_command(Path(elf).resolve(), shift), cwd=w, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"QEMU microbit run failed ({r.returncode}): {r.stdout.strip()} {r.stderr.strip()}")
    return read_output(w / "m0_out.bin", r.stdout)


def run_host(exe, stream: Stream, workdir) -> Result:
    w = _prepare(workdir, stream)
    r = subprocess.run([str(Path(exe).resolve())], cwd=w, capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"host harness failed ({r.returncode}): {r.stdout.strip()}")
    return read_output(w / "m0_out.bin", r.stdout)


def compare(a: Result, b: Result) -> List[str]:
    """Differences between two runs (outputs as bit patterns); [] when identical."""
    out = []
    if a.n != b.n:
        return [f"update count {a.n} != {b.n}"]
    bad = np.nonzero((a.head != b.head).any(axis=1))[0]
    if len(bad):
        out.append(f"send/request/phase/done differ at {len(bad)} updates, first {int(bad[0])}")
    va, vb = a.values.view("<u4"), b.values.view("<u4")
    for j, name in enumerate(OUT_FIELDS):
        bad = np.nonzero(va[:, j] != vb[:, j])[0]
        if len(bad):
            out.append(f"{name} differs at {len(bad)} updates, first {int(bad[0])}")
    for j, name in enumerate(("steps", "chords")):
        if (a.counts[:, j] != b.counts[:, j]).any():
            out.append(f"{name} differs")
    return out


def footprint(elf) -> dict:
    """text/data/bss of an image (arm-none-eabi-size -A), and the planner's own object symbols."""
    r = subprocess.run([CROSS + "size", "-A", "-d", str(elf)], capture_output=True, text=True, check=True)
    sec = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith("."):
            sec[parts[0]] = int(parts[1])
    flash = sum(v for k, v in sec.items() if k in (".isr_vector", ".text", ".rodata", ".ARM.exidx", ".ARM.extab",
                                                    ".init_array", ".fini_array", ".preinit_array", ".data"))
    ram = sec.get(".data", 0) + sec.get(".bss", 0)
    return {"sections": sec, "flash_bytes": flash, "static_ram_bytes": ram}


def symbol_sizes(elf, names: Sequence[str] = ()) -> dict:
    r = subprocess.run([CROSS + "nm", "-S", "--size-sort", str(elf)], capture_output=True, text=True, check=True)
    out = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4:
            out[parts[3]] = int(parts[1], 16)
    return {k: out.get(k) for k in names} if names else out
