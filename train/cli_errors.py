"""How the ``regen`` command ends: a user's mistake, a missing extra or Ctrl-C in one line.

:func:`run_command` runs a parsed command (``args.func``) and turns the failures a user
causes into a message and an exit status (docs/contracts.md): 2 for bad input, a file
problem or an optional dependency that is not installed (naming the package extra), 130
for an interrupt. Anything else is a bug and keeps its traceback; ``--debug`` keeps every
traceback.
"""

from __future__ import annotations

import argparse
import sys

EXTRAS = {**dict.fromkeys(("torch", "stable_baselines3", "sb3_contrib", "tensorboard",
                           "matplotlib", "tqdm", "rich", "yaml"), "train"),
          "minari": "data", "fastsim": "cycles", "ray": "ray"}
"""The package extra (pyproject.toml) that brings each optional dependency the commands use."""


def run_command(args: argparse.Namespace) -> int:
    """Run ``args.func(args)``; the exit status (0, 2 or 130), its message on stderr."""
    try:
        args.func(args)
    except (ValueError, OSError) as exc:  # bad input, a file problem: a clean message
        if args.debug:
            raise
        return _fail(args, f"error: {exc}", 2)
    except ModuleNotFoundError as exc:  # the base install: name the extra to install
        extra = EXTRAS.get((exc.name or "").partition(".")[0])
        if args.debug or extra is None:
            raise
        return _fail(args, f"error: needs {exc.name}: pip install 'regen-env[{extra}]'", 2)
    except KeyboardInterrupt:
        return _fail(args, "interrupted", 130)
    except SystemError as exc:  # numba wraps a Ctrl-C that lands inside compiled code
        if not interrupted(exc):
            raise
        return _fail(args, "interrupted", 130)
    return 0


def _fail(args: argparse.Namespace, message: str, status: int) -> int:
    print(f"regen {args.command}: {message}", file=sys.stderr)
    return status


def interrupted(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in the exception's chain of causes."""
    seen: set[int] = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return False
