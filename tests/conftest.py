import pytest

from cases import small
from pem.case import load_case

pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def small_case():
    """A factory of the small case (tests/cases.py): ``small_case(n_frequencies, *extra)`` is the
    validated case of ``small(n_frequencies, *extra)``."""

    def make(n_frequencies: int | None = None, *extra: str) -> dict:
        return load_case("paper", small(n_frequencies, *extra))

    return make
