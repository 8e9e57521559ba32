"""The report's ``index.html``: one page with everything the report folder holds.

Self-contained: the figures are embedded as ``data:`` URIs (PNG and SVG; a PDF figure is
linked, relative to the page, since browsers do not draw PDF in ``<img>``), the styles
are inline, and nothing is fetched from the network, so the page works when the folder is
copied or opened from disk. It shows the tables (ILE, EVD, policy agreement, success
rates, the learned weights, the model check, the sound calibration and clock check), the
figures, and links to each result's ``result.json``.
From a sweep (``context``) it also shows the command, the cluster, the grid files and each
point with its worker and status, linking the point's results file. The same inputs give
the same bytes (no dates; PNG figures are byte-stable).

Every link is a relative path inside the report's folder (``href``): what a result or a
point names elsewhere (a cache entry's ``result.json``, a sweep's ``results/NAME.json``)
is copied into ``results/`` first (``copy_in``: never through a symlink), or not linked.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import tempfile
from pathlib import Path, PurePosixPath
from urllib.parse import quote

from .words import ILE_MEANING, MISSING, NO_TRUTH, missing_cells

PAGE = "index.html"
TABLES = (("ile", "ILE (mean and 95% interval over seeds)"), ("evd", "EVD"),
          ("agreement", "Policy agreement"), ("success", "Penetration success rates"),
          ("theta", "Learned weights"),
          ("model_check", "Model check: sound readings inside their 95% predictive band"),
          ("calibration", "Sound model (calibrated gains, noise, floor) and clock check"))
_MIME = {".png": "image/png", ".svg": "image/svg+xml"}
_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; background: #fff; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 560px; border: 1px solid #ddd; }
.failed { color: #b00; }
"""


def write_index(out: Path, summary: dict, results: list[dict], context: dict | None) -> Path:
    """Write ``out/index.html`` for a report's ``summary`` (``stages.report.write_report``)
    and its learn ``results``; returns the page's path."""
    out = Path(out)
    title = (context or {}).get("title") or f"rirl report: {out.name}"
    body = [f"<h1>{_e(title)}</h1>", _counts(summary)]
    if context:
        body.append(_sweep(context))
    body += _tables(summary.get("tables") or {})
    body.append(_figures(out, summary.get("plots") or []))
    if context and context.get("points"):
        body.append(_points(out, context["points"]))
    elif results:
        body.append(_results(out, results))
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{_e(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            + "\n".join(b for b in body if b) + "\n</body>\n</html>\n")
    path = out / PAGE
    path.write_text(page, encoding="utf-8")
    return path


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def href(rel: str) -> str:
    """A link to ``rel``, a relative POSIX path inside the page's folder, percent-quoted
    (``urllib.parse.quote``, but ``= , +``: a ``:`` cannot start a scheme such as
    ``javascript:``, nor ``?`` or ``#`` a query). A ``ValueError`` for a path that is
    empty, absolute, has a backslash, or an empty, ``.`` or ``..`` part: it could leave the
    folder."""
    parts = rel.split("/")
    if not rel or "\\" in rel or rel.startswith("/") or any(p in ("", ".", "..") for p in parts):
        raise ValueError(f"not a relative path inside the report: {rel!r}")
    return quote(rel, safe="/=,+")  # sub-delimiters a path may hold (point names have them)


def copy_in(out: Path, source: str | Path, rel: str) -> str | None:
    """Copy the file ``source`` to ``out/rel`` (written whole, beside its place, then renamed
    in) and return its ``href``; None, and nothing written, when ``rel`` is not a path inside
    ``out`` (``href``), ``source`` is not a file, or a folder on the way is a symlink (never
    written through)."""
    try:
        link = href(rel)
    except ValueError:
        return None
    source, parts = Path(source), PurePosixPath(rel).parts
    if not source.is_file():
        return None
    folder = Path(out)
    for part in parts[:-1]:
        folder = folder / part
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            return None
    data = source.read_bytes()
    folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{parts[-1]}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(name, 0o644)
        os.replace(name, folder / parts[-1])  # replaces a symlink there, never follows it
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return link


def _counts(summary: dict) -> str:
    parts = [f"{summary.get('results', 0)} learn results"]
    if summary.get("attack_runs"):
        parts.append(f"{summary['attack_runs']} attack runs")
    lines = [f"<p>{_e(', '.join(parts))}.</p>"]
    for w in summary.get("warnings") or []:
        lines.append(f"<p class=\"failed\">warning: {_e(w)}</p>")
    if summary.get("skipped"):
        items = "".join(f"<li>{_e(s)}</li>" for s in summary["skipped"])
        lines.append(f"<details><summary>skipped files ({len(summary['skipped'])})</summary>"
                     f"<ul>{items}</ul></details>")
    return "\n".join(lines)


def _sweep(context: dict) -> str:
    lines = ["<h2>Sweep</h2>"]
    if context.get("command"):
        lines.append(f"<p>Made by:</p><pre>{_e(context['command'])}</pre>")
    if context.get("cluster"):
        lines.append(f"<p>Cluster: {_e(context['cluster'])}</p>")
    for path, text in (context.get("grid_files") or {}).items():
        lines.append(f"<p>Grid <code>{_e(path)}</code>:</p><pre>{_e(text)}</pre>")
    return "\n".join(lines)


def _cell(value, missing: str = MISSING) -> str:
    if isinstance(value, float):
        text = missing if not math.isfinite(value) else f"{value:.4g}"
        return f"<td class=\"num\">{_e(text)}</td>"
    if isinstance(value, (int,)) and not isinstance(value, bool):
        return f"<td class=\"num\">{value}</td>"
    return f"<td>{_e(value)}</td>"


def html_table(frame) -> str:
    """A DataFrame as an HTML table (numbers to 4 significant digits). An empty cell says
    what the Markdown table's says (``words.missing_cells``: no ground truth, one seed, or
    '-'), from the frame's ``attrs`` (``no_truth``, ``estimated_noise``: see
    ``stages.report.write_tables``); an estimated noise is shown as one."""
    from ..plots.labels import NoiseLabel

    n = len(frame)
    seeds = frame["n_seeds"].tolist() if "n_seeds" in frame else None
    missing = missing_cells(seeds, frame.attrs.get("no_truth") or [False] * n)
    estimated = frame.attrs.get("estimated_noise") or [False] * n
    noise_at = list(frame.columns).index("noise") if "noise" in frame else -1
    head = "".join(f"<th>{_e(c)}</th>" for c in frame.columns)
    rows = []
    for row, empty, est in zip(frame.itertuples(index=False), missing, estimated):
        cells = [_cell(v, empty) for v in row]
        if est and noise_at >= 0:
            cells[noise_at] = _cell(NoiseLabel(float(row[noise_at]), True).text())
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table>\n<tr>{head}</tr>\n" + "\n".join(rows) + "\n</table>"


def _tables(tables: dict) -> list[str]:
    out = []
    for name, heading in TABLES:
        if name in tables and len(tables[name]):
            table = html_table(tables[name])
            if name == "theta":  # one row per result and feature: long
                table = (f"<details><summary>{len(tables[name])} rows</summary>\n{table}\n"
                         "</details>")
            csv = f"{name}_table.csv"
            note = _ile_meaning(tables[name]) if name == "ile" else ""
            out.append(f"<h2 id=\"{name}\">{_e(heading)}</h2>\n{note}"
                       f"<p><a href=\"{_e(href(csv))}\">{_e(csv)}</a></p>\n" + table)
    return out


def _ile_meaning(ile) -> str:
    """``words.ILE_MEANING`` as a paragraph, where some row of the ILE table has ground
    truth; else nothing (its cells say ``words.NO_TRUTH``)."""
    flags = ile.attrs.get("no_truth")
    if flags is not None and all(flags):
        return ""
    return f"<p>{_e(ILE_MEANING)}</p>\n"


def _figures(out: Path, plots: list[str]) -> str:
    if not plots:
        return ""
    items = []
    for plot in plots:
        path = Path(plot)
        mime = _MIME.get(path.suffix.lower())
        if mime is None:  # a PDF: linked when it is in the report's folder
            inside = path.parent.resolve() == Path(out).resolve()
            link = f"<a href=\"{_e(href(path.name))}\">{_e(path.name)}</a>" if inside \
                else _e(path.name)
            items.append(f"<p>{link}</p>")
            continue
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        items.append(f"<figure><img src=\"data:{mime};base64,{data}\" alt=\"{_e(path.stem)}\">"
                     f"<figcaption>{_e(path.name)}</figcaption></figure>")
    return "<h2 id=\"figures\">Figures</h2>\n" + "\n".join(items)


def _points(out: Path, points: list[dict]) -> str:
    """The sweep's points; a point that is done links the copy in the report of its results
    file (``result_file``, copied to ``result``, its path relative to the sweep's folder:
    ``[GRID/]results/NAME.json``)."""
    head = ("<tr><th>point</th><th>status</th><th>worker</th><th>cache hit</th>"
            "<th>seconds</th><th>results</th></tr>")
    rows = []
    for p in points:
        ok = p.get("status") == "done"
        url = copy_in(out, p["result_file"], p["result"]) \
            if ok and p.get("result_file") and p.get("result") else None
        link = (f"<a href=\"{_e(url)}\">{_e(PurePosixPath(p['result']).name)}</a>" if url
                else _e(p.get("error", "") if not ok else "-"))
        name = f"{p['grid']}/{p['name']}" if p.get("grid") else p["name"]
        status = _e(p.get("status", "")) if ok else \
            f"<span class=\"failed\">failed ({_e(p.get('stage', ''))})</span>"
        rows.append(f"<tr><td>{_e(name)}</td><td>{status}</td><td>{_e(p.get('worker') or '-')}"
                    f"</td><td>{_e(p.get('cache_hit', '-'))}</td>"
                    f"<td class=\"num\">{_e(p.get('seconds', '-'))}</td><td>{link}</td></tr>")
    return (f"<h2 id=\"points\">Points ({len(points)})</h2>\n<table>\n{head}\n"
            + "\n".join(rows) + "\n</table>")


def _results(out: Path, results: list[dict]) -> str:
    from ..plots.labels import result_noise

    head = ("<tr><th>domain</th><th>method</th><th>observation</th><th>noise</th>"
            "<th>ILE</th><th>result</th></tr>")
    rows = []
    for i, r in enumerate(results, 1):
        url = _result_copy(out, r.get("entry"), f"results/{i}/result.json")
        link = f"<a href=\"{_e(url)}\">result.json</a>" if url else "-"
        rows.append(f"<tr><td>{_e(r.get('domain', ''))}</td><td>{_e(r.get('method', ''))}</td>"
                    f"<td>{_e(r.get('observation', ''))}</td>"
                    f"<td>{_e(result_noise(r).text())}</td>"
                    f"{_ile_cell(r)}<td>{link}</td></tr>")
    return (f"<h2 id=\"results\">Results ({len(results)})</h2>\n<table>\n{head}\n"
            + "\n".join(rows) + "\n</table>")


def _ile_cell(r: dict) -> str:
    """A result's ILE, or ``words.NO_TRUTH`` without the true reward."""
    if r.get("theta_true") is None:
        return f"<td>{_e(NO_TRUTH)}</td>"
    ile = r.get("ile")
    return _cell(float(ile)) if ile is not None else _cell(MISSING)


def _result_copy(out: Path, entry: str | None, rel: str) -> str | None:
    """The ``href`` of a copy in the report of the ``result.json`` of the cache entry
    ``entry`` (what ``rirl learn --json`` names), when that file is a learn result; None
    otherwise (not copied, not linked)."""
    from .learn import RESULT_KIND

    if not entry:
        return None
    source = Path(entry) / "result.json"
    try:
        obj = json.loads(source.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(obj, dict) or obj.get("kind") != RESULT_KIND:
        return None
    return copy_in(out, source, rel)
