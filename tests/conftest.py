"""Shared fixtures: the paper's parameter set (Fig. 4 caption)."""

import pytest

PAPER = {"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}
PAPER_PHYSICAL = {"k1": 1.11e5, "m1": 0.61, "phi_d": 0.31}


@pytest.fixture
def paper():
    return dict(PAPER)
