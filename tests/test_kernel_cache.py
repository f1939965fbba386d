"""The memo of Pallas' Triton compile (`jaxkin._ik.kernel_cache`): one compile per
kernel, in memory and, with JAX's persistent cache set, on disk for a new process."""

from __future__ import annotations

import os
import types

import jax
import jax.numpy as jnp
import jaxlib
import pytest
from jax._src.lib import triton

from jaxkin._ik import kernel_cache, plan
from jaxkin._ik.config import Settings


@pytest.fixture
def counted(monkeypatch):
    """A stand-in for the GPU compile that counts its calls (CPU here has none)."""
    if not hasattr(triton, "compile"):
        pytest.skip("jaxlib >= 0.11: XLA compiles Pallas' kernels, there is no memo to test")
    calls = []

    def fake(platform, module, arch_name, *, num_warps, num_ctas, num_stages):
        calls.append(bytes(module))
        return types.SimpleNamespace(asm=f"ptx of {bytes(module)!r}", hsaco_path="", smem_bytes=64)

    monkeypatch.setattr(triton, "compile", fake)
    monkeypatch.setattr(kernel_cache, "_memo", {})
    assert kernel_cache.install() and kernel_cache.install()  # idempotent
    return calls


def _compile(ir, warps=4):
    return triton.compile("cuda", ir, "9.0", num_warps=warps, num_ctas=1, num_stages=1)


def test_one_compile_per_kernel(counted):
    first = _compile(b"kernel a")
    assert _compile(b"kernel a") is first
    assert counted == [b"kernel a"]
    _compile(b"kernel b")
    _compile(b"kernel a", warps=8)  # other options: another kernel
    assert counted == [b"kernel a", b"kernel b", b"kernel a"]


def test_kept_on_disk_for_a_new_process(counted, tmp_path, monkeypatch):
    # where `jax_compilation_cache_dir` is set (not set here: it is the process's own)
    folder = tmp_path / "jaxkin-triton"
    monkeypatch.setattr(kernel_cache, "_folder", lambda: str(folder))
    first = _compile(b"kernel a")
    monkeypatch.setattr(kernel_cache, "_memo", {})  # a new process: the memory is empty
    again = _compile(b"kernel a")
    assert counted == [b"kernel a"]
    assert (again.asm, again.smem_bytes) == (first.asm, first.smem_bytes)
    [entry] = folder.iterdir()
    entry.write_text("{broken")
    monkeypatch.setattr(kernel_cache, "_memo", {})
    _compile(b"kernel a")  # an unreadable entry is compiled again
    assert counted == [b"kernel a", b"kernel a"]


def test_xla_keeps_the_fused_kernels_in_a_file(monkeypatch, tmp_path):
    """On a GPU the fused kernel's top-level program gets XLA's kernel-cache file: beside
    JAX's persistent cache where that is set (named by jaxlib and the device), else in
    this process's folder; its programs, XLA's command buffers off; JAX accepts the
    options; a CPU solve gets none of them."""
    fused = Settings(plan="accelerator", kernel="fused")
    assert plan.compile_options(fused, 2000) == ()  # on this CPU: no GPU options
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        options = dict(plan.compile_options(fused, 2000))
        jax.config.update("jax_compilation_cache_dir", None)
        alone = dict(plan.compile_options(fused, 2000))["xla_gpu_kernel_cache_file"]
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    path = options["xla_gpu_kernel_cache_file"]
    assert path.startswith(str(tmp_path / "jaxkin-xla")) and (tmp_path / "jaxkin-xla").is_dir()
    kind = jax.devices()[0].device_kind  # "cpu" here
    assert os.path.basename(path) == f"kernels-jaxlib{jaxlib.__version__}-{kind}.bin"
    assert alone.startswith(kernel_cache._process_folder())
    assert plan.compile_options(Settings(plan="accelerator", kernel="xla"), 2000) == ()
    # the fused kernel's programs launch without XLA's command buffers, the file or not
    no_file = Settings(plan="accelerator", kernel="fused", kernel_file=False)
    assert dict(plan.compile_options(no_file, 2000)) == plan.NO_COMMAND_BUFFERS
    assert dict(plan.launch_options(fused)) == plan.NO_COMMAND_BUFFERS
    assert options.items() >= plan.NO_COMMAND_BUFFERS.items()
    # the options exist in this jaxlib's XLA (a CPU compile ignores them)
    f = jax.jit(lambda x: x + 1, compiler_options=options)
    assert float(f(jnp.float32(1))) == 2.0
