import numpy as np
import pytest

from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.diagrams import SCHEMES, BuildClosedLoop, MakeArmPlant
from hybrid_drake.models import TWO_LINK_URL


@pytest.fixture(scope="session")
def arm_plant():
    return MakeArmPlant(TWO_LINK_URL)


@pytest.fixture(scope="session")
def linearizers():
    """One free-space Case 2 closed loop per scheme, converted once."""
    return {scheme: ClosedLoopLinearizer(BuildClosedLoop(scheme)) for scheme in SCHEMES}


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
