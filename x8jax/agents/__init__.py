"""The learning agents in pure JAX, each trained for all seeds at once in one compiled program.

Every algorithm is one module that registers itself in `registry` (its config type and presets,
its variants, ``make_trainer(config, env_params) -> trainer.Trainer`` and the `Policy` its
trained parameters fly): `ppo`, `sac`, the package `tdmpc2` and, beyond the paper, `apg`
(analytic policy gradients through the simulator). `host_loop.run_training` trains any `Trainer`
from a chunked host loop with progress lines and resume (`resume`); ``trainer.train_from`` makes
it one program for ``jax.jit(jax.vmap(train))``. Shared pieces: `trainer` (the contract,
periodic evaluation, episode statistics, Adam), `config` (the presets), `networks` (MLPs,
Gaussians), `normalization` (gymnasium-style reward normalisation), `replay` (the on-device ring,
transitions or sequences). Run safety: `ranges` (every numeric config field's allowed range),
`footprint` (a run's memory, estimated from its config) and `interrupt` (SIGINT/SIGTERM end a
host loop after its current chunk, where asked). `checkpoint` saves and loads trained policies with their config for
any registered algorithm. `paper_checkpoints` turns the paper's published PyTorch agents into PPO
and SAC policy parameters, read without torch by `torch_checkpoint`'s restricted unpickler.

To add an algorithm: write one module with a config (`config.PresetConfig`), a trainer factory
and a `Policy`, and end it with ``registry.register(registry.Algorithm(...))``; the sweeps,
checkpoints and reports pick it up (``tests/test_registry.py`` does it in a test file alone).
"""

from x8jax.agents import apg  # noqa: F401  (registers "apg", ours beyond the paper)
