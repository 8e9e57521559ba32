"""docs/config.md, the config reference, is generated from the schema: it must be up to date
and name every key of Config."""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
import typing
from pathlib import Path

from robust_irl_cli.settings import Config, reference

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "config.md"
REGENERATE = "python -m robust_irl_cli.settings.reference"


def _section(tp):
    """The dataclass a field holds (``X`` or ``X | None``), else None."""
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) is dict:  # a mapping (of records too, frames.static) is one key
        return None
    found = [a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)]
    return found[0] if found else None


def _fields(cls=Config, prefix=""):
    """``(dotted key, annotation, field)`` of every leaf key, walked here independently of
    the generator."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        sub = _section(hints[f.name])
        if sub is None:
            yield key, hints[f.name], f
        else:
            yield from _fields(sub, key)


def _leaf_keys():
    return [key for key, _, _ in _fields()]


def test_the_committed_reference_is_up_to_date():
    assert DOC.is_file(), f"{DOC} is missing: run `{REGENERATE}`"
    assert DOC.read_text(encoding="utf-8") == reference.render(), (
        f"docs/config.md is out of date: run `{REGENERATE}`")


def test_every_leaf_key_of_config_appears():
    text = DOC.read_text(encoding="utf-8")
    keys = list(_leaf_keys())
    assert len(keys) > 50  # the walk found the sections, nested ones included
    missing = [k for k in keys if f"| `{k}` |" not in text]
    assert not missing, f"not in docs/config.md: {missing}"
    assert sorted(reference.leaf_keys()) == sorted(keys)


def test_each_row_shows_the_schema_s_choices_bounds_and_help():
    rows = {r.key: r for sec in reference.sections() for r in sec.rows}
    for key, tp, f in _fields():
        row = rows[key]
        assert row.help == f.metadata.get("help", ""), key
        inner = [a for a in typing.get_args(tp) if a is not type(None)] or [tp]
        if typing.get_origin(inner[0]) is typing.Literal:
            choices = ", ".join(f"`{c}`" for c in typing.get_args(inner[0]))
            assert row.allowed.startswith(f"one of {choices}"), key
        for name, op in (("min", ">="), ("min_exclusive", ">"), ("max", "<=")):
            if name in f.metadata:
                assert f"{op} " in row.allowed, (key, name)
        no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        assert (row.default == "(required)") == no_default, key


def test_a_few_rows_read_as_expected():
    rows = {r.key: r for sec in reference.sections() for r in sec.rows}
    assert rows["learn.estep"].allowed.startswith("one of `exact`, `gibbs`, `ffbs`")
    assert rows["learn.estep"].default == '`"exact"`'
    assert rows["domain.slip"].allowed == ">= 0; <= 1"
    assert rows["domain.kind"].default == "(required)"
    assert rows["ingest.epoch_seconds"].type == "number or null"
    assert rows["learn.methods"].type == "list of strings"
    assert "`viterbi`" in rows["learn.methods"].allowed
    assert rows["domain.corridor.listener"].type == "list of 2 numbers"
    assert rows["domain.patrol.map"].default == "(see below)"


def test_the_check_rules_name_real_keys():
    known = set(_leaf_keys()) | {sec.key for sec in reference.sections()}
    assert set(reference.CHECKS) <= known, set(reference.CHECKS) - known


def _run(*args):
    return subprocess.run([sys.executable, "-m", "robust_irl_cli.settings.reference", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)


def test_check_passes_on_the_committed_file():
    res = _run("--check", str(DOC))
    assert res.returncode == 0, res.stderr
    assert res.stdout == "" and res.stderr == ""


def test_check_fails_with_one_line_when_the_file_differs(tmp_path):
    stale = tmp_path / "config.md"
    stale.write_text(DOC.read_text(encoding="utf-8").replace("learn.estep", "learn.e_step"))
    res = _run("--check", str(stale))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "out of date" in lines[0] and REGENERATE in lines[0]
    assert stale.read_text(encoding="utf-8") != reference.render()  # --check wrote nothing
    res = _run("--check", str(tmp_path / "absent.md"))
    assert res.returncode == 1 and "is missing" in res.stderr


def test_writing_then_checking_round_trips(tmp_path):
    out = tmp_path / "docs" / "config.md"
    assert _run(str(out)).returncode == 0
    assert out.read_text(encoding="utf-8") == reference.render()
    assert _run("--check", str(out)).returncode == 0


def test_the_generator_imports_only_the_settings():
    tree = ast.parse(Path(reference.__file__).read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = {0: "", 1: "robust_irl_cli.settings"}.get(node.level, "robust_irl_cli")
            imported.add(".".join(p for p in (base, node.module) if p))
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
    ours = {m for m in imported if m.startswith("robust_irl_cli")}
    assert all(m.startswith("robust_irl_cli.settings") for m in ours), ours
    assert "yaml" not in imported



def test_the_bundled_configs_show_every_sensor_and_log_key():
    """They say so ("every key shows its default"), below their domain and learn sections."""
    import yaml

    hints = typing.get_type_hints(Config)
    for name in ("patrol.yaml", "patrol_noisy.yaml", "corridor.yaml"):
        data = yaml.safe_load((ROOT / "configs" / name).read_text())
        for section in ("sound", "range", "simulate", "topics", "ingest", "frames"):
            keys = {f.name for f in dataclasses.fields(hints[section])}
            assert not keys - set(data[section]), (name, section, keys - set(data[section]))
