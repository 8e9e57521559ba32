"""``rirl cache ls | show | clear`` (issue 15, item 6)."""

import json
import os
import time

import pytest
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.cache import MANIFEST, Cache
from robust_irl_cli.stages.cache_index import entries, parse_age

runner = CliRunner()
DAY = 86400


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _put(cache, stage, key, files, config=None, inputs=()):
    def build(tmp):
        for name, text in files.items():
            (tmp / name).write_text(text)

    return cache.put(stage, key, build, version="1", config=config or {}, seed=None,
                     inputs=list(inputs))


def _age(entry, days, drop_created=False):
    """Make an entry ``days`` old; ``drop_created``: as an entry written before manifests
    recorded their creation time."""
    m = json.loads((entry / MANIFEST).read_text())
    if drop_created:
        m.pop("created", None)
    else:
        m["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(time.time() - days * DAY))
    (entry / MANIFEST).write_text(json.dumps(m))
    t = time.time() - days * DAY
    os.utime(entry / MANIFEST, (t, t))


@pytest.fixture
def cache(tmp_path):
    c = Cache(tmp_path / "cache")
    ing = _put(c, "ingest", "a" * 64, {"meta.json": json.dumps({"sources": [{"path": "x.mcap"}]}),
                                       "epochs.csv": "epoch\n0\n"}, config={"ingest": {"w": 1}})
    _put(c, "learn", "ab" + "0" * 62, {"result.json": json.dumps(
        {"method": "robust", "input": str(ing)})}, config={"method": "robust"},
        inputs=["a" * 64])
    old = _put(c, "learn", "b" * 64, {"result.json": json.dumps({"method": "mlt",
                                                                  "input": "y.mcap"})},
               config={"method": "mlt"}, inputs=["a" * 64])
    _age(old, 10, drop_created=True)
    att = _put(c, "attack", "c" * 64, {"run.json": json.dumps({"method": "random", "run": 3,
                                                                "seed": 7})})
    _age(att, 2)
    return c


def test_ls_lists_every_stage_with_inputs_sizes_and_ages(cache):
    res = _invoke("cache", "ls", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].split() == ["stage", "key", "age", "size", "inputs"]
    rows = {ln.split()[1]: ln for ln in lines[1:]}
    assert set(rows) == {"a" * 12, "ab" + "0" * 10, "b" * 12, "c" * 12}
    assert rows["a" * 12].startswith("ingest") and rows["a" * 12].endswith("x.mcap")
    assert rows["ab" + "0" * 10].endswith("robust on ingest aaaaaaaaaaaa")
    assert rows["b" * 12].endswith("mlt on y.mcap")
    assert " 10d00h " in rows["b" * 12]  # no "created": the age is the manifest's mtime's
    assert rows["c" * 12].endswith("random, run 3 of seed 7") and " 2d00h " in rows["c" * 12]


def test_ls_json_and_stage_filter(cache):
    res = _invoke("cache", "ls", "--stage", "learn", "--json", "--cache-dir", cache.root)
    doc = json.loads(res.stdout)
    assert [e["stage"] for e in doc["entries"]] == ["learn", "learn"]
    newest, oldest = doc["entries"]
    assert newest["inputs"]["method"] == "robust" and newest["settings"] == {"method": "robust"}
    assert oldest["age_seconds"] > 9 * DAY and oldest["size"] > 0


def test_show_by_key_prefix_and_errors(cache):
    res = _invoke("cache", "show", "cccc", "--cache-dir", cache.root, "--json")
    info = json.loads(res.stdout)
    assert info["stage"] == "attack" and info["damaged_files"] == []
    assert set(info["files"]) == {"run.json", MANIFEST}
    res = _invoke("cache", "show", "cccc", "--cache-dir", cache.root)
    assert "intact    yes" in res.stdout and "random, run 3 of seed 7" in res.stdout
    res = _invoke("cache", "show", "aa", "--cache-dir", cache.root)
    assert res.exit_code == 2 and "at least 4 hex digits" in res.stderr
    res = _invoke("cache", "show", "dddd", "--cache-dir", cache.root)
    assert res.exit_code == 2 and "no such entry" in res.stderr
    (cache.root / "learn" / ("a" * 64)).mkdir()
    (cache.root / "learn" / ("a" * 64) / MANIFEST).write_text("{}")
    res = _invoke("cache", "show", "aaaa", "--cache-dir", cache.root)
    assert res.exit_code == 2 and "2 entries start with it" in res.stderr


def test_clear_by_age_stage_and_dry_run(cache):
    res = _invoke("cache", "clear", "--older-than", "7d", "--dry-run", "--cache-dir", cache.root)
    assert res.exit_code == 0 and "would remove learn/bbbbbbbbbbbb" in res.stdout
    assert (cache.root / "learn" / ("b" * 64)).is_dir()  # a dry run removes nothing
    res = _invoke("cache", "clear", "--older-than", "1d", "--cache-dir", cache.root)
    assert res.exit_code == 0
    assert not (cache.root / "learn" / ("b" * 64)).exists()
    assert not (cache.root / "attack" / ("c" * 64)).exists()
    assert len(entries(cache)[0]) == 2
    res = _invoke("cache", "clear", "--stage", "ingest", "--cache-dir", cache.root, "--json")
    assert json.loads(res.stdout)["removed"] == [str(cache.root / "ingest" / ("a" * 64))]
    assert [e["stage"] for e in entries(cache)[0]] == ["learn"]


def test_clear_removes_dead_leftovers_but_not_a_live_process_s(cache):
    from robust_irl_cli.stages.cache import _HOST

    dead = cache.root / "learn" / f".{'d' * 12}.{_HOST}.999999999.x"
    live = cache.root / "learn" / f".{'e' * 12}.{_HOST}.{os.getpid()}.x"
    for d in (dead, live):
        d.mkdir()
    res = _invoke("cache", "ls", "--cache-dir", cache.root)
    assert "2 leftovers" in res.stderr
    _invoke("cache", "clear", "--stage", "learn", "--cache-dir", cache.root)
    assert not dead.exists() and live.exists()


def test_bad_options_are_one_line_and_exit_2(cache):
    for args in (["ls", "--stage", "plot"], ["clear", "--older-than", "soon"]):
        res = _invoke("cache", *args, "--cache-dir", cache.root)
        assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1, res.output


def test_parse_age():
    assert parse_age("7d") == 7 * DAY and parse_age("90") == 90 and parse_age("1.5h") == 5400
    assert parse_age("2w") == 14 * DAY


def test_an_empty_or_missing_cache_lists_nothing(tmp_path):
    res = _invoke("cache", "ls", "--cache-dir", tmp_path / "none")
    assert res.exit_code == 0 and res.stdout == "" and "no entries" in res.stderr


def test_new_manifests_record_when_they_were_made(tmp_path):
    entry = _put(Cache(tmp_path), "learn", "f" * 64, {"result.json": "{}"})
    created = json.loads((entry / MANIFEST).read_text())["created"]
    assert created.endswith("Z") and abs(time.mktime(time.strptime(
        created, "%Y-%m-%dT%H:%M:%SZ")) - time.mktime(time.gmtime())) < 60
