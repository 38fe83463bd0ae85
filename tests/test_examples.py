"""The README's examples run as shown."""

import importlib.util
import math
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_minimal_loop_trains_and_reports_finite_losses():
    metrics = load("minimal_loop").main(steps=20)
    assert set(metrics) >= {"loss_actor", "loss_qvalue", "dc_loss", "lmbd", "nn_distance"}
    assert all(math.isfinite(v) for v in metrics.values())
