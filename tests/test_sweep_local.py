"""``rirl sweep`` on its local cluster: it listens on 127.0.0.1 only; a failing point is
retried, then listed with its error while the others finish and are reported; the same
tables with one worker or two; and the options' errors are one line with exit code 2."""

from __future__ import annotations

import json
import os
import subprocess

import psutil
import pytest
from paths import CONFIGS, RIRL
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.errors import UserError
from robust_irl_cli.sweep import engine
from robust_irl_cli.sweep.grid import Grid, Point, parse_part
from robust_irl_cli.sweep.plan import make_plan

runner = CliRunner()
CORRIDOR = CONFIGS / "corridor.yaml"
GRID = f"""
name: small
configs:
  - {CORRIDOR}
  - {{config: {CORRIDOR}, name: short, set: {{ingest.window: 100}}}}   # 60 epochs: no window
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
axes:
  sound.noise_std: [0.001, 0.5]
seeds: 2
methods: [robust, mlt]
"""


def _listening(processes) -> list[tuple[str, int]]:
    out = []
    for proc in processes:
        try:
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        out += [c.laddr[:2] for c in conns if c.status == psutil.CONN_LISTEN]
    return out


def test_the_local_cluster_listens_on_127_0_0_1_only():
    """Every socket the cluster listens on (the scheduler and its HTTP endpoints, each
    worker and its nanny) is bound to 127.0.0.1, none to 0.0.0.0 or another interface."""
    me = psutil.Process()
    before = set(_listening([me]))
    with engine.local_cluster(2) as cluster:
        sockets = set(_listening([me, *me.children(recursive=True)])) - before
        assert len(sockets) >= 1 + 2 * 2, sockets  # the scheduler, 2 workers, 2 nannies
        assert {ip for ip, _ in sockets} == {"127.0.0.1"}, sockets
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        workers = cluster.scheduler_info["workers"]
        assert len(workers) == 2 and all(w.startswith("tls://127.0.0.1:") for w in workers)
        assert {info["nthreads"] for info in workers.values()} == {1}


def _run(grid, out, *args):
    return subprocess.run([*RIRL, "sweep", str(grid), "--out", str(out), "--cache-dir",
                           str(out / "cache"), "--json", "-q", *args], capture_output=True,
                          text=True, timeout=300,
                          env={k: v for k, v in os.environ.items() if not k.startswith("DASK_")})


@pytest.fixture(scope="module")
def failing(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("failing")
    grid = tmp / "small.yaml"
    grid.write_text(GRID)
    return grid, tmp / "two", _run(grid, tmp / "two", "--jobs", "2", "--retries", "1")


@pytest.mark.slow  # runs sweeps
def test_a_failing_point_is_listed_with_its_error_and_the_others_are_reported(failing):
    grid, out, res = failing
    assert res.returncode == 1, res.stderr  # some points failed: said by the exit code
    record = json.loads(res.stdout)
    assert record["points"] == 8 and record["done"] == 4 and record["failed"] == 4
    failed = [r for r in record["records"] if r["status"] == "failed"]
    assert {r["block"] for r in failed} == {"short"}
    for r in failed:
        assert r["stage"] == "learn" and r["worker"].startswith("tls://127.0.0.1:")
        assert "no complete window of 100 epochs" in r["error"]
        assert f"sweep: failed {r['name']} (learn): UserError" in res.stderr  # even with -q
    assert "Traceback" not in res.stderr
    table = (out / "report" / "ile_table.csv").read_text()
    assert table.count("drone-corridor") == 4  # 2 noises x (robust, mlt), from 4 points
    assert sorted(p.name for p in (out / "results").iterdir()) == sorted(
        f"{r['name']}.json" for r in record["records"] if r["status"] == "done")
    assert json.loads((out / "sweep.json").read_text())["failed"] == 4


@pytest.mark.slow  # runs sweeps
def test_one_worker_gives_the_tables_of_two(failing, tmp_path):
    grid, out, _ = failing
    res = _run(grid, tmp_path / "one", "--jobs", "1", "--retries", "0")
    assert res.returncode == 1
    for name in ("ile_table.csv", "evd_table.csv", "agreement_table.csv", "theta_table.csv"):
        assert (tmp_path / "one" / "report" / name).read_bytes() == \
            (out / "report" / name).read_bytes(), name


# ----------------------------------------------------------------- retries (Dask's retries=)

CALLS: dict[str, int] = {}


def _prep(task):
    return {"worker": engine_worker(), "simulated": False, "ingest_hit": True, "notes": [],
            "seconds": 0.0}


def engine_worker() -> str:
    from robust_irl_cli.sweep.points import worker_address

    return worker_address()


def _flaky(task, prep):
    """Fails the first time for every point, and always for points whose name says so."""
    from robust_irl_cli.sweep.points import TaskError

    CALLS[task.point.name] = CALLS.get(task.point.name, 0) + 1
    if CALLS[task.point.name] == 1 or "never" in task.point.name:
        raise TaskError(engine_worker(), "learn", f"RuntimeError: attempt {CALLS[task.point.name]}")
    return {"records": [], "worker": engine_worker(), "seconds": 0.0, "warnings": [],
            "notes": [], "prep": prep}


def test_a_failing_task_is_retried_then_reported(tmp_path):
    from distributed import Client, LocalCluster

    text = f"configs: [{CORRIDOR}]\nseeds: [0]\nmethods: [mlt]\naxes:\n  label:\n" \
        "    - {sound.noise_std: 0.1, label: flaky}\n    - {sound.noise_std: 0.2, label: never}\n"
    import yaml

    part = parse_part(yaml.safe_load(text), "g.yaml", str(tmp_path))
    points: list[Point] = Grid("g", (part,)).points()
    plan = make_plan(points, {}, tmp_path / "logs", tmp_path / "cache", "x")
    CALLS.clear()
    ends = {}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        engine.run_tasks(client, plan, 2, lambda t, v, f: ends.setdefault(t.point.name, (v, f)),
                         prep_fn=_prep, point_fn=_flaky)
    flaky, never = (n for n in ends if "flaky" in n), (n for n in ends if "never" in n)
    flaky, never = next(flaky), next(never)
    assert CALLS[flaky] == 2 and ends[flaky][0] is not None  # failed once, then done
    assert CALLS[never] == 3 and ends[never][0] is None  # 1 + 2 retries, then reported
    assert ends[never][1]["error"] == "RuntimeError: attempt 3"
    assert ends[never][1]["stage"] == "learn" and ends[never][1]["worker"].startswith("inproc")


# ------------------------------------------------------------------- options: one line, exit 2

def _one_line(args):
    res = runner.invoke(app, ["sweep", *args])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert "Traceback" not in res.output
    return lines[0]


@pytest.fixture
def tiny_grid(tmp_path):
    grid = tmp_path / "g.yaml"
    grid.write_text(f"configs: [{CORRIDOR}]\nseeds: 1\nmethods: [mlt]\n")
    return grid


def test_tls_options_go_together_and_need_files(tiny_grid, tmp_path):
    assert "go together" in _one_line([str(tiny_grid), "--tls-cert", str(tiny_grid)])
    missing = [str(tiny_grid), "--scheduler", "tls://127.0.0.1:1", "--tls-ca-file",
               str(tmp_path / "ca.pem"), "--tls-cert", str(tiny_grid), "--tls-key",
               str(tiny_grid)]
    assert "--tls-ca-file" in _one_line(missing) and "no such file" in _one_line(missing)
    both = [str(tiny_grid), "--tls-ca-file", str(tiny_grid), "--tls-cert", str(tiny_grid),
            "--tls-key", str(tiny_grid)]
    assert "TLS is for a remote scheduler" in _one_line(both)
    assert "must start with tls://" in _one_line(both + ["--scheduler", "tcp://127.0.0.1:1"])


def test_tls_paths_build_a_security_that_requires_encryption(tiny_grid):
    tls = engine.Tls(str(tiny_grid), str(tiny_grid), str(tiny_grid))
    sec = tls.security()
    assert sec.require_encryption and sec.tls_ca_file == str(tiny_grid)
    assert sec.tls_client_cert == str(tiny_grid) and sec.tls_client_key == str(tiny_grid)
    with pytest.raises(UserError, match="go together"):
        engine.Tls.from_options(None, tiny_grid, tiny_grid)


def test_an_unreachable_scheduler_or_a_missing_scheduler_file_is_one_line(tiny_grid, tmp_path):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):  # nothing listens on 9
        line = _one_line([str(tiny_grid), "--scheduler", "tcp://127.0.0.1:9", "-q"])
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in line
    line = _one_line([str(tiny_grid), "--scheduler-file", str(tmp_path / "none.json")])
    assert "none.json: no such file" in line


def test_the_scheduler_defaults_to_dask_scheduler_address(monkeypatch):
    import dask

    assert engine.default_scheduler() == "local" or dask.config.get("scheduler-address")
    with dask.config.set({"scheduler-address": "tcp://10.0.0.5:8786"}):
        assert engine.default_scheduler() == "tcp://10.0.0.5:8786"
