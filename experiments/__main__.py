"""Command line: ``python -m experiments run SWEEP [options]``, ``python -m experiments list`` and
``python -m experiments paper-agents [options]`` (the paper's own trained agents in x8jax)."""

from __future__ import annotations

import argparse
import sys

from experiments.controllers import controller_names
from experiments.presets import PRESETS
from experiments.sweeps import SWEEPS, expand


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("x8jax")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def csv_list(text):
    return [t for t in text.split(",") if t] if text else None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments",
                                     description="Regenerate the paper's results with x8jax.")
    parser.add_argument("--version", action="version", version=f"x8jax {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a sweep and write summary.json and summary.md")
    run.add_argument("sweep", help=f"one of {', '.join(sorted(SWEEPS))}")
    run.add_argument("--out", default=None, help="output directory (default results/SWEEP)")
    run.add_argument("--preset", default="quick", help=f"one of {', '.join(PRESETS)}")
    run.add_argument("--seeds", type=int, default=None,
                     help="seeds trained together per run (default: the preset's)")
    run.add_argument("--key-sets", type=int, default=None,
                     help="evaluation key sets per wind setting (default: the preset's)")
    run.add_argument("--algos", default=None, help=f"comma list of {', '.join(controller_names())}")
    run.add_argument("--variants", default=None, help="comma list, e.g. base,caps,avp")
    run.add_argument("--dry-run", action="store_true", help="list the runs and stop")
    lst = sub.add_parser("list", help="list sweeps, presets, the runs they expand to and "
                                      "their estimated cost on this device")
    lst.add_argument("sweep", nargs="?", default=None)
    lst.add_argument("--preset", default=None, help="estimate one preset (default: all)")
    agents = sub.add_parser("paper-agents",
                            help="fly the paper's published PPO/SAC checkpoints and the PID on the "
                                 "paper's protocol")
    agents.add_argument("--models", default=None,
                        help="checkpoints ALGO/VARIANT/seed_N.pt (default ../shared/paper-models)")
    agents.add_argument("--out", default=None,
                        help="output directory (default results/paper-agents)")
    agents.add_argument("--key-sets", type=int, default=4,
                        help="evaluation key sets per wind setting (PRNGKey(0..N-1))")
    agents.add_argument("--algos", default=None, help="comma list of ppo, sac (default: all)")
    agents.add_argument("--variants", default=None,
                        help="comma list of base, caps, avp, turbulence, gusts (default: all)")
    agents.add_argument("--refs", default=None,
                        help="comma list of easy, medium, hard: fly only these (default: all)")
    agents.add_argument("--levels", default=None,
                        help="comma list of wind levels off, light, moderate, severe: fly only "
                             "these (default: all)")
    fly = sub.add_parser("fly", help="fly one saved policy or paper checkpoint on one setting: "
                                     "metrics, trajectory PNG and CSV")
    fly.add_argument("--policy", required=True,
                     help="a saved policy directory (policy.json) or a paper .pt checkpoint")
    fly.add_argument("--scenario", default="nominal")
    fly.add_argument("--level", default="off")
    aim = fly.add_mutually_exclusive_group()
    aim.add_argument("--refs", default="easy", help="reference set: easy, medium or hard")
    aim.add_argument("--target", nargs=2, type=float, metavar=("PHI", "THETA"),
                     help="one target, degrees")
    fly.add_argument("--out", default="results/fly", help="output directory")
    args = parser.parse_args(argv)

    try:
        if (args.command in ("run", "paper-agents", "fly") and args.out is not None
                and not getattr(args, "dry_run", False)):
            from experiments.runner import ensure_writable
            ensure_writable(args.out)
        if args.command == "fly":
            from experiments.fly import fly as fly_policy
            fly_policy(args.policy, args.scenario, args.level, args.refs, args.target, args.out)
            return 0
        if args.command == "paper-agents":
            from experiments.paper_agents import DEFAULT_OUT, run_paper_agents
            run_paper_agents(args.models, args.out or DEFAULT_OUT, args.key_sets,
                             csv_list(args.algos), csv_list(args.variants), csv_list(args.refs),
                             csv_list(args.levels))
            return 0
        if args.command == "list":
            list_sweeps([args.sweep] if args.sweep else sorted(SWEEPS),
                        [args.preset] if args.preset else list(PRESETS))
            return 0
        if args.preset not in PRESETS:
            raise ValueError(f"unknown preset {args.preset!r}; choose one of {sorted(PRESETS)}")
        algos, variants = csv_list(args.algos), csv_list(args.variants)
        runs = expand(args.sweep, algos, variants)
        if args.dry_run:
            for r in runs:
                print(f"{r.controller}/{r.variant} trained on {r.train_scenario}: "
                      + ", ".join(f"{e.scenario}/{e.level}/{e.refs}" for e in r.evaluations))
            return 0
        from experiments.runner import run_sweep  # imports JAX work only when running
        run_sweep(args.sweep, args.out or f"results/{args.sweep}", args.preset, args.seeds, algos,
                  variants, key_sets=args.key_sets)
        return 0
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


def list_sweeps(names, presets) -> None:
    """Each sweep's runs with the estimated wall time per preset on the current device."""
    import jax
    from experiments.controllers import get_controller
    from experiments.costs import CPU, estimate, format_seconds
    from experiments.presets import key_sets_for, seeds_for
    from x8jax import make_params

    for preset in presets:
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    platform = jax.devices()[0].platform
    print(f"estimates for this device ({platform}; measured on a {CPU} where it says cpu), "
          f"per preset: {', '.join(presets)}")
    for name in names:
        runs = expand(name)
        totals = dict.fromkeys(presets, 0.0)
        lines = []
        for r in runs:
            controller = get_controller(r.controller)
            cells = []
            for preset in presets:
                n_seeds = seeds_for(preset, controller)
                n_evals = sum(key_sets_for(preset, controller, e.scenario)
                              for e in r.evaluations)
                seconds, text = estimate(platform, controller, r.variant, preset,
                                         make_params(r.train_scenario), n_seeds, n_evals)
                totals[preset] = None if seconds is None or totals[preset] is None else (
                    totals[preset] + seconds)
                cells.append(f"{preset} {text}")
            lines.append(f"  {r.controller}/{r.variant} trained on {r.train_scenario}: "
                         f"{len(r.evaluations)} evaluation(s); " + ", ".join(cells))
        total = ", ".join(f"{p} {'?' if t is None else '~' + format_seconds(t)}"
                          for p, t in totals.items())
        print(f"{name}: {len(runs)} run(s); total {total}")
        print("\n".join(lines))
    print("presets:", ", ".join(f"{k} ({v['description']}, {v['seeds']} seed(s)"
                                + "".join(f"; {c} {n}" for c, n in
                                          v.get("seeds_per_controller", {}).items()) + ")"
                                for k, v in PRESETS.items()))


if __name__ == "__main__":
    sys.exit(main())
