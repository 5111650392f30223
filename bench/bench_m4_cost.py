#!/usr/bin/env python3
"""What the flight software costs on an emulated Cortex-M4F (QEMU mps2-an386, -icount): prints the
figures of `hoverfly firmware cost` (instructions per tick per stage, cycle bound, bus budget,
flash/RAM, recorder size on the simulator's hover_5cm flight) and the recorder's bytes per tick on
the test plant at four vibration levels.

    .venv/bin/python bench/bench_m4_cost.py [--json] [--chart tick.png] [--seconds 14]

A benchmark: it measures and prints, it asserts nothing (instruction counts are deterministic under
QEMU -icount, so two runs print the same numbers; tests/test_m4.py checks bit-exactness).
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from hoverfly import firmware_cost, m4, replay


def recorder_sweep(workdir: Path, seconds: float = 40.0) -> list:
    rows = []
    for vib in (0.0, 1.0, 2.0, 4.0):
        s = m4.plant_stream(workdir / f"v{vib}.bin", seconds=seconds, vibration=vib, record=workdir / f"v{vib}_rec.bin")
        d = replay.decode(workdir / f"v{vib}_rec.bin")
        pb = len(d.blocks[0].payload) + 16
        bpt = (d.bytes_total - pb) / s.n
        rows.append({"vibration": vib, "bytes_per_tick": round(bpt, 3),
                     "seconds_in_200kb": round((200 * 1024 - pb) / bpt / 480.0, 1)})
    return rows


# the budgeted schedule's items (flight.h HF_WORK_*) and the constants they are planned with: the
# twin's copies of flight.c's HF_COST_* (tests/test_twin.py checks the twin takes the same decisions)
ITEMS = {1: "flow step", 2: "ToF sample", 4: "commander", 8: "position controller", 16: "request"}


def item_costs(workdir: Path) -> dict:
    """What flight.c's schedule costs are measured from: on the four simulator streams (seed 0) the
    flight step of each kind of tick against a flying tick with nothing arrived and no item (its
    median; the fixed work): the largest excess per item (a flow step by the stage it did), per
    arrival without an item, and the fixed work's own spread."""
    from hoverfly.reference import flight as ref

    lay = m4.layout()
    rows = []
    for name in firmware_cost.SIM_COST_EXPERIMENTS:
        st = firmware_cost.simulator_stream(workdir, name, flags=m4.FLAG_RECORDER | m4.FLAG_DIGEST | m4.FLAG_STATE)
        r = m4.run(workdir / f"items_{name}", st)
        s = m4.decode_state(r.state_raw, lay)
        rows.append(dict(step=r.instructions(r.step_counts), rec=r.instructions(r.rec_counts),
                         work=s["tick_work"].astype(int), stage=s["flow_stage"].astype(int),
                         flow=st.inputs["flow_new"].astype(bool), tof=st.inputs["tof_new"].astype(bool),
                         changed=s["cmd_changed"] != 0, late=np.arange(r.n) > 700))
    d = {k: np.concatenate([x[k] for x in rows]) for k in rows[0]}
    quiet = ~d["flow"] & ~d["tof"] & ~d["changed"] & d["late"]
    base = quiet & (d["work"] == 0)
    b = float(np.median(d["step"][base]))
    out = {"fixed_work": {"flight_step_median": b, "flight_step_max": int(d["step"][base].max()),
                          "recorder_median": float(np.median(d["rec"][quiet & (d["work"] == 0)]))}}
    kinds = {"gyro integral (with its frame's arrival)": (d["work"] == 1) & (d["stage"] == 2),
             "flow measurement": quiet & (d["work"] == 1) & (d["stage"] == 3),
             "lateral update": quiet & (d["work"] == 1) & (d["stage"] == 0) & ~d["flow"]}
    for w, label in ITEMS.items():
        if w != 1:
            kinds[label] = quiet & (d["work"] == w) if w != 16 else d["work"] == w
    kinds["ToF arrival, no item"] = d["tof"] & ~d["flow"] & ~d["changed"] & (d["work"] == 0) & d["late"]
    kinds["changed command, no item"] = d["changed"] & (d["work"] == 0)
    out["excess_over_fixed_work"] = {k: (int(d["step"][m].max() - b) if m.any() else None) for k, m in kinds.items()}
    out["planned_with"] = {"budget": ref.TICK_BUDGET, "gyro integral": ref.COST_FLOW_INTEGRATE,
                           "flow measurement": ref.COST_FLOW_MEASURE, "lateral update": ref.COST_FLOW_UPDATE,
                           "ToF sample": ref.COST_TOF, "request": ref.COST_REQUEST, "commander": ref.COST_COMMANDER,
                           "position controller": ref.COST_POSITION, "flow arrival": ref.COST_FLOW_IN,
                           "ToF arrival": ref.COST_TOF_IN, "changed command": ref.COST_CHANGED_IN}
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--chart")
    ap.add_argument("--seconds", type=float, default=14.0)
    a = ap.parse_args()
    missing = m4.toolchain_missing()
    if missing:
        print(f"bench_m4_cost: skipped: {missing}")
        return 0
    with tempfile.TemporaryDirectory(prefix="hf_bench_m4_") as tmp:
        r = firmware_cost.run(Path(tmp), seconds=a.seconds)
        r["recorder_vibration_sweep"] = recorder_sweep(Path(tmp))
        try:
            r["schedule_item_costs"] = item_costs(Path(tmp))
        except Exception as e:  # the simulator is not built
            r["schedule_item_costs"] = {"error": f"{type(e).__name__}: {e}"}
        if a.chart:
            firmware_cost.chart(r, a.chart)
    public = {k: v for k, v in r.items() if not k.startswith("_")}
    if a.json:
        json.dump(public, sys.stdout, indent=2, default=firmware_cost.jsonable)
        print()
        return 0
    print(f"bit-exact with host: {r['bit_exact_with_host']}")
    print(f"instructions per tick: worst {r['instructions_per_tick']}, mean {r['mean_instructions_per_tick']} "
          f"(flight step mean {r['flight_step']['mean']} / max {r['flight_step']['max']}, recorder mean "
          f"{r['recorder']['mean']} / max {r['recorder']['max']})")
    w = r["worst_tick"]
    c = r["coincident_ticks"]
    print(f"worst tick of the flight: {w['tick']} (ToF {w['tof']}, flow {w['flow']}, flush {w['recorder_flush']}): "
          f"{w['flight_step'] + w['recorder']}")
    if c["max_instructions"] is not None:
        print(f"ToF + flow + flush (blocks of {c.get('block_ticks')} ticks, {c.get('count')} such ticks): max "
              f"{c['max_instructions']} (step {c.get('flight_step')}, recorder {c.get('recorder')}, snapshot "
              f"{c.get('snapshot')})")
    else:
        print("ToF + flow + flush: no such tick in the 47-49-tick-block streams (the recorder's block work waits "
              "for another tick)")
    sw = r.get("short_block_streams_worst_tick")
    if sw:
        print(f"worst tick of the {sw['block_ticks']}-tick-block stream: {sw['instructions']} (tick {sw['tick']}, "
              f"step {sw['flight_step']}, recorder {sw['recorder']}, ToF {sw['tof']}, flow {sw['flow']}, "
              f"recorder events {sw['recorder_events']})")
    for name, sc in r.get("simulator_streams", {}).items():
        if "worst" in sc:
            t = sc["worst_tick"]
            print(f"simulator's {name} stream ({sc['ticks']} ticks, {sc['command_packets_per_tick']:g} command packets "
                  f"a tick): worst {sc['worst']} (tick {t['tick']}, step {t['flight_step']}, recorder "
                  f"{t['recorder']}, events {t['recorder_events']}), mean {sc['mean']}")
        else:
            print(f"simulator's {name} stream: not measured ({sc.get('error')})")
    print(f"{'stage':<18}{'mean':>8}{'max':>7}{'worst tick':>12}")
    for name, v in r["stages"].items():
        print(f"{name:<18}{v['mean']:>8.1f}{v['max']:>7}{v['worst_tick']:>12}")
    print(f"(stage marks add ~{r['stage_mark_overhead_instructions']} instructions per tick in the profiled build)")
    cb = r.get("cycle_bound")
    if cb:
        print(f"cycle bound, worst tick: {cb['cycles_warm']} cycles cache-warm, {cb['cycles_cold']} cold "
              f"({cb['code_lines']} code lines x {firmware_cost.FLASH_WS} WS) = {cb['us_at_150mhz']} us, "
              f"{100 * cb['fraction_of_core_at_480hz']:.2f} % of 150 MHz at 480 Hz")
        for k, v in cb["mix"].items():
            print(f"  {k:<14} {v['instructions']:>6} instructions {v['cycles']:>7} cycles")
    b = r["bus"]
    for k in ("imu", "tof", "flow"):
        v = b[k]
        print(f"bus {k:<5} {v['bytes_per_sample']} B at {v['rate_hz']:g} Hz = {v['bytes_per_tick']} B/tick, "
              f"{v['us_per_sample']} us per read on {v['bus']} at {v['clock_hz'] / 1e6:g} MHz")
    print(f"bus: {b['mean_us_per_tick']} us per tick on average, {b['worst_tick_us']} us when all coincide "
          f"({100 * b['worst_tick_fraction_if_blocking']:.1f} % of the tick if polled)")
    fp = r["footprint"]
    print(f"flash {r['flash_bytes']} B, static RAM {r['static_ram_bytes']} B (+ recorder {fp['recorder_buffer_bytes']} B), "
          f"stack high-water {fp['stack_high_water_bytes']} B; libm symbols: {fp['libm_symbols'] or 'none'}")
    for obj, v in list(fp["by_source"].items())[:16]:
        print(f"  {obj:<28} flash {v['flash']:>6}  ram {v['ram']:>6}")
    print(f"recorder: {r['recorder_bytes_per_tick']} B/tick -> {r['recorder_seconds_in_200kb']} s in 200 KB "
          f"({r['recorder']['stream']})")
    sim = r["recorder"].get("simulator", {})
    if "driver_floats" in sim:
        print(f"  simulator, samples as a board's driver makes them: {sim['driver_floats']['bytes_per_tick']} B/tick, "
              f"{sim['driver_floats']['seconds_in_200kb']} s in 200 KB")
    elif "error" in sim:
        print(f"  simulator: not measured ({sim['error']})")
    pl = r["recorder"]["plant_stream"]
    print(f"  test plant ({pl['stream']}): {pl['bytes_per_tick']} B/tick, {pl['seconds_in_200kb']} s in 200 KB")
    for row in r["recorder_vibration_sweep"]:
        print(f"  vibration x{row['vibration']:g}: {row['bytes_per_tick']} B/tick, {row['seconds_in_200kb']} s in 200 KB")
    ic = r["schedule_item_costs"]
    if "error" in ic:
        print(f"schedule item costs: not measured ({ic['error']})")
    else:
        fw_ = ic["fixed_work"]
        print(f"schedule (simulator streams): fixed work, flight step median {fw_['flight_step_median']:.0f} / max "
              f"{fw_['flight_step_max']}, recorder median {fw_['recorder_median']:.0f}; budget "
              f"{ic['planned_with']['budget']} beyond it")
        for k, v in ic["excess_over_fixed_work"].items():
            print(f"  {k:<42} largest excess {v if v is not None else '-':>5}")
        print("  planned with: " + ", ".join(f"{k} {v}" for k, v in ic["planned_with"].items() if k != "budget"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
