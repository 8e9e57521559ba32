import json

from paths import PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app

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
    again = runner.invoke(app, args + ["--json"])
    out = json.loads(again.stdout)
    assert [r["method"] for r in out["results"]] == ["robust", "mlt"]
    assert "cache hit" in again.stderr


def test_run_without_logs_or_with_a_missing_log_is_one_line(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain:\n  kind: corridor\n")
    res = runner.invoke(app, ["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    assert res.exit_code == 2 and "run.logs" in res.stderr
    cfg.write_text("domain:\n  kind: corridor\nrun:\n  logs: [missing.mcap]\n")
    res = runner.invoke(app, ["run", str(cfg), "--cache-dir", str(tmp_path / "c")])
    assert res.exit_code == 2 and "missing.mcap" in res.stderr and "Traceback" not in res.output
