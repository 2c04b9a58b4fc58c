"""Write the predictor and controller field tables of docs/SCENARIOS.md from the schema.

    python scripts/field_tables.py          # rewrite the tables in docs/SCENARIOS.md
    python scripts/field_tables.py --check  # exit 1 if they differ from the schema (tests/test_field_tables.py)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from delaylab.scenario import reference

DOC = Path(__file__).resolve().parents[1] / "docs" / "SCENARIOS.md"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    args = p.parse_args()
    text = DOC.read_text()
    new = reference.replace_block(text)
    if args.check:
        if new != text:
            print(f"{DOC}: the field tables differ from the schema; run python scripts/field_tables.py",
                  file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
