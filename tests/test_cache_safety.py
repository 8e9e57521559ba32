"""``rirl cache clear`` deletes only what the cache made; ``rirl cache ls`` follows no symlink
and its rows cannot be forged (issue 25, items 1 and 5)."""

import json

import pytest
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.stages.cache import _HOST, MANIFEST, TAG, TAG_SIGNATURE, Cache

runner = CliRunner()
KEY_A, KEY_B, KEY_C = "a" * 64, "b" * 64, "c" * 64


def _invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def _put(cache, stage, key, files):
    def build(tmp):
        for name, text in files.items():
            (tmp / name).write_text(text)

    return cache.put(stage, key, build, version="1", config={}, seed=None, inputs=[])


def _user_tree(root):
    """A project folder: what a mistyped --cache-dir could point at."""
    files = {"src/main.py": "print('hi')\n", "docs/readme.md": "# mine\n",
             "data/raw/a.csv": "1,2\n", "data/raw/deep/b.csv": "3,4\n"}
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return files


def _unchanged(root, files):
    return all((root / n).read_text() == t for n, t in files.items())


def _old_entry(root, stage, key):
    """An entry as an older release wrote it (no tag at the root)."""
    d = root / stage / key
    d.mkdir(parents=True)
    (d / MANIFEST).write_text(json.dumps({"stage": stage, "key": key, "files": {}}))
    return d


def test_a_new_cache_root_carries_the_cachedir_tag(tmp_path):
    cache = Cache(tmp_path / "new" / "cache")
    _put(cache, "learn", KEY_A, {"result.json": "{}"})
    tag = (cache.root / TAG).read_text()
    assert tag.startswith("Signature: 8a477f597d28d172789f06886806bc55")
    assert TAG_SIGNATURE == "Signature: 8a477f597d28d172789f06886806bc55"


@pytest.mark.parametrize("how", ["option", "env"])
def test_clear_refuses_a_folder_that_is_not_a_cache(tmp_path, how):
    files = _user_tree(tmp_path)
    if how == "option":
        res = _invoke("cache", "clear", "--cache-dir", tmp_path)
    else:
        res = _invoke("cache", "clear", env={"RIRL_CACHE_DIR": str(tmp_path)})
    assert res.exit_code == 2, res.output
    [line] = res.stderr.strip().splitlines()
    assert "not a rirl cache" in line and TAG in line
    assert _unchanged(tmp_path, files)


def test_clear_refuses_stage_named_folders_holding_user_files(tmp_path):
    """A folder that merely has a ``learn/`` or ``attack/`` is not adopted as an old cache."""
    (tmp_path / "learn").mkdir()
    (tmp_path / "learn" / "notes.txt").write_text("mine")
    (tmp_path / "attack" / "results").mkdir(parents=True)
    (tmp_path / "attack" / "results" / "r.csv").write_text("mine")
    res = _invoke("cache", "clear", "--cache-dir", tmp_path)
    assert res.exit_code == 2 and "not a rirl cache" in res.stderr
    assert (tmp_path / "learn" / "notes.txt").read_text() == "mine"
    assert (tmp_path / "attack" / "results" / "r.csv").read_text() == "mine"
    assert not (tmp_path / TAG).exists()


def test_an_old_cache_is_adopted_only_when_it_holds_nothing_but_cache_files(tmp_path):
    old = tmp_path / "old"
    _old_entry(old, "learn", KEY_A)
    _old_entry(old, "attack", KEY_B)
    (old / "learn" / f".{'d' * 12}.{_HOST}.999999999.abc_1234").mkdir()
    res = _invoke("cache", "clear", "--dry-run", "--cache-dir", old)
    assert res.exit_code == 0, res.output
    assert not (old / TAG).exists()  # a dry run writes nothing, the tag neither
    res = _invoke("cache", "clear", "--cache-dir", old)
    assert res.exit_code == 0, res.output
    assert (old / TAG).read_text().startswith(TAG_SIGNATURE)
    assert sorted(p.name for p in (old / "learn").iterdir()) == []
    # one stray file and it is refused, with the way to mark it
    stray = tmp_path / "stray"
    _old_entry(stray, "learn", KEY_A)
    (stray / "learn" / "mine.txt").write_text("mine")
    res = _invoke("cache", "clear", "--cache-dir", stray)
    assert res.exit_code == 2
    [line] = res.stderr.strip().splitlines()
    assert "mine.txt" in line and TAG_SIGNATURE in line
    assert (stray / "learn" / "mine.txt").exists() and (stray / "learn" / KEY_A).is_dir()


def test_clear_removes_entries_and_temporaries_only(tmp_path):
    cache = Cache(tmp_path / "cache")
    entry = _put(cache, "learn", KEY_A, {"result.json": "{}"})
    learn = cache.root / "learn"
    dead = learn / f".{'d' * 12}.{_HOST}.999999999.abc_1234"
    damaged = learn / ".damaged-dddddddddddd.x1y2z3_q"
    old = learn / ".old-dddddddddddd.k_9abcde"
    for d in (dead, damaged, old):
        d.mkdir()
        (d / "f").write_text("x")
    mine = {learn / "notes.txt": "mine", learn / "mydir" / "a.txt": "mine",
            learn / KEY_B / "data.csv": "no manifest: not an entry",
            cache.root / "README": "mine", cache.root / "other" / "b.txt": "mine"}
    for p, text in mine.items():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    res = _invoke("cache", "clear", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    assert not entry.exists() and not dead.exists() and not damaged.exists()
    assert not old.exists()
    assert all(p.read_text() == t for p, t in mine.items())
    for p in (learn / "notes.txt", learn / "mydir", learn / KEY_B, cache.root / "README",
              cache.root / "other"):
        assert f"not the cache's, left alone: {p}" in res.stderr
    assert (cache.root / TAG).is_file()  # the tag stays: it is still a cache


def test_clear_never_follows_a_symlinked_stage_folder(tmp_path):
    cache = Cache(tmp_path / "cache")
    _put(cache, "learn", KEY_A, {"result.json": "{}"})
    elsewhere = tmp_path / "elsewhere"
    files = _user_tree(elsewhere)
    _old_entry(elsewhere, "x", KEY_C)  # even an entry-looking folder behind the link
    (cache.root / "attack").symlink_to(elsewhere)
    res = _invoke("cache", "clear", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    assert _unchanged(elsewhere, files) and (elsewhere / "x" / KEY_C / MANIFEST).is_file()
    assert (cache.root / "attack").is_symlink()
    assert f"{cache.root / 'attack'}" in res.stderr and "symlink" in res.stderr
    assert not (cache.root / "learn" / KEY_A).exists()


def test_clear_never_deletes_through_a_symlinked_entry_or_temporary(tmp_path):
    cache = Cache(tmp_path / "cache")
    _put(cache, "learn", KEY_A, {"result.json": "{}"})
    target = _old_entry(tmp_path / "other", "learn", KEY_B)
    (target / "precious.txt").write_text("mine")
    (cache.root / "learn" / KEY_B).symlink_to(target)
    tmp_target = tmp_path / "tmp_target"
    tmp_target.mkdir()
    (tmp_target / "precious.txt").write_text("mine")
    link = cache.root / "learn" / f".{'d' * 12}.{_HOST}.999999999.abc_1234"
    link.symlink_to(tmp_target)
    res = _invoke("cache", "clear", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    assert (target / "precious.txt").read_text() == "mine" and (target / MANIFEST).is_file()
    assert (tmp_target / "precious.txt").read_text() == "mine"
    assert (cache.root / "learn" / KEY_B).is_symlink() and link.is_symlink()
    assert not (cache.root / "learn" / KEY_A).exists()


def test_clear_dry_run_lists_the_paths_that_would_go(tmp_path):
    cache = Cache(tmp_path / "cache")
    entry = _put(cache, "learn", KEY_A, {"result.json": "{}"})
    dead = cache.root / "learn" / f".{'d' * 12}.{_HOST}.999999999.abc_1234"
    dead.mkdir()
    (cache.root / "learn" / "notes.txt").write_text("mine")
    res = _invoke("cache", "clear", "--dry-run", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    assert f"would remove learn/{KEY_A[:12]}  {entry}" in res.stdout
    assert f"would remove {dead}" in res.stdout
    assert "notes.txt" not in res.stdout  # not the cache's: never listed as going
    assert entry.is_dir() and dead.is_dir()
    doc = json.loads(_invoke("cache", "clear", "-n", "--json", "--cache-dir", cache.root).stdout)
    assert doc["removed"] == [str(entry)] and doc["leftovers_removed"] == [str(dead)]
    assert doc["left_alone"] == [str(cache.root / "learn" / "notes.txt")]


def test_ls_does_not_follow_symlinks(tmp_path):
    cache = Cache(tmp_path / "cache")
    _put(cache, "learn", KEY_A, {"result.json": json.dumps({"method": "mlt", "input": "y"})})
    other = Cache(tmp_path / "other")
    _put(other, "attack", KEY_B, {"run.json": json.dumps({"method": "m", "run": 1, "seed": 2})})
    _put(other, "learn", KEY_C, {"result.json": json.dumps({"method": "m", "input": "z"})})
    (cache.root / "attack").symlink_to(other.root / "attack")
    (cache.root / "learn" / KEY_C).symlink_to(other.root / "learn" / KEY_C)
    secret = tmp_path / "secret.json"
    secret.write_text(json.dumps({"method": "SECRET", "input": "SECRET"}))
    d = cache.root / "learn" / ("e" * 64)
    d.mkdir()
    (d / MANIFEST).write_text(json.dumps({"stage": "learn", "key": "e" * 64, "files": {}}))
    (d / "result.json").symlink_to(secret)
    res = _invoke("cache", "ls", "--json", "--cache-dir", cache.root)
    keys = [e["key"] for e in json.loads(res.stdout)["entries"]]
    assert KEY_B not in keys and KEY_C not in keys and KEY_A in keys
    res = _invoke("cache", "ls", "--cache-dir", cache.root)
    assert "SECRET" not in res.stdout and "bbbbbbbbbbbb" not in res.stdout


def test_ls_rows_cannot_be_forged_by_a_name_with_a_newline(tmp_path):
    cache = Cache(tmp_path / "cache")
    forged = "x.mcap\nattack  cccccccccccc  1d00h      1.0 KiB  random, run 0 of seed 0"
    _put(cache, "ingest", KEY_A, {"meta.json": json.dumps(
        {"sources": [{"path": forged}, {"path": "\x1b[31mred.mcap"}]})})
    _put(cache, "learn", KEY_B, {"result.json": json.dumps(
        {"method": "robust\r\nlearn", "input": "in\tput"})})
    res = _invoke("cache", "ls", "--cache-dir", cache.root)
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert len(lines) == 3 and "cccccccccccc" not in [ln.split()[1] for ln in lines]
    assert "\x1b" not in res.stdout and "\r" not in res.stdout and "\t" not in res.stdout
    assert "x.mcap\\nattack" in res.stdout and "\\x1b[31mred.mcap" in res.stdout
    assert "robust\\r\\nlearn" in res.stdout


def test_a_root_holding_only_the_example_logs_is_tagged_on_first_use(tmp_path):
    """``stages.examples`` writes ``<root>/examples/`` before any entry: still the cache's."""
    root = tmp_path / "cache"
    (root / "examples").mkdir(parents=True)
    (root / "examples" / "patrol-1.0.mcap").write_bytes(b"\x89MCAP")
    _put(Cache(root), "learn", KEY_A, {"result.json": "{}"})
    assert (root / TAG).is_file()
    res = _invoke("cache", "clear", "--cache-dir", root)
    assert res.exit_code == 0 and "left alone" not in res.stderr
    assert (root / "examples" / "patrol-1.0.mcap").is_file()  # not an entry: kept
    assert not (root / "learn" / KEY_A).exists()


def test_a_root_with_user_files_is_not_tagged_by_use(tmp_path):
    files = _user_tree(tmp_path)
    _put(Cache(tmp_path), "learn", KEY_A, {"result.json": "{}"})
    assert not (tmp_path / TAG).exists()
    assert _invoke("cache", "clear", "--cache-dir", tmp_path).exit_code == 2
    assert _unchanged(tmp_path, files) and (tmp_path / "learn" / KEY_A).is_dir()
