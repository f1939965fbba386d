"""`jaxkin demo`: the course checks, printed and written to a markdown summary.

The kinematics sections are in `checks`, the motions (trajectories, the simulated arm,
their pictures) in `motion`, the record and its formatting in `report`. ``ctx.quick``
lets the long sections shrink, ``ctx.out`` is where they write files.
"""

from __future__ import annotations

import os
import sys
from typing import TextIO

import jax
import jax.numpy as jnp

from . import checks, motion
from .report import Context, Section, float_dtype, format_markdown, format_text

SECTIONS = checks.SECTIONS + motion.SECTIONS


def run(
    *, out: str | None = None, quick: bool = False, file: TextIO | None = None
) -> list[Section]:
    """Run every demo section, print it, and write ``out/summary.md`` when `out` is given.

    **Arguments:**

    - `out`: a folder for the summary (created if missing), or None for no files.
    - `quick`: shrink the slow sections.
    - `file`: where to print; default standard output.

    **Returns:** the list of `Section` results, in order.
    """
    file = sys.stdout if file is None else file
    if out is not None:
        os.makedirs(out, exist_ok=True)
    ctx = Context(quick=quick, out=out)
    dtype = jnp.dtype(float_dtype()).name
    hint = " (set JAX_ENABLE_X64=1 for float64)" if dtype == "float32" else ""
    header = (
        f"jaxkin demo: {dtype}{hint}, jax {jax.__version__}, {jax.devices()[0].platform}"
        f"{', quick' if quick else ''}"
    )
    print(header + "\n", file=file, flush=True)
    sections = []
    for k, fn in enumerate(SECTIONS, 1):
        s = fn(ctx)
        sections.append(s)
        print(format_text(k, s), file=file, flush=True)
    passed = sum(s.ok for s in sections)
    print(f"{passed} of {len(sections)} checks passed.", file=file)
    if out is not None:
        path = os.path.join(out, "summary.md")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(format_markdown(sections, header))
        print(f"wrote {path}", file=file)
    return sections
