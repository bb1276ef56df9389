# YOLOv5n stage 2: the 640 px from-scratch run (stage 1, COMMAND.sh) fine-tuned on the two-pass deployment mix:
# 640 px whole views and 640 px windows at the 1280 scale of the default and the random look, and the
# AppleBBCH81 train crops for fruit (partial labels; data/mix-random as built by docs/experiments/mix_random).
# Resume: .venv/bin/torchrun --standalone --nproc_per_node 2 -m applepheno train --resume runs/train/n_mix/weights/last.pt
OMP_NUM_THREADS=1 nice -n 19 .venv/bin/torchrun --standalone --nproc_per_node 2 -m applepheno train \
  --data data/mix-random --variant n --epochs 3 --imgsz 640 --batch 8 --workers 0 --threads 1 \
  --name n_mix --exist-ok --seed 4 --weights runs/train/n640/weights/best.pt \
  --hyp-set nbs=16 lr0=0.004 lrf=0.1 warmup_epochs=0 fliplr=0.5 hsv_h=0.015 hsv_s=0.7 hsv_v=0.4 \
  unique_cells=true unique_cells_classes=2
