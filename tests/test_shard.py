"""`jk.shard_batch`, and fk / jacobians / ik on batches laid across two devices.

The main test process has one CPU device, so the two-device checks run in one
subprocess with ``--xla_force_host_platform_device_count=2`` (started when collection
ends, conftest.py, so that it runs beside the in-process tests): it computes every
function once on sharded inputs under `jax.jit` and once on one device, and reports
the differences and the output layouts as JSON. The reference for the IK answers is
the closed-form forward kinematics of a planar 3R arm, in NumPy. Replay runs only
its sharded call until that works (its one-device reference costs an MJX compile).
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.sharding import Mesh, NamedSharding

import jaxkin as jk

LINKS = (1.0, 0.8, 0.5)

TWO_DEVICES = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import jaxkin as jk

out = {"devices": jax.device_count()}
arm = jk.planar(LINKS)
spatial = jk.load(MODEL, ee="tool")
rng = np.random.default_rng(0)

def report(name, sharded, single):
    leaves_s, leaves_1 = jax.tree.leaves(sharded), jax.tree.leaves(single)
    out[name] = {
        "equal": all(bool(np.array_equal(np.asarray(a), np.asarray(b)))
                     for a, b in zip(leaves_s, leaves_1, strict=True)),
        "maxdiff": max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))
                       for a, b in zip(leaves_s, leaves_1, strict=True)),
        # every output leaf split over both devices along its leading axis
        "split": all(len(a.sharding.device_set) == 2
                     and [s.data.shape[0] for s in a.addressable_shards] == [a.shape[0] // 2] * 2
                     for a in leaves_s),
        "specs": sorted({str(a.sharding.spec) for a in leaves_s}),
    }

q = rng.uniform(-2, 2, (6, 3))
qs = jk.shard_batch(q)
report("fk", jax.jit(lambda q: jk.fk(arm, q))(qs), jk.fk(arm, q))
report("jacobians", jax.jit(lambda q: jk.jacobians(arm, q))(qs), jk.jacobians(arm, q))
qsp = rng.uniform(-1, 1, (4, spatial.dof))
report("fk_spatial", jax.jit(lambda q: jk.fk(spatial, q))(jk.shard_batch(qsp)), jk.fk(spatial, qsp))

# targets: the closed form of the planar arm; 6 targets in chunks of 4 (not a multiple)
l1, l2, l3 = LINKS
qt = rng.uniform(-2, 2, (6, 3))
c = np.cumsum(qt, -1)
tgt = np.stack([l1 * np.cos(c[:, 0]) + l2 * np.cos(c[:, 1]) + l3 * np.cos(c[:, 2]),
                l1 * np.sin(c[:, 0]) + l2 * np.sin(c[:, 1]) + l3 * np.sin(c[:, 2])], -1)
single = jk.ik(arm, tgt, restarts=2)  # one call on one device
report("ik_chunked", jax.jit(lambda t: jk.ik(arm, t, restarts=2, chunk_size=4))(
    jk.shard_batch(tgt)), single)
c = np.cumsum(np.asarray(single.q), -1)
reach = np.stack([l1 * np.cos(c[:, 0]) + l2 * np.cos(c[:, 1]) + l3 * np.cos(c[:, 2]),
                  l1 * np.sin(c[:, 0]) + l2 * np.sin(c[:, 1]) + l3 * np.sin(c[:, 2])], -1)
out["ik_closed_form_error"] = float(np.max(np.linalg.norm(reach - tgt, axis=-1)))
out["ik_success"] = bool(np.all(np.asarray(single.success)))
# replay: two 2-link trajectories, one per device; the one-device reference (an MJX
# compile) only once the sharded call runs
arm2 = jk.planar([1.0, 0.8], link_masses=[1.0, 0.5])
legs = [np.array([[0.0, 0.0], [0.5, -0.3]]), np.array([[0.2, 0.1], [-0.4, 0.6]])]
trs = [jk.traj.through_waypoints(w, segment_duration=0.05, rate_hz=100.0) for w in legs]
trs = jax.tree.map(lambda *a: jnp.stack(a), *trs)
try:
    rep = jk.sim.replay(arm2, jk.shard_batch(trs))
except Exception as exc:  # noqa: BLE001
    out["replay_error"] = f"{type(exc).__name__}: {exc}"[:300]
else:
    report("replay", rep, jk.sim.replay(arm2, trs))
try:
    jk.shard_batch(tgt[:5])
    out["odd_error"] = None
except jk.JaxkinError as exc:
    out["odd_error"] = str(exc)
print("RESULT " + json.dumps(out))
"""


_STARTED: dict = {}


def start_early():
    """The two-device subprocess (a Popen), started once: by conftest.py when collection
    ends, so that it runs beside the in-process tests."""
    if not _STARTED:
        repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        model = os.path.join(repo, "tests", "models", "arm5.xml")
        script = f"LINKS = {LINKS!r}\nMODEL = {model!r}\n" + TWO_DEVICES
        env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
        env.pop("JAX_ENABLE_X64", None)
        _STARTED["proc"] = subprocess.Popen(
            [sys.executable, "-c", script],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # below the in-process tests: it takes the cycles they leave idle
        os.setpriority(os.PRIO_PROCESS, _STARTED["proc"].pid, 10)
    return _STARTED["proc"]


@pytest.fixture(scope="module")
def two_devices():
    proc = start_early()
    try:
        stdout, stderr = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    lines = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, stderr[-3000:]
    return json.loads(lines[-1][len("RESULT ") :])


def test_two_devices_seen(two_devices):
    assert two_devices["devices"] == 2


@pytest.mark.parametrize("name", ["fk", "jacobians", "fk_spatial"])
def test_kinematics_sharded_equals_one_device(two_devices, name):
    r = two_devices[name]
    assert r["maxdiff"] <= 1e-12, r
    assert r["split"], r


def test_ik_sharded_chunked_equals_one_call(two_devices):
    r = two_devices["ik_chunked"]
    assert r["equal"], r


def test_ik_outputs_stay_sharded(two_devices):
    assert two_devices["ik_chunked"]["split"], two_devices["ik_chunked"]


def test_replay_sharded_equals_one_device(two_devices):
    r = two_devices.get("replay")
    assert r is not None, two_devices.get("replay_error")
    assert r["maxdiff"] <= 1e-9 and r["split"], r


def test_ik_answers_reach_targets(two_devices):
    assert two_devices["ik_success"]
    assert two_devices["ik_closed_form_error"] < 1e-5


def test_shard_batch_not_a_multiple(two_devices):
    # (jk.ik on such a batch, padded per chunk: tests/test_cli_ik.py, on two devices)
    msg = two_devices["odd_error"]
    assert msg is not None and msg.startswith("x:") and "2 devices" in msg and "5" in msg


# -- one device (this process) -----------------------------------------------------------


def test_shard_batch_one_device_pytree():
    x = {"q": np.arange(12.0).reshape(4, 3), "w": jnp.ones(4)}
    out = jk.shard_batch(x)
    assert set(out) == {"q", "w"}
    for name in out:
        assert isinstance(out[name].sharding, NamedSharding)
        np.testing.assert_array_equal(np.asarray(out[name]), np.asarray(x[name]))
    assert out["q"].dtype == jnp.result_type(float)


def test_shard_batch_under_jit_and_explicit_mesh():
    mesh = Mesh(np.asarray(jax.devices()), ("rows",))
    f = jax.jit(lambda q: jk.shard_batch(2.0 * q, mesh))
    out = f(np.ones((3, 2)))
    np.testing.assert_array_equal(np.asarray(out), 2.0 * np.ones((3, 2)))
    assert out.sharding.mesh.axis_names == ("rows",)


@pytest.mark.parametrize(
    "x, mesh, words",
    [
        (np.float64(1.0), None, ("x:", "leading")),
        ({"a": np.zeros(4), "b": np.zeros(3)}, None, ("x:", "4", "3")),
        ([], None, ("x:",)),
        (np.array(["a", "b"]), None, ("x:", "numeric")),
        (np.zeros(4), "cpu", ("mesh:", "Mesh")),
    ],
)
def test_shard_batch_bad_input(x, mesh, words):
    with pytest.raises(jk.JaxkinError) as info:
        jk.shard_batch(x, mesh)
    assert all(w in str(info.value) for w in words), str(info.value)
