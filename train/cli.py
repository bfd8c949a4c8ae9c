"""The ``regen`` command line.

Subcommands: reproduce, profiles, dataset, bc, ppo, train, evaluate, sweep, bench.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from train.cli_errors import run_command
from train.cli_options import (
    BENCH_SIZES,
    COUNT,
    INDEX,
    backend_args,
    backend_from_args,
    env_args,
    env_from_args,
    family_args,
    family_settings,
    figure_args,
    given,
    grid,
    integer,
    number,
)


def _sweep(args: argparse.Namespace) -> None:
    from train.sweep import SWEEP_AGENTS, sweep

    grid: dict[str, list[Any]] = {}
    fixed = {path for path, _ in args.param or ()}
    for path, values in args.grid:
        if path in grid:
            raise ValueError(f"--grid: {path} given twice (list its values once)")
        if path in fixed:
            raise ValueError(f"--grid: {path} is also given with --param (the grid sets it "
                             f"at each point; give it once)")
        grid[path] = values
    # "" is a list of none, refused by the sweep as by regen evaluate; left out: the default
    agents = [a.strip() for a in args.agents.split(",") if a.strip()] \
        if args.agents is not None else list(SWEEP_AGENTS)
    sweep(args.out, grid, args.profiles or ["paper"], agents, env=env_from_args(args),
          **backend_from_args(args))


def _reproduce(args: argparse.Namespace) -> None:
    from train.reproduce import reproduce

    reproduce(args.out, env=env_from_args(args), figures=not args.no_figures,
              figure_format=args.figure_format, **backend_from_args(args))


def _profiles(args: argparse.Namespace) -> None:
    from regen_env.profiles import RandomProfileConfig, random_profiles, save_profiles

    config = RandomProfileConfig(**family_settings(args))
    save_profiles(args.out, random_profiles(args.n, args.seed, config))
    print(f"wrote {args.n} random profiles (seed {args.seed}; families "
          f"{', '.join(config.families)}) to {args.out}")


def _dataset(args: argparse.Namespace) -> None:
    from agents.dataset import check_minari_id, export_minari, load_dataset
    from train.pipeline import TrainConfig, record_demonstrations

    if Path(args.out).is_dir():
        raise ValueError(f"out: {args.out} is an existing directory; --out is the NPZ file "
                         f"to write")
    if args.minari:
        check_minari_id(args.minari)
    base = TrainConfig()
    cfg = dataclasses.replace(base, env=env_from_args(args, base.env),
                              demo_cycles=tuple(args.demo_cycle), **given(
                                  dataset_episodes=args.episodes, train_seed=args.seed))
    path = record_demonstrations(args.out, cfg, cfg.demo_profiles(),
                                 **backend_from_args(args, cfg.workers))
    demos = load_dataset(path)
    print(f"wrote {demos.n_episodes} episodes, {demos.obs.shape[0]} transitions to {path}")
    if args.minari:
        export_minari(demos, args.minari)
        print(f"exported Minari dataset {args.minari}")


def _bc_options(args: argparse.Namespace) -> dict[str, Any]:
    """The BCConfig fields of ``regen bc``'s options; --hard-labels has no temperature."""
    if args.hard_labels:
        for flag, value in (("--temperature-kj", args.temperature_kj),
                            ("--target-loss", args.target_loss)):
            if value is not None:
                raise ValueError(f"--hard-labels: not with {flag} (hard labels clone the "
                                 f"DP's actions: no cost-sensitive targets)")
    return given(epochs=args.epochs, seed=args.seed, off_path_weight=args.off_path_weight,
                 dagger_rounds=args.dagger_rounds, dagger_epochs=args.dagger_epochs,
                 q_temperature_kj=args.temperature_kj, target_loss=args.target_loss)


def _bc(args: argparse.Namespace) -> None:
    from agents.dataset import load_dataset
    from agents.policy import BCConfig, save_policy, train_bc
    from train.scoring import check_out_dir

    options = _bc_options(args)
    check_out_dir(args.out)
    demos = load_dataset(args.dataset)
    config = dataclasses.replace(BCConfig(), **options)
    if args.hard_labels:
        config = dataclasses.replace(config, q_temperature_kj=None)
    policy, metrics = train_bc(demos, config, log=lambda m: print(
        f"{'DAgger round ' + str(m['dagger_round']) + ', ' if m['dagger_round'] else ''}"
        f"epoch {m['epoch']}: loss {m['loss_pi']:.3f}, accuracy {m['accuracy']:.3f}, "
        f"optimal {m['optimal_rate']:.3f}, "
        f"regret {m['regret_kj']:.3f} kJ"))
    save_policy(policy, args.out, demos.env, config.policy, {"metrics": metrics})
    print(f"saved the BC policy to {args.out}")


def _ppo(args: argparse.Namespace) -> None:
    import json

    from agents.policy import (
        checkpoint_env,
        forget_policy,
        load_policy,
        make_policy,
        policy_config,
        save_policy,
    )
    from agents.ppo import PPOConfig, finetune
    from agents.selection import SelectionSplit
    from regen_env.profiles import random_settings
    from train.pipeline import TrainConfig
    from train.scoring import check_out_dir

    check_out_dir(args.out)
    init, meta = load_policy(args.init)
    pconf = policy_config(meta)
    config = dataclasses.replace(PPOConfig(), **given(
        total_timesteps=args.timesteps, seed=args.seed, anchor_coef=args.anchor_coef,
        checkpoint_every=args.checkpoint_every))
    split = dataclasses.replace(TrainConfig(), **given(
        validation_episodes=args.validation_episodes, validation_seed=args.validation_seed))
    env = checkpoint_env(meta, f"policy {args.init}")
    families = family_settings(args)
    if families:  # PPO's episodes and validation from another mixture, the same car
        env = env.replace(profile={"random": random_settings(env.generator) | families})
    validation = SelectionSplit.draw(env, split.validation_episodes, split.validation_seed)
    out = Path(args.out)
    if not args.resume and not (out.exists() and out.samefile(args.init)):
        forget_policy(out)  # every option checked: a killed fresh run leaves no earlier policy
    state, report = finetune(init.state_dict(), env, pconf, config,
                             validation, out / "run", resume=args.resume, log=print)
    policy = make_policy(env, pconf)
    policy.load_state_dict(state)
    save_policy(policy, out, env, pconf, {"report": report})
    print(json.dumps({k: v for k, v in report.items() if k != "history"}))


def _train(args: argparse.Namespace) -> None:
    from train.pipeline import load_config, run_training
    from train.scoring import check_out_dir

    check_out_dir(args.out)
    config = load_config(args.config)
    config = dataclasses.replace(config, env=env_from_args(args, config.env),
                                 demo_cycles=(*config.demo_cycles, *args.demo_cycle))
    report = run_training(args.out, config, resume=args.resume)
    print(f"done in {report['seconds']:.0f} s; models in {args.out}")


def _evaluate(args: argparse.Namespace) -> None:
    from agents.user_policy import policy_agent
    from train.evaluate import evaluate

    extra = [policy_agent(args.policy, args.policy_name)] if args.policy else []
    evaluate(args.profiles or None, [a.strip() for a in args.agents.split(",") if a.strip()],
             args.out, models_dir=args.models, env=env_from_args(args),
             figures=not args.no_figures, figure_format=args.figure_format, cycle=args.cycle,
             extra_agents=extra, **backend_from_args(args))


def _bench(args: argparse.Namespace) -> None:
    if args.json is not None and Path(args.json).is_dir():  # known before minutes of timing
        raise ValueError(f"--json: {args.json} is an existing directory; it names the JSON "
                         f"file to write")
    if args.scaling and args.markdown:
        raise ValueError("--markdown: not with --scaling (the table of docs/speed.md is of "
                         "the speed figures, not the scaling run)")
    asked = given(n_steps=args.steps, n_vec_steps=args.vec_steps, num_envs=args.num_envs)
    if args.scaling and asked:
        raise ValueError("--steps, --vec-steps, --num-envs: not with --scaling (it times a "
                         "fixed DP-demonstration workload on each backend)")
    if args.scaling:
        import tempfile

        from train.bench_scaling import format_scaling, run_scaling

        with tempfile.TemporaryDirectory() as folder:
            res = run_scaling(folder)
        print(format_scaling(res))
    else:
        from train.bench import run_bench

        sizes = {**BENCH_SIZES, **asked}
        res = run_bench(**sizes)
        if args.markdown:
            from train.bench_tables import format_markdown

            print(format_markdown(res, sizes["num_envs"]))
    if args.json:
        from train.reproduce import write_json_atomic

        write_json_atomic(Path(args.json), res)


def demo_cycle_arg(p: argparse.ArgumentParser) -> None:
    """``--demo-cycle`` (TrainConfig.demo_cycles), for ``dataset`` and ``train``."""
    p.add_argument("--demo-cycle", action="append", default=[], metavar="CYCLE",
                   help="also demonstrate on this drive cycle's braking events: udds, hwfet "
                        "or a speed-trace CSV (repeatable; TrainConfig.demo_cycles)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="regen", description=__doc__)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error (a user's mistake gets a one-line "
                             "message without it; a bug always shows its traceback)")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reproduce", help="the paper's three scenarios: DP vs baselines")
    p.add_argument("--out", required=True, help="output directory")
    env_args(p)
    figure_args(p)
    backend_args(p, "1, this process")
    p.set_defaults(func=_reproduce)
    p = sub.add_parser("profiles", help="write random profiles to a JSON file")
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--n", type=COUNT, default=64, help="number of profiles")
    p.add_argument("--seed", type=INDEX, default=3000, help="generator seed (3000: test split)")
    family_args(p, "to draw from (default: the generator's four default families)")
    p.set_defaults(func=_profiles)
    p = sub.add_parser("dataset", help="DP demonstrations on random profiles (NPZ)")
    p.add_argument("--out", required=True, help="NPZ file to write")
    p.add_argument("--episodes", type=COUNT,
                   help="number of episodes (default: TrainConfig.dataset_episodes)")
    p.add_argument("--seed", type=INDEX,
                   help="profile seed, training split (default: TrainConfig.train_seed)")
    demo_cycle_arg(p)
    backend_args(p, "TrainConfig.workers")
    p.add_argument("--minari", help="also export a local Minari dataset with this id")
    env_args(p)
    p.set_defaults(func=_dataset)
    p = sub.add_parser("bc", help="behaviour cloning on a dataset")
    p.add_argument("--dataset", required=True, help="NPZ written by regen dataset")
    p.add_argument("--out", required=True, help="policy directory to write")
    p.add_argument("--epochs", type=COUNT,
                   help="passes over the data (default: 30 under a rate limit, 60 without one)")
    p.add_argument("--seed", type=INDEX, help="torch seed (default: BCConfig.seed)")
    p.add_argument("--off-path-weight", type=number(0.0),
                   help="loss weight of the DP's off-path labels, 0: none "
                        "(default: 0 under a rate limit, 0.125 without one)")
    p.add_argument("--dagger-rounds", type=INDEX,
                   help="rounds of DAgger: label the states the policy visits on the "
                        "dataset's profiles with the DP's action values and refit "
                        "(default: 1 under a rate limit, 0 without one)")
    p.add_argument("--dagger-epochs", type=COUNT,
                   help="epochs of each DAgger refit, from the weights of the fit before it "
                        "(default: BCConfig.dagger_epochs)")
    p.add_argument("--temperature-kj", type=number(0.0, strict=True),
                   help="temperature of the cost-sensitive targets softmax(-regret/tau), kJ "
                        "(default: BCConfig.q_temperature_kj)")
    p.add_argument("--target-loss", choices=("expected_regret", "cross_entropy"),
                   help="how the policy meets the cost-sensitive targets "
                        "(default: BCConfig.target_loss)")
    p.add_argument("--hard-labels", action="store_true",
                   help="clone the DP's chosen actions instead of the cost-sensitive targets")
    p.set_defaults(func=_bc)
    p = sub.add_parser("ppo", help="PPO fine-tuning of a saved policy")
    p.add_argument("--init", required=True, help="policy directory to start from")
    p.add_argument("--out", required=True, help="policy directory to write")
    p.add_argument("--timesteps", type=COUNT,
                   help="environment steps (default: PPOConfig.total_timesteps); rounded up "
                        "to whole rollouts of n_envs x n_steps (PPOConfig: 32 x 64 = 2048 "
                        "steps), as SB3 does")
    p.add_argument("--seed", type=INDEX, help="seed (default: PPOConfig.seed)")
    p.add_argument("--anchor-coef", type=number(0.0),
                   help="weight of KL(BC || policy) in the loss, 0: none "
                        "(default: PPOConfig.anchor_coef)")
    p.add_argument("--validation-episodes", type=COUNT,
                   help="validation size (default: TrainConfig.validation_episodes)")
    p.add_argument("--validation-seed", type=INDEX,
                   help="validation seed (default: TrainConfig.validation_seed)")
    family_args(p, "PPO trains and validates on (default: the policy's generator)")
    p.add_argument("--checkpoint-every", type=COUNT,
                   help="environment steps between checkpoints (default: "
                        "PPOConfig.checkpoint_every); rounded down to a multiple of n_envs "
                        "(PPOConfig: 32), at least one vector step, as SB3 counts steps")
    p.add_argument("--resume", action="store_true",
                   help="continue from the newest checkpoint that loads (it says which; "
                        "with none yet, from the start)")
    p.set_defaults(func=_ppo)
    p = sub.add_parser("train", help="dataset -> BC -> PPO with one config")
    p.add_argument("--out", required=True, help="output directory (models, logs)")
    p.add_argument("--config", help="YAML file overriding the default TrainConfig")
    demo_cycle_arg(p)
    env_args(p, "the config's env")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.set_defaults(func=_train)
    p = sub.add_parser("evaluate", help="agents on a profile file or a drive cycle's braking "
                                        "events: results.json, figures")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--profiles", help="profile file (JSON or CSV), or heldout: the "
                                           "held-out family set the package ships")
    source.add_argument("--cycle", help="udds, hwfet (pip install 'regen-env[cycles]') or a drive "
                                        "cycle CSV (t_s and speed_mps, speed_kmh or speed_mph): "
                                        "every braking event, and the cycle's total")
    p.add_argument("--agents", default="dp,fixed_beta,fixed_beta_free,greedy",
                   help="comma-separated agent names (agents.base.AGENT_NAMES)")
    p.add_argument("--models", help="directory written by regen train (bc, ppo, ...)")
    p.add_argument("--policy", help="your own policy, scored as one more agent: MODULE:NAME "
                                    "(a callable obs -> level, or an object with SB3's "
                                    "predict) or an SB3 model FILE.zip")
    p.add_argument("--policy-name", default="policy",
                   help="its name in results.json and the figures (default: policy)")
    p.add_argument("--out", required=True, help="output directory")
    figure_args(p)
    env_args(p)
    backend_args(p, "1, this process")
    p.set_defaults(func=_evaluate)
    p = sub.add_parser("sweep", help="the DP and the rules over a grid of parameter values "
                                     "x profile sets: one table")
    p.add_argument("--grid", action="append", type=grid, required=True,
                   metavar="PATH=V1,V2,...",
                   help="values of a preset parameter, e.g. vehicle.mass_kg=1500,1800,2100 "
                        "(repeatable: the grid is the product)")
    p.add_argument("--profiles", action="append",
                   help="a profile set: paper (the three scenarios), udds, hwfet, "
                        "cycle:FILE.csv (braking events, cut again at each point), "
                        "heldout (the held-out family set) or a profile file (repeatable; "
                        "default: paper)")
    p.add_argument("--agents", help="comma-separated planners and rules (default: "
                                    "dp,fixed_beta,max_front)")
    p.add_argument("--out", required=True, help="output directory (sweep.json, sweep.csv)")
    env_args(p)
    backend_args(p, "1, this process")
    p.set_defaults(func=_sweep)
    p = sub.add_parser("bench", help="speed as ratios to CartPole, measured here and now")
    p.add_argument("--steps", type=COUNT, help="single-env steps to time (default: "
                                               f"{BENCH_SIZES['n_steps']})")
    p.add_argument("--vec-steps", type=integer(2),
                   help="vector steps to time (>= 2: each timed chunk is half of them; "
                        f"default: {BENCH_SIZES['n_vec_steps']})")
    p.add_argument("--num-envs", type=COUNT,
                   help=f"vector env width (default: {BENCH_SIZES['num_envs']})")
    p.add_argument("--scaling", action="store_true",
                   help="instead: the backends' scaling (DP demonstrations serial, on the "
                        "local pool and on Ray with 1 and 2 workers; Ray's per-task overhead)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.add_argument("--markdown", action="store_true",
                   help="also print them as the Markdown table of docs/speed.md")
    p.set_defaults(func=_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``regen`` console script."""
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
