# vlink run / vlink experiment: simulated teleoperation with the virtual-link shared controller.
# Units: metres, radians unless a key says deg, seconds, newtons. World = robot base, z up.
# Override any key on the command line: vlink run --out DIR controller.threshold_m=0.2

arm:
  tool_offset: [0.0, 0.0, 0.145]  # tool point in the flange link's frame (flange face at z=0.045: a 10 cm tool)
  tool_radius_m: 0.025            # radius of the tool's collision capsule (flange face to tool point)
  control_rate_hz: 500            # controller and kinematic integration rate (q <- q + qdot dt)

controller:
  threshold_m: 0.175        # d: activation distance and virtual link length (paper: 0.175 m)
  k_lin: 1.0                # K, linear part: master velocity -> tool velocity scale
  k_ori: 5.0                # K, angular part: orientation-hold gain [1/s] (the tool keeps its start orientation)
  lam_max: 0.05             # DLS damping at a singularity (lambda of eq. 1)
  lam_min: 0.001            # DLS damping far from singularities
  manipulability_w0: 0.01   # damping grows below this manipulability sqrt(det(J J^T))
  virtual_weight: 0.001     # w_v: cost of a virtual joint relative to the arm (1.0 with arm_metric joint = plain projection)
  arm_metric: cartesian     # arm block of the weighting: cartesian (J^T J + mu I) or joint (identity)
  arm_metric_reg: 0.001     # mu of the cartesian metric
  m_gain: 1.0               # scale of M = m_gain [I; 0] in eq. (5)
  hold_orientation: true    # stack the orientation with the virtual tip in the projected task
  drift_gain: 10.0          # k of the tip drift correction xdot_v = k (p_obs - p_tip) + v_obs [1/s]
  drift_max_speed: 0.3      # saturation of xdot_v [m/s] (obstacle inside the threshold at start)
  activate_cos: 0.0         # activate within d when cos(command, towards obstacle) > this
  release_cos: 0.1          # deactivate when cos(command, towards obstacle) < -release_cos (hysteresis)
  release_margin_m: 0.03    # also deactivate when the tool is this far beyond d (estimate jumped away)
  bias_ratio: 1.0           # head-on deadlock: tangential speed kept >= bias_ratio x inward speed
  bias_direction: [0.0, 0.0, 1.0]  # direction of that bias before projection on the sphere (up: over the ball)
  min_elevation_deg: -15.0  # under-passing guard: no sliding lower than this below the obstacle centre (-90: off)
  command_max_speed: 0.5    # master commands faster than this [m/s] are scaled down to it
  command_deadband: 0.0001  # commands slower than this [m/s] count as "not moving" for (de)activation
  stale_after_s: 0.25       # an estimate older than this is stale
  stale_policy: hold        # stale estimate near the tool: hold (use the last one) or stop (arm holds still)
  joint_limit_margin_deg: 2.0  # a joint this close to its range limit and moving out is locked for the step
  reanchor_rad: 0.5         # fold the virtual joint angles into the chain's anchor beyond this

feedback:
  damping: [30.0, 30.0, 30.0]  # K_m of eq. (6), diagonal [N s/m] (Omega.7: about 30)
  f_max: 12.0                  # device saturation [N] (Omega.7: 12 N)

operator:
  speed: 0.15               # cruise speed of the simulated operator [m/s]
  approach_gain: 1.5        # slows down near the goal: v = min(speed, gain x distance) [1/s]
  reaction_delay_s: 0.15    # the operator acts on what it saw this long ago
  rate_hz: 100              # the operator's decision rate
  heading_noise: 0.15       # std of the heading noise [rad] (Ornstein-Uhlenbeck)
  noise_tau_s: 0.5          # correlation time of the heading noise
  guess_sigma_m: 0.02       # careful operator: std of its guess of the obstacle centre [m]
  careful_margin_m: 0.10    # careful operator: clearance it keeps from its guessed ball surface
  careful_speed_factor: 0.85  # careful operator: speed factor near the obstacle

perception:
  noise_sigma_m: 0.0        # oracle: std of the centre noise per axis [m] (localiser-like: 0.003)
  delay_s: 0.0              # oracle: latency from measurement to availability [s] (e.g. 0.033)
  rate_hz: 30.0             # perception rate (Kinect v2: 30 Hz)
  detector: {}              # --perception detector: its typed config (every key: the perception
                            # section of configs/runtime/perceive.yaml; source.type picks the camera)

scene:
  start: [0.41, -0.41, 0.45]  # tool start (tool pointing down)
  goals:                      # goal balls (the goal point is the ball centre); one drawn per episode
    red_ball: [0.526, 0.245, 0.45]
    yellow_ball: [0.56, 0.15, 0.45]
    white_ball: [0.578, 0.05, 0.45]
  goal_radius_m: 0.03         # goal balls' radius (plots, and what a detector sees)
  obstacle_radius_m: [0.04, 0.08]  # obstacle radius range
  obstacle_along: [0.4, 0.6]       # obstacle position along start->goal (fraction)
  obstacle_lateral: [-0.6, 0.6]    # horizontal offset from the line, in obstacle radii (0: head-on)
  obstacle_vertical: [-0.3, 0.3]   # vertical offset from the line, in obstacle radii
  obstacle_speed: 0.0              # moving obstacle: speed of a horizontal drift [m/s]; with
                                   # the detector perception also set
                                   # perception.detector.tracking.motion=constant_velocity
                                   # (the static tracker trails it: docs/runtime.md)

episode:
  time_limit_s: 20.0        # an episode fails when the goal is not reached by then
  goal_tolerance_m: 0.02    # success: tool within this of the goal

perception_kind: oracle     # oracle | detector (--perception)
operators: [direct]         # simulated operators to run (--operator)
avoidance: [true]           # with (true) and/or without (false) the virtual link (--no-avoidance)
episodes: 4                 # randomised scenes per condition (--episodes)
seed: 0                     # seed of scenes and noise (--seed)
workers: 0                  # processes; 0 = one per core, at most 8 (--workers)
plot: true                  # write top_view.png and completion_times.png
