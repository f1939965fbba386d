"""Numerical building blocks with no notion of a robot: rotations (`so3`), small dense
solves (`linalg`) and the vectorizing sine and cosine with angle wrapping (`trig`)."""
