"""The attitude task on top of `x8jax.sim`: the environment, its scenarios and targets, the
paper's evaluation protocol and the `Policy` interface every controller implements.

`env` (`AttitudeEnv`, gymnax-style, with `auto_reset` and the opt-in `obs_transforms`),
`scenarios` (no wind, wind, turbulence, gusts and their levels), `targets` (the paper's
reference sets), `policies` (`Policy`, the PID baseline) and `evaluate` (25 targets x 2000
steps, RMSE and actuation fluctuation).
"""
