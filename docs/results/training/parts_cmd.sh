# The part-segmentation term (loss_weights["parts"], backbone_kw["parts"] = 24; part_map in
# pliks_ref/learn/visibility.py, present at commit 70a2131) on step 2 at lr 5e-4. Its control is that step's run (the
# last run of ft_fresh_cmd.sh): the same start (small_base's network, runs/small_v6/model.pt; the part head starts at
# its random init), the same 40,000 crops small_base never saw (data_seed 1) and the same schedule (2 ARE epochs at
# lr 5e-4 -> 5e-5, 1 PLIKS epoch at 1e-4 -> 1e-5). `--config small` here is `small_v7` at commit 70a2131.
# The only difference:
#   a 1x1-convolution part head on the backbone's stride-4 features, cross-entropy at weight 1 against the segment of
#   the nearest vertex in each cell (25 classes: background and the 24 segments, left and right apart).
# Compared on validation (seed 10000), with tools/mirror_breakdown.py's rows. Log: parts_DP1_log.csv (its 2 ARE
# epochs; stopped before the PLIKS epoch). Result: mirror 8.3 -> 8.5 % in the loop: not kept.
set -e
python -m pliks_ref train --config small --out runs/parts/DP1 --no-progress \
  --set 'backbone_kw={"width": 24, "stem_width": 16, "modules": [1, 1], "blocks": 2, "kernel": 1, "bf16": true, "depth_range": 1.0, "layout": 256, "parts": 24}' \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 1.0, "parts": 1.0}'
