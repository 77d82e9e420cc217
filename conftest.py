"""Doctest set-up for the package's docstring examples."""

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _doctest_numpy(doctest_namespace: dict) -> None:
    # Scalars print as 0.25 rather than np.float64(0.25) in the examples.
    np.set_printoptions(legacy="1.25")
    doctest_namespace["np"] = np
