"""Every option of every config group composes and instantiates (the template's habit)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cpbp.models.cmp import CMP, CMPConfig
from cpbp.models.fusion import Fusion
from cpbp.parts import function
from cpbp.tasks import train_network

CONF = Path(__file__).resolve().parents[3] / "conf"


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def _compose(name: str, *overrides: str):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name, overrides=list(overrides), return_hydra_config=False)


@pytest.mark.parametrize("fusion", _options("fusion"))
def test_every_fusion_instantiates_and_builds_a_network(fusion):
    cfg = _compose("train", f"fusion={fusion}")
    module = instantiate(cfg.fusion)(dim=16, heads=2, ff=32, dropout=0.0)
    assert isinstance(module, Fusion)
    assert module.name == fusion
    net = CMP(CMPConfig(dim=16, heads=2, ff=32, fusion=cfg.fusion._target_))
    assert type(net.fusion) is type(module)


@pytest.mark.parametrize("prediction", _options("prediction"))
@pytest.mark.parametrize("ranker", _options("ranker"))
def test_every_prediction_and_ranker_composes(prediction, ranker, tmp_path):
    cfg = _compose("train", "model=irl", f"prediction={prediction}", f"ranker={ranker}")
    made = instantiate(cfg.ranker)
    assert hasattr(made, "fit")
    assert hasattr(made, "scores")
    if cfg.prediction._target_.endswith("CMPPredictor"):  # give it a real checkpoint
        from cpbp.training.cmp_module import CMPModule

        fusion = "early" if cfg.prediction.conditional else "none"
        module = CMPModule({"dim": 16, "heads": 2, "ff": 32, "fusion": fusion})
        path = tmp_path / "net.ckpt"
        torch.save(
            {"hyper_parameters": dict(module.hparams), "state_dict": module.state_dict()}, path
        )
        cfg.prediction.checkpoint = str(path)
    predictor = instantiate(cfg.prediction)
    assert hasattr(predictor, "predict")


@pytest.mark.parametrize("report", _options("report"))
def test_every_report_composes(report):
    cfg = _compose("evaluate", f"report={report}", "++report.world=W")
    assert callable(function(cfg.report, "report"))


@pytest.mark.parametrize("data", _options("data"))
def test_every_data_option_names_its_prepare_job(data):
    cfg = _compose("train", f"data={data}")
    job = str(cfg.data.prepare).split("=", 1)[1]
    assert (CONF.parent / "jobs" / f"{job}.yaml").is_file()


def test_trainer_gpu_composes_with_fast_dev_run():
    cfg = _compose("train", "trainer=gpu", "debug=fast_dev_run")
    assert cfg.trainer.accelerator == "gpu"
    assert cfg.trainer.fast_dev_run is True


@pytest.mark.parametrize("fusion", _options("fusion"))
def test_every_fusion_trains_one_fast_dev_run_batch(synth_cache, tmp_path, fusion):
    cfg = _compose(
        "train",
        f"fusion={fusion}",
        "experiment=smoke",
        "debug=fast_dev_run",
        f"data.root={synth_cache}",
        "data.prepare=null",
        "logger.tensorboard=false",
    )
    assert "train/loss" in train_network(cfg, tmp_path)


def test_a_report_or_task_that_does_not_import_is_refused_in_one_line():
    from womd_tools.errors import ConfigError

    with pytest.raises(
        ConfigError, match=r"'cpbp.tasks.nothing': cannot import it \(module"
    ) as err:
        function({"_target_": "cpbp.tasks.nothing"}, "model.task")
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="no _target_"):
        function({}, "report")
    with pytest.raises(ConfigError, match="is not a function"):
        function({"_target_": "cpbp.tasks.__doc__"}, "model.task")
