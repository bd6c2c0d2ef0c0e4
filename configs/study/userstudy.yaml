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
# human-operator model of simulated participants (vlink.userstudy.human), per skill group
# where it differs; depth_sigma_m and time_scale are calibrated (vlink study calibrate)
human: {}
# how simulated participants fill the NASA-TLX (vlink.userstudy.answers)
answers: {}
