# The global-context layer against the left/right confusion: one zero-initialised self-attention layer
# (pliks_ref.learn.models.context.GlobalContext, present at commit 70a2131; 4 heads, 37,728 parameters) over the
# 8x8 cells of HRNet's coarsest branch (96 channels at stride 16), so that every cell reads every other. It is the
# identity at init, so a run starts from its init network's output exactly, and it runs in float32 even inside the
# backbone's bf16 autocast (its small matmuls are ~10x slower in CPU bf16).
# First run (log context_GC1_log.csv): step 2 at lr 1e-3 with the layer; `--config small` here is the recipe named
# `small_v9` at commit 70a2131. Its control is step2_lr_L1_log.csv. Compared on validation (seed 10000).
set -e
python -m pliks_ref train --config small --out runs/context/GC1 --no-progress --set \
  'backbone_kw={"width":24,"stem_width":16,"modules":[1,1],"blocks":2,"kernel":1,"bf16":true,"depth_range":1.0,"layout":256,"context_heads":4}'
# Result: its one logged epoch (1,675 s in float32 on an AMD EPYC Zen 3 with other work on the cores; the run stopped
# in epoch 2 and its log was transcribed by hand) ended behind the control on every number: ARE 133.5 / PA 89.1
# against 131.4 / 87.7, PLIKS-known 156.7 against 154.2, px 2.57 / 8.07 against 2.55 / 7.78, mirror 9.2 % against
# 8.1 %.
# Second run (log context_GC2_log.csv): the same layer on the shipped step 2 (lr 2e-3; `--config small` at commit
# 70a2131), in float32 on the same machine type as its control, step2_lr_L2_log.csv.
python -m pliks_ref train --config small --out runs/context/GC2 --no-progress --set \
  'backbone_kw={"width":24,"stem_width":16,"modules":[1,1],"blocks":2,"kernel":1,"bf16":true,"depth_range":1.0,"layout":256,"context_heads":4}'
# Result: epochs 621 + 643 s; after its two ARE epochs it was behind the control on ARE and PA-MPJPE (131.3 / 88.0
# against 130.5 / 86.0) and level on the mirror rate (8.2 % both); stopped before its PLIKS epoch.
