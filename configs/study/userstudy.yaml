# vlink study: the study with people of the paper's Sec. 4.2 (8 participants, 4 skilled).
# Participants are pseudonyms (never names): the id names the participant's folder.
participants:
  - {id: P01, skill: skilled}
  - {id: P02, skill: non-skilled}
  - {id: P03, skill: skilled}
  - {id: P04, skill: non-skilled}
  - {id: P05, skill: skilled}
  - {id: P06, skill: non-skilled}
  - {id: P07, skill: skilled}
  - {id: P08, skill: non-skilled}
# without: the operator alone (eq. 1); with: the obstacle avoidance (eq. 5). Each
# participant runs both, in a balanced Latin square order (P01 without first, P02 with first).
conditions: [without, with]
# recorded trials per condition, after practice_trials unrecorded ones
trials: 3
practice_trials: 1
# goal balls drawn per trial (uniformly, from the participant's seeded generator)
goals: [red_ball, yellow_ball, white_ball]
# seed of every participant's plan (goals, scenes) and of the simulated participants
seed: 0
# true: every condition's k-th trial on the same goal and scene (paired; people may remember it)
same_scenes: false
# a trial that has not reached its goal by then ends (censored: no completion time) [s]
time_limit_s: 150.0
# the simulated trials' control rate [Hz] (100: the same trials as 500 at a fifth of the cost)
control_rate_hz: 100.0
# the simulated trials' teleop config (YAML path; null: configs/sim/teleop.yaml's defaults)
teleop: null
# human-operator model of simulated participants (vlink.userstudy.human; docs/userstudy.md)
human:
  reaction_delay_s: 0.25     # each sub-movement is planned from the tool seen this long ago [s]
  fitts_a_s: 0.4             # Fitts's law T = a + b log2(A/W + 1): a [s]
  fitts_b_s: {skilled: 1.0, non-skilled: 1.4}   # b [s/bit] per skill group
  target_width_m: 0.02       # W: the goal's tolerance [m]
  submove_fraction: 0.6      # a sub-movement covers this fraction of the way to its via-point
  dwell_s: {skilled: 1.5, non-skilled: 2.2}     # checking the screens between sub-movements [s]
  time_scale: 1.2088         # multiplies a, b and the dwell: calibrated on the paper's 50.64 s
  depth_sigma_m: {skilled: 0.08, non-skilled: 0.1875}   # depth error of the ball: calibrated [m]
  lateral_sigma_m: 0.008     # the belief's error in every direction [m]
  margin_m: 0.04             # clearance kept round the believed ball (plus its and the tool's radii) [m]
  view_range_m: 0.25         # the ball enters the hand-eye cameras within this distance [m]
  caution_m: 0.12            # sub-movements starting this near the believed surface are slower [m]
  caution_slowdown: 2.0      # ... by this factor (the steering law)
  heading_noise: 0.05        # motor noise: direction [rad] and relative amplitude of a sub-movement
  max_speed: 0.12            # peak speed of a sub-movement [m/s]
  trust_avoidance: true      # with the algorithm: head straight for the goal (false: detour as without)
# how simulated participants fill the NASA-TLX (vlink.userstudy.answers): rating of subscale s =
# base + per_collision * collision rate + per_near_miss * near-miss rate
#        + per_log_time * ln(mean time / reference_time_s) + [non-skilled] non_skilled_offset + noise
answers:
  base: {mental: 35, physical: 20, temporal: 25, performance: 20, effort: 30, frustration: 20}
  per_collision: {mental: 10, physical: 2, temporal: 5, performance: 25, effort: 8, frustration: 30}
  per_log_time: {mental: 10, physical: 8, temporal: 15, performance: 5, effort: 15, frustration: 8}
  reference_time_s: 40.0
  near_miss_m: 0.05          # a trial that came this near the ball without touching it [m]
  per_near_miss: {mental: 8, physical: 0, temporal: 2, performance: 4, effort: 4, frustration: 8}
  non_skilled_offset: 8.0
  participant_sigma: 6.0     # a participant's response bias, drawn once (sd, rating points)
  answer_sigma: 4.0          # each rating's own noise (sd, rating points)
  choice_temperature: 0.5    # the pairwise picks' Bradley-Terry temperature
