"""``hoverfly report``: the paper's flights on the twin, the paper's table beside ours.

    hoverfly report [--repeats N] [--out DIR] [--json FILE] [--short]

flies every experiment (hoverfly.experiments) with the paper's flight-software configuration and
with hoverfly's, on the same seeds, and answers two questions apart (docs/experiments.md):

- fidelity: twin with the paper stack / the paper's figure (goal: 0.67-1.5);
- improvement: twin with the hoverfly stack / twin with the paper stack (goal: <= 0.5 for the
  lateral tracking and estimation errors, <= 1 for the altitude error, no crash).

Besides the two stacks as their C defaults configure them, the report flies what-ifs, labelled
as such and never mixed into the two columns: the hoverfly stack with the parameter changes we
recommend (RECOMMENDED_HOVERFLY), the lab's calibration flight (hoverfly.calibrate.
calibrate_on_twin) before either stack, and the flow sensor reading beyond its datasheet limit.
It writes DIR/report.md with figures, the sensitivity table and every parameter the run used.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import experiments as ex
from .analysis.metrics import EXPERIMENT_METRICS
from .analysis.misses import DIAG_KEYS, explain, format_reasons

__all__ = ["Variant", "DEFAULT_VARIANTS", "RECOMMENDED_HOVERFLY", "SENSITIVITY", "run_report",
           "fly_variant", "summarise", "format_table", "goals", "from_args"]

# The table's metrics (docs/experiments.md, "Metrics"); est_position_max_cm for the paper's
# "position estimation error within 1.96 cm".
TABLE_METRICS = tuple(m for m in EXPERIMENT_METRICS if m != "crashed") + ("est_position_max_cm",)
# improvement goal: at most half of the paper stack's ...
HALVE = ("lateral_rms_cm", "est_lateral_rms_cm", "est_position_rms_cm", "est_velocity_rms_cms",
         "est_attitude_rms_deg", "est_rate_rms_dps")
# ... and no worse
NO_WORSE = ("altitude_rms_cm",)
FIDELITY_BAND = (0.67, 1.5)

# Flight-software changes we recommend for the hoverfly stack (docs/experiments.md, "What the
# hoverfly stack could change next"): flown as a what-if only, never in the "hoverfly" column.
# Empty: nothing beyond the stack's own parameters (the last entries, flow.min_squal 15 -> 5 -> 2,
# were adopted: flight.c), so the report flies no "hoverfly_rec" column.
RECOMMENDED_HOVERFLY: Dict[str, float] = {}


@dataclass(frozen=True)
class Variant:
    """One column of runs: a stack, flight-software overrides, and whether the lab's calibration
    flight (calibrate_on_twin, its own seed) sets the cal.* parameters first."""

    key: str
    label: str
    stack: str
    flight_params: Mapping[str, Any] = field(default_factory=dict)
    calibration_flight: bool = False
    plant_overrides: Mapping[str, Any] = field(default_factory=dict)
    what_if: bool = False


DEFAULT_VARIANTS: Tuple[Variant, ...] = (
    Variant("paper", "twin, paper stack", "paper"),
    Variant("hoverfly", "twin, hoverfly stack", "hoverfly"),
    *((Variant("hoverfly_rec", "what-if: hoverfly + recommended params", "hoverfly", RECOMMENDED_HOVERFLY,
               what_if=True),) if RECOMMENDED_HOVERFLY else ()),
    Variant("paper_cal", "what-if: paper stack after a calibration flight", "paper", {}, True, what_if=True),
    Variant("hoverfly_rec_cal" if RECOMMENDED_HOVERFLY else "hoverfly_cal",
            "what-if: hoverfly" + (" + recommended params" if RECOMMENDED_HOVERFLY else " stack")
            + " after a calibration flight", "hoverfly", RECOMMENDED_HOVERFLY, True, what_if=True),
)

# Sensitivity: each plant parameter x 0.5 and x 1.5 (the flight software keeps its beliefs)
SENSITIVITY: Tuple[Tuple[str, str], ...] = (
    ("vibration_gain", "IMU vibration"),
    ("flow_noise_rads", "flow noise"),
    ("flow_latency_s", "flow latency"),
    ("dea_tau_s", "actuator lag"),
    ("inertia_kgm2", "inertia"),
    ("drag_n_s_per_m", "damping (counter-force)"),
    ("lift_noise_frac", "lift noise"),
    ("gust_force_n", "gust"),
)
SENSITIVITY_FACTORS = (0.5, 1.5)
SENSITIVITY_METRICS = ("lateral_rms_cm", "altitude_rms_cm", "est_lateral_rms_cm", "est_attitude_rms_deg",
                       "est_rate_rms_dps", "lateral_drift_cm", "max_speed_cms")
SENSITIVITY_EXPERIMENTS = ("hover_5cm", "setpoint_40cm")
# The calibration (robots/hsiao2026.toml, docs/experiments.md "Calibration"): the plant's two
# stochastic disturbances, fitted on hover_5cm with the paper stack -- modules.lift_noise_frac to
# the altitude RMS, aero.gust_force_n to the lateral RMS -- with the accelerometer offset at its
# prior. The report re-flies the sweep (each row: plant overrides on top of the description) and
# every other experiment without the disturbances, to show what they do to the predictions.
CALIBRATION = {
    "experiment": "hover_5cm",
    "params": ("lift_noise_frac", "gust_force_n"),
    "targets": {"lateral_rms_cm": 3.24, "altitude_rms_cm": 0.25},
    "sweep": (
        ("no disturbances (the plant before)", {"lift_noise_frac": 0.0, "gust_force_n": 0.0}),
        ("lift noise only", {"gust_force_n": 0.0}),
        ("gust 0.25 mN", {"gust_force_n": 0.25e-3}),
        ("gust 0.30 mN", {"gust_force_n": 0.30e-3}),
        ("calibrated (the description)", {}),
        ("gust 0.40 mN", {"gust_force_n": 0.40e-3}),
        ("old trim: acc. offset x2.6, lift noise, no gust", {"acc_bias_ms2": [0.208, -0.13, 0.12],
                                                             "gust_force_n": 0.0}),
    ),
    "without": {"lift_noise_frac": 0.0, "gust_force_n": 0.0},
}

# the flow sensor reading beyond its datasheet's 7.4 rad/s (paper-results.md: "say which the twin
# assumes, and show what each choice does")
FLOW_RANGE_FACTOR = 2.0
FLOW_RANGE_EXPERIMENTS = ("setpoint_40cm", "circle")


# ---------------------------------------------------------------------------------------------
# progress
# ---------------------------------------------------------------------------------------------
class Progress:
    """A plain-text progress bar on stderr (one line redrawn on a terminal, lines otherwise)."""

    def __init__(self, total: int, stream: Any = None, enabled: bool = True):
        self.total = max(int(total), 1)
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.time()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def step(self, label: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(round(24 * frac))
        el = time.time() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        line = f"[{bar:<24}] {self.done:4d}/{self.total} {el:6.0f} s (eta {eta:4.0f} s)  {label}"
        if self.tty:
            self.stream.write("\r" + line[:160].ljust(160))
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# ---------------------------------------------------------------------------------------------
# flying
# ---------------------------------------------------------------------------------------------
def _calibration(spec: ex.ExperimentSpec, variant: Variant, short: bool, cache: Dict[Any, Any],
                 computer: Optional[str]) -> Dict[str, Any]:
    from . import calibrate
    from .sim import Simulator

    comp = computer or spec.computer
    cfg = {"onboard": "with_mcu", "offboard": "without_mcu"}[comp]
    key = (cfg, comp, variant.key, short)
    if key not in cache:
        sim = Simulator("hsiao2026", seed=0, config=cfg, plant_overrides=dict(variant.plant_overrides) or None)
        cache[key] = calibrate.calibrate_on_twin(sim, variant.stack, flight_params=dict(variant.flight_params) or None,
                                                 duration_s=6.0 if short else 12.0, computer=comp)
    return cache[key]


def fly_variant(name: str, variant: Variant, seeds: Sequence[int], *, short: bool = False,
                computer: Optional[str] = None, cal_cache: Optional[Dict[Any, Any]] = None,
                progress: Optional[Progress] = None, keep_first: bool = False,
                plant_overrides: Optional[Mapping[str, Any]] = None) -> Tuple[List[Dict[str, Any]], Any]:
    """Fly one experiment for one variant over seeds: (metrics list, first flight or None)."""
    spec = ex.SPECS[name]
    fp = dict(variant.flight_params)
    if variant.calibration_flight:
        fp = _calibration(spec, variant, short, cal_cache if cal_cache is not None else {}, computer)
    po = dict(variant.plant_overrides)
    po.update(plant_overrides or {})
    rows, first = [], None
    for s in seeds:
        flight, m = ex.run(name, seed=s, stack=variant.stack, computer=computer, short=short,
                           plant_overrides=po or None, flight_params=fp or None)
        rows.append(m)
        if keep_first and first is None:
            first = flight
        if progress is not None:
            progress.step(f"{name} {variant.key} seed {s}")
    return rows, first


def summarise(rows: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """mean, SD (n-1) of every numeric metric over flights; crashed as a count."""
    out: Dict[str, Any] = {"n": len(rows)}
    for k in TABLE_METRICS + DIAG_KEYS:
        vals = np.array([float(r.get(k, float("nan"))) for r in rows], dtype=float)
        ok = vals[np.isfinite(vals)]
        out[k] = float(ok.mean()) if ok.size else float("nan")
        out[k + "_sd"] = float(ok.std(ddof=1)) if ok.size > 1 else 0.0
    out["crashed"] = int(sum(bool(r.get("crashed")) for r in rows))
    out["traj_started"] = int(sum(bool(r.get("traj_started", True)) for r in rows))
    return out


def goals(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> Dict[str, Any]:
    """The issue's goals per experiment: fidelity (every reported figure within the band),
    improvement (HALVE metrics <= 0.5, NO_WORSE <= 1), no crash. Missing values count as missed."""
    out: Dict[str, Any] = {}
    lo, hi = FIDELITY_BAND
    for name, res in summary.items():
        paper = ex.PAPER.get(name, {})
        p, h = res["paper"], res["hoverfly"]
        fid = {}
        for k, v in paper.items():
            r = p.get(k, float("nan")) / v if v else float("nan")
            fid[k] = {"ratio": r, "met": bool(lo <= r <= hi)}
        imp = {}
        for k in HALVE + NO_WORSE:
            a, b = p.get(k, float("nan")), h.get(k, float("nan"))
            r = b / a if a and math.isfinite(a) and a > 0 else float("nan")
            limit = 0.5 if k in HALVE else 1.0
            imp[k] = {"ratio": r, "limit": limit, "met": bool(r <= limit)}
        out[name] = {"fidelity": fid, "improvement": imp,
                     "no_crash": {"paper": p.get("crashed", 0) == 0, "hoverfly": h.get("crashed", 0) == 0}}
    return out


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------
def _pm(s: Mapping[str, Any], k: str) -> str:
    v = s.get(k, float("nan"))
    if not isinstance(v, float) or not math.isfinite(v):
        return "n/a"
    sd = s.get(k + "_sd", 0.0)
    prec = 2 if abs(v) < 100 else 1
    return f"{v:.{prec}f} ± {sd:.{prec}f}" if s.get("n", 1) > 1 else f"{v:.{prec}f}"


def _ratio(a: float, b: float) -> str:
    if not (isinstance(a, float) and isinstance(b, float)) or not math.isfinite(a) or not math.isfinite(b) or b == 0:
        return "—"
    return f"{a / b:.2f}"


def table_rows(summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
               metrics: Sequence[str] = TABLE_METRICS) -> List[List[str]]:
    """[experiment, metric, paper, twin paper, twin hoverfly, fidelity, improvement] rows."""
    rows = []
    for name, res in summary.items():
        paper = ex.PAPER.get(name, {})
        p, h = res["paper"], res["hoverfly"]
        for k in metrics:
            pv = paper.get(k)
            fid = _ratio(p.get(k, float("nan")), float(pv)) if pv is not None else "—"
            imp = _ratio(h.get(k, float("nan")), p.get(k, float("nan")))
            rows.append([name, k, f"{pv:g}" if pv is not None else "—", _pm(p, k), _pm(h, k), fid, imp])
        rows.append([name, "crashed", "0", f"{p['crashed']} of {p['n']}", f"{h['crashed']} of {h['n']}", "", ""])
    return rows


HEAD = ["experiment", "metric", "paper", "twin paper stack", "twin hoverfly stack",
        "fidelity (twin/paper)", "improvement (hoverfly/paper stack)"]


def format_table(rows: Sequence[Sequence[str]], head: Sequence[str] = HEAD, markdown: bool = False) -> str:
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    short_head = ["experiment", "metric", "paper", "twin paper", "twin hoverfly", "fidelity", "improv."]
    w = [max(len(str(r[i])) for r in list(rows) + [short_head]) for i in range(len(short_head))]
    fmt = lambda r: "  ".join(str(c).ljust(w[i]) if i < 2 else str(c).rjust(w[i]) for i, c in enumerate(r))
    lines = [fmt(short_head), "  ".join("-" * x for x in w)]
    last = None
    for r in rows:
        if last is not None and r[0] != last:
            lines.append("")
        lines.append(fmt(r))
        last = r[0]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_computation(out: Path, bars: Mapping[str, Mapping[str, Tuple[float, float]]]) -> Path:
    """Fig. 8A analogue: lateral RMS (cm) by condition, paper vs twin (paper stack) vs twin
    (hoverfly stack); a missing bar is drawn hatched and labelled 'not available'."""
    plt = _pyplot()
    conds = list(bars)
    series = ("paper", "twin paper stack", "twin hoverfly stack")
    colours = ("0.55", "tab:red", "tab:blue")
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    width = 0.26
    x = np.arange(len(conds))
    top = 0.0
    labelled: set = set()
    for j, (sname, col) in enumerate(zip(series, colours)):
        for i, c in enumerate(conds):
            v, sd = bars[c].get(sname, (float("nan"), 0.0))
            xi = x[i] + (j - 1) * width
            if v is None or not math.isfinite(v):
                ax.bar(xi, 0.3, width, color="white", edgecolor=col, hatch="//")
                ax.text(xi, 0.35, "not\navailable", ha="center", va="bottom", fontsize=7)
                continue
            ax.bar(xi, v, width, yerr=sd if sd else None, color=col, capsize=3,
                   label=None if sname in labelled else sname)
            ax.text(xi, v + (sd or 0.0), f"{v:.2f}", ha="center", va="bottom", fontsize=7)
            labelled.add(sname)
            top = max(top, v + (sd or 0.0))
    ax.set_xticks(x)
    ax.set_xticklabels(conds, fontsize=8)
    ax.set_ylabel("lateral RMS (cm)")
    ax.set_ylim(0, max(top * 1.25, 1.0))
    ax.set_title("Onboard vs offboard computation (Fig. 8A analogue)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    p = out / "computation.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def fig_fidelity(out: Path, summary: Mapping[str, Any]) -> Path:
    """Every reported figure: twin (paper stack) / paper on a log axis, with the 0.67-1.5 band."""
    plt = _pyplot()
    labels, ratios = [], []
    for name, res in summary.items():
        for k, v in ex.PAPER.get(name, {}).items():
            r = res["paper"].get(k, float("nan")) / v
            labels.append(f"{name}: {k}")
            ratios.append(r)
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(labels) + 1.2))
    y = np.arange(len(labels))
    ok = [(FIDELITY_BAND[0] <= r <= FIDELITY_BAND[1]) for r in ratios]
    # bars from 1 (the paper's figure) on a log axis: a twin at 0.5x and one at 2x are as long
    r_plot = np.asarray([r if math.isfinite(r) and r > 0 else 1.0 for r in ratios])
    ax.barh(y, r_plot - 1.0, left=1.0, color=["tab:green" if o else "tab:red" for o in ok])
    for yi, r in zip(y, ratios):
        if math.isfinite(r) and r > 0:
            ax.text(r * (1.04 if r >= 1 else 0.96), yi, f"{r:.2f}", va="center",
                    ha="left" if r >= 1 else "right", fontsize=6)
    ax.axvspan(*FIDELITY_BAND, color="tab:green", alpha=0.1)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    lo_x = min(0.25, 0.8 * float(np.min(r_plot)))
    hi_x = max(4.0, 1.3 * float(np.max(r_plot)))
    ax.set_xlim(lo_x, hi_x)
    ticks = [t for t in (0.25, 0.5, 0.67, 1.0, 1.5, 2.0, 4.0, 8.0, 16.0) if lo_x <= t <= hi_x]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("twin (paper stack) / paper")
    ax.set_title("Fidelity: every figure the paper reports")
    fig.tight_layout()
    p = out / "fidelity.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


# ---------------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------------
def _scaled(pp: Mapping[str, Any], name: str, f: float) -> Any:
    v = pp[name]
    return [x * f for x in v] if isinstance(v, list) else v * f


def run_report(repeats: int = 5, out: Optional[str] = "out/report", json_path: Optional[str] = None,
               short: bool = False, names: Optional[Sequence[str]] = None, sensitivity: bool = True,
               sensitivity_seeds: int = 3, variants: Sequence[Variant] = DEFAULT_VARIANTS,
               progress: bool = True, figures: bool = True, stream: Any = None) -> Dict[str, Any]:
    """Fly everything, print the table, write DIR/report.md (+ figures) and the JSON. Returns
    {"summary", "goals", "sensitivity", "flow_range", "variants", "table"}."""
    from .robot import load_robot

    names = list(names or ex.EXPERIMENTS)
    seeds = list(range(repeats))
    s_seeds = list(range(min(sensitivity_seeds, repeats)))
    s_names = [n for n in SENSITIVITY_EXPERIMENTS if n in names] if sensitivity else []
    fr_names = [n for n in FLOW_RANGE_EXPERIMENTS if n in names]
    n_total = len(names) * len(variants) * len(seeds)
    n_total += len(s_names) * len(SENSITIVITY) * len(SENSITIVITY_FACTORS) * len(s_seeds)
    n_total += len(fr_names) * 2 * len(seeds) + 2 * len(seeds)  # + the onboard hover_5cm (Fig. 8A)
    sweep = CALIBRATION["sweep"] if not short else CALIBRATION["sweep"][:1]
    n_total += len(sweep) * len(seeds) * ("hover_5cm" in names) + (len(names) - ("hover_5cm" in names)) * len(seeds)
    prog = Progress(n_total, enabled=progress)
    cal_cache: Dict[Any, Any] = {}
    t0 = time.time()

    results: Dict[str, Dict[str, Dict[str, Any]]] = {}
    raw: Dict[str, Dict[str, List[Dict[str, Any]]]] = {}
    flights: Dict[Tuple[str, str], Any] = {}
    for name in names:
        results[name], raw[name] = {}, {}
        for v in variants:
            rows, first = fly_variant(name, v, seeds, short=short, cal_cache=cal_cache, progress=prog,
                                      keep_first=v.key in ("paper", "hoverfly"))
            raw[name][v.key] = rows
            results[name][v.key] = summarise(rows)
            if first is not None:
                flights[(name, v.key)] = first

    # Fig. 8A: hover_5cm with the C flight software on the MCU (with_mcu), like for like
    onboard: Dict[str, Dict[str, Any]] = {}
    if "hover_5cm" in names:
        for v in variants[:2]:
            rows, _ = fly_variant("hover_5cm", v, seeds, short=short, computer="onboard", progress=prog)
            onboard[v.key] = summarise(rows)
    else:
        prog.step("(no hover_5cm)")

    # the flow sensor reading to FLOW_RANGE_FACTOR x its datasheet limit
    flow_range: Dict[str, Dict[str, Any]] = {}
    for name in fr_names:
        cfg = ex.SPECS[name].config
        lim = load_robot("hsiao2026", cfg).plant_params()["flow_max_rate_rads"] * FLOW_RANGE_FACTOR
        flow_range[name] = {}
        for v in variants[:2]:
            rows, _ = fly_variant(name, v, seeds, short=short, progress=prog,
                                  plant_overrides={"flow_max_rate_rads": lim})
            flow_range[name][v.key] = summarise(rows)

    # the calibration: hover_5cm over the values tried, every other experiment without the disturbances
    calib: Dict[str, Any] = {"sweep": [], "without": {}}
    if "hover_5cm" in names:
        for label, po in sweep:
            rows, _ = fly_variant("hover_5cm", variants[0], seeds, short=short, progress=prog,
                                  plant_overrides=dict(po) or None)
            calib["sweep"].append({"label": label, "plant_overrides": dict(po), "summary": summarise(rows)})
    for name in names:
        if name == "hover_5cm":
            continue
        rows, _ = fly_variant(name, variants[0], seeds, short=short, progress=prog,
                              plant_overrides=dict(CALIBRATION["without"]))
        calib["without"][name] = summarise(rows)
    if "hover_5cm" in names:
        calib["without"]["hover_5cm"] = calib["sweep"][0]["summary"]

    # sensitivity (paper stack: the fidelity question), common seeds
    sens: Dict[str, Dict[str, Any]] = {}
    for name in s_names:
        cfg = ex.SPECS[name].config
        pp = load_robot("hsiao2026", cfg).plant_params()
        base, _ = fly_variant(name, variants[0], s_seeds, short=short)
        sens[name] = {"base": summarise(base), "rows": []}
        for pname, plabel in SENSITIVITY:
            for f in SENSITIVITY_FACTORS:
                rows, _ = fly_variant(name, variants[0], s_seeds, short=short, progress=prog,
                                      plant_overrides={pname: _scaled(pp, pname, f)})
                sens[name]["rows"].append({"param": pname, "label": plabel, "factor": f, "summary": summarise(rows)})

    summary = {n: {"paper": results[n]["paper"], "hoverfly": results[n]["hoverfly"]} for n in names}
    g = goals(summary)
    why = explain(g, summary, ex.PAPER, len(seeds), without=calib["without"], flow_range=flow_range,
                  band=FIDELITY_BAND)
    rows = table_rows(summary)
    text = format_table(rows)
    stream = stream if stream is not None else sys.stdout
    print(f"hoverfly report: {len(names)} experiments x {len(seeds)} seed(s) (0..{seeds[-1]}), "
          f"{'short' if short else 'full'} durations, {time.time() - t0:.0f} s", file=stream)
    print(text, file=stream)
    print(_goal_lines(g), file=stream)
    print(_why_lines(why), file=stream)

    result = {"summary": summary, "all": results, "goals": g, "why": why, "sensitivity": sens, "flow_range": flow_range,
              "onboard": onboard, "variants": [v.key for v in variants], "table": rows, "calibration": calib,
              "seeds": seeds, "short": short, "elapsed_s": time.time() - t0}
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        with open(json_path, "w") as fh:
            json.dump(_json_doc(result), fh, indent=2, default=_json_default)
        print(f"wrote {json_path}", file=sys.stderr)
    if out:
        p = write_markdown(Path(out), result, flights, figures=figures)
        print(f"wrote {p}", file=sys.stderr)
    return result


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(d: Mapping[str, Any]) -> Dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def _json_doc(result: Mapping[str, Any]) -> Dict[str, Any]:
    doc: Dict[str, Any] = {"experiments": {}}
    for name, res in result["all"].items():
        e: Dict[str, Any] = {}
        for key, s in res.items():
            e[key] = _clean({k: v for k, v in s.items() if not k.endswith("_sd") and k != "n"})
            e[key + "_sd"] = _clean({k[:-3]: v for k, v in s.items() if k.endswith("_sd")})
        e["reported"] = dict(ex.PAPER.get(name, {}))
        e["n"] = res["paper"]["n"]
        doc["experiments"][name] = e
    doc["goals"] = result["goals"]
    doc["why"] = {name: [{"question": r.question, "metric": r.metric, "ratio": r.ratio, "cause": r.cause,
                          "text": r.text} for r in rs] for name, rs in result.get("why", {}).items()}
    doc["seeds"] = result["seeds"]
    doc["short"] = result["short"]
    doc["recommended_hoverfly_params"] = RECOMMENDED_HOVERFLY
    doc["flow_range"] = {n: {k: _clean(v) for k, v in d.items()} for n, d in result["flow_range"].items()}
    cal = result.get("calibration") or {}
    doc["calibration"] = {
        "experiment": CALIBRATION["experiment"], "params": list(CALIBRATION["params"]),
        "sweep": [{"label": r["label"], "plant_overrides": r["plant_overrides"],
                   **{k: r["summary"].get(k) for k in ("lateral_rms_cm", "altitude_rms_cm", "est_lateral_rms_cm",
                                                       "lateral_drift_cm")}} for r in cal.get("sweep", [])],
        "without_disturbances": {n: {k: s.get(k) for k in ("lateral_rms_cm", "altitude_rms_cm")}
                                 for n, s in cal.get("without", {}).items()}}
    return doc


def _why_lines(why: Mapping[str, Any]) -> str:
    lines = ["", "why each goal was missed (hoverfly.analysis.misses; measured on these flights, mean over seeds):"]
    lines += ["  " + x for x in format_reasons(why)] or ["  (no fidelity or improvement goal missed)"]
    return "\n".join(lines)


def _goal_lines(g: Mapping[str, Any]) -> str:
    lines = ["", "goals (docs/experiments.md, 'Goals'):"]
    for name, gg in g.items():
        fid_missed = [f"{k} {v['ratio']:.2f}" for k, v in gg["fidelity"].items() if not v["met"]]
        imp_missed = [f"{k} {v['ratio']:.2f}" for k, v in gg["improvement"].items() if not v["met"]]
        crash = [k for k, ok in gg["no_crash"].items() if not ok]
        lines.append(f"  {name:15s} fidelity {'met' if not fid_missed else 'MISSED: ' + ', '.join(fid_missed)}; "
                     f"improvement {'met' if not imp_missed else 'MISSED: ' + ', '.join(imp_missed)}"
                     + (f"; CRASH ({', '.join(crash)})" if crash else ""))
    return "\n".join(lines)


def write_markdown(out: Path, result: Mapping[str, Any], flights: Mapping[Tuple[str, str], Any],
                   figures: bool = True) -> Path:
    from . import firmware
    from .robot import load_robot

    out.mkdir(parents=True, exist_ok=True)
    summary = result["summary"]
    allres = result["all"]
    L: List[str] = []
    n = len(result["seeds"])
    L.append("# The paper's flights on the twin")
    L.append("")
    L.append(f"Generated by `hoverfly report` ({'short durations' if result['short'] else 'full durations'}, "
             f"{n} seed(s) per experiment and variant: {result['seeds']}, {result['elapsed_s']:.0f} s). "
             "Definitions of experiments, windows and metrics: docs/experiments.md. Values are mean ± SD "
             "over seeds; the paper's figures are its own (shared/design/paper-results.md).")
    L.append("")
    L.append("**Fidelity** = twin with the paper stack / paper (goal 0.67-1.5). **Improvement** = twin "
             "with the hoverfly stack / twin with the paper stack, same seeds (goal <= 0.5 for lateral "
             "tracking and estimation errors, <= 1 for altitude, no crash).")
    L.append("")
    L.append("## The table")
    L.append("")
    L.append(format_table(result["table"], markdown=True))
    L.append("")
    L.append("## Goals")
    L.append("")
    L.append("```" + _goal_lines(result["goals"]) + "\n```")
    L.append("")
    L.append("## Why each goal was missed")
    L.append("")
    L.append("Causes found in this run's own flights (hoverfly.analysis.misses: each cause, the numbers it "
             "rests on and its threshold are defined there; `unexplained` where no rule applies; "
             "docs/experiments.md has the longer account).")
    L.append("")
    why = result.get("why") or {}
    if why:
        L.append("| experiment | goal | metric | ratio | cause | evidence |")
        L.append("|---|---|---|---|---|---|")
        for name, rs in why.items():
            for r in rs:
                L.append(f"| {name} | {r.question} | {r.metric} | {r.ratio:.2f} | {r.cause} | "
                         f"{r.text.replace('|', '/')} |")
    else:
        L.append("No goal was missed.")
    L.append("")
    if figures:
        fp = fig_fidelity(out, summary)
        L.append(f"![fidelity]({fp.name})")
        L.append("")

    # what-ifs
    whatifs = [k for k in result["variants"] if k not in ("paper", "hoverfly")]
    if whatifs:
        L.append("## What-ifs (not the two stacks as configured)")
        L.append("")
        L.append("Recommended hoverfly parameters (flight-software overrides, flown only here): "
                 + (", ".join(f"`{k} = {v:g}`" for k, v in RECOMMENDED_HOVERFLY.items())
                    or "none beyond the stack's own")
                 + ". The calibration flight is `hoverfly.calibrate.calibrate_on_twin` (a hover on its "
                   "own seed; gyro bias in flight, attitude trim, torque trim, lift scale), flown with the "
                   "variant's stack before the experiments.")
        L.append("")
        keys = ["paper", "hoverfly"] + whatifs
        head = ["experiment", "metric"] + keys
        rows = []
        for name in allres:
            for k in ("lateral_rms_cm", "altitude_rms_cm", "est_lateral_rms_cm", "est_velocity_rms_cms",
                      "est_attitude_rms_deg", "lateral_drift_cm"):
                rows.append([name, k] + [_pm(allres[name][v], k) for v in keys])
            rows.append([name, "crashed"] + [f"{allres[name][v]['crashed']}" for v in keys])
        L.append(format_table(rows, head=head, markdown=True))
        L.append("")

    if result["flow_range"]:
        L.append(f"## The flow sensor beyond its datasheet limit (x{FLOW_RANGE_FACTOR:g})")
        L.append("")
        L.append("The description clamps the PAA3905 at its datasheet 7.4 rad/s (sensors.flow). The paper's "
                 "setpoint flight (68 cm/s at 10 cm, ~7 rad/s) kept its estimate within 1.96 cm and its circle "
                 "(59 cm/s at 5 cm, ~12 rad/s) tracked at 6.1 cm: both read as a sensor that reported beyond "
                 "the datasheet figure. The same seeds with the clamp at x2:")
        L.append("")
        head = ["experiment", "metric", "paper", "clamp 7.4: paper stack", "x2: paper stack",
                "clamp 7.4: hoverfly", "x2: hoverfly"]
        rows = []
        for name, d in result["flow_range"].items():
            for k in ("lateral_rms_cm", "est_lateral_rms_cm", "est_position_max_cm", "max_speed_cms"):
                pv = ex.PAPER.get(name, {}).get(k)
                rows.append([name, k, f"{pv:g}" if pv is not None else "—", _pm(allres[name]["paper"], k),
                             _pm(d["paper"], k), _pm(allres[name]["hoverfly"], k), _pm(d["hoverfly"], k)])
        L.append(format_table(rows, head=head, markdown=True))
        L.append("")

    # calibration
    cal = result.get("calibration") or {}
    if cal.get("sweep") or cal.get("without"):
        from .robot import load_robot as _lr

        pp = _lr("hsiao2026", "without_mcu").plant_params()
        L.append("## Calibration (hover_5cm, paper stack) and what it does to the predictions")
        L.append("")
        L.append("Two parameters, the plant's stochastic disturbances: `modules.lift_noise_frac` (to the altitude "
                 "RMS) and `aero.gust_force_n` (to the lateral RMS), with the accelerometer offset at its prior "
                 f"(the description: lift noise {pp['lift_noise_frac']:g}, tau {pp['lift_noise_tau_s']:g} s; gust "
                 f"{pp['gust_force_n'] * 1e3:g} mN, tau {pp['gust_tau_s']:g} s; acc_bias_ms2 {pp['acc_bias_ms2']}). "
                 "hover_5cm with the paper stack, the variants tried (plant overrides on top of the description):")
        L.append("")
        keys = ("lateral_rms_cm", "altitude_rms_cm", "est_lateral_rms_cm", "est_altitude_rms_cm", "lateral_drift_cm")
        head = ["variant", "overrides"] + list(keys)
        rows = []
        for r in cal.get("sweep", []):
            po = ", ".join(f"{k} {v}" for k, v in r["plant_overrides"].items()) or "—"
            rows.append([r["label"], po] + [_pm(r["summary"], k) for k in keys])
        rows.append(["paper", "", "3.24", "0.25", "1.8", "0.1", "2.0"])
        L.append(format_table(rows, head=head, markdown=True))
        L.append("")
        L.append("Every other experiment is a prediction. Paper stack, same seeds, without the disturbances (the "
                 "plant before them) and with them (the description), against the paper:")
        L.append("")
        head = ["experiment", "figure", "paper", "without", "without / paper", "with", "with / paper"]
        rows = []
        for name, s0 in cal.get("without", {}).items():
            s1 = allres[name]["paper"]
            for k in ("lateral_rms_cm", "altitude_rms_cm"):
                pv = ex.PAPER.get(name, {}).get(k)
                if pv is None or k not in s0:
                    continue
                rows.append([name, k, f"{pv:g}", _pm(s0, k), _ratio(s0[k], float(pv)), _pm(s1, k),
                             _ratio(s1[k], float(pv))])
        L.append(format_table(rows, head=head, markdown=True))
        L.append("")

    # Fig. 8A analogue
    if "hover_5cm" in allres and result["onboard"]:
        L.append("## Onboard vs offboard computation (Fig. 8A analogue)")
        L.append("")

        def b(s: Mapping[str, Any]) -> Tuple[float, float]:
            return (s["lateral_rms_cm"], s["lateral_rms_cm_sd"])

        nan = (float("nan"), 0.0)
        mf = allres.get("mocap_feedback", {})

        def bm(stack: str) -> Tuple[float, float]:
            s = mf.get(stack)
            return b(s) if s and "lateral_rms_cm" in s else nan

        bars = {
            "mocap feedback\n(hover 5 cm)": {"paper": (ex.PAPER_DERIVED["mocap_feedback_hover_lateral_rms_cm"], 0.0),
                                             "twin paper stack": bm("paper"), "twin hoverfly stack": bm("hoverfly")},
            "onboard sensing,\noffboard computation\n(hover 5 cm)": {
                "paper": (3.24, 0.0), "twin paper stack": b(allres["hover_5cm"]["paper"]),
                "twin hoverfly stack": b(allres["hover_5cm"]["hoverfly"])},
            "onboard sensing\n+ computation\n(hover 5 cm, twin only)": {
                "paper": nan, "twin paper stack": b(result["onboard"]["paper"]),
                "twin hoverfly stack": b(result["onboard"]["hoverfly"])},
        }
        if "mcu_hover" in allres:
            bars["onboard sensing\n+ computation\n(mcu_hover, 7.5 cm)"] = {
                "paper": (2.17, 0.0), "twin paper stack": b(allres["mcu_hover"]["paper"]),
                "twin hoverfly stack": b(allres["mcu_hover"]["hoverfly"])}
        if figures:
            p = fig_computation(out, bars)
            L.append(f"![computation]({p.name})")
            L.append("")
        L.append("Motion-capture feedback: mocap_feedback flies the controller on the motion-capture pose "
                 "(flight_params nav_source = 1; docs/experiments.md, 'Motion-capture feedback'), lateral RMS: "
                 f"paper stack {_pm(mf['paper'], 'lateral_rms_cm') if 'paper' in mf else 'not run'}, hoverfly "
                 f"stack {_pm(mf['hoverfly'], 'lateral_rms_cm') if 'hoverfly' in mf else 'not run'} cm; the "
                 "paper's bar is derived from its text ('onboard sensing raised hover position error by 65 %': 3.24 / 1.65 = "
                 f"{ex.PAPER_DERIVED['mocap_feedback_hover_lateral_rms_cm']:.2f} cm). "
                 "hover_5cm offboard (float64 twin, without_mcu) vs onboard (C float32, with_mcu), lateral RMS: "
                 f"paper stack {_pm(allres['hover_5cm']['paper'], 'lateral_rms_cm')} vs "
                 f"{_pm(result['onboard']['paper'], 'lateral_rms_cm')} cm; hoverfly stack "
                 f"{_pm(allres['hover_5cm']['hoverfly'], 'lateral_rms_cm')} vs "
                 f"{_pm(result['onboard']['hoverfly'], 'lateral_rms_cm')} cm.")
        L.append("")

    # sensitivity
    if result["sensitivity"]:
        L.append("## Sensitivity (paper stack, plant parameter x 0.5 / x 1.5, the flight software unchanged)")
        L.append("")
        for name, d in result["sensitivity"].items():
            base = d["base"]
            L.append(f"**{name}** (seeds {list(range(base['n']))}); baseline: "
                     + ", ".join(f"{k} {base[k]:.2f}" for k in SENSITIVITY_METRICS) + ". Cells: value (change vs baseline).")
            L.append("")
            head = ["parameter", "factor"] + list(SENSITIVITY_METRICS)
            rows = []
            for r in d["rows"]:
                s = r["summary"]
                cells = []
                for k in SENSITIVITY_METRICS:
                    v, b0 = s[k], base[k]
                    ch = f"{100 * (v - b0) / b0:+.0f} %" if b0 and math.isfinite(b0) and abs(b0) > 1e-9 else "—"
                    cells.append(f"{v:.2f} ({ch})")
                rows.append([f"{r['label']} ({r['param']})", f"x{r['factor']:g}"] + cells)
            L.append(format_table(rows, head=head, markdown=True))
            L.append("")

    # figures of each flight
    if figures and flights:
        from .plots import plot_flight

        L.append("## Flights (first seed): desired, estimated and measured per axis; top and side views")
        L.append("")
        for (name, key), fl in flights.items():
            files = plot_flight(fl, out, f"{name}_{key}", takeoff_s=ex.TAKEOFF_S,
                                title=f"{name}, {key} stack, {fl.computer} computer, seed {fl.seed}")
            L.append(f"**{name}, {key} stack** — " + " ".join(f"![{f.stem}]({f.name})" for f in files))
            L.append("")

    # parameters
    L.append("## Every parameter the run used")
    L.append("")
    L.append("Experiments (hoverfly.experiments.SPECS):")
    L.append("")
    for name in allres:
        s = ex.SPECS[name]
        L.append(f"- `{name}`: {s.title}; {s.computer} computer, {s.config}; height {100 * s.height_m:g} cm; "
                 f"{s.short_duration_s if result['short'] else s.duration_s:g} s"
                 + (f"; trajectory {dict(s.trajectory)}" if s.trajectory else "")
                 + (f"; assumptions: {'; '.join(s.assumptions)}" if s.assumptions else ""))
    L.append("")
    L.append("Flight-software parameters (make_params(stack, robot overrides), without_mcu; the with_mcu "
             "robot differs in its mass-derived entries, listed after the description):")
    L.append("")
    r0 = load_robot("hsiao2026", "without_mcu")
    pp_ = firmware.make_params("paper", r0.firmware_overrides("paper"))
    ph_ = firmware.make_params("hoverfly", r0.firmware_overrides("hoverfly"))
    L.append("| parameter | paper | hoverfly | recommended (what-if) |")
    L.append("|---|---|---|---|")
    for k in pp_:
        rec = RECOMMENDED_HOVERFLY.get(k)
        L.append(f"| {k} | {_fmtp(pp_[k])} | {_fmtp(ph_[k])} | {'' if rec is None else _fmtp(rec)} |")
    L.append("")
    for cfg in ("without_mcu", "with_mcu"):
        r = load_robot("hsiao2026", cfg)
        L.append(f"### Robot description, {cfg}")
        L.append("")
        L.append(r.describe())
        L.append("")
    p = out / "report.md"
    p.write_text("\n".join(L) + "\n")
    return p


def _fmtp(v: Any) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(x):.6g}" for x in v) + "]"
    return f"{float(v):.6g}"


def from_args(args: Any) -> int:
    names = args.experiments.split(",") if getattr(args, "experiments", None) else None
    for n in names or []:
        if n not in ex.EXPERIMENTS:
            raise ValueError(f"unknown experiment {n!r}: one of {', '.join(ex.EXPERIMENTS)}")
    run_report(repeats=args.repeats, out=args.out, json_path=args.json, short=args.short, names=names,
               sensitivity=not args.no_sensitivity, progress=not args.quiet)
    return 0
