"""How `jk.ik` runs (never what it computes): the solver's settings, in one frozen record.

`Settings` is resolved on the host when `jk.ik` is called (`resolve`) and travels into
the jitted solve as part of its static options, so it is part of the compile cache's
key: a new setting compiles a new program, never reuses an old one. Nothing reads a
setting while tracing except from that record.

Benchmarks and tests choose settings with ``with jaxkin._ik.config.settings(plan=...):``;
users set the one environment variable, ``JAXKIN_IK_KERNEL`` (``auto``, the default,
or ``xla``), read and checked here only.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import os

import jax

from .._errors import JaxkinError

PLANS = ("cpu", "accelerator")
HELD_BY = ("step", "gradient")
KERNELS = ("fused", "xla")


@dataclasses.dataclass(frozen=True)
class Settings:
    """The solver's settings (hashable, static). None: chosen by the device.

    Attributes:
        plan: "cpu" (a target's seeds one after another) or "accelerator" (a small
            batch's seeds side by side); see `jaxkin._ik.plan`.
        wide: the most slots of the accelerator plan (on an H200 a loop iteration of the
            Panda's solver took ~90 us at 2000 slots and ~310 us at 66000;
            bench/README.md, "On a GPU").
        held_by: what the active set at the joint limits tests: the LM step ("step") or
            the descent direction J^T e ("gradient": one solve less per iteration); None:
            "gradient" for the XLA queue on a residual of at most 6 rows (one end
            effector; 1000 targets, restarts=32, 2-core Xeon: Panda 81 against 93 ms, UR5
            79 against 93 ms, the same success, 1 s less to compile), else "step" (a
            humanoid's hands and feet, 24 rows: 98.8 % against 99.1 %, where the joints'
            coupling decides which limit holds). The fused GPU kernel takes the same rule,
            so that it solves as the XLA queue does (its residuals have 3 or 6 rows).
        kernel: "fused" (the GPU kernel of `jaxkin._ik.fused`; interpreted by Pallas on
            a CPU, for the tests) or "xla" (the work queue); None: fused where it
            applies (LM on a spatial chain on one CUDA GPU of capability >= 8.0),
            and XLA's program, with a warning, for the rest of the process where a
            top-level call's kernel cannot be built (`jaxkin._device.give_up`).
        block, warps: lanes (GPU threads) per fused kernel program and its warps.
        lanes: the fused kernel's lanes per target (a power of 2; fewer where the target
            has fewer seeds): lane l tries seeds l, l + lanes, ..., and no seed above the
            lowest one that converged is tried. 8 (an H100, Panda, restarts=32: a batch of
            1e6 in 50 against 113 ms at 32 lanes, a third of the iterations; 2000 in the
            same 0.5 ms; bench/README.md, run 5).
        programs, turns, launch: the fused kernel's grid, the blocks of targets each
            program solves in turn, and the most targets a launch holds, the same at
            every batch size (so that every batch size launches one compiled kernel): a
            launch holds `programs * turns` blocks of `block / lanes` targets, at most
            `launch` targets' blocks (`jaxkin._ik.fused.launch_blocks`: 16384 blocks of 4
            targets at restarts=32, 512 blocks of 128 at restarts=0, whose 2048 programs
            x 8 turns would hold 2M targets, to which every batch would be padded); a
            larger batch is launched in turns, and the empty blocks at a launch's end are
            not solved.
        kernel_file: keep the fused kernel's compile in XLA's kernel file
            (`jaxkin._ik.kernel_cache.xla_options`), so that a new batch size or process
            does not compile it again; False: XLA compiles it with every program.
        hoist: True: the fused kernel loads the chain's constants once, before its
            loop, and holds them in registers (ptxas then spills ~700 bytes a thread
            for the Panda); False (the default): it loads each where it is used (24
            bytes spilled; more loads, all hits in the cache). On an H200 (run 4 of
            bench/README.md) False took the Panda's batch of 1e6 from 159 to 114 ms,
            and its batch of 2000 from 2.95 to 3.43 ms.
        progress: LM gives up an attempt whose cost stops falling fast
            (`jaxkin._ik.lm.slow`) and, where no seed converges, polishes the best one to
            the end; False: every attempt runs to its end (`lm.stalled` or max_iters).
    """

    plan: str | None = None
    wide: int = 1 << 17
    held_by: str | None = None
    kernel: str | None = None
    block: int = 128
    warps: int = 4
    lanes: int = 8
    programs: int = 2048
    turns: int = 8
    launch: int = 1 << 16
    progress: bool = True
    kernel_file: bool = True
    hoist: bool = False

    def __post_init__(self):
        for name, allowed in (("plan", PLANS), ("held_by", HELD_BY), ("kernel", KERNELS)):
            value = getattr(self, name)
            if value is not None and value not in allowed:
                raise JaxkinError(f"{name}: expected one of {allowed} or None, got {value!r}")
        for name in ("progress", "kernel_file", "hoist"):
            if not isinstance(getattr(self, name), bool):
                raise JaxkinError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        for name in ("wide", "block", "warps", "lanes", "programs", "turns", "launch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise JaxkinError(f"{name}: expected a positive integer, got {value!r}")
        for name in ("block", "lanes"):
            value = getattr(self, name)
            if value & (value - 1):
                raise JaxkinError(f"{name}: expected a power of 2, got {value!r}")


_override: contextvars.ContextVar[Settings | None] = contextvars.ContextVar(
    "jaxkin_ik_settings", default=None
)


@contextlib.contextmanager
def settings(**changes):
    """Solve with some settings changed (`Settings`' fields) inside the block."""
    token = _override.set(dataclasses.replace(current(), **changes))
    try:
        yield _override.get()
    finally:
        _override.reset(token)


def current() -> Settings:
    """The settings in force: those of an enclosing `settings` block, else the defaults
    with the environment's ``JAXKIN_IK_KERNEL``."""
    chosen = _override.get()
    return chosen if chosen is not None else _defaults(os.environ.get("JAXKIN_IK_KERNEL"))


@functools.lru_cache(maxsize=16)
def _defaults(env: str | None) -> Settings:
    """The default settings under ``JAXKIN_IK_KERNEL=env`` (made once: `jk.ik` asks for
    them at every call)."""
    choice = (env or "auto").strip().lower()
    if choice not in ("auto", "xla"):
        raise JaxkinError(f'JAXKIN_IK_KERNEL: expected "auto" or "xla", got {choice!r}')
    return Settings(kernel="xla" if choice == "xla" else None)


def resolve(s: Settings, fused_applies: bool, rows: int = 6) -> Settings:
    """`s` with nothing left to the device: the plan by the default backend, the kernel
    fused where `fused_applies` (and not turned off), the active set's test by the
    residual's `rows`."""
    return _resolve(s, fused_applies, rows, jax.default_backend())


@functools.lru_cache(maxsize=256)
def _resolve(s, fused_applies, rows, backend):
    plan = s.plan or ("cpu" if backend == "cpu" else "accelerator")
    kernel = "fused" if fused_applies and s.kernel != "xla" else "xla"
    held_by = s.held_by or ("gradient" if rows <= 6 else "step")
    return dataclasses.replace(s, plan=plan, kernel=kernel, held_by=held_by)
