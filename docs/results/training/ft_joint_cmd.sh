# issue 11, session 7: PLIKS's joint-consistency rows in the training loop (TrainConfig.w_joint), one lever at equal steps.
# Two arms from the same init (the 40k run's final network), one PLIKS epoch of the 20,000-image cache each (625 steps,
# lr 5e-5 cosine to 5e-6, w_beta 10): w_joint = 0 (the paper's solver in the loop) against w_joint = 0.3 (the shipped
# inference weight). Compared on validation with the inference ship_checkpoint.py chooses for each.
set -e
for wj in 0 0.3; do
  python -m pliks_ref train --config small --out runs/ft_joint/wj$wj --no-progress \
    --set init_from=runs/small_data40k/model.pt --set n_train=20000 --set epochs_pre=0 --set epochs_stab=0 \
    --set epochs_pliks=1 --set lr_pliks=5e-5 --set w_joint=$wj
done
