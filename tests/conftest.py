import pytest

from hatching_fenicsx import parameters as P


@pytest.fixture
def coarse():
    """Parameters of a preset on a coarse mesh (tests never use the published mesh)."""

    def make(preset: str = "case1", *overrides: str, n_meridian: int = 16, n_thickness: int = 2):
        return P.load(preset, [f"mesh.n_meridian={n_meridian}", f"mesh.n_thickness={n_thickness}", *overrides])

    return make
