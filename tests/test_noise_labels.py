"""Tables and plots label a result with its log's own sound noise (issue 13 item 5): the
simulator's as the log records it, else the pooled estimate, marked; never the config's."""

import json
import math
import os
import subprocess

import pandas as pd
from paths import PATROL_YAML, RIRL

from robust_irl_cli.plots.labels import NoiseLabel, result_noise
from robust_irl_cli.stages.learn import log_noise
from robust_irl_cli.stages.report import to_markdown


def test_the_label_is_the_log_s_never_the_config_s():
    recorded = {"noise_std_log": 0.05, "noise_std_source": "log metadata",
                "noise_std_config": 0.02}
    assert result_noise(recorded) == NoiseLabel(0.05, False)
    estimated = {"noise_std_log": 0.04973, "noise_std_source": "estimated",
                 "noise_std_config": 0.02}
    assert result_noise(estimated) == NoiseLabel(0.05, True)
    assert result_noise(estimated).text() == "≈0.05 (estimated)"
    # results written before this release keep the label they had
    assert result_noise({"noise_std_config": 0.3}) == NoiseLabel(0.3, False)
    assert math.isnan(result_noise({"noise_std_log": None}).value)


def test_log_noise_needs_every_source_to_record_the_same():
    def src(noise):
        rirl = {} if noise is None else {"sound_noise_std": noise}
        return {"log_metadata": {"rirl": rirl}}

    assert log_noise({"sources": [src("0.05"), src("0.05")]}, 0.049) == {
        "noise_std_log": 0.05, "noise_std_source": "log metadata"}
    for sources in ([src("0.05"), src("0.1")], [src(None)], [src("0.05"), src(None)], []):
        assert log_noise({"sources": sources}, 0.049) == {
            "noise_std_log": 0.049, "noise_std_source": "estimated"}


def test_markdown_marks_an_estimated_noise():
    t = pd.DataFrame({"domain": ["d", "d"], "noise": [0.05, 0.02], "n_seeds": [2, 2],
                      "ile_mean": [0.1, 0.2]})
    md = to_markdown(t, [False, False], [True, False])
    assert "| d | ≈0.05 (estimated) | 2 | 0.1 |" in md
    assert "| d | 0.02 | 2 | 0.2 |" in md


def test_a_log_at_another_noise_than_the_config_is_labelled_with_its_own(tmp_path):
    env = {**os.environ, "RIRL_CACHE_DIR": str(tmp_path / "cache")}
    log = tmp_path / "n.mcap"
    subprocess.run([*RIRL, "simulate", "-c", PATROL_YAML, "-o", str(log), "--epochs", "80",
                    "--set", "sound.noise_std=0.05", "-q"], check=True, env=env)
    proc = subprocess.run([*RIRL, "learn", str(log), "-c", PATROL_YAML, "-m", "mlt", "--json",
                           "-q", "--set", "learn.bootstrap=0"],
                          capture_output=True, text=True, env=env, check=True)
    (r,) = json.loads(proc.stdout)
    assert r["noise_std_config"] == 0.02
    assert (r["noise_std_log"], r["noise_std_source"]) == (0.05, "log metadata")
    entry = tmp_path / "cache" / "learn"
    subprocess.run([*RIRL, "report", str(entry), "--out", str(tmp_path / "rep"), "-q"],
                   check=True, env=env)
    table = pd.read_csv(tmp_path / "rep" / "ile_table.csv")
    assert table["noise"].tolist() == [0.05]
    theta = pd.read_csv(tmp_path / "rep" / "theta_table.csv")
    assert set(theta["noise"]) == {0.05} and not theta["noise_estimated"].any()
