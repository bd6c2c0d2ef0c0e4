# vlink teleop: a live session (vlink.teleop.config.SessionConfig). Every key has a default;
# this file sets the ones a session is usually run with.

# the simulated world, shared controller and perception: the study's keys
# (configs/sim/teleop.yaml documents them)
sim:
  perception_kind: oracle      # oracle | detector (--perception)
  episode:
    time_limit_s: 90.0         # a trial ends as a timeout after this long [s]
    goal_tolerance_m: 0.02     # the goal is reached within this distance [m]
  controller:
    stale_policy: stop         # a live arm stops when the perception goes quiet

# the master device, by type: keyboard | gamepad | spacemouse | forcedimension (--device);
# each type's own keys (rate.scale_mps, rate.deadband, timeout_s, mode, gain, ...) are in
# docs/teleop.md
device:
  type: keyboard

avoidance: true                # eq. (5)'s virtual link (--no-avoidance: eq. (1) only)

robot:
  type: kinematic_iiwa         # the arm behind the Robot seam (the study's robot registry)

screens:
  renderer: auto               # auto (EGL, else TinyRenderer) | egl | tiny
  hand_eye_size: [192, 144]    # each hand-eye camera [px]
  kinect_size: [256, 212]      # the Kinect view as shown (the detector sees 512x424) [px]
  experimenter_size: [320, 240]
  rate_hz: 15.0                # hand-eye screens and the page's state [Hz]
  experimenter_rate_hz: 5.0    # the experimenter's orbit view [Hz] (0: never)
  jpeg_quality: 70
  worker_timeout_s: 5.0        # a render worker silent this long is dead [s]
  viewer_rate_hz: 30.0         # ticks per second at most to the rerun view (--viewer) [Hz]

server:
  port: 8765                   # on 127.0.0.1 only; 0 picks a free port
  extra_tabs: watch            # a second tab watches (watch) or is turned away (refuse)

trials:
  schedule: []                 # goal names in order (red_ball, yellow_ball, white_ball); [] random
  motion_mps: 0.005            # the timer starts when the tool first moves faster [m/s]
  seed: 0                      # the drawn scenes

loop:
  rate_hz: 500.0               # control rate on the wall clock [Hz]
  spin_s: 0.0003               # the clock spins, not sleeps, this long before a tick [s]
  realtime_priority: 0         # 1-99: the loop's thread under SCHED_FIFO (root / CAP_SYS_NICE)
  stop_after_s: 0.25           # a step this late [s] stops the arm

experimenter_view: true        # false: no tab shows the experimenter's 3-D view
