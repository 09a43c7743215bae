"""The drag model: the rollers' pull-through per radian, learnt from what a compliant hold yielded."""

import numpy as np
import pytest

from shokunin.skills.bend.drag import MAX_PULL, DragModel


def test_nothing_measured_predicts_no_pull():
    assert DragModel().predict(1.5) == 0.0


def test_the_rate_is_fitted_through_the_origin_to_every_press():
    model = DragModel()
    rng = np.random.default_rng(0)
    wraps = rng.uniform(0.5, 2.0, 8)
    for wrap in wraps:
        assert model.update(wrap, 0.0005 * wrap + rng.normal(0.0, 2e-5))
    assert model.rate == pytest.approx(0.0005, rel=0.05)
    assert model.predict(1.2) == pytest.approx(0.0006, rel=0.05)


@pytest.mark.parametrize("wrap,pulled", [(0.0, 0.001), (-1.0, 0.001), (1.0, np.nan), (1.0, MAX_PULL * 1.5)])
def test_a_press_that_wrapped_nothing_or_a_yield_that_is_not_the_drag_is_not_used(wrap, pulled):
    model = DragModel()
    assert model.update(1.0, 0.0005)
    assert not model.update(wrap, pulled)
    assert model.rate == pytest.approx(0.0005)
