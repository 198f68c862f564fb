# python evaluate.py report=prediction 'report.checkpoints=[CKPT,...]'
# python evaluate.py report=planning report.networks.cmp=CKPT report.networks.noncond=CKPT
defaults:
  - _self_
  - data: synth_small
  - report: planning

seed: 0
out: outputs/eval/${hydra:runtime.choices.report}   # the report, its tables and pictures

hydra:
  run:
    dir: ${out}/.hydra-runs/${now:%Y%m%d-%H%M%S}
  job:
    name: evaluate   # the run folder's evaluate.log
    chdir: false
