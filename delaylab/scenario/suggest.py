"""What an unknown field should have been: the schema's section at an error's location, its fields, and the
members of the union it belongs to.

Two mistakes come up: a misspelt field (``predictor.alpah``: did you mean ``alpha``?) and a changed
``kind`` (``--set predictor.kind=kalman`` on a PID section keeps the PID's own fields, which the Kalman
filter does not take: the whole section must be replaced instead).
"""

from __future__ import annotations

import difflib
import inspect
import typing
from typing import Annotated, Any, Union

from pydantic import BaseModel

# Fields the loader fills in, not the user.
INTERNAL = ("source_dir",)


def _leaves(ann) -> list:
    """The types an annotation can hold, through Annotated, Union and Optional."""
    origin = typing.get_origin(ann)
    if origin is Annotated:
        return _leaves(typing.get_args(ann)[0])
    if origin is Union or type(ann).__name__ == "UnionType":
        return [leaf for arg in typing.get_args(ann) for leaf in _leaves(arg)]
    return [ann]


def _models(ann) -> list[type[BaseModel]]:
    return [t for t in _leaves(ann) if inspect.isclass(t) and issubclass(t, BaseModel)]


def kind_of(model: type[BaseModel]) -> str | None:
    """The ``kind`` a union member is chosen by (its Literal), or None."""
    field = model.model_fields.get("kind")
    if field is None:
        return None
    args = typing.get_args(field.annotation)
    return str(args[0]) if args else None


def section_at(root: type[BaseModel], loc: tuple) -> tuple[type[BaseModel] | None, list[type[BaseModel]]]:
    """The model of the section at pydantic's location ``loc`` (union tags included, as pydantic writes them)
    and the members of the union it was chosen from (empty when it is no union's member)."""
    ann: Any = root
    members: list[type[BaseModel]] = []
    for part in loc:
        models = _models(ann)
        if isinstance(part, int):
            seqs = [t for t in _leaves(ann) if typing.get_origin(t) in (list, tuple)]
            if not seqs:
                return None, []
            ann, members = typing.get_args(seqs[0])[0], []
            continue
        tagged = [m for m in models if kind_of(m) == part]
        if len(models) > 1 and tagged:
            ann, members = tagged[0], models
            continue
        owner = next((m for m in models if part in m.model_fields), None)
        if owner is not None:
            ann, members = owner.model_fields[part].annotation, []
            continue
        dicts = [t for t in _leaves(ann) if typing.get_origin(t) is dict]
        if dicts:
            ann, members = typing.get_args(dicts[0])[1], []
            continue
        return None, []
    models = _models(ann)
    return (models[0], members) if len(models) == 1 else (None, [])


def unknown_fields(root: type[BaseModel], errors: list[tuple[tuple, str]]) -> dict[str, str]:
    """For each unknown field, given as (pydantic's location of its section, the path the user wrote), the
    line that says what to do instead; fields that belong to another kind of the same union are said once
    for their section, keyed by that section's path."""
    lines: dict[str, str] = {}
    switched: dict[str, tuple[str, str, list[str]]] = {}
    for loc, typed in errors:
        model, members = section_at(root, loc[:-1])
        name = str(loc[-1])
        if model is None:
            lines[typed] = f"{typed}: unknown field"
            continue
        other = next((m for m in members if m is not model and name in m.model_fields), None)
        if other is not None:
            section = typed.rpartition(".")[0] or "<scenario>"
            switched.setdefault(section, (kind_of(model), kind_of(other), []))[2].append(name)
            continue
        allowed = sorted(f for f in model.model_fields if f not in INTERNAL)
        near = difflib.get_close_matches(name, allowed, n=2, cutoff=0.6)
        hint = f"; did you mean {' or '.join(f'`{n}`' for n in near)}?" if near else ""
        label = f"{kind_of(model)} " if kind_of(model) and members else ""
        lines[typed] = f"{typed}: unknown field{hint} ({label}fields: {', '.join(allowed)})"
    for section, (kind, other, names) in switched.items():
        lines[section] = (f"{section}: {', '.join(names)} {'is a field' if len(names) == 1 else 'are fields'} of "
                          f"`{other}`, not of `{kind}`: changing `kind` keeps the section's other fields; replace "
                          f"the whole section instead, e.g. --set '{section}={{kind: {kind}}}'")
    return lines
