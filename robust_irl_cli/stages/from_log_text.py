"""The text of the config ``rirl init --from LOG`` writes: the domain, learn and run sections
with the keys a user edits, then every key of the sensor and log sections (as the bundled
``configs/*.yaml`` list them), each value the one read or suggested from the log or the
default; a comment above each value that came from the log says where from."""

from __future__ import annotations

import dataclasses
import textwrap

import yaml

from ..settings import config_from_mapping
from ..settings.schema import to_mapping

EVERY_KEY = ("sound", "range", "simulate", "topics", "ingest", "frames")
HEAD = ("domain", "learn", "run")
WIDTH = 92  # a comment's lines


def yaml_value(value) -> str:
    """``value`` as one YAML flow scalar or collection (tuples as lists)."""
    def plain(v):
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    text = yaml.safe_dump(plain(value), default_flow_style=True, width=10 ** 6,
                          allow_unicode=True)
    if text.endswith("\n...\n"):
        text = text[:-5]
    return text.strip()


def _comment(text: str, indent: str) -> list[str]:
    return [f"{indent}# {line}" for line in textwrap.wrap(text, WIDTH - len(indent) - 2)]


def _section(name: str, values: dict, comments: dict, prefix: str = "") -> list[str]:
    """``name:`` and its keys (``prefix``: the dotted path above it); the patrol's keys as a
    block of their own."""
    indent = "  " * prefix.count(".")
    lines = [f"{indent}{name}:"]
    for key, value in values.items():
        dotted = f"{prefix}{name}.{key}"
        if comments.get(dotted):
            lines += _comment(comments[dotted], indent + "  ")
        if isinstance(value, dict) and key == "patrol":
            lines += _section(key, value, comments, f"{prefix}{name}.")
        else:
            lines.append(f"{indent}  {key}: {yaml_value(value)}")
    return lines


def defaults() -> dict:
    """Every section's defaults (the patrol domain's), as plain mappings."""
    cfg = config_from_mapping({"domain": {"kind": "patrol"}})
    return {f.name: to_mapping(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}


def render(header: list[str], filled: dict, comments: dict[str, str]) -> str:
    """The config's text: ``header`` (comment lines), then ``filled``'s domain, learn and run
    sections as given, then every key of :data:`EVERY_KEY`'s sections, ``filled``'s value or
    the default. ``comments``: by dotted key (``topics.sound``), the note above its value."""
    lines = [f"# {h}" if h else "#" for h in header]
    for name in HEAD:
        lines += _section(name, filled[name], comments)
        lines.append("")
    lines.append("# --- sensors and logs: every key, the log's value where a comment says so, "
                 "else the default ---")
    base = defaults()
    for name in EVERY_KEY:
        values = {k: filled.get(name, {}).get(k, v) for k, v in base[name].items()}
        lines += _section(name, values, comments)
    return "\n".join(lines) + "\n"
