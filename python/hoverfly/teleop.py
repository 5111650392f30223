"""``hoverfly teleop COURSE``: fly the twin live from the terminal keyboard, in real time.

Keys (raw tty; every press is one operator increment, delivered rate-limited through the flight
software's operator request, planners/operator.py):

    w / up-arrow     +x 2 cm (forward)        s / down-arrow   -x 2 cm
    a / left-arrow   +y 2 cm (left)           d / right-arrow  -y 2 cm
    r / f            z +1 cm / -1 cm          q / e            yaw +15 / -15 deg
    t                take off (to the course's cruise height)
    l                land                     k                kill (disarm: cut the drive)
    space            hold (drop pending increments)
    Esc              quit (lands; the rest of the flight runs without pacing)

The simulation is paced to the wall clock at the operator's packet rate (20 Hz): each planner
update sleeps until the wall clock has caught up with the flight software's time. A status line
shows the flight software's own view (mode, estimated position, height above what is below).
At the end the mission is judged like any other (hoverfly mission).

Without a terminal (tests, scripts): ``--keys FILE`` feeds timestamped keys, one per line
``t_s key`` (key: a character, or up/down/left/right/space/esc), and runs as fast as it can
unless ``--realtime``.
"""
from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import Any, List, Optional, Tuple

from .planners.base import Observation
from .planners.operator import OperatorPlanner, ScriptError, ScriptEvent

__all__ = ["TeleopPlanner", "parse_keys", "KEYMAP", "add_parser", "from_args"]

MODES = {0: "DISARMED", 1: "TAKEOFF", 2: "FLYING", 3: "LANDING", 4: "LANDED"}
STEP_XY_CM, STEP_Z_CM, STEP_YAW_DEG = 2.0, 1.0, 15.0
KEYMAP = {
    "w": ("move", STEP_XY_CM, 0, 0, 0), "up": ("move", STEP_XY_CM, 0, 0, 0),
    "s": ("move", -STEP_XY_CM, 0, 0, 0), "down": ("move", -STEP_XY_CM, 0, 0, 0),
    "a": ("move", 0, STEP_XY_CM, 0, 0), "left": ("move", 0, STEP_XY_CM, 0, 0),
    "d": ("move", 0, -STEP_XY_CM, 0, 0), "right": ("move", 0, -STEP_XY_CM, 0, 0),
    "r": ("move", 0, 0, STEP_Z_CM, 0), "f": ("move", 0, 0, -STEP_Z_CM, 0),
    "q": ("move", 0, 0, 0, STEP_YAW_DEG), "e": ("move", 0, 0, 0, -STEP_YAW_DEG),
    "t": ("takeoff",), "l": ("land",), "k": ("disarm",), "space": ("hold",), "esc": ("quit",),
}
_ARROWS = {"A": "up", "B": "down", "C": "right", "D": "left"}


def parse_keys(text: str, name: str = "<keys>") -> List[Tuple[float, str]]:
    """A key feed: lines 't_s key' ('#' comments). ScriptError('FILE:LINE: ...') on a bad line."""
    out: List[Tuple[float, str]] = []
    last = -math.inf
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ScriptError(f"{name}:{lineno}: expected 't_s key', got {line!r}")
        try:
            t = float(parts[0])
        except ValueError:
            raise ScriptError(f"{name}:{lineno}: t_s: not a number: {parts[0]!r}") from None
        if not math.isfinite(t) or t < last:
            raise ScriptError(f"{name}:{lineno}: t_s: must be finite and not before the previous line")
        last = t
        key = parts[1].lower() if len(parts[1]) > 1 else parts[1]
        if key not in KEYMAP:
            raise ScriptError(f"{name}:{lineno}: key: unknown {parts[1]!r} (one of {', '.join(KEYMAP)})")
        out.append((t, key))
    return out


class _Tty:
    """Raw, non-blocking keyboard on a terminal; restores it on close."""

    def __init__(self, stream: Any):
        import termios
        import tty

        self.fd = stream.fileno()
        self._old = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self._termios = termios

    def read(self) -> List[str]:
        import select

        data = b""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            data += chunk
        keys, i, s = [], 0, data.decode("latin-1")
        while i < len(s):
            c = s[i]
            if c == "\x1b":
                if s[i + 1:i + 2] == "[" and s[i + 2:i + 3] in _ARROWS:
                    keys.append(_ARROWS[s[i + 2]])
                    i += 3
                    continue
                keys.append("esc")
            elif c == " ":
                keys.append("space")
            else:
                keys.append(c.lower())
            i += 1
        return [k for k in keys if k in KEYMAP]

    def close(self) -> None:
        self._termios.tcsetattr(self.fd, self._termios.TCSADRAIN, self._old)


class TeleopPlanner(OperatorPlanner):
    """The operator planner driven by keys (a tty or a timed feed), paced to the wall clock."""

    def __init__(self, takeoff_cm: float, keys: Optional[List[Tuple[float, str]]] = None, tty: Any = None,
                 realtime: bool = True, status: Any = None, rate_hz: float = 20.0):
        super().__init__([], rate_hz, name="teleop")
        self.takeoff_cm = takeoff_cm
        self.feed = list(keys or [])
        self.tty = tty
        self.realtime = realtime
        self.status = status
        self.quit = False
        self.keys_seen: List[Tuple[float, str]] = []
        self._wall0: Optional[float] = None
        self._last_status = -1.0

    def _keys_now(self, t_s: float) -> List[str]:
        keys = []
        while self.feed and self.feed[0][0] <= t_s + 1e-9:
            keys.append(self.feed.pop(0)[1])
        if self.tty is not None and not self.quit:
            keys += self.tty.read()
        return keys

    def update(self, obs: Observation) -> List[dict]:
        if self.realtime and not self.quit:  # pace: the simulation never runs ahead of the wall clock
            if self._wall0 is None:
                self._wall0 = time.monotonic() - obs.t_s
            ahead = obs.t_s - (time.monotonic() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)
        for k in self._keys_now(obs.t_s):
            self.keys_seen.append((obs.t_s, k))
            act = KEYMAP[k]
            if act[0] == "quit":
                self.quit = True
                if int(obs.state["cmd.mode"]) in (1, 2):
                    self.push(ScriptEvent(obs.t_s, "land"))
                continue
            if act[0] == "takeoff":
                self.push(ScriptEvent(obs.t_s, "takeoff", z=self.takeoff_cm))
            elif act[0] == "move":
                self.push(ScriptEvent(obs.t_s, "move", *act[1:]))
            else:
                self.push(ScriptEvent(obs.t_s, act[0]))
        cmds = super().update(obs)
        if self.status is not None and obs.t_s - self._last_status >= 0.2:
            self._last_status = obs.t_s
            p = obs.state["nav.pos_m"]
            mode = MODES.get(int(obs.state["cmd.mode"]), "?")
            self.status.write(f"\r t {obs.t_s:6.1f} s  {mode:<8}  est x {p[0] * 100:6.1f} y {p[1] * 100:6.1f} cm  "
                              f"height {float(obs.state['alt.z_m']) * 100:5.1f} cm  yaw "
                              f"{math.degrees(float(obs.state['nav.yaw_rad'])):6.1f} deg  "
                              f"{'[quit: landing]' if self.quit else '[t l wasd rf qe k Esc]'} ")
            self.status.flush()
        return cmds


def add_parser(sub: Any) -> None:
    from .mission import COURSES

    p = sub.add_parser("teleop", help="fly the twin live from the keyboard (real time)")
    p.add_argument("course", choices=list(COURSES))
    p.add_argument("--keys", metavar="FILE", help="timed key feed 't_s key' per line instead of the terminal")
    p.add_argument("--seconds", type=float, default=120.0, help="length of the flight (default 120 s)")
    p.add_argument("--realtime", action="store_true", help="with --keys: still pace to the wall clock")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the mission result dict at the end")
    p.set_defaults(func=from_args)


def from_args(args: Any) -> int:
    import json

    from .mission import course_spec, fly_mission

    if not (args.seconds > 0 and math.isfinite(args.seconds)):
        raise ValueError(f"--seconds must be positive, got {args.seconds}")
    course = course_spec(args.course)
    tty = None
    keys = None
    if args.keys:
        p = Path(args.keys)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScriptError(f"{p}: cannot read: {e.strerror}") from None
        keys = parse_keys(text, str(p))
        realtime = args.realtime
    else:
        if not sys.stdin.isatty():
            raise ValueError("teleop needs a terminal (or --keys FILE for a timed key feed)")
        tty = _Tty(sys.stdin)
        realtime = True
        print(__doc__.split("\n\n")[1], file=sys.stderr)
    planner = TeleopPlanner(course.cruise_height_m * 100.0, keys=keys, tty=tty, realtime=realtime,
                            status=sys.stderr)
    try:
        r = fly_mission(course, planner, seed=args.seed, duration_s=args.seconds)
    finally:
        if tty is not None:
            tty.close()
        sys.stderr.write("\n")
    d = r.as_dict()
    d["keys"] = len(planner.keys_seen)
    if args.json:
        json.dump(d, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"teleop {args.course}: {len(planner.keys_seen)} keys; "
              f"{'LANDED on the head and still' if r.success else 'not landed on the head: ' + str(r.failure)}; "
              f"landing error {r.landing_error_cm:.1f} cm, path {r.path_length_m:.2f} m")
    return 0
