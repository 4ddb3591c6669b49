"""HTML pieces shared by the report (:mod:`reliability.report`) and the sweep
(:mod:`reliability.sweep`): one style sheet and tables from DataFrames. The pages are
self-contained: no scripts, no network."""

from __future__ import annotations

import html

import pandas as pd

__all__ = ["CSS", "html_table", "page"]

#: The style sheet of every page.
CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;font-size:12px;margin:0.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}
.fail{color:#b00;font-weight:bold}.pass{color:#070}img{max-width:100%;border:1px solid #ddd}
figure{margin:1em 0}figcaption{font-size:13px;color:#444}code{background:#f4f4f4}"""


def html_table(df: pd.DataFrame, floatfmt: str = "{:.4g}") -> str:
    """``df`` as an HTML table without its index, floats by ``floatfmt``, missing values empty."""
    return df.to_html(index=False, float_format=lambda x: floatfmt.format(x), border=0, na_rep="")


def page(title: str, body: str) -> str:
    """A complete page: ``title`` (escaped) in the head, :data:`CSS`, and ``body`` (HTML)."""
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body>{body}</body></html>\n")
