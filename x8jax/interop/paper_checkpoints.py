"""The paper's published PPO and SAC agents as parameters of this project's policies.

The checkpoints (``MODELS_DIR/ALGO/VARIANT/seed_N.pt``, from `SOURCE`) are read without torch by
`x8jax.interop.torch_checkpoint` and mapped onto the parameter layout of `x8jax.agents.networks`
(``dense_i = {"kernel": W.T, "bias": b}``, since a torch layer is ``x @ W.T + b``), so that the
project's own policies fly them unchanged:

* PPO: the actor ``actor_mean.{0,2,4}`` (tanh between layers) is `ppo.POLICY`'s MLP, which acts
  with ``clip(mean, -1, 1)``, the paper's deterministic action;
* SAC: ``fc1``, ``fc2`` (relu) and the heads ``fc_mean`` and ``fc_logstd`` side by side, mean
  first, as `sac.actor_outputs` splits its last layer; `sac.POLICY` acts with ``tanh(mean)``,
  which is the paper's ``tanh(mean) * action_scale + action_bias`` only for scale 1 and bias 0,
  so any other scale or bias is refused.

Neither the paper nor these policies normalise observations: the raw 14 values go in.
"""

from __future__ import annotations

import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from x8jax.agents import ppo, sac
from x8jax.interop.torch_checkpoint import read_torch_file
from x8jax.agents.trainer import stack_trees
from x8jax.task.env import ACTION_SIZE, OBS_SIZE

SOURCE = ("the paper authors' public repository FW-FlightControl, "
          "fw_flightcontrol/models/icinco/ (MIT License), renamed ALGO/VARIANT/seed_N.pt")
LAYOUT = "MODELS_DIR/ALGO/VARIANT/seed_N.pt (ALGO ppo or sac, N the training seed)"
SEED_FILE = re.compile(r"seed_(\d+)\.pt")


def dense(state_dict: dict, name: str, where: str) -> dict:
    """Layer ``name`` of a torch state dict as ``{"kernel": W.T, "bias": b}``."""
    weight, bias = (state_dict.get(f"{name}.{part}") for part in ("weight", "bias"))
    if weight is None or bias is None:
        raise ValueError(f"{where}: layer {name!r} needs {name}.weight and {name}.bias; the state "
                         f"dict holds {sorted(state_dict)} (expected the paper's checkpoints, "
                         f"from {SOURCE})")
    if weight.ndim != 2 or bias.shape != weight.shape[:1]:
        raise ValueError(f"{where}: {name}.weight {weight.shape} and {name}.bias {bias.shape} "
                         f"are not a layer (expected weight (out, in) and bias (out,))")
    return {"kernel": np.asarray(weight.T), "bias": np.asarray(bias)}


def check_chain(layers: list, outputs: int, where: str) -> None:
    """The layers map OBS_SIZE inputs through matching sizes to ``outputs``."""
    sizes = [layer["kernel"].shape for layer in layers]
    ins = [s[0] for s in sizes]
    outs = [s[1] for s in sizes]
    if ins != [OBS_SIZE] + outs[:-1] or outs[-1] != outputs:
        raise ValueError(f"{where}: layer shapes (in, out) {sizes} do not map the {OBS_SIZE} "
                         f"observations to {outputs} outputs")


def ppo_actor_params(checkpoint, where: str) -> dict:
    """`ppo.POLICY` parameters from a paper PPO checkpoint ``{"seed", "agent": state_dict}``."""
    if not (isinstance(checkpoint, dict) and isinstance(checkpoint.get("agent"), dict)):
        raise ValueError(f"{where}: expected a PPO checkpoint {{'seed', 'agent': state_dict}}, "
                         f"got {type(checkpoint).__name__}")
    agent = checkpoint["agent"]
    indices = sorted(int(m.group(1)) for k in agent
                     if (m := re.fullmatch(r"actor_mean\.(\d+)\.weight", k)))
    if not indices:
        raise ValueError(f"{where}: no actor_mean.*.weight in {sorted(agent)}")
    layers = [dense(agent, f"actor_mean.{i}", where) for i in indices]
    check_chain(layers, ACTION_SIZE, where)
    return {f"dense_{i}": layer for i, layer in enumerate(layers)}


def sac_actor_params(checkpoint, where: str) -> dict:
    """`sac.POLICY` parameters from a paper SAC checkpoint ``(actor, q1, q2)``."""
    if not (isinstance(checkpoint, tuple) and len(checkpoint) == 3
            and isinstance(checkpoint[0], dict)):
        raise ValueError(f"{where}: expected a SAC checkpoint (actor, q1, q2) of state dicts, "
                         f"got {type(checkpoint).__name__}")
    actor = checkpoint[0]
    for name, value in (("action_scale", 1.0), ("action_bias", 0.0)):
        got = actor.get(name)
        if got is None or got.size != ACTION_SIZE or not np.all(got == value):
            raise ValueError(f"{where}: {name} is {got}, but sac.POLICY flies tanh(mean), i.e. "
                             f"{name} = {value} for both actions")
    hidden = [dense(actor, f"fc{i}", where) for i in range(1, 3)]
    mean, log_std = dense(actor, "fc_mean", where), dense(actor, "fc_logstd", where)
    head = {k: np.concatenate([mean[k], log_std[k]], axis=-1) for k in ("kernel", "bias")}
    layers = hidden + [head]
    check_chain(layers, 2 * ACTION_SIZE, where)
    return {f"dense_{i}": layer for i, layer in enumerate(layers)}


# algorithm -> (the policy that flies it, checkpoint -> its parameters)
ALGORITHMS = {"ppo": (ppo.POLICY, ppo_actor_params), "sac": (sac.POLICY, sac_actor_params)}


def checkpoint_files(models_dir, algo: str, variant: str) -> list:
    """``[(seed, path)]`` of ``models_dir/algo/variant/seed_N.pt``, sorted by seed."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; the paper's checkpoints are "
                         f"{sorted(ALGORITHMS)}")
    folder = Path(models_dir) / algo / variant
    files = sorted((int(m.group(1)), p) for p in folder.glob("seed_*.pt")
                   if (m := SEED_FILE.fullmatch(p.name)))
    if not files:
        raise ValueError(f"no checkpoint {folder}/seed_N.pt; expected {LAYOUT}, from {SOURCE}")
    return files


def available(models_dir) -> dict:
    """``{algo: [variant, ...]}`` of every folder under ``models_dir`` holding checkpoints."""
    root = Path(models_dir)
    return {algo: [v.name for v in sorted((root / algo).iterdir())
                   if v.is_dir() and any(v.glob("seed_*.pt"))]
            for algo in ALGORITHMS if (root / algo).is_dir()}


def load_paper_checkpoint(path) -> tuple:
    """``(policy, params with a leading axis of one seed, algo)`` for one ``.pt`` file, its
    algorithm told by its content (PPO: a dict with an ``agent``; SAC: a tuple of three)."""
    checkpoint = read_torch_file(path)
    algo = ("ppo" if isinstance(checkpoint, dict) and "agent" in checkpoint else
            "sac" if isinstance(checkpoint, tuple) else None)
    if algo is None:
        raise ValueError(f"{path}: neither a PPO checkpoint {{'seed', 'agent'}} nor a SAC one "
                         f"(actor, q1, q2); expected the paper's checkpoints, from {SOURCE}")
    policy, convert = ALGORITHMS[algo]
    params = stack_trees([{k: {n: jnp.asarray(a, jnp.zeros(()).dtype) for n, a in layer.items()}
                           for k, layer in convert(checkpoint, str(path)).items()}])
    return policy, params, algo


def load_paper_agents(models_dir, algo: str, variant: str) -> tuple:
    """``(policy, params stacked over seeds, seeds)`` for the paper's ``algo/variant`` agents."""
    files = checkpoint_files(models_dir, algo, variant)
    policy, convert = ALGORITHMS[algo]
    params, seeds = [], []
    for seed, path in files:
        checkpoint = read_torch_file(path)
        if algo == "ppo" and isinstance(checkpoint, dict) and checkpoint.get("seed") != seed:
            raise ValueError(f"{path}: the file name says seed {seed}, the checkpoint "
                             f"{checkpoint.get('seed')}")
        params.append(convert(checkpoint, str(path)))
        seeds.append(seed)
    shapes = {tuple(tuple(layer["kernel"].shape) for layer in p.values()) for p in params}
    if len(shapes) > 1:
        raise ValueError(f"{Path(models_dir) / algo / variant}: the seeds' networks differ in "
                         f"shape {sorted(shapes)}; they can only be flown side by side if equal")
    dtype = jnp.zeros(()).dtype
    stacked = stack_trees([{k: {n: jnp.asarray(a, dtype) for n, a in layer.items()}
                            for k, layer in p.items()} for p in params])
    return policy, stacked, seeds
