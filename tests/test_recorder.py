"""The flight recorder (firmware/src/record/recorder.c) and its decoder (hoverfly.replay), on the
host: the recorder runs in the host build of the flight software (the plant_stream tool, no ARM
toolchain needed), the decoder in Python.

- round trip: every sample the flight software used decodes bit-exactly (IMU counts, ToF mm, flow
  counts, times, commands on fresh ticks; off-grid floats through the escape path);
- replay: the re-run reproduces every block's digest of outputs and estimates, and the host run;
- damage: a corrupted or truncated dump decodes up to its last good block and says where and why;
- ring: when the ring wraps, replay restarts from a snapshot;
- size: bytes per tick on the vibrating closed-loop flight. That number is deterministic (a fixed
  seed, integer coding of integer sensor counts), so it is asserted against the goal (<= 14 B/tick,
  >= 30 s in 200 KB).
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("hoverfly._core")
from hoverfly import m4, replay, streams  # noqa: E402


@pytest.fixture(scope="module")
def tools():
    try:
        m4.build_host_tools()
    except m4.ToolchainMissing as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def flight(tools, tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    s = m4.plant_stream(d / "s.bin", seconds=10, record=d / "rec.bin")
    return s, d / "rec.bin"


def _bits(a):
    a = np.asarray(a)
    return a.view(np.uint32) if a.dtype == np.float32 else a.astype(np.int64)


def test_round_trip(flight):
    s, path = flight
    d = replay.decode(path)
    assert d.stop is None and d.first_tick == 0 and d.n == s.n
    ins = s.inputs
    for name in ("t_us", "imu_new", "imu_t_us", "gyro_rads", "acc_ms2", "tof_new", "flow_new"):
        assert np.array_equal(_bits(d.inputs[name]), _bits(ins[name])), name
    tof, flow = ins["tof_new"].astype(bool), ins["flow_new"].astype(bool)
    assert tof.sum() > 200 and flow.sum() > 800
    for name in ("tof_t_us", "tof_distance_m", "tof_reliability"):
        assert np.array_equal(_bits(d.inputs[name][tof]), _bits(ins[name][tof])), name
    for name in ("flow_t_us", "flow_dx", "flow_dy", "flow_squal"):
        assert np.array_equal(_bits(d.inputs[name][flow]), _bits(ins[name][flow])), name
    fresh = s.commands["fresh"].astype(bool)
    assert np.array_equal(d.commands["fresh"].astype(bool), fresh)
    for name, arr in s.commands.items():  # the body is stored where the flight software reads it
        assert np.array_equal(_bits(d.commands[name][fresh]), _bits(arr[fresh])), name
    assert d.events and d.events[0][1] == "start"


def test_replay_reproduces_the_robot(flight):
    s, path = flight
    rp = replay.verify_digests(replay.replay(replay.decode(path)))
    assert rp.digest_checked == len(rp.dump.data_blocks) > 3
    assert rp.digest_failed == []
    host = m4.host_run(s, record=["alt.z_m", "att.q"])
    for name in ("amplitude_v", "lift_n", "phase_rad", "mode", "alt.z_m", "att.q"):
        assert np.array_equal(_bits(np.asarray(rp.result[name], dtype=np.float32)),
                              _bits(np.asarray(host[name], dtype=np.float32))), name


def test_digest_catches_a_different_computation(flight):
    _s, path = flight
    d = replay.decode(path)
    d.params = dict(d.params, **{"attitude.kp": d.params["attitude.kp"] * 1.001})
    rp = replay.verify_digests(replay.replay(d))
    assert rp.digest_failed, "a 0.1 % gain change must change some block's digest"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "hoverfly", "replay", *map(str, args)], capture_output=True,
                          text=True)


def test_cli_verify_and_exports(flight, tmp_path):
    _s, path = flight
    args = [path, "--verify", "--csv", tmp_path / "r.csv", "--mat", tmp_path / "r.mat", "--plot", tmp_path / "r.png"]
    try:
        import pyarrow  # noqa: F401
        args += ["--parquet", tmp_path / "r.parquet"]
    except ImportError:
        pass
    r = _cli(*args)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit-identical" in r.stdout
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert "alt.z_m" in header and "out.amplitude_v[0]" in header and "in.gyro_rads[2]" in header
    assert (tmp_path / "r.png").stat().st_size > 10_000
    assert (tmp_path / "r.mat").stat().st_size > 10_000
    if (tmp_path / "r.parquet").exists():
        import pyarrow.parquet as pq

        assert pq.read_table(tmp_path / "r.parquet").num_rows == len((tmp_path / "r.csv").read_text().splitlines()) - 1


def test_corrupted_block_stops_there(flight, tmp_path):
    _s, path = flight
    raw = bytearray(path.read_bytes())
    d = replay.decode(bytes(raw))
    blk = d.data_blocks[4]
    raw[blk.offset + 200] ^= 0x04
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(raw))
    db = replay.decode(bad)
    assert db.stop.startswith(f"stopped at byte {blk.offset}") and "CRC mismatch" in db.stop
    assert db.n == sum(b.n_ticks for b in d.data_blocks[:4])
    r = _cli(bad, "--verify")
    assert r.returncode == 2, r.stdout + r.stderr  # what decoded is identical, but the dump is damaged
    assert len(r.stderr.strip().splitlines()) == 1 and "CRC mismatch" in r.stderr
    assert "bit-identical" in r.stdout


def test_an_older_format_version_stops_there(flight):
    """Version 4 (recorder.h HF_REC_VERSION): a data block's state header carries the last command
    (76 bytes more than version 3's), so a block of version 3 must not be decoded as this version:
    decoding stops at it, with the version in the one line, having kept exactly the blocks before it."""
    _s, path = flight
    raw = bytearray(path.read_bytes())
    d = replay.decode(bytes(raw))
    assert replay.VERSION == 4 and all(raw[b.offset + 3] == 4 for b in d.blocks)
    blk = d.data_blocks[3]
    raw[blk.offset + 3] = 3  # the header's version byte (word 0, bits 24..31)
    db = replay.decode(bytes(raw))
    assert db.stop.startswith(f"stopped at byte {blk.offset}") and "version 3" in db.stop
    assert db.n == sum(b.n_ticks for b in d.data_blocks[:3])


def _with_n_ticks(raw: bytes, blk, n_ticks: int) -> bytes:
    """The dump with one block's n_ticks changed and its CRC made right again (zlib.crc32 of the
    payload and the header, as recorder.h specifies)."""
    import zlib

    out = bytearray(raw)
    w2 = int.from_bytes(out[blk.offset + 8:blk.offset + 12], "little")
    out[blk.offset + 8:blk.offset + 12] = ((w2 & 0xFFFF0000) | n_ticks).to_bytes(4, "little")
    end = blk.offset + 12 + len(blk.payload)
    crc = zlib.crc32(bytes(out[blk.offset + 12:end]) + bytes(out[blk.offset:blk.offset + 12]))
    out[end:end + 4] = crc.to_bytes(4, "little")
    return bytes(out)


def test_a_block_decodes_exactly_its_bytes(flight):
    """The format has no per-block byte count of the ticks: the decoder reads n_ticks ticks and then
    must stand at the block's zero padding (fewer than 4 bytes; no tick starts with a zero byte). A block whose header claims one tick more or one
    less (CRC made valid, so only the byte accounting can catch it) stops decoding there with the
    reason, keeping exactly the blocks before it (bound: 0 ticks of the bad block decoded)."""
    _s, path = flight
    raw = path.read_bytes()
    d = replay.decode(raw)
    blk = d.data_blocks[3]
    before = sum(b.n_ticks for b in d.data_blocks[:3])
    more = replay.decode(_with_n_ticks(raw, blk, blk.n_ticks + 1))
    # (the extra tick runs out of bytes, or starts on the zero padding, which no tick does)
    assert more.stop.startswith(f"stopped at byte {blk.offset}") and (
        "inside a tick" in more.stop or "starts with a zero byte" in more.stop)
    assert more.n == before
    less = replay.decode(_with_n_ticks(raw, blk, blk.n_ticks - 1))
    assert less.stop.startswith(f"stopped at byte {blk.offset}") and "zero padding" in less.stop
    assert less.n == before


def test_wide_residuals_round_trip(tools, tmp_path):
    """At four times the plant's vibration many IMU residuals do not fit the one-byte code
    (measured below: the lag-16 residual of acc z is outside [-127, 127] on > 10 % of the ticks), so
    the escape (ESC8 + the 16-bit count) carries them; every IMU sample still decodes bit-exactly
    and replay reproduces every block's digest."""
    s = m4.plant_stream(tmp_path / "v4.bin", seconds=6, vibration=4.0, record=tmp_path / "v4_rec.bin")
    d = replay.decode(tmp_path / "v4_rec.bin")
    assert d.stop is None and d.n == s.n
    for name in ("gyro_rads", "acc_ms2", "imu_t_us", "t_us"):
        assert np.array_equal(_bits(d.inputs[name]), _bits(s.inputs[name])), name
    cnt = np.rint(s.inputs["acc_ms2"][:, 2] / np.float32(d.config["acc_lsb_ms2"])).astype(np.int64)
    wide = np.abs(cnt[16:] - cnt[:-16]) > 127
    assert wide.mean() > 0.10  # the escape path really ran (neither predictor fits a byte there)
    rp = replay.verify_digests(replay.replay(d))
    assert rp.digest_failed == [] and rp.digest_checked > 0


def test_truncated_dump(flight):
    _s, path = flight
    raw = path.read_bytes()
    d = replay.decode(raw)
    blk = d.data_blocks[2]
    t = replay.decode(raw[:blk.offset + 100])
    assert "truncated" in t.stop and t.n == sum(b.n_ticks for b in d.data_blocks[:2])
    end = d.blocks[-1]
    assert end.type == replay.T_END
    t = replay.decode(raw[:end.offset])
    assert "no END block" in t.stop and t.n == d.n
    with pytest.raises(replay.DumpError, match="truncated|too short"):
        replay.decode(raw[:100])
    with pytest.raises(replay.DumpError, match="bad magic"):
        replay.decode(b"\0" * 64)


def test_ring_wrap_restarts_from_a_snapshot(tools, tmp_path):
    # The ring size decides whether the oldest retained block begins exactly at a snapshot (then
    # the replay cannot show a restart from a later one): 30000 did once hf_flight_t grew (the
    # ext_* fields), 31000 did once a block's reserved room grew (the deferred seal); 32000 keeps
    # ~500 ticks before the first retained snapshot (measured: first tick 2766, restart 3275)
    s = m4.plant_stream(tmp_path / "s.bin", seconds=12, ring_bytes=32000, snapshot_every=4, record=tmp_path / "w.bin")
    d = replay.decode(tmp_path / "w.bin")
    assert d.stop is None and d.first_tick > 0 and d.end["evicted_blocks"] > 0
    assert d.first_tick + d.n == s.n
    rp = replay.verify_digests(replay.replay(d))
    assert rp.from_snapshot and rp.start_tick > d.first_tick
    # every block from the restart on is checked (a snapshot is copied a few ticks after the close
    # that reserved it: the block it lies in is only partly re-run, and not checked)
    after = [b for b in d.data_blocks if b.first_tick >= rp.start_tick]
    assert len(after) >= 2 and rp.digest_checked == len(after) and rp.digest_failed == []
    m4.plant_stream(tmp_path / "s2.bin", seconds=12, ring_bytes=30000, snapshot_every=0, record=tmp_path / "w2.bin")
    with pytest.raises(replay.DumpError, match="no snapshot"):
        replay.replay(replay.decode(tmp_path / "w2.bin"))


def test_off_grid_inputs_round_trip(tools, tmp_path):
    """streams.takeoff_hover_land makes float inputs that no driver would (not count * lsb): the
    recorder stores their bits (escapes), still lossless."""
    st = streams.takeoff_hover_land(seed=0, duration_s=6.0)
    from hoverfly import firmware

    s = m4.write_stream(tmp_path / "syn.bin", st.inputs, st.commands, firmware.default_params("hoverfly"))
    m4.host_record(s, tmp_path / "syn_rec.bin")
    d = replay.decode(tmp_path / "syn_rec.bin")
    assert d.stop is None
    for name in ("gyro_rads", "acc_ms2", "t_us", "imu_t_us"):
        assert np.array_equal(_bits(d.inputs[name]), _bits(s.inputs[name])), name
    tof = s.inputs["tof_new"].astype(bool)
    assert np.array_equal(_bits(d.inputs["tof_distance_m"][tof]), _bits(s.inputs["tof_distance_m"][tof]))
    rp = replay.verify_digests(replay.replay(d))
    assert rp.digest_failed == [] and rp.digest_checked > 0
    assert d.bytes_per_tick > 20  # raw float32 bits: the escape path really ran


def test_bytes_per_tick_goal(tools, tmp_path):
    """The issue's goal: at least 30 s of 480 Hz flight in 200 KB (bound 30 s, i.e. 14.2 bytes a
    tick). A 36 s flight (measured: 10.8 bytes a tick, ~39 s in 200 KB) must fit whole in the
    default 200 KB ring, no block evicted."""
    s = m4.plant_stream(tmp_path / "long.bin", seconds=36, vibration=1.0, record=tmp_path / "long_rec.bin")
    d = replay.decode(tmp_path / "long_rec.bin")
    assert d.stop is None and d.n == s.n
    params_block = len(d.blocks[0].payload) + 16
    per_tick = (d.bytes_total - params_block) / d.n
    seconds_200k = (200 * 1024 - params_block) / per_tick / 480.0
    print(f"recorder: {per_tick:.2f} bytes/tick, {seconds_200k:.1f} s in 200 KB")
    assert per_tick <= 14.0
    assert seconds_200k >= 30.0


# --- the recorder through the binding, and `hoverfly fly --record` on the simulator ----------------


def _config(rc: m4.RecorderConfig) -> dict:
    keys = ("gyro_lsb_rads", "acc_lsb_ms2", "tof_lsb_m", "tick_us", "block_bytes", "block_ticks", "season",
            "snapshot_every", "snapshot_chunk")
    return {k: getattr(rc, k) for k in keys}


def test_binding_records_what_the_host_tool_records(flight):
    """firmware.record_stream (hf_flight_step + hf_recorder_log_tick in the binding) writes the same
    bytes as the host tool (and so as the M4, tests/test_m4.py) on the same stream."""
    from hoverfly import firmware

    s, path = flight
    dump = firmware.record_stream(s.params, s.inputs, s.commands, 200 * 1024, _config(s.recorder),
                                  start_event=0x4D340001)  # the host tool's (and the M4 ports') START
    a, b = replay.decode(dump), replay.decode(path)
    assert a.stop is None and a.n == s.n
    assert any(x.type == replay.T_SNAPSHOT for x in a.blocks)
    assert bytes(dump) == path.read_bytes()  # snapshots included: no padding garbage in hf_flight_t


def test_record_a_simulated_flight(tmp_path):
    """replay.record_flight (hoverfly fly --record): the dump of an onboard flight on the simulator
    replays to exactly what flew (every output on every tick), and --verify passes."""
    pytest.importorskip("hoverfly._sim")
    import sim_robot
    from hoverfly.sim import Simulator

    f = Simulator(sim_robot.robot(), seed=4).run("onboard", [(0.5, {"request": "takeoff", "target_m": [0, 0, 0.05]})],
                                                 4.0)
    info = replay.record_flight(f, tmp_path / "sim.rec")
    assert info["complete"] and info["ticks"] == len(f.time_s)
    assert info["config"]["gyro_lsb_rads"] == f.plant_params["imu_lsb_gyro_rads"]
    d = replay.decode(tmp_path / "sim.rec")
    rp = replay.verify_digests(replay.replay(d))
    assert rp.digest_checked > 0 and rp.digest_failed == []
    for name in ("amplitude_v", "lift_n", "phase_rad", "mode", "drive_enabled"):
        assert np.array_equal(rp.result[name], f.outputs[name]), name
    assert f.mode.max() == 2  # it flew
    # the same flight with the samples as a board's driver makes them: the same flight software
    # on floats that differ in the last bit, and fewer escapes
    info2 = replay.record_flight(f, tmp_path / "drv.rec", driver_floats=True)
    assert info2["complete"] and info2["bytes_per_tick"] <= info["bytes_per_tick"]


def test_cli_fly_record(tmp_path):
    pytest.importorskip("hoverfly._sim")
    out = tmp_path / "hover.rec"
    r = subprocess.run([sys.executable, "-m", "hoverfly", "fly", "hover_5cm", "--short", "--computer", "onboard",
                        "--record", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "flight recorder dump" in r.stderr and out.exists()
    assert not list(tmp_path.glob("*.tmp"))  # written atomically: no temporary file left
    r = subprocess.run([sys.executable, "-m", "hoverfly", "replay", str(out), "--verify"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit-identical" in r.stdout
