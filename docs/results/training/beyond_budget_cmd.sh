# A further round of unseen crops on the shipped network: outside the 3 h recipe budget, a probe, not a recipe.
# From the shipped weights (data_samples/pliks_small.pt), 40,000 crops neither training step saw (data_seed 2),
# 2 ARE epochs at lr 5e-4 -> 5e-5 and 1 PLIKS epoch at 1e-4 -> 1e-5 (cosine), everything else as `--config small`
# (the shipped step 2). Then scored at the shipped inference (flip test, lambda_beta 30, lambda_theta 3, lambda_J 0.3)
# on the validation set and on the held-out wide set (no selection is made on either), and the mirror breakdown
# (tools/mirror_breakdown.py, present at commit 70a2131). Log: beyond_X1_log.csv. Result: held-out PLIKS-known
# 110.0 -> 107.6 mm, mirror confusion 7.3 -> 6.7 %, for ~42 min more (docs/results/training.md).
set -e
python -m pliks_ref train --config small --out runs/beyond/X1 --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=2 --set lr_pre=5e-4
for s in "--n 256 --seed 10000" "--n 500 --seed 1000"; do
  python -m pliks_ref eval --ckpt runs/beyond/X1/model.pt --set wide $s --modes are,known \
    --w-beta 30 --w-pose 3 --w-joint 0.3 --flip-test on
done
python tools/mirror_breakdown.py runs/beyond/X1/model.pt --n 256 --seed 10000 --flip-test --swap --bodies
