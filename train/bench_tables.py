"""``regen bench``'s tables: its figures as text, and as the Markdown table of docs/speed.md.

Both take the figures :func:`train.bench.run_bench` returns and state each row's goal.
"""

from __future__ import annotations

from regen_env.config import EnvConfig
from regen_env.profiles import ALL_FAMILIES


def format_bench(res: dict[str, float], num_envs: int) -> str:
    """The benchmark table as text."""
    return "\n".join([
        f"single env step   : regen {res['regen_step_us']:.1f} us, CartPole "
        f"{res['cartpole_step_us']:.1f} us -> {res['single_step_ratio']:.2f}x CartPole "
        "(goal <= 2.0x)",
        f"vector, {num_envs} envs  : CartPole {res['cartpole_vec_steps_per_s']:.3g} steps/s; "
        f"regen paper profile {res['regen_vec_paper1_steps_per_s']:.3g} steps/s "
        f"({res['vec_paper1_ratio']:.3f}x; goal >= 0.15x), random profiles "
        f"{res['regen_vec_random_steps_per_s']:.3g} steps/s ({res['vec_random_ratio']:.3f}x; "
        "goal >= 0.10x)",
        f"single env, random: {res['regen_random_step_reset_us']:.1f} us per step, resets "
        f"included, CartPole {res['cartpole_step_reset_us']:.1f} us -> "
        f"{res['single_random_ratio']:.2f}x CartPole (goal <= 2.0x)",
        f"vector, mixture   : all {len(ALL_FAMILIES)} families "
        f"{res['regen_vec_mixture_steps_per_s']:.3g} steps/s "
        f"({res['vec_mixture_ratio']:.3f}x CartPole's vector env; goal >= 0.10x)",
        f"PPO learn         : regen {res['regen_ppo_steps_per_s']:.3g} env steps/s "
        f"(MaskablePPO, 32 cars), CartPole {res['cartpole_ppo_steps_per_s']:.3g} (PPO, 32 "
        f"copies) -> {res['ppo_ratio']:.2f}x",
        f"numba warm-up     : first step {res['jit_first_step_cold_s']:.1f} s compiling, "
        f"{res['jit_first_step_cached_s']:.1f} s from the cache (both include imports)",
        f"DP, paper grid    : {EnvConfig.n_levels} levels x 20 intervals, D = "
        f"{EnvConfig.max_level_step}: {res['dp_paper_s'] * 1e3:.1f} ms"
        f" ({res['dp_paper_iterations']:.0f} rounds) = {res['dp_paper_ratio']:.1f} episodes of "
        f"{res['episode_s'] * 1e3:.2f} ms (goal <= 5); its cells alone (every reachable "
        f"one, one kernel call) {res['dp_cells_s'] * 1e3:.1f} ms = "
        f"{res['dp_cells_ratio']:.1f} episodes",
        f"DP, no rate limit : {EnvConfig.n_levels} levels x 20 intervals: "
        f"{res['dp_free_s'] * 1e3:.1f} ms = {res['dp_free_ratio']:.1f} episodes",
        f"DP, fine grids    : 500 x 250: {res['fine_500x250_s']:.2f} s, "
        f"{res['fine_500x250_peak_mb']:.0f} MB peak, "
        f"{res['fine_500x250_ns_per_cell']:.2f} ns per K N (2D+1) per round; 2000 x 1000: "
        f"{res['fine_2000x1000_s']:.2f} s, {res['fine_2000x1000_peak_mb']:.0f} MB peak, "
        f"{res['fine_2000x1000_ns_per_cell']:.2f} ns (goal: not growing; < 200 MB)",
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
         f"{r['single_step_ratio']:.2f}×", "≤ 2.0×"),
        ("single env step, `profile=\"random\"`, resets included (mean)",
         f"{r['regen_random_step_reset_us']:.1f} µs",
         f"CartPole {r['cartpole_step_reset_us']:.1f} µs", f"{r['single_random_ratio']:.2f}×",
         "≤ 2.0×"),
        *((f"native vector env, {num_envs} envs, {what}",
           f"{r[f'regen_vec_{key}_steps_per_s']:.2g} steps/s",
           f"CartPole {r['cartpole_vec_steps_per_s']:.2g} steps/s",
           f"{r[f'vec_{key}_ratio']:.3f}×", goal)
          for key, what, goal in (("paper1", "paper profile 1", "≥ 0.15×"),
                                  ("random", "`profile=\"random\"`", "≥ 0.10×"),
                                  ("mixture", f"all {len(ALL_FAMILIES)} families mixed",
                                   "≥ 0.10×"))),
        ("PPO `learn` (MaskablePPO, 32 cars, random profiles; `regen ppo`'s settings)",
         f"{r['regen_ppo_steps_per_s']:.2g} env steps/s",
         f"SB3 PPO on 32 CartPoles {r['cartpole_ppo_steps_per_s']:.2g}", f"{r['ppo_ratio']:.2f}×",
         "—"),
        (f"DP solve, {EnvConfig.n_levels} levels × 20 intervals, D = {EnvConfig.max_level_step}",
         f"{r['dp_paper_s'] * 1e3:.1f} ms ({r['dp_paper_iterations']:.0f} rounds)",
         f"one env episode {ep_ms:.2f} ms", f"{r['dp_paper_ratio']:.1f} episodes", "≤ 5"),
        ("— of which its cells alone (every reachable cell, one kernel call)",
         f"{r['dp_cells_s'] * 1e3:.1f} ms", f"one env episode {ep_ms:.2f} ms",
         f"{r['dp_cells_ratio']:.1f} episodes", "the floor of the row above"),
        ("DP solve, the same without a rate limit", f"{r['dp_free_s'] * 1e3:.1f} ms",
         f"one env episode {ep_ms:.2f} ms", f"{r['dp_free_ratio']:.0f} episodes", "—"),
        *((f"DP, {k} levels × {n} intervals of 10 ms",
           f"{r[f'fine_{k}x{n}_s']:.2f} s, {r[f'fine_{k}x{n}_peak_mb']:.0f} MB peak", "",
           f"{r[f'fine_{k}x{n}_ns_per_cell']:.0f} ns per K·N·(2D+1) per round", goal)
          for k, n, goal in ((500, 250, ""), (2000, 1000, "not growing; < 200 MB"))),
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
