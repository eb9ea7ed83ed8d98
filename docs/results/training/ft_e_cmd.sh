# issue 11, session 9: after shipping v7 (= v6 + arm D). Two probes from v7's network on 40,000 crops neither v6 nor
# D saw (data_seed 2), each v7's step-2 recipe (2 ARE epochs lr 5e-4 -> 5e-5, 1 PLIKS epoch lr 1e-4 -> 1e-5), ~35 min:
#   E1: as is                         -- does a second round of unseen crops still help (for the next recipe)?
#   E2: heatmap weight L_H 3 (not 1)  -- does a sharper heatmap objective move the left/right confusion?
# Outside the 3 h recipe budget (v7 is already ~3 h): probes, compared on validation (seed 10000) at v7's inference.
set -e
python -m pliks_ref train --config small --out runs/ft_e/E1 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2
python -m pliks_ref train --config small --out runs/ft_e/E2 --no-progress \
  --set init_from=runs/ft_fresh/D/model.pt --set data_seed=2 \
  --set 'loss_weights={"pose": 1.0, "betas": 0.05, "j2d": 4.0, "j3d": 8.0, "mesh": 4.0, "heatmap": 3.0}'
