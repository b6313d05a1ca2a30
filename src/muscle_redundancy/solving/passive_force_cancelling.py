"""Muscles whose activation only cancels a negative passive fiber force: the paper's passive
force-length curve is negative below the optimal fiber length (down to -0.019 FM0), so a short
fiber with a slack tendon (F~T >= 0) must be activated to hold it, and such activation moves no
joint. Found in a solution (converged, or the last iterate of one that did not converge) for
the notes after a solve and the advice after a failed one."""

from __future__ import annotations

import numpy as np

#: a muscle "active" here: activation above this ...
IDLE_ACTIVATION = 0.1
#: ... while its tendon carries less than this (normalized, F~T) ...
IDLE_TENDON_FORCE = 0.005
#: ... and its passive fiber force is below minus this (normalized)
NEGATIVE_PASSIVE_FORCE = 0.005


def cancelled_passive_force_muscles(solution, settings) -> list[tuple]:
    """The muscles active while their tendon carries (almost) no force, because their
    activation cancels a negative passive fiber force: the paper's passive force-length curve
    is negative below the optimal fiber length (down to -0.019 FM0), so a short fiber with a
    slack tendon (F~T >= 0) must be activated to hold it. Such activation moves no joint.
    (peak such activation, muscle, its fiber length (normalized), first and last time in s),
    largest first; empty if there are none."""
    from ..transcription.nlp import curves_for

    fiber = solution.fiber_lengths_normalized
    if fiber.empty:
        return []
    curves = curves_for(settings)
    found = []
    for muscle in solution.activations.columns:
        lengths = fiber[muscle].to_numpy()
        passive = np.asarray(curves.passive_force_length(lengths), dtype=float)
        activation = solution.activations[muscle].to_numpy()
        force = solution.tendon_forces_normalized[muscle].to_numpy()
        idle = (
            (activation > IDLE_ACTIVATION)
            & (force < IDLE_TENDON_FORCE)
            & (passive < -NEGATIVE_PASSIVE_FORCE)
        )
        if idle.any():
            times = solution.activations.index.to_numpy()[idle]
            worst = int(np.argmax(np.where(idle, activation, -np.inf)))
            found.append((activation[worst], muscle, lengths[worst], times[0], times[-1]))
    found.sort(reverse=True)
    return found
