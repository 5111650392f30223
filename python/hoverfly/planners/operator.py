"""The operator: a joystick's commands, from a timestamped script or live keys, sent as the flight
software's operator increments (hf_command_t request "operator" with rate[]: the commander
integrates vx, vy, vz (world frame) and the yaw rate into its setpoint every tick, clamped to
commander.max_rate_ms / max_yaw_rate_rads -- the paper's "desired altitude and position updated
incrementally in response to joystick input").

Script format (missions/*.csv; docs/missions.md): CSV, '#' starts a comment, blank lines are
skipped, the first other line is exactly the header

    t_s,command,x,y,z,yaw

then one event per line, in non-decreasing time (s from the start of the mission):

    takeoff  z = take-off height above the pad (cm; x, y, yaw empty)
    stick    x, y, z = stick velocity (cm/s, world frame), yaw = yaw rate (deg/s); held until
             the next stick/move/hold line, as a joystick held deflected
    move     x, y, z = a setpoint increment (cm), yaw (deg): delivered as rates at no more than
             the commander's limits (`max_rate_cm_s`, `max_yaw_rate_deg_s`), over as many
             packets as that takes (rate-limited increments)
    hold     stick back to centre (all rates zero)
    land     descend and land where it is (the commander's landing: land_speed_ms, touchdown detector)
    disarm   cut the drive now (the operator's kill switch: on a flower, once the feet are down, so
             the robot does not skate on the head while the touchdown detector waits its 0.25 s)

Empty value fields count as 0. A bad line raises ScriptError("FILE:LINE: what is wrong").
Packets go at rate_hz (1-50 Hz): the current stick (or increment) each packet, re-sent while the
flight software is still taking off, so a stick given early takes effect once it is FLYING.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

from .base import FlowerPrior, Observation

__all__ = ["OperatorPlanner", "ScriptEvent", "ScriptError", "parse_script", "HEADER", "COMMANDS"]

HEADER = ("t_s", "command", "x", "y", "z", "yaw")
COMMANDS = ("takeoff", "stick", "move", "hold", "land", "disarm")
MODE_DISARMED, MODE_TAKEOFF, MODE_FLYING, MODE_LANDED = 0, 1, 2, 4
# the commander's defaults (commander.c: max_rate_ms 0.3, max_yaw_rate_rads 3.0); the operator
# stays inside them so what it sends is what the flight software does
MAX_RATE_CM_S = 30.0
MAX_YAW_RATE_DEG_S = math.degrees(3.0)


class ScriptError(ValueError):
    """A bad script line: str() is 'FILE:LINE: message'."""


@dataclass(frozen=True)
class ScriptEvent:
    t_s: float
    command: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    line: int = 0


def parse_script(text: str, name: str = "<script>") -> List[ScriptEvent]:
    """Parse an operator script (the format above)."""
    events: List[ScriptEvent] = []
    header_seen = False
    last_t = -math.inf
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        if not header_seen:
            if tuple(cells) != HEADER:
                raise ScriptError(f"{name}:{lineno}: expected the header '{','.join(HEADER)}', got {line!r}")
            header_seen = True
            continue
        if len(cells) > len(HEADER):
            raise ScriptError(f"{name}:{lineno}: {len(cells)} fields, at most {len(HEADER)} ({','.join(HEADER)})")
        cells += [""] * (len(HEADER) - len(cells))
        try:
            t = float(cells[0])
        except ValueError:
            raise ScriptError(f"{name}:{lineno}: t_s: not a number: {cells[0]!r}") from None
        if not math.isfinite(t) or t < 0:
            raise ScriptError(f"{name}:{lineno}: t_s: must be a finite time >= 0, got {cells[0]!r}")
        if t < last_t:
            raise ScriptError(f"{name}:{lineno}: t_s: {t:g} is before the previous line's {last_t:g} (times must not decrease)")
        last_t = t
        cmd = cells[1].lower()
        if cmd not in COMMANDS:
            raise ScriptError(f"{name}:{lineno}: command: unknown {cells[1]!r} (one of {', '.join(COMMANDS)})")
        vals = []
        for col, c in zip(HEADER[2:], cells[2:]):
            if c == "":
                vals.append(0.0)
                continue
            try:
                v = float(c)
            except ValueError:
                raise ScriptError(f"{name}:{lineno}: {col}: not a number: {c!r}") from None
            if not math.isfinite(v):
                raise ScriptError(f"{name}:{lineno}: {col}: not finite: {c!r}")
            vals.append(v)
        x, y, z, yaw = vals
        if cmd == "takeoff" and not (0.0 < z <= 100.0):
            raise ScriptError(f"{name}:{lineno}: z: take-off height must be in (0, 100] cm, got {z:g}")
        if cmd == "stick":
            for col, v, lim in (("x", x, MAX_RATE_CM_S), ("y", y, MAX_RATE_CM_S), ("z", z, MAX_RATE_CM_S),
                                ("yaw", yaw, MAX_YAW_RATE_DEG_S)):
                if abs(v) > lim + 1e-9:
                    raise ScriptError(f"{name}:{lineno}: {col}: stick {v:g} beyond the commander's limit {lim:.4g}")
        if cmd in ("hold", "land", "disarm") and any(vals):
            raise ScriptError(f"{name}:{lineno}: {cmd} takes no values")
        events.append(ScriptEvent(t, cmd, x, y, z, yaw, lineno))
    if not header_seen:
        raise ScriptError(f"{name}:1: empty script (expected the header '{','.join(HEADER)}')")
    return events


class OperatorPlanner:
    """Replays an operator script (or takes live events: push()) at rate_hz packets per second."""

    def __init__(self, events: Sequence[ScriptEvent] = (), rate_hz: float = 20.0, name: str = "operator"):
        if not (1.0 <= rate_hz <= 50.0):
            raise ValueError(f"operator rate_hz must be 1-50 Hz (a joystick link), got {rate_hz:g}")
        self.rate_hz = float(rate_hz)
        self.name = name
        self.events = list(events)
        self.done = False
        self.reset(None)

    @classmethod
    def from_file(cls, path: Union[str, Path], rate_hz: float = 20.0) -> "OperatorPlanner":
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScriptError(f"{p}: cannot read: {e.strerror}") from None
        return cls(parse_script(text, str(p)), rate_hz, name=str(p))

    def reset(self, prior: Optional[FlowerPrior]) -> None:
        self.prior = prior
        self._i = 0
        self._stick = [0.0, 0.0, 0.0, 0.0]        # m/s, m/s, m/s, rad/s
        self._pending = [0.0, 0.0, 0.0, 0.0]      # increment left to deliver (m, m, m, rad)
        self._landing = False
        self.done = False

    def push(self, event: ScriptEvent) -> None:
        """A live event (teleop): handled at the next update."""
        self.events.append(event)

    def _apply(self, e: ScriptEvent) -> List[dict]:
        if e.command == "takeoff":
            self._landing = False
            return [{"request": "takeoff", "target_m": [0.0, 0.0, e.z / 100.0]}]
        if e.command == "disarm":
            self._landing = True
            self._stick = [0.0] * 4
            self._pending = [0.0] * 4
            return [{"request": "disarm"}]
        if e.command == "land":
            self._landing = True
            self._stick = [0.0] * 4
            self._pending = [0.0] * 4
            return [{"request": "land"}]
        if e.command == "stick":
            self._stick = [e.x / 100.0, e.y / 100.0, e.z / 100.0, math.radians(e.yaw)]
            self._pending = [0.0] * 4
        elif e.command == "move":
            inc = [e.x / 100.0, e.y / 100.0, e.z / 100.0, math.radians(e.yaw)]
            self._pending = [p + d for p, d in zip(self._pending, inc)]
            self._stick = [0.0] * 4
        elif e.command == "hold":
            self._stick = [0.0] * 4
            self._pending = [0.0] * 4
        return []

    def _rates(self) -> List[float]:
        """This packet's rates: the stick, or the next slice of the pending increment at no
        more than the commander's limits."""
        if any(self._pending):
            dt = 1.0 / self.rate_hz
            lim = [MAX_RATE_CM_S / 100.0] * 3 + [math.radians(MAX_YAW_RATE_DEG_S)]
            out = []
            for k in range(4):
                r = max(-lim[k], min(lim[k], self._pending[k] / dt))
                self._pending[k] -= r * dt
                if abs(self._pending[k]) < 1e-9:
                    self._pending[k] = 0.0
                out.append(r)
            return out
        return list(self._stick)

    def update(self, obs: Observation) -> List[dict]:
        cmds: List[dict] = []
        while self._i < len(self.events) and self.events[self._i].t_s <= obs.t_s + 1e-9:
            cmds += self._apply(self.events[self._i])
            self._i += 1
        mode = int(obs.state["cmd.mode"])
        if self._landing:
            if mode in (MODE_LANDED, MODE_DISARMED) and self._i >= len(self.events):
                self.done = True
            return cmds
        if mode == MODE_FLYING:  # the commander takes operator increments only when flying
            # a packet every update: the link's packets carry the stick (a lost one is repaired
            # by the next), and a pending increment is delivered slice by slice
            cmds.append({"request": "operator", "rate": self._rates()})
        return cmds
