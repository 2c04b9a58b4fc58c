"""The scenario's field tables, made from the schema itself: each field's type, default and one-line comment.

docs/SCENARIOS.md holds them between ``<!-- fields:begin -->`` and ``<!-- fields:end -->``;
``scripts/field_tables.py`` writes them there, and a test checks that they match the schema, so that the
documentation cannot drift from the code.  The meaning of a field is the comment beside it in the schema's
source (or the comment lines just above it), which is where its unit and its equation are written.
"""

from __future__ import annotations

import ast
import inspect
import io
import textwrap
import tokenize
import types
import typing
from typing import Literal, Union, get_args, get_origin

from pydantic import BaseModel

from delaylab.scenario import cloud

BEGIN, END = "<!-- fields:begin -->", "<!-- fields:end -->"

def union_members(spec) -> list[type]:
    """The spec classes of a discriminated union (``Annotated[Union[A, Annotated[B, Tag]], ...]``), in order."""
    while get_origin(spec) is typing.Annotated:
        spec = get_args(spec)[0]
    found = []
    for member in get_args(spec):
        while get_origin(member) is typing.Annotated:
            member = get_args(member)[0]
        found.append(member)
    return found


# The sections the tables cover: (heading, the field path it is set under, its kinds' spec classes), the kinds
# read off the schema's own unions, so that a new kind gets its table.
SECTIONS = [
    ("Predictors", "predictor", union_members(cloud.PredictorSpec)),
    ("Controllers", "controller", union_members(cloud.ControllerSpec)),
]


def _class_comments(cls: type) -> dict[str, str]:
    """Each field of ``cls``'s own body to its comment: the comment at the end of its line, after the comment
    lines just above it."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    comments = {tok.start[0]: tok.string.lstrip("#").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    lines = source.splitlines()
    found = {}
    for node in ast.parse(source).body[0].body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, row = [], node.lineno - 1
        while row >= 1 and row in comments and lines[row - 1].lstrip().startswith("#"):
            above.insert(0, comments[row])
            row -= 1
        beside = [comments[node.end_lineno]] if node.end_lineno in comments else []
        found[node.target.id] = " ".join(above + beside)
    return found


def field_comments(cls: type) -> dict[str, str]:
    """Every field of ``cls`` to its comment, a subclass's own over its bases'."""
    found: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        if issubclass(base, BaseModel) and base is not BaseModel:
            found.update({k: v for k, v in _class_comments(base).items() if v})
    return found


def type_text(annotation) -> str:
    """A field's type as the YAML sees it: ``float``, ``float or list of float``, ``pid``, ``a | b``."""
    origin = get_origin(annotation)
    if origin is typing.Annotated:
        base, *meta = get_args(annotation)
        bounds = [b for m in meta for b in _bounds(m)]
        return type_text(base) + (f" {' '.join(bounds)}" if bounds else "")
    if origin is Literal:
        return " or ".join(f"`{v}`" for v in get_args(annotation))
    if origin in (Union, types.UnionType):
        parts = [a for a in get_args(annotation) if a is not type(None)]
        text = " or ".join(type_text(a) for a in parts)
        return text + (" or null" if len(parts) < len(get_args(annotation)) else "")
    if origin is list:
        return f"list of {type_text(get_args(annotation)[0])}"
    if origin is dict:
        return "mapping"
    return {float: "float", int: "int", bool: "bool", str: "string"}.get(annotation, getattr(annotation, "__name__",
                                                                                            str(annotation)))


def _bounds(meta) -> list[str]:
    out = []
    for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if getattr(meta, attr, None) is not None:
            out.append(f"{sign} {getattr(meta, attr):g}")
    for m in getattr(meta, "metadata", ()):  # pydantic's FieldInfo inside Annotated
        out += _bounds(m)
    return out


def default_text(field) -> str:
    if field.is_required():
        return "required"
    d = field.get_default(call_default_factory=True)
    if d is None:
        return "null"
    if isinstance(d, bool):
        return str(d).lower()
    if isinstance(d, float):
        return f"{d:g}"
    if isinstance(d, (dict, list)) and not d:
        return "{}" if isinstance(d, dict) else "[]"
    return str(d)


def field_rows(cls: type[BaseModel]) -> list[tuple[str, str, str, str]]:
    """(field as written in YAML, type, default, meaning) for every field of ``cls`` but ``kind`` (the table's
    heading names it)."""
    comments = field_comments(cls)
    rows = []
    for name, f in cls.model_fields.items():
        if name == "kind":
            continue
        annotation = f.rebuild_annotation() if f.metadata else f.annotation
        rows.append((f.alias or name, type_text(annotation), default_text(f), comments.get(name, "")))
    return rows


def render() -> str:
    """The tables, in Markdown."""
    out = [BEGIN, ""]
    for heading, path, classes in SECTIONS:
        out += [f"### {heading}", ""]
        for cls in classes:
            kind = get_args(cls.model_fields["kind"].annotation)[0]
            doc = (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ")
            out += [f"`{path}.kind: {kind}`" + (f": {doc}" if doc and cls.__doc__ else ""), "",
                    "| field | type | default | meaning |", "|---|---|---|---|"]
            for name, type_, default, meaning in field_rows(cls):
                out.append(f"| `{name}` | {type_} | `{default}` | {meaning.replace('|', chr(92) + '|')} |")
            out.append("")
    out.append(END)
    return "\n".join(out)


def replace_block(text: str) -> str:
    """``text`` (docs/SCENARIOS.md) with its field tables made anew."""
    start, end = text.index(BEGIN), text.index(END) + len(END)
    return text[:start] + render() + text[end:]
