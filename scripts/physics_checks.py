"""The physics studies behind docs/model.md and docs/dp.md, re-runnable.

    .venv/bin/python scripts/physics_checks.py sinks        # sinks that fall, energy gained
    .venv/bin/python scripts/physics_checks.py sinks-families  # the same, per family
    .venv/bin/python scripts/physics_checks.py emergency    # 80 mm stops at the grip limit
    .venv/bin/python scripts/physics_checks.py halving      # substep halving near the limit
    .venv/bin/python scripts/physics_checks.py halving-families  # the same, per family
    .venv/bin/python scripts/physics_checks.py dp-curves    # the DP against rivals in curves
    .venv/bin/python scripts/physics_checks.py dp-families  # the same, on each family

Each prints a table; the seeds are fixed, so the numbers in the docs come back exactly.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dp_expert.baselines import FixedBeta, controller_plan, greedy_plan, replay
from dp_expert.dp import DPSolver
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.overrides import with_overrides
from regen_env.params import get_preset
from regen_env.profiles import Profile, random_profile
from regen_env.profiles.families import FAMILY_SPECS
from regen_env.profiles.generator import ALL_FAMILIES

SINKS = list(range(2, 16))
NAMES = list(K.LEDGER_KEYS) + list(K.LEDGER_DETAIL_KEYS)


def _fuzz_profiles(rng: np.random.Generator, n: int, steer: bool,
                   family: str | None = None) -> list[Profile]:
    out = []
    for i in range(n):
        p = random_profile(np.random.default_rng([int(rng.integers(1 << 30)), i]),
                           family=family)
        kw = {"v0_mps": float(rng.uniform(2, 50)), "mu": float(rng.uniform(0.2, 1.2)),
              "grade_rad": float(rng.uniform(-0.15, 0.15)),
              "load_kg": float(rng.uniform(0, 500))}
        s = None
        if steer:
            a0, a1 = rng.uniform(-0.45, 0.45, 2) * rng.choice([0.05, 0.2, 1.0])
            s = np.interp(p.t_s, [p.t_s[0], p.t_s[-1]], [a0, a1])
        if family is not None:  # the family's own conditions (low mu, descent, payload) stay
            kw.update({k: float(getattr(p, k)) for k in FAMILY_SPECS[family].redraw})
        if p.mu_points is not None:  # the ice patch keeps its changing grip
            del kw["mu"]
        out.append(Profile(f"f{i}", p.t_s, p.pedal_mm, steer_rad=s, mu_points=p.mu_points,
                           **kw))
    return out


def _sink_falls(rng: np.random.Generator, d: int | None, profs: list[Profile],
                worst: np.ndarray) -> tuple[int, int]:
    """Episodes of ``profs`` at random levels: (how many had a sink fall, gained energy).

    ``worst`` (N_LEDGER,) is lowered in place to each sink's largest fall in a step.
    """
    model = VehicleModel(get_preset("paper"), 225, d)
    n = len(profs)
    b = model.new_batch(n, max(p.t_s.size for p in profs))
    for i, p in enumerate(profs):
        model.load(b, i, p)
    prev = np.zeros((n, K.N_LEDGER))
    bad = np.zeros(n, bool)
    for _ in range(400):
        b.command[:] = (rng.integers(0, 225, n) if rng.random() < 0.7
                        else rng.choice([0, 224]))
        model.step(b)
        led = b.out[:, K.O_LEDGER:]
        step = led - prev
        bad |= (step[:, SINKS] < -1e-9).any(axis=1)
        worst[SINKS] = np.minimum(worst[SINKS], step[:, SINKS].min(axis=0))
        prev = led.copy()
        if np.all((b.out[:, K.O_STOPPED] > 0) | (b.out[:, K.O_TRUNC] > 0)):
            break
    return int(bad.sum()), int(np.sum(led[:, 0] + led[:, 1] < -1e-6))


def _report_falls(label: str, total: int, fell: int, gained: int, worst: np.ndarray) -> None:
    falls = {NAMES[c]: f"{worst[c]:.3g} kJ" for c in SINKS if worst[c] < -1e-9}
    print(f"{label}: {total} episodes, {fell} with a sink falling in a step (by more than "
          f"1e-9 kJ), {gained} that gained energy; worst falls: {falls or 'none'}")


def sinks(seeds: int = 8, per_seed: int = 256) -> None:
    """Random episodes (random levels, random conditions): steps where a sink fell."""
    for steer in (False, True):
        fell = gained = total = 0
        worst = np.zeros(K.N_LEDGER)
        for seed in range(seeds):
            for d in (None, 3):
                rng = np.random.default_rng(seed)
                f, g = _sink_falls(rng, d, _fuzz_profiles(rng, per_seed, steer), worst)
                fell, gained, total = fell + f, gained + g, total + per_seed
        _report_falls("steering" if steer else "straight", total, fell, gained, worst)


def sinks_families(per: int = 64) -> None:
    """The sinks study on ``per`` profiles of each family, in both settings.

    Each profile keeps its family's pedal shape, and its own μ, grade or payload where the
    family draws them; with steering or not.
    """
    for family in ALL_FAMILIES:
        for steer in (False, True):
            fell = gained = 0
            worst = np.zeros(K.N_LEDGER)
            for d in (None, 3):
                rng = np.random.default_rng([77, ALL_FAMILIES.index(family)])
                f, g = _sink_falls(rng, d, _fuzz_profiles(rng, per, steer, family), worst)
                fell, gained = fell + f, gained + g
            _report_falls(f"{family}, {'steering' if steer else 'straight'}", 2 * per, fell,
                          gained, worst)


def emergency() -> None:
    """80 mm from 28 m/s: deceleration, tire slip and the wheels' slips, by friction."""
    print("mu   level  decel/(mu g)  tire slip/KE  deepest slip f/r  ABS active  demand met")
    for mu in (0.3, 0.6, 0.9, 1.2):
        for level in (0, 224):
            model = VehicleModel(get_preset("paper"), 225, None)
            prof = Profile("e", np.array([0.0, 30.0]), np.array([80.0, 80.0]), v0_mps=28.0,
                           mu=mu)
            b = model.new_batch(1, 2)
            model.load(b, 0, prof)
            trace = model.new_trace(1, 5000)
            ke0, met = b.state[0, K.S_KE0], []
            while not (b.out[0, K.O_STOPPED] or b.out[0, K.O_TRUNC]):
                b.command[0] = level
                model.step(b, trace)
                met.append(b.out[0, K.O_DEMAND_MET])
            rows = trace.of(0)
            t, slip = b.state[0, K.S_T], b.out[0, K.O_LEDGER + 8] * 1e3 / ke0
            print(f"{mu:.1f}  {level:5d}  {28.0 / t / (mu * 9.81):12.3f}  {slip:12.3f}  "
                  f"{rows[:, K.T_SLIP_F].min():7.3f}/{rows[:, K.T_SLIP_R].min():.3f}  "
                  f"{rows[:, K.T_ABS].mean():10.2f}  {np.mean(met):10.3f}")


HALVINGS = ((0.1, 0.05), (0.0625, 0.03125), (0.05, 0.025), (0.025, 0.0125))
"""(substep, half) pairs [s]: the default 50 ms, and the coarser substeps it was chosen over."""


def halving() -> None:
    """Battery energy change when the substep halves, from 100, 62.5, 50 and 25 ms."""
    rng = np.random.default_rng(2)
    sets = {
        "near the limit (0.5 mu < z < mu)": [p for p in (random_profile(
            np.random.default_rng([2, i]), family=f) for f in ("ramp_hold", "press_release")
            for i in range(12)) if 0.5 * p.mu < K.braking_intensity(p.pedal_mm.max()) < p.mu],
        "emergency": [random_profile(np.random.default_rng([9, i]), family="emergency")
                      for i in range(8)],
    }
    substeps = sorted({s for pair in HALVINGS for s in pair}, reverse=True)
    for name, profs in sets.items():
        for d in (3, None):
            cmd = rng.integers(0, 225, (40, len(profs)))
            energy = {sub: _battery_after(profs, d, sub, cmd) for sub in substeps}
            worst = {(a, b): np.max(np.abs(energy[a] / energy[b] - 1)) for a, b in HALVINGS}
            changes = ", ".join(f"{1e3 * a:g}->{1e3 * b:g} ms {100 * w:.3f} %"
                                for (a, b), w in worst.items())
            print(f"{name}, D = {d}: {len(profs)} profiles, worst change {changes}")


def halving_families(n: int = 24) -> None:
    """Battery energy change when the substep halves from 50 and from 25 ms, per family.

    ``n`` profiles of each generator family (seeds [5, i]), 80 random levels per profile
    (uniform over the 225, a new one every interval: harsher than any agent; 40 s, longer
    than any drawn episode), with D = 3 and without a rate limit.
    """
    for fam in ALL_FAMILIES:
        profs = [random_profile(np.random.default_rng([5, i]), family=fam) for i in range(n)]
        for d in (3, None):
            cmd = np.random.default_rng(1).integers(0, 225, (80, n))
            e50, e25, e12 = (_battery_after(profs, d, sub, cmd) for sub in (0.05, 0.025, 0.0125))
            coarse, fine = np.abs(e50 / e25 - 1), np.abs(e25 / e12 - 1)
            print(f"{fam:14s} D = {d}: 50->25 ms worst {100 * coarse.max():.3f} % (median "
                  f"{100 * np.median(coarse):.4f} %), 25->12.5 ms worst {100 * fine.max():.3f} %")


def _battery_after(profs: list[Profile], d: int | None, sub: float,
                   cmd: np.ndarray) -> np.ndarray:
    """Battery energy [kJ] of each profile after the ``cmd.shape[0]`` commanded steps."""
    model = VehicleModel(with_overrides(get_preset("paper"), {"sim.substep_s": sub}), 225, d)
    b = model.new_batch(len(profs), max(p.t_s.size for p in profs))
    for i, p in enumerate(profs):
        model.load(b, i, p)
    for k in range(cmd.shape[0]):
        b.command[:] = cmd[k]
        model.step(b)
    return b.out[:, K.O_LEDGER + 2].copy()


def dp_curves(n: int = 24) -> None:
    """The DP against constant levels, fixed beta and greedy when braking in a curve."""
    for d in (None, 3):
        rng = np.random.default_rng(0)
        model = VehicleModel(get_preset("paper"), 225, d)
        solver = DPSolver(model)
        dominated = beaten = 0
        for i in range(n):
            v0, steer, mu = rng.uniform(16, 24), rng.uniform(0.03, 0.08), rng.uniform(0.3, 1)
            t = np.linspace(0, 8, 17)
            ramp = np.clip(t / rng.uniform(1, 4), 0, 1)
            p = Profile(f"curve{i}", t, 18 * ramp, v0_mps=v0, mu=mu, steer_rad=steer * ramp)
            was_dominated, was_beaten = _dp_against_rivals(model, solver, p)
            dominated += was_dominated
            beaten += was_beaten
        print(f"D = {d}: {n} curves, DP dominated (restarted from a rival) on {dominated}, "
              f"beaten by a rival or baseline after that on {beaten}")


def _dp_against_rivals(model: VehicleModel, solver: DPSolver, p: Profile) -> tuple[bool, bool]:
    """(The DP restarted from a rival, a rival still stores more than the DP) on ``p``.

    The rivals: constant levels 0, 112 and 224, fixed beta and greedy.
    """
    res = solver.solve(p)
    rivals = [controller_plan(model, p, lambda o, lv=lv: lv) for lv in (0, 112, 224)]
    rivals += [controller_plan(model, p, FixedBeta(model)), greedy_plan(model, p)]
    best = max(float(replay(model, p, r)[1].sum()) for r in rivals)
    return bool(res.dominated), bool(best > res.predicted_j * (1 + 1e-9))


def dp_families(n: int = 6) -> None:
    """The DP against constant levels, fixed beta and greedy on each generator family."""
    for d in (3, None):
        model = VehicleModel(get_preset("paper"), 225, d)
        solver = DPSolver(model)
        for family in ALL_FAMILIES:
            dominated = beaten = 0
            for i in range(n):
                p = random_profile(np.random.default_rng([31, i]), family=family)
                was_dominated, was_beaten = _dp_against_rivals(model, solver, p)
                dominated += was_dominated
                beaten += was_beaten
            print(f"D = {d}, {family}: {n} profiles, DP dominated (restarted from a rival) on "
                  f"{dominated}, beaten by a rival or baseline after that on {beaten}")


def main() -> None:
    """Run one study by name."""
    studies = {"sinks": sinks, "sinks-families": sinks_families, "emergency": emergency,
               "halving": halving, "halving-families": halving_families,
               "dp-curves": dp_curves, "dp-families": dp_families}
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", choices=sorted(studies))
    studies[parser.parse_args().study]()


if __name__ == "__main__":
    sys.exit(main())
