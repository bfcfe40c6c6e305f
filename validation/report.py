"""The validation report: figures (PNG), ``report.md`` and ``metrics.json``."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from validation.compare import (ANGLES, CHANNELS, LAGS, StatsResult, TraceResult,  # noqa: E402
                                angle_difference)
from validation.jsbsim_model import EARTHS  # noqa: E402
from validation.paper_errors import error_table  # noqa: E402
from validation.runner import STATES  # noqa: E402
from validation.scenarios import KINDS  # noqa: E402

UNITS = {"phi": "rad", "theta": "rad", "psi": "rad", "Va": "m/s", "alpha": "rad", "beta": "rad",
         "p": "rad/s", "q": "rad/s", "r": "rad/s", "h": "m"}
TRACE_KINDS = ("open_loop", "pid", "wind", "gust")
# The flat-earth thresholds of the validation: max |x8jax - JSBSim| over 20 s.
THRESHOLDS = {kind: {"phi": 1e-5, "theta": 1e-5, "alpha": 1e-5, "beta": 1e-5, "Va": 1e-4}
              for kind in TRACE_KINDS}
THRESHOLDS["turbulence_trace"] = {"phi": 1e-4, "theta": 1e-4, "alpha": 1e-4, "beta": 1e-4}


def threshold_failures(results) -> list[str]:
    """Every flat-earth (scenario, state) beyond its threshold, as readable lines."""
    failures = []
    for r in results:
        limits = THRESHOLDS.get(r.scenario.kind, {}) if r.earth == "flat" else {}
        for state, limit in limits.items():
            if not r.max_abs_err[state] <= limit:
                failures.append(f"{r.scenario.name} ({r.earth}): {state} "
                                f"{r.max_abs_err[state]:.3e} > {limit:.0e}")
    return failures


def metrics(results, speed: dict | None) -> dict:
    rows = [{"name": r.scenario.name, "kind": r.scenario.kind, "earth": r.earth,
             "variant": r.scenario.variant, "max_abs_err": dict(r.max_abs_err)}
            for r in results]
    stats = [{"name": r.scenario.name, "earth": r.earth, "episodes_x8jax": r.episodes[0],
              "seeds_jsbsim": r.episodes[1], "lags_s": list(LAGS),
              **{source: {c: {k: v for k, v in getattr(r, source)[c].items() if k != "rms_time"}
                          for c in CHANNELS} for source in ("jax", "jsbsim", "dryden")},
              "developed": r.developed}
             for r in results if isinstance(r, StatsResult)]
    out = {"scenarios": rows, "thresholds_flat": THRESHOLDS,
           "threshold_failures": threshold_failures(results), "turbulence_statistics": stats}
    if speed is not None:
        out["speed"] = speed
    return out


# --- figures ------------------------------------------------------------------------------------

ROW_GROUPS = (("phi", "theta", "psi"), ("Va",), ("alpha", "beta"), ("p", "q", "r"), ("h",))
EARTH_STYLE = {"flat": "--", "wgs84": ":"}


def trace_figure(by_earth: dict, path: Path) -> None:
    """Overlay of x8jax and JSBSim (both Earths) per state, and |difference| on a log scale."""
    any_result = next(iter(by_earth.values()))
    t = any_result.jax["t"]
    fig, axes = plt.subplots(len(ROW_GROUPS), 2, figsize=(12, 2.3 * len(ROW_GROUPS)),
                             sharex=True)
    for (left, right), group in zip(axes, ROW_GROUPS):
        for i, state in enumerate(group):
            color = f"C{i}"
            left.plot(t, any_result.jax[state], color=color, lw=1.4, label=f"{state} x8jax")
            for earth, r in by_earth.items():
                left.plot(t, r.jsbsim[state], color=color, lw=0.9, ls=EARTH_STYLE[earth],
                          label=f"{state} JSBSim {earth}")
                d = (angle_difference(r.jax[state], r.jsbsim[state]) if state in ANGLES
                     else r.jax[state] - r.jsbsim[state])
                right.semilogy(t, np.maximum(np.abs(d), 1e-16), color=color, lw=0.8,
                               ls=EARTH_STYLE[earth], label=f"{state} {earth}")
        unit = UNITS[group[0]]
        left.set_ylabel(f"{', '.join(group)} [{unit}]")
        right.set_ylabel(f"|x8jax - JSBSim| [{unit}]")
        left.legend(fontsize=6, ncol=len(group), loc="best")
        right.legend(fontsize=6, ncol=len(group), loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    s = any_result.scenario
    fig.suptitle(f"{s.name} ({s.kind}, {s.variant}): solid x8jax, dashed JSBSim flat, "
                 f"dotted JSBSim wgs84", fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.95, bottom=0.06, hspace=0.12, wspace=0.22)
    fig.savefig(path, dpi=72)
    plt.close(fig)


def stats_figure(by_earth: dict, path: Path) -> None:
    """Ensemble RMS of the turbulence channels against time, and their autocorrelation."""
    fig, axes = plt.subplots(2, len(CHANNELS), figsize=(12, 6))
    for earth, r in by_earth.items():
        t = np.arange(r.jax_rms_time.shape[0]) * 0.01
        style = "-" if earth == "flat" else ":"
        for i, c in enumerate(CHANNELS):
            axes[0, i].plot(t, r.jax_rms_time[:, i], style, color="tab:blue", lw=1,
                            label=f"x8jax {earth} (jax.random)")
            axes[0, i].plot(t, r.jsbsim_rms_time[:, i], style, color="tab:orange", lw=1,
                            label=f"JSBSim {earth}")
            axes[1, i].plot(LAGS, r.jax[c]["acf"], "o" + style, color="tab:blue",
                            label=f"x8jax {earth}")
            axes[1, i].plot(LAGS, r.jsbsim[c]["acf"], "s" + style, color="tab:orange",
                            label=f"JSBSim {earth}")
    r = next(iter(by_earth.values()))
    for i, c in enumerate(CHANNELS):
        t = np.arange(1, len(r.dryden[c]["rms_time"]) + 1) * 0.01
        axes[0, i].plot(t, r.dryden[c]["rms_time"], "k--", lw=1, label="discrete Dryden")
        axes[1, i].plot(LAGS, r.dryden[c]["acf"], "k--", label="discrete Dryden")
        axes[0, i].set_title(f"turbulence {c}: ensemble RMS [m/s]", fontsize=9)
        axes[1, i].set_title(f"turbulence {c}: autocorrelation (t >= 10 s)", fontsize=9)
        axes[0, i].set_xlabel("t [s]")
        axes[1, i].set_xlabel("lag [s]")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    jax_n, jsb_n = r.episodes
    fig.suptitle(f"{r.scenario.name}: {jax_n} x8jax episodes, {jsb_n} JSBSim seeds", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.9, bottom=0.09, hspace=0.4, wspace=0.25)
    fig.savefig(path, dpi=72)
    plt.close(fig)


# --- markdown -----------------------------------------------------------------------------------

def fmt(x: float) -> str:
    return f"{x:.1e}"


def table(header, rows) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(str(c) for c in row) + " |" for row in rows)]


def headline_rows(results):
    worst = defaultdict(lambda: defaultdict(float))
    for r in results:
        for state, v in r.max_abs_err.items():
            key = (r.scenario.kind, r.earth)
            worst[key][state] = max(worst[key][state], v)
    for kind in KINDS:
        for earth in EARTHS:
            if (kind, earth) in worst:
                yield [kind, earth, *(fmt(worst[(kind, earth)][s]) for s in STATES)]


def stats_rows(stats):
    for r in stats:
        for c in CHANNELS:
            yield [r.scenario.turbulence_level, r.earth, c,
                   f"{r.jax[c]['rms']:.3f} ± {r.jax[c]['rms_se']:.3f}",
                   f"{r.jsbsim[c]['rms']:.3f} ± {r.jsbsim[c]['rms_se']:.3f}",
                   f"{r.dryden[c]['rms']:.3f}",
                   " / ".join(f"{x:.3f}" for x in r.jax[c]["acf"]),
                   " / ".join(f"{x:.3f}" for x in r.jsbsim[c]["acf"]),
                   " / ".join(f"{x:.3f}" for x in r.dryden[c]["acf"])]


def developed_rows(stats):
    for r in stats:
        d = r.developed
        if d is None:
            continue
        for c in CHANNELS:
            ours, jsb = d["jax_stationary"][c], d["jsbsim_developed"][c]
            yield [r.scenario.turbulence_level, c,
                   f"{r.jax[c]['rms']:.3f} ± {r.jax[c]['rms_se']:.3f}",
                   f"{ours['rms']:.3f} ± {ours['rms_se']:.3f}",
                   f"{jsb['rms']:.3f} ± {jsb['rms_se']:.3f}",
                   f"{100 * (ours['rms'] / jsb['rms'] - 1):+.1f} %",
                   " / ".join(f"{x:.3f}" for x in ours["acf"]),
                   " / ".join(f"{x:.3f}" for x in jsb["acf"])]


def developed_section(stats) -> list[str]:
    """The stationary start of the paper's scenarios against JSBSim's developed turbulence."""
    rows = list(developed_rows(stats))
    if not rows:
        return []
    d = next(r.developed for r in stats if r.developed is not None)
    return [
        "## Stationary start against developed turbulence", "",
        "The paper's JSBSim 1.1.13 never reset its turbulence filters, so its episodes began in "
        "developed turbulence; x8jax's scenarios therefore draw the six filter states at reset "
        "from their stationary law (closed form, `wind.stationary_turbulence`). Here x8jax "
        f"episodes started that way ({d['episodes'][0]} per level, 20 s) are compared with JSBSim "
        f"1.3 flights over the flat Earth whose last 20 s follow a {d['burn_in_s']:.0f} s burn-in "
        f"({d['episodes'][1]} seeds per level), same PID and light wind, the wind made "
        "horizontal and the pitch target set to hold 600 m so that the burn-in ends at the "
        "episodes' altitude (JSBSim's measured window spans "
        f"{d['jsbsim_altitude_range'][0]:.0f}-{d['jsbsim_altitude_range'][1]:.0f} m). RMS over the "
        "20 s (± standard error over episodes), autocorrelation at lags "
        f"{', '.join(str(l) for l in LAGS)} s over the second half; the zero-start x8jax "
        "ensemble of the section above for comparison. Read the difference with the "
        "altitudes in mind: after the burn-in JSBSim's flights have wandered over the range "
        "above, and below 610 m (2000 ft) the Milspec intensity falls steeply with altitude "
        "(the blend from 0.1 W20 at 1000 ft), so its developed ensemble is expected to lie "
        "below x8jax's, drawn at exactly 600 m. The filters themselves agree trace by trace "
        "(`turbulence_trace`), and with the closed form when run long at fixed conditions "
        "(`tests/test_wind.py`).", "",
        *table(["level", "channel", "RMS x8jax zero start", "RMS x8jax stationary",
                "RMS JSBSim developed", "stationary vs developed", "acf x8jax stationary",
                "acf JSBSim developed"], rows), ""]


def paper_agents_section(folder) -> list[str]:
    """The paper's own trained agents flown in x8jax (`python -m experiments paper-agents`):
    its signed errors against the paper, from the records in ``folder`` if they exist."""
    path = Path(folder) / "summary.json"
    lines = ["## The paper's agents in x8jax", ""]
    if not path.exists():
        return lines + [f"Not run yet: `python -m experiments paper-agents --out {folder}` flies "
                        "the paper's published PPO and SAC checkpoints and the PID on the "
                        "paper's protocol; this section then summarises it.", ""]
    records = json.loads(path.read_text())
    return lines + [
        f"From `{path}` ({len(records)} settings; the full tables are in its `report.md`). The "
        "paper's published PPO and SAC checkpoints, read without torch, flown in x8jax on the "
        "paper's protocol, with x8jax's PID beside them: mean signed error against the paper's "
        "Tables 5 and 6 (no wind) and Figures 4 and 5 (wind), with random evaluation keys and "
        "with the paper's own evaluation randomness replayed (its seeds, directions and "
        "JSBSim turbulence stream, the filter state carried across episodes).", "",
        error_table(records) or "(no setting with a paper value)", ""]


def write_report(out: Path, results: list, speed: dict | None, context: dict) -> Path:
    """Figures, report.md and metrics.json in ``out``; returns the report's path."""
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    grouped = defaultdict(dict)
    for r in results:
        grouped[r.scenario.name][r.earth] = r
    for name, by_earth in grouped.items():
        first = next(iter(by_earth.values()))
        (stats_figure if isinstance(first, StatsResult) else trace_figure)(
            by_earth, figures / f"{name}.png")
    (out / "metrics.json").write_text(json.dumps(metrics(results, speed), indent=1))

    traces = [r for r in results if isinstance(r, TraceResult)]
    stats = [r for r in results if isinstance(r, StatsResult)]
    failures = threshold_failures(results)
    lines = [
        "# x8jax against JSBSim: cross-validation report", "",
        f"`{context['command']}` on {context['machine']}; JSBSim {context['jsbsim']}, "
        f"jax {context['jax']} in float64; {len(grouped)} scenarios x {len(EARTHS)} Earth modes "
        f"in {context['elapsed']:.0f} s.", "",
        "Every scenario is flown for 20 s at 100 Hz from the paper's initial condition (600 m, "
        "u = 16.97 m/s, level, untrimmed) by x8jax (`lax.scan` over `simulator.step`) and by "
        "JSBSim 1.3 flying an X8 aircraft generated from the same `X8Params` "
        "(`validation/jsbsim_model.py`). Both run the same controller code: open-loop inputs, "
        "or the paper's PID through the `Policy` interface with the environment's observation and "
        "airspeed PI. `flat` flies JSBSim over a nearly flat planet (radius 1000 x Earth, not "
        "rotating, no J2; x8jax gets that planet's gravity at 600 m); `wgs84` flies JSBSim's "
        "default rotating WGS84 Earth (the paper's setting) against x8jax exactly as the "
        "environment runs it (g = 9.80665 m/s^2).", "",
        "## Headline: largest absolute error per state, worst scenario of each kind", "",
        "Units: rad, m/s, rad/s, m. For `turbulence_stats` the figure is the difference between "
        "the two ensembles' standard deviations of the state (different random streams), not a "
        "trace error.", "",
        *table(["kind", "earth", *STATES], headline_rows(results)), "",
        "## Thresholds (flat Earth)", "",
        "phi, theta, alpha, beta within 1e-5 rad and Va within 1e-4 m/s over 20 s for open loop, "
        "PID, wind and gusts; turbulence traces with JSBSim's own normal deviates within 1e-4 "
        "rad.", "",
        ("**All thresholds hold.**" if not failures else
         "**Thresholds not met:**\n\n" + "\n".join(f"- {f}" for f in failures)), "",
        "## Every scenario", "",
        *table(["scenario", "kind", "variant", "earth", *STATES],
               ([r.scenario.name, r.scenario.kind, r.scenario.variant, r.earth,
                 *(fmt(r.max_abs_err[s]) for s in STATES)] for r in results)), "",
    ]
    lines += wgs84_section(traces, context)
    lines += [
        "## Turbulence in distribution", "",
        "x8jax with its own `jax.random` normals against JSBSim over scattered seeds (not 1..n: "
        "minstd_rand0 streams of small consecutive seeds are multiples of one another). Linear "
        "turbulence channels (u, v, w) recovered from the total wind; RMS over the 20 s and the "
        "episodes (± standard error over episodes), autocorrelation at lags "
        f"{', '.join(str(l) for l in LAGS)} s over the second half. The reference is JSBSim's "
        "discrete Milspec (MIL-HDBK-1797) filters from rest at the mean airspeed: first-order "
        "forms with time constants L_u / V (u) and L / (2 V) (v, w). The u channel's 30 s time "
        "constant keeps it far from stationary within 20 s. Trace-by-trace agreement with "
        "JSBSim's own normals is in the `turbulence_trace` rows above.", "",
    ]
    if stats:
        episodes = stats[0].episodes
        lines += [f"Ensembles: {episodes[0]} x8jax episodes, {episodes[1]} JSBSim seeds per "
                  "level and Earth.", "",
                  *table(["level", "earth", "channel", "RMS x8jax [m/s]", "RMS JSBSim [m/s]",
                          "RMS Dryden [m/s]", "acf x8jax", "acf JSBSim", "acf Dryden"],
                         stats_rows(stats)), ""]
    lines += developed_section(stats)
    lines += paper_agents_section(context.get("paper_agents", "results/paper-agents"))
    lines += speed_section(speed)
    lines += [
        "## What had to match, and what was found", "",
        "- **ISA constants.** JSBSim's standard atmosphere uses a sea-level pressure of "
        "2116.228 lbf/ft^2 (101325.54 Pa) and R = 8314.32 / 28.9645 J/(kg K); with the "
        "textbook 101325 Pa and 287.05287 the density at 600 m was 7.9e-6 too low, which gave "
        "1.3e-4 m/s airspeed errors in open loop. x8jax's `atmosphere.py` now uses JSBSim's "
        "values (density agrees to 1e-11).",
        "- **The initial frame sees still air.** The IC wind of JSBSim is unusable, so the "
        "wind is written after `run_ic`: the derivatives of the first integration step and the "
        "first observation (airspeed, alpha, beta) are those of still air. x8jax computed them "
        "with the episode's wind, which moved wind scenarios by 1e-2 rad; `wind.init_wind` now "
        "starts in still air, as the paper's simulator did.",
        "- **Turbulence airspeed.** JSBSim 1.3.3 scales its Milspec filters with |v_body - "
        "R (steady wind)| of the new frame (turbulence excluded); confirmed bitwise against "
        "`atmosphere/turb-*-fps`, as x8jax does.",
        "- **Wind heading.** JSBSim rotates the linear turbulence with the wind heading of the "
        "previous frame; the runner sets `atmosphere/psiw-rad` before the first frame (writing it "
        "rewrites the wind as horizontal, so the components are written again after it).",
        "- **Random numbers.** `validation/jsbsim_rng.py` (minstd_rand0, generate_canonical, "
        "Marsaglia polar with its cached value) reproduces JSBSim's normals exactly; turbulence "
        "is switched on after `run_ic`, so no normals are spent inside it (switched on before, "
        "`run_ic` consumes two frames, eight normals).",
        "- **Units.** The generated XML is in JSBSim's native units (slug, ft, lbf), so JSBSim's "
        "rounded conversion constants (kgtoslug = 0.06852168) never apply.",
        "- **Filters.** `dt` is set before the model is loaded (the filters freeze it); the "
        "rate limit is an `<actuator>` after the filter, keeping its state before the clip.",
        "",
        "## Figures", "",
        *(f"- [{name}](figures/{name}.png)" for name in grouped), "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def wgs84_section(traces, context) -> list[str]:
    gravity = context.get("effective_gravity")
    rows = [r for r in traces if r.earth == "wgs84" and "effective_gravity_err" in r.extra]
    if not rows:
        return []
    return [
        "## Why `wgs84` differs", "",
        "JSBSim's default Earth rotates and has J2 gravity: at latitude 0 and 600 m the "
        "gravitation is 9.8124 m/s^2 and the centripetal acceleration of the Earth's rotation "
        "takes 0.034 off it, so the aircraft feels "
        f"g = {gravity:.4f} m/s^2 instead of x8jax's 9.80665; the aircraft also starts with the "
        "Earth's rotation rate in its inertial body rates (gyroscopic coupling) and feels "
        "Coriolis accelerations. The flat-Earth model differs by these terms only. Giving x8jax "
        "the effective gravity (a parameter, `X8Params.gravity`) removes most of the difference; "
        "what remains is Coriolis and Earth-rate coupling, amplified where the PID saturates "
        "(hard targets) and by open-loop lateral modes (the `gryte` doublets):", "",
        *table(["scenario", "state", "x8jax g = 9.80665", f"x8jax g = {gravity:.4f}"],
               ([r.scenario.name, s, fmt(r.max_abs_err[s]),
                 fmt(r.extra["effective_gravity_err"][s])]
                for r in rows for s in ("phi", "theta", "Va"))), "",
    ]


def speed_section(speed: dict | None) -> list[str]:
    if speed is None:
        return []
    return [
        "## Speed, side by side", "",
        f"Measured one after the other in this run on {speed['machine']} (other jobs may share "
        "the machine: compare the ratio).", "",
        *table(["simulator", "setting", "steps/s"], [
            ["JSBSim 1.3 (one process)", "env-like step: 3 commands, run(), 8 reads",
             f"{speed['jsbsim_env_like_steps_per_s']:,.0f}"],
            ["JSBSim 1.3 (one process)", "bare run()",
             f"{speed['jsbsim_run_only_steps_per_s']:,.0f}"],
            ["x8jax (float32)", f"AttitudeEnv.step + PID, batch {speed['x8jax_batch']}, "
             f"scan of {speed['x8jax_scan_steps']}", f"{speed['x8jax_env_steps_per_s']:,.0f}"],
        ]), "",
        f"x8jax / JSBSim (env-like): **{speed['ratio']:.1f}x**.", "",
    ]
