"""The first command: the default dataset hopper-medium-v5 is made on first use (with a progress
callback that leaves the bytes unchanged), and the final line compares the score with the data's own."""

import hashlib

import numpy as np
import pytest

from qdot.cli import main
from qdot.behaviour import make
from qdot.data import load_dataset, registry
from qdot.training import config, run as run_mod


@pytest.mark.fast
def test_progress_callback_leaves_the_bytes_unchanged(tmp_path):
    seen = []
    a = make.make_dataset("hopper-random-v5", tmp_path / "a", seed=2, size=2500)
    b = make.make_dataset("hopper-random-v5", tmp_path / "b", seed=2, size=2500,
                              progress=lambda done, total: seen.append((done, total)))
    assert hashlib.sha256(a.read_bytes()).hexdigest() == hashlib.sha256(b.read_bytes()).hexdigest()
    assert seen == [(1000, 2500), (2000, 2500), (2500, 2500)]


@pytest.mark.slow
def test_default_dataset_is_made_on_first_use_and_the_final_line_shows_the_datas_score(tmp_path, monkeypatch, capsys):
    assert config.DEFAULT_DATASET == "hopper-medium-v5"
    real = make.make_dataset
    calls = []

    def small(dataset_id, data_dir=None, progress=None, **kw):  # 1M steps would take minutes
        calls.append(dataset_id)
        path = real(dataset_id, data_dir, size=1500, progress=progress)
        target = registry.resolve(dataset_id, data_dir).path
        path.rename(target)
        return target

    monkeypatch.setattr(make, "make_dataset", small)
    main(["train", "--algo", "bc", "--data-dir", str(tmp_path), "--steps", "100", "--eval-interval", "100",
          "--eval-episodes", "1", "--steps-per-call", "100", "--workdir", str(tmp_path / "run"),
          "--hidden-dims", "32", "32"])
    assert calls == ["hopper-medium-v5"]
    line = capsys.readouterr().out.strip().splitlines()[-1]
    ds = load_dataset("hopper-medium-v5", data_dir=str(tmp_path))
    by_hand = np.mean(ds.normalize(ds.transitions.trajectory_returns(ds.raw_rewards)))
    assert line.startswith("bc on hopper-medium-v5 (seed 0, 100 steps): normalized score ")
    assert f"(the data's own: {by_hand:.1f}), return " in line
    assert run_mod.dataset_normalized_return(ds) == pytest.approx(by_hand, rel=1e-12)
    assert by_hand > 10  # the medium policy's data, well above random
