"""The ``regen`` command line's shared options: argument types, env and backend options.

Each option group is added by one function (``env_args``, ``backend_args``,
``family_args``) and read back by its pair (``env_from_args``, ``backend_from_args``,
``family_settings``), so every subcommand that takes it parses and checks it the same way.
"""

from __future__ import annotations

import argparse
from typing import Any

from train.figure_format import DEFAULT_FIGURE_FORMAT, FIGURE_FORMATS


def env_from_args(args: argparse.Namespace, base: Any = None) -> Any:
    """The env config of the command line: ``base`` (the defaults) with the options given."""
    from regen_env.config import EnvConfig

    env = base if base is not None else EnvConfig()
    changes: dict[str, Any] = {}
    if args.preset is not None:
        changes["preset"] = args.preset
    if args.n_levels is not None:
        changes["n_levels"] = args.n_levels
    if args.no_rate_limit:
        changes["max_level_step"] = None
    elif args.max_level_step is not None:
        changes["max_level_step"] = args.max_level_step
    if args.param:
        changes["params"] = dict(env.params) | _unique_params(args.param)
    return env.replace(**changes) if changes else env


def _unique_params(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """--param's values by path; a path given twice is refused (the last would win)."""
    params: dict[str, Any] = {}
    for path, value in pairs:
        if path in params:
            raise ValueError(f"--param: {path} given twice (give each path once)")
        params[path] = value
    return params


def integer(minimum: int) -> Any:
    """An argparse type: an integer >= ``minimum`` (a count of 0 would do nothing)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, "
                                             f"got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value
    return parse


def number(minimum: float, strict: bool = False) -> Any:
    """An argparse type: a finite number >= ``minimum`` (> with ``strict``)."""
    import math

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(
                f"must be {'>' if strict else '>='} {minimum:g}, got {value:g}")
        return value
    return parse


COUNT, INDEX = integer(1), integer(0)
"""A count (>= 1) and a seed or an optional number of rounds (>= 0)."""


def param(text: str) -> tuple[str, Any]:
    """``PATH=VALUE`` of --param: VALUE as JSON (a number, true, null, a list) or a string."""
    import json

    path, sep, value = text.partition("=")
    if not sep or not path.strip():
        raise argparse.ArgumentTypeError(f"expected PATH=VALUE, e.g. vehicle.mass_kg=1800, "
                                         f"got {text!r}")
    try:
        return path.strip(), json.loads(value)
    except ValueError:
        return path.strip(), value


def grid(text: str) -> tuple[str, list[Any]]:
    """``PATH=V1,V2,...`` of --grid: the values as JSON (numbers, true, null) or strings."""
    import json

    path, sep, values = text.partition("=")
    if not sep or not path.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"expected PATH=V1,V2,..., e.g. "
                                         f"vehicle.mass_kg=1500,1800, got {text!r}")
    try:
        parsed = json.loads(f"[{values}]")
    except ValueError:
        parsed = [v.strip() for v in values.split(",")]
    return path.strip(), parsed


def family_settings(args: argparse.Namespace) -> dict[str, Any]:
    """``RandomProfileConfig`` fields from ``--families`` and ``--family-weights``."""
    settings: dict[str, Any] = {}
    # given but empty ("", ","): an empty tuple, which the generator refuses by name
    if args.families is not None:
        settings["families"] = tuple(f.strip() for f in args.families.split(",") if f.strip())
    if args.family_weights is not None:
        try:
            settings["family_weights"] = tuple(float(w) for w in args.family_weights.split(","))
        except ValueError as exc:
            raise ValueError(f"--family-weights: comma-separated numbers, got "
                             f"{args.family_weights!r}") from exc
    return settings


def family_args(p: argparse.ArgumentParser, what: str) -> None:
    """--families and --family-weights (read by :func:`family_settings`)."""
    p.add_argument("--families", help=f"comma-separated families {what} "
                   "(regen_env.profiles.ALL_FAMILIES)")
    p.add_argument("--family-weights", help="comma-separated relative weights of --families")


BENCH_SIZES = {"n_steps": 20000, "n_vec_steps": 200, "num_envs": 256}
"""``regen bench``'s workload (:func:`train.bench.run_bench`'s defaults): single-env steps,
vector steps and the vector env's width. Here, so that the parser shows them without
importing the benchmark."""


def given(**options: Any) -> dict[str, Any]:
    """The options set on the command line; the rest keep their config class's default."""
    return {k: v for k, v in options.items() if v is not None}


def figure_args(p: argparse.ArgumentParser) -> None:
    """``--no-figures`` and ``--figure-format`` (checked by train.figure_format)."""
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--figure-format", default=DEFAULT_FIGURE_FORMAT, metavar="FORMAT",
                   help=f"{' or '.join(FIGURE_FORMATS)} (png: 150 dpi; pdf, svg: vector, for "
                        f"a paper; default: {DEFAULT_FIGURE_FORMAT})")


def env_args(p: argparse.ArgumentParser, where: str = "EnvConfig") -> None:
    """The env options; each left out keeps ``where``'s value."""
    p.add_argument("--preset", help=f"parameter preset (default: {where}.preset)")
    p.add_argument("--param", action="append", type=param, metavar="PATH=VALUE",
                   help="override a preset value, e.g. --param vehicle.mass_kg=1800 "
                        "(repeatable, each path once)")
    limit = p.add_mutually_exclusive_group()  # --no-rate-limit would drop the other silently
    limit.add_argument("--max-level-step", type=COUNT,
                       help=f"rate limit D in levels per interval (default: "
                            f"{where}.max_level_step, the paper's 3)")
    limit.add_argument("--no-rate-limit", action="store_true", help="D = no limit")
    p.add_argument("--n-levels", type=integer(2), help=f"front torque levels N (default: "
                                                 f"{where}.n_levels)")


def backend_args(p: argparse.ArgumentParser, workers: str) -> None:
    """--backend, --address and --workers of the commands that run on agents.backends."""
    from agents.backends import BACKENDS

    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the work runs: local processes or Ray (the same bytes)")
    p.add_argument("--address", help="with --backend ray: an existing cluster ('auto', "
                                     "'ray://HOST:10001'); default: start a local instance")
    p.add_argument("--workers", type=COUNT, help=f"local processes, or the CPUs of a local "
                                                 f"Ray instance (default: {workers})")


def backend_from_args(args: argparse.Namespace, workers: int = 1) -> dict[str, Any]:
    """The backend keywords of the command line (``workers`` when --workers is left out)."""
    if args.address is not None and args.backend != "ray":
        raise ValueError("--address: needs --backend ray")
    if args.address is not None and args.workers is not None:
        raise ValueError("--workers: not with --address (a running cluster has the CPUs it "
                         "has; --workers sizes a local instance)")
    return {"backend": args.backend, "address": args.address,
            "workers": args.workers if args.workers is not None else workers}
