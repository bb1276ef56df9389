# Huawei P30 (ELE-L29): main + ultra-wide, values from the paper's Table 2.
name: huawei-p30
display_name: Huawei P30
exif:
  make: HUAWEI
  models: [ELE-L29, ELE-L09, ELE-L04, ELE-AL00, ELE-TL00]
cameras:
  main:
    focal_mm: 5.58
    pixel_size_um: 0.8
    resolution: [5472, 7296]      # width x height, portrait, as in Table 2
    principal_point: null
  ultrawide:
    focal_mm: 2.26
    pixel_size_um: 1.0
    resolution: [3456, 4608]
    principal_point: null
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
# NOMINAL until calibrated: ultra-wide above the main camera in the module layout.
baseline_mm: [0.0, -11.0, 0.0]
baseline_nominal: true
