"""The Skywalker X8 and its air: the bottom layer, importing nothing else of x8jax.

`params` (the one source of the airframe's numbers), `aero` (coefficients and forces),
`dynamics` (the rigid-body equations), `actuators`, `atmosphere`, `wind` (constant wind, Dryden
turbulence, 1-cos gusts), `simulator` (one 100 Hz step, RK4 as JSBSim integrates it),
`airframes` (randomised airframes, ours) and `threefry` (the CPU lowering of JAX's hash).
"""
