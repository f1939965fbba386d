"""Write the sample waypoint sets of ``jaxkin/data`` and check them with `jk.analytic`.

Run from the repository root: ``python jaxkin/data/make_samples.py``. It (re)writes
every ``*.csv`` here (format: see `jaxkin.io`; one waypoint per line, ``(W, n)``)
and stops with an error if a set is out of reach.

The shapes, in meters, for arms of unit links at the origin:

- a house drawn in one stroke (the "house of Santa Claus": 8 edges, each once),
  walls x in [0.8, 1.4], y in [-0.4, 0.2], roof apex (1.1, 0.6);
- a five-pointed star drawn in one stroke (a pentagram), circumradius 0.5 around
  (1.1, 0.1), starting at the top point.

Every point and every straight segment between points stays between 0.67 and
1.6 m from the origin, well inside the reach (0, 2) of `jk.planar([1, 1])`, so the
arm is never close to a singular (stretched or folded) pose on the way. The
3-link sets hold the tip at a fixed angle of 60 degrees, chosen so that the wrist
of `jk.planar([1, 1, 1])` stays between 0.44 and 1.56 m from the origin along
every segment.
"""

from __future__ import annotations

import os

import numpy as np

import jaxkin as jk

HERE = os.path.dirname(os.path.abspath(__file__))
TIP_ANGLE = np.pi / 3  # of the 3-link sets


def house():
    a, b, c, d, apex = (0.8, -0.4), (1.4, -0.4), (1.4, 0.2), (0.8, 0.2), (1.1, 0.6)
    return np.array([a, d, c, a, b, c, apex, d, b])


def star():
    angles = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    corners = np.array([1.1, 0.1]) + 0.5 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return corners[[0, 2, 4, 1, 3, 0]]


def segment_points(points, per_segment=100):
    """Points along the straight segments between consecutive points, (S, 2)."""
    s = np.linspace(0.0, 1.0, per_segment)[:, None, None]
    return (points[:-1][None] * (1 - s) + points[1:][None] * s).reshape(-1, 2)


def fk_2r(q):
    a = np.cumsum(q, axis=-1)
    return np.stack([np.cos(a).sum(-1), np.sin(a).sum(-1)], axis=-1)


def samples():
    """{name: (array (W, n), description)} of every sample set."""
    out = {}
    for shape, points in (("house", house()), ("star", star())):
        along = np.linalg.norm(segment_points(points), axis=-1)
        assert 0.6 < along.min() and along.max() < 1.7, (shape, along.min(), along.max())
        sols, valid = jk.analytic.two_link(points, 1.0, 1.0)
        assert np.all(np.asarray(valid)[:, 0]), shape
        q2 = np.asarray(sols)[:, 0]
        assert np.allclose(fk_2r(q2), points, atol=1e-12), shape

        pose = np.concatenate([points, np.full((len(points), 1), TIP_ANGLE)], axis=1)
        tip = np.array([np.cos(TIP_ANGLE), np.sin(TIP_ANGLE)])
        wrist = np.linalg.norm(segment_points(points - tip), axis=-1)
        assert 0.4 < wrist.min() and wrist.max() < 1.6, (shape, wrist.min(), wrist.max())
        sols, valid = jk.analytic.three_link(pose, 1.0, 1.0, 1.0)
        assert np.all(np.asarray(valid)[:, 0]), shape
        q3 = np.asarray(sols)[:, 0]
        assert np.allclose(fk_2r(q3), points, atol=1e-12), shape
        assert np.allclose(np.cos(q3.sum(-1) - TIP_ANGLE), 1.0, atol=1e-12), shape

        w = len(points)
        out[f"{shape}_xy"] = (points, f"{shape}: {w} workspace points x, y (m)")
        out[f"{shape}_pose"] = (pose, f"{shape}: {w} tip poses x, y (m), theta (rad)")
        out[f"{shape}_2dof"] = (
            q2,
            f"{shape}: {w} joint waypoints (rad) of jk.planar([1, 1]), tip at {shape}_xy",
        )
        out[f"{shape}_3dof"] = (
            q3,
            f"{shape}: {w} joint waypoints (rad) of jk.planar([1, 1, 1]), tip at {shape}_pose",
        )
    return out


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    for name, (arr, what) in samples().items():
        cols = {2: "x,y", 3: "x,y,theta"} if name.endswith(("_xy", "_pose")) else {}
        header = cols.get(arr.shape[1], ",".join(f"q{i + 1}" for i in range(arr.shape[1])))
        with open(os.path.join(HERE, f"{name}.csv"), "w") as f:
            f.write(f"# jaxkin sample waypoints: {what}\n")
            f.write("# written by jaxkin/data/make_samples.py; one waypoint per line (W, n)\n")
            f.write(header + "\n")
            for row in arr:
                f.write(",".join(f"{x:.17g}" for x in row) + "\n")
        print(f"{name}.csv: {arr.shape}")


if __name__ == "__main__":
    main()
