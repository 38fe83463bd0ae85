r"""Hydra structured configs of ``prdc-train``, one module per algorithm.

The config groups are ``dataset``, ``network``, ``loss``, ``optim``, ``trainer`` and
``logger`` (this package), and ``task``, ``algorithm``, ``tuned`` and
``hydra/launcher`` (YAML files in ``conf/``). Each dataclass is the keyword signature
of the factory its ``_target_`` names in :mod:`prdc_torchrl.algorithms`, so every key a
user can set reaches a real argument; each field's default mirrors the default of the
argument it reaches, or is chosen here with its source (:mod:`._fields`), and
``tests/config/`` checks both. An algorithm's per-task values are in
``conf/tuned/<algorithm>/<task>.yaml``.

These modules import no implementation: composing a config (``prdc-train --help``)
loads neither torch nor TorchRL. The dataclasses are written by hand rather than
generated from the signatures (hydra-zen's ``builds``): generating them would import
every implementation to compose a config, and hydra-zen is not among this project's
dependencies.
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from prdc_torchrl.config import awac, bc, bcq, bear, common, cql, doge, iql, runs, spot, td3
from prdc_torchrl.config.paths import CONFIG_DIR

__all__ = ["CONFIG_DIR", "GROUPS", "register_configs"]

#: group -> option -> config dataclass.
GROUPS = {
    "dataset": {"offline": common.DatasetConfig},
    "trainer": {"offline": common.TrainerConfig},
    "logger": {
        "csv": common.LoggerConfig,
        "tensorboard": common.LoggerConfig,
        "none": common.LoggerConfig,
        "wandb": common.WandbLoggerConfig,
    },
    "network": {
        "td3": td3.TD3NetworkConfig,
        "bc": bc.BCNetworkConfig,
        "bear": bear.BEARNetworkConfig,
        "iql": iql.IQLNetworkConfig,
        "cql": cql.CQLNetworkConfig,
        "bcq": bcq.BCQNetworkConfig,
        "awac": awac.AWACNetworkConfig,
        "spot": spot.SPOTNetworkConfig,
        "doge": doge.DOGENetworkConfig,
    },
    "loss": {
        "prdc": td3.PRDCLossConfig,
        "td3bc": td3.TD3BCLossConfig,
        "td3": td3.TD3LossConfig,
        "bc": bc.BCLossConfig,
        "bear": bear.BEARLossConfig,
        "iql": iql.IQLLossConfig,
        "cql": cql.CQLLossConfig,
        "bcq": bcq.BCQLossConfig,
        "awac": awac.AWACLossConfig,
        "spot": spot.SPOTLossConfig,
        "doge": doge.DOGELossConfig,
    },
    "optim": {
        "td3": td3.TD3OptimConfig,
        "bc": bc.BCOptimConfig,
        "bear": bear.BEAROptimConfig,
        "iql": iql.IQLOptimConfig,
        "cql": cql.CQLOptimConfig,
        "bcq": bcq.BCQOptimConfig,
        "awac": awac.AWACOptimConfig,
        "spot": spot.SPOTOptimConfig,
        "doge": doge.DOGEOptimConfig,
    },
}


def register_configs() -> None:
    """Stores every option of :data:`GROUPS` in Hydra's ConfigStore, and registers the
    resolvers that name run directories (:mod:`prdc_torchrl.config.runs`)."""
    from omegaconf import OmegaConf

    OmegaConf.register_new_resolver("prdc_variant", runs.variant, replace=True)
    OmegaConf.register_new_resolver("prdc_sweep_variant", runs.sweep_variant, replace=True)
    store = ConfigStore.instance()
    for group, options in GROUPS.items():
        for name, node in options.items():
            if group == "logger" and node is common.LoggerConfig:
                node = node(backend=name)
            store.store(group=group, name=name, node=node)
