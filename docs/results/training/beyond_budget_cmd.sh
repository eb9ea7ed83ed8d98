# issue 11, seventeenth session (2026-12-22): what one more round of unseen crops buys the shipped v10 network, to
# size the compute the mirror criterion would need. Outside the 3 h recipe budget (v10 is already ~3 h 3 min): a probe,
# not a recipe. E1 (ft_e_cmd.sh) asked the same of v7; this arm repeats it on v10 with E1's step:
#   X1: v10's network, 40,000 crops neither v6 nor v10 saw (data_seed 2), 2 ARE epochs at lr 5e-4 -> 5e-5 and
#       1 PLIKS epoch at 1e-4 -> 1e-5 (cosine), everything else as `--config small`.
# Scored at v10's shipped inference (flip test, lambda_beta 30, lambda_theta 3, lambda_J 0.3) on validation and on the
# held-out wide set (no selection is made on either: nothing is shipped from this arm).
set -e
python -m pliks_ref train --config small --out runs/beyond/X1 --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=2 --set lr_pre=5e-4
for s in "--n 256 --seed 10000" "--n 500 --seed 1000"; do
  python -m pliks_ref eval --ckpt runs/beyond/X1/model.pt --set wide $s --modes are,known \
    --w-beta 30 --w-pose 3 --w-joint 0.3 --flip-test on
done
python tools/mirror_breakdown.py runs/beyond/X1/model.pt --n 256 --seed 10000 --flip-test --swap --bodies
