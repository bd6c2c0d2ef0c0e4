# vlink perceive: the perception process (detection PC of the paper, sec. 4.1).
# Every key can be overridden on the command line: vlink perceive transport.port=6000
perception:
  model: models/yolov2_balls.onnx   # exported detector (vlink export); repo-relative or absolute
  detector_kind: onnx         # onnx (deployed) | color (learning-free reference, for tests)
  threads: 1                  # onnxruntime intra-op threads
  conf_threshold: null        # null: the model's operating threshold (ONNX metadata)
  obstacle_classes: [blue_ball]
  method: sphere              # obstacle classes: sphere | kmeans | kmeans+bc | bbox_center | bbox_center+bc
  others_method: bbox_center+bc   # other balls (they only vote on a track's class)
  rate_hz: 30.0               # Kinect v2 frame rate [Hz]
  latency_s: 0.05             # frame -> estimate latency on the simulation clock [s]
  source:                     # where the frames come from (vlink.runtime.sources), by type:
    type: kinect_sim          # kinect_sim: the simulated Kinect v2, shown each scene; keys
                              #   renderer (auto | egl | tiny), depth_noise (true: Kinect v2
                              #   noise), shadows (false: the EGL shadow pass is more than
                              #   half a frame; the detector is trained with and without)
                              # replay_lerobot: a vlink run --record folder; keys root,
                              #   episodes (null: all)
                              # replay_dataset: a vlink synth split; keys split, rate_hz,
                              #   start, max_frames
                              # realsense: an Intel RealSense; keys bag (a .bag to play
                              #   back; null: the live camera), serial, width, height, fps,
                              #   T_world_cam (the camera's mount, 4x4), timeout_s
  sigma_floor_m: 0.003        # least reported 1-sigma of a centre [m]
  mode: inprocess             # (controller side) inprocess | tcp
  pipelined: true             # (in process) detect frame k in a worker thread while frame k+1
                              # renders; the same estimates at the same times, faster
  tracking:
    min_score: 0.3            # detections below this score are ignored
    radius_range: [0.015, 0.12]   # plausible fitted ball radius [m]
    workspace_min: [-0.2, -1.0, -0.2]   # plausible ball centres, world frame [m]
    workspace_max: [1.6, 1.0, 1.2]
    depth_tol_m: 0.04         # |front-surface depth - (z_c - r)| allowed [m]
    assoc_gate_m: 0.08        # association gate between a detection and a track [m]
    confirm_hits: 2           # hits before a track is reported
    forget_misses: 15         # frames seeing through a track's place before it is dropped
    process_noise_m2ps: 1.0e-5   # random-walk variance rate of a ball centre [m^2/s]
    sigma_growth_mps: 0.02    # growth of the reported sigma with the age of the last hit [m/s]
    motion: static            # static (the paper's still obstacle) | constant_velocity
                              # (moving balls: the estimates carry a velocity)
    accel_noise_m2ps3: 0.01   # constant_velocity: white-acceleration noise density [m^2/s^3]
    init_speed_sigma_mps: 0.5 # constant_velocity: speed sigma of a new track [m/s]
    max_coast_s: 0.25         # constant_velocity: a track coasts this long after its last
                              # hit, then holds [s]
  faults:
    drop_frac: 0.0            # fraction of frames lost
    extra_latency_s: 0.0      # added latency [s]
    false_per_frame: 0.0      # mean false obstacle-class boxes per frame
    misclass_frac: 0.0        # fraction of other balls relabelled as the obstacle class
    garbage_frac: 0.0         # fraction of estimates replaced by garbage bytes on the socket
  # (perception.transport is the controller side's, for mode: tcp in the controller's
  # config; vlink perceive serves on the top-level transport below)
transport:
  host: 127.0.0.1             # loopback only: estimates are unauthenticated
  port: 5555
  frame_timeout_s: 0.5        # (unused by the server)
  reconnect_s: 0.1            # (unused by the server)
  connect_wait_s: 15.0        # (unused by the server: how long a TCP study waits for it)
max_frames: null              # stop after this many frames (null: serve until Ctrl-C)
idle_exit_s: null             # stop after this long without a frame [s] (null: never)
seed: 0                       # faults and depth noise
progress: true
out: null                     # a replay source: where estimates.jsonl and summary.json go
