"""Write docs/cli.md: every ``regen`` subcommand's ``--help`` (``python scripts/cli_reference.py``).

``tests/test_docs.py`` checks that the page equals what this writes, so the reference
cannot fall behind the parser.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "cli.md"


def reference() -> str:
    """The page's text."""
    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal width: fix it
    sys.path.insert(0, str(ROOT))
    from train.cli import build_parser

    parser = build_parser()
    parts = ["# Command line reference\n",
             "Generated from the parser by `python scripts/cli_reference.py`.\n",
             "```text\n" + parser.format_help() + "```\n"]
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():  # type: ignore[union-attr]
        parts.append(f"## regen {name}\n\n```text\n{p.format_help()}```\n")
    return "\n".join(parts)


if __name__ == "__main__":
    PAGE.write_text(reference())
    print(f"wrote {PAGE}")
