import pytest
import support  # noqa: F401  (registers the test nodes)

from shokunin.skills.motion.planning import seed_planners


@pytest.fixture(autouse=True)
def seeded_planners():
    """Every test plans from the same OMPL seed, as a run does from its own: a test's plans do
    not change from one run of the suite to the next."""
    seed_planners(0)
