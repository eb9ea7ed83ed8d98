# The capacity lever: one run from scratch of a 3.7x larger backbone (HRNet w24, 2 blocks per branch), the whole
# budget on one schedule (a chain of three fine-tuning runs spent ~96 of its 178 min in 3 stabilisation + 5 PLIKS
# epochs). `small_v3` with these overrides is `small_v5` at commit 70a2131. Log: small_w24_log.csv.
python -m pliks_ref train --config small_v3 --out runs/small_w24 --no-progress \
  --set 'backbone_kw={"width": 24, "stem_width": 16, "modules": [1, 1], "blocks": 2, "kernel": 1, "bf16": true, "depth_range": 1.0, "layout": 256}' \
  --set init_from= --set epochs_pre=26 --set epochs_stab=1 --set epochs_pliks=2 --set lr_pre=2e-3 --set lr_pliks=2e-4
