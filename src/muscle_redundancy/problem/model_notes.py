"""Notes on what a model says of a trial's muscles and the solve does not use: tendon strains
other than the curve set's kT, rigid tendons under a compliant formulation, activation time
constants other than the ones in use (from the trial's metadata, which ``load_trial`` fills
from the model file).
"""

from __future__ import annotations

import math

from .trial import Trial


def _usable_strain(strain) -> bool:
    """A tendon strain at maximum isometric force that defines a stiffness (finite, > 0)."""
    return isinstance(strain, int | float) and math.isfinite(strain) and strain > 0


def _some(names: list[str], shown: int = 4) -> str:
    """'a, b, c, d, ... (9 muscles)': a list of names, cut after ``shown``."""
    more = f", ... ({len(names)} muscles)" if len(names) > shown else ""
    return ", ".join(names[:shown]) + more


def _grouped(names_by_value: dict) -> str:
    """'VALUE for a, b, ... (N muscles); VALUE for c': one part per value."""
    return "; ".join(f"{value} for {_some(names)}" for value, names in names_by_value.items())


#: a model's tendon stiffness within this fraction of the one used draws no note (OpenSim's
#: default strain 0.049 is kT 33.9 on the paper's curve, 3 % from its 35)
TENDON_STIFFNESS_NOTE_FRACTION = 0.05


def model_parameter_notes(trial: Trial, settings, static_optimization: bool = False) -> list[str]:
    """Notes on what the model says of the trial's muscles and the solve does not use (the
    trial's metadata ``model_tendon_strains``, ``model_rigid_tendon_muscles`` and
    ``model_activation_time_constants_s``, from ``load_trial``): tendon strains other than that
    of the curve set's kT (not for rigid tendons or the static optimization, nor when
    settings.tendon_stiffness is given), muscles the model makes rigid-tendoned while the
    formulation is compliant,
    activation / deactivation time constants other than the default ones in use (not for the
    static optimization, which has no activation dynamics, nor when the settings give others).
    Whether a setting was given is judged by its value, not by the fields a configuration
    names (an effective config.json names them all)."""
    from ..physics.curves import CurveSet

    notes = []
    model = trial.metadata.get("model")
    strains = trial.metadata.get("model_tendon_strains") or {}
    rigid = static_optimization or settings.formulation == "rigid"
    if strains and not rigid and settings.tendon_stiffness is None:
        tendon = CurveSet.named(settings.curve_set).tendon
        default_kT = tendon.tendon_stiffness
        differing: dict[str, list[str]] = {}
        for m in trial.muscles:
            strain = strains.get(m.name)
            if m.tendon_stiffness is not None or not _usable_strain(strain):
                continue  # its own kT (overrides, tendon_stiffness_from_model), or none said
            kT = tendon.stiffness_for_strain(strain)
            if abs(kT - default_kT) > TENDON_STIFFNESS_NOTE_FRACTION * default_kT:
                differing.setdefault(f"{strain:g} (kT {kT:.3g})", []).append(m.name)
        if differing:
            notes.append(
                f"model file {model!r} gives tendon strains at maximum isometric force of "
                f"{_grouped(differing)}, but these tendons are solved with kT = {default_kT:g} "
                f"(curve set '{settings.curve_set}'): set tendon_stiffness_from_model = true "
                "in the configuration to use the model's, or give kT per muscle in [overrides]"
            )
    said_rigid = trial.metadata.get("model_rigid_tendon_muscles") or []
    if said_rigid and not rigid:
        notes.append(
            f"model file {model!r} gives {_some(said_rigid)} rigid tendons "
            f"(ignore_tendon_compliance, or the type RigidTendonMuscle), but the solve's "
            f"formulation "
            f"{settings.formulation.value} gives every tendon its compliance: set formulation "
            "= 'rigid' in [settings] (or --formulation rigid) for rigid tendons (for all "
            "muscles: the formulation is one for the trial)"
        )
    constants = trial.metadata.get("model_activation_time_constants_s") or {}
    used = (settings.activation_time_constant_s, settings.deactivation_time_constant_s)
    fields = type(settings).model_fields
    names = ("activation_time_constant_s", "deactivation_time_constant_s")
    defaults = tuple(fields[name].default for name in names)
    if constants and not static_optimization and used == defaults:
        other: dict[str, list[str]] = {}
        for m in trial.muscles:
            pair = constants.get(m.name)
            if pair is not None and not all(
                abs(a - b) < 1e-9 for a, b in zip(pair, used, strict=True)
            ):
                other.setdefault(f"{pair[0] * 1e3:g} / {pair[1] * 1e3:g} ms", []).append(m.name)
        if other:
            notes.append(
                f"model file {model!r} gives activation / deactivation time constants of "
                f"{_grouped(other)}; the solve uses {used[0] * 1e3:g} / {used[1] * 1e3:g} ms "
                "for every muscle (settings.activation_time_constant_s and "
                "deactivation_time_constant_s, one pair for all muscles)"
            )
    return notes
