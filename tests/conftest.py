import numpy as np
import pytest

A_TEST = np.array([[0.0, 1.0], [-2.0, -0.5]])
Y0_TEST = np.array([1.0, 0.0])


@pytest.fixture
def linear_problem():
    """The benchmark problem D^q y = A y, A = [[0,1],[-2,-0.5]], y0 = [1, 0]."""
    return A_TEST, Y0_TEST
