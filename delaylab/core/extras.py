"""The optional dependencies (pyproject.toml's extras), and the error that names the one a feature needs."""

from __future__ import annotations

import importlib


class MissingExtra(ImportError):
    """A feature's optional packages are not installed: bad input to the command (exit 2), not a failed run;
    the message names the extra and the command that installs it."""


def require(extra: str, feature: str, *modules: str) -> None:
    """Import ``modules`` or raise MissingExtra naming ``extra``, for ``feature`` (what the user asked for)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise MissingExtra(f"{feature} needs the {extra} extra ({exc.name or name} is not installed): "
                               f".venv/bin/pip install -e '.[{extra}]' in a clone, or pip install "
                               f"'delaylab[{extra}]'") from None
