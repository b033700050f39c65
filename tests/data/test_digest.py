"""The dataset content hash that runs record (qdot.data.digest): a file's is ``sha256sum``'s, a
directory's follows the documented composition, and any rename or edit changes it."""

import hashlib

import pytest

from qdot.data.digest import content_sha256

pytestmark = pytest.mark.fast


def test_a_files_hash_is_the_sha256_of_its_bytes(tmp_path):
    f = tmp_path / "d.hdf5"
    f.write_bytes(bytes(range(256)) * 40000)  # several read blocks
    assert content_sha256(f) == hashlib.sha256(f.read_bytes()).hexdigest()
    assert content_sha256(tmp_path / "d.hdf5") == content_sha256(str(f))


def test_a_directorys_hash_is_the_documented_composition(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "metadata.json").write_bytes(b'{"a": 1}')
    (tmp_path / "data" / "main_data.hdf5").write_bytes(b"xyz")
    by_hand = hashlib.sha256(b"data/main_data.hdf5\0" + (3).to_bytes(8, "little") + b"xyz"
                             + b"metadata.json\0" + (8).to_bytes(8, "little") + b'{"a": 1}').hexdigest()
    assert content_sha256(tmp_path) == by_hand


def test_renaming_or_editing_a_file_changes_the_hash(tmp_path):
    (tmp_path / "a").write_bytes(b"12")
    (tmp_path / "b").write_bytes(b"3")
    base = content_sha256(tmp_path)
    (tmp_path / "b").rename(tmp_path / "c")
    assert content_sha256(tmp_path) != base
    (tmp_path / "c").rename(tmp_path / "b")
    assert content_sha256(tmp_path) == base
    (tmp_path / "a").write_bytes(b"1")  # the bytes move between files: the sizes keep them apart
    (tmp_path / "b").write_bytes(b"23")
    assert content_sha256(tmp_path) != base


def test_a_missing_path_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError):
        content_sha256(tmp_path / "nope")
