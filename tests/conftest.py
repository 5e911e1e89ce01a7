"""Fixtures: the healthy reference shape, and `device`, one run of a test per Warp device present.
Under pytest-xdist the suite already runs a test file a core: each worker's engine takes one host
thread where a test asks for none (`engine.DEFAULT_THREADS`), not every core."""
import os

import pytest

from helpers import devices, shape_of


@pytest.fixture(scope="session")
def healthy():
    return shape_of()


@pytest.fixture(params=devices())
def device(request):
    return request.param


def pytest_configure(config):
    if os.environ.get("PYTEST_XDIST_WORKER"):
        from oclwarp import engine
        engine.DEFAULT_THREADS = 1
