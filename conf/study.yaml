# A study (cpbp/study.py): the steps of an experiment under one root, each run once.
#   python study.py study=fusion
#   python study.py study=fusion study.root=outputs/fusion_b study.seeds=[1,2]
defaults:
  - study: fusion
  - _self_

hydra:
  run:
    dir: ${study.root}/.study/hydra/${now:%Y%m%d-%H%M%S}
  job:
    name: study
    chdir: false
