"""How the package installs and how its test suite treats warnings."""

import re
import sys
import warnings

import pytest
from tensordict import TensorDict

def test_a_warning_raised_in_the_package_fails_the_suite(tmp_path):
    # The index warns when its cache cannot be written (here: its directory is a file).
    import torch

    from prdc_torchrl import NearestNeighborTransform

    blocked = tmp_path / "file"
    blocked.write_text("")
    data = TensorDict(observation=torch.arange(40.0).reshape(20, 2), action=torch.zeros(20, 1), batch_size=[20])
    with pytest.raises(UserWarning, match="cannot be written"):
        # The lists are built in a background thread; wait() re-raises what stopped it.
        NearestNeighborTransform(beta=1.0, state_candidates=4, cache_dir=blocked / "index").build(data).wait()


def test_a_third_party_deprecation_is_shown_not_raised():
    # wandb 0.31 imports an opentelemetry module that opentelemetry-api 1.46.1 deprecates;
    # the suite went red on a fresh install the day that release came out.
    import torch

    module = sys.modules[torch.nn.utils.weight_norm.__module__]
    module.__dict__.pop("__warningregistry__", None)  # shown once per place: show it again
    with warnings.catch_warnings(record=True) as seen:
        torch.nn.utils.weight_norm(torch.nn.Linear(2, 2))  # deprecated by torch 2.x
    assert [w.category for w in seen] == [FutureWarning]


# ------------------------------------------------------------------ the wheel
import configparser  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import zipfile  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _setup_cfg() -> configparser.ConfigParser:
    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    return setup


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )
    (path,) = out.glob("*.whl")
    return path


def test_the_wheel_ships_every_config_file(wheel):
    # A non-editable install once failed: MissingConfigException ... site-packages/conf.
    shipped = {n.removeprefix("prdc_torchrl/conf/") for n in zipfile.ZipFile(wheel).namelist()
               if n.startswith("prdc_torchrl/conf/")}
    in_tree = {str(p.relative_to(ROOT / "conf")) for p in (ROOT / "conf").rglob("*.yaml")}
    assert shipped == in_tree and "config.yaml" in shipped


def test_a_regular_install_finds_its_configs_and_runs_its_commands(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target)}
    code = ("import prdc_torchrl, prdc_torchrl.config as c; print(prdc_torchrl.__file__); print(c.CONFIG_DIR); "
            "from prdc_torchrl.experiments.job import compose_config; "
            "print(compose_config(['task=hopper-medium-v2']).task.env)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                            cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    module, config_dir, env_id = result.stdout.split()
    assert module.startswith(str(target)) and config_dir == str(target / "prdc_torchrl" / "conf")
    assert env_id == "Hopper-v4"
    helped = subprocess.run([sys.executable, "-m", "prdc_torchrl.cli.train", "--help"], capture_output=True,
                            text=True, env=env, cwd=tmp_path, timeout=120)
    assert helped.returncode == 0 and "algorithm" in helped.stdout


def test_setup_cfg_lists_every_package_of_the_tree():
    listed = set(_setup_cfg()["options"]["packages"].split())
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "prdc_torchrl").rglob("__init__.py")}
    assert listed == found | {"prdc_torchrl.conf"}


def test_no_dependency_is_pinned_exactly_but_the_adapters_robotics_version():
    # The D4RL adapters rebuild gymnasium-robotics 1.4.2's envs: that one extra is pinned.
    options = _setup_cfg()["options.extras_require"]
    extras = {name: options[name] for name in options if name != "test"}
    pinned = [r for r in _setup_cfg()["options"]["install_requires"].split("\n") if "==" in r]
    assert pinned == [] and {name for name, r in extras.items() if "==" in r} == {"robotics"}
    assert extras["robotics"] == "gymnasium-robotics==1.4.2"


# ------------------------------------------------------------------ extras
@pytest.mark.parametrize(("module", "extra", "call"), [
    ("minari", "minari", lambda: __import__("prdc_torchrl.data", fromlist=["load_dataset"]).load_dataset("minari:x")),
    ("tensorboard", "tensorboard", lambda: __import__("prdc_torchrl.trainers", fromlist=["make_logger"]).make_logger(
        backend="tensorboard", run_dir="/tmp/unused", exp_name="x")),
    ("gymnasium_robotics", "robotics", lambda: __import__(
        "prdc_torchrl.envs.tasks", fromlist=["make_gym_env"]).make_gym_env("maze2d-umaze-v1")),
])
def test_a_missing_extra_is_named_in_the_error(module, extra, call, monkeypatch):
    from prdc_torchrl.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, module, None)
    # It once read "need the 'tensorboard' package".
    with pytest.raises(MissingExtraError, match=re.escape(f" needs the {module!r} package, which is not installed. "
                                                          f"Install it with pip install 'prdc_torchrl[{extra}]'")):
        call()


def test_a_launcher_whose_plugin_is_missing_names_its_extra():
    from prdc_torchrl.cli import train
    from prdc_torchrl.errors import MissingExtraError

    if "prdc_ray" in train._options("hydra/launcher"):
        pytest.skip("the ray extra is installed here")
    with pytest.raises(MissingExtraError, match=re.escape("pip install 'prdc_torchrl[ray]'")):
        train.check_overrides(["hydra/launcher=prdc_ray"])


def test_ci_runs_exactly_the_readmes_test_command():
    readme = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```bash\n")[1:]]
    setup_and_run, setup_and_test = blocks[0], blocks[1]
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == setup_and_test and setup_and_test.endswith("python -m pytest")
    assert "-c constraints.txt" in ci and "torch==2.13.0" in setup_and_run and setup_and_run.endswith("prdc-train")


def test_the_constraints_file_satisfies_the_declared_ranges():
    """CI installs with ``-c constraints.txt``: each pinned version of a declared
    dependency must lie in the range ``setup.cfg`` declares, or the two disagree."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    declared = [Requirement(line) for line in _setup_cfg()["options"]["install_requires"].strip().splitlines()]
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    for requirement in declared:
        name = canonicalize_name(requirement.name)
        assert name in pins, f"{name} is declared but not pinned in constraints.txt"
        assert requirement.specifier.contains(pins[name], prereleases=True), (requirement, pins[name])
