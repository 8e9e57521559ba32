"""``rirl sweep`` against a TLS scheduler (``dask scheduler --protocol tls`` and one ``dask
worker`` with certificates made here by openssl): the --tls-* options and Dask's own
configuration (``distributed.comm.tls.*``) both reach it; without certificates it is one
line and exit 2."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from paths import CONFIGS, RIRL
from test_sweep_cluster import _free_port

pytestmark = [pytest.mark.slow,  # starts a cluster and runs sweeps
              pytest.mark.skipif(shutil.which("openssl") is None,
                                 reason="needs openssl to make the test certificates")]
GRID = f"""
name: tls
configs: [{CONFIGS / "corridor.yaml"}]
set: {{learn.bootstrap: 0, simulate.epochs: 60, ingest.window: 20, learn.observation: sound}}
seeds: 1
methods: [mlt]
"""


def _certificates(tmp: Path) -> dict[str, Path]:
    """A CA, and one certificate for 127.0.0.1 that it signed (scheduler, worker, client)."""
    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=tmp)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
        "-days", "2", "-subj", "/CN=rirl-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "node.key", "-out", "node.csr",
        "-subj", "/CN=127.0.0.1")
    (tmp / "san.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    run("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-out", "node.pem", "-days", "2", "-extfile", "san.cnf")
    return {"ca": tmp / "ca.pem", "cert": tmp / "node.pem", "key": tmp / "node.key"}


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tls")
    certs = _certificates(tmp)
    port = _free_port()
    address = f"tls://127.0.0.1:{port}"
    tls = ["--tls-ca-file", str(certs["ca"]), "--tls-cert", str(certs["cert"]), "--tls-key",
           str(certs["key"])]
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env=_env(), start_new_session=True) for cmd in (
        dask + ["scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
                "--no-dashboard", "--scheduler-file", str(tmp / "s.json"), *tls],
        dask + ["worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                "--memory-limit", "0", "--local-directory", str(tmp / "w"), *tls])]
    deadline = time.time() + 60
    while not (tmp / "s.json").is_file() and time.time() < deadline:
        time.sleep(0.1)
    yield address, certs, tmp
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)


def _sweep(address, out: Path, grid: Path, *args, env=None):
    return subprocess.run([*RIRL, "sweep", str(grid), "--scheduler", address, "--jobs", "1",
                           "--out", str(out), "--cache-dir", str(out / "cache"), "--json", "-q",
                           *args], capture_output=True, text=True, timeout=300,
                          env=env or _env())


def test_a_sweep_reaches_a_tls_scheduler_with_options_or_dasks_configuration(tls_cluster):
    address, certs, tmp = tls_cluster
    grid = tmp / "tls.yaml"
    grid.write_text(GRID)
    res = _sweep(address, tmp / "a", grid, "--tls-ca-file", str(certs["ca"]), "--tls-cert",
                 str(certs["cert"]), "--tls-key", str(certs["key"]))
    assert res.returncode == 0, res.stderr
    record = json.loads(res.stdout)
    assert record["done"] == 1 and record["records"][0]["worker"].startswith("tls://127.0.0.1:")
    env = {**_env(), "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(certs["ca"]),
           "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(certs["cert"]),
           "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": str(certs["key"]),
           "DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION": "True"}
    res = _sweep(address, tmp / "b", grid, env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["records"][0]["worker"].startswith("tls://")
    plain = _sweep(address, tmp / "c", grid)  # no certificate at all
    assert plain.returncode == 2
    [line] = plain.stderr.strip().splitlines()
    assert line.startswith(f"rirl: error: cannot reach the Dask scheduler at {address}")
