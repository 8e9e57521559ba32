"""YAML loaded with its aliases bounded, and values cut short for one-line messages.

A YAML alias (``*a``) stands for the node its anchor (``&a``) names, and a few hundred bytes
of anchors that each alias the previous one nine times (the "billion laughs") stand for
10^9 nodes. PyYAML builds them shared, but anything that walks the value (a merge key
``<<:``, a deep copy, ``repr`` in an error message, JSON for a cache key) walks all of them.
:func:`load` composes the document, counts the nodes it stands for with every alias
expanded (each node counted once per path to it; linear in the document's size), and
refuses a document beyond :data:`MAX_YAML_NODES` with :class:`YAMLBombError` (a
``yaml.YAMLError`` whose ``problem`` says so, which the callers' handlers turn into their
one-line error). A document nested too deeply for the parser is refused the same way.

:func:`short` is a value as a message shows it: ``repr`` bounded in depth and length (a
shared structure is never expanded) and cut to :data:`MESSAGE_CHARS` with an ellipsis.
"""

from __future__ import annotations

import reprlib
from typing import Any

import yaml

MAX_YAML_NODES = 1_000_000
"""The most nodes a YAML document (a config, a grid, a map_server YAML, a ``--set`` value)
may stand for with its aliases expanded: a config is a few hundred, a grid with a long list
of seeds a few thousand; a billion laughs is 10^9."""

MESSAGE_CHARS = 200
"""The most characters of a value an error message shows (then an ellipsis)."""


class YAMLBombError(yaml.YAMLError):
    """A YAML document whose aliases expand beyond :data:`MAX_YAML_NODES` nodes, or nested
    too deeply to parse."""

    def __init__(self, problem: str):
        super().__init__(problem)
        self.problem = problem
        self.problem_mark = None


def expanded_size(node: yaml.Node, limit: int = MAX_YAML_NODES) -> int:
    """How many nodes ``node`` stands for with every alias expanded (a node reached by ``k``
    paths counts ``k`` times), saturating just past ``limit``. Iterative and memoised: each
    distinct node is visited once."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    while stack:
        n, done = stack.pop()
        if id(n) in sizes:
            continue
        children = _children(n)
        if done or not children:
            total = 1 + sum(sizes.get(id(c), 0) for c in children)
            sizes[id(n)] = min(total, limit + 1)
            continue
        stack.append((n, True))
        stack.extend((c, False) for c in children if id(c) not in sizes)
    return sizes[id(node)]


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a document standing for more than
    :data:`MAX_YAML_NODES` nodes (see the module docstring)."""

    def compose_document(self):
        node = super().compose_document()
        if node is not None and expanded_size(node) > MAX_YAML_NODES:
            raise YAMLBombError(f"its aliases (*name) expand to more than {MAX_YAML_NODES} "
                                "values (a YAML bomb?)")
        return node


def load(text: str) -> Any:
    """``yaml.safe_load(text)`` with aliases bounded; raises ``yaml.YAMLError``."""
    try:
        return yaml.load(text, Loader=BoundedLoader)  # noqa: S506 (a SafeLoader)
    except RecursionError:
        raise YAMLBombError("it is nested too deeply to read") from None


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxtuple, _REPR.maxset = 4, 8, 8, 8, 8
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = MESSAGE_CHARS


def cut(text: Any, limit: int = MESSAGE_CHARS) -> str:
    """``str(text)`` cut to ``limit`` characters with an ellipsis (for names and paths a
    message quotes as they are)."""
    text = str(text)
    return text if len(text) <= limit else text[:limit - 1] + "…"


def short(value: Any, limit: int = MESSAGE_CHARS) -> str:
    """``repr(value)`` for a message: bounded in depth and items, cut to ``limit``
    characters with an ellipsis."""
    try:
        text = repr(value[:limit]) if isinstance(value, str) else _REPR.repr(value)
    except Exception:  # a value whose repr fails: its type is enough
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 1] + "…"
