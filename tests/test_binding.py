"""Tests of the binding (hoverfly._core, hoverfly.firmware) that do not depend on what the
algorithms compute: tables, parameter handling, calibration blobs, run() shapes and errors."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import hoverfly
from hoverfly import _core, firmware
from hoverfly.firmware import Flight, make_params

STRUCTS = [_core.PARAMS, _core.INPUT, _core.COMMAND, _core.OUTPUT, _core.STATE]
TYPES = {"f32", "u32", "i32", "u16", "i16", "u8", "bool"}


def test_version():
    assert hoverfly.__version__ == "0.1.0"


@pytest.mark.parametrize("sid", STRUCTS)
def test_field_tables(sid):
    table = _core.fields(sid)
    assert table, "empty table"
    names = [name for name, _, _ in table]
    assert len(names) == len(set(names)), "names must be unique"
    for name, type_name, count in table:
        assert isinstance(name, str) and name
        assert type_name in TYPES
        assert count >= 1
    assert _core.struct_size(sid) > 0


def test_unknown_struct_id():
    with pytest.raises(ValueError, match="struct id"):
        _core.fields(99)


def test_table_contents():
    params = dict((n, (t, c)) for n, t, c in _core.fields(_core.PARAMS))
    assert params["attitude.kp"] == ("f32", 1)
    assert params["cal.lift_table_v"][1] == params["cal.lift_table_n"][1] > 1
    assert all(t == "f32" for t, _ in params.values())
    state = dict((n, (t, c)) for n, t, c in _core.fields(_core.STATE))
    assert state["att.q"] == ("f32", 4)
    assert state["att.rate_rads"] == ("f32", 3)
    assert not any(n.startswith("params") or ".p." in n for n in state)
    inputs = dict((n, (t, c)) for n, t, c in _core.fields(_core.INPUT))
    assert inputs["gyro_rads"] == ("f32", 3)
    assert inputs["flow_dx"] == ("i16", 1)


def test_columns():
    cols = firmware.input_columns()
    assert "gyro_rads[0]" in cols and "gyro_rads[2]" in cols and "t_us" in cols
    assert len(cols) == sum(c for _, _, c in _core.fields(_core.INPUT))
    assert len(set(cols)) == len(cols)
    cmd = firmware.command_columns()
    assert len(cmd) == sum(c for _, _, c in _core.fields(_core.COMMAND))
    assert "target_m[2]" in cmd


@pytest.mark.parametrize("stack", ["paper", "hoverfly"])
def test_default_params(stack):
    p = firmware.default_params(stack)
    table = _core.fields(_core.PARAMS)
    assert list(p) == [n for n, _, _ in table]
    for name, _, count in table:
        if count == 1:
            assert isinstance(p[name], float)
        else:
            assert isinstance(p[name], list) and len(p[name]) == count
    assert p["stack"] == float(firmware.STACKS[stack])


def test_default_params_bad_stack():
    with pytest.raises(ValueError, match="stack"):
        firmware.default_params("nope")
    with pytest.raises(ValueError, match="stack"):
        _core.default_params(7)


def test_flight_accepts_defaults_and_keeps_them():
    for stack in ("paper", "hoverfly"):
        p = make_params(stack, {})
        f = Flight(p)
        assert f.params == p  # float32 values survive the round trip exactly
        assert f.get("params.attitude.kp") == p["attitude.kp"]


def test_make_params_overrides():
    p = make_params("hoverfly", {"attitude.kp": 1.5, "tof.lever_m": [0.0, 0.0, -0.01]})
    assert p["attitude.kp"] == 1.5
    assert p["tof.lever_m"] == [0.0, 0.0, -0.01]
    with pytest.raises(KeyError, match="attitude.kpp"):
        make_params("hoverfly", {"attitude.kpp": 1.0})
    with pytest.raises(ValueError, match="tof.lever_m"):
        make_params("hoverfly", {"tof.lever_m": [1.0, 2.0]})


def test_flight_rejects_unknown_missing_and_wrong_length():
    p = make_params("hoverfly", {})
    bad = dict(p, **{"no.such.param": 1.0})
    with pytest.raises((KeyError, ValueError), match="no.such.param"):
        _core.Flight(bad)
    missing = dict(p)
    del missing["attitude.ki"]
    with pytest.raises(KeyError, match="attitude.ki"):
        _core.Flight(missing)
    wrong = dict(p, **{"allocate.module_x_m": [0.0, 1.0]})
    n = len(p["allocate.module_x_m"])
    with pytest.raises(ValueError, match=rf"allocate\.module_x_m.*expected {n} values, got 2"):
        _core.Flight(wrong)
    with pytest.raises(ValueError, match="attitude.kp"):
        _core.Flight(dict(p, **{"attitude.kp": "fast"}))


def test_2d_param_accepts_flat_or_nested():
    p = make_params("hoverfly", {})
    flat = p["cal.lift_table_v"]
    nested = np.asarray(flat).reshape(4, -1).tolist()  # HF_NUM_MODULES rows
    f = Flight(dict(p, **{"cal.lift_table_v": nested}))
    assert f.params["cal.lift_table_v"] == flat


def test_step_and_get():
    f = Flight(make_params("hoverfly", {}))
    out = f.step({"t_us": 0, "imu_new": 1, "acc_ms2": [0.0, 0.0, 9.80665]}, {"fresh": 1})
    assert set(out) == {n for n, _, _ in _core.fields(_core.OUTPUT)}
    for name, _, count in _core.fields(_core.OUTPUT):
        assert isinstance(out[name], float) if count == 1 else len(out[name]) == count
    q = f.get("att.q")
    assert isinstance(q, list) and len(q) == 4
    assert isinstance(f.get("ticks"), float)
    with pytest.raises(KeyError, match="no_such_state"):
        f.get("no_such_state")
    with pytest.raises(ValueError, match="bogus"):
        f.step({"bogus": 1.0})
    with pytest.raises(ValueError, match="gyro_rads"):
        f.step({"gyro_rads": [1.0, 2.0]})


def test_reset_reinitialises():
    f = Flight(make_params("hoverfly", {}))
    for k in range(5):
        f.step({"t_us": k * 2083, "imu_new": 1, "imu_t_us": k * 2083, "acc_ms2": [0, 0, 9.8]})
    f.reset()
    f2 = Flight(make_params("hoverfly", {}))
    for name, _, _ in _core.fields(_core.STATE):
        a, b = f.get(name), f2.get(name)
        assert a == b or (a != a and b != b), name  # NaN-tolerant


def _inputs(n):
    t = np.arange(n) * 2083.0
    acc = np.tile([0.0, 0.0, 9.80665], (n, 1))
    return {"t_us": t, "imu_new": 1, "imu_t_us": t, "acc_ms2": acc, "gyro_rads[2]": np.zeros(n)}


def test_run_shapes():
    n = 50
    f = Flight(make_params("hoverfly", {}))
    res = f.run(_inputs(n), {"fresh": np.ones(n)}, record=["att.q", "ticks", "fault"])
    for name, _, count in _core.fields(_core.OUTPUT):
        assert res[name].dtype == np.float64
        assert res[name].shape == ((n,) if count == 1 else (n, count)), name
    assert res["att.q"].shape == (n, 4)
    assert res["ticks"].shape == (n,)
    assert "state.fault" in res  # shares its name with the output field "fault"
    assert res["fault"].shape == (n,)


def test_run_matches_step():
    n = 40
    params = make_params("hoverfly", {})
    a, b = Flight(params), Flight(params)
    inputs = _inputs(n)
    res = a.run(inputs, None, record=["att.q", "ticks"])
    x, _ = firmware._matrix(_core.INPUT, inputs, "inputs", None)
    cols = firmware.input_columns()
    for k in range(n):
        row = {}
        for name, _, count in _core.fields(_core.INPUT):
            if count == 1:
                row[name] = x[k, cols.index(name)]
            else:
                i = cols.index(f"{name}[0]")
                row[name] = list(x[k, i : i + count])
        out = b.step(row)
        assert out["phase_rad"] == res["phase_rad"][k] or math.isnan(out["phase_rad"])
        assert b.get("att.q") == list(res["att.q"][k])
    assert res["ticks"][-1] == b.get("ticks")


def test_core_run_validates_shapes():
    f = _core.Flight(make_params("hoverfly", {}))
    n_in, n_cmd = len(firmware.input_columns()), len(firmware.command_columns())
    ok_in, ok_cmd = np.zeros((3, n_in)), np.zeros((3, n_cmd))
    assert f.run(ok_in, ok_cmd, [])["lift_n"].shape[0] == 3
    with pytest.raises(ValueError, match=rf"inputs must have shape \(N, {n_in}\)"):
        f.run(np.zeros((3, n_in + 1)), ok_cmd, [])
    with pytest.raises(ValueError, match="inputs must have shape"):
        f.run(np.zeros(n_in), ok_cmd, [])
    with pytest.raises(ValueError, match=rf"commands must have shape \(N, {n_cmd}\)"):
        f.run(ok_in, np.zeros((3, 2)), [])
    with pytest.raises(ValueError, match="3 rows but commands has 4"):
        f.run(ok_in, np.zeros((4, n_cmd)), [])
    with pytest.raises(KeyError, match="nope"):
        f.run(ok_in, ok_cmd, ["nope"])
    empty = f.run(np.zeros((0, n_in)), np.zeros((0, n_cmd)), ["att.q"])
    assert empty["att.q"].shape == (0, 4)
    # non-contiguous / other dtypes are converted
    res = f.run(np.zeros((n_in, 3), dtype=np.float32).T, ok_cmd, [])
    assert res["phase_rad"].shape == (3,)


def test_wrapper_run_validates():
    f = Flight(make_params("hoverfly", {}))
    with pytest.raises(ValueError, match="rows"):
        f.run({"t_us": np.zeros(5), "acc_ms2": np.zeros((4, 3))})
    with pytest.raises(ValueError, match=r"expected shape \(5, 3\)"):
        f.run({"t_us": np.zeros(5), "acc_ms2": np.zeros((5, 2))})
    with pytest.raises(KeyError, match="gyro_rad"):
        f.run({"gyro_rad": np.zeros((5, 3))})
    with pytest.raises(ValueError, match="cannot tell N"):
        f.run({"imu_new": 1})
    with pytest.raises(ValueError, match="rows"):
        f.run({"t_us": np.zeros(5)}, {"fresh": np.ones(6)})


def _cal():
    p = make_params("hoverfly", {})
    return {k[4:]: v for k, v in p.items() if k.startswith("cal.")}


def test_calibration_round_trip():
    cal = _cal()
    blob = firmware.calibration_pack(cal)
    assert isinstance(blob, bytes)
    assert len(blob) == _core.calibration_blob_size()
    assert blob[:4] == b"HFCL"
    assert firmware.calibration_unpack(blob) == cal
    cal2 = dict(cal, tof_offset_m=0.0125)
    assert firmware.calibration_unpack(firmware.calibration_pack(cal2))["tof_offset_m"] == pytest.approx(0.0125)


def test_calibration_errors():
    cal = _cal()
    blob = bytearray(firmware.calibration_pack(cal))
    corrupt = bytearray(blob)
    corrupt[12] ^= 0x01  # a payload byte
    with pytest.raises(ValueError, match="CRC"):
        firmware.calibration_unpack(bytes(corrupt))
    with pytest.raises(ValueError, match="length"):
        firmware.calibration_unpack(bytes(blob[:-1]))
    bad_magic = bytearray(blob)
    bad_magic[0] = ord("X")
    with pytest.raises(ValueError, match="magic"):
        firmware.calibration_unpack(bytes(bad_magic))
    with pytest.raises(KeyError, match="tof_offset_m"):
        firmware.calibration_pack({k: v for k, v in cal.items() if k != "tof_offset_m"})
    with pytest.raises(ValueError, match="nonsense"):
        firmware.calibration_pack(dict(cal, nonsense=1.0))


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "hoverfly", *args], capture_output=True, text=True, cwd=os.path.dirname(__file__)
    )


def test_cli():
    r = _cli("version")
    assert r.returncode == 0 and "0.1.0" in r.stdout
    r = _cli("params", "--stack", "paper")
    assert r.returncode == 0 and "attitude.kp" in r.stdout
    r = _cli("params", "--json")
    import json

    data = json.loads(r.stdout)
    assert set(data) == set(firmware.default_params("hoverfly"))
    r = _cli("params", "--stack", "nope")
    assert r.returncode != 0 and r.stderr.count("\n") == 1 and "nope" in r.stderr


def test_batch_rows_must_match():
    """Inputs and commands go tick for tick: a row-count mismatch is one clear ValueError naming
    both counts (the binding's shared row check), never a read past the shorter array."""
    core = _core.Flight(dict(make_params("hoverfly", {})))
    ni, nc = len(firmware.input_columns()), len(firmware.command_columns())
    with pytest.raises(ValueError, match="inputs has 5 rows but commands has 4"):
        core.run(np.zeros((5, ni)), np.zeros((4, nc)), [])
