# YOLOv5n from scratch at 640 px: the first stage of a detector cheap enough for the detection budget
OMP_NUM_THREADS=1 nice -n 19 .venv/bin/torchrun --standalone --nproc_per_node 2 -m applepheno train \
  --data data/sim300-1280-paper --variant n --epochs 40 --imgsz 640 --batch 8 --workers 0 --threads 1 \
  --name n640 --exist-ok --seed 0 --hyp-set nbs=16 warmup_epochs=1.0 fliplr=0.5 hsv_h=0.015 hsv_s=0.7 hsv_v=0.4
