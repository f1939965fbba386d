"""The fused fk kernel on this GPU against the chains' own (XLA) kernels, entry for entry.

    python3 bench/device/check_fk.py

For planar 3R and 10R and the Panda, each output of `jaxkin._fk_fused` (every frame, the end
effector, its Jacobian, every frame's Jacobian) at batch sizes that fill programs in full
and in part, float32; prints the largest difference of each and fails (exit status 1)
where one is over 1e-4 or a shape differs. A change to the kernel's stores runs this on
the card before its timings are believed.
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from _common import environment, panda_urdf  # noqa: E402

import jaxkin as jk  # noqa: E402
from jaxkin import _fk_fused  # noqa: E402

SIZES = (1, 5, 128, 300, 100_003)


def main() -> int:
    print(environment())
    chains = {
        "planar 3R": jk.planar(np.ones(3, np.float32)),
        "planar 10R": jk.planar(np.ones(10, np.float32)),
        "Panda 7R": jk.load(panda_urdf(), ee="panda_link8"),
    }
    sizes = SIZES if jax.default_backend() == "gpu" else SIZES[:-1]  # interpreted: slow
    rng = np.random.default_rng(0)
    bad = 0
    for name, chain in chains.items():
        for what in _fk_fused.WHAT:
            worst = 0.0
            for size in sizes:
                q = jnp.asarray(rng.uniform(-2.5, 2.5, (size, chain.dof)).astype(np.float32))
                got = jax.jit(_fk_fused.run, static_argnums=2)(chain, q, what)
                want = jax.jit(_fk_fused._own, static_argnums=2)(chain, q, what)
                if got.shape != want.shape:
                    print(f"{name} | {what} | {size} | shape {got.shape} != {want.shape}")
                    bad += 1
                    continue
                worst = max(worst, float(jnp.max(jnp.abs(got - want))))
            ok = worst <= 1e-4
            bad += not ok
            verdict = "ok" if ok else "BAD"
            print(f"{name} | {what} | max diff {worst:.2e} | {verdict}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
