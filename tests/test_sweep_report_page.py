"""The report's ``index.html``, rendered by a real browser (Debian's headless ``chromium``):
every figure loads, the page is not blank, it still works when the sweep's folder is
copied elsewhere, its links to the points' results resolve, and it names the grid and the
command that made it. Skipped only where chromium is not installed (``.ci/run`` installs
it)."""

from __future__ import annotations

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from paths import CONFIGS, RIRL

pytestmark = pytest.mark.slow  # runs a sweep (and a browser)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="needs a headless chromium (Debian: apt-get install -y chromium; "
    ".ci/run installs it)")
GRID = f"""
name: page
configs: [{CONFIGS / "corridor.yaml"}]
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
axes: {{sound.noise_std: [0.001, 0.5]}}
seeds: 2
methods: [robust, mlt]
"""
# injected into a copy of the page beside it: on load, how many images decoded, of how many
PROBE = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; });
  document.body.setAttribute("data-images", ok.length + "/" + imgs.length);
});
</script>"""


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.hrefs, self.srcs = [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "href" in attrs:
            self.hrefs.append(attrs["href"])
        if "src" in attrs:
            self.srcs.append(attrs["src"])


def links(page: Path) -> _Links:
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser


def _chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                           f"--user-data-dir={tmp / 'profile'}", *args], capture_output=True,
                          text=True, timeout=120)


def images_loaded(page: Path, tmp: Path) -> tuple[int, int]:
    """(images decoded, images) of ``page`` in chromium, read from the probe's marker."""
    probe = page.with_name("probe-" + page.name)  # beside it: relative paths resolve alike
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"),
                     encoding="utf-8")
    try:
        res = _chromium(tmp, "--virtual-time-budget=10000", "--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    found = re.search(r'data-images="(\d+)/(\d+)"', res.stdout)
    assert found, f"the probe did not run: {res.stderr[-2000:]}"
    return int(found.group(1)), int(found.group(2))


def screenshot_is_not_blank(page: Path, tmp: Path) -> None:
    from PIL import Image, ImageStat

    shot = tmp / "shot.png"
    _chromium(tmp, f"--screenshot={shot}", "--window-size=1200,900", page.as_uri())
    img = Image.open(shot).convert("L")
    assert img.size == (1200, 900)
    assert ImageStat.Stat(img).stddev[0] > 10  # text, tables and figures, not one colour
    dark = sum(img.histogram()[:128]) / (img.size[0] * img.size[1])
    assert dark > 0.005  # some text at least


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("page")
    grid = tmp / "page.yaml"
    grid.write_text(GRID)
    out = tmp / "sweep"
    res = subprocess.run([*RIRL, "sweep", str(grid), "--out", str(out), "--cache-dir",
                          str(tmp / "cache"), "--jobs", "2", "-q"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def test_the_page_shows_the_grid_the_command_tables_and_links_each_points_results(sweep):
    page = sweep / "report" / "index.html"
    text = page.read_text(encoding="utf-8")
    assert "rirl sweep " in text and "--jobs 2" in text  # the command that made it
    assert "name: page" in text and "sound.noise_std: [0.001, 0.5]" in text  # the grid
    assert "ILE (mean and 95% interval over seeds)" in text and "drone-corridor" in text
    found = links(page)
    results = [h for h in found.hrefs if h.endswith(".json")]
    assert len(results) == 4  # one per point
    assert all((page.parent / h).resolve().is_file() for h in results)
    assert all(s.startswith("data:image/") for s in found.srcs)  # figures embedded
    assert not [u for u in found.hrefs + found.srcs if re.match(r"(https?:)?//", u)]


@needs_chromium
def test_every_figure_loads_and_the_page_is_not_blank_even_in_a_copy(sweep, tmp_path):
    page = sweep / "report" / "index.html"
    figures = len(list((sweep / "report").glob("*.png")))
    assert figures >= 5
    assert images_loaded(page, tmp_path) == (figures, figures)
    screenshot_is_not_blank(page, tmp_path)
    copy = tmp_path / "elsewhere"
    shutil.copytree(sweep, copy, ignore=shutil.ignore_patterns("cache", "logs"))
    moved = copy / "report" / "index.html"
    assert images_loaded(moved, tmp_path) == (figures, figures)
    assert all((moved.parent / h).resolve().is_file()
               for h in links(moved).hrefs if h.endswith(".json"))


@needs_chromium
def test_the_probe_sees_an_image_that_does_not_load(tmp_path):
    """The check above can fail: a missing file and a corrupt data URI count as not loaded."""
    page = tmp_path / "index.html"
    page.write_text("<!DOCTYPE html><html><body><p>x</p><img src=\"missing.png\">"
                    "<img src=\"data:image/png;base64,AAAA\"></body></html>")
    assert images_loaded(page, tmp_path) == (0, 2)


def test_rirl_report_writes_the_page_too_the_same_bytes_each_time(sweep, tmp_path):
    for out in (tmp_path / "a" / "report", tmp_path / "b" / "report"):
        res = subprocess.run([*RIRL, "report", str(sweep / "results"), "--out", str(out), "-q"],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
    a, b = (tmp_path / "a" / "report" / "index.html"), (tmp_path / "b" / "report" / "index.html")
    assert a.read_bytes() == b.read_bytes()
    found = links(a)
    entries = [h for h in found.hrefs if h.endswith("result.json")]
    assert len(entries) == 8  # each result's cache entry: 4 points x (robust, mlt)
    assert all((a.parent / h).resolve().is_file() for h in entries)
