# The hidden-vertex heatmap term (loss_weights["hidden"]; pliks_ref/learn/visibility.py, present at commit 70a2131):
# L_H again, at weight 3, over the vertices that a point z-buffer of the ground-truth mesh calls hidden. One run against
# the first run of ft_e_cmd.sh, its control: the same start (the step-2 network at lr 5e-4, runs/ft_fresh/D/model.pt),
# the same 40,000 unseen crops (data_seed 2) and the same schedule (2 ARE epochs at lr 5e-4 -> 5e-5, 1 PLIKS epoch at
# 1e-4 -> 1e-5). `--config small` here is `small_v7` at commit 70a2131.
# Compared on validation (seed 10000) at that network's inference, with tools/mirror_breakdown.py's visibility rows.
# Log: hidden_H3_log.csv. Result: mirror 6.6 -> 6.3 %, PLIKS-known 111.9 -> 112.7 mm: not kept.
set -e
python -m pliks_ref train --config small --out runs/hidden/H3 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 1.0, "hidden": 3.0}'
