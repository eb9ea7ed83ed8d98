# An extra L1 weight on the vertex depths (loss_weights["depth"] = 4, so the depths weigh 4x what L_M alone gives
# them; the term is present at commit 70a2131), otherwise the second run of ft_fresh_cmd.sh: from small_base's network,
# 40,000 unseen crops of data_seed 1, 1 ARE epoch at lr 2e-4, then 1 PLIKS epoch at lr 1e-4. Why: ARE with the true
# depths is ~35 % better than with the network's.
# At commit 70a2131, `--config small` here is `small_v6` (= small_base), and init_from needs small_base's weights at
# data_samples/pliks_small.pt (git show acfa5cd:data_samples/pliks_small.pt). Log: ft_depth_C_log.csv.
# Result: median depth error 66.2 -> 65.9 mm, PLIKS-known 115.2 against 115.3 mm for its control: not kept.
set -e
python -m pliks_ref train --config small --out runs/ft_depth/C --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=1 --set epochs_pre=1 --set lr_pre=2e-4 \
  --set epochs_stab=0 --set epochs_pliks=1 --set lr_pliks=1e-4 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 1.0, "depth": 4.0}'
