"""Shared fixtures: TCUD shapes are solved once per session (they take a fraction of a second)."""
import functools

import pytest

from oclwarp.model import load_model
from oclwarp.tcud import solve_shape


@functools.lru_cache(maxsize=None)
def shape_of(name="en50318", spans=None, defects=()):
    return solve_shape(load_model(name, spans), defects)


@pytest.fixture(scope="session")
def healthy():
    return shape_of()
