"""The HTML of the study's pages: tables, numbers in scientific notation, figures
embedded as PNG, the page's style, and the writer of a self-contained page.
"""

from __future__ import annotations

import base64
import html
import math
import os




VERDICT_CLASS = {"holds": "v-holds", "partly": "v-partly", "does not hold": "v-fails", "undetermined": "v-und",
                  "not tested": "v-nt", "packing difference": "v-pack"}


def embed(png: str) -> str:
    with open(png, "rb") as fh:
        data = base64.b64encode(fh.read()).decode("ascii")
    return f'<img alt="{html.escape(os.path.basename(png))}" src="data:image/png;base64,{data}">'


def cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def html_table(header, rows, cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table{f' class={cls!r}' if cls else ''}><tr>{head}</tr>{body}</table>"


def sci(x: float, unit: str = "") -> str:
    """A number as the paper prints it: 5.49×10<sup>5</sup> (plain below 1e4 and above 1e-3)."""
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        text = f"{x:.4g}"
    else:
        e = math.floor(math.log10(abs(x)))
        text = f"{x / 10 ** e:.2f}×10<sup>{e}</sup>"
    return text + (f" {unit}" if unit else "")


def quote_cells(c: dict) -> str:
    """A claim's quote (with where and key) and packing cells of the claims tables."""
    return (f"<td class='quote'>&ldquo;{html.escape(c['quote'].replace('$', ''))}&rdquo;<div class='where'>"
            f"{html.escape(c['where'])} &middot; <code>{html.escape(c['key'])}</code></div></td>"
            f"<td class='packing'>{html.escape(c['packing'])}</td>")


STYLE = (
    "body{font-family:sans-serif;max-width:1250px;margin:auto;padding:0 12px;line-height:1.35}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 6px;font-size:90%;"
    "vertical-align:top}th{background:#eee}img{max-width:100%}tr.paper td{background:#f4f4fb}"
    "table.claims{width:100%;table-layout:fixed}table.claims td{font-size:85%}"
    "th.verdict{width:8%}th.quote{width:30%}th.packing{width:9%}th.measured{width:30%}th.rule{width:23%}"
    "th.changed{width:2em}td.changed{text-align:center;font-weight:bold}"
    "td.measured,td.rule{word-wrap:break-word;overflow-wrap:anywhere}"
    ".where{color:#555;font-size:90%;margin-top:3px}.note{color:#444;font-style:italic;margin-top:4px}"
    "td.verdict{font-weight:bold;text-align:center}"
    ".v-holds{background:#d4edda;color:#155724}.v-partly{background:#fff3cd;color:#7a5a00}"
    ".v-fails{background:#f8d7da;color:#721c24}.v-nt{background:#e2e3e5;color:#383d41}"
    ".v-und{background:#fff3cd;color:#6c5200;font-style:italic}.v-pack{background:#d6e4f0;color:#1c3d5a}"
    "p.counts span{padding:2px 8px;border-radius:3px;margin-right:4px;font-weight:bold}")


def write_html(path: str, title: str, parts: list[str]) -> str:
    """One self-contained HTML page (the report's style) of ``parts``; returns ``path``."""
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{STYLE}</style></head><body>{''.join(parts)}</body></html>")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(doc)
    return path
