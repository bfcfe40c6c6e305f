"""Command line: ``python -m experiments run SWEEP [options]``, ``python -m experiments list``,
``python -m experiments paper-agents [options]`` (the paper's own trained agents in x8jax),
``fly`` (one policy on one setting, with ``--video`` and ``--flightgear``), ``score`` (any
controller on the paper's protocol, `experiments.score`) and ``leaderboard``.

``run``, ``list`` and ``fly`` take ``--import MODULE`` (a module or a ``.py`` file, imported
first, so the controllers it registers can be named: docs/interfaces.md). ``run`` takes
``--set KEY=VALUE`` (repeatable) to override one field of the trained algorithms'
preset configs (``ALGO.KEY=VALUE`` for one algorithm), ``--devices N`` to split each training's
models over N local devices (``--cpu-devices N``: the CPU split into N devices, by default one
per core), ``--block-size B`` to train them in blocks of B (the same bits on any device count),
and ``--coordinator HOST:PORT --num-processes P --process-id I`` to train across hosts with
`jax.distributed` (docs/scaling.md).

A ``run`` holds a lock on its ``--out`` folder (a second run there stops at once, naming the
first), checks each run's estimated memory against the device's before compiling (``--dry-run``
shows it; ``--skip-memory-check``) and stops cleanly on SIGINT or SIGTERM, printing what it kept
and the command that resumes (`experiments.safety`, `x8jax.agents.interrupt`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

from experiments import safety
from experiments.cli_args import csv_list, import_modules, parse_overrides
from experiments.sweeps import SWEEPS, expand
from x8jax.agents import registry
from x8jax.agents.presets import PRESETS, check_preset
from x8jax.sim.wind import LEVELS
from x8jax.task.targets import REFERENCE_SETS

REFS = ", ".join(REFERENCE_SETS)


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("x8jax")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def add_import(parser) -> None:
    parser.add_argument("--import", action="append", default=[], dest="imports",
                        metavar="MODULE", help="import a module or path/to/file.py first, so "
                        "the controllers it registers can be named (repeatable; "
                        "docs/interfaces.md)")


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
    run.add_argument("--algos", default=None,
                     help=f"comma list of {', '.join(registry.names())} or one --import adds")
    add_import(run)
    run.add_argument("--variants", default=None, help="comma list, e.g. base,caps,avp")
    run.add_argument("--dry-run", action="store_true",
                     help="list the runs with their config ids, estimated memory and the "
                          "stale records --out holds of them, and stop")
    run.add_argument("--replace-stale", action="store_true",
                     help="remove the records and run directory a run left under an older "
                          "config id (a changed preset or code) and train it again; without "
                          "it they stay beside the new ones")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="settings",
                     help="override a field of the trained algorithms' preset configs "
                          "(repeatable; ALGO.KEY=VALUE for one algorithm), e.g. "
                          "--set ppo.learning_rate=1e-3")
    run.add_argument("--devices", type=int, default=None,
                     help="local devices each training's models are split over (default: the "
                          "fewest that hold them at the least models per device)")
    run.add_argument("--cpu-devices", type=int, default=None,
                     help="devices JAX's CPU backend is split into, set before JAX starts "
                          "(default: one per usable core, so the models' blocks train side by "
                          "side; 1: one device, as before 0.2.4; docs/scaling.md)")
    run.add_argument("--block-size", type=int, default=None,
                     help="train the models in blocks of this many, one program per device, "
                          "for the same bits on any number of devices and hosts (default: one "
                          "program over all devices; docs/scaling.md)")
    run.add_argument("--skip-memory-check", action="store_true",
                     help="train even where a run's estimated memory (parameters, optimiser, "
                          "replay, batch, times seeds; see --dry-run) exceeds what the device "
                          "has (GPU: its bytes_limit; CPU: MemAvailable)")
    run.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                     help="train across processes/hosts: process 0's address, given to "
                          "jax.distributed.initialize (docs/scaling.md)")
    run.add_argument("--num-processes", type=int, default=None,
                     help="with --coordinator: processes in the group (default: detected, "
                          "e.g. from SLURM)")
    run.add_argument("--process-id", type=int, default=None,
                     help="with --coordinator: this process's index, 0 writes the records")
    run.add_argument("--log", nargs=2, default=None, metavar=("KIND", "DIR"),
                     help="also write each training's progress metrics per seed for existing "
                          "tools: tensorboard DIR (tensorboardX event files) or wandb DIR "
                          "(offline runs); experiments/metric_logs.py")
    lst = sub.add_parser("list", help="list sweeps, presets, the runs they expand to and "
                                      "their estimated cost on this device")
    lst.add_argument("sweep", nargs="?", default=None)
    lst.add_argument("--preset", default=None, help="estimate one preset (default: all)")
    add_import(lst)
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
                        help=f"comma list of {REFS}: fly only these (default: all)")
    agents.add_argument("--levels", default=None,
                        help=f"comma list of wind levels {', '.join(LEVELS)}: fly only "
                             "these (default: all)")
    fly = sub.add_parser("fly", help="fly one saved policy or paper checkpoint on one setting: "
                                     "metrics, trajectory PNG and CSV")
    fly.add_argument("--policy", required=True,
                     help="a saved policy directory (policy.json) or a paper .pt checkpoint")
    fly.add_argument("--scenario", default="nominal")
    add_import(fly)
    fly.add_argument("--level", default="off")
    aim = fly.add_mutually_exclusive_group()
    aim.add_argument("--refs", default="easy", help=f"reference set: one of {REFS}")
    aim.add_argument("--target", nargs=2, type=float, metavar=("PHI", "THETA"),
                     help="one target, degrees")
    fly.add_argument("--out", default="results/fly", help="output directory")
    fly.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="settings",
                     help="fly a saved policy with a field of its config changed (repeatable), "
                          "e.g. TD-MPC2's evaluation planner: --set eval_max_std=0.2, "
                          "--set eval_action=prior; the trained parameters stay as they are")
    fly.add_argument("--video", default=None, metavar="PATH",
                     help="also write the flight as an animation: PATH ending in .gif (Pillow) "
                          "or .mp4 (pip install \"x8jax[video]\")")
    fly.add_argument("--fps", type=float, default=25.0,
                     help="--video frames per second of flight time (default 25)")
    fly.add_argument("--flightgear", default=None, metavar="HOST:PORT",
                     help="stream the flight to FlightGear as native-FDM UDP packets, e.g. "
                          "127.0.0.1:5550 for fgfs --fdm=null "
                          "--native-fdm=socket,in,50,,5550,udp")
    fly.add_argument("--speed", type=float, default=1.0,
                     help="--flightgear replay speed, times real time (default 1)")
    scoring = sub.add_parser("score", help="fly your controller on the paper's protocol and "
                                           "print it beside the PID and the published rows")
    scoring.add_argument("--policy", required=True, metavar="MODULE:NAME",
                         help="an x8jax.Policy, a JAX function obs -> action or a Python/numpy "
                              "callable obs -> action, as MODULE:NAME or path/to/file.py:NAME "
                              "(e.g. examples/my_controller.py:policy, x8jax:PID)")
    scoring.add_argument("--kind", default="auto", help="auto (default), policy, jax or numpy: "
                                                        "how to fly it (experiments/score.py)")
    scoring.add_argument("--scenario", default="nominal")
    scoring.add_argument("--level", default="off")
    scoring.add_argument("--refs", default=None,
                         help=f"comma list of {REFS} (default: all three without "
                              "wind, easy and medium under wind, as the paper)")
    scoring.add_argument("--seeds", type=int, default=1,
                         help="evaluation seeds (the sweeps' key sets 0 ... N-1; default 1)")
    scoring.add_argument("--out", default=None, help="output directory (default results/score)")
    board = sub.add_parser("leaderboard", help="write docs/leaderboard.md from the published "
                                               "results")
    board.add_argument("--out", default="docs/leaderboard.md", help="the Markdown file")
    args = parser.parse_args(argv)

    try:
        import_modules(getattr(args, "imports", None))
        if (args.command in ("run", "paper-agents", "fly", "score") and args.out is not None
                and not getattr(args, "dry_run", False)):
            from experiments.runner import ensure_writable
            ensure_writable(args.out)
        if args.command == "score":
            from experiments.score import DEFAULT_OUT, score
            score(args.policy, args.scenario, args.level, csv_list(args.refs), args.seeds,
                  args.kind, args.out or DEFAULT_OUT)
            return 0
        if args.command == "leaderboard":
            from experiments.score import leaderboard
            with open(args.out, "w") as f:
                f.write(leaderboard())
            print(f"wrote {args.out}")
            return 0
        if args.command == "fly":
            from experiments.fly import fly as fly_policy
            fly_policy(args.policy, args.scenario, args.level, args.refs, args.target, args.out,
                       video=args.video, fps=args.fps, flightgear=args.flightgear,
                       speed=args.speed, settings=args.settings)
            return 0
        if args.command == "paper-agents":
            from experiments.paper_agents import DEFAULT_OUT, run_paper_agents
            run_paper_agents(args.models, args.out or DEFAULT_OUT, args.key_sets,
                             csv_list(args.algos), csv_list(args.variants), csv_list(args.refs),
                             csv_list(args.levels))
            return 0
        if args.command == "list":
            from x8jax.agents.sharding import use_cpu_cores
            use_cpu_cores()  # as `run` will: the devices line says what a run splits over
            list_sweeps([args.sweep] if args.sweep else sorted(SWEEPS),
                        [args.preset] if args.preset else list(PRESETS))
            return 0
        check_preset(args.preset)
        start_processes(args.coordinator, args.num_processes, args.process_id, args.devices,
                        args.block_size, args.cpu_devices)
        algos, variants = csv_list(args.algos), csv_list(args.variants)
        runs = expand(args.sweep, algos, variants)
        overrides = parse_overrides(args.settings, runs, args.preset)
        from experiments.runner import check_counts
        check_counts(args.seeds, args.key_sets)
        if args.log is not None:
            from experiments.metric_logs import check_log
            check_log(args.log[0])
        if args.dry_run:
            dry_run(args, runs, overrides)
            return 0
        return train_sweep(args, runs, overrides, argv)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


def dry_run(args, runs, overrides: dict) -> None:
    """A line per run: its config id, evaluations, memory and the stale records of it that
    ``--out`` holds."""
    from experiments.controllers import run_setup
    from experiments.runner import load_records, run_fields, stale_records, stale_text
    footprints = safety.run_footprints(runs, args.preset, args.seeds, overrides)
    records = load_records(os.path.join(args.out or f"results/{args.sweep}", "summary.json"))
    for r in runs:
        changes = overrides.get(r.controller, {})
        changed = "".join(f", {key}={value!r}" for key, value in changes.items())
        _, n_seeds, setup = run_setup(r, args.preset, args.seeds, overrides)
        config_id = setup.fingerprint()
        stale = stale_records(records, run_fields(r, args.preset, n_seeds, config_id, changes))
        print(f"{r.controller}/{r.variant} trained on {r.train_scenario}{changed} "
              f"[config {config_id}]: "
              + ", ".join(f"{e.scenario}/{e.level}/{e.refs}" for e in r.evaluations)
              + (memory_text(*footprints[r]) if r in footprints else "")
              + (f"; {stale_text(stale)} in --out (--replace-stale removes them)"
                 if stale else ""))


def memory_text(models: int, fp) -> str:
    """A dry run's memory column: the run's estimate and what one model holds."""
    from x8jax.agents.footprint import format_bytes
    need, devices, platform = safety.memory_needed(models, fp)
    return (f"; memory ~{format_bytes(need)} for {models} model(s) on {devices} {platform} "
            f"device(s), {fp.describe()}")


def train_sweep(args, runs, overrides: dict, argv) -> int:
    """`runner.run_sweep` holding the ``--out`` folder's lock (process 0 of a group, the one
    that writes), after the memory check; a SIGINT or SIGTERM stops it after the current chunk
    or record, says what was kept and how to resume, and exits 130 or 143."""
    from experiments.runner import run_sweep  # imports JAX work only when running
    from x8jax.agents import sharding
    from x8jax.agents.interrupt import Interrupted, stop_on_signals
    out = args.out or f"results/{args.sweep}"
    command = safety.command_line(argv)
    os.makedirs(out, exist_ok=True)
    with (safety.folder_lock(out, command) if sharding.is_writer()
          else contextlib.nullcontext()):
        if not args.skip_memory_check:
            safety.check_memory(safety.run_footprints(runs, args.preset, args.seeds, overrides))
        metric_log = None
        if args.log is not None and sharding.is_writer():
            from experiments.metric_logs import MetricLog
            metric_log = MetricLog(*args.log)
        try:
            with stop_on_signals():
                run_sweep(args.sweep, out, args.preset, args.seeds, csv_list(args.algos),
                          csv_list(args.variants), key_sets=args.key_sets, overrides=overrides,
                          metric_log=metric_log, replace_stale=args.replace_stale)
        except Interrupted as stop:
            print(f"{stop}; kept:\n" + "".join(f"  {line}\n" for line in stop.kept)
                  + f"resume with the same command:\n  {command}", file=sys.stderr, flush=True)
            return stop.exit_status
        finally:
            if metric_log is not None:
                metric_log.close()
    return 0


def start_processes(coordinator, num_processes, process_id, devices, block_size=None,
                    cpu_devices=None) -> None:
    """Split the CPU into ``cpu_devices`` devices (`sharding.use_cpu_cores`; default one per
    core) and join a `jax.distributed` group when ``coordinator`` is given (both before JAX
    starts its backends), then fix the local devices each training's models are split over
    and the block size they are trained in."""
    from x8jax.agents import sharding
    sharding.use_cpu_cores(cpu_devices)
    if coordinator is None and (num_processes is not None or process_id is not None):
        raise ValueError("--num-processes and --process-id need --coordinator HOST:PORT")
    if coordinator is not None:
        if num_processes is not None and num_processes < 1:
            raise ValueError(f"--num-processes must be at least 1, got {num_processes}")
        if process_id is not None and (process_id < 0 or (
                num_processes is not None and process_id >= num_processes)):
            raise ValueError(f"--process-id must be from 0 to "
                             f"{'P - 1' if num_processes is None else num_processes - 1}, "
                             f"got {process_id}")
        import jax
        jax.distributed.initialize(coordinator, num_processes, process_id)
    sharding.set_default_devices(devices)
    sharding.set_default_block_size(block_size)


def list_sweeps(names, presets) -> None:
    """Each sweep's runs with the estimated wall time per preset on the current device."""
    import jax
    from experiments.costs import CPU, estimate, format_seconds
    from x8jax import make_params
    from x8jax.agents.presets import key_sets_for, seeds_for
    from x8jax.agents.sharding import describe

    for preset in presets:
        check_preset(preset)
    platform = jax.devices()[0].platform
    print(f"estimates for this device ({platform}; measured on a {CPU} where it says cpu), "
          f"per preset: {', '.join(presets)}")
    print(f"devices: {describe()}; each training's models are split over them (--devices, "
          f"--coordinator: docs/scaling.md)")
    for name in names:
        runs = expand(name)
        totals = dict.fromkeys(presets, 0.0)
        lines = []
        for r in runs:
            controller = registry.get(r.controller)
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
