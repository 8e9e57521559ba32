"""The package's layering, its import graph and the cache keys derived from it."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robust_irl_cli.stages.source as source
from robust_irl_cli.irl.options import FitOptions
from robust_irl_cli.settings import LearnConfig

ROOT = Path(__file__).resolve().parent.parent
PKG = "robust_irl_cli"
MATH = ("core", "inference", "irl", "domains", "sensors")
IO_LIBRARIES = ("yaml", "pandas", "matplotlib", "mcap", "mcap_ros2", "typer")


def _pop_component(stack: list, on: set, v) -> list:
    """Pop the strongly connected component rooted at ``v`` off the Tarjan stack."""
    comp = []
    while True:
        w = stack.pop()
        on.discard(w)
        comp.append(w)
        if w == v:
            return comp


def _cycles(graph: dict) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = _pop_component(stack, on, v)
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_cycle():
    assert _cycles(source.import_graph()) == []


def test_the_graph_counts_imports_in_functions_and_skips_type_checking():
    # stages.attack imports the simulator inside a function
    assert f"{PKG}.logs.simulate" in source.imports_of(f"{PKG}.stages.attack")
    # domains.patrol names DomainConfig only under TYPE_CHECKING
    assert not any(m.startswith(f"{PKG}.settings")
                   for m in source.imports_of(f"{PKG}.domains.patrol"))
    # importing a submodule runs its package's __init__
    assert f"{PKG}.domains" in source.dependencies(f"{PKG}.domains.penetration")


@pytest.mark.parametrize("layer", MATH)
def test_the_math_imports_no_settings_stages_or_io(layer):
    above = (".settings", ".stages", ".logs", ".cli", ".plots")
    for module in sorted(m for m in source.package_modules() if m.startswith(f"{PKG}.{layer}")):
        bad = [d for d in source.dependencies(module)
               if d.startswith(tuple(PKG + a for a in above))]
        assert not bad, f"{module} reaches {bad}"


def test_importing_the_math_loads_no_io_library():
    modules = sorted(m for m in source.package_modules()
                     if m.count(".") and m.split(".")[1] in MATH)
    code = (f"import sys\nfor m in {modules!r}: __import__(m)\n"
            f"print([m for m in {IO_LIBRARIES!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_settings_import_only_the_schema_and_errors():
    allowed = {PKG, f"{PKG}.errors"}
    for module in sorted(m for m in source.package_modules() if m.startswith(f"{PKG}.settings")):
        outside = {d for d in source.imports_of(module)
                   if not d.startswith(f"{PKG}.settings")} - allowed
        if module != f"{PKG}.settings.reference":  # the docs generator reads the settings only
            assert not outside, f"{module} imports {outside}"
        text = source.module_path(module).read_text()
        # YAML is read in one place: the loader and its alias-bounded reader (safe_yaml)
        if module not in (f"{PKG}.settings.loader", f"{PKG}.settings.safe_yaml"):
            assert "import yaml" not in text, f"{module} imports yaml"


def test_api_and_cli_share_the_fit_defaults():
    cli = LearnConfig()
    shared = [f.name for f in dataclasses.fields(FitOptions) if hasattr(cli, f.name)]
    assert {"optimizer", "estep", "mstep", "l2", "max_iter", "tol",
            "gibbs_max_sweeps"} <= set(shared)
    for name in shared:
        assert getattr(FitOptions(), name) == getattr(cli, name), name


def test_the_api_and_rirl_learn_run_the_same_fit(tmp_path):
    from robust_irl_cli import robust_irl
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.settings import load_config
    from robust_irl_cli.stages.cache import Cache
    from robust_irl_cli.stages.ingest import load_ingest
    from robust_irl_cli.stages.learn import learn, learning_data

    cfg = load_config(ROOT / "configs/corridor.yaml", ["learn.bootstrap=0"])  # the fit only
    [(result, entry, _)] = learn(ROOT / "data/corridor.mcap", cfg, ["robust"], Cache(tmp_path))
    ingest = Cache(tmp_path).entry_dir("ingest", Cache(tmp_path).manifest(entry)["inputs"][0])
    domain = build_domain(cfg.domain)
    data = learning_data(domain, load_ingest(ingest), cfg, cfg.learn.observation)
    api = robust_irl(domain.mdp, data.log_emissions)
    assert [result["theta"][n] for n in domain.mdp.feature_names] == api.theta.tolist()


# --------------------------------------------------------------------------- derived cache keys

@pytest.fixture
def package_copy(tmp_path, monkeypatch):
    """A copy of the package whose source the code-version functions read."""
    copy = tmp_path / PKG
    shutil.copytree(ROOT / PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(source, "ROOT", copy)
    _clear()
    yield copy
    _clear()


def _clear():
    for f in (source.package_modules, source.imports_of, source.code_version):
        f.cache_clear()


def _version_after_touching(copy: Path, module: str, stage: str) -> str:
    """The stage's version with a comment appended to ``module``. A comment changes no
    import, so the import graph's caches stay as they are (parsing every module again per
    touch made this test take minutes); only the versions' cache is cleared."""
    path = source.module_path(module)
    original = path.read_bytes()
    path.write_bytes(original + b"\n# touched\n")
    source.code_version.cache_clear()
    try:
        return source.code_version(stage)
    finally:
        path.write_bytes(original)
        source.code_version.cache_clear()


@pytest.mark.parametrize("stage", ["ingest", "learn", "attack"])
def test_a_change_to_any_module_a_stage_imports_changes_its_version(package_copy, stage):
    stage = f"{PKG}.stages.{stage}"
    base = source.code_version(stage)
    deps = source.dependencies(stage)
    assert f"{PKG}.domains" in deps and f"{PKG}.domains.patrol" in deps  # the reported misses
    for module in deps:
        assert _version_after_touching(package_copy, module, stage) != base, module
    others = sorted(set(source.package_modules()) - set(deps))
    assert others, "some module must lie outside the stage"
    for module in others[:5]:
        assert _version_after_touching(package_copy, module, stage) == base, module


def test_learn_after_editing_build_domain_is_recomputed(tmp_path):
    """The reported repro: learn, append a comment to the module defining build_domain,
    learn again: not a cache hit."""
    copy = tmp_path / "src"
    shutil.copytree(ROOT / PKG, copy / PKG, ignore=shutil.ignore_patterns("__pycache__"))
    env = {"PYTHONPATH": str(copy), "RIRL_CACHE_DIR": str(tmp_path / "cache"), "COLUMNS": "200",
           "PATH": "/usr/bin:/bin"}
    cmd = [sys.executable, "-m", PKG, "learn", str(ROOT / "data/patrol.mcap"), "--config",
           str(ROOT / "configs/patrol.yaml"), "-m", "mlt", "--set", "learn.bootstrap=0", "--json",
           "-q"]

    def run():
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    first, again = run(), run()
    assert again[0]["cache_hit"] is True and first[0]["cache_hit"] is False
    init = copy / PKG / "domains" / "__init__.py"
    assert "def build_domain" in init.read_text()
    init.write_text(init.read_text() + "\n# a comment\n")
    after = run()
    assert after[0]["cache_hit"] is False
    assert np.allclose(list(after[0]["theta"].values()), list(first[0]["theta"].values()))


def test_the_method_names_agree():
    from robust_irl_cli.irl.methods import METHODS as FIT_METHODS
    from robust_irl_cli.settings import METHODS as CONFIG_METHODS

    assert FIT_METHODS == CONFIG_METHODS


def test_the_repository_names_no_path_outside_it():
    """A stranger's clone has nothing beside it: no file refers to the team's folder."""
    import re

    outside = re.compile(r"\.\./shared|\.parent / \"shared\"|/shared/testdata")
    offenders = []
    for path in ROOT.rglob("*"):
        if (path.suffix not in {".py", ".sh", ".md", ".toml", ".yaml", ".cfg"}
                or any(p.startswith(".") or p in {"runs", "build"} for p in
                       path.relative_to(ROOT).parts)
                or path == Path(__file__)):
            continue
        if outside.search(path.read_text(errors="replace")):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
