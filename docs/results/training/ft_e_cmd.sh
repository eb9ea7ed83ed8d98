# Two probes from the step-2 network trained at lr 5e-4 (runs/ft_fresh/D/model.pt from ft_fresh_cmd.sh; the same
# weights as git show cbd1d6c:data_samples/pliks_small.pt), each on 40,000 crops neither training step saw
# (data_seed 2) with that step's schedule (2 ARE epochs at lr 5e-4 -> 5e-5, 1 PLIKS epoch at 1e-4 -> 1e-5), ~35 min:
#   first:  as is                        -- does a further round of unseen crops still help?  (ft_e_E1_log.csv)
#   second: heatmap weight L_H 3 (not 1) -- does a sharper heatmap objective move the left/right confusion?
#                                                                                             (ft_e_E2_log.csv)
# Outside the 3 h recipe budget; compared on validation (seed 10000) at that network's shipped inference (flip and
# 4 px shift test, lambda_beta 30, lambda_theta 3, lambda_J 0.3). `--config small` here is `small_v7` at commit 70a2131.
# Result: the first moved PLIKS-known 113.4 -> 111.9 mm and the mirror rate 6.9 -> 6.6 %; the second scored 112.0 mm
# and 6.4 % against the first.
set -e
python -m pliks_ref train --config small --out runs/ft_e/E1 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2
python -m pliks_ref train --config small --out runs/ft_e/E2 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 3.0}'
