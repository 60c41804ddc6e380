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


@pytest.fixture(scope="session", autouse=True)
def gains_cache(tmp_path_factory):
    """Tuned gains of a user's arm are cached on disk: one fresh cache per
    test session (never the user's own)."""
    import os

    folder = tmp_path_factory.mktemp("gains-cache")
    old = os.environ.get("HYBRID_DRAKE_CACHE")
    os.environ["HYBRID_DRAKE_CACHE"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("HYBRID_DRAKE_CACHE", None)
    else:
        os.environ["HYBRID_DRAKE_CACHE"] = old
