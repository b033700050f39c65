"""The suite's order: the long files run first (tests/conftest.py's long_files_first)."""

from pathlib import Path
from types import SimpleNamespace

import pytest

from conftest import LONG_FILES_FIRST, long_files_first

TESTS = Path(__file__).parent


@pytest.mark.fast
def test_long_files_go_first_in_their_order_and_the_rest_keep_theirs():
    names = ["agents/test_dt.py", "test_export_check.py", "cli/test_bad_input.py", "test_golden.py",
             "agents/test_dt.py", "experiments/test_experiments.py"]
    items = [SimpleNamespace(path=TESTS / n, i=i) for i, n in enumerate(names)]
    items.append(SimpleNamespace(path=Path("/elsewhere/test_x.py"), i=len(items)))
    long_files_first(items, TESTS)
    assert [it.i for it in items] == [3, 5, 1, 0, 2, 4, 6]


@pytest.mark.fast
def test_this_session_collected_the_long_files_first(request):
    """In the session's own collection (each xdist worker collects the whole selection), a selected long file
    comes before every other file."""
    files = [Path(it.path).relative_to(TESTS).as_posix() for it in request.session.items
             if Path(it.path).is_relative_to(TESTS)]
    n_long = sum(f in LONG_FILES_FIRST for f in files)
    prefix = files[:n_long]
    assert all(f in LONG_FILES_FIRST for f in prefix), prefix[-3:]
    assert prefix == sorted(prefix, key=LONG_FILES_FIRST.index)
