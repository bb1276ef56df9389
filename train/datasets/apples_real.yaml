# The 30 real orchard photos in ../shared/data/apples (AppleBBCH81 test split, CC BY 4.0): 640x640 crops,
# fruit boxes only (class 0 = apple = our fruit). For measuring how well the simulator stands in for an
# orchard: `applepheno val --weights models/yolov5s-apple.pt --data train/datasets/apples_real.yaml`.
path: ../../../shared/data/apples
train: images
val: images
names: [fruit, graft, trunk, whole_tree]
