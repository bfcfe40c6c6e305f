"""Beyond the paper: what a differentiable X8 allows (docs/differentiable.md).

`trim` (steady flight by Newton's method on the JAX frame), `linear` (the env frame's linear
model at a trim point, and the controller-side memory of the actuators), `lqr` (gain-scheduled
LQR with integral action, a `Policy`), `oracle` (TD-MPC2's MPPI on the true simulator, a
`Policy`). `lqr` and `oracle` register themselves in `x8jax.agents.registry` as designed
controllers (``--algos lqr``, ``mppi-oracle``).
"""
