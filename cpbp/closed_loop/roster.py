"""The drivers of ``report=closed_loop`` (see :mod:`cpbp.closed_loop.report`): the planner
with the learned cost and each prediction, every ranker fitted on the fit data's IRL
windows, and a driver that always brakes."""

from __future__ import annotations

from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

from cpbp.closed_loop.drivers import AlwaysBrake, Oracle, PlannerDriver, RankerDriver, WindowDriver
from cpbp.data.cache import CacheSplit
from cpbp.parts import group_option
from cpbp.planning.predictors import CTRVPredictor, LoggedFuturePredictor
from cpbp.planning.rankers import load_weights
from cpbp.planning.run import decision_rows
from cpbp.planning.scored import score_windows
from cpbp.tasks import decisions_file, ensure_cache
from womd_tools.configs import conf_dir
from womd_tools.errors import ConfigError, InputError

D = TypeVar("D")


def fit_data(given: Any, data: DictConfig) -> DictConfig:
    """The data the rankers are fitted on: ``report.fit_data``, a ``conf/data`` option by
    name or a data config of its own, or (null) the evaluation's own."""
    if given is None:
        return data
    if isinstance(given, DictConfig):
        return given
    if isinstance(given, dict):
        return OmegaConf.create(given)
    path = conf_dir() / "data" / f"{given}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"report.fit_data={given}: no such data option; known: {known}")
    node = OmegaConf.load(path)
    assert isinstance(node, DictConfig)
    return node


def fitted_rankers(
    rankers: tuple[str, ...], fit: DictConfig, max_windows: int
) -> dict[str, WindowDriver]:
    """Every ranker named, fitted on at most ``max_windows`` IRL windows of ``fit``'s cache
    with the logged futures (as ``report=planning`` fits them), as a driver with the
    oracle."""
    if not rankers:
        return {}
    split = CacheSplit(ensure_cache(fit), "train")
    if len(split) == 0:
        raise InputError(
            f"{fit.root}: no train split to fit the rankers on; name a data option that has "
            "one (report.fit_data=synth_small) or report.rankers=[]"
        )
    rows = decision_rows(split, decisions_file(fit), eligible_only=True)[:max_windows]
    train = score_windows(split, rows, LoggedFuturePredictor())
    out: dict[str, WindowDriver] = {}
    for name in rankers:
        ranker = group_option("ranker", name)
        ranker.fit(train)
        out[f"{ranker.name} + oracle"] = RankerDriver(ranker, Oracle(), f"{ranker.name} + oracle")
    print(f"closed loop: {len(out)} rankers fitted on {len(train)} windows of {fit.root}")
    return out


def window_drivers(
    weights: str, networks: dict[str, str | None], rankers: dict[str, WindowDriver]
) -> dict[str, WindowDriver]:
    """The planner with the learned cost (``weights``) and the oracle, CTRV and each CMP
    checkpoint of ``networks`` as predictions; then ``rankers``; then one that brakes."""
    learned = load_weights(weights)
    out: dict[str, WindowDriver] = {
        "oracle + learned cost": PlannerDriver(learned, Oracle(), "oracle + learned cost"),
        "ctrv + learned cost": PlannerDriver(learned, CTRVPredictor(), "ctrv + learned cost"),
    }
    for kind, checkpoint in networks.items():  # cmp, noncond
        if checkpoint:
            name = f"{kind} + learned cost"
            predictor = group_option("prediction", kind, checkpoint=checkpoint)
            out[name] = PlannerDriver(learned, predictor, name)
    return out | rankers | {"always brake": AlwaysBrake()}


def chosen(drivers: dict[str, D], names: tuple[str, ...] | None, reference: str) -> dict[str, D]:
    """The drivers ``report.drivers`` names, the reference first (every one for null)."""
    if names is None:
        return drivers
    if not names:  # the reference alone compares nothing (and its GIF has no other side)
        raise ConfigError("report.drivers=[]: name at least one driver, or null for every one")
    if unknown := sorted(set(names) - set(drivers)):
        known = list(drivers)
        raise ConfigError(f"report.drivers: no such drivers {unknown}; the drivers: {known}")
    return {n: d for n, d in drivers.items() if n == reference or n in names}
