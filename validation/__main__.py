"""``python -m validation [--out DIR] [--quick]``: x8jax against JSBSim, scenario by scenario.

Writes ``DIR/report.md`` (tables, explanations, speed), ``DIR/figures/*.png`` and
``DIR/metrics.json``. ``--quick`` flies one scenario of each kind (and the variants) with small
ensembles. Exits with status 1 when a flat-Earth threshold fails.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jsbsim  # noqa: E402

from validation import compare, report, speed  # noqa: E402
from validation.jsbsim_model import EARTHS  # noqa: E402
from validation.scenarios import scenarios  # noqa: E402
from x8jax import x8_params  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m validation",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/validation", help="output directory")
    parser.add_argument("--quick", action="store_true", help="a subset, small ensembles")
    parser.add_argument("--paper-agents", default="results/paper-agents",
                        help="output of `python -m experiments paper-agents` to summarise in the "
                             "report's section on the paper's agents (skipped if absent)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    jsbsim_seeds, jax_episodes = (16, 64) if args.quick else (64, 256)
    developed_seeds = 8 if args.quick else 16  # JSBSim flights of 120 s: the slow part
    chosen = scenarios(args.quick)
    gravity = compare.effective_gravity_wgs84(x8_params())
    results = []
    total = len(chosen) * len(EARTHS)
    for s in chosen:
        for earth in EARTHS:
            t = time.perf_counter()
            if s.kind == "turbulence_stats":
                r = compare.run_stats(s, earth, jsbsim_seeds, jax_episodes,
                                      developed_seeds=developed_seeds)
            else:
                r = compare.run_trace(s, earth)
                if earth == "wgs84":
                    r.extra["effective_gravity_err"] = compare.max_abs_errors(
                        compare.fly_jax(s.params.replace(gravity=gravity),
                                        s.plan(compare.scenario_normals(s, compare.STEPS))),
                        r.jsbsim)
            results.append(r)
            worst = max(r.max_abs_err[k] for k in ("phi", "theta", "alpha", "beta"))
            print(f"[{len(results):3d}/{total}] {s.name:40s} {earth:5s} "
                  f"max angle err {worst:.2e} rad, Va {r.max_abs_err['Va']:.2e} m/s "
                  f"({time.perf_counter() - t:.1f} s, {time.perf_counter() - t0:.0f} s elapsed)",
                  flush=True)
    print("speed: JSBSim and x8jax side by side ...", flush=True)
    figures = speed.measure(x8_params(), args.quick)
    print(f"  JSBSim {figures['jsbsim_env_like_steps_per_s']:,.0f} steps/s, x8jax "
          f"{figures['x8jax_env_steps_per_s']:,.0f} env-steps/s ({figures['ratio']:.1f}x)")
    context = {"command": "python -m validation" + (" --quick" if args.quick else ""),
               "machine": figures["machine"], "jsbsim": jsbsim.__version__,
               "jax": jax.__version__, "elapsed": time.perf_counter() - t0,
               "effective_gravity": gravity, "paper_agents": args.paper_agents}
    path = report.write_report(Path(args.out), results, figures, context)
    failures = report.threshold_failures(results)
    print(f"report: {path} ({time.perf_counter() - t0:.0f} s)")
    for line in failures:
        print(f"THRESHOLD FAILED: {line}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
