# Training hyperparameters: Table 1 of the paper (lr 0.01, momentum 0.937, weight decay 0.0005, batch 4);
# everything the paper leaves unsaid is YOLOv5's data/hyps/hyp.scratch-low.yaml.
lr0: 0.01  # initial learning rate (Table 1)
lrf: 0.01  # final learning rate = lr0 * lrf (linear or cosine decay over the epochs)
momentum: 0.937  # SGD momentum, Nesterov (Table 1)
weight_decay: 0.0005  # (Table 1), scaled by batch * accumulate / nbs like YOLOv5
batch: 4  # (Table 1)
nbs: 64  # nominal batch: gradients are accumulated over nbs / batch batches before a step (YOLOv5)
warmup_epochs: 3.0  # linear warm-up of lr and momentum (at least 100 iterations, as YOLOv5)
warmup_momentum: 0.8
warmup_bias_lr: 0.1
box: 0.05  # box loss gain (x 3/nl)
cls: 0.5  # class loss gain (x nc/80 x 3/nl)
cls_pw: 1.0
obj: 1.0  # objectness gain (x (imgsz/640)^2 x 3/nl)
obj_pw: 1.0
anchor_t: 4.0  # anchor-target w/h ratio threshold
unique_cells: false  # YOLOv5 lets targets share a cell and anchor; true keeps the nearest (train/loss.py)
unique_cells_classes: ""  # comma-separated class ids unique_cells applies to ("2": trunk); empty: every class
label_smoothing: 0.0
ema_decay: 0.9999  # EMA of the weights, ramped as decay * (1 - exp(-updates / 2000))
grad_clip: 10.0  # max gradient norm
# Online augmentation: off, the paper augments offline (train/augment.py).
# YOLOv5's scratch-low values, to switch on with --hyp-set: hsv_h 0.015, hsv_s 0.7, hsv_v 0.4, fliplr 0.5, mosaic 1.0
hsv_h: 0.0
hsv_s: 0.0
hsv_v: 0.0
fliplr: 0.0
flipud: 0.0
mosaic: 0.0
