import numpy as np
import pytest

from workcell import _core


@pytest.fixture(scope="session")
def robot():
    return _core.Robot()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_configuration(model, rng):
    lo = np.maximum(model.lower_limits, -3.1)
    hi = np.minimum(model.upper_limits, 3.1)
    return rng.uniform(lo, hi)
