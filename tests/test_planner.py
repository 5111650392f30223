"""The onboard planner (firmware/src/plan/planner.c) through hoverfly.planners.auto.AutoPlanner:
autonomous missions on randomized courses, the no-truth property, the Cortex-M0 build.

C unit tests of the algorithm on synthetic observations: firmware/tests/test_planner.c.
Measured figures (100-run batches, M0 instruction counts): docs/planner.md, bench/bench_planner_*.py.
"""
from __future__ import annotations

import math
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("hoverfly._planner")
from hoverfly import planner_m0  # noqa: E402
from hoverfly.mission import fly_batch, fly_mission  # noqa: E402
from hoverfly.planners.auto import AutoPlanner  # noqa: E402
from hoverfly.planners.base import OBSERVED_STATE, Observation, Planner  # noqa: E402


class _Recording(AutoPlanner):
    """AutoPlanner that also keeps every Observation it was given and every command it returned."""

    def __init__(self):
        super().__init__()
        self.observations, self.commands = [], []

    def reset(self, prior):
        super().reset(prior)
        self.observations, self.commands = [], []

    def update(self, obs):
        cmds = super().update(obs)
        self.observations.append(obs)
        self.commands.append(cmds)
        return cmds


@pytest.fixture(scope="module")
def mission():
    p = _Recording()
    r = fly_mission("course1", p, seed=0, duration_s=AutoPlanner.DURATION_S)
    return p, r


def test_contract():
    assert isinstance(AutoPlanner(), Planner)
    assert 1.0 <= AutoPlanner().rate_hz <= 2.0  # the paper's 1-2 Hz planner


def test_default_course_lands(mission):
    """The default course 1 (no randomization): on the head and still, within 2 cm of its centre
    (the goal's RMS bound; this one run is 1.1 cm)."""
    p, r = mission
    assert r.success, r.as_dict()
    assert r.landing_error_cm < 2.0
    assert p.state["phase"] == "done"


def test_raster_shifted_by_the_transit_lead(mission):
    """The raster is shifted along the way in by along_lead_fraction x the distance from where the
    transit starts to the prior (nav's lead over the transit, docs/planner.md "Drift"). Re-measured
    on the current hoverfly gains it is ~0 (-0.3 cm mean), so the default is 0 and the default
    mission's shift is 0 within 1 mm (float noise only). The shift itself: the same recorded
    observations up to the search, replayed into a planner with the earlier 0.04, give 4.0 cm,
    bound +-0.2 cm for where the transit starts (course 1's transit starts over the pad, nav within
    ~2 cm of the origin; the prior is 1.0 m away). The parameter only acts from the search on, so
    the replay up to there sees the commands the mission flew."""
    p, _r = mission
    assert p.params["along_lead_fraction"] == 0.0
    assert abs(p.state["lead_m"]) < 0.001, p.state["lead_m"]
    q = AutoPlanner({"along_lead_fraction": 0.04})
    q.reset(p.prior)
    for obs in p.observations:
        q.update(obs)
        if q.state["phase"] == "search":
            break
    assert q.state["phase"] == "search"
    assert abs(q.state["lead_m"] - 0.04) < 0.002, q.state["lead_m"]


def test_randomized_batch():
    """A small randomized batch per course (flower +-10 cm from the prior, layout and sensor
    seeds; hoverfly.mission.fly_batch, seeds 0..3 / 0..2 of seed 5). Bound: at least 3 of 4 and
    2 of 3 land on the head and still, and the landed runs' error RMS is under 2.5 cm. The
    100-run rates (still air) are 98 % (course1) and 98 % (course2) with 1.09 / 1.04 cm RMS
    (docs/planner.md), so a batch this small succeeds mostly, but not always: the runs are
    deterministic (seeded), so this is no coin toss, and a regression that halves the rate or
    doubles the error fails it."""
    for course, runs, need in (("course1", 4, 3), ("course2", 3, 2)):
        s = fly_batch(course, AutoPlanner, runs, 5, duration_s=AutoPlanner.DURATION_S)
        ok = round(s["success_rate"] * runs)
        assert ok >= need, (course, s["failures"], [r["landing_error_cm"] for r in s["results"]])
        assert s["landing_error_rms_cm"] < 2.5, (course, s["landing_error_rms_cm"])


class _Spy(dict):
    def __init__(self, d):
        super().__init__(d)
        self.read = set()

    def __getitem__(self, k):
        self.read.add(k)
        return super().__getitem__(k)


def test_reads_only_the_observation(mission):
    """What AutoPlanner reads of an Observation's state is a subset of OBSERVED_STATE (the flight
    software's own estimates), and its commands carry no more than hf_command_t fields."""
    p, _r = mission
    obs = p.observations[len(p.observations) // 2]
    spy = _Spy(obs.state)
    q = AutoPlanner()
    q.reset(p.prior)
    cmds = q.update(Observation(t_s=obs.t_s, state=spy, tof=obs.tof, flow=obs.flow, lateral_tof={}))
    assert spy.read and spy.read <= set(OBSERVED_STATE), spy.read - set(OBSERVED_STATE)
    assert all(set(c) <= {"request", "target_m", "target_yaw_rad", "rate"} for c in cmds)


def test_cannot_read_truth(mission, tmp_path):
    """The planner's commands are a function of the observation stream alone: the Observations of
    a simulated mission, replayed into a fresh AutoPlanner in a process where the simulator, the
    mission runner and MuJoCo cannot even be imported (their modules poisoned), give the same
    commands, update for update, bit for bit. A planner that consulted anything but its
    Observation (the simulator's truth, the course) would fail to import or differ."""
    p, _r = mission
    blob = tmp_path / "obs.pkl"
    blob.write_bytes(pickle.dumps((p.prior, p.observations, p.commands)))
    code = textwrap.dedent(f"""
        import pickle, sys
        for m in ("mujoco", "hoverfly.sim", "hoverfly._sim", "hoverfly.mission", "hoverfly.scene"):
            sys.modules[m] = None   # import of any of these now raises ImportError
        from hoverfly.planners.auto import AutoPlanner
        prior, observations, commands = pickle.load(open({str(blob)!r}, "rb"))
        q = AutoPlanner()
        q.reset(prior)
        replay = [q.update(o) for o in observations]
        bad = [i for i, (a, b) in enumerate(zip(replay, commands)) if a != b]
        print(len(replay), len(bad))
        sys.exit(1 if bad or len(replay) != len(commands) else 0)
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    n, bad = map(int, r.stdout.split())
    assert n == len(p.observations) > 50 and bad == 0


def test_commands_follow_the_observation(mission):
    """The converse, so the replay above cannot pass by ignoring its input: the same replay with
    the ToF samples of one mid-mission update removed changes the planner's later commands."""
    p, _r = mission
    q = AutoPlanner()
    q.reset(p.prior)
    k = next(i for i, c in enumerate(p.commands) if c and c[0]["request"] == 7 and i > 30)  # a search line
    out = []
    for i, o in enumerate(p.observations):
        if k <= i < k + 4:
            o = Observation(t_s=o.t_s, state=o.state, tof=o.tof[:0], flow=o.flow, lateral_tof={})
        out.append(q.update(o))
    assert out != p.commands


_missing = planner_m0.toolchain_missing()


@pytest.mark.skipif(_missing is not None, reason=f"Cortex-M0 toolchain missing: {_missing}")
def test_m0_bit_exact_and_footprint(mission, tmp_path):
    """The planner cross-built for ARMv6-M (soft float) on QEMU's microbit, on this mission's
    observation stream: every command and state word bit-identical to the host build of the same
    harness. Footprint bounds: the planner's state + input in under 2 KB of static RAM (696 + 828
    B today; the M0+ core shares 16-32 KB); the worst update under 100 000 instructions (~53 600
    today: 2 ms at 48 MHz, 0.4 % of the core at 2 Hz); stack under 1.5 KB."""
    p, _r = mission
    b = planner_m0.build()
    s = planner_m0.Stream(dict(p.params), (tuple(p.prior.pos_m), p.prior.sigma_m, p.prior.head_radius_m),
                          list(p.inputs))
    arm = planner_m0.run(b / "planner_m0.elf", s, tmp_path / "arm")
    host = planner_m0.run_host(b / "planner_host", s, tmp_path / "host")
    assert arm.n == len(p.inputs)
    assert planner_m0.compare(arm, host) == []
    # the calibration: 2^6 ns per instruction at 16 MHz is 1.024 counts per instruction
    assert math.isclose(arm.counts_per_instruction, 1.024, rel_tol=2e-3)
    assert arm.instructions.max() < 100_000
    fp = planner_m0.footprint(b / "planner_m0_min.elf")
    assert fp["static_ram_bytes"] < 2048
    assert arm.stack_bytes < 1536
    # and the host harness agrees with the Python binding: the same commands the mission sent
    sent = [c[0]["request"] for c in p.commands]
    assert list(host.head[:, 1]) == sent
    assert np.array_equal(host.head[:, 0], np.ones(len(sent), dtype=np.uint8))


def test_air_option(monkeypatch):
    """`hoverfly mission COURSE --air draft|still`: the default stays still air (mission.STILL_AIR,
    the gust off), --air draft flies the description's own draft (plant_overrides {}: its
    aero.gust_force_n 0.35 mN), and a bad value is refused. The bound is exact: which overrides
    reach fly_mission is a mapping, not a measurement."""
    from hoverfly import cli
    from hoverfly import mission as m

    seen = []

    def fake(course, planner, **kw):
        seen.append(kw.get("plant_overrides"))
        raise SystemExit(0)  # the flight itself is not what is tested here

    monkeypatch.setattr(m, "fly_mission", fake)
    for argv, want in ((["mission", "course1", "--planner", "auto"], m.STILL_AIR),
                       (["mission", "course1", "--planner", "auto", "--air", "draft"], {}),
                       (["mission", "course1", "--planner", "auto", "--air", "still"], m.STILL_AIR)):
        with pytest.raises(SystemExit):
            cli.main(argv)
        assert seen[-1] == want, (argv, seen[-1])
    assert m.AIRS["still"]["gust_force_n"] == 0.0 and "gust_force_n" not in m.AIRS["draft"]
    with pytest.raises(SystemExit) as e:
        cli.build_parser().parse_args(["mission", "course1", "--air", "windy"])
    assert e.value.code != 0
