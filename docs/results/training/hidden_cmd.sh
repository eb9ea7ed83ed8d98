# issue 11: the hidden-vertex heatmap term (loss_weights["hidden"], pliks_ref/learn/visibility.py), measured as one
# fine-tuning arm against the ninth session's E1 (docs/results/training/ft_e_cmd.sh), its control: the same start
# (v7's network, runs/ft_fresh/D/model.pt), the same 40,000 unseen crops (data_seed 2) and the same schedule (v7's
# step 2: 2 ARE epochs at lr 5e-4 -> 5e-5, 1 PLIKS epoch at 1e-4 -> 1e-5). The only difference:
#   H3: the term at weight 3 (L_H once more, three times over, on the vertices the point z-buffer calls hidden).
# Compared on validation (seed 10000) at v7's inference, with tools/mirror_breakdown.py's visibility rows.
set -e
python -m pliks_ref train --config small --out runs/hidden/H3 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 1.0, "hidden": 3.0}'
