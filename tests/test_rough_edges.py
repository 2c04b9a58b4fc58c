"""The image and the installed package: dependencies in a layer before the source, at pinned versions, numba's
kernels compiled at build, and every source folder a package of the (non-editable) install."""

import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def constraints() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        assert sep and version, f"constraints.txt: {line!r} is not name==version"
        assert canonicalize_name(name) not in pins, f"constraints.txt: {name} twice"
        pins[canonicalize_name(name)] = Version(version)
    return pins


def instructions() -> list[tuple[str, str]]:
    """The Dockerfile's instructions as (KEYWORD, arguments), continuation lines joined, comments dropped."""
    out, pending = [], ""
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        pending += line.rstrip()[:-1] + " " if line.rstrip().endswith("\\") else line
        if not line.rstrip().endswith("\\"):
            keyword, _, args = pending.strip().partition(" ")
            out.append((keyword.upper(), " ".join(args.split())))
            pending = ""
    return out


def test_constraints_pin_every_runtime_dependency_inside_its_range():
    pins = constraints()
    for text in pyproject()["project"]["dependencies"]:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt does not pin {req.name}"
        assert req.specifier.contains(pins[name], prereleases=True), f"{req.name}=={pins[name]} is not {req.specifier}"


def test_dependencies_are_installed_before_the_source_is_copied():
    steps = instructions()
    first_install = next(i for i, (k, a) in enumerate(steps) if k == "RUN" and "pip install" in a)
    copied = [a.split()[:-1] for k, a in steps[:first_install] if k == "COPY"]
    assert sorted(sum(copied, [])) == ["constraints.txt", "pyproject.toml"]
    assert "-c constraints.txt" in steps[first_install][1]
    package = next(i for i, (k, a) in enumerate(steps) if k == "RUN" and "pip install --no-deps ." in a)
    sources = {a.split()[0] for k, a in steps[first_install:package] if k == "COPY"}
    assert {"delaylab", "robot_node", "cloud_node"} <= sources


def test_the_kernels_are_compiled_at_build_after_the_scenarios_are_there():
    steps = instructions()
    scenarios = next(i for i, (k, a) in enumerate(steps) if k == "COPY" and a.startswith("scenarios "))
    # `delaylab warm` compiles what both engines and the real-time processes call (tests/test_kernel_cache.py).
    warm = [a for k, a in steps[scenarios:] if k == "RUN" and "delaylab warm scenarios/paper.yaml" in a]
    assert warm
    assert steps[-1][0] == "CMD"


def test_every_source_folder_is_a_package_of_the_install():
    from setuptools import find_packages

    include = pyproject()["tool"]["setuptools"]["packages"]["find"]["include"]
    found = set(find_packages(where=str(ROOT), include=include))
    folders = {".".join(p.parent.relative_to(ROOT).parts) for root in ("delaylab", "robot_node", "cloud_node")
               for p in (ROOT / root).rglob("*.py") if "__pycache__" not in p.parts}
    assert folders <= found, f"not installed (no __init__.py?): {sorted(folders - found)}"


@pytest.mark.parametrize("name", [".git", ".venv", "runs", "tests", "**/__pycache__"])
def test_the_build_context_leaves_out_what_the_image_does_not_need(name):
    assert name in (ROOT / ".dockerignore").read_text().split()
