r"""Write a hand-built set of light holds, unlike any family the generator draws.

48 profiles of 20 s: the pedal reaches 6, 10, 14 or 20 mm in 1 s and stays there, from 15,
25 or 35 m/s, on grades of 0, -0.04, -0.08 and +0.03 rad, with mu drawn from 0.3, 0.6 and
0.9. Every other profile adds a tremor of 0.6 mm std (white noise smoothed over 0.5 s,
sampled every 0.1 s) once the pedal has arrived. Each profile's ``family`` is its stroke
(``hold_10mm``), so ``regen evaluate`` reports the strokes apart. docs/generalisation.md
(twelfth round) evaluates the hold planner on it:

    python scripts/make_hand_holds.py hand_holds.json
    regen evaluate --profiles hand_holds.json --models models/d3 --agents \
        dp,fixed_beta,max_front,predictive,bc_rollout
"""

from __future__ import annotations

import sys

import numpy as np

from regen_env.profiles import Profile, save_profiles

SEED = 77
DURATION_S, SAMPLE_S, PRESS_S = 20.0, 0.1, 1.0
TREMOR_MM = 0.6
SMOOTHING_SAMPLES = 5  # 0.5 s at SAMPLE_S


def hand_holds(seed: int = SEED) -> list[Profile]:
    """The 48 profiles (module doc)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, DURATION_S + 1e-9, SAMPLE_S)
    profiles = []
    for v0 in (15.0, 25.0, 35.0):
        for grade in (0.0, -0.04, -0.08, 0.03):
            for stroke in (6.0, 10.0, 14.0, 20.0):
                i = len(profiles)
                mu = float(rng.choice([0.3, 0.6, 0.9]))
                pedal = np.minimum(t / PRESS_S, 1.0) * stroke
                if i % 2:
                    white = rng.normal(0.0, 1.0, t.size + SMOOTHING_SAMPLES - 1)
                    noise = np.convolve(white, np.ones(SMOOTHING_SAMPLES) / SMOOTHING_SAMPLES,
                                        "valid")
                    pedal = np.clip(pedal + TREMOR_MM * noise / noise.std() * (t > PRESS_S),
                                    0.0, 80.0)
                profiles.append(Profile(f"hold_{i}", t, pedal, v0_mps=v0, mu=mu,
                                        grade_rad=grade, family=f"hold_{int(stroke)}mm"))
    return profiles


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/make_hand_holds.py OUT.json")
    save_profiles(sys.argv[1], hand_holds())
    print(f"wrote {len(hand_holds())} profiles to {sys.argv[1]}")
