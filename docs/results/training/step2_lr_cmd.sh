# issue 11: v7's step 2 at a higher learning rate. The eighth session found that v6 learns from unseen crops at
# lr 5e-4 (arm D, 2.5x v6's final ARE rate; shipped as v7's step 2) but not at 2e-4 (arm B). This arm asks whether
# the rate is still the lever above 5e-4: the same start (runs/small_v6/model.pt), crops (data_seed 1) and schedule
# as `--config small`, so its cost is v7's; the only difference:
#   L1: the 2 ARE epochs at lr 1e-3 -> 1e-4 (cosine) instead of 5e-4 -> 5e-5.
# Compared on validation (seed 10000) at v7's inference; shipped through tools/ship_checkpoint.py only if it wins there.
set -e
python -m pliks_ref train --config small --out runs/step2_lr/L1 --no-progress --set lr_pre=1e-3
# L1 won on validation and was shipped as v9 (`small` now has lr_pre 1e-3). Keep pushing the lever:
#   L2: the 2 ARE epochs at lr 2e-3 -> 2e-4 (twice v9's), everything else as `--config small`. Started in the twelfth
#       session, stopped inside its first epoch when the session's time ran short (it shared the cores with a
#       clean-clone CI run); measured in the sixteenth session (2026-12-22, float32 on an AMD EPYC Zen 3, alone on
#       the cores): epochs 647 + 645 + 905 s; validation grid best 111.9 mm against v9's 112.9, so shipped as v10
#       (`small` now has lr_pre 2e-3; v9's step 2 is `small_v9`); held-out level with v9 (training.md).
python -m pliks_ref train --config small --out runs/step2_lr/L2 --no-progress --set lr_pre=2e-3
python tools/ship_checkpoint.py runs/step2_lr/L2/model.pt data_samples/pliks_small.pt --config-name small
# L2's open question (sixteenth session's note): is the gain per doubling still there above 2e-3? Measured in the
# seventeenth session (2026-12-22, float32 on an AMD EPYC Zen 3, after arm X1 of beyond_budget_cmd.sh had finished):
#   L3: the 2 ARE epochs at lr 4e-3 -> 4e-4 (twice v10's), everything else as `--config small`.
#       Result: epochs 698 + 652 + 883 s; validation grid best 113.3 mm against v10's 111.9, so not shipped.
python -m pliks_ref train --config small --out runs/step2_lr/L3 --no-progress --set lr_pre=4e-3
