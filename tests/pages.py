"""The tables of a written page, read back as the reader sees them: :func:`page_tables` gives
the tables of one section (from its ``<h2>`` heading to the next) as DataFrames of the cells'
text, :func:`numbers` a column of them as floats."""

from __future__ import annotations

from html.parser import HTMLParser

import numpy as np
import pandas as pd


class _Tables(HTMLParser):
    """The tables of a piece of HTML: a list of tables, each a list of rows of cell texts."""

    def __init__(self):
        super().__init__()
        self.tables, self._cell = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def page_tables(text: str, heading: str | None = None) -> list[pd.DataFrame]:
    """The tables of the page ``text`` (of its section under ``<h2>heading</h2>`` if given), each
    with its first row as the header and the cells as text."""
    if heading is not None:
        text = text.split(f"<h2>{heading}</h2>", 1)[1].split("<h2>", 1)[0]
    parser = _Tables()
    parser.feed(text)
    return [pd.DataFrame(rows[1:], columns=rows[0]) for rows in parser.tables]


def numbers(column: pd.Series) -> np.ndarray:
    """A column of a page's table as floats (an empty cell is NaN)."""
    return np.array([float(x) if x else np.nan for x in column])
