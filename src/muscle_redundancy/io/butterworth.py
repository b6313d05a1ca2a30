"""The zero-phase Butterworth low-pass of the measured inputs, in NumPy.

This is the filter of ``scipy.signal.butter(order, cutoff, output="sos")`` applied with
``scipy.signal.sosfiltfilt`` (odd extension of ``3 * (order + 1)`` samples at each end, each
pass started from the steady state of its first sample), written out here because importing
``scipy.signal`` costs 0.6-2 s in SciPy 1.17 (it parses the docstrings of some 800 functions),
more than all the rest of reading a trial. The tests check both the design and the filtered
signals against SciPy's to rounding error.

Design (the textbook digital Butterworth, by the bilinear transform): the analog prototype's
poles ``exp(i pi (2k + N - 1) / (2N))``, k = 1..N, scaled by the prewarped cutoff
``tan(pi fc / fs)`` (in units of ``fs / 2``), mapped by ``z = (1 + s) / (1 - s)``; all N zeros at
``z = -1``. Conjugate poles are paired into second-order sections (a real pole, for odd N, into
a first-order one), each scaled to unit gain at 0 Hz: the cascade then has the Butterworth
magnitude ``|H|^2 = 1 / (1 + (tan(w / 2) / tan(wc / 2))^(2N))`` exactly.

Each pass runs the sections one after another, each on the whole signal, in blocks of
``_BLOCK`` samples: a block's outputs are the free response of the section's two states plus a
lower-triangular Toeplitz product with the block's inputs (the section's impulse response),
so a pass is a few matrix products per block instead of a Python step per sample.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["butterworth_sections", "edge_extension_samples", "zero_phase_lowpass"]

_BLOCK = 64


def butterworth_sections(order: int, normalized_cutoff: float) -> np.ndarray:
    """Second-order sections ``[b0, b1, b2, 1, a1, a2]`` (rows, ``scipy.signal`` layout) of the
    digital Butterworth low-pass of ``order`` with its -3 dB point at ``normalized_cutoff``
    times the Nyquist frequency (0 < normalized_cutoff < 1), each section of unit DC gain."""
    if order < 1:
        raise ValueError(f"the filter order must be at least 1, got {order}")
    if not 0.0 < normalized_cutoff < 1.0:
        raise ValueError(f"the cutoff must lie between 0 and the Nyquist frequency, got "
                         f"{normalized_cutoff:g} times Nyquist")
    warped = np.tan(np.pi * normalized_cutoff / 2.0)
    k = np.arange(1, order + 1)
    analog = warped * np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
    digital = (1.0 + analog) / (1.0 - analog)
    sections = []
    for pole in digital[: order // 2]:  # one of each conjugate pair
        a = np.array([1.0, -2.0 * pole.real, abs(pole) ** 2])
        sections.append(np.concatenate([a.sum() / 4.0 * np.array([1.0, 2.0, 1.0]), a]))
    if order % 2:
        pole = digital[order // 2].real  # the real pole, -warped mapped
        sections.append([(1.0 - pole) / 2.0, (1.0 - pole) / 2.0, 0.0, 1.0, -pole, 0.0])
    return np.array(sections, dtype=float)


def edge_extension_samples(order: int) -> int:
    """Samples of odd extension at each end (``scipy.signal.sosfiltfilt``'s default for a
    Butterworth of this order): a signal must be longer than this to be filtered."""
    return 3 * (order + 1)


@lru_cache(maxsize=64)
def _section_blocks(section: tuple[float, ...]):
    """For one section: its state matrix to the power ``_BLOCK``, the free responses of its
    states over a block, the block's impulse-response Toeplitz matrix, each input's effect on
    the states at the block's end, and the steady state per unit constant input."""
    b0, b1, b2, _, a1, a2 = section
    # transposed direct form II: y = b0 x + s0; s0' = b1 x - a1 y + s1; s1' = b2 x - a2 y
    A = np.array([[-a1, 1.0], [-a2, 0.0]])
    B = np.array([b1 - a1 * b0, b2 - a2 * b0])
    powers = [np.eye(2)]
    for _ in range(_BLOCK):
        powers.append(A @ powers[-1])
    free = np.array([p[0] for p in powers[:_BLOCK]])  # C A^n, C = [1, 0]: (_BLOCK, 2)
    impulse = np.concatenate([[b0], free[:-1] @ B])  # h[0] = D, h[m] = C A^(m-1) B
    index = np.arange(_BLOCK)
    lag = index[:, None] - index[None, :]
    toeplitz = np.where(lag >= 0, impulse[np.clip(lag, 0, None)], 0.0)
    to_state = np.column_stack([powers[_BLOCK - 1 - j] @ B for j in range(_BLOCK)])
    gain = (b0 + b1 + b2) / (1.0 + a1 + a2)
    steady = np.array([b1 + b2 - (a1 + a2) * gain, b2 - a2 * gain])
    return powers[_BLOCK], free, toeplitz, to_state, steady


def _run(sections: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One pass of the cascade over ``x`` (samples x columns), each section started from the
    steady state of its first input sample."""
    x = np.ascontiguousarray(x)
    for section in sections:
        power, free, toeplitz, to_state, steady = _section_blocks(tuple(section))
        state = np.outer(steady, x[0])
        y = np.empty_like(x)
        for start in range(0, x.shape[0], _BLOCK):
            block = x[start : start + _BLOCK]
            n = block.shape[0]
            y[start : start + n] = free[:n] @ state + toeplitz[:n, :n] @ block
            if n == _BLOCK:
                state = power @ state + to_state @ block
        x = y
    return x


def zero_phase_lowpass(values: np.ndarray, order: int, normalized_cutoff: float) -> np.ndarray:
    """``values`` (time along axis 0, any further axes) filtered forward and backward by the
    Butterworth low-pass of :func:`butterworth_sections`; the same signal as
    ``scipy.signal.sosfiltfilt(scipy.signal.butter(order, normalized_cutoff, output="sos"),
    values, axis=0)``. Raises ValueError for a signal not longer than
    :func:`edge_extension_samples`."""
    data = np.asarray(values, dtype=float)
    pad = edge_extension_samples(order)
    if data.shape[0] <= pad:
        raise ValueError(f"{data.shape[0]} samples; the order-{order} filter needs more than "
                         f"{pad}")
    sections = butterworth_sections(order, normalized_cutoff)
    x = data.reshape(data.shape[0], -1)
    extended = np.concatenate(
        [2.0 * x[0] - x[pad:0:-1], x, 2.0 * x[-1] - x[-2 : -pad - 2 : -1]], axis=0
    )
    forward = _run(sections, extended)
    both = _run(sections, forward[::-1])[::-1]
    return both[pad:-pad].reshape(data.shape)
