# issue 11: the hidden-vertex heatmap term (loss_weights["hidden"], pliks_ref/learn/visibility.py), measured as two
# fine-tuning arms from the same network, each v7's step-2 schedule (2 ARE epochs at 5e-4, 1 PLIKS epoch at 1e-4) on
# 40,000 crops the network never saw (data_seed 5; small_v8 trained on seeds 0-4):
#   H0: without the term (the control: unseen crops alone move every number, E1 of the ninth session);
#   H3: with the term at weight 3 (L_H once more, three times over, on the vertices the camera does not see).
# Compare on validation at the shipped inference, with tools/mirror_breakdown.py's visibility rows.
INIT=runs/small_v8/model.pt
python -m pliks_ref train --config small --out runs/hidden/H0 --no-progress \
  --set init_from=$INIT --set data_seed=5
python -m pliks_ref train --config small --out runs/hidden/H3 --no-progress \
  --set init_from=$INIT --set data_seed=5 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 1.0, "hidden": 3.0}'
