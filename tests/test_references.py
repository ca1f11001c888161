"""References: exact derivatives, the benchmark's figure-eight, interpolation, feasibility check."""

from __future__ import annotations

import numpy as np
import pytest

from quadx.errors import ParameterError
from quadx.mpc import (
    InfeasibleReferenceError,
    InterpolatedReference,
    check_reference,
    circle_reference,
    figure8_reference,
    helix_reference,
    hover_reference,
    point_reference,
    reference_from_arrays,
    sample_reference,
    step_reference,
)

TRAJECTORIES = {
    "circle": circle_reference(0.8, 4.0, center=(0.1, -0.2, 1.5), psi=0.3),
    "figure8": figure8_reference(),
    "helix": helix_reference(0.5, 3.0, 0.25),
}


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_velocity_is_the_derivative_of_position(name):
    ref = TRAJECTORIES[name]
    t = np.linspace(0.0, 7.0, 141)
    h = 1e-5
    fd = (ref.sample(t + h)[:, 0:3] - ref.sample(t - h)[:, 0:3]) / (2 * h)
    np.testing.assert_allclose(ref.sample(t)[:, 3:6], fd, atol=1e-8)
    fd_acc = (ref.sample(t + h)[:, 3:6] - ref.sample(t - h)[:, 3:6]) / (2 * h)
    np.testing.assert_allclose(ref.acceleration(t), fd_acc, atol=1e-7)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_scalar_call_matches_vectorised_sample(name):
    ref = TRAJECTORIES[name]
    t = np.array([0.0, 0.37, 2.5])
    np.testing.assert_array_equal(np.vstack([ref(tk) for tk in t]), ref.sample(t))
    assert ref(1.0).shape == (12,)


def test_figure_eight_is_task_b():
    t = np.linspace(0.0, 10.0, 201)
    X = figure8_reference().sample(t)
    w = 2 * np.pi / 5
    np.testing.assert_allclose(X[:, 0], np.sin(w * t), atol=1e-15)
    np.testing.assert_allclose(X[:, 1], 0.5 * np.sin(2 * w * t), atol=1e-15)
    np.testing.assert_allclose(X[:, 2], 1.0)
    np.testing.assert_allclose(X[:, 3], w * np.cos(w * t), atol=1e-15)
    np.testing.assert_allclose(X[:, 4], 0.5 * 2 * w * np.cos(2 * w * t), atol=1e-15)
    assert np.all(X[:, 5:] == 0.0)


def test_setpoints_are_sampled_like_calls():
    for ref in (hover_reference((0, 0, 1), 0.2), point_reference((1, 1, 1)), step_reference((1, 2, 3), t_step=0.3)):
        t = np.linspace(0.0, 1.0, 21)
        np.testing.assert_array_equal(sample_reference(ref, t), np.vstack([ref(tk) for tk in t]))


def test_reference_from_arrays_interpolates_and_holds():
    t = np.array([0.0, 1.0, 2.0])
    X = np.zeros((3, 12))
    X[:, 0] = [0.0, 1.0, 4.0]
    ref = reference_from_arrays(t, X)
    np.testing.assert_allclose(ref.sample([0.5, 1.5, -1.0, 3.0])[:, 0], [0.5, 2.5, 0.0, 4.0])
    pos = reference_from_arrays(np.linspace(0, 1, 101), np.column_stack([np.linspace(0, 2, 101)] * 3))
    np.testing.assert_allclose(pos(0.5)[3:6], 2.0)  # velocities from the positions' slope
    with pytest.raises(ParameterError, match="strictly increasing"):
        reference_from_arrays([0.0, 0.0], np.zeros((2, 12)))
    with pytest.raises(ParameterError, match="shape"):
        reference_from_arrays([0.0, 1.0], np.zeros((2, 5)))


def test_sample_reference_rejects_bad_output():
    with pytest.raises(ParameterError, match="shape"):
        sample_reference(lambda t: np.zeros(3), [0.0, 1.0])
    with pytest.raises(ParameterError, match="non-finite psi"):
        sample_reference(lambda t: np.array([0.0] * 8 + [np.nan] + [0.0] * 3), [0.0])


def test_check_reference(crazyflie):
    check_reference(figure8_reference(), crazyflie, np.linspace(0, 5, 101))
    with pytest.raises(InfeasibleReferenceError, match=r"needs .* N of thrust at t = .* but the rotors give"):
        check_reference(figure8_reference(period=0.8), crazyflie, np.linspace(0, 5, 101))
    falling = np.zeros((2, 12))
    falling[1, 5] = -crazyflie.g  # free fall: zero thrust, below what rotors at omega_min push
    with pytest.raises(InfeasibleReferenceError, match=r"0\.023 to 0\.575 N"):
        check_reference(reference_from_arrays([0.0, 1.0], falling), crazyflie.with_(omega_min=500.0), [0.5])
    with pytest.raises(InfeasibleReferenceError):
        check_reference(figure8_reference(period=0.5), crazyflie, [0.1])


def test_bad_arguments_are_named():
    with pytest.raises(ParameterError, match="radius"):
        circle_reference(-1.0)
    with pytest.raises(ParameterError, match="period"):
        figure8_reference(period=0.0)
    with pytest.raises(ParameterError, match="center"):
        helix_reference(center=(0.0, 1.0))


def test_interpolated_reference_built_directly_checks_and_differentiates():
    t = np.linspace(0.0, 2.0, 201)
    X = figure8_reference().sample(t)
    ref = InterpolatedReference(t, X)
    np.testing.assert_allclose(ref.acceleration([1.0]), figure8_reference().acceleration([1.0]), atol=2e-3)
    with pytest.raises(ParameterError, match="x_ref"):
        InterpolatedReference(t, X[:, :6])
