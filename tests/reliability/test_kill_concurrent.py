"""A few killed and concurrent runs (benchmarks/kill_runs.py does >= 20 kills of each command,
the sweep included; tests/test_pipelines.py kills a sweep once)."""

from __future__ import annotations

import random

import killrun
import pytest


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill")
    log = killrun.make_log(d)
    ref_ingest = killrun.ingest_digest(killrun.run(killrun.ingest_cmd(log, d / "ref")).stdout)
    ref_learn = killrun.learn_digest(killrun.run(killrun.learn_cmd(log, d / "ref")).stdout)
    return d, log, {"ingest": ref_ingest, "learn": ref_learn}


@pytest.mark.parametrize("kind,delays", [("ingest", (0.7, 1.1)), ("learn", (2.0,))])
def test_killed_runs_leave_no_partial_entry_and_the_next_run_matches(setup, tmp_path, kind, delays):
    d, log, refs = setup
    shared = tmp_path / "shared"
    for i, delay in enumerate(delays):
        rng = random.Random(i)
        rng.uniform = lambda a, b, x=delay: x  # a fixed moment, in a fresh cache then under --force
        r = killrun.trial(kind, tmp_path / f"t{i}", log, rng, delay, refs[kind], shared, fresh=i % 2 == 0)
        assert not r["bad"], r
        assert r["same"], r


@pytest.mark.parametrize("kind", ["ingest", "learn"])
def test_four_processes_computing_the_same_entry(setup, tmp_path, kind):
    d, log, refs = setup
    make, dig = ((killrun.ingest_cmd, killrun.ingest_digest) if kind == "ingest"
                 else (killrun.learn_cmd, killrun.learn_digest))
    res = killrun.concurrent([make(log, tmp_path / "cache") for _ in range(4)])
    assert [r.returncode for r in res] == [0] * 4, [r.stderr[-500:] for r in res]
    assert all(dig(r.stdout) == refs[kind] for r in res)
    state = killrun.check_cache(tmp_path / "cache")
    assert not state["bad"] and state["temporaries"] == 0
    assert state["entries"] == (1 if kind == "ingest" else 3)  # ingest + robust + mlt
