import os

import pytest
from threadpoolctl import threadpool_limits

from cases import small
from pem.case import load_case
from pem.parallel import available_cores

pytest_plugins = ["pytester"]

# Under pytest-xdist (``make test``: a worker per core) each worker's BLAS takes its share of the
# cores, so that the workers' threads do not outnumber them.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
_BLAS = threadpool_limits(max(1, available_cores() // _WORKERS), "blas") if _WORKERS > 1 else None


@pytest.fixture(scope="session")
def small_case():
    """A factory of the small case (tests/cases.py): ``small_case(n_frequencies, *extra)`` is the
    validated case of ``small(n_frequencies, *extra)``."""

    def make(n_frequencies: int | None = None, *extra: str) -> dict:
        return load_case("paper", small(n_frequencies, *extra))

    return make
