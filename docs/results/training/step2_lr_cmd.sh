# Step 2's learning rate. Step 2 (small_base's network on 40,000 crops it never saw, data_seed 1: 2 ARE epochs, then
# 1 PLIKS epoch at 1e-4 -> 1e-5) learns from them at lr 5e-4 (ft_fresh_cmd.sh's last run) but not at 2e-4 (its second
# run). Each run below changes only the ARE epochs' rate, from the same start (runs/small_v6/model.pt, small_base's
# weights), crops and schedule, so each costs what step 2 costs. Compared on validation (seed 10000) with
# tools/ship_checkpoint.py's grid.
#   lr 1e-3 -> 1e-4 (step2_lr_L1_log.csv); `--config small` here is `small_v7` at commit 70a2131.
#   Result: PLIKS-known 113.4 -> 112.9 mm.
set -e
python -m pliks_ref train --config small --out runs/step2_lr/L1 --no-progress --set lr_pre=1e-3
#   lr 2e-3 -> 2e-4 (step2_lr_L2_log.csv), in float32 on an AMD EPYC Zen 3, alone on the cores; `--config small` here
#   is `small_v9` at commit 70a2131, and with this override it equals that commit's `small`, the shipped step 2.
#   Result: epochs 647 + 645 + 905 s; validation grid best 111.9 mm against 112.9 at 1e-3: shipped (the last line
#   below); on the held-out sets level with the 1e-3 network within every standard error.
python -m pliks_ref train --config small --out runs/step2_lr/L2 --no-progress --set lr_pre=2e-3
python tools/ship_checkpoint.py runs/step2_lr/L2/model.pt data_samples/pliks_small.pt --config-name small
#   lr 4e-3 -> 4e-4 (step2_lr_L3_log.csv), in float32 on an AMD EPYC Zen 3; `--config small` is that of commit 70a2131.
#   Result: epochs 698 + 652 + 883 s; validation grid best 113.3 mm against 111.9: not kept.
python -m pliks_ref train --config small --out runs/step2_lr/L3 --no-progress --set lr_pre=4e-3
