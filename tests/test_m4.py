"""The flight software cross-built for a Cortex-M4F (firmware/ports/cortex-m4) on QEMU's mps2-an386,
against the host float32 build, bit for bit.

Skipped with a message when arm-none-eabi-gcc / newlib / qemu-system-arm are not installed
(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm).

The stream is a closed-loop flight on the C test plant (take-off, hover, a 5 cm move, landing, with
sensor noise and flapping vibration; firmware/ports/cortex-m4/host/plant_stream.c) and an open-loop
synthetic one (hoverfly.streams). "Identical" means: every output field and every field of
hf_flight_t, on every tick, compared as float32 bit patterns (integers as values). The cost
command also runs four of the MuJoCo simulator's flights and compares their outputs
(test_cost_cli_json).

The footprint assertions are deterministic: sizes of a linked image for a given compiler.
Instruction counts are deterministic too (QEMU -icount counts executed instructions), but they
are printed by bench/bench_m4_cost.py, not asserted here, apart from the stamp's calibration.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("hoverfly._core")
from hoverfly import firmware, firmware_cost, m4, replay, streams  # noqa: E402

_missing = m4.toolchain_missing()
pytestmark = pytest.mark.skipif(_missing is not None, reason=f"M4 toolchain missing: {_missing}")


@pytest.fixture(scope="module")
def build():
    return m4.build()


@pytest.fixture(scope="module")
def closed_loop(build, tmp_path_factory):
    d = tmp_path_factory.mktemp("m4")
    s = m4.plant_stream(d / "s.bin", seconds=10, flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST | m4.FLAG_STATE,
                        record=d / "host_rec.bin")
    run = m4.run(d / "prod", s)
    return s, run, d


def test_struct_layout_identical(build):
    arm = subprocess.run(m4.qemu_command(build / "hf_m4_layout.elf"), capture_output=True, text=True, timeout=60)
    host = subprocess.run([str(build / "hf_layout_host")], capture_output=True, text=True)
    assert arm.returncode == 0 and arm.stdout
    assert arm.stdout == host.stdout


def test_stamp_counts_instructions(build, tmp_path):
    """SysTick under -icount: 2^shift / 40 counts per executed instruction (calibration loops)."""
    s = m4.plant_stream(tmp_path / "s.bin", seconds=6, flags=0)
    small = m4.write_stream(tmp_path / "tiny.bin", {k: v[:20] for k, v in s.inputs.items()},
                            {k: v[:20] for k, v in s.commands.items()}, s.params, flags=0)
    for shift in (0, 6):
        r = m4.run(tmp_path / f"s{shift}", small, shift=shift)
        # each loop's count is read to +-1 SysTick count (at shift 0 one count is 40 instructions,
        # and where the loop starts in a count is a matter of phase): the slope between the two
        # loops is exact to 2 counts over their instruction difference, plus rounding
        c = r.calibration
        tol = 2.0 / (c["insns"][1] - c["insns"][0]) + 1e-6
        assert abs(r.counts_per_instruction - 2 ** shift / 40.0) <= tol, r.calibration


def test_bit_exact_closed_loop(closed_loop):
    s, run, _d = closed_loop
    assert run.n == s.n and run.state_raw is not None
    assert (run.outputs["mode"] == 2).sum() > 480 * 3 and run.outputs["mode"][-1] == 4  # flew, landed
    assert m4.compare(run, m4.host_run(s)) == []


def test_bit_exact_profiled_build(closed_loop):
    s, _run, d = closed_loop
    prof = m4.run(d / "prof", s, image="hf_m4_prof.elf")
    assert prof.profiled
    assert m4.compare(prof, m4.host_run(s)) == []
    st = m4.stage_instructions(prof)
    assert (st[:, m4.STAGES.index("attitude")] > 0).all() and (st[:, m4.STAGES.index("recorder")] > 0).all()


def test_bit_exact_synthetic_stream(build, tmp_path):
    st = streams.takeoff_hover_land(seed=3, duration_s=8.0)
    s = m4.write_stream(tmp_path / "syn.bin", st.inputs, st.commands, firmware.default_params("paper"),
                        flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST | m4.FLAG_STATE)
    run = m4.run(tmp_path / "run", s)
    assert m4.compare(run, m4.host_run(s)) == []
    rp = replay.verify_digests(replay.replay(replay.decode(tmp_path / "run" / "m4_rec.bin")))
    assert rp.digest_checked > 0 and rp.digest_failed == []


def test_m4_recorder_dump_is_the_hosts(closed_loop):
    """Same stream, same bytes, the whole dump: the recorder is integer code plus an exact float
    check, and the snapshots' raw hf_flight_t bytes match too (the layout is the same, and the one
    padding hole a struct assignment used to fill with stack garbage, after tof_meas.status, is a
    zeroed field now)."""
    _s, _run, d = closed_loop
    a = replay.decode(d / "prod" / "m4_rec.bin")
    b = replay.decode(d / "host_rec.bin")
    assert a.stop is None and b.stop is None
    assert any(x.type == replay.T_SNAPSHOT for x in a.blocks)
    assert (d / "prod" / "m4_rec.bin").read_bytes() == (d / "host_rec.bin").read_bytes()


def test_replay_of_the_m4_dump(closed_loop):
    _s, _run, d = closed_loop
    r = subprocess.run([sys.executable, "-m", "hoverfly", "replay", str(d / "prod" / "m4_rec.bin"), "--verify",
                        "--truth", str(d / "prod" / "m4_out.bin")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "every output/state field on every tick: bit-identical" in r.stdout


def test_footprint_no_libm(build):
    elf = build / "hf_m4_min.elf"
    assert firmware_cost.check_no_libm(elf) == []
    ops = firmware_cost.disasm_counts(elf)
    assert ops["vsqrt"] > 0 and ops["bl sqrtf"] == 0  # sqrtf is the instruction
    assert ops["vfma"] == ops["vfms"] == ops["vfnma"] == ops["vfnms"] == 0  # no fused multiply-add
    fp = firmware_cost.footprint(elf)
    assert fp["recorder_buffer_bytes"] == 200 * 1024
    # the goals: flash at most 32 KB, static RAM at most 16 KB besides the recorder buffer
    assert fp["flash_bytes"] <= 32 * 1024, fp
    assert fp["static_ram_bytes"] <= 16 * 1024, fp


def test_cost_cli_json(build):
    import json

    r = subprocess.run([sys.executable, "-m", "hoverfly", "firmware", "cost", "--json", "--no-trace", "--seconds", "7"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("instructions_per_tick", "mean_instructions_per_tick", "cycles_bound_per_tick", "stages", "bus",
                "flash_bytes", "static_ram_bytes", "bit_exact_with_host", "recorder_seconds_in_200kb"):
        assert key in d, key
    assert d["bit_exact_with_host"] is True
    assert set(d["stages"]) == set(m4.STAGES)
    assert d["instructions_per_tick"] >= d["mean_instructions_per_tick"] > 0
    # the simulator's stream (a heartbeat on every tick) is measured too and counts in the worst
    # tick: bound, the reported worst is at least its worst, and every one of its ticks had a packet
    assert set(d["simulator_streams"]) == set(firmware_cost.SIM_COST_EXPERIMENTS)
    for sc in d["simulator_streams"].values():
        assert "error" not in sc, sc  # the simulator is part of the build: each stream is measured
        assert d["instructions_per_tick"] >= d["simulator_stream"]["worst"] >= sc["worst"] >= sc["mean"] > 0
        assert sc["command_packets_per_tick"] == 1.0 and sc["ticks"] > 1000
        assert sc["outputs_bit_exact_with_host"] is True
