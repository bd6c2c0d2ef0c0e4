# vlink train: full YOLOv2 (yolov2.cfg: Darknet-19 with the passthrough layer) at width 1.
# Needs a GPU to train in reasonable time (about 50 GFLOPs per 416x352 image).
# Every key may be overridden on the command line: `vlink train ... epochs=10 optim.lr=1e-3`.

data: null            # dataset root holding train/ and val/ (usually given by --data)
extra_train: []       # more training splits joined after data/train, e.g. another seed's
                      # [/data/balls_s2/train]; a split sharing a scene (same seed and frame)
                      # with another or with data's val/test is refused
out: runs/train       # output folder: best.pt, last.pt, results.csv, curves.png, config.yaml
seed: 0               # fixes model init, sample order, augmentation, multi-scale sizes
epochs: 60            # passes over the training split
batch_size: 16        # global batch; under torchrun it is split evenly over the processes
multiscale: 2         # +-k steps of 32 px around model.input_size, drawn per batch (0: off)
ema_decay: 0.999      # exponential moving average of the weights (0: off); EMA weights ship
device: auto          # auto (CUDA when present, else CPU) | cpu | cuda
amp: true             # mixed precision: float16 on CUDA, bfloat16 on a CPU with AMX or
                      # AVX512-BF16 (measured for the tiny model only), float32 elsewhere
compile: false        # torch.compile the training step (measured for the tiny model only)
channels_last: false  # NHWC memory: a step 0.93x as fast on a 2-core AVX2 CPU (1.19x for tiny)
threads: null         # torch CPU threads (null: torch's default, all cores)
workers: 0            # DataLoader worker processes (0: load in the training process); workers
                      # are started afresh each epoch, so with cache_images their cache is
                      # refilled (every image decoded again) each epoch
cache_images: true    # keep decoded training images in memory (~0.65 MB each)
limit_train: null     # use only the first N training images (smoke tests)
limit_val: null       # validate on the first N images only
val_every: 1          # validation mAP every N epochs (and always after the last)
eval_conf: 0.001      # score threshold of the detections that mAP is computed from
eval_every_class: false  # true: mAP ranks every class of each box (Darknet's map), not only its best
anchor_seed: 0        # seed of the k-means (1 - IoU) anchor search over the training boxes

model:
  arch: darknet19     # tiny (yolov2-tiny.cfg) | darknet19 (yolov2.cfg, with passthrough)
  width: 1.0         # channel multiplier (multiples of 8): 1.0 is Darknet-19 as published
  input_size: [416, 352]  # network input (W, H), multiples of 32; 512x424 letterboxes at 0.8125
  num_anchors: 5      # anchors found by k-means, stored in the checkpoint and ONNX metadata

post:                 # the deployed operating point (recorded in the ONNX metadata)
  conf_threshold: 0.25  # score = objectness x class probability
  nms_iou: 0.45       # per-class NMS IoU threshold
  max_det: 100        # detections kept per image

augment:
  enabled: true       # false switches every augmentation off
  hue: 0.015          # HSV jitter: hue shift, fraction of the circle (small: the classes
                      # differ by colour)
  saturation: 0.4     # saturation gain in 1 +- this
  value: 0.3          # value (exposure) gain in 1 +- this
  flip_lr: 0.5        # probability of a left-right flip (boxes flip too)
  scale: [0.8, 1.25]  # random affine scale range (zoom in crops the frame)
  translate: 0.1      # random affine shift, fraction of width/height
  min_box: 3.0        # boxes smaller than this [px] after the crop are dropped

optim:
  name: adamw         # adamw | sgd (nesterov momentum)
  lr: 0.001           # peak learning rate
  momentum: 0.9       # SGD momentum / AdamW beta1
  weight_decay: 0.0005  # on conv weights only
  warmup_epochs: 1.0  # linear warm-up of the learning rate
  final_lr_fraction: 0.05  # cosine decay ends at lr x this
  grad_clip: 10.0     # max gradient norm

loss:                 # Darknet region-layer scales (yolov2-tiny's), weighed as in a Darknet cfg
  coord_scale: 1.0    # box regression, times (2 - w h)
  object_scale: 5.0   # objectness of responsible predictions, target = IoU (rescore)
  noobject_scale: 1.0 # objectness of the others
  class_scale: 1.0    # softmax cross-entropy of the classes
  ignore_thresh: 0.6  # no no-object loss where the prediction's IoU with a true box > this
  prior_scale: 0.01   # pull towards the anchors during the first prior_images images
  prior_images: 12800
