"""Robot models: the chain interface every model implements (`chain`), planar chains
(`planar`), spatial chains (`spatial`) and the MJCF / URDF loader (`load`)."""
