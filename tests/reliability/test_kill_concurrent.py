"""A few killed and concurrent runs (benchmarks/kill_runs.py does >= 20 kills of each command,
the sweep included; tests/test_pipelines.py kills a sweep once)."""

from __future__ import annotations

import time

import killrun
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """The log, each command's uninterrupted artifacts, and how long it took (in a fresh cache:
    ingest from the log; learn with ingest's entry cached)."""
    d = tmp_path_factory.mktemp("kill")
    log = killrun.make_log(d)
    t = time.perf_counter()
    ref_ingest = killrun.ingest_digest(killrun.run(killrun.ingest_cmd(log, d / "ref")).stdout)
    t_ingest = time.perf_counter() - t
    t = time.perf_counter()
    ref_learn = killrun.learn_digest(killrun.run(killrun.learn_cmd(log, d / "ref")).stdout)
    t_learn = time.perf_counter() - t
    refs = {"ingest": ref_ingest, "learn": ref_learn}
    return d, log, refs, {"ingest": t_ingest, "learn": t_learn}


# kills at these fractions of the uninterrupted run's time, in a fresh cache then in a shared
# one under --force; a kill that came after the process ended is retried earlier (killed_trial)
@pytest.mark.parametrize("kind,fractions", [("ingest", (0.6, 0.9)), ("learn", (0.7,))])
def test_killed_runs_leave_no_partial_entry_and_the_next_run_matches(setup, tmp_path, kind,
                                                                     fractions):
    d, log, refs, spans = setup
    shared = tmp_path / "shared"
    for i, fraction in enumerate(fractions):
        r = killrun.killed_trial(kind, tmp_path / f"t{i}", log, fraction * spans[kind], refs[kind],
                                 shared, fresh=i % 2 == 0)
        assert not r["finished_before_kill"], r
        assert not r["bad"], r
        assert r["same"], r
        for missed in r["missed"]:  # trials whose process ended first must hold too
            assert not missed["bad"] and missed["same"], missed


def test_a_kill_that_never_lands_mid_run_fails(setup, tmp_path, monkeypatch):
    d, log, refs, _ = setup
    monkeypatch.setattr(killrun, "kill_at", lambda cmd, delay: (0, ""))  # always ended first
    with pytest.raises(AssertionError, match="no kill landed mid-run in 2 trials"):
        killrun.killed_trial("ingest", tmp_path, log, 1.0, refs["ingest"], tmp_path / "s",
                             fresh=True, tries=2)


@pytest.mark.parametrize("kind", ["ingest", "learn"])
def test_four_processes_computing_the_same_entry(setup, tmp_path, kind):
    d, log, refs, _ = setup
    make, dig = ((killrun.ingest_cmd, killrun.ingest_digest) if kind == "ingest"
                 else (killrun.learn_cmd, killrun.learn_digest))
    res = killrun.concurrent([make(log, tmp_path / "cache") for _ in range(4)])
    assert [r.returncode for r in res] == [0] * 4, [r.stderr[-500:] for r in res]
    assert all(dig(r.stdout) == refs[kind] for r in res)
    state = killrun.check_cache(tmp_path / "cache")
    assert not state["bad"] and state["temporaries"] == 0
    assert state["entries"] == (1 if kind == "ingest" else 3)  # ingest + robust + mlt
