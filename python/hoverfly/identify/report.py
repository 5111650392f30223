"""The identification report: every estimate with its uncertainty, and what was not identified."""
from __future__ import annotations

import numpy as np


def _fmt(v, s):
    v = np.atleast_1d(np.asarray(v, float))
    s = np.atleast_1d(np.asarray(s, float))
    if s.size == 1 and v.size > 1:
        s = np.full(v.size, s[0])
    return ", ".join(f"{a:.5g} ± {b:.2g}" for a, b in zip(v, s))


def text_report(res) -> str:
    lines = [f"identified from {res.source}" + (f" and {res.mocap_source}" if res.mocap_source else " (no motion capture)"),
             f"robot {res.info['robot']} ({res.info['config']}), {res.info['seconds']:.1f} s of log, "
             f"{res.info['flying_s']:.1f} s flying", ""]
    groups = {}
    for e in res.estimates.values():
        groups.setdefault(e.group, []).append(e)
    for g, es in groups.items():
        lines.append(f"[{g}]")
        for e in es:
            lines.append(f"  {e.name} = {_fmt(e.value, e.sigma)} {e.unit}    ({e.method}{'; ' + e.detail if e.detail else ''})")
    lines.append("")
    lines.append("not identified:")
    for n in res.not_identified:
        lines.append(f"  {n.name}: {n.reason}")
    return "\n".join(lines)
