r"""Errors in what a user asked for: the command lines print them as one ``error:``
block with the fix, without a traceback (``HYDRA_FULL_ERROR=1`` shows it)."""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "MissingExtraError",
    "NoEvalEnvError",
    "RunDirectoryError",
    "UnknownTaskError",
    "UsageError",
    "require",
]


class UsageError(Exception):
    r"""Base of the errors a user can fix: a bad option, file, directory or install."""

    def __str__(self) -> str:
        # KeyError quotes its message; these messages are sentences.
        return str(self.args[0]) if self.args else ""


class ConfigError(UsageError, ValueError):
    r"""A config key or value that no option accepts."""


class RunDirectoryError(UsageError, OSError):
    r"""The run directory cannot be used: not writable, already a run, or not a run."""


class UnknownTaskError(UsageError, KeyError):
    r"""A task name that is not a file of ``conf/task/``."""


class NoEvalEnvError(UsageError, RuntimeError):
    r"""A task whose evaluation env cannot be built here."""


class MissingExtraError(UsageError, ImportError):
    r"""An optional part of the package that is not installed."""


def require(module: str, extra: str, what: str):
    r"""Imports ``module``, or raises :class:`MissingExtraError` naming the extra.

    Args:
        module: the module to import, e.g. ``"minari"``.
        extra: the package extra that installs it, e.g. ``"minari"``.
        what: what needs it, for the message, e.g. ``"minari: dataset sources"``; the
            message reads ``<what> needs the '<module>' package``.
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingExtraError(
            f"{what} needs the {module!r} package, which is not installed. Install it with "
            f"pip install 'prdc_torchrl[{extra}]'."
        ) from err
