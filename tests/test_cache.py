"""The content-addressed stage cache, and `rirl ingest`'s use of it."""

from __future__ import annotations

import json
import multiprocessing as mp
import shutil
from pathlib import Path

import pytest
from paths import CORRIDOR_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.cache import MANIFEST, Cache, default_root, sha256_file, stage_key


def test_key_depends_on_every_part():
    base = stage_key("ingest", 1, {"a": 1, "b": [1, 2]}, 0, ["x"])
    assert base == stage_key("ingest", "1", {"b": [1, 2], "a": 1}, 0, ["x"])  # key order irrelevant
    for other in (stage_key("learn", 1, {"a": 1, "b": [1, 2]}, 0, ["x"]),
                  stage_key("ingest", 2, {"a": 1, "b": [1, 2]}, 0, ["x"]),
                  stage_key("ingest", 1, {"a": 2, "b": [1, 2]}, 0, ["x"]),
                  stage_key("ingest", 1, {"a": 1, "b": [1, 2]}, 1, ["x"]),
                  stage_key("ingest", 1, {"a": 1, "b": [1, 2]}, 0, ["y"]),
                  stage_key("ingest", 1, {"a": 1, "b": [1, 2]}, 0, ["x", "x"])):
        assert other != base


def _build(text):
    def build(d: Path):
        (d / "out.txt").write_text(text)
    return build


def test_put_lookup_manifest_and_verify(tmp_path):
    c = Cache(tmp_path)
    key = stage_key("s", 1, {}, None, [])
    assert c.lookup("s", key) is None
    entry = c.put("s", key, _build("hello"), version=1, config={}, seed=None, inputs=[])
    assert c.lookup("s", key) == entry
    m = c.manifest(entry)
    assert m["key"] == key and m["files"]["out.txt"] == sha256_file(entry / "out.txt")
    assert "numpy" in m["packages"]
    assert c.verify(entry) == []
    (entry / "out.txt").write_text("tampered")
    assert c.verify(entry) == ["out.txt"]
    # no temporary directories are left behind
    assert [p.name for p in (tmp_path / "s").iterdir()] == [key]


def test_entry_without_manifest_does_not_exist(tmp_path):
    c = Cache(tmp_path)
    key = stage_key("s", 1, {}, None, [])
    half = c.entry_dir("s", key)
    half.mkdir(parents=True)
    (half / "out.txt").write_text("half written")
    assert c.lookup("s", key) is None
    entry = c.put("s", key, _build("complete"), version=1, config={}, seed=None, inputs=[])
    assert (entry / "out.txt").read_text() == "complete" and (entry / MANIFEST).is_file()


def test_failed_build_leaves_nothing(tmp_path):
    c = Cache(tmp_path)
    key = stage_key("s", 1, {}, None, [])

    def boom(d):
        (d / "partial").write_text("x")
        raise RuntimeError("stage failed")

    with pytest.raises(RuntimeError):
        c.put("s", key, boom, version=1, config={}, seed=None, inputs=[])
    assert c.lookup("s", key) is None and list((tmp_path / "s").iterdir()) == []


def test_force_replaces(tmp_path):
    c = Cache(tmp_path)
    key = stage_key("s", 1, {}, None, [])
    c.put("s", key, _build("one"), version=1, config={}, seed=None, inputs=[])
    e = c.put("s", key, _build("two"), version=1, config={}, seed=None, inputs=[], force=True)
    assert (e / "out.txt").read_text() == "two"


def _racer(root, text, q):
    import time

    c = Cache(root)
    key = stage_key("s", 1, {}, None, [])

    def build(d):
        time.sleep(0.2)
        (d / "out.txt").write_text(text)

    q.put(str(c.put("s", key, build, version=1, config={}, seed=None, inputs=[])))


def test_two_processes_computing_the_same_entry(tmp_path):
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    procs = [ctx.Process(target=_racer, args=(tmp_path, f"writer{i}", q)) for i in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(10)
    paths = {q.get(timeout=5) for _ in procs}
    assert len(paths) == 1
    entry = Path(paths.pop())
    c = Cache(tmp_path)
    assert c.verify(entry) == [] and (entry / "out.txt").read_text().startswith("writer")
    assert [p.name for p in (tmp_path / "s").iterdir()] == [entry.name]


def test_default_root(monkeypatch, tmp_path):
    monkeypatch.delenv("RIRL_CACHE_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    assert default_root() == tmp_path / ".rirl-cache"
    monkeypatch.setenv("RIRL_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert Cache().root == tmp_path / "elsewhere"


def test_cli_ingest_cache_hit_and_out(tmp_path):
    runner = CliRunner()
    env = {"COLUMNS": "200", "TERM": "dumb", "RIRL_CACHE_DIR": str(tmp_path / "envcache")}
    log = tmp_path / "l.mcap"
    res = runner.invoke(app, ["simulate", CORRIDOR_YAML, "--seed", "1", "--epochs", "20",
                              "--out", str(log)], env=env)
    assert res.exit_code == 0 and res.stdout.strip() == str(log)
    args = ["ingest", str(log), "--config", CORRIDOR_YAML, "--json"]
    first = runner.invoke(app, args, env=env)
    assert first.exit_code == 0, first.output
    d1 = json.loads(first.stdout)
    assert d1["cache_hit"] is False and "cache hit" not in first.stderr
    assert Path(d1["entry"]).parent.parent == tmp_path / "envcache"
    second = runner.invoke(app, args + ["--out", str(tmp_path / "out")], env=env)
    d2 = json.loads(second.stdout)
    assert d2["cache_hit"] is True and "cache hit" in second.stderr and d2["entry"] == d1["entry"]
    for name in ("epochs.csv", "samples.npz", "meta.json", "manifest.json"):
        assert (tmp_path / "out" / name).read_bytes() == (Path(d1["entry"]) / name).read_bytes()
    forced = runner.invoke(app, args + ["--force", "--cache-dir", str(tmp_path / "other")], env=env)
    d3 = json.loads(forced.stdout)
    assert d3["cache_hit"] is False and Path(d3["entry"]).parent.parent == tmp_path / "other"


# -- tampering: checksums in the manifest, checked on every read ---------------------------------


def test_lookup_rejects_edited_truncated_or_missing_files(tmp_path):
    warned = []
    c = Cache(tmp_path, warn=warned.append)
    key = stage_key("s", 1, {}, None, [])
    for damage in ("edit", "truncate", "remove", "manifest"):
        entry = c.put("s", key, _build("hello world"), version=1, config={}, seed=None, inputs=[])
        assert c.lookup("s", key) == entry and not warned
        if damage == "edit":
            (entry / "out.txt").write_text("hello World")  # same length, one byte changed
        elif damage == "truncate":
            (entry / "out.txt").write_bytes(b"hello")
        elif damage == "remove":
            (entry / "out.txt").unlink()
        else:
            (entry / MANIFEST).write_text((entry / MANIFEST).read_text()[:40])
        assert c.lookup("s", key) is None, damage
        assert len(warned) == 1 and "damaged" in warned[0] and str(entry) in warned[0]
        warned.clear()
        # the damaged entry is gone (not left to be trusted later), nothing else lingers
        assert list((tmp_path / "s").iterdir()) == []
        again = c.put("s", key, _build("hello world"), version=1, config={}, seed=None, inputs=[])
        assert c.verify(again) == [] and (again / "out.txt").read_text() == "hello world"
        shutil.rmtree(again)


def test_put_replaces_an_entry_damaged_after_lookup(tmp_path):
    warned = []
    c = Cache(tmp_path, warn=warned.append)
    key = stage_key("s", 1, {}, None, [])
    entry = c.put("s", key, _build("good"), version=1, config={}, seed=None, inputs=[])
    (entry / "out.txt").write_text("evil")
    again = c.put("s", key, _build("good"), version=1, config={}, seed=None, inputs=[])
    assert (again / "out.txt").read_text() == "good" and c.verify(again) == [] and warned


def test_a_tampered_ingest_entry_is_recomputed_with_a_warning(tmp_path):
    runner = CliRunner()
    env = {"COLUMNS": "200", "TERM": "dumb"}
    log = tmp_path / "l.mcap"
    assert runner.invoke(app, ["simulate", CORRIDOR_YAML, "--epochs", "12", "--out", str(log)],
                         env=env).exit_code == 0
    args = ["ingest", str(log), "--config", CORRIDOR_YAML, "--cache-dir", str(tmp_path / "c"),
            "--json"]
    first = json.loads(runner.invoke(app, args, env=env).stdout)
    entry = Path(first["entry"])
    original = {n: (entry / n).read_bytes() for n in ("epochs.csv", "samples.npz", "meta.json")}
    csv = original["epochs.csv"]
    (entry / "epochs.csv").write_bytes(csv[: len(csv) // 2])  # truncated
    res = runner.invoke(app, args, env=env)
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["cache_hit"] is False and "damaged" in res.stderr and "epochs.csv" in res.stderr
    assert {n: (entry / n).read_bytes() for n in original} == original  # recomputed, identical
    # an ingest directory given by path (not looked up) is refused rather than trusted
    samples = bytearray((entry / "samples.npz").read_bytes())
    samples[-100] ^= 0xFF
    (entry / "samples.npz").write_bytes(bytes(samples))
    from robust_irl_cli.errors import UserError
    from robust_irl_cli.stages.ingest import load_ingest

    with pytest.raises(UserError, match="samples.npz edited or truncated"):
        load_ingest(entry)


def test_a_tampered_learn_result_is_recomputed_through_the_cache(tmp_path):
    """learn_stage uses Cache.lookup: an edited result.json is not answered from the cache."""
    from robust_irl_cli.logs.simulate import write_log
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.learn import learn

    cfg = load_config(CORRIDOR_YAML, ["ingest.window=10", "learn.max_iter=3", "learn.bootstrap=0"])
    log = tmp_path / "c.mcap"
    write_log(cfg, 1, log, epochs=20)
    warned = []
    cache = Cache(tmp_path / "cache", warn=warned.append)
    [(r1, e1, hit1)] = learn(log, cfg, ["mlt"], cache)
    original = (e1 / "result.json").read_bytes()
    edited = json.loads(original)
    edited["ile"] = -1.0
    (e1 / "result.json").write_text(json.dumps(edited))
    [(r2, e2, hit2)] = learn(log, cfg, ["mlt"], cache)
    assert not hit1 and not hit2 and warned and "result.json" in warned[0]
    assert e2 == e1 and r2["ile"] == r1["ile"]
    def strip(raw: bytes) -> dict:  # timings live in seconds and details.phase_seconds
        d = {k: v for k, v in json.loads(raw).items() if k != "seconds"}
        d["details"].pop("phase_seconds", None)
        return d

    assert strip((e2 / "result.json").read_bytes()) == strip(original)
    [(_, _, hit3)] = learn(log, cfg, ["mlt"], cache)
    assert hit3 and len(warned) == 1


def test_temporaries_of_killed_processes_are_removed(tmp_path):
    import subprocess

    from robust_irl_cli.stages.cache import _HOST

    c = Cache(tmp_path)
    key = stage_key("s", 1, {}, None, [])
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / "s" / f".{key[:12]}.{_HOST}.{dead.pid}.abc"
    live = tmp_path / "s" / f".{key[:12]}.{_HOST}.1.abc"  # pid 1 runs: left alone
    for d in (stale, live):
        d.mkdir(parents=True)
        (d / "out.txt").write_text("partial")
    entry = c.put("s", key, _build("x"), version=1, config={}, seed=None, inputs=[])
    assert not stale.exists() and live.exists() and c.verify(entry) == []
