"""Shared fixtures: the default model and its parameter set."""

import numpy as np
import pytest

from avis_mb import AvisModel, nominal_parameters


@pytest.fixture(scope="session")
def params():
    return nominal_parameters()


@pytest.fixture(scope="session")
def model():
    return AvisModel.default()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
