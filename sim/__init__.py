"""Synthetic orchard: recorded phone pairs and labelled training images with exact ground truth.

scene.py     the orchard row, trellis, light and the tripod rig, all from one seed
trees.py     one tree: trunk and graft, laterals, leaves and fruit
cameras.py   the profile's two pinhole cameras placed in the world (baseline, misalignment, pitch/roll)
render.py    one frame: background, then tubes, fruit, leaves and wires far to near, with id and depth buffers
shading.py   the frame buffers and the camera-space light;  background.py  sky, hedge, ground and shadows
primitives.py  tubes and fruit ray-cast per pixel;  foliage.py  leaves and wires as projected polygons
sensor.py    lens distortion (camera2's Android model), ultra-wide tone, blur, noise
truth.py     phenotypes in mm as the paper measures them, and the labelled boxes
pairs.py     main.jpg + ultrawide.jpg (phone EXIF), capture.json (camera2 writer), truth.json
dataset.py   Ultralytics YOLO training sets;  preview.py  a contact sheet;  cli.py  `applepheno sim`
styles.py    the looks (default, heldout);  randomise.py  the random look: a Style drawn per image
"""
