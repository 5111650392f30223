"""The flight software's bounded work per tick (flight.c, docs/firmware-port.md). The paper stack:
a flow frame is processed in two steps on the ticks after it arrives, a ToF sample on a tick
without a flow step, at most one of them a tick, each within a bounded wait. The hoverfly stack's
budgeted schedule (outer_ticks 10): one item a tick (a flow frame's three steps, a ToF sample, a
request, the commander, the position controller), each within a bounded wait. Checked through
the binding's state (tick_work, flow_stage) on the synthetic take-off/hover/landing stream (flow
at 100 Hz, ToF at ~30 Hz, IMU at 480 Hz, a command packet on every tick). The twin runs the same
schedule (tests/test_twin.py compares these fields exactly)."""
from __future__ import annotations

import numpy as np
import pytest

fw = pytest.importorskip("hoverfly.firmware")  # the compiled binding (make build)
from hoverfly import streams  # noqa: E402

TOF_MAX_WAIT = 4  # flight.c HF_TOF_MAX_WAIT: after this many ticks a ToF sample runs on any tick
WORK_FLOW, WORK_TOF, WORK_COMMANDER, WORK_POSITION, WORK_REQUEST = 1, 2, 4, 8, 16  # flight.h HF_WORK_*


@pytest.fixture(scope="module", params=["paper"])
def run(request):
    params = fw.default_params(request.param)
    s = streams.takeoff_hover_land(0, params=params)
    c = fw.Flight(params).run(s.inputs, s.commands, ["tick_work", "flow_stage"])
    return s, c


def test_every_tof_sample_is_processed_within_its_wait(run):
    """Each ToF sample is processed (tick_work bit 1) no later than TOF_MAX_WAIT ticks after it
    arrives: the wait is bounded by construction (then it runs on any tick); here, with free ticks
    between flow frames, within 2 (measured: 0, 1 or 2 ticks)."""
    s, c = run
    work = c["tick_work"].astype(int)
    tof = np.flatnonzero(s.inputs["tof_new"])
    assert len(tof) > 100
    delays = []
    for k in tof:
        done = np.flatnonzero(work[k:k + TOF_MAX_WAIT + 1] & 2)
        assert len(done), f"ToF sample of tick {k} not processed within {TOF_MAX_WAIT} ticks"
        delays.append(int(done[0]))
    assert max(delays) <= 2


def test_one_measurement_item_per_tick_and_none_on_a_frame_arrival(run):
    """No tick does a flow step and a ToF sample together (bound 0: that needs a ToF sample that
    waited TOF_MAX_WAIT ticks), and no flow step runs on a tick where a flow frame arrives (bound
    0: the recorder codes the frame then; only a frame arriving before the previous one is done
    would force it, and frames here are at least 4 ticks apart)."""
    s, c = run
    work = c["tick_work"].astype(int)
    flow = s.inputs["flow_new"].astype(bool)
    assert np.min(np.diff(np.flatnonzero(flow))) >= 4
    assert int(np.sum(work == 3)) == 0
    assert int(np.sum((work & 1).astype(bool) & flow)) == 0


def test_every_flow_frame_is_done_three_ticks_after_it_arrives(run):
    """A frame's two steps wait at most one tick together (HF_FLOW_MAX_WAIT), so three ticks after
    its arrival the frame is done (flow_stage 0); between it and the next frame step 1 ran, and
    step 2 too when the frame was measured (not the first frame, not on the ground: 1 step), so 1
    or 2 ticks with tick_work bit 0, and 2 for most frames of the flight."""
    s, c = run
    stage = c["flow_stage"].astype(int)
    work = c["tick_work"].astype(int)
    arrivals = np.flatnonzero(s.inputs["flow_new"])
    steps = []
    for a, b in zip(arrivals[:-1], arrivals[1:]):
        assert stage[a + 3] == 0, f"frame of tick {a} still in flight 3 ticks later"
        steps.append(int(np.sum(work[a + 1:b] & 1)))
    assert set(steps) <= {1, 2}
    assert steps.count(2) > 0.5 * len(steps)


# --- the hoverfly stack's budgeted schedule ---------------------------------------------------

@pytest.fixture(scope="module", params=[0, 1])
def budgeted(request):
    params = fw.default_params("hoverfly")
    assert params["outer_ticks"] == 10.0
    s = streams.takeoff_hover_land(request.param, params=params)
    c = fw.Flight(params).run(s.inputs, s.commands, ["tick_work", "flow_stage"])
    return s, c


def test_budgeted_one_item_a_tick(budgeted):
    """tick_work is one item or none (plan_item returns one; bound: no tick with two bits)."""
    _s, c = budgeted
    assert set(np.unique(c["tick_work"]).tolist()) <= {0, WORK_FLOW, WORK_TOF, WORK_COMMANDER, WORK_POSITION,
                                                      WORK_REQUEST}


def test_budgeted_flow_frames_take_three_steps_and_end_before_the_next(budgeted):
    """A measured frame's three steps (the gyro integral on its arrival tick or the next, the
    measurement, the lateral update) are done three ticks after it arrives (flight.c: the integral
    runs at the latest on the tick after, each later step after HF_WAIT_FLOW (1) tick, plus up to 2
    after changed commands; frames are >= 4 ticks apart, and a frame arriving with its predecessor's
    update still to do has that as its arrival tick's item). Between two arrivals: 3 steps, or 1
    (the integral alone: no window yet, or on the ground)."""
    s, c = budgeted
    stage, work = c["flow_stage"].astype(int), c["tick_work"].astype(int)
    arrivals = np.flatnonzero(s.inputs["flow_new"])
    assert np.min(np.diff(arrivals)) >= 4
    steps = []
    for a, b in zip(arrivals[:-1], arrivals[1:]):
        assert stage[a + 3] == 0, f"frame of tick {a} still in flight 3 ticks later"
        steps.append(int(np.sum(work[a:b] == WORK_FLOW)))
    assert set(steps) <= {1, 3}
    assert steps.count(3) > 0.7 * len(steps)


def test_budgeted_tof_and_outer_loop_waits_are_bounded(budgeted):
    """A ToF sample runs within HF_WAIT_TOF (4) ticks plus 2 after changed commands plus the
    forced items ahead of it (a flow frame's 3 steps): 9 ticks (measured: at most 5). The
    commander runs every outer_ticks (10) ticks, late by at most HF_WAIT_OUTER (3) + 2 + 3 = 8
    (measured: 10 to 16); the position controller after it, within the same bounds (measured:
    intervals up to 19, at most 10 + 2 x 8)."""
    s, c = budgeted
    work = c["tick_work"].astype(int)
    for k in np.flatnonzero(s.inputs["tof_new"]):
        done = np.flatnonzero(work[k:k + 10] == WORK_TOF)
        assert len(done) and done[0] <= 9, f"ToF sample of tick {k}"
    cm = np.flatnonzero(work == WORK_COMMANDER)
    assert len(cm) > 100 and np.diff(cm).min() >= 10 and np.diff(cm).max() <= 10 + 8
    po = np.flatnonzero(work == WORK_POSITION)
    assert len(po) > 100 and np.diff(po).max() <= 10 + 2 * 8
