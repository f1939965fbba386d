"""Triton's compile of jaxkin's GPU kernels, measured on any machine (no GPU needed).

    python bench/bench_triton.py --triton-python /tmp/tvenv/bin/python
    python bench/bench_triton.py --triton-python /tmp/tvenv/bin/python --dtype float64 --hoist

Lowers each kernel as JAX does for CUDA (Pallas' Triton IR, captured from the lowering)
and compiles it for an sm_90 GPU (H100) with the `triton` package, which carries its own
LLVM and ptxas: install it in a virtual environment of its own (``python -m venv
/tmp/tvenv && /tmp/tvenv/bin/pip install triton``) and name that python. Prints, per
kernel, the size of its IR, the loads and stores left after Triton's first stage, the
time of each stage (ttir, ttgir, llir, ptx, cubin) and of Triton's most expensive pass.

On the GPU machine XLA compiles the same IR with the Triton of its jaxlib (jaxlib 0.11),
not this package's, on another CPU: the times here are a proxy for finding where the
kernel's compile goes, not the figure `bench/device/compile.py` measures there.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
STAGES = ("ttir", "ttgir", "llir", "ptx", "cubin")


def dump(folder: str, dtype: str, hoist: bool) -> list[str]:
    """Lower each kernel for CUDA, writing its Triton IR to `folder`; returns the names."""
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import jax.numpy as jnp
    from jax._src.pallas.triton import pallas_call_registration as registration

    sys.path.insert(0, HERE)
    from _common import panda_urdf

    import jaxkin as jk
    from jaxkin._ik import fused
    from jaxkin._ik.config import Settings
    from jaxkin._ik.solve import Options

    captured = []
    lower = registration.lowering.lower_jaxpr_to_triton_module

    def capture(*args, **kwargs):
        result = lower(*args, **kwargs)
        captured.append(result.module.operation.get_asm(enable_debug_info=False))
        return result

    registration.lowering.lower_jaxpr_to_triton_module = capture
    lib = getattr(registration, "gpu_info_lib", None)  # jax 0.10 asks nothing
    if lib is not None:  # from jax 0.11 Pallas asks the device which GPU it is: an H100
        h100 = lib.get_gpu_info_from_version(lib.GpuVersion.H100)
        lib.get_gpu_info = lambda: h100
    panda = jk.load(panda_urdf(), ee="panda_link8")
    dt = jnp.dtype(dtype)

    def ik(kind):
        opts = Options(
            "lm", kind, 32, True, False, Settings(plan="accelerator", kernel="fused", hoist=hoist)
        )

        def solve(chain, target, q0, words):
            tol = dt.type(1e-3)
            return fused.solve(opts, chain, target, q0, words, tol, tol, jnp.int32(20))

        shape = (2000, 4, 4) if kind == "pose" else (2000, 3)
        args = (jnp.zeros(shape, dt), jnp.zeros((2000, 7), dt), jnp.zeros(2000, jnp.uint32))
        return solve, (panda, *args)

    def fk(chain, what):
        from jaxkin import _fk_fused

        q = jnp.zeros((1000, chain.dof), dt)
        return (lambda c, x: _fk_fused.compute(c, x, what)), (chain, q)

    kernels = {"ik Panda pose": ik("pose"), "ik Panda position": ik("position")}
    try:
        kernels["fk Panda frames"] = fk(panda, "frames")
        kernels["fk Panda jacobian"] = fk(panda, "jacobian")
        kernels["fk planar 10R frames"] = fk(jk.planar([1.0] * 10), "frames")
    except ImportError:  # a commit before the fk kernel (for comparisons)
        pass
    for name, (f, args) in kernels.items():
        captured.clear()
        start = time.perf_counter()
        jax.jit(f).trace(*args).lower(lowering_platforms=("cuda",))
        spent = time.perf_counter() - start
        print(f"{name} ({dtype}): traced and lowered in {spent:.2f} s", flush=True)
        with open(os.path.join(folder, name.replace(" ", "_") + ".ttir"), "w") as fh:
            fh.write(captured[-1])
    return list(kernels)


def compile_all(folder: str, names: list[str], warps: int) -> None:
    """Compile each dumped kernel stage by stage (this runs under the triton python)."""
    os.environ.setdefault("TRITON_DEFAULT_FP_FUSION", "1")  # what Triton 3.9 does unset
    os.environ["MLIR_ENABLE_TIMING"] = "1"  # the passes' times, printed by MLIR to stderr
    import triton
    from triton._C.libtriton import ir
    from triton.backends.compiler import GPUTarget
    from triton.compiler.compiler import IRSource, make_backend

    print(f"triton {triton.__version__}, target sm_90, {warps} warps, 1 stage")
    target = GPUTarget("cuda", 90, 32)
    backend = make_backend(target)
    options = backend.parse_options({"num_warps": warps, "num_stages": 1})
    head = "| kernel | IR (chars) | tensor loads + stores | " + " | ".join(STAGES)
    print(head + " | total | registers, spilled bytes (ptxas -v) |")
    print("|---|---|---|" + "---|" * (len(STAGES) + 2))
    for name in names:
        path = os.path.join(folder, name.replace(" ", "_") + ".ttir")
        context = ir.context()
        ir.load_dialects(context)
        backend.load_dialects(context)
        source = IRSource(path, context, backend)
        stages: dict = {}
        backend.add_stages(stages, options, source.language)
        module = source.make_ir(
            target, options, backend.get_codegen_implementation(options),
            backend.get_module_map(), context,
        )  # fmt: skip
        times, memory, ptx = [], "-", ""
        for stage in STAGES:
            start = time.perf_counter()
            module = stages[stage](module, {})
            times.append(time.perf_counter() - start)
            if stage == "ttir":
                lines = str(module).splitlines()
                memory = sum(bool(re.search(r"tt\.(load|store) .*tensor<", x)) for x in lines)
            if stage == "ptx":
                ptx = module
        cells = [f"{t:.1f} s" for t in times] + [f"**{sum(times):.1f} s**", _registers(ptx)]
        print(f"| {name} | {os.path.getsize(path)} | {memory} | " + " | ".join(cells) + " |")
        sys.stdout.flush()


def _registers(ptx: str) -> str:
    """ptxas' count of registers and spilled bytes for the kernel's PTX (the triton
    package's ptxas, or its newer one where the PTX's version needs it)."""
    import triton.backends.nvidia as nvidia

    folder = os.path.join(os.path.dirname(nvidia.__file__), "bin")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "kernel.ptx")
        with open(path, "w") as fh:
            fh.write(ptx)
        for name in ("ptxas", "ptxas-blackwell"):
            out = subprocess.run(
                [os.path.join(folder, name), "-arch=sm_90a", "-v", path, "-o", path + ".o"],
                capture_output=True, text=True, check=False,
            )  # fmt: skip
            regs = re.search(r"Used (\d+) registers", out.stderr)
            spill = re.search(r"(\d+) bytes spill stores", out.stderr)
            if regs:
                return f"{regs.group(1)}, {spill.group(1) if spill else '?'}"
    return "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triton-python", help="a python with the triton package")
    parser.add_argument("--warps", type=int, default=4)
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument(
        "--hoist", action="store_true", help="the IK kernel with Settings(hoist=True)"
    )
    parser.add_argument("--compile", metavar="DIR", help=argparse.SUPPRESS)  # the child's
    parser.add_argument("--names", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.compile:
        compile_all(args.compile, args.names.split(","), args.warps)
        return
    if not args.triton_python:
        parser.error("--triton-python: a python with the triton package is needed")
    with tempfile.TemporaryDirectory() as folder:
        names = dump(folder, args.dtype, args.hoist)
        child = [args.triton_python, __file__, "--compile", folder, "--names", ",".join(names)]
        result = subprocess.run(
            child + ["--warps", str(args.warps)], capture_output=True, text=True, check=False
        )
        print(result.stdout)
        timed = re.compile(r"\s+[0-9.]+ \(\s*[0-9.]+%\)")
        passes = [x for x in result.stderr.splitlines() if timed.match(x)]
        passes = [x for x in passes if "Total" not in x and "Rest" not in x]
        print("Triton's most expensive passes (any kernel):")
        print("\n".join(sorted(passes, key=lambda x: -float(x.split()[0]))[:8]))
        if result.returncode:
            print(result.stderr[-3000:])
            sys.exit(result.returncode)


if __name__ == "__main__":
    main()
