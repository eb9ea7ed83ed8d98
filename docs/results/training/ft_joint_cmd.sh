# PLIKS's joint-consistency rows in the training loop (TrainConfig.w_joint), at equal steps. Two runs from small_base's
# network (runs/small_data40k/model.pt from small_data40k_cmd.sh; the same weights as git show
# acfa5cd:data_samples/pliks_small.pt), one PLIKS epoch of the 20,000-crop set each (625 steps, lr 5e-5 cosine to
# 5e-6, w_beta 10): w_joint = 0 (the paper's solver in the loop) against w_joint = 0.3 (the shipped inference weight).
# Compared on validation with the inference tools/ship_checkpoint.py chooses for each. `--config small` here is
# `small_v6` at commit 70a2131. Logs: ft_joint_wj0_log.csv, ft_joint_wj0.3_log.csv. Result: PLIKS-known 115.6 (w_joint
# 0) against 115.4 mm (0.3), ARE 129.5 -> 131.7 mm: no lever.
set -e
for wj in 0 0.3; do
  python -m pliks_ref train --config small --out runs/ft_joint/wj$wj --no-progress \
    --set init_from=runs/small_data40k/model.pt --set n_train=20000 --set epochs_pre=0 --set epochs_stab=0 \
    --set epochs_pliks=1 --set lr_pliks=5e-5 --set w_joint=$wj
done
