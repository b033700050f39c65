"""The run-directory lock: exclusive while held (a second holder is refused with the first one's
pid), visible to ``is_locked``, and gone once released."""

import os

import pytest

from qdot.errors import DataError
from qdot.training.rundir import LOCK, RunLock, is_locked

pytestmark = pytest.mark.fast


def test_lock_is_exclusive_and_released(tmp_path):
    assert not is_locked(tmp_path)
    with RunLock(tmp_path):
        assert is_locked(tmp_path)
        assert (tmp_path / LOCK).read_text() == str(os.getpid())
        with pytest.raises(DataError) as err:
            RunLock(tmp_path).acquire()
        assert f"{tmp_path}: another process (pid {os.getpid()})" in str(err.value)
        assert "--resume" in str(err.value)
    assert not is_locked(tmp_path)
    lock = RunLock(tmp_path).acquire()  # free again
    lock.release()
    lock.release()  # releasing twice is harmless
    assert not is_locked(tmp_path)
