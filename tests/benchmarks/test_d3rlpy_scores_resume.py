"""benchmarks/peers/d3rlpy_scores.py resumes bit for bit, for the peer's CQL (it samples actions from
torch's generator) and Decision Transformer (it samples windows and warms up its learning rate): the
check of test_d3rlpy_scores.py, in a file of its own so that pytest-xdist (``--dist loadfile``) runs
these two beside that file's. Skipped where the peer environment ``.venv-d3rlpy`` does not exist."""

import pytest
from test_d3rlpy_scores import check_resume, hdf5, pytestmark  # noqa: F401  (hdf5: the shared fixture)


@pytest.mark.parametrize("algo", ["cql", "dt"])
def test_resume_is_bit_identical(algo, hdf5, tmp_path):  # noqa: F811
    check_resume(algo, hdf5, tmp_path)
