# Error models of the simulated perception (navpatch.sim.perception), one reason per value.
#
# STATUS: calibrated (calibration.status and calibration.record below): the two free parameters
# hold the values the protocol chose; every other value is as reasoned before any run. They come
# from the paper's numbers where it gives them (VLM latency 1.801 s, grounding latency 131.1 ms,
# the confidence threshold 0.65 of SPEC.md) and otherwise from what open-vocabulary detection
# and segmentation are known to do; the paper describes its failure modes only qualitatively
# (missed localisation, stale phrases firing on unrelated regions, more false detections on
# distant, small objects, masks cut at the image border).
#
# Pixel areas and lengths are given at the reference resolution (reference_image_px); the
# backends scale areas by (image pixels / reference_image_px) and lengths by its square root,
# so a simulator that renders smaller images keeps the same physical behaviour.
#
# The calibration protocol is stated in `calibration` at the end, BEFORE any comparison is run:
# only the listed free parameters may move, only on the listed grid, only to match the
# frame-wise row; the other three configurations are then reported as they come out. Neither
# these error models nor SPEC.md's parameters are ever tuned to improve the navpatch row.

version: 1  # schema version of this file; the loader refuses any other
reference_image_px: 307200  # 640 x 480, the RealSense D435 colour mode the areas are thought in

seeds:
  evaluation_base: 0  # trial seed = f(base, layout, trial index), the same in all 4 configs
  calibration_base: 1000000  # calibration trials use disjoint seeds, so evaluation is never fit
  vlm_stream: sim-vlm  # mixed into the seed, so the VLM's and grounding's draws are independent
  grounding_stream: sim-grounding  # idem for the grounding backend's generator

vlm:
  latency:
    median_s: 1.801  # paper, Runtime: median remote VLM call (Qwen3-VL flash) 1.801 s
    sigma_log: 0.20  # paper gives the median only; remote calls skew right: 5-95 % = 1.3-2.5 s
    min_s: 0.3  # no remote multimodal call returns faster than a network round trip plus decode
  min_visible_px: 400  # ~20 x 20 px: smaller is a speck to a VLM that sees the whole scene
  miss_probability: 0.10  # per visible category per answer; paper: misses are mostly the detector's
  wrong_action_probability: 0.05  # the actions differ clearly; paper blames localisation instead
  wrong_action_to:  # where a wrong action goes (weights over the other two actions)
    ADD:
      EXTEND: 0.7  # an obstacle judged to need a keep-out zone: the cautious confusion
      REMOVE: 0.3  # a low obstacle (cable) judged drivable over: the permissive confusion
    REMOVE:
      ADD: 1.0  # a curtain judged solid: the only plausible error for a passable object
    EXTEND:
      ADD: 1.0  # a cone's keep-out forgotten, the cone kept as a plain obstacle
  wrong_extend_mode: AROUND  # a wrong EXTEND gets the most generic mode ...
  wrong_extend_extent: small  # ... and the smallest extent, the least committal choice
  extend_mode_error_probability: 0.05  # right EXTEND, another mode (the shapes differ clearly)
  extend_extent_error_probability: 0.10  # right EXTEND, a neighbouring extent (ordinal levels)
  confidence:
    base: 0.80  # VLM self-reported confidences cluster around 0.8 for clearly visible objects
    sigma: 0.10  # with base 0.80, P(conf < 0.65) = 6.7 %: the threshold rejects a minority
    wrong_action_shift: -0.10  # wrong answers are less certain: the 0.65 threshold has a use

grounding:
  latency:
    median_s: 0.1311  # paper, Runtime: GroundingDINO + SAM 2.1 median 131.1 ms per frame
    sigma_log: 0.10  # local GPU inference varies little: 5-95 % = 111-155 ms
    min_s: 0.05  # both models' forward passes on the paper's laptop RTX 4090 take at least this
  recall:
    max: 0.95  # even large, clear objects are missed now and then by a zero-shot detector
    area50_px: 340  # calibrated (reasoned 150, ~12 x 12 px): ~18 x 18 px gives half the maximum recall
    log_width: 0.5  # logistic in log area: at area50 340, 0.02, 0.58, 0.90 x max at 50, 400, 1000 px
    correlation_time_s: 0.5  # misses persist: the view changes on this scale (0.4 m at 0.8 m/s)
  min_mask_px: 20  # SAM returns nothing usable below this; smaller masks are dropped
  false_positives:
    scale: 4  # calibrated (reasoned 1.0, the grid's top): multiplies every rate below (ratios as reasoned)
    base_per_frame: 0.02  # per proposal: a fresh phrase at a 0.35 box threshold rarely misfires
    distance_onset_m: 2.0  # nearer than this a target is large in the image and well localised
    distance_per_m: 0.04  # per target per metre beyond onset: 0.16 per frame at 6 m (paper)
    staleness_per_rad: 0.15  # per proposal: 0.24 per frame after a 90 deg turn (paper)
    max_per_frame: 3  # per proposal: a detector keeps only a few boxes above threshold per phrase
    on_object_probability: 0.35  # a false box lands on another object (phrase confusion) ...
    blob_min_px: 100  # ... otherwise on background: area log-uniform between these two values
    blob_max_px: 3000  # a floor patch or wall texture region the size of a nearby object
    near_offset_min: 1.0  # a distance-caused box is mislocalised next to its small target: centre
    near_offset_max: 3.0  # offset 1-3 target sizes (box spills onto the surroundings)
    near_area_min: 1.0  # and its region is 1-3 times the target's area (at least blob_min_px),
    near_area_max: 3.0  # since it covers the target's neighbourhood rather than the target
    blob_aspect_max: 2.0  # false regions are ellipses, width/height log-uniform in [1/2, 2]
  bleed:
    probability: 0.30  # SAM 2.1 box-prompted masks often leak at low-contrast boundaries (floor)
    min_px: 1  # leak width drawn uniformly between min_px and max_px
    max_px: 4  # beyond a few pixels the leak is a different failure (a wrong mask), not a bleed
    depth_tolerance_m: 0.25  # leaks go to pixels at similar or farther depth, never in front
  border_cut:
    touch_px: 2  # a mask within this many px of an image edge is a truncated object
    probability: 0.50  # boxes of truncated objects often stop short of the image edge
    min_px: 2  # the missing strip along that edge is drawn uniformly between min_px ...
    max_px: 12  # ... and max_px wide (SPEC's border band is 8 px)
  score:
    true_mean: 0.55  # GroundingDINO box scores of real hits typically sit at 0.45-0.65
    false_mean: 0.42  # false hits barely clear the threshold
    sigma: 0.08  # spread of both, so the score alone does not separate true from false
    floor: 0.35  # GroundingDINO's usual box threshold: nothing below it is returned

calibration:
  status: calibrated  # becomes `calibrated` (with `record`) once the protocol below has run
  target: frame-wise  # the only configuration the error models are fitted to
  target_row: {SR: 70.0, FCR: 68.4, MCR: 22.4, PUR: 95.4}  # paper, ablation table, frame-wise
  fitted_metrics: [FCR, MCR]  # perception-driven; SR depends on the planner, PUR is structural
  acceptance_pp: 10.0  # "near": each fitted metric within 10 percentage points of the paper
  free_parameters:  # nothing else moves
    - grounding.recall.area50_px  # sets how many visible objects are never localised (MCR)
    - grounding.false_positives.scale  # sets how many commits are false (FCR)
  grid:  # stated before any run: geometric ladders (x1.5, x2) around the values above
    grounding.recall.area50_px: [100, 150, 225, 340]  # ~10x10 to ~18x18 px half-recall sizes
    grounding.false_positives.scale: [0.5, 1.0, 2.0, 4.0]  # halve to quadruple the reasoned rates
  protocol:
    - "1. Fix this file, SPEC.md's parameters and the simulator; record the git commit."
    - "2. Run the frame-wise configuration only, 2 trials per layout and grid point (160 trials; the paper's 10 do not fit a 2-core budget), with calibration seeds, 90 s timeout."
    - "3. For every grid point compute sum |metric - target| over fitted_metrics (pooled rates)."
    - "4. Take the point with the smallest sum; ties go to the point nearest the values above."
    - "5. Write that point here, set status: calibrated, fill record; never widen the grid."
    - "6. If no point is within acceptance_pp, say so in the report; keep the best point anyway."
    - "7. Run all four configurations with evaluation seeds (disjoint, paired across configs)."
    - "8. Report every row as it comes out; no error model or SPEC value changes after step 5."
  record: {"commit": "a3c1c65", "note": "commit at the start of the run", "date": "2026-12-14", "trials_per_layout_and_point": 2, "values": {"grounding.recall.area50_px": 340.0, "grounding.false_positives.scale": 4.0}, "frame_wise_rates": {"sr": 0.4, "fcr": 0.5914445133292002, "mcr": 0.2727272727272727, "pur": 1.0, "trials": 10, "counts": {"trials": 10, "success": 4, "committed": 1613, "false_commits": 954, "visible": 33, "missed": 9, "routed": 1613, "changed": 1613}}, "score_pp": 14.13, "within_acceptance": true}  # written by navpatch bench calibrate
