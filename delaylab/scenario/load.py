"""Loading a scenario: YAML files (with ``base:``), ``--set`` overrides, validation, fleet members.

Bad input raises ``ScenarioError`` whose message names the field and the allowed values.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from delaylab.scenario.schema import Scenario, ScenarioError
from delaylab.scenario.suggest import unknown_fields
from delaylab.scenario.values import read_value, yaml_error

# The discriminator of the schema's tagged unions (predictor, trajectory, delay, loss).
UNION_TAG = "kind"


def user_path(loc: tuple, data: Any) -> list:
    """An error's location as the path the user wrote: pydantic's inserted union tags are dropped.

    pydantic puts the member a union tried into the location: a tagged union's ``kind`` value
    (``predictor.pid.gamma``), a plain union's member type (``predictor.pid.Ka.list[float]``).  Walking the
    data alongside tells them apart from the user's keys and indices; once the walk leaves the data (a
    missing field, or a section a validator filled in), the rest is kept as it is.
    """
    path, node, inside = [], data, True
    for i, part in enumerate(loc):
        if inside and isinstance(node, dict):
            if part in node:
                node = node[part]
            elif node.get(UNION_TAG) == part:
                continue
            elif UNION_TAG not in node and i + 1 < len(loc) and loc[i + 1] in node:
                continue  # the tag a union chose for a section written without `kind` (the controller's default)
            else:
                inside = False
        elif inside and isinstance(node, list):
            if isinstance(part, int) and 0 <= part < len(node):
                node = node[part]
            elif isinstance(part, str):
                continue  # a plain union's member tried on a list
            else:
                inside = False
        elif inside:
            continue  # below a plain value there is only a plain union's member
        path.append(part)
    return path


def _format_error(err: ValidationError, data: Any) -> str:
    lines = []
    errors = err.errors()
    typed = [".".join(str(x) for x in user_path(e["loc"], data)) for e in errors]
    unknown = unknown_fields(Scenario, [(e["loc"], t) for e, t in zip(errors, typed) if e["type"] == "extra_forbidden"])
    for e, loc in zip(errors, typed):
        if e["type"] == "extra_forbidden":
            line = unknown.get(loc) or unknown.get(loc.rpartition(".")[0] or "<scenario>")
            if line and line not in lines:
                lines.append(line)
            continue
        msg = e["msg"].removeprefix("Value error, ")  # pydantic's prefix for the schema's own checks
        got = e.get("input")
        # The schema's own checks already say what they got.
        quiet = e["type"] in ("extra_forbidden", "missing") or isinstance(got, dict) or ", got " in msg
        shown = "" if quiet else f" (got {got!r})"
        line = f"{loc or '<scenario>'}: {msg}{shown}"
        if line not in lines:  # two members of one union can fail alike at the same path
            lines.append(line)
    return "invalid scenario:\n  " + "\n  ".join(lines)


def parse_override(text: str) -> tuple[list[str], Any]:
    """'a.b.0.c=1.5' -> (['a', 'b', '0', 'c'], 1.5); the value is read as YAML 1.2 reads it
    (delaylab.scenario.values: ``4:6`` and ``on`` stay strings, ``1e3`` is a number)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected path.to.field=value")
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".")]
    if not key.strip() or any(not p for p in path):
        raise ScenarioError(f"--set {text!r}: empty field name")
    try:
        value = read_value(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ScenarioError(f"--set {key}: {raw.strip()!r} is not a YAML value ({yaml_error(exc)}); quote a "
                            "value with spaces or brackets for the shell: --set 'a.b={kind: constant}'") from None
    return path, value


def apply_override(data: dict, path: list[str], value: Any) -> None:
    node: Any = data
    for i, part in enumerate(path[:-1]):
        where = ".".join(path[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"--set {'.'.join(path)}: {where} is not an index of a list of {len(node)}")
            node = node[int(part)]
        elif isinstance(node, dict):
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
        else:
            raise ScenarioError(f"--set {'.'.join(path)}: {where} is a value, not a section")
    last = path[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ScenarioError(f"--set {'.'.join(path)}: {last} is not an index of a list of {len(node)}")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ScenarioError(f"--set {'.'.join(path)}: parent is a value, not a section")


def from_dict(data: dict, overrides: list[str] = (), source_dir: str | Path = ".") -> Scenario:
    data = dict(data or {})
    for text in overrides:
        path, value = parse_override(text)
        apply_override(data, path, value)
    data["source_dir"] = str(Path(source_dir).resolve())
    try:
        return Scenario.model_validate(data, context={"source_dir": data["source_dir"]})
    except ValidationError as err:
        raise ScenarioError(_format_error(err, data)) from None


def fleet_members(sc: Scenario) -> list[Scenario]:
    """The scenario of each robot: this one with the entry's id, seed and ``set`` applied, and no fleet.

    A scenario without a fleet is its own only member.  Errors name the entry:
    ``fleet.2.set: network.measurement.delay.high: ...``.  Two entries may share a seed
    (the same delays for both: a paired comparison).
    """
    if not sc.fleet:
        return [sc]
    base = sc.model_dump(mode="json", exclude={"fleet"})
    members = []
    for index, entry in enumerate(sc.fleet):
        data = json.loads(json.dumps(base))
        data["robot"]["id"] = entry.id
        data["seed"] = sc.seed + index if entry.seed is None else entry.seed
        for path, value in entry.set.items():
            try:
                apply_override(data, path.split("."), value)
            except ScenarioError as exc:
                raise ScenarioError(f"fleet.{index}.set: {str(exc).removeprefix('--set ')}") from None
        try:
            member = Scenario.model_validate(data, context={"source_dir": sc.source_dir})
        except ValidationError as err:
            raise ScenarioError(_format_error(err, data).replace("\n  ", f"\n  fleet.{index}.set: ")) from None
        # A `set` that replaces a whole section (robot: {...}, cloud: {...}) must still leave these alone.
        changed = [name for name, mine, fleets in (
            ("robot.id", member.robot.id, entry.id), ("cloud.rate_hz", member.cloud.rate_hz, sc.cloud.rate_hz),
            ("realtime", member.realtime, sc.realtime), ("name", member.name, sc.name)) if mine != fleets]
        if changed:
            raise ScenarioError(f"fleet.{index}.set: changes {', '.join(changed)}, which the fleet shares "
                                "(set the fields inside a section, e.g. robot.q0, not the whole section)")
        members.append(member)
    return members


def _merge(base: dict, data: dict) -> dict:
    """``data`` over ``base``: sections merge field by field; lists and values replace."""
    out = dict(base)
    for key, value in data.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """The mapping in a scenario file, on top of its ``base:`` (a file in the same folder) if it names one."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        raise ScenarioError(f"{where}: not valid YAML: {yaml_error(exc, where=False)}") from None
    # An empty file is more often a wrong or unsaved file than a wish for every default: `{}` says the latter.
    if data is None:
        raise ScenarioError(f"{path}: the file is empty (or only comments); a scenario is a mapping of fields, "
                            "e.g. `name: mine`, and `{}` is the scenario of every default")
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: a scenario is a mapping of fields, got {type(data).__name__}")
    data = dict(data)
    base = data.pop("base", None)
    if base is None:
        return data
    # Same folder only: relative paths inside the base then resolve as they do for its users.
    if not isinstance(base, str) or Path(base).name != base:
        raise ScenarioError(f"{path}: base: must name a scenario file in the same folder, got {base!r}")
    base_path = (path.parent / base).resolve()
    if base_path in chain or base_path == path.resolve():
        raise ScenarioError(f"{path}: base: {base} includes itself")
    return _merge(_read(base_path, (*chain, path.resolve())), data)


def load(path: str | Path, overrides: list[str] = ()) -> Scenario:
    """A scenario file (on top of its ``base:`` file, if any), then ``--set`` overrides, validated."""
    path = Path(path)
    return from_dict(_read(path), overrides, path.parent)
