"""The sweep's local cluster lets no one else in (issue 25, item 7): its scheduler and workers
speak TLS with credentials made for that run (``Security.temporary()``), so a client without
them is refused, whether it speaks plain ``tcp://``, ``tls://`` without a certificate, or
TLS with credentials of its own; the workers' scratch is a private (0700) folder under the
run's own folder, removed at the end, never a shared ``/tmp`` path."""

from __future__ import annotations

import socket
import ssl
import stat
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from robust_irl_cli.sweep import engine

pytestmark = pytest.mark.slow  # starts local clusters


def _port(address: str) -> int:
    return urlsplit(address).port


def _refused(address: str, security=None, tries: int = 3) -> bool:
    """Whether a Client at ``address`` (with ``security``) fails to connect. distributed's
    client asserts when its own IO-loop thread has not started within 10 s (seen on this
    2-core machine under load): that is no answer from the server, so it is tried again."""
    from distributed import Client

    for attempt in range(tries):
        try:
            client = Client(address, security=security, timeout="4s")
        except (OSError, TimeoutError, ValueError, TypeError):
            return True
        except AssertionError:  # the client's loop did not start: not the server's answer
            if attempt == tries - 1:
                raise
            continue
        client.close()
        return False
    return False


def _tls_without_certificate(port: int) -> bytes | Exception:
    """What a TLS connection with no client certificate (trusting any server) gets: the
    first bytes the server sends after the handshake, or the error that ends it."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5) as raw, \
                ctx.wrap_socket(raw) as tls:
            tls.sendall(b"\x00" * 16)
            return tls.recv(64)
    except (OSError, ssl.SSLError) as exc:
        return exc


def test_a_client_without_this_run_s_credentials_is_refused(tmp_path):
    from distributed import Client, Security

    with engine.local_cluster(1) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        with Client(cluster) as client:  # this process's client, with the run's credentials
            assert client.submit(sum, [1, 2], pure=False).result(timeout=60) == 3
            workers = list(client.scheduler_info()["workers"])
            assert workers and all(w.startswith("tls://127.0.0.1:") for w in workers)
        port = _port(address)
        assert _refused(f"tcp://127.0.0.1:{port}")  # plain TCP
        assert _refused(address)  # tls:// without credentials
        assert _refused(address, Security.temporary())  # another run's credentials
        answer = _tls_without_certificate(port)  # the server asks for a certificate
        assert isinstance(answer, OSError), answer  # ssl.SSLError: certificate required
        for worker in workers:  # the workers refuse too
            assert _refused(f"tcp://127.0.0.1:{_port(worker)}")
            assert isinstance(_tls_without_certificate(_port(worker)), OSError)


def test_the_workers_scratch_is_private_under_the_run_s_folder_and_removed(tmp_path):
    from distributed import Client

    run = tmp_path / "sweep"
    run.mkdir()
    with engine.local_cluster(2, scratch=run) as cluster, Client(cluster) as client:
        client.wait_for_workers(2, timeout=60)
        dirs = [Path(d) for d in client.run(lambda dask_worker: dask_worker.local_directory)
                .values()]
        assert len(dirs) == 2
        made = [p for p in run.iterdir() if p.is_dir()]
        assert len(made) == 1  # one private folder for the run's workers
        assert stat.S_IMODE(made[0].stat().st_mode) == 0o700
        assert all(d.resolve().is_relative_to(made[0].resolve()) for d in dirs)
    assert list(run.iterdir()) == []  # removed at the end


def test_a_sweep_s_local_cluster_keeps_its_scratch_under_its_output_folder(tmp_path,
                                                                           monkeypatch):
    """``connect`` (what ``rirl sweep`` runs) passes the sweep's folder down as scratch."""
    seen = []
    real = engine.local_cluster

    def spy(jobs, scratch=None):
        seen.append(scratch)
        return real(jobs, scratch=scratch)

    monkeypatch.setattr(engine, "local_cluster", spy)
    with engine.connect(engine.LOCAL, 1, scratch=tmp_path) as (client, where):
        local = client.run(lambda dask_worker: dask_worker.local_directory)
        assert "tls://127.0.0.1:" in where
    assert seen == [tmp_path]
    assert all(Path(d).resolve().is_relative_to(tmp_path.resolve()) for d in local.values())
