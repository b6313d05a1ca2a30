"""A trial built by hand in Python: lists where tuples are kept are accepted, and malformed
fields are refused with a message that names them."""

from __future__ import annotations

import numpy as np
import pytest

from muscle_redundancy.examples.synthetic import make_example
from muscle_redundancy.problem.muscle_geometry import MuscleGeometry
from muscle_redundancy.problem.trial import Trial


@pytest.fixture(scope="module")
def example():
    return make_example().trial


def _geometry(g, **changes):
    fields = dict(time_s=g.time_s, muscle_names=g.muscle_names,
                  coordinate_names=g.coordinate_names, lengths_m=g.lengths_m,
                  moment_arms_m=g.moment_arms_m)
    fields.update(changes)
    return MuscleGeometry(**fields)


def test_lists_give_the_same_trial_as_tuples(example):
    g = example.geometry
    listed = Trial(
        list(example.muscles),
        _geometry(g, time_s=g.time_s.tolist(), muscle_names=list(g.muscle_names),
                  coordinate_names=list(g.coordinate_names), lengths_m=g.lengths_m.tolist()),
        example.moments_Nm.tolist(),
        [0.0, 1.0],
    )
    assert listed.muscles == example.muscles and listed.window_s == (0.0, 1.0)
    assert listed.muscle_names == example.muscle_names
    assert listed.coordinate_names == example.coordinate_names
    part = listed.select(list(example.muscle_names[:3]), [example.coordinate_names[0]])
    assert part.muscle_names == example.muscle_names[:3]
    times = np.linspace(0.1, 0.9, 7)
    a, b = listed.splines().evaluate(times), example.splines().evaluate(times)
    np.testing.assert_array_equal(a.lengths_m, b.lengths_m)
    np.testing.assert_array_equal(a.moments_Nm, b.moments_Nm)


def test_two_dimensional_time_is_refused(example):
    g = example.geometry
    with pytest.raises(ValueError, match=r"time_s must be one-dimensional .* not \(\d+, 1\)"):
        _geometry(g, time_s=g.time_s[:, None])


def test_a_repeated_muscle_or_coordinate_is_refused(example):
    g = example.geometry
    muscles = list(g.muscle_names[:-1]) + [g.muscle_names[0]]
    with pytest.raises(ValueError, match=f"muscle_names repeats {g.muscle_names[0]}; give each"):
        _geometry(g, muscle_names=muscles)
    coordinates = [g.coordinate_names[0]] * len(g.coordinate_names)
    with pytest.raises(ValueError, match=f"coordinate_names repeats {g.coordinate_names[0]}"):
        _geometry(g, coordinate_names=coordinates)


def test_a_single_string_of_names_is_refused(example):
    g = example.geometry
    one = _geometry(g, muscle_names=g.muscle_names[:1], lengths_m=g.lengths_m[:, :1],
                    moment_arms_m=g.moment_arms_m[:, :1])
    with pytest.raises(ValueError, match="sequence of names, not the string"):
        _geometry(one, muscle_names=one.muscle_names[0])


def test_a_window_that_is_not_start_and_end_is_refused(example):
    with pytest.raises(ValueError, match=r"window_s must be \(start, end\) in s"):
        Trial(example.muscles, example.geometry, example.moments_Nm, (0.0, 0.5, 1.0))
    with pytest.raises(ValueError, match=r"window_s must be \(start, end\) in s"):
        Trial(example.muscles, example.geometry, example.moments_Nm, (0.0, None))


def test_a_pennation_angle_that_looks_like_degrees_says_radians(example):
    """A user test: an override of pennation_angle_at_optimal = 25 said only 'must be in
    [0, pi/2)'; the unit is radians, and the message now says what 25 degrees would be."""
    muscle = example.muscles[0]
    with pytest.raises(ValueError, match=r"got 25\.0 \(radians: 25\.0 degrees would be 0\.4363\)"):
        muscle.with_changes(pennation_angle_at_optimal_rad=25.0)
    with pytest.raises(ValueError) as caught:
        muscle.with_changes(pennation_angle_at_optimal_rad=120.0)  # not an angle in degrees
    assert "would be" not in str(caught.value)
    assert muscle.with_changes(pennation_angle_at_optimal_rad=0.4363).pennation_angle_at_optimal_rad
