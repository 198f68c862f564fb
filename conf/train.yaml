# python train.py model=cmp fusion=early [experiment=smoke] [trainer=gpu] [key=value...]
# python train.py model=irl prediction=cmp prediction.checkpoint=CKPT ranker=maxent
defaults:
  - _self_
  - data: synth_interactive   # synth_small: the demo's 8 scenarios; sample: the real records
  - model: cmp
  - fusion: early
  - trainer: cpu
  - logger: default
  - callbacks: default   # early_stopping: the same and early stopping
  - optional prediction: null   # model=irl: cmp | noncond | ctrv | oracle
  - optional ranker: null       # model=irl: maxent | maxmargin | manual | idm_mobil | nn_classifier | nn_regressor
  - optional experiment: null
  - optional debug: null

seed: 0
ckpt_path: null          # resume from a checkpoint (loaded with weights_only=True)
test: true               # evaluate on the test split after fitting

hydra:
  run:
    dir: outputs/train/${model.name}-${hydra:runtime.choices.fusion}/${now:%Y%m%d-%H%M%S}
  job:
    name: train   # the run folder's train.log
    chdir: false
