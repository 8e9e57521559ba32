"""``rirl sweep`` on a real cluster: a ``dask scheduler`` and two ``dask worker`` processes
on 127.0.0.1, started here. Its tables are the local cluster's, byte for byte; a rerun
computes nothing; and a worker killed in the middle of a learn leaves the sweep to finish
on the other with the same tables and no damaged cache entry."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from paths import CONFIGS, RIRL

pytestmark = pytest.mark.slow  # starts a cluster and runs sweeps
TABLES = ("ile_table.csv", "evd_table.csv", "agreement_table.csv", "theta_table.csv")
GRID = f"""
name: tiny
configs: [{CONFIGS / "corridor.yaml"}]
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
axes:
  sound.noise_std: [0.001, 0.5]
  learn.estep: [exact, gibbs]
seeds: 2
methods: [robust, mlt]
"""


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    return {**env, "RIRL_PROGRESS_INTERVAL": "0"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A scheduler and two workers (separate ``dask worker`` processes), each in its own
    process group so that one can be killed whole (nanny and worker)."""

    def __init__(self, tmp: Path):
        tmp.mkdir(parents=True, exist_ok=True)
        self.logs: list = []
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.file = tmp / "scheduler.json"
        dask = [sys.executable, "-m", "dask"]
        self.scheduler = self._start(dask + ["scheduler", "--host", "127.0.0.1", "--port",
                                             str(self.port), "--no-dashboard",
                                             "--scheduler-file", str(self.file)], tmp, "s")
        self.workers = [self._start(dask + ["worker", self.address, "--nthreads", "1",
                                            "--nworkers", "1", "--no-dashboard", "--host",
                                            "127.0.0.1", "--memory-limit", "0",
                                            "--local-directory", str(tmp / f"w{i}"),
                                            "--name", f"w{i}"], tmp, f"w{i}")
                        for i in range(2)]
        self.wait_for_workers(2)

    def _start(self, cmd, tmp: Path, name: str) -> subprocess.Popen:
        log = open(tmp / f"{name}.log", "w")  # closed by close()
        self.logs.append(log)
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(),
                                start_new_session=True)

    def wait_for_workers(self, n: int, timeout: float = 60) -> None:
        from distributed import Client

        deadline = time.time() + timeout
        while not self.file.is_file():
            assert time.time() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        with Client(self.address, timeout="20s") as client:
            client.wait_for_workers(n, timeout=max(1.0, deadline - time.time()))
            workers = client.scheduler_info()["workers"]
            self.worker_addresses = sorted(workers)
            self.by_name = {info["name"]: address for address, info in workers.items()}

    def kill(self, proc: subprocess.Popen) -> None:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def close(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in [*self.workers, self.scheduler]:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill(proc)
        for log in self.logs:
            log.close()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path / "cluster")
    yield c
    c.close()


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "tiny.yaml"
    path.write_text(GRID)
    return path


def _sweep(grid: Path, out: Path, *args: str, wait: bool = True):
    cmd = [*RIRL, "sweep", str(grid), "--out", str(out), "--cache-dir", str(out / "cache"),
           "--json", *args]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=_env())
    res = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def local_run(grid, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "sweep"
    return out, _sweep(grid, out, "--jobs", "2", "-q")


def _same_tables(a: Path, b: Path) -> None:
    for name in TABLES:
        assert (a / "report" / name).read_bytes() == (b / "report" / name).read_bytes(), name


def _damaged_entries(cache: Path) -> list[str]:
    from robust_irl_cli.stages.cache import Cache

    bad = []
    for stage in ("ingest", "learn"):
        for entry in sorted((cache / stage).iterdir()):
            if entry.name.startswith("."):
                continue  # a temporary of a killed process: not an entry, never read
            if not (entry / "manifest.json").is_file() or Cache(cache).verify(entry):
                bad.append(str(entry))
    return bad


def test_a_sweep_on_a_cluster_gives_the_local_tables_and_a_rerun_computes_nothing(
        cluster, grid, local_run, tmp_path):
    local_out, local = local_run
    out = tmp_path / "sweep"
    record = _sweep(grid, out, "--scheduler", cluster.address, "-q")
    assert record["points"] == record["done"] == record["computed"] == 8
    _same_tables(local_out, out)
    # every point names the worker that computed it: both of the cluster's, none local
    assert {r["worker"] for r in record["records"]} == set(cluster.worker_addresses)
    assert not set(record["workers"]) & set(local["workers"])
    again = _sweep(grid, out, "--scheduler-file", str(cluster.file), "-q")
    assert again["computed"] == 0 and again["cache_hits"] == 8
    assert all(r["learn_hits"] == [True, True] and r["ingest_hit"] and not r["simulated"]
               for r in again["records"])
    _same_tables(local_out, out)
    sweep = json.loads((out / "sweep.json").read_text())  # the sweep's records: its folder
    assert sweep["cluster"].startswith(f"scheduler file {cluster.file}")
    for entry in (out / "cache" / "learn").iterdir():  # not in the shared cache entries
        assert "worker" not in (entry / "result.json").read_text()


def _learning(cache: Path) -> tuple[int, str] | None:
    """(pid, key prefix) of a process writing a learn entry now: its temporary's name
    (``.<key12>.<host>.<pid>.*``, ``stages.cache``) holds both."""
    for tmp in (cache / "learn").glob(".*.*.*.*") if (cache / "learn").is_dir() else []:
        parts = tmp.name.split(".")
        if len(parts) > 4 and parts[3].isdigit():
            return int(parts[3]), parts[1]
    return None


def _owner(cluster: Cluster, pid: int) -> int | None:
    """Which of the cluster's workers (its index) runs process ``pid``."""
    for i, proc in enumerate(cluster.workers):
        try:
            tree = {proc.pid} | {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            continue
        if pid in tree:
            return i
    return None


def test_a_worker_killed_mid_learn_leaves_the_same_tables_and_an_intact_cache(
        cluster, grid, local_run, tmp_path):
    local_out, _ = local_run
    out = tmp_path / "sweep"
    proc = _sweep(grid, out, "--scheduler", cluster.address, wait=False)
    victim, deadline = None, time.time() + 120
    while victim is None and proc.poll() is None and time.time() < deadline:
        running = _learning(out / "cache")
        victim = _owner(cluster, running[0]) if running else None
        time.sleep(0.01)
    assert victim is not None, "no learn was caught running: the kill would test nothing"
    cluster.kill(cluster.workers[victim])  # nanny and worker, in the middle of a learn
    killed, survivor = cluster.by_name[f"w{victim}"], cluster.by_name[f"w{1 - victim}"]
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-3000:]
    record = json.loads(stdout)
    assert record["done"] == record["points"] == 8 and record["failed"] == 0
    _same_tables(local_out, out)
    assert _damaged_entries(out / "cache") == []
    # the learn the kill interrupted was computed again, whole, by the other worker
    [entry] = [e for e in (out / "cache" / "learn").iterdir() if e.name.startswith(running[1])]
    assert (entry / "manifest.json").is_file()
    workers = {r["worker"] for r in record["records"]}
    assert survivor in workers and workers <= {killed, survivor}
