"""``regen bench``'s tables: its figures as text, and as the Markdown table of docs/speed.md.

Both take the figures :func:`train.bench.run_bench` returns; the rows with a goal read it
from :data:`GOALS` and say whether the run met it.
"""

from __future__ import annotations

from regen_env.config import EnvConfig
from regen_env.profiles import ALL_FAMILIES

GOALS: dict[str, tuple[str, float, str]] = {
    "single_step_ratio": ("<=", 2.0, "2.0x"),
    "single_random_ratio": ("<=", 2.0, "2.0x"),
    "vec_paper1_ratio": (">=", 0.15, "0.15x"),
    "vec_random_ratio": (">=", 0.10, "0.10x"),
    "vec_mixture_ratio": (">=", 0.10, "0.10x"),
    "dp_paper_ratio": ("<=", 5.0, "5 episodes"),
    "fine_2000x1000_peak_mb": ("<", 200.0, "200 MB"),
}
"""The figures with a goal (docs/speed.md): the comparison, the bound, and the bound as the
text table writes it."""


def goal_met(res: dict[str, float], key: str) -> bool:
    """Whether figure ``key`` of ``res`` meets its goal in :data:`GOALS`."""
    op, bound, _ = GOALS[key]
    value = res[key]
    return value <= bound if op == "<=" else value >= bound if op == ">=" else value < bound


def goal(res: dict[str, float], key: str, markdown: bool = False) -> str:
    """Figure ``key``'s goal and whether ``res`` meets it, as either table writes it."""
    op, _, shown = GOALS[key]
    met = goal_met(res, key)
    if markdown:
        op = {"<=": "≤", ">=": "≥"}.get(op, op)
        shown = shown.removesuffix("x") + "×" if shown.endswith("x") else shown  # the ratios
        return f"{op} {shown}: {'met' if met else '**not met**'}"
    return f"goal {op} {shown}: {'met' if met else 'NOT met'}"


def _rounds(res: dict[str, float]) -> str:
    n = round(res["dp_paper_iterations"])
    return f"{n} round" if n == 1 else f"{n} rounds"


def format_bench(res: dict[str, float], num_envs: int) -> str:
    """The benchmark table as text."""
    return "\n".join([
        f"single env step   : regen {res['regen_step_us']:.1f} us, CartPole "
        f"{res['cartpole_step_us']:.1f} us -> {res['single_step_ratio']:.2f}x CartPole "
        f"({goal(res, 'single_step_ratio')})",
        f"vector, {num_envs} envs  : CartPole {res['cartpole_vec_steps_per_s']:.3g} steps/s; "
        f"regen paper profile {res['regen_vec_paper1_steps_per_s']:.3g} steps/s "
        f"({res['vec_paper1_ratio']:.3f}x; {goal(res, 'vec_paper1_ratio')}), random profiles "
        f"{res['regen_vec_random_steps_per_s']:.3g} steps/s ({res['vec_random_ratio']:.3f}x; "
        f"{goal(res, 'vec_random_ratio')})",
        f"vector, threads   : {res['threads']:.0f} threads {res['vec_thread_speedup']:.2f}x "
        f"the steps per second of one (paper profile; CartPole's vector env uses one core)",
        f"single env, random: {res['regen_random_step_reset_us']:.1f} us per step, resets "
        f"included, CartPole {res['cartpole_step_reset_us']:.1f} us -> "
        f"{res['single_random_ratio']:.2f}x CartPole ({goal(res, 'single_random_ratio')})",
        f"vector, mixture   : all {len(ALL_FAMILIES)} families "
        f"{res['regen_vec_mixture_steps_per_s']:.3g} steps/s "
        f"({res['vec_mixture_ratio']:.3f}x CartPole's vector env; "
        f"{goal(res, 'vec_mixture_ratio')})",
        f"PPO learn         : regen {res['regen_ppo_steps_per_s']:.3g} env steps/s "
        f"(MaskablePPO, 32 cars), CartPole {res['cartpole_ppo_steps_per_s']:.3g} (PPO, 32 "
        f"copies) -> {res['ppo_ratio']:.2f}x",
        f"numba warm-up     : first step {res['jit_first_step_cold_s']:.1f} s compiling, "
        f"{res['jit_first_step_cached_s']:.1f} s from the cache (both include imports)",
        f"DP, paper grid    : {EnvConfig.n_levels} levels x 20 intervals, D = "
        f"{EnvConfig.max_level_step}: {res['dp_paper_s'] * 1e3:.1f} ms"
        f" ({_rounds(res)}) = {res['dp_paper_ratio']:.1f} episodes of "
        f"{res['episode_s'] * 1e3:.2f} ms ({goal(res, 'dp_paper_ratio')}); its cells alone "
        f"(every reachable one, one kernel call) {res['dp_cells_s'] * 1e3:.1f} ms = "
        f"{res['dp_cells_ratio']:.1f} episodes",
        f"DP, no rate limit : {EnvConfig.n_levels} levels x 20 intervals: "
        f"{res['dp_free_s'] * 1e3:.1f} ms = {res['dp_free_ratio']:.1f} episodes",
        f"DP, fine grids    : 500 x 250: {res['fine_500x250_s']:.2f} s, "
        f"{res['fine_500x250_peak_mb']:.0f} MB peak, "
        f"{res['fine_500x250_ns_per_cell']:.2f} ns per K N (2D+1) per round; 2000 x 1000: "
        f"{res['fine_2000x1000_s']:.2f} s, {res['fine_2000x1000_peak_mb']:.0f} MB peak, "
        f"{res['fine_2000x1000_ns_per_cell']:.2f} ns (not growing; "
        f"{goal(res, 'fine_2000x1000_peak_mb')})",
        f"render frame      : {res['render_frame_s'] * 1e3:.0f} ms per rgb_array frame "
        f"(800 x 600; the env's render_fps is 2: one frame per control interval)",
        f"baseline guard    : {res['guard_decision_s'] * 1e3:.1f} ms per decision, no rate "
        f"limit = {res['guard_decision_steps']:.0f} env steps; D = {EnvConfig.max_level_step}: "
        f"{res['guard_limited_decision_s'] * 1e3:.1f} ms = "
        f"{res['guard_limited_decision_steps']:.0f} steps (the paper's control interval: 500 ms)",
    ])


def format_markdown(res: dict[str, float], num_envs: int) -> str:
    """The benchmark as the Markdown table of docs/speed.md.

    Columns: figure, regen, reference, ratio, goal; ``regen bench --markdown`` prints it,
    so the page's table can be regenerated from a run.
    """
    r, ep_ms = res, res["episode_s"] * 1e3
    rows = [
        ("single env step, `gymnasium.make`, paper profile 1 (median)",
         f"{r['regen_step_us']:.1f} µs", f"CartPole {r['cartpole_step_us']:.1f} µs",
         f"{r['single_step_ratio']:.2f}×", goal(r, "single_step_ratio", True)),
        ("single env step, `profile=\"random\"`, resets included (mean)",
         f"{r['regen_random_step_reset_us']:.1f} µs",
         f"CartPole {r['cartpole_step_reset_us']:.1f} µs", f"{r['single_random_ratio']:.2f}×",
         goal(r, "single_random_ratio", True)),
        *((f"native vector env, {num_envs} envs, {what}",
           f"{r[f'regen_vec_{key}_steps_per_s']:.2g} steps/s",
           f"CartPole {r['cartpole_vec_steps_per_s']:.2g} steps/s",
           f"{r[f'vec_{key}_ratio']:.3f}×", goal(r, f"vec_{key}_ratio", True))
          for key, what in (("paper1", "paper profile 1"), ("random", "`profile=\"random\"`"),
                            ("mixture", f"all {len(ALL_FAMILIES)} families mixed"))),
        (f"— the vector env on paper profile 1, {r['threads']:.0f} threads ÷ one thread",
         f"{r['vec_thread_speedup']:.2f}×", "", "",
         "what the cores add; CartPole's vector env runs on one"),
        ("PPO `learn` (MaskablePPO, 32 cars, random profiles; `regen ppo`'s settings)",
         f"{r['regen_ppo_steps_per_s']:.2g} env steps/s",
         f"SB3 PPO on 32 CartPoles {r['cartpole_ppo_steps_per_s']:.2g}", f"{r['ppo_ratio']:.2f}×",
         "—"),
        (f"DP solve, {EnvConfig.n_levels} levels × 20 intervals, D = {EnvConfig.max_level_step}",
         f"{r['dp_paper_s'] * 1e3:.1f} ms ({_rounds(r)})",
         f"one env episode {ep_ms:.2f} ms", f"{r['dp_paper_ratio']:.1f} episodes",
         goal(r, "dp_paper_ratio", True)),
        ("— of which its cells alone (every reachable cell, one kernel call)",
         f"{r['dp_cells_s'] * 1e3:.1f} ms", f"one env episode {ep_ms:.2f} ms",
         f"{r['dp_cells_ratio']:.1f} episodes", "the floor of the row above"),
        ("DP solve, the same without a rate limit", f"{r['dp_free_s'] * 1e3:.1f} ms",
         f"one env episode {ep_ms:.2f} ms", f"{r['dp_free_ratio']:.0f} episodes", "—"),
        *((f"DP, {k} levels × {n} intervals of 10 ms",
           f"{r[f'fine_{k}x{n}_s']:.2f} s, {r[f'fine_{k}x{n}_peak_mb']:.0f} MB peak", "",
           f"{r[f'fine_{k}x{n}_ns_per_cell']:.0f} ns per K·N·(2D+1) per round", target)
          for k, n, target in ((500, 250, ""), (2000, 1000, "not growing; " + goal(
              r, "fine_2000x1000_peak_mb", True)))),
        *((f"baseline guard, one decision ({what}; `max_front` guarded on paper profile 1)",
           f"{r[f'{key}_s'] * 1e3:.1f} ms", "one env step", f"{r[f'{key}_steps']:.0f} steps",
           "inside the 500 ms control interval")
          for key, what in (("guard_decision", "no rate limit"),
                            ("guard_limited_decision", f"D = {EnvConfig.max_level_step}"))),
        ("one `rgb_array` frame, 800 × 600", f"{r['render_frame_s'] * 1e3:.0f} ms", "", "",
         "under the 500 ms a frame stands for at `render_fps` 2"),
        ("first step in a fresh process, numba compiling / cache warm",
         f"{r['jit_first_step_cold_s']:.1f} s / {r['jit_first_step_cached_s']:.1f} s", "", "",
         ""),
    ]
    lines = ["| figure | regen | reference | ratio | goal |", "|---|---|---|---|---|"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])
