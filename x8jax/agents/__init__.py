"""The learning agents in pure JAX, each trained for all seeds at once in one compiled program.

Every algorithm is one module that registers itself in `registry` (its config type and presets,
its variants, ``make_trainer(config, env_params) -> trainer.Trainer`` and the `Policy` its
trained parameters fly): `ppo`, `sac`, the package `tdmpc2` and, beyond the paper, `apg`
(analytic policy gradients through the simulator). The registry is the one place every
controller a sweep can run is found, learned or designed (the PID; `x8jax.control`'s LQR and
oracle MPPI); `presets` holds the sweeps' budget presets and the paper's seeds.
`host_loop.run_training` trains any `Trainer` from a chunked host loop with progress lines and
resume (`resume`); ``trainer.train_from`` makes it one program for
``jax.jit(jax.vmap(train))``. Shared pieces: `trainer` (the contract, periodic evaluation,
episode statistics, Adam), `config` (the presets), `networks` (MLPs, Gaussians),
`normalization` (gymnasium-style reward normalisation), `replay` (the on-device ring,
transitions or sequences). Run safety: `ranges` (every numeric config field's allowed range),
`footprint` (a run's memory, estimated from its config) and `interrupt` (SIGINT/SIGTERM end a
host loop after its current chunk, where asked). `checkpoint` saves and loads trained policies
with their config for any registered algorithm.

To add an algorithm: write one file with a config (`config.PresetConfig`, with at least the
``tiny`` preset, `presets.REQUIRED`), a trainer factory and a `Policy`, and end it with
``registry.register(registry.Algorithm(...))``. Outside this package it is found through an
entry point in the group ``x8jax.agents`` of the package that holds it, or by
``python -m experiments run SWEEP --import FILE_OR_MODULE --algos NAME``; the sweeps,
checkpoints and reports pick it up. ``examples/toy_agent.py`` is one such file, and
``tests/test_registry.py`` runs it through the sweep CLI.
"""
