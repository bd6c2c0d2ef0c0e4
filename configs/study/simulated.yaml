# vlink study simulate: a simulated study on 200 scenes of the paper's distribution
# (configs/sim/teleop.yaml's scene): 20 simulated participants, 10 skilled and 10 not,
# 10 recorded trials per condition each, with the calibrated human-operator model.
#   vlink study simulate configs/study/simulated.yaml --out runs/userstudy-200
participants:
  - {id: S00, skill: skilled}
  - {id: S01, skill: non-skilled}
  - {id: S02, skill: skilled}
  - {id: S03, skill: non-skilled}
  - {id: S04, skill: skilled}
  - {id: S05, skill: non-skilled}
  - {id: S06, skill: skilled}
  - {id: S07, skill: non-skilled}
  - {id: S08, skill: skilled}
  - {id: S09, skill: non-skilled}
  - {id: S10, skill: skilled}
  - {id: S11, skill: non-skilled}
  - {id: S12, skill: skilled}
  - {id: S13, skill: non-skilled}
  - {id: S14, skill: skilled}
  - {id: S15, skill: non-skilled}
  - {id: S16, skill: skilled}
  - {id: S17, skill: non-skilled}
  - {id: S18, skill: skilled}
  - {id: S19, skill: non-skilled}
conditions: [without, with]
trials: 10
practice_trials: 0
seed: 1
# each condition's k-th trial on the same scene and goal: the conditions compared scene by scene
same_scenes: true
time_limit_s: 150.0
