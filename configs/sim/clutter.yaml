# vlink run / vlink experiment on the wide scene distribution: one to four balls anywhere
# round the arm's route (on the path, above it, below it, towards the base, outward, resting
# on the table), some moving at up to 0.3 m/s, start and goal heights of 0.3-0.6 m.
# Every key of configs/sim/teleop.yaml applies; these are the ones that differ.
#   vlink run configs/sim/clutter.yaml --episodes 500 --out runs/clutter

scene:
  kind: clutter
  clutter:
    balls: [1, 4]                   # number of balls per scene (inclusive range)
    radius_m: [0.04, 0.08]          # ball radius range
    height_m: [0.30, 0.60]          # start and goal heights (tool point, world z)
    start_range_m: [0.45, 0.65]     # start's distance from the base axis
    start_angle_deg: [-65.0, -35.0] # start's azimuth (0 along +x, the table's middle)
    goal_range_m: [0.45, 0.65]      # goal's distance from the base axis
    goal_angle_deg: [0.0, 30.0]     # goal's azimuth
    placement_weights: {path: 3, above: 2, below: 1, base: 1, outward: 1, table: 1}
    offset_m: [0.0, 0.25]           # off-path placements: surface gap from the path
    moving_fraction: 0.3            # share of balls that move (constant velocity)
    speed_mps: [0.05, 0.3]          # their speed range
    start_clearance_m: 0.03         # a ball closer than this to a link at the start is drawn again
    blind_s: 0.5                    # ... a moving one closer than that plus speed x blind_s (the perception's first report)
operators: [direct, careful]
avoidance: [true]
