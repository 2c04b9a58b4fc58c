"""Values typed on the command line (``--set``, ``--grid``), read as YAML 1.2 reads plain scalars.

PyYAML implements YAML 1.1, under which ``4:6`` is the base-60 integer 246, ``on``/``off``/``yes``/``no`` are
booleans, ``010`` is octal 8 and ``1e3`` is a string.  Typed at a shell prompt, those read as the user meant
them only under YAML 1.2's core schema: here ``4:6``, ``on`` and ``yes`` stay strings (the schema then says
what the field wants), ``010`` is ten, ``0o10`` eight, ``0x10`` sixteen and ``1e3`` a thousand.  Scenario
files keep PyYAML's reading, so that every shipped scenario means what it meant.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

_BOOL = "tag:yaml.org,2002:bool"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_NULL = "tag:yaml.org,2002:null"
_TIMESTAMP = "tag:yaml.org,2002:timestamp"


class CoreSchemaLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's core schema for plain scalars (null, bool, int, float); no
    timestamps (a date stays a string)."""


CoreSchemaLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_BOOL, _INT, _FLOAT, _NULL, _TIMESTAMP)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
CoreSchemaLoader.add_implicit_resolver(_NULL, re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])
CoreSchemaLoader.add_implicit_resolver(_BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
CoreSchemaLoader.add_implicit_resolver(_INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
                                       list("-+0123456789"))
CoreSchemaLoader.add_implicit_resolver(
    _FLOAT, re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"), list("-+0123456789."))


def _int(loader, node) -> int:
    text = loader.construct_scalar(node)
    if text.startswith("0o"):
        return int(text[2:], 8)
    if text.startswith("0x"):
        return int(text[2:], 16)
    return int(text, 10)


def _float(loader, node) -> float:
    text = loader.construct_scalar(node).lower()
    if text.endswith(".inf"):
        return float("-inf") if text.startswith("-") else float("inf")
    if text == ".nan":
        return float("nan")
    return float(text)


CoreSchemaLoader.add_constructor(_INT, _int)
CoreSchemaLoader.add_constructor(_FLOAT, _float)


def read_value(text: str) -> Any:
    """A command-line value as YAML 1.2 reads it (a scalar, or a flow list or mapping); yaml.YAMLError when it
    does not parse."""
    return yaml.load(text, Loader=CoreSchemaLoader)  # noqa: S506 (a safe loader)


def yaml_error(exc: yaml.YAMLError, where: bool = True) -> str:
    """A YAML error in one line, without PyYAML's '<unicode string>' and caret drawing; ``where``: with the
    character of a one-line value at which it was found."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    return f"{problem} at character {mark.column + 1}" if where and mark is not None else problem
