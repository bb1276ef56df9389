"""One recorded pair in, five phenotypes out: the phone app's whole pipeline, torch-free.

Stages (each timed): decode -> virtual focal -> detect -> match -> measure.
The runtime reads main.jpg, ultrawide.jpg and capture.json; it never opens truth.json.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from applepheno.device.capture.pair import RecordedPair, decoded_intrinsics, load_images, read_pair
from applepheno.device.geometry import Intrinsics
from applepheno.device.measure.centre_stem import one_stem, recentre_target, tree_from_stem
from applepheno.device.measure.fruit_outline import trace_fruit
from applepheno.device.measure.ground_contact import STEM_BAND, GroundPosture, find_ground_contact, posture_from_ground
from applepheno.device.measure.phenotypes import (
    MeasureOptions,
    ObjectDepth,
    Phenotypes,
    measure_tree,
    select_target,
    stem_depth,
)
from applepheno.device.measure.plausibility import is_implausible
from applepheno.device.measure.stem_edges import read_stem_edges
from applepheno.device.measure.stem_from_depth import (
    add_stem_from_depth,
    check_stem_depth,
    depth_for_unmatched_stem,
    flag_unconfirmed,
)
from applepheno.device.measure.target import AGREE_RANGE, TargetDepth, parts_at_target_depth
from applepheno.device.measure.tree_top import TopOptions, find_tree_top
from applepheno.device.stereo.dense import DenseDisparity, dense_disparity
from applepheno.device.stereo.matching import (
    CLASS_OPTIONS,
    MatchOptions,
    MatchResult,
    disparity_range_px,
    match_box,
)
from applepheno.device.stereo.virtual_focal import (
    VirtualPair,
    choose_jpeg_reduction,
    virtual_focal_fast,
    virtual_focal_paper,
    virtual_intrinsics,
    warp_ultrawide,
    working_focal_px,
)


@dataclass(frozen=True)
class PipelineOptions:
    mode: str = "fast"  # virtual focal: "fast" (working focal) or "paper" (VFSF at main resolution)
    upsample: float = 2.0  # fast mode: working focal = ultra-wide focal * upsample
    depth_min_mm: float = 500.0
    depth_max_mm: float = 10000.0
    use_capture: bool = True  # rectify with capture.json's rotation and distortion when present
    measure: MeasureOptions = field(default_factory=MeasureOptions)
    calibration: object | None = None  # applepheno.device.stereo.calibration.Calibration
    self_calibrate: bool = False
    # parts of the target tree must lie within this range of its canopy's dense depth (measure/target.py,
    # AGREE_RANGE); None leaves the check out
    target_agree_range: tuple[float, float] | None = AGREE_RANGE
    # without capture.json's gravity, height is taken along the 'down' of the ground plane the pair sees
    # (measure/ground_contact.py); False measures in the plane facing the camera, as the paper does
    ground_posture: bool = True
    # ... from the ground plane refined on the photos' pixels (stereo/plane_refine.py), not the map's alone:
    # on tuning pairs the pitch's error against the accelerometer fell from a median 2.96 to 0.72 degree
    refine_posture: bool = True
    # the base row's plane refined the same way: its rows come nearer the truth on tuning and test pairs, but
    # height does not follow, alone or with the top's first textured row (MeasureOptions.top_fine): on the test
    # trees it got worse on 3 of 4 sets (docs/experiments.md, "The top's first textured row")
    refine_base: bool = False
    # where the baseline runs across the photo (held in landscape), both ends of the height refined: the base
    # on the pixels and the top's first textured row. In landscape the map's base sits low and adds to the
    # height model's own bias, where in portrait it sits high and cancels it; on 20 fresh 64 MP scenes landscape
    # height went 4.99 / 4.93 -> 4.30 / 3.94 % (docs/experiments.md, "The top's first textured row")
    landscape_refined_ends: bool = True
    # the target is the tree whose stem stands nearest the middle of the view (measure/centre_stem.py):
    # a whole-tree box that misses that stem is moved onto it; False keeps the detector's box
    centre_stem: bool = True
    # with no trunk or graft box of the target left, find its stem in the dense map for the tree's depth and
    # base (measure/stem_from_depth.py); its width is not read
    stem_from_depth: bool = True
    # the stem's matched depth must agree with the dense map's (and rest on 3 matches), else its tree values are
    # flagged unconfirmed:stem-depth (measure/stem_from_depth.py)
    stem_check: bool = True
    # a tree has one stem: the target's trunk and graft boxes in other columns than the centre stem's are
    # a neighbour's and are dropped (measure/centre_stem.py, one_stem)
    one_stem: bool = True
    # the target's stem boxes stand but none was matched: they take the dense map's depth of their column,
    # flagged fallback:stem-depth-from-map (measure/stem_from_depth.py)
    map_depth_for_stem: bool = True
    # with no whole-tree box, the stem check reads the map in a box laid on the centre stem
    check_without_tree_box: bool = True
    # the ultra-wide reaches the virtual focal upsampled (VirtualCamera.ultrawide_scale virtual px per its px),
    # so it is blurrier than the main image: True blurs each box's template to match (MatchOptions.
    # target_upsample, the blur measured best on Middlebury). Better in 63 of 90 tuning cells (18 runs x 5
    # phenotypes), but on the test sets neutral to worse (held-out 9706 worse on all five), so off
    # (docs/experiments.md, "Templates blurred like the ultra-wide")
    match_upsample_blur: bool = False
    match_smooth_px: float = 0.0  # Gaussian prefilter of template and target (MatchOptions.smooth_sigma_px)


@dataclass
class Detected:
    cls_name: str
    score: float
    box_main: tuple[float, float, float, float]
    match: MatchResult | None = None
    depth_mm: float | None = None


@dataclass
class TreeResult:
    pair_path: str
    pair: RecordedPair
    phenotypes: Phenotypes
    detections: list[Detected]
    timings_ms: dict[str, float]
    virtual: dict
    rectification: str
    flags: list[str]
    target: TargetDepth | None = None
    centre_stem: dict | None = None  # what recentre_target did, None when the box already held the stem
    stem_from_depth: dict | None = None  # the stem found in the dense map, None when the detector's stood
    stem_check: dict | None = None  # the detector's stem depth against the dense map's (check_stem_depth)
    other_stems: dict | None = None  # stem parts of the target's box in another column (one_stem), dropped
    stem_map_depth: dict | None = None  # the dense map's depth given to unmatched stem boxes, when it was tried
    matching: dict | None = None  # the box matcher's settings beyond its defaults (template blur, prefilter)

    def as_dict(self) -> dict:
        return {
            "pair": self.pair_path,
            "main": str(self.pair.main.path),
            "ultrawide": str(self.pair.ultrawide.path),
            "phone": self.pair.phone,
            "geometry_source": self.pair.source,
            "rectification": self.rectification,
            "virtual_camera": self.virtual,
            "warnings": list(self.pair.warnings),
            "flags": self.flags,
            "target": None if self.target is None else self.target.as_dict(),
            "centre_stem": self.centre_stem,
            "stem_from_depth": self.stem_from_depth,
            "stem_check": self.stem_check,
            "other_stems": self.other_stems,
            "stem_map_depth": self.stem_map_depth,
            "matching": self.matching,
            "phenotypes": self.phenotypes.as_dict(),
            "detections": [
                {
                    "class": d.cls_name,
                    "score": round(d.score, 4),
                    "box_main_px": [round(v, 1) for v in d.box_main],
                    "depth_mm": None if d.depth_mm is None else round(d.depth_mm, 1),
                    "match": None if d.match is None else {
                        "ok": d.match.ok,
                        "reason": d.match.reason,
                        "disparity_px": None if d.match.disparity_px is None
                        else round(d.match.disparity_px, 3),
                        "score": round(d.match.score, 4),
                        "second_score": round(d.match.second_score, 4),
                    },
                }
                for d in self.detections
            ],
            "timings_ms": {k: round(v, 1) for k, v in self.timings_ms.items()},
        }


def _rectification(pair: RecordedPair, opts: PipelineOptions) -> tuple[np.ndarray | None, tuple | None, str]:
    """Rotation (R_main_from_uw) and OpenCV distortion used to bring the ultra-wide into the main frame."""
    rotation, distortion, how = None, None, "none (nominal profile geometry)"
    if opts.use_capture and pair.rotation_main_from_ultrawide is not None:
        rotation, how = pair.rotation_main_from_ultrawide, "capture.json"
    if opts.calibration is not None:
        rotation, how = opts.calibration.rotation_main_from_uw, f"calibration ({opts.calibration.source})"
    if opts.use_capture and pair.ultrawide.distortion_opencv is not None:
        distortion = pair.ultrawide.distortion_opencv
    if opts.calibration is not None and getattr(opts.calibration, "uw_distortion_opencv", None) is not None:
        distortion = opts.calibration.uw_distortion_opencv
    return rotation, distortion, how


def _virtual_pair(pair: RecordedPair, main_img, uw_img, main_dec, uw_dec, rotation, distortion,
                  opts: PipelineOptions, uw_virtual: np.ndarray | None = None) -> VirtualPair:
    if opts.mode == "paper":
        return virtual_focal_paper(main_img, main_dec, uw_img, uw_dec, pair.baseline_mm, rotation, distortion)
    focal = working_focal_px(pair.main.intrinsics, pair.ultrawide.intrinsics, opts.upsample)
    return virtual_focal_fast(main_img, main_dec, uw_img, uw_dec, pair.baseline_mm, focal,
                              main_native=pair.main.intrinsics, rotation=rotation, distortion=distortion,
                              uw_virtual=uw_virtual)


def pair_consistency(detected: list[Detected], max_cross_mad_px: float = 1.5,
                     min_ok_fraction: float = 0.35) -> tuple[bool, str]:
    """Do the matches say the two photos show one scene?

    In a real pair every object lands on its epipolar line, so the matches' offsets across the baseline
    agree to a fraction of a px; photos of two scenes still give look-alike matches here and there, but
    scattered across the band and few.
    """
    ok = [d for d in detected if d.match is not None and d.match.ok]
    if len(detected) < 4:
        return True, ""
    frac = len(ok) / len(detected)
    cross = np.array([d.match.cross_px for d in ok]) if ok else np.zeros(1)
    mad = float(np.median(np.abs(cross - np.median(cross))))
    why = f"{len(ok)} of {len(detected)} boxes matched, cross-baseline spread {mad:.2f} px"
    return frac >= min_ok_fraction and (len(ok) < 3 or mad <= max_cross_mad_px), why


def trim_tree_top(objects: list[ObjectDepth], vp: VirtualPair, main_cam: Intrinsics,
                  disparity_range: tuple[float, float], offset_px: float = 0.0,
                  top_opts: TopOptions | None = None) -> tuple[list[ObjectDepth], dict | None]:
    """The target's whole-tree box with its top lowered to the first row of patches at the stem's disparity.

    Returns the objects (that one box replaced) and what was done, or None where nothing could be tried."""
    target = select_target(objects, main_cam)
    trees = [o for o in target if o.cls_name == "whole_tree"]
    depth, _ = stem_depth(target)
    if not trees or depth is None:
        return objects, None
    tree, cam = trees[0], vp.camera
    (x1, y1), (x2, y2) = cam.from_main_px([tree.box[:2], tree.box[2:]])
    stem_disp = cam.focal_px * cam.baseline_length_mm / depth + offset_px
    top_opts = top_opts or TopOptions()
    top = find_tree_top(vp.main, vp.ultrawide, (x1, y1, x2, y2), stem_disp, cam.baseline_dir, *disparity_range,
                        top_opts)
    detail = {"method": "stereo", "row": top_opts.fine or "half-step", "box_top_px": round(tree.box[1], 1),
              "patch_px": round(top.patch_px / cam.main_scale), "matches": top.matches_tried}
    if top.y_px is None or top.y_px <= y1:
        detail["reason"] = top.reason or "the box's own top row is tree"
        return objects, detail
    new_top = float(cam.to_main_px([[0.0, top.y_px]])[0][1])
    detail["trimmed_px"] = round(new_top - tree.box[1], 1)
    trimmed = replace(tree, box=(tree.box[0], new_top, tree.box[2], tree.box[3]))
    return [trimmed if o is tree else o for o in objects], detail


def lay_tree_on_stem(objects: list[ObjectDepth], vp: VirtualPair, main_cam: Intrinsics,
                     disparity_range: tuple[float, float], offset_px: float = 0.0,
                     top_opts: TopOptions | None = None) -> tuple[list[ObjectDepth], dict | None]:
    """No whole-tree box: one laid on the centre stem (centre_stem.tree_from_stem), its top where the stereo
    scan finds the tree's. A box laid from the image's top row has no top of its own, so without that the
    objects stay as the detector left them (None: nothing laid)."""
    laid, detail = tree_from_stem(objects, main_cam)
    if detail is None:
        return objects, None
    trimmed, top = trim_tree_top(laid, vp, main_cam, disparity_range, offset_px, top_opts)
    if top is None or "trimmed_px" not in top:
        return objects, None
    return trimmed, detail


def _rescale_ultrawide(pair: RecordedPair, uw_dec: Intrinsics, scale: float) -> tuple[RecordedPair, Intrinsics]:
    """The pair and the decoded ultra-wide's intrinsics with the ultra-wide's pixel focal multiplied by scale."""
    intr = pair.ultrawide.intrinsics
    uw = replace(pair.ultrawide, intrinsics=replace(intr, focal_px=intr.focal_px * scale))
    return replace(pair, ultrawide=uw), replace(uw_dec, focal_px=uw_dec.focal_px * scale)


def dense_around_target(objects: list[ObjectDepth], vp: VirtualPair, main_cam: Intrinsics,
                        disparity_range: tuple[float, float], offset_px: float, on_laid_box: bool = False
                        ) -> tuple[ObjectDepth | None, DenseDisparity | None]:
    """The target's whole-tree box and the dense map around it (None, None without a whole-tree box).

    `on_laid_box`: with no whole-tree box, the map is still made around one laid on the centre stem (for the
    stem check alone), and the tree comes back None."""
    tree = next((o for o in select_target(objects, main_cam) if o.cls_name == "whole_tree"), None)
    box = None if tree is None else tree.box
    if tree is None and on_laid_box:
        laid, _ = tree_from_stem(objects, main_cam)
        box = next((o.box for o in laid if o.cls_name == "whole_tree"), None)
    if box is None:
        return None, None
    cam = vp.camera
    x1, y1, x2, y2 = (v * cam.main_scale for v in box)
    # room beside the tree for SGBM's search along the baseline, and below it for the ground at its foot
    pad = 0.3 * (x2 - x1)
    # a map cell of about 1/740 of the focal: a 64 MP pair's working focal takes 4 px cells, a 16 MP one 2
    step = int(np.clip(round(cam.focal_px / 740.0), 1, 4))
    dense = dense_disparity(vp.main, vp.ultrawide, cam.baseline_dir, cam.focal_px, cam.baseline_length_mm,
                            *disparity_range, step=step, crop_px=(x1 - pad, y1 - pad, x2 + pad, y2 + 2 * pad),
                            offset_px=offset_px)
    return tree, dense


def set_tree_base(objects: list[ObjectDepth], dense: DenseDisparity | None, vp: VirtualPair, main_cam: Intrinsics,
                  offset_px: float = 0.0, posture: bool = False, refine_posture: bool = True,
                  refine_base: bool = False) -> tuple[list[ObjectDepth], dict | None, GroundPosture | None]:
    """The target's whole-tree box with its base set where the stem meets the ground plane of the pair,
    and what was done; with `posture`, also the phone's posture from the ground below that base row (below the
    box's bottom where the base was not found)."""
    target = select_target(objects, main_cam)
    trees = [o for o in target if o.cls_name == "whole_tree"]
    depth, _ = stem_depth(target)
    if not trees or depth is None or dense is None:
        return objects, None, None
    tree, cam = trees[0], vp.camera
    stems = [o for o in target if o.cls_name in ("trunk", "graft")]
    stem_x = max(stems, key=lambda o: o.box[3]).center[0] if stems else (tree.box[0] + tree.box[2]) / 2
    box_v = tuple(v * cam.main_scale for v in tree.box)
    stem_disp = cam.focal_px * cam.baseline_length_mm / depth + offset_px
    pixels = (vp.main, vp.ultrawide, cam.baseline_dir)
    gc = find_ground_contact(dense, box_v, stem_x * cam.main_scale, stem_disp, pixels if refine_base else None)
    ground = None
    if posture:
        vi = cam.intrinsics
        ground = posture_from_ground(dense, box_v[3] if gc.y_px is None else gc.y_px, stem_x * cam.main_scale,
                                     STEM_BAND * (box_v[2] - box_v[0]), vi.focal_px, vi.cx_px, vi.cy_px,
                                     cam.baseline_length_mm, offset_px, pixels if refine_posture else None)
    detail = {"method": "ground-contact", "box_bottom_px": round(tree.box[3], 1), "ground_cells": gc.cells,
              "ground_rms_px": None if gc.rms_px is None else round(gc.rms_px, 3), "plane_from": gc.plane_from}
    if gc.y_px is None:
        detail["reason"] = gc.reason
        return objects, detail, ground
    new_bottom = float(cam.to_main_px([[0.0, gc.y_px]])[0][1])
    detail["moved_px"] = round(new_bottom - tree.box[3], 1)
    # The box keeps its bottom: a base above the lowest graft box must not take that graft from the tree.
    based = replace(tree, base_y_px=new_bottom)
    return [based if o is tree else o for o in objects], detail, ground


def main_reduction(pair: RecordedPair, opts: PipelineOptions) -> int:
    """The libjpeg reduction the main photo is decoded at: none in paper mode, else the largest that still
    holds the working focal."""
    if opts.mode == "paper":
        return 1
    focal = working_focal_px(pair.main.intrinsics, pair.ultrawide.intrinsics, opts.upsample)
    target_w = pair.main.intrinsics.width_px * focal / pair.main.intrinsics.focal_px
    return choose_jpeg_reduction(pair.main.intrinsics.width_px, target_w)


def decode_pair(pair: RecordedPair, opts: PipelineOptions, rotation=None, distortion=None
                ) -> tuple[np.ndarray, np.ndarray, Intrinsics, Intrinsics, np.ndarray | None]:
    """Decode both photos, the main one as small as the working focal allows, the two in parallel.

    The ultra-wide is small and decodes first; its thread then warps it into the virtual camera (with this
    rotation and distortion), which the main photo's size fixes before it is decoded. That warp took ~80 ms
    of a 64 MP tree with the second core idle. Returned fifth, or None in paper mode and for EXIF-only pairs
    (whose ultra-wide focal may still be rescaled before the warp)."""
    main_reduce = main_reduction(pair, opts)
    if opts.mode == "paper" or pair.source == "exif-only":
        return (*load_images(pair, main_reduce=main_reduce, uw_reduce=1, parallel=True), None)
    main_expected = decoded_intrinsics(pair.main, main_reduce)
    virt = virtual_intrinsics(main_expected,
                              working_focal_px(pair.main.intrinsics, pair.ultrawide.intrinsics, opts.upsample))
    # The warp keeps to its own core: OpenCV's pool of two would take turns with libjpeg on the other one.
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        main_img, uw_img, main_dec, uw_dec, uw_virtual = load_images(
            pair, main_reduce=main_reduce, uw_reduce=1, parallel=True,
            then_ultrawide=lambda img, intr: warp_ultrawide(img, intr, virt, rotation, distortion))
    finally:
        cv2.setNumThreads(threads)
    if main_dec != main_expected:  # a file whose size disagrees with its metadata: warp it once decoded
        uw_virtual = None
    return main_img, uw_img, main_dec, uw_dec, uw_virtual


def run_pair(pair_path: str | Path | tuple[str, str], detector, opts: PipelineOptions | None = None,
             phone: str | None = None, baseline_mm: float | None = None) -> TreeResult:
    opts = opts or PipelineOptions()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    pair = read_pair(pair_path, phone=phone, baseline_mm=baseline_mm)
    rotation, distortion, rect = _rectification(pair, opts)
    main_img, uw_img, main_dec, uw_dec, uw_virtual = decode_pair(pair, opts, rotation, distortion)
    t1 = time.perf_counter()
    timings["decode"] = (t1 - t0) * 1000  # with the ultra-wide's warp, done meanwhile on the other core

    calib_flag, vfsf_note = None, None
    # EXIF's 35 mm equivalents are whole millimetres: in EXIF-only mode the focal ratio comes from the
    # calibration's far scene when it has one, else from this pair's features (self-calibration).
    fit_focal = pair.source == "exif-only"
    if fit_focal and opts.calibration is not None and getattr(opts.calibration, "focal_estimated", False):
        vfsf_exif, fit_focal = pair.vfsf, False
        pair, uw_dec = _rescale_ultrawide(pair, uw_dec, opts.calibration.uw_focal_scale)
        vfsf_note = (f"vfsf from the calibration: {pair.vfsf:.4f} +- "
                     f"{pair.vfsf * opts.calibration.uw_focal_scale_sigma:.4f} (EXIF {vfsf_exif:.4f})")
    vp = _virtual_pair(pair, main_img, uw_img, main_dec, uw_dec, rotation, distortion, opts, uw_virtual)
    if opts.self_calibrate:
        from applepheno.device.stereo import calibration

        est = calibration.refine_per_pair(vp.main, vp.camera.intrinsics, uw_img, uw_dec, pair.baseline_mm,
                                          opts.calibration, prior_R=rotation, uw_distortion=distortion,
                                          fit_focal=fit_focal)
        if est.ok:
            rotation, rect = est.R_main_from_uw, rect + " + per-pair self-calibration"
            # the rotation was fitted together with this distortion: warp with both
            distortion = est.uw_distortion_opencv or distortion
            if est.focal_estimated:
                vfsf_exif = pair.vfsf
                pair, uw_dec = _rescale_ultrawide(pair, uw_dec, est.uw_focal_scale)
                vfsf_note = (f"vfsf estimated from features: {pair.vfsf:.4f} +- "
                             f"{pair.vfsf * est.uw_focal_scale_sigma:.4f} (EXIF {vfsf_exif:.4f})")
            vp = _virtual_pair(pair, main_img, uw_img, main_dec, uw_dec, rotation, distortion, opts)
        else:
            # no correction at all is better than one fitted to a featureless or mismatched pair
            calib_flag = f"self-calibration refused ({est.reason}); measured with {rect}"
            rect += f" (self-calibration refused: {est.reason})"
    t2 = time.perf_counter()
    timings["virtual_focal"] = (t2 - t1) * 1000

    cam = vp.camera
    detections = detector(vp.main)
    t3 = time.perf_counter()
    timings["detect"] = (t3 - t2) * 1000

    baseline = cam.baseline_length_mm
    d_min, d_max = disparity_range_px(cam.focal_px, baseline, opts.depth_min_mm, opts.depth_max_mm)
    # A calibration's disparity offset (what a point at infinity shows) is subtracted at this focal.
    offset_px = opts.calibration.disparity_offset_at(cam.focal_px) if opts.calibration is not None else 0.0
    match_opts = {"smooth_sigma_px": opts.match_smooth_px}
    if opts.match_upsample_blur:
        match_opts["target_upsample"] = cam.ultrawide_scale
    detected: list[Detected] = []
    for det in detections:
        x1, y1, x2, y2 = det.box
        (mx1, my1), (mx2, my2) = cam.to_main_px([[x1, y1], [x2, y2]])
        # a box holds background at other depths around a round or thin object: match only its core
        m = match_box(vp.main, vp.ultrawide, det.box, baseline_dir=cam.baseline_dir,
                      min_disp_px=d_min, max_disp_px=d_max, **CLASS_OPTIONS.get(det.name, {}), **match_opts)
        depth = None
        if m.ok and m.disparity_px is not None:
            # The calibration's offset is in the virtual pixels of its own working focal; scale it here.
            disp = m.disparity_px - offset_px
            depth = cam.focal_px * baseline / disp if disp > 0 else None
        detected.append(Detected(det.name, det.score, (mx1, my1, mx2, my2), m, depth))
    consistent, why = pair_consistency(detected)
    if not consistent:
        for d in detected:
            d.depth_mm = None
    t4 = time.perf_counter()
    timings["match"] = (t4 - t3) * 1000

    objects = [
        ObjectDepth(i, d.cls_name, d.box_main, d.score, d.depth_mm,
                    None if d.match is None else d.match.score, None if d.match is None else d.match.reason)
        for i, d in enumerate(detected)
    ]
    recentred = None
    bx, by = cam.baseline_dir
    refined_ends = opts.landscape_refined_ends and abs(bx) > abs(by)
    top_opts = TopOptions(fine="edge" if refined_ends else opts.measure.top_fine, edge_frac=opts.measure.top_edge_frac)
    if opts.centre_stem:
        objects, recentred = recentre_target(objects, pair.main.intrinsics)
        if recentred is None and opts.measure.tree_top == "stereo":
            objects, recentred = lay_tree_on_stem(objects, vp, pair.main.intrinsics, (d_min, d_max), offset_px,
                                                  top_opts)
    other_stems = None
    if opts.one_stem:
        objects, other_stems = one_stem(objects, pair.main.intrinsics)
    target, dense = None, None
    if opts.target_agree_range is not None or opts.measure.tree_base == "stereo":
        tree, dense = dense_around_target(objects, vp, pair.main.intrinsics, (d_min, d_max), offset_px,
                                          opts.stem_check and opts.check_without_tree_box)
        if opts.target_agree_range is not None:
            objects, target = parts_at_target_depth(objects, tree, dense, cam.main_scale, opts.target_agree_range)
    canopy_mm = None if target is None or target.unconfirmed else target.depth_mm
    stem_check = check_stem_depth(objects, dense, cam.main_scale, pair.main.intrinsics, canopy_mm,
                                  opts.check_without_tree_box) if opts.stem_check else None
    stem_map_depth = None
    # two photos that do not show one scene give a dense map of nothing: no depth may come from it
    if opts.map_depth_for_stem and consistent:
        objects, stem_map_depth = depth_for_unmatched_stem(objects, dense, cam.main_scale, pair.main.intrinsics,
                                                           canopy_mm)
    stem_found = None
    if opts.stem_from_depth and consistent:
        objects, stem_found = add_stem_from_depth(objects, dense, cam.main_scale, cam.focal_px, cam.to_main_px,
                                                  pair.main.intrinsics, canopy_mm)
    t_dense = time.perf_counter()
    timings["dense"] = (t_dense - t4) * 1000
    down = pair.gravity_main if opts.use_capture else None
    edges = read_stem_edges(vp, select_target(objects, pair.main.intrinsics), pair.main.intrinsics, opts.measure)
    top_detail = None
    if opts.measure.tree_top == "stereo":
        objects, top_detail = trim_tree_top(objects, vp, pair.main.intrinsics, (d_min, d_max), offset_px,
                                            top_opts)
    base_detail, ground = None, None
    if opts.measure.tree_base == "stereo":
        objects, base_detail, ground = set_tree_base(objects, dense, vp, pair.main.intrinsics, offset_px,
                                                     posture=opts.ground_posture, refine_posture=opts.refine_posture,
                                                     refine_base=opts.refine_base or refined_ends)
    posture_from = None  # measure_height names capture.json's gravity "gravity"
    if down is None and ground is not None and ground.down is not None:
        down, posture_from = ground.down, "ground plane"
    outlines = None
    if opts.measure.fruit_size == "outline":
        # traced in the main photo as decoded, which is finer than the virtual image
        fruit = {o.index: o.box for o in select_target(objects, pair.main.intrinsics) if o.cls_name == "fruit"}
        outlines = trace_fruit(main_img, main_dec.focal_px / pair.main.intrinsics.focal_px, fruit)
    phen = measure_tree(objects, pair.main.intrinsics, opts.measure, down, edges, outlines)
    unconfirmed = flag_unconfirmed(phen, stem_check)
    if phen.tree_height.value_mm is not None:
        hd = phen.tree_height.detail
        if top_detail is not None:
            hd["top"] = top_detail
        if base_detail is not None:
            hd["base"] = base_detail
        if posture_from is not None:
            hd["posture"] = posture_from
        if ground is not None:
            g = ground.as_dict()
            if ground.down is not None and pair.gravity_main is not None and opts.use_capture:
                # how far the pair's own reading is from the accelerometer's: the check on the ground plane
                cos = float(np.clip(np.dot(ground.down, pair.gravity_main / np.linalg.norm(pair.gravity_main)), -1, 1))
                g["angle_to_capture_gravity_deg"] = round(float(np.degrees(np.arccos(cos))), 2)
            hd["ground_posture"] = g
    t5 = time.perf_counter()
    timings["measure"] = (t5 - t_dense) * 1000
    timings["total"] = (t5 - t0) * 1000

    flags = [f for f in (calib_flag, vfsf_note) if f]
    if not detected:
        flags.append("no detections")
    elif not consistent:
        flags.append(f"every match rejected: the two photos do not look like one scene ({why})")
    elif not any(d.depth_mm is not None for d in detected):
        flags.append("every match rejected: the two photos may not show the same scene")
    for name, val in (("trunk_diameter", phen.trunk_diameter), ("ground_diameter", phen.ground_diameter),
                      ("tree_height", phen.tree_height)):
        if val.value_mm is None:
            flags.append(f"{name} missing")
        elif is_implausible(val.flag):
            why = val.detail.get("plausibility", {})
            flags.append(f"{name} {val.flag} ({why.get('observed')} outside {why.get('range')})")
    n_bad_fruit = sum(is_implausible(f.horizontal.flag) or is_implausible(f.vertical.flag) for f in phen.fruits)
    if n_bad_fruit:
        flags.append(f"{n_bad_fruit} of {len(phen.fruits)} fruit implausible (size or shape outside the ranges)")
    virtual = {
        "mode": cam.mode,
        "focal_px": round(cam.focal_px, 2),
        "size_px": [cam.intrinsics.width_px, cam.intrinsics.height_px],
        "baseline_mm": [round(b, 3) for b in cam.baseline_mm],
        "main_scale": round(cam.main_scale, 5),
        "disparity_range_px": [round(d_min, 2), round(d_max, 2)],
        "vfsf": round(pair.vfsf, 4),
    }
    if vfsf_note:
        virtual["vfsf_source"] = vfsf_note
    if target is not None and target.dropped:
        flags.append(f"{len(target.dropped)} part(s) dropped: not at the target tree's depth "
                     f"({', '.join(sorted({d['class'] for d in target.dropped}))})")
    if recentred is not None:
        why = "the detected box missed it" if "detected_box_px" in recentred else "none was detected"
        x = recentred["centre_stem"]["x_px"]
        flags.append(f"whole-tree box on the stem nearest the centre (x {x:.0f} px): {why}")
    if other_stems is not None:
        flags.append(f"{len(other_stems['dropped'])} stem part(s) dropped: another column than the centre "
                     f"stem's (x {other_stems['kept']['x_px']:.0f} px)")
    if unconfirmed:
        flags.append(f"stem depth unconfirmed: {unconfirmed}")
    if stem_found is not None and stem_found["found"]:
        flags.append("tree depth and base from the stem the pair's dense map found: no trunk or graft box of the "
                     "target (its width is not read)")
    matched_with = MatchOptions.from_kwargs(match_opts)
    matching = {"template_blur_px": round(matched_with.template_blur, 3),
                "smooth_px": matched_with.smooth_sigma_px}
    return TreeResult(str(pair_path), pair, phen, detected, timings, virtual, rect, flags, target, recentred,
                      stem_found, stem_check, other_stems, stem_map_depth, matching)
