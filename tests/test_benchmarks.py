"""The benchmark scripts are not run by the suite (they take minutes), but they must load."""

import importlib
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.mark.parametrize("script", sorted(p.stem for p in BENCHMARKS.glob("[!_]*.py")))
def test_benchmark_script_imports_what_it_uses(script, monkeypatch):
    # A lint pass once dropped a re-export of _common that two scripts imported.
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    module = importlib.import_module(script)
    assert callable(module.main)
