# vlink eval-loc: compare obstacle localisation methods on a labelled split.
# Every key can be overridden on the command line as key.sub=value.
data: null             # dataset split folder written by `vlink synth` (--data), e.g. data/balls/test
out: null              # report folder (--out): report.md, metrics.json, samples.csv, plots, config.yaml
model: null            # ONNX detector (--model) for the detector-box source; null = GT boxes only
methods:               # methods to compare (--methods sphere,kmeans,...)
  - sphere             # robust sphere fit (RANSAC + robust least squares): deploy this one
  - kmeans             # the paper's K-means centre of gravity (about 2r/3 in front of the centre)
  - kmeans+bc          # kmeans with the analytic 2r/3 bias pushed back along the ray
  - bbox_center        # depth at the box centre, deprojected (about r in front)
  - bbox_center+bc     # bbox_center pushed r back along the ray
method_options: {}     # per-method options, e.g. {sphere: {radius: 0.05}, bbox_center: {window: 7}}
jitter: [0.05, 0.1, 0.2]  # box-edge jitter fractions (--jitter); 0 entries are ignored (GT always runs)
iou: 0.5               # IoU at which a detector box matches a ground-truth ball
seed: 0                # seed of the jitter generator
max_frames: null       # evaluate the first N frames only (null = all)
min_visible_fraction: 0.0  # skip balls less visible than this (crowd balls are always skipped)
classes: null          # restrict to these classes, e.g. [blue_ball]; null = every class
depth_bands: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.5]  # edges [m] of the depth bands in the report
detector:
  conf_threshold: null # detector score threshold; null = the model's operating threshold
  threads: 2           # onnxruntime intra-op threads
