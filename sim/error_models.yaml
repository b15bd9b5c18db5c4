# Error models of the simulated perception (navpatch.sim.backends), one reason per value.
#
# STATUS: see calibration.status and calibration.record below: once calibrated, the two free
# parameters hold the values the protocol chose; every other value is as reasoned before any run
# (version 2, "error models v2": shaped by the paper's failure modes and by sensor physics, never
# by the strategy in use; v1's record is in git history and docs/results). They come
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

version: 2  # schema version of this file (2: error models v2); the loader refuses any other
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
  min_visible_length_px: 120  # v2: a thin object this long is salient whatever its area (a cable
  # across the floor is a 1-2 px line at 4 m; ~1/5 of the image width is what a VLM names)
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
    area50_px: 150  # free (calibration): reasoned ~12 x 12 px gives half the maximum recall
    log_width: 0.5  # logistic in log area: at area50 150, 0.10, 0.88, 0.98 x max at 50, 400, 1000 px
    correlation_time_s: 0.5  # misses persist: the view changes on this scale (0.4 m at 0.8 m/s)
  min_mask_px: 20  # SAM returns nothing usable below this; smaller masks are dropped
  false_positives:  # boxes on background (floor, walls, clutter); each cause has its own place
    scale: 1  # free (calibration): multiplies every rate below (their ratios as reasoned)
    base_per_frame: 0.02  # per proposal: a fresh phrase at a 0.35 box threshold rarely misfires
    distance_onset_m: 2.0  # nearer than this a target is large in the image and well localised
    distance_per_m: 0.04  # per target per metre beyond onset: 0.16 per frame at 6 m (paper)
    staleness_per_rad: 0.15  # per proposal: 0.24 per frame after a 90 deg turn (paper)
    max_per_frame: 3  # per proposal: a detector keeps only a few boxes above threshold per phrase
    blob_min_px: 100  # base and stale boxes: anywhere on background, area log-uniform between
    blob_max_px: 3000  # these two values: a floor patch or wall texture the size of an object
    near_offset_min: 1.5  # a distance-caused box is mislocalised beside its small target: centre
    near_offset_max: 4.0  # offset 1.5-4 target sizes, on the clutter around it (paper: "many
    near_lateral_max_deg: 45  # occur outside the traversed corridor"): within 45 deg of the image
    near_depth_tolerance_m: 0.30  # horizontal, on pixels no nearer than the target minus this
    near_area_min: 1.0  # and its region is 1-3 times the target's area (at least blob_min_px),
    near_area_max: 3.0  # since it covers the target's neighbourhood rather than the target
    blob_aspect_max: 2.0  # false regions are ellipses, width/height log-uniform in [1/2, 2]
  confusion:  # a phrase that fires on another annotated object ("traffic cone" on a red bin)
    pair_probability: 0.10  # per (phrase, object) pair per trial: most pairs look nothing alike
    max_per_frame: 0.25  # a confusable pair, own target absent: one frame in four (persistent)
    # the rate falls as the phrase's own target grows in the image: rate = max_per_frame x
    # (1 - recall(own target area) / recall.max), so it fires mainly when the target is small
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

camera:  # the RGB-D camera's physics (SimCamera); a true detection is mislocalised by these
  depth:
    subpixel_px: 0.08  # D4xx tuning guide: typical subpixel disparity accuracy of a D435
    baseline_m: 0.050  # D435 stereo baseline
    focal_px: 446.8  # depth stream 848 px wide, 87 deg HFOV: 424 / tan(43.5 deg)
    # RMS error = z^2 x subpixel / (focal x baseline) = 0.0036 z^2: 1.4 cm at 2 m, 5.7 cm at 4 m
    invalid_fraction: 0.005  # scattered dropouts anywhere in the image
    edge_jump_m: 0.10  # a pixel whose neighbour is this much nearer lies in a stereo shadow ...
    edge_invalid_probability: 0.5  # ... and is invalid this often (holes at object edges)
    dark_luminance: 40  # 0-255: surfaces darker than this (a black cable) give weak texture ...
    dark_invalid_probability: 0.2  # ... and lose this share of their depth pixels
  extrinsic:  # camera mount error against the calibrated extrinsic, drawn once per trial
    rotation_sigma_deg: 0.3  # per axis: a hand calibration is off by a few tenths of a degree
    translation_sigma_m: 0.003  # per axis: and by a few millimetres
  time_offset:  # image stamp against the robot pose it was taken from
    bias_sigma_ms: 5.0  # per trial: a constant offset between the camera and pose clocks
    jitter_sigma_ms: 3.0  # per frame: exposure and driver timestamping jitter

calibration:  # v2, stated on 2026-12-18 before any run of error models v2
  status: calibrated  # becomes `calibrated` (with `record`) once the protocol below has run
  target: frame-wise  # the only configuration the error models are fitted to
  target_row: {SR: 70.0, FCR: 68.4, FCR_patch: 68.4, MCR: 22.4, PUR: 95.4}  # paper, frame-wise (its one FCR, read both ways)
  fitted_metrics: [FCR_patch, MCR]  # perception-driven, and comparable: FCR per patch (v1 fitted
  # FCR per event, which for frame-wise is the false share of all routed observations, because
  # frame-wise writes a REPLACE for nearly every one; that drove v1's scale to its grid's top)
  acceptance_pp: 10.0  # "near": each fitted metric within 10 percentage points of the paper
  free_parameters:  # nothing else moves
    - grounding.recall.area50_px  # sets how many visible objects are never localised (MCR)
    - grounding.false_positives.scale  # sets how many patches are false (FCR)
  grid:  # stated before any run: geometric ladders around the reasoned values, the reasoned one
    # inside, wide enough (x16 in scale, x4 in area) that the optimum should not sit on an edge
    grounding.recall.area50_px: [75, 150, 300]  # ~9x9 to ~17x17 px half-recall sizes
    grounding.false_positives.scale: [0.25, 0.5, 1.0, 2.0, 4.0]  # quarter to quadruple
  protocol:
    - "1. Fix this file, SPEC.md's parameters and the simulator; record the git commit."
    - "2. Run the frame-wise configuration only, 2 trials per layout and grid point (150 trials), with calibration seeds, 90 s timeout, the trial protocol of the README."
    - "3. For every grid point compute sum |metric - target| over fitted_metrics (pooled rates)."
    - "4. Take the point with the smallest sum; ties go to the point nearest the values above."
    - "5. Write that point here, set status: calibrated, fill record; never widen the grid."
    - "6. If no point is within acceptance_pp, or the best point is on the grid's edge, say so in the report; keep the best point anyway."
    - "7. Run all configurations with evaluation seeds (disjoint, paired across configs)."
    - "8. Report every row as it comes out; no error model or SPEC value changes after step 5."
  record: {"commit": "3eef1618c79550f6ed1169a72680e8dea5c011dd", "date": "2026-12-18", "trials_per_layout_and_point": 2, "values": {"grounding.recall.area50_px": 150.0, "grounding.false_positives.scale": 1.0}, "frame_wise_rates": {"sr": 0.4, "sr_physical": 0.5, "fcr": 0.07475209763539283, "fcr_patch": 0.6705882352941176, "mcr": 0.21212121212121213, "pur": 0.9992378048780488, "trials": 10, "counts": {"trials": 10, "success": 4, "success_physical": 5, "intrusions": 5, "intruded": 3, "committed": 1311, "false_commits": 98, "patches": 85, "false_patches": 57, "visible": 33, "missed": 7, "routed": 1312, "changed": 1311}}, "score_pp": 2.53, "within_acceptance": true, "on_grid_edge": []}  # written by navpatch bench calibrate
