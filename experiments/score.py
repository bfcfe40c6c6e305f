"""``python -m experiments score --policy MODULE:NAME``: any controller on the paper's protocol,
beside the PID, the paper's rows and x8jax's published ones.

``NAME`` in ``MODULE`` (an importable module, or a ``path/to/file.py``) is one of:

* an `x8jax.Policy` (its parameters: ``NAME_params`` in the same module, a ``(Policy, params)``
  pair, or none; `x8jax.PID` takes the paper's gains), flown by x8jax's jitted, vmapped
  evaluation, exactly as the sweeps fly theirs;
* a pure JAX function ``obs (14,) -> action (2,)``, wrapped as a Policy and flown the same way;
* any other Python callable ``obs (14,) numpy -> action (2,)`` (numpy, PyTorch, SB3's
  ``predict``...), flown through the Gymnasium vector environment (`x8jax.interop.gymnasium_env`), one
  sub-environment per target, stepped by one jitted call per step; the metrics are computed by
  the protocol's own functions from the recorded steps.

``auto`` (the default ``--kind``) tells a JAX function from a numpy one by tracing it once
(`jax.eval_shape`); a callable that cannot be traced is flown as numpy. Without wind the two
paths fly the same episodes; under wind the Gymnasium path draws its own wind (same
distribution, other draws), so its numbers differ from the JAX path's by sampling noise.

Each evaluation seed ``k`` (``--seeds N``: k = 0 ... N-1, the sweeps' evaluation key sets)
flies every target of each reference set (``--refs``) for 2000 steps; the metrics are the
sweeps' (avg RMSE, fluctuation, out-of-bounds episodes), written to ``OUT/score.json`` and
``OUT/score.csv``.
"""

from __future__ import annotations

import csv
import importlib
import importlib.util
import json
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments.paper_values import NO_WIND, WIND_REFS, paper_value
from experiments.published import NO_WIND_OURS
from experiments.runner import combine_key_sets, evaluate_key_sets
from x8jax import PID, REFERENCE_SETS, PIDGains, Policy, make_params, targets_rad
from x8jax.task.env import ACTION_SIZE, OBS_SIZE
from x8jax.task.evaluate import Trajectory, episode_metrics, seed_statistics, summarize_episodes
from x8jax.task.policies import no_state

KINDS = ("auto", "policy", "jax", "numpy")
DEFAULT_OUT = "results/score"
METRICS = ("rmse", "fluct", "n_out_of_bounds")
DEFAULT_PARAMS = {PID: PIDGains}  # policies whose parameters x8jax knows


def load_object(spec: str):
    """The object ``NAME`` of ``MODULE:NAME`` or ``path/to/file.py:NAME``."""
    where, sep, name = str(spec).rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise ValueError(f"--policy {spec!r}: expected MODULE:NAME or path/to/file.py:NAME, "
                         f"e.g. examples/my_controller.py:policy or x8jax:PID")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ValueError(f"--policy {spec!r}: no file {where}")
        module_spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules.setdefault(path.stem, module)
        module_spec.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as error:
            raise ValueError(f"--policy {spec!r}: cannot import module {where!r} ({error}); "
                             f"give an importable module or a path ending in .py") from error
    if not hasattr(module, name):
        public = sorted(n for n in vars(module) if not n.startswith("_"))
        raise ValueError(f"--policy {spec!r}: {where} has no {name!r}; it has "
                         f"{', '.join(public[:20])}" + (" ..." if len(public) > 20 else ""))
    return module, getattr(module, name)


def check_action(spec: str, action, batch: tuple = ()) -> np.ndarray:
    """``action`` as an array of shape ``batch + (2,)``, or a clear error."""
    shape = batch + (ACTION_SIZE,)
    action_shape = tuple(np.shape(action))
    if action_shape != shape:
        raise ValueError(f"--policy {spec}: the action has shape {action_shape}; expected "
                         f"{shape}: (aileron, elevator) in [-1, 1] for an observation of "
                         f"shape {batch + (OBS_SIZE,)}")
    return action


def traces_as_jax(fn, spec: str) -> bool:
    """Whether ``fn`` traces as a JAX function of one observation (its output shape checked)."""
    try:
        out = jax.eval_shape(fn, jax.ShapeDtypeStruct((OBS_SIZE,), jnp.float32))
    except Exception:  # noqa: BLE001 -- anything that cannot trace is flown as numpy
        return False
    check_action(spec, out)
    return True


def as_policy(spec: str, kind: str = "auto"):
    """``(kind, policy or callable, params batch or None)`` for ``spec`` (`load_object`)."""
    if kind not in KINDS:
        raise ValueError(f"--kind {kind!r}: choose one of {', '.join(KINDS)}")
    module, obj = load_object(spec)
    params = getattr(module, spec.rpartition(":")[2] + "_params", None)
    if isinstance(obj, tuple) and len(obj) == 2 and isinstance(obj[0], Policy):
        obj, params = obj
    if isinstance(obj, Policy):
        if kind not in ("auto", "policy"):
            raise ValueError(f"--policy {spec}: an x8jax.Policy, flown as kind 'policy' (got "
                             f"--kind {kind})")
        if params is None:
            params = DEFAULT_PARAMS[obj]() if obj in DEFAULT_PARAMS else jnp.zeros(())
        return "policy", obj, jax.tree.map(lambda x: jnp.asarray(x)[None], params)
    if not callable(obj):
        raise ValueError(f"--policy {spec}: {type(obj).__name__} is neither an x8jax.Policy "
                         f"nor a callable obs -> action")
    if kind == "policy":
        raise ValueError(f"--policy {spec}: a callable, not an x8jax.Policy; use --kind jax "
                         f"or numpy (or auto)")
    traced = kind != "numpy" and traces_as_jax(obj, spec)
    if kind == "jax" and not traced:
        raise ValueError(f"--policy {spec}: does not trace as a JAX function of one "
                         f"observation; use --kind numpy")
    if traced:
        def act(params, state, obs, key):
            del params, key
            return jnp.asarray(obj(obs)), state
        return "jax", Policy(init=no_state, act=act), jnp.zeros((1,))
    check_action(spec, np.asarray(obj(np.zeros(OBS_SIZE, np.float32))))  # before any flying
    return "numpy", obj, None


def fly_numpy(fn, spec: str, scenario: str, level: str, refs: str, seed: int,
              num_steps: int = 2000, num_targets: int | None = None) -> dict:
    """One evaluation seed of a numpy callable through the Gymnasium vector env: one
    sub-environment per target, masked after an exit as the protocol masks; `seed_statistics`
    of the one "seed" (the callable), as `x8jax.evaluate_policy` gives them."""
    import gymnasium
    from x8jax.interop.gymnasium_env import env_id
    targets = targets_rad(refs)[:num_targets]
    n = len(targets)
    envs = gymnasium.make_vec(env_id(scenario, level), num_envs=n, max_steps=num_steps)
    obs, _ = envs.reset(seed=seed, options={"targets": targets})
    steps = {name: [] for name in ("attitude", "surfaces", "action", "alive", "out_of_bounds")}
    alive = np.ones(n, bool)
    for _ in range(num_steps):
        action = np.stack([check_action(spec, np.asarray(fn(o), np.float32)) for o in obs])
        obs, _, _, _, info = envs.step(action)
        last = obs.copy()
        if "_final_obs" in info:
            for i in np.flatnonzero(info["_final_obs"]):
                last[i] = info["final_obs"][i]
        out = info["out_of_bounds"] & alive
        for name, value in (("attitude", last[:, :2]), ("surfaces", info["surfaces"]),
                            ("action", action), ("alive", alive.copy()),
                            ("out_of_bounds", out)):
            steps[name].append(value)
        alive &= ~info["out_of_bounds"]
    envs.close()
    traj = {name: np.stack(values, axis=1) for name, values in steps.items()}
    traj["target"] = np.broadcast_to(np.asarray(targets, np.float32)[:, None],
                                     traj["attitude"].shape)
    summary = summarize_episodes(episode_metrics(Trajectory(**traj)))
    return seed_statistics({k: np.asarray(v)[None] for k, v in summary.items()})


def score_rows(spec: str, scenario: str = "nominal", level: str = "off", refs=None,
               seeds: int = 1, kind: str = "auto", num_steps: int = 2000,
               num_targets: int | None = None) -> dict:
    """The scored controller's and the PID's metrics on every ``refs`` set, with the paper's
    and x8jax's published rows for the setting: ``{"rows": [...], ...}``."""
    refs = list(refs or (REFERENCE_SETS if scenario == "nominal" else WIND_REFS))
    for r in refs:
        if r not in REFERENCE_SETS:
            raise ValueError(f"--refs: unknown reference set {r!r}; choose from "
                             f"{', '.join(REFERENCE_SETS)}")
    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    make_params(scenario, level)  # the setting's own errors, before any flying
    if scenario == "nominal" and level != "off":
        raise ValueError(f"--level {level!r}: the nominal scenario has no wind (level off); "
                         f"give --scenario wind, turbulence or gusts for a wind level")
    kind, controller, params = as_policy(spec, kind)
    protocol = {"num_steps": num_steps, "num_targets": num_targets}

    def flown(policy, params_batch):
        return {r: evaluate_key_sets(policy, params_batch, scenario, level, r, seeds,
                                     **protocol) for r in refs}

    if kind == "numpy":
        yours = {r: combine_key_sets([fly_numpy(controller, spec, scenario, level, r, k,
                                                **protocol) for k in range(seeds)])
                 for r in refs}
    else:
        yours = flown(controller, params)
    pid = flown(PID, jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains()))
    rows = [row(f"yours: {spec}", f"flown now ({kind})", yours),
            row("PID, the paper's gains (x8jax)", "flown now", pid)]
    full = num_steps == 2000 and num_targets is None
    for (controller_name, variant) in NO_WIND:
        values = {r: paper_value(controller_name, variant, scenario, level, r) for r in refs}
        if full and any(values.values()):
            rows.append(row(f"paper: {controller_name} {variant}", "Olivares et al. 2024",
                            {r: {"rmse": v.get("paper_rmse"), "fluct": v.get("paper_fluct")}
                             for r, v in values.items()}))
    if full and scenario == "nominal":
        for label, (record, per_refs) in NO_WIND_OURS.items():
            rows.append(row(f"x8jax: {label}", f"docs/results/{record}",
                            {r: dict(zip(METRICS, per_refs[r])) for r in refs}))
    return {"policy": spec, "kind": kind, "scenario": scenario, "level": level, "refs": refs,
            "seeds": seeds, "num_steps": num_steps, "num_targets": num_targets, "rows": rows}


def row(controller: str, source: str, per_refs: dict) -> dict:
    return {"controller": controller, "source": source,
            **{f"{r}_{m}": (None if v.get(m) is None else
                            (int(v[m]) if m == "n_out_of_bounds" else float(v[m])))
               for r, v in per_refs.items() for m in METRICS}}


def fmt(value, digits: int) -> str:
    if value is None:
        return "-"
    return str(value) if isinstance(value, int) else f"{value:.{digits}f}"


def markdown(result: dict) -> str:
    """The rows as a Markdown table: per reference set avg RMSE, fluctuation, out of bounds."""
    refs = result["refs"]
    header = "| controller | " + " | ".join(f"{r} RMSE | {r} fluct | {r} OOB" for r in refs) \
        + " | source |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in result["rows"]:
        cells = " | ".join(f"{fmt(r[f'{x}_rmse'], 4)} | {fmt(r[f'{x}_fluct'], 5)} | "
                           f"{fmt(r[f'{x}_n_out_of_bounds'], 0)}" for x in refs)
        lines.append(f"| {r['controller']} | {cells} | {r['source']} |")
    return "\n".join(lines)


def score(spec: str, scenario: str = "nominal", level: str = "off", refs=None,
          seeds: int = 1, kind: str = "auto", out_dir: str = DEFAULT_OUT, **protocol) -> dict:
    """Score, print and write ``OUT/score.json`` and ``OUT/score.csv``; returns the result."""
    result = score_rows(spec, scenario, level, refs, seeds, kind, **protocol)
    print(f"{spec} ({result['kind']}) on {scenario}/{level}, {seeds} evaluation seed(s); "
          f"avg RMSE [rad], fluctuation [rad/step], out-of-bounds episodes:")
    print(markdown(result))
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "score.json"), "w") as f:
        json.dump(result, f, indent=1)
    with open(os.path.join(out_dir, "score.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(result["rows"][0]))
        writer.writeheader()
        writer.writerows(result["rows"])
    print(f"wrote {out_dir}/score.json and {out_dir}/score.csv")
    return result


LEADERBOARD_SCORES = "docs/results"  # *-score-*.json: scored controllers to list


def leaderboard(scores_dir: str = LEADERBOARD_SCORES) -> str:
    """docs/leaderboard.md: every controller with published no-wind results on the protocol
    (the paper's, x8jax's, and each ``*-score-*.json`` in ``scores_dir``), by nominal RMSE."""
    entries = []
    for (controller, variant), per_refs in NO_WIND.items():
        entries.append((f"the paper's {controller} {variant}", "Olivares et al. 2024",
                        {r: (v[0], v[2], None) for r, v in per_refs.items()}))
    for label, (record, per_refs) in NO_WIND_OURS.items():
        entries.append((label, f"x8jax, [{record}](results/{record})", per_refs))
    for path in sorted(Path(scores_dir).glob("*-score-*.json")):
        result = json.loads(path.read_text())
        mine = result["rows"][0]
        if result["scenario"] != "nominal" or result["num_steps"] != 2000 \
                or result["num_targets"] is not None:
            continue
        entries.append((f"`{result['policy']}`", f"scored, [{path.name}](results/{path.name})",
                        {r: tuple(mine[f"{r}_{m}"] for m in METRICS) for r in result["refs"]}))

    def nominal(entry):
        return (entry[2]["easy"][0] + entry[2]["medium"][0]) / 2

    lines = ["# Leaderboard: the paper's protocol without wind", "",
             "Generated by `python -m experiments leaderboard` from the published results: the",
             "paper's Tables 5 and 6, x8jax's dated records in [results/](results/README.md),",
             "and every controller scored with `python -m experiments score` whose result is",
             "kept there as `*-score-*.json`. Avg RMSE [rad] over 25 targets x 2000 steps per",
             "reference set; nominal is the mean of the easy and medium shown (Table 5's column;",
             "a record's own nominal, from its seeds, can differ in the last digit); fluctuation",
             "[rad/step]; OOB: episodes that left the bounds over the three sets (- where the",
             "source does not say). Sorted by nominal RMSE.", "",
             "| # | controller | nominal | easy | medium | hard | fluct easy / medium / hard "
             "| OOB | source |", "|" + "---|" * 9]
    for rank, entry in enumerate(sorted(entries, key=nominal), 1):
        name, source, v = entry
        oob = [v[r][2] for r in REFERENCE_SETS]
        lines.append(
            f"| {rank} | {name} | {nominal(entry):.4f} | {v['easy'][0]:.4f} | "
            f"{v['medium'][0]:.4f} | {v['hard'][0]:.4f} | "
            + " / ".join(fmt(v[r][1], 5) for r in REFERENCE_SETS)
            + f" | {'-' if None in oob else sum(oob)} | {source} |")
    return "\n".join(lines) + "\n"
