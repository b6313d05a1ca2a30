"""The zero-phase Butterworth low-pass (io.butterworth): the design's textbook landmarks, and
agreement with scipy.signal's butter + sosfiltfilt, which it replaces to save the import."""


import numpy as np
import pytest
from scipy import signal

from muscle_redundancy.io.butterworth import (
    butterworth_sections,
    edge_extension_samples,
    zero_phase_lowpass,
)

ORDERS = range(1, 11)
CUTOFFS = [0.004, 0.03, 0.12, 0.3, 0.5, 0.8, 0.97]  # times the Nyquist frequency


def _response(sections: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The cascade's frequency response at w rad/sample, evaluated from the coefficients."""
    z1 = np.exp(-1j * w)
    h = np.ones_like(z1)
    for b0, b1, b2, a0, a1, a2 in sections:
        h *= (b0 + b1 * z1 + b2 * z1**2) / (a0 + a1 * z1 + a2 * z1**2)
    return h


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_sections_have_the_butterworth_magnitude(order, cutoff):
    sections = butterworth_sections(order, cutoff)
    assert sections.shape == ((order + 1) // 2, 6)
    w = np.linspace(0.0, np.pi * 0.999, 301)
    expected = 1.0 / (1.0 + (np.tan(w / 2) / np.tan(np.pi * cutoff / 2)) ** (2 * order))
    np.testing.assert_allclose(np.abs(_response(sections, w)) ** 2, expected, atol=1e-9)
    # 0 Hz passes with unit gain in every section, -3 dB at the cutoff, nothing at Nyquist
    np.testing.assert_allclose(sections[:, :3].sum(axis=1), sections[:, 3:].sum(axis=1))
    np.testing.assert_allclose(abs(_response(sections, np.array([np.pi * cutoff]))[0]) ** 2, 0.5)
    assert abs(_response(sections, np.array([np.pi]))[0]) < 1e-9
    # stable: every pole inside the unit circle
    for _, _, _, _, a1, a2 in sections:
        assert np.all(np.abs(np.roots([1.0, a1, a2] if a2 else [1.0, a1])) < 1.0)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_sections_match_scipy_butter(order, cutoff):
    w = np.linspace(0.0, np.pi, 257)
    _, theirs = signal.sosfreqz(signal.butter(order, cutoff, output="sos"), worN=w)
    np.testing.assert_allclose(_response(butterworth_sections(order, cutoff), w), theirs,
                               atol=1e-10)


@pytest.mark.parametrize("order", ORDERS)
def test_filtered_signals_match_scipy_sosfiltfilt(order):
    rng = np.random.default_rng(order)
    pad = edge_extension_samples(order)
    # lengths from the shortest allowed through several 64-sample blocks, exact multiples too
    for n in [pad + 1, pad + 2, 63, 64, 65, 128, 200, 1357]:
        for cutoff in CUTOFFS:
            x = np.cumsum(rng.standard_normal((n, 3)), axis=0) + 10.0
            theirs = signal.sosfiltfilt(signal.butter(order, cutoff, output="sos"), x, axis=0)
            ours = zero_phase_lowpass(x, order, cutoff)
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-10 * np.abs(theirs).max())


def test_any_shape_filters_along_the_first_axis():
    rng = np.random.default_rng(7)
    x = rng.standard_normal((300, 4, 5))  # frames x muscles x coordinates, as moment arms
    theirs = signal.sosfiltfilt(signal.butter(4, 0.1, output="sos"), x, axis=0)
    np.testing.assert_allclose(zero_phase_lowpass(x, 4, 0.1), theirs, atol=1e-12)
    one = zero_phase_lowpass(x[:, 0, 0], 4, 0.1)
    assert one.shape == (300,)
    np.testing.assert_allclose(one, theirs[:, 0, 0], atol=1e-12)
    x_before = x.copy()
    zero_phase_lowpass(x, 4, 0.1)
    assert np.array_equal(x, x_before)  # the input is left alone


def test_a_constant_passes_unchanged_from_the_first_sample():
    # each pass starts from its steady state, so there is no start-up transient
    for order in ORDERS:
        x = np.full((500, 2), 3.5)
        np.testing.assert_allclose(zero_phase_lowpass(x, order, 0.05), x, rtol=1e-12)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="order must be at least 1"):
        butterworth_sections(0, 0.1)
    for cutoff in (0.0, 1.0, 1.5, -0.2):
        with pytest.raises(ValueError, match="between 0 and the Nyquist"):
            butterworth_sections(4, cutoff)
    with pytest.raises(ValueError, match="15 samples; the order-4 filter needs more than 15"):
        zero_phase_lowpass(np.zeros(15), 4, 0.1)


def test_filtering_does_not_import_scipy_signal(modules_after):
    code = (
        "import numpy as np\n"
        "from muscle_redundancy.io.preprocessing import lowpass\n"
        "t = np.arange(200) / 100.0\n"
        "lowpass(t, np.sin(t), 6.0, 4)\n"
    )
    assert modules_after(code, "scipy.signal") == {"scipy.signal": False}
