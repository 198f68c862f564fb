# A study (cpbp/study.py): the steps of an experiment under one root, each run once.
#   python study.py study=fusion
#   python study.py study=fusion study.root=outputs/fusion_b study.seeds=[1,2]
#   python study.py study=power "study.skip=[closed loop]"   # leave steps out this time
defaults:
  - _self_
  - study: fusion

study:
  skip: []          # names of steps not run this time (a later run without them runs them)

hydra:
  run:
    dir: ${study.root}/.study/hydra/${now:%Y%m%d-%H%M%S}
  job:
    name: study
    chdir: false
