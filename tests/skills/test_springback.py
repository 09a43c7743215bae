"""Springback compensation (thesis §5.4.3): the ridge-fitted linear model converges, rejects
outliers and compensates exactly; the vision measurement recovers a known springback from a
pressed and a released cloud and says "not measurable" when the wire is occluded."""

import numpy as np
import pytest

from shokunin.skills.bend.springback import OUTLIER, RIDGE, SpringbackError, SpringbackModel, measure_springback

A_TRUE = 0.03  # steel-like: 4.9° of springback at a 13° bend, 9.5° at 165°
B_TRUE = np.radians(4.5)
GOALS = np.radians(np.arange(15.0, 166.0, 15.0))  # the thesis's 11 bends, π/12 … 11π/12
NOISE = np.radians(0.5)

BEND_RADIUS = 0.0092  # m: centre roller 7.75 mm + wire 1.45 mm; the wire leaves the roller tangentially
WIRE_RADIUS = 0.00145
SEGMENT = 0.060  # m of wire beyond the bend


def true_springback(theta):
    return A_TRUE * theta + B_TRUE


def fitted(pairs, ridge=1e-3) -> SpringbackModel:
    model = SpringbackModel(ridge)
    for theta, springback in pairs:
        assert model.update(theta, springback)
    return model


def test_estimates_converge_to_the_wire_under_noise():
    rng = np.random.default_rng(7)
    model = SpringbackModel()

    def measured(theta):
        return true_springback(theta) + rng.normal(0.0, NOISE)

    commanded = model.first_bend(GOALS[0], measured)
    assert len(commanded) == 2 and model.ready and model.a == 0.0  # one pair: a constant springback
    assert commanded[1] == pytest.approx(GOALS[0] + model.b)
    final_errors = []
    for goal in GOALS[1:]:
        theta = model.corrected_angle(goal)
        springback = measured(theta)
        final_errors.append(theta - springback - goal)
        assert model.update(theta, springback)
    assert model.measurements == len(GOALS)
    assert abs(model.a - A_TRUE) < 0.01
    assert abs(model.b - B_TRUE) < np.radians(1.0)
    span = np.radians(np.linspace(15.0, 165.0, 31))
    assert np.abs(model.predict(span) - true_springback(span)).max() < np.radians(1.0)
    assert np.abs(final_errors).max() < np.radians(2.0)  # compensated bends land near their goals


def test_a_few_noisy_bends_close_together_do_not_tilt_the_line_for_the_longer_bends_after_them():
    """As the 3D curve's first bends: 12-15° apart by 1.5°, measured within the noise (±0.8°)."""
    pairs = [
        (np.radians(t), true_springback(np.radians(t)) + np.radians(e)) for t, e in ((12, -0.8), (13.5, 0.4), (15, 0.8))
    ]
    model = fitted(pairs, ridge=RIDGE)
    longer = np.radians(30.0)
    assert abs(model.predict(longer) - true_springback(longer)) < np.radians(1.0)
    noise_fitted = fitted(pairs, ridge=1e-3)  # a penalty far under the noise's: the slope follows it
    assert abs(noise_fitted.predict(longer) - true_springback(longer)) > np.radians(2.0)


def test_outlier_is_rejected_and_leaves_the_model_unchanged():
    model = fitted((theta, true_springback(theta)) for theta in GOALS[:4])
    a, b, n = model.a, model.b, model.measurements
    theta = GOALS[5]
    assert model.update(theta, model.predict(theta) + np.radians(15.0)) is False
    assert (model.a, model.b, model.measurements) == (a, b, n)
    assert model.update(theta, model.predict(theta) + OUTLIER / 2) is True  # a plausible one is used
    assert model.measurements == n + 1


def test_corrected_angle_lands_on_the_goal():
    model = fitted(((theta, true_springback(theta)) for theta in GOALS), ridge=1e-12)
    for goal in np.radians([10.0, 45.0, 90.0, 170.0]):
        theta = model.corrected_angle(goal)
        assert theta > goal
        assert theta - true_springback(theta) == pytest.approx(goal, abs=1e-9)


def test_model_refuses_what_it_cannot_give():
    model = SpringbackModel()
    assert not model.ready
    with pytest.raises(SpringbackError):
        model.predict(GOALS[0])
    with pytest.raises(SpringbackError):
        model.corrected_angle(GOALS[0])
    assert model.first_bend(GOALS[0], lambda theta: None) == [GOALS[0]]  # first springback not measurable
    assert not model.ready
    steep = fitted([(0.5, 0.5), (0.6, 0.65)], ridge=1e-6)  # a ≈ 1.5: springback outgrows the bend
    assert steep.a >= 1.0
    with pytest.raises(SpringbackError, match="slope"):
        steep.corrected_angle(1.0)
    with pytest.raises(ValueError):
        SpringbackModel(ridge=0.0)


def wire_surface(rng, n, length=SEGMENT):
    """Points on the wire's surface, the segment leaving the centre roller along +x (machine frame)."""
    along, around = rng.uniform(0.0, length, n), rng.uniform(0.0, 2 * np.pi, n)
    return np.column_stack([along, BEND_RADIUS + WIRE_RADIUS * np.cos(around), WIRE_RADIUS * np.sin(around)])


def bent(points, angle):
    """``points`` turned by the bending roller: ``angle`` about z through the centre roller's axis."""
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


BETA = np.radians(60.0)  # the bend the primitive is placed at
SPRINGBACK = np.radians(5.0)


@pytest.fixture
def captures():
    """A primitive at the nominal bend; pressed (roller 1° past nominal) and released clouds, 0.1 mm noise."""
    rng = np.random.default_rng(3)

    def noisy(points):
        return points + rng.normal(0.0, 1e-4, points.shape)

    pressed_angle = BETA + np.radians(1.0)
    return (
        bent(wire_surface(rng, 2000), BETA),
        noisy(bent(wire_surface(rng, 1500), pressed_angle)),
        noisy(bent(wire_surface(rng, 1500), pressed_angle - SPRINGBACK)),
        rng,
    )


def test_measured_springback_matches_the_release(captures):
    primitive, pressed, released, _ = captures
    measurement = measure_springback(primitive, pressed, released)
    assert measurement.measurable and measurement.reason == ""
    assert abs(measurement.angle - SPRINGBACK) < np.radians(0.5)


def test_measured_springback_of_a_wire_bent_before(captures):
    """A primitive with an earlier bend (a leg turned 90° at its end) is not straight: its rotation is used whole."""
    primitive, pressed, released, rng = captures

    def leg(n):  # 30 mm of wire turned 90° at the far end of the segment
        return bent(wire_surface(rng, n, 0.03) - [0.0, BEND_RADIUS, 0.0], np.pi / 2) + [SEGMENT, BEND_RADIUS, 0.0]

    primitive = np.vstack([primitive, bent(leg(1000), BETA)])
    pressed = np.vstack([pressed, bent(leg(750), BETA + np.radians(1.0))])
    released = np.vstack([released, bent(leg(750), BETA + np.radians(1.0) - SPRINGBACK)])
    measurement = measure_springback(primitive, pressed, released)
    assert measurement.measurable
    assert abs(measurement.angle - SPRINGBACK) < np.radians(0.5)


def test_occluded_release_is_not_measurable(captures):
    primitive, pressed, released, rng = captures
    few = measure_springback(primitive, pressed, released[rng.choice(len(released), 10, replace=False)])
    assert few.angle is None and not few.measurable
    assert "released" in few.reason and "10 points" in few.reason
    stub = bent(wire_surface(rng, 500, length=0.015), BETA - SPRINGBACK)  # the roller hides all but 15 mm
    hidden = measure_springback(primitive, pressed, stub)
    assert hidden.angle is None and "released" in hidden.reason and "%" in hidden.reason
    assert measure_springback(primitive, np.empty((0, 3)), released).reason.startswith("pressed")
