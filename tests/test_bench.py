"""regen bench's tables (train.bench_tables): docs/speed.md's Markdown from a run's figures.

The benchmark itself is not run here (speed lives in ``regen bench``, never in a test).
"""

from __future__ import annotations

import pytest

from train.bench_tables import format_bench, format_markdown, goal, goal_met

FIGURES = {
    "regen_step_us": 11.0, "cartpole_step_us": 5.5, "single_step_ratio": 2.0,
    "regen_random_step_reset_us": 17.4, "cartpole_step_reset_us": 5.8,
    "single_random_ratio": 3.0, "cartpole_vec_steps_per_s": 5.6e6,
    "regen_vec_paper1_steps_per_s": 5.1e5, "vec_paper1_ratio": 0.0911,
    "regen_vec_random_steps_per_s": 1.5e5, "vec_random_ratio": 0.0268,
    "regen_vec_mixture_steps_per_s": 1.4e5, "vec_mixture_ratio": 0.025,
    "threads": 2.0, "vec_thread_speedup": 1.456,
    "regen_ppo_steps_per_s": 9.4e3, "cartpole_ppo_steps_per_s": 2.1e4, "ppo_ratio": 0.45,
    "dp_paper_s": 2.1e-3, "dp_paper_iterations": 1.0, "episode_s": 2.3e-4,
    "dp_paper_ratio": 9.13, "dp_free_s": 4.2e-2, "dp_free_ratio": 182.6,
    "dp_cells_s": 1.3e-3, "dp_cells_ratio": 5.65,
    "fine_500x250_s": 0.35, "fine_500x250_peak_mb": 19.0, "fine_500x250_ns_per_cell": 44.0,
    "fine_2000x1000_s": 3.08, "fine_2000x1000_peak_mb": 129.0,
    "fine_2000x1000_ns_per_cell": 37.0, "guard_decision_s": 0.0147,
    "guard_decision_steps": 1340.0, "guard_limited_decision_s": 0.0061,
    "guard_limited_decision_steps": 555.0, "render_frame_s": 0.08,
    "jit_first_step_cold_s": 11.1, "jit_first_step_cached_s": 0.4,
}


def test_markdown_table_has_every_figure_with_its_goal() -> None:
    table = format_markdown(FIGURES, 256).splitlines()
    assert table[0] == "| figure | regen | reference | ratio | goal |"
    rows = [line.split(" | ") for line in table[2:]]
    assert len(rows) == 16 and all(len(row) == 5 for row in rows)
    by_figure = {row[0].removeprefix("| "): row[1:] for row in rows}
    single = by_figure["single env step, `gymnasium.make`, paper profile 1 (median)"]
    assert single == ["11.0 µs", "CartPole 5.5 µs", "2.00×", "≤ 2.0×: met |"]
    random_vec = by_figure["native vector env, 256 envs, `profile=\"random\"`"]
    assert random_vec[2:] == ["0.027×", "≥ 0.10×: **not met** |"]
    threads = by_figure["— the vector env on paper profile 1, 2 threads ÷ one thread"]
    assert threads[:3] == ["1.46×", "", ""]
    dp = by_figure["DP solve, 225 levels × 20 intervals, D = 3"]
    assert dp == ["2.1 ms (1 round)", "one env episode 0.23 ms", "9.1 episodes",
                  "≤ 5 episodes: **not met** |"]
    cells = by_figure["— of which its cells alone (every reachable cell, one kernel call)"]
    assert cells[:3] == ["1.3 ms", "one env episode 0.23 ms", "5.7 episodes"]
    guard = by_figure["baseline guard, one decision (D = 3; `max_front` guarded on paper "
                      "profile 1)"]
    assert guard[:3] == ["6.1 ms", "one env step", "555 steps"]


def test_text_table_reads_the_same_figures() -> None:
    text = format_bench(FIGURES, 256)
    assert "2.00x CartPole (goal <= 2.0x: met)" in text
    assert "(0.027x; goal >= 0.10x: NOT met)" in text
    assert "129 MB peak, 37.00 ns (not growing; goal < 200 MB: met)" in text
    assert "D = 3: 6.1 ms = 555 steps" in text
    assert "2 threads 1.46x the steps per second of one" in text
    assert "its cells alone (every reachable one, one kernel call) 1.3 ms = 5.7 episodes" in text


@pytest.mark.parametrize(("key", "value", "met"), [
    ("single_step_ratio", 2.0, True), ("single_step_ratio", 2.01, False),
    ("vec_paper1_ratio", 0.15, True), ("vec_paper1_ratio", 0.149, False),
    ("dp_paper_ratio", 5.0, True), ("dp_paper_ratio", 5.1, False),
    ("fine_2000x1000_peak_mb", 199.9, True), ("fine_2000x1000_peak_mb", 200.0, False),
])
def test_goal_verdicts_at_the_bounds(key: str, value: float, met: bool) -> None:
    assert goal_met({**FIGURES, key: value}, key) is met
    assert goal({**FIGURES, key: value}, key).endswith(": met" if met else ": NOT met")
