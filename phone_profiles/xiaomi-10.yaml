# Xiaomi Mi 10 (M2001J2G): main + ultra-wide, values from the paper's Table 2.
name: xiaomi-10
display_name: Xiaomi 10
exif:
  make: Xiaomi
  models: [Mi 10, M2001J2G, M2001J2I, M2001J2C]
cameras:
  main:
    focal_mm: 6.72
    pixel_size_um: 0.8
    resolution: [9024, 12032]     # width x height, portrait, as in Table 2
    principal_point: null
  ultrawide:
    focal_mm: 2.13
    pixel_size_um: 1.12
    resolution: [3120, 4208]
    principal_point: null
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
# NOMINAL until calibrated: ultra-wide below the main camera in the module layout.
baseline_mm: [0.0, 13.5, 0.0]
baseline_nominal: true
