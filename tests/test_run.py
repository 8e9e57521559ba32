import json

from paths import CONFIGS, PATROL_YAML, ROOT
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.words import ILE_MEANING

runner = CliRunner()


def test_run_on_the_bundled_patrol_log(tmp_path):
    args = ["run", PATROL_YAML, "--cache-dir", str(tmp_path / "c"), "--out", str(tmp_path / "r")]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].startswith("method")
    assert lines[1].startswith("robust") and lines[2].startswith("mlt")
    assert (tmp_path / "r" / "ile_table.csv").is_file()
    assert any(ln.startswith("plot: ") for ln in lines)
    assert ILE_MEANING in lines  # the log has ground truth: ILE is computed and explained
    again = runner.invoke(app, args + ["--json"])
    out = json.loads(again.stdout)
    assert [r["method"] for r in out["results"]] == ["robust", "mlt"]
    assert "cache hit" in again.stderr


def test_the_main_job_shows_the_contrast(tmp_path):
    """The README's main job: on the noisy bundled log robust-IRL learns the true patrol
    (ILE 0, as the oracle) where the most likely trajectory baseline does not; the table
    carries the intervals and says what ILE means; the README's figure is one it writes."""
    out = tmp_path / "r"
    res = runner.invoke(app, ["run", str(CONFIGS / "patrol_noisy.yaml"), "--cache-dir",
                              str(tmp_path / "c"), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    by = {r["method"]: r for r in json.loads(res.stdout)["results"]}
    assert by["robust"]["ile"] == by["oracle"]["ile"] == 0.0 < by["mlt"]["ile"]
    assert by["robust"]["intervals"]["resamples"] == 50
    figure = "theta_hallway-patrol.png"
    assert (out / figure).is_file() and (ROOT / "docs" / "main-job" / figure).is_file()
    assert f"docs/main-job/{figure}" in (ROOT / "README.md").read_text()


def test_run_without_logs_or_with_a_missing_log_is_one_line(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain:\n  kind: corridor\n")
    res = runner.invoke(app, ["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    assert res.exit_code == 2 and "run.logs" in res.stderr
    cfg.write_text("domain:\n  kind: corridor\nrun:\n  logs: [missing.mcap]\n")
    res = runner.invoke(app, ["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    assert res.exit_code == 2 and "missing.mcap" in res.stderr and "Traceback" not in res.output
