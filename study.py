"""Run a study: ``python study.py study=fusion`` (the steps of ``conf/study/fusion.yaml``:
world, prep, trainings, reports, each once under ``study.root``; a rerun resumes).
Settings: conf/study.yaml. Installed, ``cpbp-study`` is the same program."""

from cpbp.cli import study

if __name__ == "__main__":
    study()
