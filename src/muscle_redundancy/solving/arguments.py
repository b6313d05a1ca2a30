"""The trial and settings a solve is given, checked before anything is built: a wrong type
gets a TypeError that says what to pass, not an AttributeError from deep inside."""

from __future__ import annotations

from ..problem.settings import Settings
from ..problem.trial import Trial


def checked_arguments(function: str, trial, settings) -> tuple[Trial, Settings]:
    """``(trial, settings)`` for ``function`` (its name, for the messages): settings None gives
    the defaults. Raises TypeError for anything but a Trial and a Settings."""
    if not isinstance(trial, Trial):
        hint = (
            " For a configuration file, use muscle_redundancy.workflow.solve_config("
            "TrialConfig.from_toml(path)) or `mrs solve FILE`; load_trial(config) gives its Trial."
            if isinstance(trial, str) or hasattr(trial, "__fspath__")
            else " Build one with muscle_redundancy.workflow.load_trial(config), or see "
            "muscle_redundancy.examples."
        )
        raise TypeError(
            f"{function}() takes a Trial as its first argument, got "
            f"{type(trial).__name__} {_shown(trial)}.{hint}"
        )
    if settings is None:
        return trial, Settings()
    if not isinstance(settings, Settings):
        hint = (
            " Write Settings(**your_dict) (it validates the keys and says what is wrong)."
            if isinstance(settings, dict)
            else f" Write Settings(formulation={settings!r})."
            if isinstance(settings, str)
            else ""
        )
        raise TypeError(
            f"{function}() takes a muscle_redundancy.problem.settings.Settings as its settings, "
            f"got {type(settings).__name__} {_shown(settings)}.{hint}"
        )
    return trial, settings


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
