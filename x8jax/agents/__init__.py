"""Model-free agents in pure JAX: PPO and SAC (with CAPS), each ``make_train(config, env_params)
-> train(key, hyper=None)``, trained for all seeds at once with ``jax.jit(jax.vmap(train))``.

Modules: `ppo`, `sac`; shared pieces in `networks`, `normalization`, `replay`, `common`;
`checkpoint` saves and loads trained policies (PPO, SAC, TD-MPC2) with their config; `resume`
saves training progress between chunks so an interrupted run resumes with the same bits;
`paper_checkpoints` turns the paper's published PyTorch agents into PPO and SAC policy
parameters, read without torch by `torch_checkpoint`'s restricted unpickler.
"""
