"""Killed and concurrent runs: helpers shared by tests/reliability/test_kill_concurrent.py (a few
trials) and benchmarks/kill_runs.py (>= 20 kills of each command).

A trial starts a real ``rirl`` process (``python -m robust_irl_cli`` of this interpreter; the
sweep gets it as ``RIRL``, see pipelines/common.sh) in its own session, sends SIGKILL to its
whole process group at a given moment, then checks the cache (:func:`check_cache`): every
directory at an entry's place has its manifest and matching checksums (temporaries are
dot-named and never looked up), and the next, uninterrupted run gives byte-identical artifacts
to a run that was never interrupted (timings aside). A trial whose process ended before its
kill tested nothing: :func:`killed_trial` retries with a shorter delay until the kill lands
mid-run, and fails if it never does.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SWEEP = ROOT / "pipelines" / "noise_sweep.sh"
CONFIG = ROOT / "configs" / "corridor.yaml"
SETS = ["--set", "ingest.window=20", "--set", "learn.bootstrap=0"]  # intervals: not tested here
RIRL = [sys.executable, "-m", "robust_irl_cli"]  # never the `rirl` on PATH
ENV = {**os.environ, "RIRL": shlex.join(RIRL)}  # what pipelines/common.sh runs


def rirl(*args) -> list[str]:
    return [*RIRL, *[str(a) for a in args]]


def ingest_cmd(log: Path, cache: Path, *extra) -> list[str]:
    return rirl("ingest", log, "--config", CONFIG, *SETS, "--cache-dir", cache, "-q", *extra)


def learn_cmd(log: Path, cache: Path, *extra) -> list[str]:
    return rirl("learn", log, "--config", CONFIG, *SETS, "--cache-dir", cache,
                "--method", "robust", "--method", "mlt", "-q", "--json", *extra)


def sweep_cmd(out: Path, cache: Path | None = None, jobs: int = 1) -> list[str]:
    cmd = ["bash", str(SWEEP), "--fast", "--jobs", str(jobs), "--out", str(out)]
    return cmd + (["--cache-dir", str(cache)] if cache else [])


def make_log(d: Path, epochs: int = 40, seed: int = 3) -> Path:
    log = d / "c.mcap"
    if not log.exists():
        cmd = rirl("simulate", CONFIG, "--epochs", epochs, "--seed", seed, "--out", log, "-q")
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT, env=ENV)
    return log


def run(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=ENV)
    assert res.returncode == 0, (cmd, res.returncode, res.stderr[-2000:])
    return res


def kill_at(cmd: list[str], delay: float) -> tuple[int | None, str]:
    """Start ``cmd``, SIGKILL its process group after ``delay`` s.
    Returns (the returncode if it ended before the kill, else None; its stderr)."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT, env=ENV, start_new_session=True)
    try:
        p.wait(delay)
        return p.returncode, p.stderr.read()
    except subprocess.TimeoutExpired:
        pass
    os.killpg(p.pid, signal.SIGKILL)
    _, err = p.communicate()
    return None, err


def check_cache(cache: Path) -> dict:
    """Every entry (a non-dot directory under a stage) has a manifest whose checksums hold.
    Returns counts: entries, temporaries left by kills (never read), bad entries."""
    from robust_irl_cli.stages.cache import MANIFEST, Cache

    c = Cache(cache, warn=lambda m: None)
    out = {"entries": 0, "temporaries": 0, "bad": []}
    if not cache.is_dir():
        return out
    for stage in cache.iterdir():
        if not stage.is_dir():
            continue
        for d in stage.iterdir():
            if d.name.startswith("."):
                out["temporaries"] += 1
                continue
            if not (d / MANIFEST).is_file():
                # a directory without manifest at an entry's place is not an entry (lookup says
                # None); it may only be a leftover of a replaced entry, never half of one
                out["bad"].append(f"{d}: no manifest")
                continue
            out["entries"] += 1
            bad = c.verify(d)
            if bad:
                out["bad"].append(f"{d}: {bad}")
    return out


def digest_dir(d: Path, names: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for n in names:
        b = (d / n).read_bytes()
        if n == "result.json":
            r = json.loads(b)
            r.pop("seconds", None)  # timings aside
            if isinstance(r.get("details"), dict):
                r["details"].pop("phase_seconds", None)
            b = json.dumps(r, sort_keys=True).encode()
        out[n] = hashlib.sha256(b).hexdigest()
    return out


def ingest_digest(stdout: str) -> dict:
    entry = Path(stdout.strip().splitlines()[-1])
    return digest_dir(entry, ("epochs.csv", "samples.npz"))


def learn_digest(stdout: str) -> dict:
    out = {}
    for r in json.loads(stdout):
        out[r["method"]] = digest_dir(Path(r["entry"]), ("result.json", "policy.npz"))
    return out


def sweep_digest(out: Path) -> dict:
    return {n: hashlib.sha256((out / "report" / n).read_bytes()).hexdigest()
            for n in ("ile_table.csv", "evd_table.csv", "agreement_table.csv")}


def _state(kind: str, work: Path, cache: Path, fresh: bool) -> dict:
    return check_cache(work / "sweep" / "cache" if kind == "sweep" and fresh else cache)


def _rerun(kind: str, work: Path, log: Path, cache: Path, fresh: bool):
    if kind == "ingest":
        return ingest_digest(run(ingest_cmd(log, cache)).stdout)
    if kind == "learn":
        return learn_digest(run(learn_cmd(log, cache)).stdout)
    run(sweep_cmd(work / "sweep", cache=None if fresh else cache))
    return sweep_digest(work / "sweep")


def trial(kind: str, work: Path, log: Path, delay: float, reference, shared: Path,
          fresh: bool) -> dict:
    """One kill: of ``kind`` (ingest / learn / sweep) after ``delay`` s, in a fresh cache or the
    shared one (then with --force, so an existing entry is being replaced when killed)."""
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "cache" if fresh else shared
    force = () if fresh else ("--force",)
    if kind == "ingest":
        cmd = ingest_cmd(log, cache, *force)
    elif kind == "learn":
        cmd = learn_cmd(log, cache, *force)
    else:
        cmd = sweep_cmd(work / "sweep", cache=None if fresh else shared)
    code, err = kill_at(cmd, delay)
    # a process that ended by itself must have succeeded; it still tested nothing (see
    # killed_trial), but a failure before the kill is a failure
    assert code in (None, 0), (cmd, code, err[-2000:])
    state = _state(kind, work, cache, fresh)
    again = _rerun(kind, work, log, cache, fresh)
    state_after = _state(kind, work, cache, fresh)
    return {"kind": kind, "delay": round(delay, 2), "finished_before_kill": code is not None,
            "bad": state["bad"] + state_after["bad"], "temporaries": state["temporaries"],
            "same": again == reference}


def killed_trial(kind: str, work: Path, log: Path, delay: float, reference, shared: Path,
                 fresh: bool, tries: int = 6, shrink: float = 0.6, floor: float = 0.05) -> dict:
    """:func:`trial` until its kill lands while the process still runs: after a trial whose
    process ended first, another (in a new directory) with the delay times ``shrink`` (not
    below ``floor``). AssertionError after ``tries`` trials without a kill mid-run. Returns the
    trial that was killed mid-run, with ``attempts`` (its trials) and ``missed`` (their rows)."""
    missed = []
    for i in range(tries):
        r = trial(kind, work / f"try{i}", log, delay, reference, shared, fresh)
        if not r["finished_before_kill"]:
            return {**r, "attempts": i + 1, "missed": missed}
        missed.append(r)
        delay = max(floor, delay * shrink)
    raise AssertionError(f"{kind}: no kill landed mid-run in {tries} trials: {missed}")


def concurrent(cmds: list[list[str]], timeout: float = 900) -> list[subprocess.CompletedProcess]:
    """Start all at once, wait for all."""
    ps = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                           env=ENV) for c in cmds]
    t = time.time() + timeout
    out = []
    for p, c in zip(ps, cmds):
        so, se = p.communicate(timeout=max(1, t - time.time()))
        out.append(subprocess.CompletedProcess(c, p.returncode, so, se))
    return out
