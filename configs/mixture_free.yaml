# regen train without a rate limit on the four training families plus four shift families
# (docs/generalisation.md):
#   regen train --config configs/mixture_free.yaml --out models/mix_free
# Evaluate it as held-out only on the families not listed here (descent, low_mu, noisy, payload).
env:
  max_level_step: null
  profile:
    random:
      families: [ramp_hold, press_release, emergency, creep, staircase, taps, easing, late_press]
