"""Which config keys each command reads, so that a ``--set`` it ignores is said, not silent.

A command reads a key when the key is part of what its result depends on: for the caching
stages that is the settings of their cache key (``config_part`` of ``stages.ingest``,
``stages.learn`` and ``stages.attack``), which is the honest list (a key missing there would
be a stale-cache bug); for ``domain``, ``simulate`` and ``info`` it is the sections they
use. ``ignored(...)`` gives one warning per ``--set`` whose key none of them reads.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import get_origin

from ..settings import Config
from ..settings.loader import key_type

# keys a stage's config_part holds under another name than the config's
_RENAMED = {"simulate_epoch_seconds": "simulate.epoch_seconds"}


def dotted_keys(mapping: dict, prefix: str = "") -> set[str]:
    """The config keys (dotted) that a config_part-like mapping holds: its leaves, a
    mapping-valued key (``domain.reward``) counting as one leaf."""
    out = set()
    for k, v in mapping.items():
        path = _RENAMED.get(k, f"{prefix}{k}") if not prefix else f"{prefix}{k}"
        if isinstance(v, dict) and v and get_origin(key_type(path.split("."))) is not dict:
            out |= dotted_keys(v, path + ".")
        else:
            out.add(path)
    return out


def is_read(key: str, used: Iterable[str]) -> bool:
    """Whether ``--set key=...`` touches a key in ``used`` (the key itself, a key inside it,
    or a whole section holding some of them)."""
    return any(key == u or key.startswith(u + ".") or u.startswith(key + ".") for u in used)


def override_key(item: str) -> str:
    return item.split("=", 1)[0].strip()


def ignored(overrides: Iterable[str], used: set[str], command: str,
            reasons: dict[str, str] | None = None) -> list[str]:
    """One warning per override whose key ``command`` does not read. ``reasons`` maps a key
    or a section (the longest match wins; ``"*"``: any other key) to why it is not read."""
    reasons = reasons or {}
    out = []
    for item in overrides:
        key = override_key(item)
        if not key or is_read(key, used):
            continue
        why = next((reasons[p] for p in sorted(reasons, key=len, reverse=True)
                    if key == p or key.startswith(p + ".")),
                   reasons.get("*", f"rirl {command} does not read it"))
        out.append(f"warning: --set {key} is ignored: {why}")
    return out


def ingest_keys(cfg: Config) -> set[str]:
    from ..stages.ingest import config_part

    return dotted_keys(config_part(cfg))


def learn_keys(cfg: Config, methods: Iterable[str]) -> set[str]:
    from ..stages.learn import config_part

    used = {"learn.methods"}
    for m in methods:
        used |= dotted_keys({k: v for k, v in config_part(cfg, m).items() if k != "method"})
    return used


def attack_keys(cfg: Config, methods: Iterable[str]) -> set[str]:
    """The attack's keys: its cache key's settings, but of ``learn`` only what the learn stage
    reads for the methods run (and the observation model every filtering method uses)."""
    from ..stages.attack import LEARNED, config_part

    used = {"attack.methods", "attack.runs"}
    for m in methods:
        part = {k: v for k, v in config_part(cfg, m).items() if k not in ("method", "learn")}
        used |= dotted_keys(part)
        if m != "random":
            used.add("learn.observation")
    return used | {k for k in learn_keys(cfg, [m for m in methods if m in LEARNED])
                   if k.startswith("learn.") and k != "learn.methods"}


SECTION_USE = {
    "domain": ("domain",),
    "simulate": ("domain", "sound", "range", "simulate", "topics"),  # SIMULATION_SECTIONS
    "info": ("topics",),
}

INGESTED = ("the input is an ingest directory, whose ingest settings were fixed when it "
            "was ingested (ingest the log again to change them)")


def learn_reasons(from_directory: bool) -> dict[str, str]:
    reasons = {"learn": "the methods run do not read it (the baselines and the oracle do "
                        "not run robust-IRL's fit)"}
    if from_directory:
        reasons |= {s: INGESTED for s in ("ingest", "topics", "simulate")}
    return reasons


ATTACK_REASONS = {
    "simulate.seed": "run r of the attack simulates from (--seed, r)",
    "simulate.epochs": "each run simulates attack.budget_seconds",
    "learn.methods": "the attack runs attack.methods (or -m)",
    "learn": "the methods run do not read it",
}
