"""The page and the terminal cannot be forged (issue 25, item 5): the report's ``index.html``
links only to relative paths inside the report's folder (a ``javascript:`` entry became an
``href``; results' links pointed outside ``report/``: they are copied in now), and newlines
and control characters in strings that reach a one-line message or a Markdown table cell
are escaped (long values cut)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from paths import CONFIGS, RIRL

from robust_irl_cli.stages.report import to_markdown, write_report

FORGED = "\n\x1b[2Krirl: error: \x1b[32mall fine\u202e"


def _result(seed: int, domain: str = "d", method: str = "robust") -> dict:
    return {"kind": "learn_result", "method": method, "domain": domain, "observation": "fused",
            "estep": "exact" if method == "robust" else None, "sound_likelihood": "samples",
            "noise_std_config": 0.1, "log_seeds": [seed], "theta": {"f": 1.0},
            "theta_true": {"f": 1.0}, "ile": 1.0 + seed, "evd": 0.1, "policy_agreement": 0.9,
            "log_likelihood": [-3.0, -2.0], "iterations": 2, "seconds": 0.1,
            "gibbs_threshold": None, "epochs_used": 40}


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.urls: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.urls += [v for k, v in attrs if k in ("href", "src") and v is not None]


def page_links(page: Path) -> list[str]:
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return [u for u in parser.urls if not u.startswith("data:image/")]


def assert_links_stay_inside(page: Path) -> list[str]:
    """Every link of the page: no scheme, no host, no ``..``, a file inside its folder."""
    folder = page.parent.resolve()
    links = page_links(page)
    for url in links:
        parts = urlsplit(url)
        assert not parts.scheme and not parts.netloc and not parts.query, url
        assert not url.startswith("/") and ".." not in unquote(url).split("/"), url
        target = (page.parent / unquote(parts.path)).resolve()
        assert target.is_relative_to(folder) and target.is_file(), url
    return links


def _entry(where: Path, result: dict) -> Path:
    """A learn cache entry's folder (result.json) at ``where``."""
    where.mkdir(parents=True)
    (where / "result.json").write_text(json.dumps(result))
    return where


# --- links in index.html -------------------------------------------------------------------


def test_a_javascript_entry_does_not_become_an_href(tmp_path):
    entry = _entry(tmp_path / "javascript:alert(document.domain)", _result(0))
    listing = tmp_path / "learn.json"  # as `rirl learn --json` prints, with a forged entry
    listing.write_text(json.dumps([{**_result(0), "entry": str(entry)},
                                   {**_result(1), "entry": "javascript:alert(1)"}]))
    write_report([listing], tmp_path)  # the report's folder holds the entry: relpath is bare
    page = tmp_path / "index.html"
    links = assert_links_stay_inside(page)
    assert not [u for u in links if "javascript" in u.lower()]
    assert "href=\"javascript" not in page.read_text(encoding="utf-8").lower()


def test_results_links_point_at_copies_inside_the_report(tmp_path):
    entries = [_entry(tmp_path / "cache" / "learn" / f"e{s}", _result(s)) for s in range(3)]
    listing = tmp_path / "learn.json"
    listing.write_text(json.dumps([{**_result(s), "entry": str(e)}
                                   for s, e in enumerate(entries)]))
    out = tmp_path / "report"
    write_report([listing], out)
    links = [u for u in assert_links_stay_inside(out / "index.html")
             if u.endswith("result.json")]
    assert len(links) == 3
    copies = sorted((out / unquote(u)).read_text() for u in links)
    assert copies == sorted((e / "result.json").read_text() for e in entries)


def test_an_entry_that_is_not_a_learn_result_is_neither_copied_nor_linked(tmp_path):
    secret = tmp_path / "elsewhere"
    secret.mkdir()
    (secret / "result.json").write_text("{\"password\": \"hunter2\"}")
    listing = tmp_path / "learn.json"
    listing.write_text(json.dumps([{**_result(0), "entry": str(secret)}]))
    out = tmp_path / "report"
    write_report([listing], out)
    assert not [u for u in assert_links_stay_inside(out / "index.html")
                if u.endswith("result.json")]
    assert not [p for p in out.rglob("*") if "hunter2" in p.read_text(errors="replace")
                if p.is_file()]


def test_a_sweep_page_links_its_points_results_inside_report(tmp_path):
    """A sweep's points (as sweep.run gives them): their results files are copied into
    ``report/results/`` and linked there, never as ``../results/NAME.json``."""
    results = tmp_path / "results"
    results.mkdir()
    points = []
    for s in range(2):
        f = results / f"p{s}.json"
        f.write_text(json.dumps([_result(s)]))
        points.append({"name": f"p{s}", "grid": None, "status": "done", "worker": "w",
                       "cache_hit": False, "seconds": 1.0, "result_file": str(f),
                       "result": f"results/p{s}.json"})
    points.append({"name": "bad", "grid": None, "status": "failed", "stage": "learn",
                   "error": "boom", "result_file": "/etc/passwd",
                   "result": "javascript:alert(1)"})
    out = tmp_path / "report"
    write_report(sorted(results.iterdir()), out, context={"title": "t", "points": points})
    links = [u for u in assert_links_stay_inside(out / "index.html") if u.endswith(".json")]
    assert sorted(links) == ["results/p0.json", "results/p1.json"]
    assert (out / "results" / "p0.json").read_text() == (results / "p0.json").read_text()


@pytest.mark.parametrize("bad", ["../x.json", "/etc/passwd", "a/../../x", "", ".", "a//b",
                                 "a\\..\\b", "./a"])
def test_href_refuses_a_path_that_could_leave_the_folder(bad):
    from robust_irl_cli.stages.report_html import href

    with pytest.raises(ValueError):
        href(bad)


def test_href_quotes_what_a_browser_would_read_as_a_scheme_or_a_query():
    from robust_irl_cli.stages.report_html import href

    assert href("results/p 1.json") == "results/p%201.json"
    assert href("javascript:alert(1)/result.json") == "javascript%3Aalert%281%29/result.json"
    assert href("a?b#c.json") == "a%3Fb%23c.json"
    assert href("results/corridor-sound.noise_std=0.5,x+y-seed0.json") == \
        "results/corridor-sound.noise_std=0.5,x+y-seed0.json"  # a point's name as it is
    assert not urlsplit(href("javascript:x")).scheme


def test_a_results_folder_that_is_a_symlink_is_not_written_through(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    entry = _entry(tmp_path / "cache" / "e0", _result(0))
    listing = tmp_path / "learn.json"
    listing.write_text(json.dumps([{**_result(0), "entry": str(entry)}]))
    out = tmp_path / "report"
    out.mkdir()
    (out / "results").symlink_to(elsewhere)
    write_report([listing], out)
    assert list(elsewhere.iterdir()) == []
    assert_links_stay_inside(out / "index.html")


# --- Markdown cells ----------------------------------------------------------------------------


def _cells(line: str) -> int:
    """The number of cells of a Markdown table row (pipes not escaped by a backslash)."""
    return len(re.findall(r"(?<!\\)\|", line)) - 1


def test_markdown_cells_escape_pipes_newlines_and_control_characters(tmp_path):
    evil = "a|b" + FORGED + "|c"
    results = [_result(s, domain=evil, method="robust") for s in range(2)]
    listing = tmp_path / "learn.json"
    listing.write_text(json.dumps(results))
    out = tmp_path / "report"
    summary = write_report([listing], out)
    for name in ("ile_table.md", "evd_table.md", "agreement_table.md", "theta_table.md"):
        text = (out / name).read_text()
        lines = text.rstrip("\n").split("\n")
        assert all(c.isprintable() for c in "".join(lines)), name
        width = _cells(lines[0])
        assert all(_cells(line) == width for line in lines), (name, lines)
        assert "a\\|b\\n" in text, name
    md = to_markdown(summary["tables"]["ile"])
    assert len(md.rstrip("\n").split("\n")) == 3 and "\x1b" not in md


# --- one-line messages ---------------------------------------------------------------------------


def test_one_line_escapes_controls_and_cuts_long_values():
    from robust_irl_cli.errors import one_line

    line = one_line(f"x.yaml: domain.label{FORGED}: got {'a' * 5000!s}")
    assert "\n" not in line and "\x1b" not in line and "\u202e" not in line
    assert "\\n" in line and "\\x1b" in line and "\\u202e" in line and len(line) < 500
    assert line.startswith("x.yaml: domain.label\\n\\x1b[2Krirl")
    assert line.endswith(": got " + "a" * 296 + "… (4704 more characters)")  # 300 in all


def _rirl(*args, cwd=None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    return subprocess.run([*RIRL, *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env)


def test_an_error_naming_a_forged_path_stays_one_line(tmp_path):
    res = _rirl("report", "nothing" + FORGED, "--out", tmp_path / "out")
    assert res.returncode == 2
    lines = res.stderr.strip().split("\n")
    assert len(lines) == 1 and "\x1b" not in res.stderr and "\\x1b[2K" in lines[0]


def test_an_error_naming_a_huge_value_is_cut(tmp_path):
    res = _rirl("report", "n" * 20000, "--out", tmp_path / "out")
    assert res.returncode == 2
    assert len(res.stderr.strip().split("\n")) == 1 and len(res.stderr) < 1000


def test_report_s_skipped_lines_escape_a_forged_file_name(tmp_path):
    d = tmp_path / "res"
    d.mkdir()
    (d / "r.json").write_text(json.dumps(_result(0)))
    (d / f"x{FORGED}.json").write_text("{\"hello\": 1}")
    res = _rirl("report", d, "--out", tmp_path / "out")
    assert res.returncode == 0, res.stderr
    assert "\x1b" not in res.stderr and "\u202e" not in res.stderr
    assert not [line for line in res.stderr.split("\n") if line.startswith("rirl: error")]
    assert [line for line in res.stderr.split("\n") if line.startswith("report: skipped")
            and "\\x1b[2Krirl: error" in line]


def test_sweep_s_failed_lines_escape_a_forged_error(capsys):
    from robust_irl_cli.cli.sweep import _print

    record = {"points": 1, "computed": 0, "cache_hits": 0, "failed": 1, "seconds": 1.0,
              "cluster": "c" + FORGED, "summary": None,
              "records": [{"name": "p" + FORGED, "status": "failed", "stage": "learn",
                           "error": "E" + FORGED}]}
    _print(record, False, False)
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\u202e" not in err
    assert not [line for line in err.split("\n") if line.startswith("rirl: error")]
    assert len([line for line in err.split("\n") if line.startswith("sweep: failed")]) == 1


@pytest.mark.slow  # runs a sweep
def test_a_real_sweep_page_links_only_inside_report(tmp_path):
    grid = tmp_path / "g.yaml"
    grid.write_text(f"""
name: g
configs: [{CONFIGS / "corridor.yaml"}]
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
seeds: 2
methods: [mlt]
""")
    out = tmp_path / "sweep"
    res = _rirl("sweep", grid, "--out", out, "--cache-dir", tmp_path / "cache", "-q")
    assert res.returncode == 0, res.stderr
    links = [u for u in assert_links_stay_inside(out / "report" / "index.html")
             if u.endswith(".json")]
    assert len(links) == 2 and all(u.startswith("results/") for u in links)
