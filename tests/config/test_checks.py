"""Every setting has a check of its values (prdc_torchrl/config/checks.py)."""

import dataclasses

import pytest
from omegaconf import OmegaConf

from prdc_torchrl.config import GROUPS
from prdc_torchrl.config.checks import CHECKS, UNCHECKED, invalid_settings
from prdc_torchrl.experiments.job import compose_config

SETTINGS = sorted({f"{group}.{field.name}" for group, options in GROUPS.items() for node in options.values()
                   for field in dataclasses.fields(node) if not field.name.startswith("_")})


def test_every_setting_has_a_check_or_a_reason_for_none():
    missing = [key for key in SETTINGS if key not in CHECKS and key not in UNCHECKED]
    assert not missing, f"settings without a check in prdc_torchrl/config/checks.py: {missing}"


def test_no_check_is_for_a_setting_that_does_not_exist():
    top = set(OmegaConf.to_container(compose_config([]), resolve=False))
    stale = [key for key in [*CHECKS, *UNCHECKED] if key not in SETTINGS and key not in top]
    assert not stale


@pytest.mark.parametrize("algorithm", sorted({name for name in GROUPS["loss"]}))
def test_every_default_passes_its_check(algorithm):
    assert invalid_settings(compose_config([f"algorithm={algorithm}"])) == []


def test_a_choice_names_the_implementations_values():
    assert CHECKS["loss.kernel"].says == "one of 'laplacian', 'gaussian'"
    assert not CHECKS["loss.kernel"]("epanechnikov")


def test_every_tuned_value_passes_its_check():
    # Read from the files, not composed: composing every (method, task) pair takes a minute.
    import yaml

    from prdc_torchrl.config import CONFIG_DIR
    from prdc_torchrl.config.runs import flatten

    bad = {}
    for path in sorted((CONFIG_DIR / "tuned").glob("*/*.yaml")):
        values = yaml.safe_load(path.read_text()) or {}
        values.pop("defaults", None)
        for key, value in flatten(values).items():
            if key in CHECKS and not CHECKS[key](value):
                bad[f"{path.parent.name}/{path.name}: {key}"] = value
            assert key in CHECKS or key in UNCHECKED, f"{path}: {key} is not a setting with a check"
    assert not bad
