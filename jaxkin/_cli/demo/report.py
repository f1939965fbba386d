"""The demo's record and formatting: `Context`, `Section`, number formats, text and markdown.

Each section is one function ``section(ctx) -> Section``: it computes its numbers,
compares them with an independent reference, and returns both the formatted table
and the raw numbers (``Section.values``), so the command line, the summary file and
the tests read the same figures.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass
class Context:
    """Options shared by every section: `quick` (shrink the slow parts), `out` (a folder)."""

    quick: bool = False
    out: str | None = None


@dataclasses.dataclass
class Section:
    """One demo section: a table of formatted cells, a verdict, and the raw numbers."""

    title: str
    intro: str
    headers: tuple[str, ...]
    rows: list[tuple[str, ...]]
    check: str  # what was compared, and against what tolerance
    ok: bool
    values: dict[str, Any]


def float_dtype():
    return jnp.result_type(float)


def machine_eps() -> float:
    return float(np.finfo(float_dtype()).eps)


def num(x) -> str:
    """A number as printed in both the console and the summary (6 significant digits)."""
    x = float(x) + 0.0  # no "-0"
    return f"{x:.6g}"


def sci(x) -> str:
    return f"{float(x):.2e}"


def vec(xs) -> str:
    return "[" + ", ".join(num(x) for x in xs) + "]"


# -- output -----------------------------------------------------------------------------


def _text_table(headers, rows, indent="    ") -> str:
    cols = list(zip(headers, *rows, strict=True))
    widths = [max(len(c) for c in col) for col in cols]
    lines = [headers, *rows]
    out = [
        indent + "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)) for line in lines
    ]
    out.insert(1, indent + "  ".join("-" * w for w in widths))
    return "\n".join(s.rstrip() for s in out)


def _wrap(text: str, width: int = 88, indent: str = "    ") -> str:
    import textwrap

    return textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent)


def format_text(k: int, s: Section) -> str:
    verdict = "ok" if s.ok else "FAILED"
    return "\n".join(
        [
            f"({k}) {s.title}",
            _wrap(s.intro),
            "",
            _text_table(s.headers, s.rows),
            "",
            _wrap(f"check: {s.check} -> {verdict}"),
            "",
        ]
    )


def _md_row(cells) -> str:
    # a literal "|" inside a cell would end it
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def format_markdown(sections: list[Section], header: str) -> str:
    lines = ["# jaxkin demo: summary", "", header, ""]
    for k, s in enumerate(sections, 1):
        lines += [f"## ({k}) {s.title}", "", s.intro, ""]
        lines.append(_md_row(s.headers))
        lines.append("|" + "---|" * len(s.headers))
        lines += [_md_row(row) for row in s.rows]
        lines += ["", f"**Check:** {s.check}: **{'ok' if s.ok else 'FAILED'}**", ""]
        for path in s.values.get("files", ()):
            name = os.path.basename(path)
            lines += [f"![{name}]({name})", ""]
    passed = sum(s.ok for s in sections)
    lines.append(f"{passed} of {len(sections)} checks passed.")
    return "\n".join(lines) + "\n"
