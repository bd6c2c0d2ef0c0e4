# vlink demo (make demo): a short experiment with the shipped detector in the loop.
# Keys are those of configs/sim/teleop.yaml (vlink run / vlink experiment); only the
# demo's differences are set here. Override any: vlink demo episodes=5
episodes: 3                   # randomised scenes per condition (4 conditions)
seed: 0
workers: 2                    # processes (2 cores)
plot: true
episode:
  time_limit_s: 20.0
perception:
  rate_hz: 30.0               # Kinect v2 frame rate [Hz]
  delay_s: 0.05               # frame -> estimate latency [s]
  detector:                   # vlink.runtime perception (keys: configs/runtime/perceive.yaml, perception)
    model: models/yolov2_balls.onnx
    method: sphere
    obstacle_classes: [blue_ball]
