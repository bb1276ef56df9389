# Realme GT Neo2 (RMX3370): main + ultra-wide, values from the paper's Table 2.
name: realme-gt-neo2
display_name: Realme GT Neo2
exif:
  make: realme
  models: [RMX3370, RMX3371, realme GT Neo2]
cameras:
  main:
    focal_mm: 5.58
    pixel_size_um: 0.8
    resolution: [6944, 9280]      # width x height, portrait, as in Table 2
    principal_point: null         # null = image centre
  ultrawide:
    focal_mm: 1.66
    pixel_size_um: 1.12
    resolution: [2448, 3264]
    principal_point: null
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]   # OpenCV order k1 k2 p1 p2 k3; zero until calibrated
# Ultra-wide optical centre relative to the main camera, mm, in the main image's axes (x right, y down, z forward).
# The paper gives no baseline: this is NOMINAL, read off the module layout (ultra-wide below main), until calibrated.
baseline_mm: [0.0, 12.0, 0.0]
baseline_nominal: true
