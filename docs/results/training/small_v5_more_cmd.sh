# Longer training at the capacity of small_w24_cmd.sh's network (not a shippable recipe: ~2.4 h + ~55 min > 3 h).
# That network (runs/small_w24/model.pt; the same weights as git show e034d77:data_samples/pliks_small.pt) trained on:
# 6 more ARE epochs at 5e-4 -> 5e-5 (cosine), 1 stabilisation, 2 PLIKS. `--config small` here is `small_v5` at commit
# 70a2131. Log: small_v5_more_log.csv.
python -m pliks_ref train --config small --out runs/small_v5_more --no-progress \
  --set init_from=runs/small_w24/model.pt --set epochs_pre=6 --set lr_pre=5e-4
