# regen train on the generator's four default families only (the default before
# 2026-12-15, which trains on train.pipeline.TRAINING_FAMILIES), e.g. to reproduce the
# first rounds of docs/generalisation.md:
#   regen train --config configs/four_families.yaml --out models/four
env:
  profile: random
