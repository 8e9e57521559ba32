"""The Dask side of a sweep: which cluster, and its tasks with their retries.

- ``connect``: a ``LocalCluster`` of ``jobs`` worker processes (one thread each) listening
  on 127.0.0.1 only (the scheduler's HTTP endpoints too: health, metrics; the bokeh
  dashboard is off and rirl does not install bokeh), the workers' dashboards off. Its
  scheduler and workers speak TLS with credentials made for the run
  (``Security.temporary()``, held in memory), so that only this process's client and
  workers connect: another local user cannot submit code to run as you. The workers'
  scratch is a private (0700) folder under the run's own folder. Or an
  existing scheduler by address (``tcp://`` or
  ``tls://``), or by a scheduler file (dask-jobqueue, ``dask scheduler
  --scheduler-file``). TLS: ``Tls`` paths build ``distributed.Security``; without them the
  client takes Dask's own configuration (``distributed.comm.tls.*``).
- ``run_tasks``: one prep task per log, one task per point depending on it, each retried
  ``retries`` times when it raises. A worker that dies (killed, lost) has its tasks run
  again elsewhere by the scheduler; a task that still fails is reported, never ends the
  sweep. Results come back as they finish.
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from .plan import Plan, PointTask

LOCAL = "local"
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"


@dataclass(frozen=True)
class Tls:
    """Certificate paths for a TLS scheduler: the CA that signed the cluster's certificates,
    and this client's certificate and key (PEM). All three, or none; each must exist."""

    ca_file: str
    cert: str
    key: str

    def __post_init__(self):
        for flag, path in (("--tls-ca-file", self.ca_file), ("--tls-cert", self.cert),
                           ("--tls-key", self.key)):
            if not Path(path).is_file():
                raise UserError(f"{flag} {path}: no such file")

    @classmethod
    def from_options(cls, ca_file, cert, key) -> Tls | None:
        given = [p for p in (ca_file, cert, key) if p is not None]
        if not given:
            return None
        if len(given) < 3:
            raise UserError("--tls-ca-file, --tls-cert and --tls-key go together (give all "
                            "three, or set distributed.comm.tls in Dask's configuration)")
        return cls(str(ca_file), str(cert), str(key))

    def security(self):
        """The ``distributed.Security`` of these paths (encryption required)."""
        from distributed import Security

        return Security(tls_ca_file=self.ca_file, tls_client_cert=self.cert,
                        tls_client_key=self.key, require_encryption=True)


def default_scheduler() -> str:
    """``$DASK_SCHEDULER_ADDRESS`` (or Dask's ``scheduler-address`` setting), else local."""
    import dask

    return dask.config.get("scheduler-address", None) or LOCAL


@contextmanager
def connect(scheduler: str, jobs: int | None, scheduler_file: str | None = None,
            tls: Tls | None = None, say: Callable[[str], None] = lambda m: None,
            scratch: str | Path | None = None) -> Iterator[tuple[object, str]]:
    """A ``distributed.Client`` and a description of its cluster (closed on exit); a local
    cluster's workers keep their scratch under ``scratch`` (the run's folder)."""
    if scheduler_file is None and scheduler == LOCAL:
        if tls is not None:
            raise UserError("--tls-*: TLS is for a remote scheduler; the local cluster "
                            "makes its own credentials, for this run only")
        with local_cluster(jobs or 1, scratch=scratch) as cluster:
            from distributed import Client

            with Client(cluster) as client:
                n = jobs or 1
                yield client, (f"a local cluster of {n} worker process{'es' if n > 1 else ''} "
                               f"({cluster.scheduler_address})")
        return
    client = _remote_client(scheduler, scheduler_file, tls)
    try:
        where = f"scheduler file {scheduler_file}" if scheduler_file else scheduler
        if jobs:
            say(f"waiting for {jobs} workers at {where}")
            client.wait_for_workers(jobs)
        workers = len(client.scheduler_info().get("workers", {}))
        yield client, f"{where} ({client.scheduler.address}, {workers} workers now)"
    finally:
        client.close()


@contextmanager
def local_cluster(jobs: int, scratch: str | Path | None = None):
    """A ``LocalCluster`` of ``jobs`` processes, one thread each, on 127.0.0.1 only, without
    dashboards and without a memory limit (a point's peak is the learn stage's, which the
    README measures; a per-worker share of RAM would kill large maps that fit).

    It speaks TLS only, with a certificate and key made for it (``Security.temporary()``:
    in memory, never written), which its scheduler requires of every peer: a client (or a
    worker) without them is refused, ``tcp://`` or ``tls://``. ``Client(cluster)`` takes
    them from the cluster. The workers' scratch (``local_directory``) is a private 0700
    folder made under ``scratch`` (the run's folder; else the system's temporary folder),
    removed on exit."""
    from distributed import LocalCluster

    security = _run_security()
    with _private_folder(scratch) as local_directory:
        try:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", scheduler_port=0, protocol="tls://",
                                   security=security, local_directory=local_directory,
                                   dashboard_address=None, worker_dashboard_address=None,
                                   memory_limit=0, silence_logs=logging.CRITICAL)
        except (OSError, RuntimeError) as exc:
            raise UserError(f"cannot start a local Dask cluster: {exc}") from None
        try:
            yield cluster
        finally:
            cluster.close()


def _run_security():
    """Credentials for one local cluster (``distributed.Security.temporary``)."""
    from distributed import Security

    try:
        return Security.temporary()
    except ImportError:
        raise UserError("the local Dask cluster needs the cryptography package for its TLS "
                        "credentials: pip install cryptography") from None


@contextmanager
def _private_folder(root: str | Path | None) -> Iterator[str]:
    """A new folder only its owner can enter (0700), under ``root``, removed on exit."""
    if root is not None:
        Path(root).mkdir(parents=True, exist_ok=True)
    folder = tempfile.mkdtemp(prefix=".dask-scratch-", dir=root)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _remote_client(scheduler: str, scheduler_file: str | None, tls: Tls | None):
    from distributed import Client

    security = tls.security() if tls is not None else None
    if tls is not None and scheduler_file is None and not scheduler.startswith("tls://"):
        raise UserError(f"--tls-*: the scheduler address must start with tls://, got "
                        f"{scheduler}")
    if scheduler_file is not None:
        scheduler = scheduler_file_address(scheduler_file)
    where = scheduler_file or scheduler
    try:
        return Client(scheduler, security=security)
    except (OSError, TimeoutError, ValueError, TypeError, AssertionError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"cannot reach the Dask scheduler at {where}: {text}") from None


def scheduler_file_address(path: str) -> str:
    """The scheduler address a Dask scheduler file holds (JSON, ``{"address":
    "tcp://host:port", ...}``, as ``dask scheduler --scheduler-file`` and dask-jobqueue write
    it); a ``UserError`` naming the file for one that is missing, empty, not JSON, or not a
    scheduler's."""
    flag = f"--scheduler-file {path}"
    if not Path(path).is_file():
        raise UserError(f"{flag}: no such file (does the scheduler run?)")
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{flag}: cannot read it ({exc})") from None
    if not text.strip():
        raise UserError(f"{flag}: the file is empty (is the scheduler still starting?)")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{flag}: not JSON ({exc}): not a Dask scheduler file") from None
    address = data.get("address") if isinstance(data, dict) else None
    if not isinstance(address, str) or "://" not in address:
        raise UserError(f"{flag}: no scheduler address in it (a Dask scheduler file holds "
                        "{\"address\": \"tcp://host:port\", ...})")
    return address


def run_tasks(client, plan: Plan, retries: int,
              on_done: Callable[[PointTask, dict | None, dict | None], None], *,
              prep_fn: Callable | None = None, point_fn: Callable | None = None) -> None:
    """Submit the plan and call ``on_done(task, value, failure)`` for each point as it ends
    (``value``: ``points.run_point``'s record; ``failure``: ``{stage, worker, error}``).
    ``prep_fn`` and ``point_fn`` replace ``points.run_prep`` and ``points.run_point``
    (tests)."""
    from distributed import as_completed

    from . import points

    prep_fn, point_fn = prep_fn or points.run_prep, point_fn or points.run_point
    preps = {p.key: client.submit(prep_fn, p, key=p.key, retries=retries, pure=False)
             for p in plan.preps}
    futures = {client.submit(point_fn, t, preps[t.prep], key=t.key, retries=retries,
                             pure=False): t for t in plan.tasks}
    try:
        for future in as_completed(list(futures)):
            task = futures.pop(future)
            if future.status == "finished":
                on_done(task, future.result(), None)
            else:
                on_done(task, None, failure(future, preps[task.prep]))
            future.release()
    finally:
        for future in list(futures) + list(preps.values()):
            future.release()


def failure(future, prep) -> dict:
    """What a failed point's record says: the stage that failed (its prep's simulate or
    ingest, or its learn), the worker where it last ran when known, the error's first line."""
    from .points import TaskError

    stage = "simulate/ingest" if prep.status == "error" else "learn"
    if future.status == "cancelled":
        return {"stage": stage, "worker": None, "error": "cancelled (the scheduler lost it)"}
    exc = future.exception()
    if isinstance(exc, TaskError):
        worker, stage, text = exc.args
    else:
        worker, text = None, f"{type(exc).__name__}: {exc}"
    return {"stage": stage, "worker": worker, "error": (text.splitlines() or [""])[0]}
