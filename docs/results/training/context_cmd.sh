# issue 11, thirteenth session: global context against the left/right confusion. The twelfth session's part-segmentation
# arm (DP1) showed the error lives in the backbone's features at a confused limb's own pixels; whether a limb is the
# left or the right one in a side view depends on where the body faces (head, torso), often outside a 3x3-conv stack's
# effective window at 128 px. One zero-initialised self-attention layer (pliks_ref.learn.models.context.GlobalContext,
# 4 heads, 37,728 parameters) on HRNet's coarsest branch (96 channels at stride 16, an 8x8 map) lets every cell read
# every other; identity at init, so it starts from v6's output exactly.
#   GC1: `--config small` (v9's step 2: v6's network, 40,000 unseen crops at data_seed 1, 2 ARE epochs at lr 1e-3,
#        1 PLIKS epoch at 1e-4) with context_heads 4; everything else equal, so the control is v9 itself
#        (arm L1 of step2_lr_cmd.sh).
# A first GC1 start ran the layer under the backbone's bf16 autocast and was 10x slower in it (no epoch in 19 min);
# stopped and restarted after the layer was made to run in float32.
# Compared on validation (seed 10000) at v9's inference; shipped through tools/ship_checkpoint.py only if it wins there.
set -e
python -m pliks_ref train --config small --out runs/context/GC1 --no-progress --set \
  'backbone_kw={"width":24,"stem_width":16,"modules":[1,1],"blocks":2,"kernel":1,"bf16":true,"depth_range":1.0,"layout":256,"context_heads":4}'
# Outcome (fifteenth session, 2026-12-22): epoch 1 (ARE) took 1,675 s in float32 on an AMD EPYC Zen 3 (no bf16 units;
# bf16_native() switched the autocast off) and ended behind L1 on every number: ARE 133.5 / PA 89.1 against 131.4 / 87.7,
# PLIKS-known 156.7 against 154.2, px 2.57 / 8.07 against 2.55 / 7.78, mirror 9.2 % against 8.1 %
# (context_GC1_log.csv). The machine was restarted during epoch 2. (A quiet machine of the same type ran an epoch in
# 647 s the next session: the 1,675 s was that day's contention.)
# GC2 (sixteenth session): the same layer on v10's step 2 (`small` now has lr_pre 2e-3), so its control is arm L2
# (v10 itself), both in float32 on the same AMD Zen 3 machine; log context_GC2_log.csv.
python -m pliks_ref train --config small --out runs/context/GC2 --no-progress --set \
  'backbone_kw={"width":24,"stem_width":16,"modules":[1,1],"blocks":2,"kernel":1,"bf16":true,"depth_range":1.0,"layout":256,"context_heads":4}'
# Outcome: epochs 621 + 643 s; after its two ARE epochs GC2 was behind L2 on ARE and PA-MPJPE (131.3 / 88.0 against
# 130.5 / 86.0) and level on the mirror rate (8.2 % both); stopped before its PLIKS epoch (training.md).
