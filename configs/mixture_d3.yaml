# regen train on the four training families plus four shift families (docs/generalisation.md):
#   regen train --config configs/mixture_d3.yaml --out models/mix_d3
# Evaluate it as held-out only on the families not listed here (descent, low_mu, noisy, payload).
env:
  profile:
    random:
      families: [ramp_hold, press_release, emergency, creep, staircase, taps, easing, late_press]
