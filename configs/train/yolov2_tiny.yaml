# vlink train: tiny YOLOv2 (yolov2-tiny.cfg layers) at output stride 16, the shipped default model.
# Sized to train in <= 30 minutes on a 2-core CPU from `vlink synth --frames 4000` (26 min 50 s
# with bfloat16 autocast on an AMX CPU and the compiled step; a CPU without bfloat16 trains in
# float32: 1.7-2.2x longer here; 13 epochs took 26.5 min without compiling).
# Every key may be overridden on the command line: `vlink train ... epochs=10 optim.lr=1e-3`.

data: null            # dataset root holding train/ and val/ (usually given by --data)
extra_train: []       # more training splits joined after data/train, e.g. another seed's
                      # [/data/balls_s2/train]; a split sharing a scene (same seed and frame)
                      # with another or with data's val/test is refused
out: runs/train       # output folder: best.pt, last.pt, results.csv, curves.png, config.yaml
seed: 0               # fixes model init, sample order, augmentation, multi-scale sizes
epochs: 15            # passes over the training split (3200 frames of `vlink synth --frames 4000`)
time_limit: 30        # minutes: train as many of the epochs as fit (null: all of them). The
                      # plan is made in the first epoch from timed steps, before the warm-up
                      # ends, and printed with its replay (`epochs=N time_limit=null`, the
                      # same run bit for bit); a slower spell later ends the run early at an
                      # epoch boundary (training/budget.py). The shipped model: all 15
                      # (time_limit=null channels_last=false, 26.8 min in bfloat16); a 2-core AVX2 CPU in
                      # float32 fits 8-10
batch_size: 8         # global batch; under torchrun it is split evenly over the processes
multiscale: 0         # +-k steps of 32 px around model.input_size, drawn per batch (0: off;
                      # the deployed camera and input size are fixed, so off by default)
ema_decay: 0.998      # exponential moving average of the weights (0: off); EMA weights ship
device: auto          # auto (CUDA when present, else CPU) | cpu | cuda
amp: true             # mixed precision: float16 on CUDA, bfloat16 on a CPU with AMX or
                      # AVX512-BF16 (1.7-2.2x faster steps on the 2-core VM), float32 elsewhere
compile: true         # torch.compile the network's forward + backward (inductor: g++ on a
                      # CPU, triton on CUDA; eager with a note where it cannot); steps
                      # 1.18-1.27x faster here,
                      # 20-60 s to compile, again for each new input shape; without it
                      # these 15 epochs would take ~31 min here
channels_last: true   # network and batches in NHWC memory: eager float32 steps 1.19-1.30x faster
                      # on a 2-core AVX2 EPYC, compiled ones the same, so there compile=false
                      # steps 1.1x faster (bench_train_step.py); false: the shipped run's NCHW
threads: null         # torch CPU threads (null: torch's default, all cores); 2 threads train
                      # 1.9x faster than 1 on a quiet 2-core machine, 1 is faster on a busy one
workers: 0            # DataLoader worker processes (0: load in the training process); workers
                      # are started afresh each epoch, so with cache_images their cache is
                      # refilled (every image decoded again) each epoch
cache_images: true    # keep decoded training images in memory (~0.65 MB each)
limit_train: null     # use only the first N training images, extra_train after data/train (smoke tests)
limit_val: null       # validate on the first N images only
val_every: 5          # validation mAP every N epochs (and always after the last); 400 val frames
                      # cost ~15 s, an eighth of an epoch
eval_conf: 0.001      # score threshold of the detections that mAP is computed from
eval_every_class: false  # true: mAP ranks every class of each box (Darknet's map), not only its best
anchor_seed: 0        # seed of the k-means (1 - IoU) anchor search over the training boxes

model:
  arch: tiny          # tiny (yolov2-tiny.cfg) | darknet19 (yolov2.cfg, with passthrough)
  width: 0.5          # channel multiplier (multiples of 8); ignored where channels are given
  stride: 16          # output stride: 16 puts a 15-30 px ball (half the test balls) in a cell
                      # of its own size; Darknet's 32 lost 29 % of them (recall 0.71)
  channels: [8, 16, 32, 64, 128, 128, 256]  # the seven 3x3 convs: width 0.5 up to stride 16,
                      # then 128/256 instead of 256/512 to pay for the 4x finer grid
  input_size: [448, 384]  # network input (W, H), multiples of 32; 512x424 letterboxes at 0.875
                      # (416x352, 15 epochs, eager: val mAP50-95 0.789; 448x384, 13 epochs,
                      # eager: 0.807; 448x384, 15 epochs, compiled: 0.8075, shipped; 512x448:
                      # 0.832, but blue_ball AP50 no higher and 8.6 ms a frame: models/README.md)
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
  scale: [1.0, 1.0]   # random affine scale range (zoom in crops the frame); [1, 1] and
                      # translate 0 skip the affine (the camera and ball sizes are those of the
                      # test frames; [0.8, 1.25] with translate 0.1 trained all 15 epochs in
                      # 29.5 min but lost validation, mAP50-95 0.804 against 0.8075:
                      # models/README.md; the affine costs ~1.6 ms a frame)
  translate: 0.0      # random affine shift, fraction of width/height
  min_box: 3.0        # boxes smaller than this [px] after the crop are dropped

optim:
  name: adamw         # adamw | sgd (nesterov momentum)
  lr: 0.003           # peak learning rate
  momentum: 0.9       # SGD momentum / AdamW beta1
  weight_decay: 0.0005  # on conv weights only
  warmup_epochs: 1.0  # linear warm-up of the learning rate
  final_lr_fraction: 0.05  # cosine decay ends at lr x this
  grad_clip: 10.0     # max gradient norm

loss:                 # Darknet region-layer scales, weighed as in a Darknet cfg (training/loss.py);
                      # the shipped model's: twice yolov2-tiny's 1, 5, 1, 0.01 on the squared
                      # terms, which is how vlink's loss weighed them before it took Darknet's ½
  coord_scale: 8.0    # box regression, times (2 - w h); Darknet uses 1 (measured, in the short
                      # CPU budget: at a quarter of this the IoU of boxes lagged the classes)
  object_scale: 10.0  # objectness of responsible predictions, target = IoU (rescore); Darknet 5
  noobject_scale: 2.0 # objectness of the others; Darknet 1
  class_scale: 1.0    # softmax cross-entropy of the classes; Darknet 1
  ignore_thresh: 0.6  # no no-object loss where the prediction's IoU with a true box > this
  prior_scale: 0.02   # pull towards the anchors during the first prior_images images; Darknet 0.01
  prior_images: 12800
