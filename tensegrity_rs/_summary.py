"""Short summaries of result objects: one line of counts, shares and ranges for ``repr``, the
same as a small HTML table for notebooks. Every result class writes its numbers once, in
``_summary``; :class:`Summary` turns them into both forms.

Example:
    >>> import numpy as np
    >>> share(np.array([True, True, False, True]))
    '3/4 (75%)'
    >>> span(np.array([0.5, np.nan, 0.25]))
    '[0.25, 0.5] (1 NaN)'
    >>> tally(np.array(["a", "b", "a"]))
    'a 2, b 1'
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from html import escape

import numpy as np
from numpy.typing import ArrayLike

Items = Mapping[str, object]


def share(mask: ArrayLike) -> str:
    """``true/total (percent)`` of a boolean array; a single flag prints as itself.

    Example:
        >>> share([True, False]), share(np.True_), share([])
        ('1/2 (50%)', 'True', '0/0')
    """
    m = np.asarray(mask, dtype=bool)
    return str(bool(m)) if m.ndim == 0 else fraction(int(m.sum()), m.size)


def fraction(part: int, total: int) -> str:
    """``part/total (percent)``.

    Example:
        >>> fraction(1, 3), fraction(0, 0)
        ('1/3 (33.3%)', '0/0')
    """
    return f"{part}/{total} ({100 * part / total:.3g}%)" if total else f"{part}/{total}"


def span(values: ArrayLike, fmt: str = ".4g") -> str:
    """``[min, max]`` of the finite values (one value when they are all equal), with the
    count of non-finite ones; ``none`` for no values, ``all NaN`` when none is finite.

    Example:
        >>> span([3, 1, 2]), span([2.0, 2.0]), span([], ".2f"), span([np.nan])
        ('[1, 3]', '2', 'none', 'all NaN')
        >>> span([0.1, -0.2], "+.2f")
        '[-0.20, +0.10]'
    """
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size == 0:
        return "none"
    finite = v[np.isfinite(v)]
    if finite.size == 0:
        return "all NaN"
    lo, hi = finite.min(), finite.max()
    text = format(lo, fmt) if lo == hi else f"[{lo:{fmt}}, {hi:{fmt}}]"
    bad = v.size - finite.size
    return f"{text} ({bad} NaN)" if bad else text


def tally(labels: ArrayLike, limit: int = 4) -> str:
    """The commonest labels with their counts, most frequent first (``limit`` of them).

    Example:
        >>> tally(["x"] * 3 + ["y", "z", "w", "v"], limit=2)
        'x 3, y 1, +3 more'
    """
    counts = Counter(str(x) for x in np.asarray(labels).reshape(-1)).most_common()
    text = ", ".join(f"{name} {n}" for name, n in counts[:limit])
    rest = len(counts) - limit
    return f"{text}, +{rest} more" if rest > 0 else text or "none"


def one_line(name: str, items: Items) -> str:
    """``Name(key=value, ...)``.

    Example:
        >>> one_line("Fit", {"fits": True, "width": "0.42"})
        'Fit(fits=True, width=0.42)'
    """
    return f"{name}({', '.join(f'{k}={v}' for k, v in items.items())})"


def html_table(
    name: str, items: Items, rows: Sequence[Items] = (), columns: Sequence[str] | None = None
) -> str:
    """A two-column table of ``items`` captioned ``name``, then, when ``rows`` are given, a
    table with one row per item of ``rows`` (its ``columns``, default the first row's keys).

    Example:
        >>> html_table("Fit", {"fits": True}).count("<table>")
        1
        >>> html_table("Run", {"n": 2}, [{"k": 0}, {"k": 1}]).count("<tr>")
        4
    """
    cell = lambda v: escape(str(v))  # noqa: E731
    body = "".join(f"<tr><th>{cell(k)}</th><td>{cell(v)}</td></tr>" for k, v in items.items())
    out = f"<table><caption>{cell(name)}</caption>{body}</table>"
    if rows:
        cols = list(columns or rows[0])
        head = "".join(f"<th>{cell(c)}</th>" for c in cols)
        lines = "".join(
            "<tr>" + "".join(f"<td>{cell(r.get(c, ''))}</td>" for c in cols) + "</tr>" for r in rows
        )
        out += f"<table><tr>{head}</tr>{lines}</table>"
    return out


class Summary:
    """Mixin: ``repr`` and ``_repr_html_`` from ``_summary()`` (and ``_details()``, rows for
    the notebook table, empty by default). Dataclasses using it need ``repr=False``.

    Example:
        >>> class Run(Summary):
        ...     def _summary(self):
        ...         return {"samples": 3, "ok": share([True, True, False])}
        >>> Run()
        Run(samples=3, ok=2/3 (66.7%))
    """

    # Longest detail table a notebook shows; past it, the one-line summary only.
    MAX_DETAIL_ROWS = 30

    def _summary(self) -> dict[str, object]:
        raise NotImplementedError

    def _details(self) -> list[dict[str, object]]:
        return []

    def __repr__(self) -> str:
        return one_line(type(self).__name__, self._summary())

    def _repr_html_(self) -> str:
        rows = self._details()
        return html_table(
            type(self).__name__,
            self._summary(),
            rows if len(rows) <= self.MAX_DETAIL_ROWS else (),
        )
