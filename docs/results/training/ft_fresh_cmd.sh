# Does small_base's network still learn from crops it never saw? Fine-tunes from its weights on 40,000 new crops
# (data_seed 1; it trained on data_seed 0). At commit 70a2131, `--config small` here is `small_v6` (= small_base), and
# init_from needs small_base's weights at data_samples/pliks_small.pt (git show acfa5cd:data_samples/pliks_small.pt).
#   A: 1 PLIKS epoch (1,250 steps, lr 1e-4 cosine to 1e-5, w_beta 10), ~14 min (ft_fresh_A_log.csv)
#   B: 1 ARE epoch at small_base's final ARE rate (2e-4 -> 2e-5), then the same PLIKS epoch, ~22 min (ft_fresh_B_log.csv)
# Compared on validation (seed 10000) at small_base's shipped inference. Result: PLIKS-known 115.3 -> 115.7 / 115.3 mm.
set -e
python -m pliks_ref train --config small --out runs/ft_fresh/A --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=1 --set epochs_pre=0 --set epochs_stab=0 \
  --set epochs_pliks=1 --set lr_pliks=1e-4
python -m pliks_ref train --config small --out runs/ft_fresh/B --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=1 --set epochs_pre=1 --set lr_pre=2e-4 \
  --set epochs_stab=0 --set epochs_pliks=1 --set lr_pliks=1e-4
# D: the same unseen crops at a higher rate: 2 ARE epochs at lr 5e-4 (2.5x small_base's final ARE rate) -> 5e-5,
# then the PLIKS epoch (ft_fresh_D_log.csv). Result: PLIKS-known 115.3 -> 113.4 mm. This is step 2 at lr 5e-4; the
# shipped step 2 is the same at lr 2e-3 (step2_lr_cmd.sh).
python -m pliks_ref train --config small --out runs/ft_fresh/D --no-progress \
  --set init_from=data_samples/pliks_small.pt --set data_seed=1 --set epochs_pre=2 --set lr_pre=5e-4 \
  --set epochs_stab=0 --set epochs_pliks=1 --set lr_pliks=1e-4
