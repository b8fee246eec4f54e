"""Fixtures of the bag tests; the helpers are in bag_samples."""
import pytest
from bag_samples import SyntheticRun, synthetic_run


@pytest.fixture(scope="session")
def small_run() -> SyntheticRun:
    return synthetic_run(1200)
