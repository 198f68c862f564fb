"""Evaluate: ``python evaluate.py report=prediction 'report.checkpoints=[CKPT]'`` (prediction
metrics of CMP checkpoints) or ``python evaluate.py report=planning
report.networks.cmp=CKPT`` (the planning report). Settings: conf/evaluate.yaml; each report
is the function its ``report._target_`` names. Installed, ``cpbp-evaluate`` is the same
program."""

from cpbp.cli import evaluate

if __name__ == "__main__":
    evaluate()
