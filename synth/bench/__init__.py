"""Benchmarks: ``python -m synth.bench`` (``make bench``); sections in :mod:`synth.bench.run`."""
from __future__ import annotations

from typing import Any

#: One figure of a benchmark table: ``name``, ``value``, ``unit``, optional ``target`` and ``note``.
Row = dict[str, Any]


def markdown_table(title: str, preamble: str, rows: list[Row]) -> str:
    """A benchmark report: ``# title``, the preamble, and one table row per figure (floats to 3
    significant digits).

    >>> print(markdown_table("t", "p", [{"name": "a", "value": 0.123456, "unit": "s"}]), end="")
    # t
    <BLANKLINE>
    p
    <BLANKLINE>
    | figure | value | unit | target | note |
    | --- | ---: | --- | --- | --- |
    | a | 0.123 | s |  |  |
    """
    lines = [f"# {title}\n\n{preamble}\n", "| figure | value | unit | target | note |", "| --- | ---: | --- | --- | --- |"]
    for r in rows:
        v = r["value"]
        vs = f"{v:.3g}" if isinstance(v, float) else str(v)
        lines.append(f"| {r['name']} | {vs} | {r.get('unit', '')} | {r.get('target', '')} | {r.get('note', '')} |")
    return "\n".join(lines) + "\n"
