"""One Markdown table formatter for every table the project prints or shows (the fleet report,
the asset previews in the Dagster UI, the ingest summary on the console)."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence


def markdown_table(columns: Sequence[str], rows: Iterable[Sequence], fmt: Callable[[object], str] = str,
                   align: bool = False) -> str:
    """A GitHub-flavoured Markdown table: a header row of ``columns``, the ``|---|`` separator, and
    one row per item of ``rows`` with each cell ``fmt(value)`` (``|`` in a cell escaped). ``align``:
    pad every column to its widest cell, so the table also reads well as plain text (console)."""
    head = [str(c) for c in columns]
    body = [[fmt(v).replace("|", "\\|") for v in r] for r in rows]
    if align:
        w = [max([len(head[i]), *(len(r[i]) for r in body)]) for i in range(len(head))]
        head = [c.ljust(w[i]) for i, c in enumerate(head)]
        body = [[c.ljust(w[i]) for i, c in enumerate(r)] for r in body]
        sep = "|" + "|".join("-" * (n + 2) for n in w) + "|"
        return "\n".join(["| " + " | ".join(head) + " |", sep] + ["| " + " | ".join(r) + " |" for r in body])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)
