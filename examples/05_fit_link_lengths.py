"""Design by gradient descent through IK: fit the link lengths of a planar arm.

Run it with `python examples/05_fit_link_lengths.py [--out DIR]`. A 3R arm must reach a
set of tool poses (x, y, heading) while moving its joints as little as possible from a
rest pose. The loss is the mean squared joint motion of the IK solutions, plus a penalty
on the distance left where a target is out of reach:

    loss(L) = mean_k |q*_k(L) - q_rest|^2 + 10 mean_k pos_error_k(L)^2

`jax.grad` differentiates the solutions q*_k(L) of `jk.ik` implicitly (the solved
condition e(q*, target, L) = 0, not the solver's iterations), so each step costs one
batched solve and one small linear solve per target. The lengths are kept positive as
L = exp(u), and u follows Adam written out in a few lines. With `--out DIR` the loss
curve is saved to DIR/05_fit_link_lengths.png. `JAXKIN_QUICK=1` takes 25 steps instead
of 300.
"""

import argparse
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxkin as jk

np.set_printoptions(precision=6, suppress=True)
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", type=Path, default=None, help="folder for the loss plot (PNG)")
args = parser.parse_args()
quick = os.environ.get("JAXKIN_QUICK", "") not in ("", "0")
steps = 25 if quick else 300

# --- The task -------------------------------------------------------------------------------
# Tool poses that an arm with lengths (0.9, 0.6, 0.4) reaches near its rest pose; the fit
# does not know those lengths and starts from three equal links.
q_rest = jnp.array([0.3, 0.6, 0.6])
rng = np.random.default_rng(0)
q_task = np.asarray(q_rest) + rng.normal(0.0, 0.3, (12, 3))
targets = jk.end_effector(jk.planar([0.9, 0.6, 0.4]), jnp.asarray(q_task, jnp.float32))
print("targets (x, y, heading):", np.asarray(targets).tolist())


def loss_fn(u):
    arm = jk.planar(jnp.exp(u))
    # warm start at the rest pose: the solver finds the solution nearest to it
    res = jk.ik(arm, targets, q_rest)
    motion = jnp.mean(jnp.sum((res.q - q_rest) ** 2, -1))
    return motion + 10.0 * jnp.mean(res.pos_error**2), res


step_fn = jax.jit(jax.value_and_grad(loss_fn, has_aux=True))

# --- Adam on u = log(L) ---------------------------------------------------------------------
u = jnp.log(jnp.array([0.6, 0.6, 0.6]))
m = v = jnp.zeros_like(u)
rate, b1, b2 = 0.02, 0.9, 0.999
history = []
for t in range(1, steps + 1):
    (loss, res), g = step_fn(u)
    history.append(float(loss))
    m = b1 * m + (1 - b1) * g
    v = b2 * v + (1 - b2) * g * g
    u = u - rate * (m / (1 - b1**t)) / (jnp.sqrt(v / (1 - b2**t)) + 1e-8)
(loss, res), _ = step_fn(u)
history.append(float(loss))

print(f"loss: start {history[0]:.6f} end {history[-1]:.6f} ({steps} Adam steps)")
print("initial link lengths:", np.array([0.6, 0.6, 0.6]))
print("final link lengths:", np.asarray(jnp.exp(u)))
print(f"targets reached: {int(np.sum(res.success))} of {len(targets)}")
print(f"max position error: {float(np.max(res.pos_error)):.2e} m")
print("solutions q (rad):", np.asarray(res.q).tolist())

if args.out is not None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogy(history)
    ax.set_xlabel("Adam step")
    ax.set_ylabel("loss")
    ax.set_title("fitting link lengths through jk.ik")
    fig.tight_layout()
    path = args.out / "05_fit_link_lengths.png"
    fig.savefig(path, dpi=120)
    print("saved", path)
