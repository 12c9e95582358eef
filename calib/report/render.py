"""Render a :class:`~calib.report.model.Report` as HTML, Markdown or JSON, and write it.

- HTML: one self-contained file; PNGs embedded as ``data:`` URIs, inline CSS
  with print rules, no script, no link, no address of any kind.
- Markdown: the same text and tables, each plot a PNG file in ``<stem>_files/``
  beside it, linked relatively.
- JSON: one object, the same numbers, no images.

Every file is written atomically (calib.atomic): the plots first, the page last.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from calib.atomic import atomic_output, atomic_write_text
from calib.report.inputs import parameter_cells
from calib.report.model import PARAMETER_COLUMNS, Report, ReportInputError, Section, Table, fmt

FORMATS = ("html", "md", "json")
_EXT = {".html": "html", ".htm": "html", ".md": "md", ".markdown": "md", ".json": "json"}

CSS = """
:root { --ink: #1b1b1b; --muted: #5a5a5a; --line: #d0d0d0; --ok: #1e7b34; --bad: #b3261e; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, Helvetica, sans-serif;
       color: var(--ink); background: #ffffff; margin: 0 auto; padding: 1.2em 2em 3em;
       max-width: 1180px; line-height: 1.4; font-size: 15px; }
header { border-bottom: 3px solid #1f5fa8; margin-bottom: 1em; }
h1 { font-size: 1.6em; margin: 0.2em 0; }
h2 { font-size: 1.25em; margin: 1.6em 0 0.5em; border-bottom: 1px solid var(--line); }
.meta { color: var(--muted); font-size: 0.9em; margin: 0.2em 0 0.8em; }
nav ol { columns: 2; font-size: 0.9em; margin: 0.3em 0; }
nav a { color: #1f5fa8; text-decoration: none; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.86em; width: 100%; }
caption { text-align: left; color: var(--muted); padding-bottom: 0.3em; }
th, td { border: 1px solid var(--line); padding: 0.25em 0.5em; text-align: left;
         vertical-align: top; }
th { background: #f0f3f7; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td[data-key="ci95"] { white-space: nowrap; }
tr.updated td { font-weight: bold; }
tr.not-identified td { color: var(--muted); }
.verdict { font-size: 1.05em; padding: 0.6em 0.8em; border-left: 6px solid var(--muted);
           background: #f6f6f6; }
.verdict.pass { border-color: var(--ok); }
.verdict.fail { border-color: var(--bad); }
.verdict b.pass { color: var(--ok); }
.verdict b.fail { color: var(--bad); }
ul.warnings li { color: #7a4b00; }
p.note { color: var(--muted); font-style: italic; }
figure { margin: 0.8em 0 1.4em; }
figure img { width: 100%; height: auto; border: 1px solid #eeeeee; }
figcaption { color: var(--muted); font-size: 0.88em; margin-top: 0.3em; }
@page { size: A4; margin: 14mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 10pt; }
  nav { display: none; }
  h2 { break-after: avoid; page-break-after: avoid; }
  figure, table, .verdict { break-inside: avoid; page-break-inside: avoid; }
  figure img { border: none; }
  th { background: #eeeeee; }
  .verdict { background: none; }
  a { color: inherit; text-decoration: none; }
}
"""


def format_of(path: str | Path, fmt_: str | None = None) -> str:
    """The output format: ``fmt_`` if given, else from the extension, else html."""
    if fmt_ is not None:
        if fmt_ not in FORMATS:
            raise ReportInputError(f"--format: must be one of {', '.join(FORMATS)} (got {fmt_!r})")
        return fmt_
    return _EXT.get(Path(path).suffix.lower(), "html")


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


# ---------------------------------------------------------------------- HTML
def _changed_table(changed: list[dict]) -> Table:
    """The summary's "what changed" table, the same in HTML and Markdown."""
    rows = [[c["name"], fmt(c["previous"]), fmt(c["value"]), fmt(c["change_percent"], 3),
             fmt(c["change_in_std"], 3)] for c in changed]  # fmt: skip
    return Table(["parameter", "previous", "new", "change (%)", "change (in std)"], rows)


def _html_table(t: Table) -> str:
    out = ["<table>"]
    if t.caption:
        out.append(f"<caption>{_e(t.caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{_e(c)}</th>" for c in t.columns) + "</tr>")
    for row in t.rows:
        out.append("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _html_summary(r: Report) -> str:
    s = r.summary
    v = s["verdict"]
    if v.get("recorded"):
        cls = "pass" if v["passed"] else "fail"
        word = "PASSED" if v["passed"] else "FAILED"
        rest = v["text"].split(" ", 1)[1] if " " in v["text"] else ""
        verdict = (
            f'<div class="verdict {cls}">Validation: <b class="{cls}">{word}</b> {_e(rest)}</div>'
        )
    else:
        verdict = f'<div class="verdict">Validation: {_e(v["text"])}</div>'
    out = [verdict]
    if s.get("whiteness"):
        out.append(f'<p class="whiteness">Whiteness: {_e(s["whiteness"]["text"])}.</p>')
    if s.get("message"):
        out.append(f"<p>{_e(s['message'])}</p>")
    out.append("<h3>What changed</h3>")
    if s["changed"]:
        out.append(_html_table(_changed_table(s["changed"])))
    else:
        out.append("<p>No parameter changed.</p>")
    out.append("<h3>Warnings</h3>")
    if s["warnings"]:
        out.append(
            '<ul class="warnings">' + "".join(f"<li>{_e(w)}</li>" for w in s["warnings"]) + "</ul>"
        )
    else:
        out.append("<p>None.</p>")
    absent = [x for x in r.sections if not x.present]
    if absent:
        out.append(
            '<p class="note">Left out for lack of data: '
            + _e(", ".join(x.title for x in absent))
            + " (see each section).</p>"
        )
    return "\n".join(out)


def _html_parameters(r: Report) -> str:
    out = [
        '<table id="parameter-table">',
        "<caption>Plant parameters of the new file; bold: updated by this calibration. "
        "95 % interval: value ± 1.96 std; change in std: (new − previous) / std.</caption>",
        "<tr>" + "".join(f"<th>{_e(h)}</th>" for _, h in PARAMETER_COLUMNS) + "</tr>",
    ]
    for row in r.parameters:
        cls = "updated" if row["updated"] else ("" if row["identified"] else "not-identified")
        cells = parameter_cells(row)
        tds = []
        for (key, _), c in zip(PARAMETER_COLUMNS, cells, strict=True):
            num = key in ("value", "std", "previous", "change_in_std")
            tds.append(
                f'<td class="num" data-key="{key}">{_e(c)}</td>'
                if num
                else f'<td data-key="{key}">{_e(c)}</td>'
            )
        out.append(f'<tr class="{cls}" data-param="{_e(row["name"])}">' + "".join(tds) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _html_section(s: Section) -> str:
    out = [f'<section id="{_e(s.id)}">', f"<h2>{_e(s.title)}</h2>"]
    if not s.present:
        out.append(f'<p class="note">{_e(s.note)}</p>')
        out.append("</section>")
        return "\n".join(out)
    out += [f"<p>{_e(t)}</p>" for t in s.text]
    out += [_html_table(t) for t in s.tables]
    for f in s.figures:
        data = base64.b64encode(f.png).decode("ascii")
        out.append(
            f'<figure><img alt="{_e(f.caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(f.caption)}</figcaption></figure>"
        )
    out.append("</section>")
    return "\n".join(out)


def to_html(r: Report) -> str:
    """The self-contained HTML page."""
    inputs = r.inputs
    meta = [f"created {r.created}", f"dualworm-calib {r.tool_version}"]
    if inputs.get("params"):
        meta.append(f"file {inputs['params']}")
    if inputs.get("previous"):
        meta.append(f"previous {inputs['previous']}")
    if inputs.get("logs"):
        meta.append("logs " + ", ".join(map(str, inputs["logs"])))
    toc = "".join(
        f'<li><a href="#{_e(sid)}">{_e(title)}</a></li>'
        for sid, title in [("summary", "Summary"), ("parameters", "Parameters")]
        + [(s.id, s.title) for s in r.sections]
    )
    body = [
        f'<header><h1>{_e(r.title)}</h1><p class="meta">{_e(" · ".join(meta))}</p></header>',
        f"<nav><ol>{toc}</ol></nav>",
        '<section id="summary"><h2>Summary</h2>',
        _html_summary(r),
        "</section>",
        '<section id="parameters"><h2>Parameters</h2>',
        _html_parameters(r),
        "</section>",
    ]
    body += [_html_section(s) for s in r.sections]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{_e(r.title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


# ---------------------------------------------------------------------- Markdown
def _md_cell(x: object) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _md_table(t: Table) -> str:
    out = []
    if t.caption:
        out.append(f"*{t.caption}*\n")
    out.append("| " + " | ".join(map(_md_cell, t.columns)) + " |")
    out.append("|" + "---|" * len(t.columns))
    out += ["| " + " | ".join(map(_md_cell, row)) + " |" for row in t.rows]
    return "\n".join(out) + "\n"


def files_dir(path: Path) -> Path:
    """Where the Markdown report's PNGs go: ``<stem>_files`` beside it."""
    return path.with_name(path.stem + "_files")


def to_markdown(r: Report, images: str) -> str:
    """The Markdown page; ``images`` is the folder (relative to the page) of the PNGs."""
    s = r.summary
    out = [
        f"# {r.title}\n",
        f"created {r.created}, dualworm-calib {r.tool_version}"
        + (f", file `{r.inputs['params']}`" if r.inputs.get("params") else "")
        + "\n",
    ]
    out.append("## Summary\n")
    out.append(f"**Validation:** {s['verdict']['text']}\n")
    if s.get("whiteness"):
        out.append(f"**Whiteness:** {s['whiteness']['text']}.\n")
    if s.get("message"):
        out.append(s["message"] + "\n")
    out.append("### What changed\n")
    if s["changed"]:
        out.append(_md_table(_changed_table(s["changed"])))
    else:
        out.append("No parameter changed.\n")
    out.append("### Warnings\n")
    out.append("\n".join(f"- {w}" for w in s["warnings"]) + "\n" if s["warnings"] else "None.\n")
    out.append("## Parameters\n")
    out.append(
        _md_table(
            Table(
                [h for _, h in PARAMETER_COLUMNS],
                [parameter_cells(row) for row in r.parameters],
                "95 % interval: value ± 1.96 std; change in std: (new − previous) / std",
            )
        )
    )
    for sec in r.sections:
        out.append(f"## {sec.title}\n")
        if not sec.present:
            out.append(f"*{sec.note}*\n")
            continue
        out += [t + "\n" for t in sec.text]
        out += [_md_table(t) for t in sec.tables]
        for f in sec.figures:
            alt = f.caption.replace("[", "(").replace("]", ")")
            out.append(f"![{alt}]({images}/{f.name}.png)\n\n{f.caption}\n")
    return "\n".join(out)


# ---------------------------------------------------------------------- JSON
def to_json(r: Report) -> str:
    """One JSON object: the same numbers, no images."""
    return json.dumps(r.as_dict(), indent=2, allow_nan=False, ensure_ascii=False) + "\n"


# ---------------------------------------------------------------------- write
def write_report(report: Report, path: str | Path, fmt: str | None = None) -> Path:
    """Write ``report`` to ``path`` atomically as ``fmt`` (default: from the extension)."""
    path = Path(path)
    kind = format_of(path, fmt)
    if kind == "html":
        atomic_write_text(path, to_html(report))
    elif kind == "json":
        atomic_write_text(path, to_json(report))
    else:
        folder = files_dir(path)
        folder.mkdir(parents=True, exist_ok=True)
        for f in report.figures:
            with atomic_output(folder / f"{f.name}.png") as tmp:
                tmp.write_bytes(f.png)
        atomic_write_text(path, to_markdown(report, folder.name))
    return path
