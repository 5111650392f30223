"""The float64 twin (hoverfly.reference) against the C flight software (hoverfly.firmware), on the
same open-loop sensor streams (hoverfly.streams.takeoff_hover_land), both stacks, two seeds.

What "agree" means here: the twin runs the same algorithms in double precision, so the only
differences are the C code's float32 rounding (about 6e-8 relative per operation), carried
through filters that forget it (Mahony, the two Kalman filters, the loops are all contracting)
and summed over 3841 ticks. Each bound below is ~5-20x the largest difference measured over both
stacks and both seeds (noted as "measured"), and test_bounds_catch_a_real_difference checks that
a 1 % change of one parameter in the twin breaks at least one of them. Discrete decisions (mode,
gating, lift-off, lateral engagement, saturation flags, counters) must be identical on every tick,
transitions included (the seeds are chosen so that no threshold comparison is near a tie, see
SEEDS; the clock offset of streams.takeoff_hover_land keeps the 1 s timers off tick boundaries).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

fw = pytest.importorskip("hoverfly.firmware")  # the compiled binding (make build)
import hoverfly.reference as ref  # noqa: E402
from hoverfly import streams  # noqa: E402
from hoverfly.reference import calibration as ref_cal  # noqa: E402
from hoverfly.reference import hf_math  # noqa: E402

STACKS = ["paper", "hoverfly"]
# Seeds whose continuous-valued decisions stay far from a tie: at every threshold crossing the C
# value is at least ~40x the C-twin difference away from the threshold (tightest: |zdot| vs
# commander.land_detect_speed_ms at 2.5e-5 m/s, hoverfly stack seed 0, against 6e-7 m/s). Seed 1
# would be a poor choice: paper stack |zdot| passes 0.03 m/s at 8e-7 from the threshold, a tie
# the two implementations could resolve one tick apart without either being wrong.
SEEDS = [0, 3]

# (field, columns, absolute bound) — continuous quantities, compared on every tick; the comment
# above each says why that bound.
ALL = slice(None)
CONTINUOUS = [
    # float32 quaternion (ulp 6e-8) through the Mahony filter; yaw is integrated gyro (no
    # magnetometer), so its rounding is never corrected and walks: measured 5e-7 after 8 s;
    # attitude.kp*1.01 moves q by 1.5e-5
    ("att.q", ALL, 3e-6),
    # the integral bias is a slow sum of ki*w*e*dt in float32; measured 2.5e-8; attitude.ki*1.01 moves it ~4e-6
    ("att.bias_int_rads", ALL, 2e-7),
    # roll/pitch of q_thrust, held by the accelerometer correction (C: float32 atan2/asin polynomials,
    # 2e-7 rad); measured 2.6e-7 rad
    ("euler_rad", slice(0, 2), 1.5e-6),
    # yaw: the uncorrected random walk above, measured 1.0e-6 rad
    ("euler_rad", slice(2, 3), 6e-6),
    # altitude KF state in float32 (ulp 4e-9 at 5 cm); measured 3.3e-8 m
    ("alt.z_m", ALL, 2e-7),
    # its rate absorbs the float32 thrust/tilt process input each tick; measured 6.3e-7 m/s
    ("alt.zdot_ms", ALL, 5e-6),
    # lateral KF from integer flow counts and float32 gyro, in a world frame that carries the yaw
    # walk; measured 4.6e-8 m/s
    ("lat.v_ms", ALL, 3e-7),
    # the tilt-bias states (hoverfly stack): a sum of small float32 gain x innovation terms over
    # ~1000 flow updates, never re-anchored; measured 4.5e-6 m/s^2 (seed 3) of ~0.1 m/s^2
    ("lat.bias_ms2", ALL, 3e-5),
    # plain integration of that velocity; measured 5.6e-8 m
    ("lat.pos_m", ALL, 3e-7),
    # setpoint: float32 min-jerk climb and the land descent summed tick by tick; measured 2.4e-7 m
    ("cmd.sp.pos_m", ALL, 2e-6),
    # m*(a_des + g) . R e_z with float32 gains and estimate; measured 1.4e-8 N
    ("pos_ctl.thrust_n", ALL, 1e-7),
    # allocation M^-1 [T, tau] in float32; measured 5.9e-9 N (hover lift per module ~3.2e-3 N)
    ("alloc.lift_n", ALL, 5e-8),
    # drive amplitude: the lift error times the table slope (~2e5 V/N); measured 5.5e-4 V of ~850 V
    ("drive.amplitude_v", ALL, 5e-3),
    ("amplitude_v", ALL, 5e-3),
    ("offset_v", ALL, 5e-3),
    # module lifts as output (clamped copies of alloc.lift_n)
    ("lift_n", ALL, 5e-8),
]
# A pure float32 accumulator (phase += 2 pi f dt, wrapped): its error grows linearly, ~8e-5 rad/s
# here; measured 6.8e-4 rad over 8 s. Compared on the circle (a wrap may fall one tick apart).
PHASE_BOUND = 5e-3

# Discrete state: identical on every tick.
DISCRETE = [
    "mode", "fault", "drive_enabled", "cmd.mode", "cmd.activity", "cmd.airborne", "cmd.lateral_engaged",
    "cmd.link_hold", "cmd.takeoff_aborts", "alt.accepted", "alt.rejected", "alt.surface_steps", "alt.valid",
    "alt.last_status", "tof_meas.status", "lat.accepted", "lat.rejected", "lat.valid", "lat.last_status",
    "flow_meas.status", "flow_meas.bound_axes", "pos_ctl.saturated", "alloc.saturation", "alloc.ok", "att.rejected_samples",
    "att.initialized", "gyro_hist.head", "gyro_hist.count", "gyro_hist.t_us", "nonfinite_inputs", "ticks",
    "last_t_us", "last_flow_t_us",
]

RECORD = sorted({name for name, _, _ in CONTINUOUS if "." in name or name == "euler_rad"} |
                {name for name in DISCRETE if name not in ("mode", "fault", "drive_enabled")})


def _circular(a, b):
    d = np.abs(np.asarray(a) - np.asarray(b)) % (2 * np.pi)
    return np.minimum(d, 2 * np.pi - d)


def violations(c: dict, r: dict, scale: float = 1.0) -> list[str]:
    """Every bound (times scale) the twin run r breaks against the C run c (empty: they agree)."""
    bad = []
    for name, cols, bound in CONTINUOUS:
        bound *= scale
        a, b = np.asarray(c[name]), np.asarray(r[name])
        if a.ndim == 2:
            a, b = a[:, cols], b[:, cols]
        d = float(np.max(np.abs(a - b)))
        if not d <= bound:
            label = name if cols == ALL else f"{name}[{cols.start}:{cols.stop}]"
            bad.append(f"{label}: max |C - twin| = {d:.3g} > {bound:g}")
    d = float(np.max(_circular(c["phase_rad"], r["phase_rad"])))
    if not d <= PHASE_BOUND:  # not scaled: the accumulator does not see the flight
        bad.append(f"phase_rad: max circular |C - twin| = {d:.3g} > {PHASE_BOUND:g}")
    for name in DISCRETE:
        ne = np.nonzero(np.any(np.asarray(c[name] != r[name]).reshape(len(c[name]), -1), axis=1))[0]
        if len(ne):
            bad.append(f"{name}: differs on {len(ne)} ticks, first at tick {ne[0]} "
                       f"(C {c[name][ne[0]]}, twin {r[name][ne[0]]})")
    return bad


# flight.c plan_item: a latched request runs within HF_WAIT_REQUEST (2) ticks plus one for each
# changed command in a row (up to 2: the request and its clearing), behind the items that waited
# their own limit first (a flow frame's three steps, the commander): at most 8 ticks, 17 ms
REQUEST_WAIT_MAX = 2 + 2 + 3 + 1


@pytest.fixture(scope="module")
def runs():
    """(stack, seed) -> (streams, params, C run, twin run), computed once."""
    cache = {}

    def get(stack, seed):
        if (stack, seed) not in cache:
            params = fw.default_params(stack)
            s = streams.takeoff_hover_land(seed, params=params)
            c = fw.Flight(params).run(s.inputs, s.commands, RECORD)
            r = ref.Flight(params).run(s.inputs, s.commands, RECORD)
            cache[stack, seed] = (s, params, c, r)
        return cache[stack, seed]

    return get


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("stack", STACKS)
def test_twin_agrees_with_c(runs, stack, seed):
    s, _, c, r = runs(stack, seed)
    assert violations(c, r) == []
    # the scenario went through the whole state machine: DISARMED, TAKEOFF, FLYING, LANDING, LANDED
    changes = np.nonzero(np.diff(c["mode"]))[0] + 1
    assert [int(c["mode"][k]) for k in changes] == [1, 2, 3, 4]
    # on the request's tick, or (the budgeted schedule latches a request for a tick with room)
    # within its bounded wait (REQUEST_WAIT_MAX)
    lag = REQUEST_WAIT_MAX if stack == "hoverfly" else 0
    assert 0 <= changes[0] - s.truth["takeoff_tick"] <= lag and 0 <= changes[2] - s.truth["land_tick"] <= lag
    # ... and the filters worked on real data: hundreds of accepted ToF and flow samples
    assert c["alt.accepted"][-1] > 100 and c["lat.accepted"][-1] > 300
    assert not np.any(c["fault"])


@pytest.mark.parametrize("stack", STACKS)
def test_every_state_field_is_mirrored(stack):
    """All of the binding's STATE table exists in the twin, with the same shape; integers and
    flags are identical, floats agree to 2e-4 of the field's range (the loosest are the float32
    time accumulators, time_s and t_activity_s: measured 4e-5 of their range)."""
    params = fw.default_params(stack)
    s = streams.takeoff_hover_land(0, params=params)
    names = [name for name, _, _ in fw.fields("state")]
    types = {name: t for name, t, _ in fw.fields("state")}
    c = fw.Flight(params).run(s.inputs, s.commands, names)
    r = ref.Flight(params).run(s.inputs, s.commands, names)
    assert set(r) == set(c)
    bad = []
    for key in c:
        name = key[6:] if key.startswith("state.") else key
        assert r[key].shape == c[key].shape, key
        kind = types.get(name, "f32" if key in ("amplitude_v", "offset_v", "phase_rad", "lift_n") else "u8")
        if name in ("phase_rad", "drive.phase_rad"):
            d, bound = float(np.max(_circular(c[key], r[key]))), PHASE_BOUND
        elif kind == "f32":
            d, bound = float(np.max(np.abs(c[key] - r[key]))), 2e-4 * float(np.max(np.abs(c[key]))) + 1e-12
        else:
            d, bound = float(np.max(np.abs(c[key] - r[key]))), 0.0
        if not d <= bound:
            bad.append(f"{key}: {d:.3g} > {bound:.3g}")
    assert bad == []


def _exercise_commands(s: streams.Streams) -> dict:
    """The scenario's commands plus goto, the three trajectories, operator rates, a 0.6 s link
    loss (hold after link_hold_s) and a hold: every setpoint path of the commander."""
    t = s.truth["t_s"]
    n = len(t)
    c = {k: np.array(v, dtype=float) for k, v in s.commands.items()}
    c.update({"target_yaw_rad": np.zeros(n), "traj_kind": np.zeros(n), "traj_period_s": np.zeros(n),
              "traj_transition_s": np.zeros(n), "traj_yaw_per_rev": np.zeros(n),
              "traj_a_m": np.zeros((n, 3)), "traj_b_m": np.zeros((n, 3)), "rate": np.zeros((n, 4))})

    def at(ts):
        return int(np.searchsorted(t, ts))

    k = at(1.8)  # HF_REQ_GOTO
    c["request"][k], c["target_m"][k], c["target_yaw_rad"][k] = 5, [0.01, -0.005, 0.055], 0.2
    k = at(2.6)  # HF_REQ_TRAJECTORY: circle with yaw
    c["request"][k], c["traj_kind"][k], c["traj_b_m"][k] = 6, 2, [0.01, 0.01, 0.0]
    c["traj_period_s"][k], c["traj_yaw_per_rev"][k] = 1.5, 1.0
    k = at(3.4)  # figure eight
    c["request"][k], c["traj_kind"][k], c["traj_b_m"][k], c["traj_period_s"][k] = 6, 1, [0.01, 0.0, 0.006], 1.2
    k = at(4.0)  # two setpoints
    c["request"][k], c["traj_kind"][k], c["traj_b_m"][k] = 6, 0, [0.01, 0.0, 0.005]
    c["traj_period_s"][k], c["traj_transition_s"][k] = 0.8, 0.2
    k = at(4.6)  # HF_REQ_OPERATOR
    c["request"][k], c["rate"][k] = 7, [0.02, -0.01, 0.01, 0.5]
    c["fresh"][at(4.8):at(5.4)] = 0.0  # link lost: the setpoint freezes after link_hold_s
    c["request"][at(5.45)] = 4  # HF_REQ_HOLD
    return c


# Limits low enough that the position loop saturates (integrators freeze) and the allocation
# moves the collective and scales yaw for a good part of the flight.
TIGHT_LIMITS = {"allocate.max_lift_n": 0.0034, "position.max_accel_xy_ms2": 0.3, "position.max_tilt_rad": 0.03,
                "attitude_control.max_torque_rp_nm": 3e-6, "position.max_accel_z_ms2": 1.0}


@pytest.mark.parametrize("limits", ["default", "tight"])
@pytest.mark.parametrize("stack", STACKS)
def test_twin_agrees_on_every_command_path(stack, limits):
    params = fw.default_params(stack)
    if limits == "tight":
        params.update(TIGHT_LIMITS)
    s = streams.takeoff_hover_land(0, params=params)
    commands = _exercise_commands(s)
    c = fw.Flight(params).run(s.inputs, commands, RECORD + ["cmd.sp.yaw_rad", "cmd.sp.vel_ms", "pos_ctl.integral"])
    r = ref.Flight(params).run(s.inputs, commands, RECORD + ["cmd.sp.yaw_rad", "cmd.sp.vel_ms", "pos_ctl.integral"])
    # The setpoint now runs away from the (open-loop) truth: larger errors, thrust transients and
    # saturation carry proportionally larger float32 rounding (measured up to 2.5x the hover's
    # differences, e.g. amplitudes 1.6e-3 V, height 8.2e-8 m), so the hover bounds count 4x here.
    assert violations(c, r, scale=4.0) == []
    # trajectories and the operator yaw rate moved the yaw setpoint (float32 sin/cos/wrap: 2e-6 rad)
    assert np.max(np.abs(c["cmd.sp.yaw_rad"])) > 0.1
    assert np.max(np.abs(c["cmd.sp.yaw_rad"] - r["cmd.sp.yaw_rad"])) < 2e-5
    assert np.max(np.abs(c["cmd.sp.vel_ms"] - r["cmd.sp.vel_ms"])) < 2e-6  # measured 2.7e-7 m/s
    assert np.max(np.abs(c["pos_ctl.integral"] - r["pos_ctl.integral"])) < 1e-4  # measured 7e-6 m/s^2
    activities = set(np.unique(c["cmd.activity"]).astype(int))
    assert {1, 2, 4, 5, 6, 7} <= activities and np.any(c["cmd.link_hold"])
    if limits == "tight":
        assert np.mean(c["pos_ctl.saturated"]) > 0.2 and set(np.unique(c["alloc.saturation"])) >= {4, 5}


# A 1 % change of one parameter in the twin only (the kind of slip a port makes): the bounds
# above must notice every one of them.
PERTURBATIONS = [
    ("paper", "attitude.kp"), ("hoverfly", "attitude.kp"), ("hoverfly", "attitude.ki"),
    ("hoverfly", "attitude.acc_lpf_hz"), ("paper", "position.kp_z"), ("hoverfly", "position.kd_xy"),
    ("paper", "altitude.accel_noise_ms2"), ("hoverfly", "tof.noise_m"), ("paper", "lateral.accel_noise_ms2"),
    ("hoverfly", "lateral.drag_per_s"), ("hoverfly", "flow.latency_s"), ("paper", "flow.noise_rads"),
    ("hoverfly", "attitude_control.k_att_rp"),
]


@pytest.mark.parametrize("stack,key", PERTURBATIONS)
def test_bounds_catch_a_real_difference(runs, stack, key):
    s, params, c, _ = runs(stack, 0)
    perturbed = dict(params)
    perturbed[key] = params[key] * 1.01
    r = ref.Flight(perturbed).run(s.inputs, s.commands, RECORD)
    assert violations(c, r), f"{key} * 1.01 in the twin went unnoticed"


def test_timestamps_wrap(runs):
    """uint32 microseconds wrap every 71.6 min: the same flight starting 2 s before the wrap gives
    the same result, bit for bit, in the C code and in the twin (only (int32_t)(a - b) differences
    of timestamps are used), and the two still agree."""
    s, params, c, r = runs("hoverfly", 0)
    t0 = (1 << 32) - 2_000_000
    w = streams.takeoff_hover_land(0, params=params,
                                   config=dataclasses.replace(s.config, t0_us=t0))
    assert w.inputs["t_us"][0] == t0 and w.inputs["t_us"][-1] < 10_000_000  # it did wrap
    times = {"last_t_us", "last_flow_t_us", "gyro_hist.t_us"}
    cw = fw.Flight(params).run(w.inputs, w.commands, RECORD)
    rw = ref.Flight(params).run(w.inputs, w.commands, RECORD)
    for key in c:
        if key not in times:
            np.testing.assert_array_equal(cw[key], c[key], err_msg=f"C, {key}")
            np.testing.assert_array_equal(rw[key], r[key], err_msg=f"twin, {key}")
    assert violations(cw, rw) == []


def test_twin_defaults_come_from_the_c_code():
    for stack in STACKS:
        expected = fw.default_params(stack)
        assert ref.Flight(stack=stack).params == expected
        assert ref.default_params(stack) == expected
    # a partial dict is completed from the C defaults of its stack
    f = ref.Flight({"stack": 0.0, "attitude.kp": 2.0})
    assert f.p.attitude.kp == 2.0 and f.p.flow.use_window == fw.default_params("paper")["flow.use_window"]


def test_step_matches_run():
    """The dict-per-tick API gives what run() gives, in the twin and against the C step."""
    params = fw.default_params("hoverfly")
    s = streams.takeoff_hover_land(1, duration_s=5.0, params=params)
    n = 1500  # through take-off into the hover
    ins = {k: v[:n] for k, v in s.inputs.items()}
    cmds = {k: v[:n] for k, v in s.commands.items()}
    batch = ref.Flight(params).run(ins, cmds, ["alt.z_m"])
    f, c = ref.Flight(params), fw.Flight(params)
    for k in range(n):
        tick_in = {key: v[k] for key, v in ins.items()}
        tick_cmd = {key: v[k] for key, v in cmds.items()}
        out, out_c = f.step(tick_in, tick_cmd), c.step(tick_in, tick_cmd)
        assert out["mode"] == batch["mode"][k] == out_c["mode"]
        assert out["amplitude_v"] == batch["amplitude_v"][k].tolist()
        np.testing.assert_allclose(out["amplitude_v"], out_c["amplitude_v"], rtol=0, atol=5e-3)
    assert f.get("alt.z_m") == batch["alt.z_m"][-1]
    assert abs(f.get("alt.z_m") - c.get("alt.z_m")) < 2e-7


@pytest.mark.parametrize("change", [
    {}, {"gyro_bias_rads": [0.6, 0.0, 0.0]}, {"torque_trim_nm": [0.0, 0.0, 2e-3]}, {"trim_roll_rad": 0.36},
    {"flow_sign_x": 0.5}, {"flow_swap_xy": 1.0}, {"flow_rad_per_count": 0.2}, {"tof_offset_m": -0.2},
    {"lift_table_v": [400.0] * 32}, {"lift_table_n": [0.001] * 32},
    {"lift_table_n": [0.0, 0.002, 0.001, 0.003, 0.004, 0.005, 0.006, 0.007] * 4},
    # exactly at the float32 bound 1e-3f (inside in C: the twin compares against the same float32)
    {"torque_trim_nm": [float(np.float32(1e-3)), 0.0, 0.0]},
    {"torque_trim_nm": [float(np.nextafter(np.float32(1e-3), np.float32(1))), 0.0, 0.0]},
])
def test_calibration_validation_matches_c(change):
    params = fw.default_params("hoverfly")
    cal = {k[4:]: v for k, v in params.items() if k.startswith("cal.")}
    cal.update(change)
    try:
        fw.calibration_pack(cal)  # the binding validates (hf_calibration_validate) before packing
        c_ok = True
    except ValueError:
        c_ok = False
    twin = ref_cal.validate(ref_cal.Calibration.from_flat({"cal." + k: v for k, v in cal.items()}))
    assert (twin == ref_cal.CAL_OK) == c_ok


def test_integer_time_helpers():
    assert hf_math.i32_diff(5, (1 << 32) - 5) == 10  # across the wrap
    assert hf_math.i32_diff((1 << 32) - 5, 5) == -10
    assert hf_math.us_diff_s(2083, 0) == pytest.approx(2083e-6)
    # (uint32_t)(x * 1e6f + 0.5f): rounded, so a product just below an integer still lands on it
    assert hf_math.seconds_to_us_round(float(np.float32(0.004))) == 4000
    assert hf_math.seconds_to_us_round(float(np.float32(0.0045))) == 4500
    assert hf_math.seconds_to_us_round(float(np.float32(0.0033333))) == 3333


def test_nonfinite_inputs_take_the_same_path():
    """NaN/inf sensor samples are rejected and counted the same way (attitude skips the IMU
    sample, the ToF measurement is rejected as a value), and the flight goes on identically."""
    params = fw.default_params("hoverfly")
    s = streams.takeoff_hover_land(0, params=params)
    ins = {k: np.array(v, copy=True) for k, v in s.inputs.items()}
    ins["gyro_rads"][300:303, 1] = np.nan  # during the climb
    ins["acc_ms2"][1000, 2] = np.inf       # in the hover
    k_tof = np.nonzero(ins["tof_new"])[0]
    ins["tof_distance_m"][k_tof[60]] = np.nan
    c = fw.Flight(params).run(ins, s.commands, RECORD)
    r = ref.Flight(params).run(ins, s.commands, RECORD)
    assert c["nonfinite_inputs"][-1] == 5 and c["att.rejected_samples"][-1] == 4
    assert violations(c, r) == []


def _with_external_pose(s, every: int = 2, lag_ticks: int = 2, noise_m: float = 2e-4, seed: int = 0):
    """s.inputs plus an external pose (ext_*) every `every` ticks, captured lag_ticks earlier: the
    truth's position (z from the floor) and attitude with a little noise."""
    inp = dict(s.inputs)
    n = len(inp["t_us"])
    rng = np.random.default_rng(seed)
    new = np.zeros(n, bool)
    new[lag_ticks::every] = True
    k = np.clip(np.arange(n) - lag_ticks, 0, n - 1)
    pos = np.asarray(s.truth["p_m"], float)[k].copy()
    pos[:, 2] -= s.config.floor_z
    pos += noise_m * rng.standard_normal(pos.shape)
    q = np.asarray(s.truth["q"], float)[k]
    inp["ext_new"] = new
    inp["ext_t_us"] = np.where(new, np.asarray(s.truth["t_us"])[k], 0).astype(np.uint32)
    inp["ext_pos_m"] = np.where(new[:, None], pos, 0.0).astype(np.float32)
    inp["ext_quat"] = np.where(new[:, None], q, 0.0).astype(np.float32)
    return inp


EXT_RECORD = sorted(set(RECORD) | {"nav.pos_m", "ext_pos_m", "ext_vel_ms", "ext_q_now", "ext_origin_m", "has_ext", "ext_t_us"})


@pytest.mark.parametrize("stack", STACKS)
def test_twin_agrees_with_c_on_external_pose(stack):
    """nav_source 1 (the controller on an external pose, flight.c): C and twin agree, the nav state
    is the external pose, and the estimators run as with nav_source 0."""
    params = dict(fw.default_params(stack))
    s = streams.takeoff_hover_land(0, params=params)
    inp = _with_external_pose(s)
    p1 = dict(params, nav_source=1.0)
    c = fw.Flight(p1).run(inp, s.commands, EXT_RECORD)
    r = ref.Flight(p1).run(inp, s.commands, EXT_RECORD)
    assert violations(c, r) == []
    for name in ("ext_pos_m", "ext_vel_ms", "ext_q_now", "ext_origin_m"):
        assert float(np.max(np.abs(np.asarray(c[name]) - np.asarray(r[name])))) < 1e-5, name
    assert np.array_equal(c["has_ext"], r["has_ext"]) and c["has_ext"][-1]
    # the controller's nav position is the external position, x/y relative to the take-off point
    k = len(c["ext_pos_m"]) - 1
    np.testing.assert_allclose(c["nav.pos_m"][k, :2], c["ext_pos_m"][k, :2] - c["ext_origin_m"][k], atol=1e-6)
    assert c["nav.pos_m"][k, 2] == pytest.approx(c["ext_pos_m"][k, 2], abs=1e-6)
    # the estimators run unchanged: the same estimator states as a nav_source 0 run (open loop:
    # the thrust commands differ, so compare only the attitude filter, which sees no thrust here)
    c0 = fw.Flight(params).run(inp, s.commands, EXT_RECORD)
    assert np.array_equal(c0["att.q"][: s.truth["takeoff_tick"]], c["att.q"][: s.truth["takeoff_tick"]])


@pytest.mark.parametrize("stack", STACKS)
def test_nav_source_0_ignores_the_external_pose(stack):
    """nav_source 0 (the default): an external pose in the input changes nothing the flight
    software does (only the ext_* state fields that keep it)."""
    params = fw.default_params(stack)
    s = streams.takeoff_hover_land(3, params=params)
    a = fw.Flight(params).run(s.inputs, s.commands, RECORD)
    b = fw.Flight(params).run(_with_external_pose(s), s.commands, RECORD)
    for name in a:
        assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), name


def test_twin_agrees_with_c_on_saturated_flow():
    """A clamped flow axis kept as a one-sided bound (flow.sat_frac, lateral.c's per-axis update):
    with the limit lowered to 0.3 rad/s the hover's flow crosses 0.85 x 0.3 on many frames, so the
    bound path runs often (> 30 frames, checked) under the same C-twin bounds as the hover."""
    params = dict(fw.default_params("hoverfly"), **{"flow.max_rate_rads": 0.3})
    s = streams.takeoff_hover_land(0, params=params)
    rec = sorted(set(RECORD) | {"flow_meas.bound_axes"})
    c = fw.Flight(params).run(s.inputs, s.commands, rec)
    r = ref.Flight(params).run(s.inputs, s.commands, rec)
    assert violations(c, r) == []
    assert np.array_equal(c["flow_meas.bound_axes"], r["flow_meas.bound_axes"])
    new_frame = np.r_[False, np.diff(c["lat.accepted"] + c["lat.rejected"]) > 0]
    assert np.sum(new_frame & (c["flow_meas.bound_axes"] != 0)) > 30
