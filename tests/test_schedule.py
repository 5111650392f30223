"""The flight software's bounded work per tick (flight.c, docs/firmware-port.md): a flow frame is
processed in two steps on the ticks after it arrives, a ToF sample on a tick without a flow step,
at most one of them a tick, each within a bounded wait. Checked through the binding's state
(tick_work, flow_stage) on the synthetic take-off/hover/landing stream of both stacks (flow at
100 Hz, ToF at ~30 Hz, IMU at 480 Hz: free ticks come often, so no wait limit is reached). The
twin runs the same schedule (tests/test_twin.py compares these fields exactly)."""
from __future__ import annotations

import numpy as np
import pytest

fw = pytest.importorskip("hoverfly.firmware")  # the compiled binding (make build)
from hoverfly import streams  # noqa: E402

TOF_MAX_WAIT = 4  # flight.c HF_TOF_MAX_WAIT: after this many ticks a ToF sample runs on any tick


@pytest.fixture(scope="module", params=["hoverfly", "paper"])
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
