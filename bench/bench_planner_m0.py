"""The onboard planner on an emulated Cortex-M0 (QEMU microbit, soft float): instructions per
planner update (mean, worst), flash and RAM from the ELF, stack high-water mark, and whether the
outputs are bit-identical to the host build on a recorded observation stream. Prints; not a test.

    .venv/bin/python bench/bench_planner_m0.py [--course course1] [--seed 0]

The stream: every input AutoPlanner gave the C planner in one simulated mission (a randomized
course with --randomized). Needs arm-none-eabi-gcc, newlib and qemu-system-arm.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from hoverfly import planner_m0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="course1", choices=["course1", "course2"])
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    msg = planner_m0.toolchain_missing()
    if msg:
        print(f"bench_planner_m0: {msg}", file=sys.stderr)
        return 2
    b = planner_m0.build()
    stream = planner_m0.record_mission(a.course, seed=a.seed)
    with tempfile.TemporaryDirectory() as d:
        arm = planner_m0.run(b / "planner_m0.elf", stream, Path(d) / "arm")
        host = planner_m0.run_host(b / "planner_host", stream, Path(d) / "host")
    diff = planner_m0.compare(arm, host)
    ins = arm.instructions
    ntof = arm.n_tof
    fp = planner_m0.footprint(b / "planner_m0_min.elf")
    syms = planner_m0.symbol_sizes(b / "planner_m0_min.elf")
    plan_code = sum(v for k, v in syms.items() if k.startswith("hf_planner") or k in (
        "track_sample", "run_line", "steer", "line_surface", "nav_at", "predict_head", "take_fix", "add_fix"))
    soft = sum(v for k, v in syms.items() if k.startswith("__aeabi_") or k.startswith("__") and "sf" in k)
    print(f"planner on QEMU microbit (Cortex-M0, soft float), {a.course} seed {a.seed}: {arm.n} updates "
          f"({ntof.mean():.1f} ToF samples per update, max {ntof.max()})")
    print(f"  instructions per update: mean {ins.mean():.0f}, worst {ins.max():.0f} "
          f"(per ToF sample ~{np.polyfit(ntof, ins, 1)[0]:.0f}); counts/instruction {arm.counts_per_instruction:.4f}")
    # cycles: an M0+ takes 1 cycle for most instructions, 2 for loads/stores/taken branches: 1-2x
    print(f"  worst update at 1-2 cycles/instruction: {ins.max() / 48e3:.2f}-{2 * ins.max() / 48e3:.2f} ms at 48 MHz, "
          f"i.e. {100 * 2 * 2 * ins.max() / 48e6:.2f} % of the core at 2 Hz at most")
    print(f"  footprint image (startup + planner + libgcc soft float + sqrtf, no stdio): flash {fp['flash_bytes']} B, "
          f"static RAM {fp['static_ram_bytes']} B (hf_planner_t {arm.sizes['planner_t']} B + hf_planner_input_t "
          f"{arm.sizes['input_t']} B); planner's own functions ~{plan_code} B of code")
    print(f"  stack high-water mark (harness + planner): {arm.stack_bytes} B")
    print(f"  bit-identical to the host build over {arm.n} updates (every command and state word): "
          f"{'yes' if not diff else 'NO: ' + '; '.join(diff)}")
    return 0 if not diff else 1


if __name__ == "__main__":
    sys.exit(main())
