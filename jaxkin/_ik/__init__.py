"""Numerical inverse kinematics (`jk.ik`). `api` checks the arguments and calls the
jitted solve (`solve`), which runs per device and chunk either the XLA work queue
(`queue`, sized by `plan`) or the fused GPU kernel (`fused`); both iterate the one
Levenberg-Marquardt definition of `lm`. `residual` holds the target kinds and errors,
`seeds` the random restarts' box, `grad` the implicit derivatives, `result` the
`IKResult`."""
