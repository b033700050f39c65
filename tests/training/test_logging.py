"""TensorBoard and W&B backends: read back with the libraries' own readers and compared with the
JSONL files exactly (values and steps), also after a resume."""

import glob
import json
import struct
import sys

import numpy as np
import pytest

from qdot.cli import main
from qdot.behaviour.make import make_dataset
from qdot.training import loggers
from qdot.training.run import resume_run
from qdot.training.rundir import read_jsonl

pytest.importorskip("tensorboardX")
TINY = ["--hidden-dims", "32", "32", "--psi-hidden-dims", "32", "32"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset("hopper-random-v5", tmp_path_factory.mktemp("data"), seed=0, size=2000)


def _train(data, workdir, log, steps=300):
    main(["train", "--algo", "qdot", "--dataset", str(data), "--steps", str(steps), "--eval-interval", "150",
          "--eval-episodes", "1", "--steps-per-call", "50", "--workdir", str(workdir), "--no-progress",
          "--log", log, *TINY])


def _tensorboard(workdir) -> dict:
    """tag -> [(step, value)] through TensorBoard's own EventAccumulator (honours purge_step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(workdir / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _expected(workdir) -> dict:
    out = {}
    for m in read_jsonl(workdir / "metrics.jsonl"):
        for k, v in m.items():
            if k != "step":
                out.setdefault(f"train/{k}", []).append((m["step"], v))
    for e in read_jsonl(workdir / "evaluations.jsonl"):
        for k in ("return", "normalized_score"):
            out.setdefault(f"eval/{k}", []).append((e["step"], e[k]))
    return out


def _wandb_records(path):
    """Records of an offline run's .wandb file, parsed with wandb's own protobuf (wandb.proto).

    wandb >= 0.2x no longer ships a Python reader of the file (wandb-core, in Go, writes it); the
    framing is LevelDB's log format (32 KiB blocks, 7-byte record headers after a 7-byte ':W&B'
    file header), unwrapped here; every record is a ``wandb_internal_pb2.Record``."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = open(path, "rb").read()
    assert data[:4] == b":W&B"
    pos, block, buf, out = 7, 32768, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if length == 0 and kind == 0:
            pos += left
            continue
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        buf = chunk if kind in (1, 2) else buf + chunk
        if kind in (1, 4):
            rec = pb.Record()
            rec.ParseFromString(buf)
            out.append(rec)
            buf = b""
    return out


def _wandb(workdir) -> dict:
    """tag -> [(step, value)] over the run's offline folders in order; as W&B does when it syncs a
    resumed run, a step not above the last one seen is dropped."""
    out, last = {}, -1
    for f in sorted(glob.glob(str(workdir / "wandb" / "wandb" / "offline-run-*" / "*.wandb"))):
        session_last = last
        for rec in _wandb_records(f):
            if rec.WhichOneof("record_type") != "history":
                continue
            step = rec.history.step.num
            if step <= last:
                continue
            session_last = max(session_last, step)
            for item in rec.history.item:
                key = item.key or "/".join(item.nested_key)
                if not key.startswith("_"):
                    out.setdefault(key, []).append((step, json.loads(item.value_json)))
        last = session_last
    return out


@pytest.mark.slow
def test_tensorboard_and_wandb_hold_the_jsonl_values(data, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    run = tmp_path / "run"
    _train(data, run, "jsonl,tensorboard,wandb")
    expected = _expected(run)
    assert {"train/w2_sq", "train/transport_dist", "train/psi_loss", "eval/normalized_score"} <= set(expected)
    assert [s for s, _ in expected["train/w2_sq"]] == list(range(50, 350, 50))

    tb = _tensorboard(run)
    assert set(tb) == set(expected)
    for tag, rows in expected.items():  # TensorBoard stores float32 scalars
        assert [s for s, _ in tb[tag]] == [s for s, _ in rows], tag
        assert [v for _, v in tb[tag]] == [float(np.float32(v)) for _, v in rows], tag

    # tbparse reads the same
    from tbparse import SummaryReader

    df = SummaryReader(str(run / "tensorboard")).scalars
    w2 = df[df.tag == "train/w2_sq"].sort_values("step")
    assert w2.step.tolist() == [s for s, _ in expected["train/w2_sq"]]
    np.testing.assert_array_equal(w2.value.to_numpy(np.float32),
                                  np.float32([v for _, v in expected["train/w2_sq"]]))

    wb = _wandb(run)
    assert set(wb) == set(expected)
    for tag, rows in expected.items():  # W&B keeps the JSON float exactly
        assert wb[tag] == rows, tag
    assert (run / "wandb" / "run_id").exists()


@pytest.mark.slow
def test_resumed_run_logs_every_step_once(data, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    run = tmp_path / "run"
    real = loggers.JsonlLogger.log_metrics

    def dies_at_250(self, record):  # killed after step 200 was logged everywhere, checkpoint at 150
        if record["step"] == 250:
            raise KeyboardInterrupt
        real(self, record)

    monkeypatch.setattr(loggers.JsonlLogger, "log_metrics", dies_at_250)
    with pytest.raises(SystemExit):  # the CLI turns the interrupt into exit status 130
        _train(data, run, "jsonl,tensorboard,wandb")
    monkeypatch.setattr(loggers.JsonlLogger, "log_metrics", real)
    assert [m["step"] for m in read_jsonl(run / "metrics.jsonl")] == [50, 100, 150, 200]
    resume_run(run)
    expected = _expected(run)
    assert [s for s, _ in expected["train/w2_sq"]] == list(range(50, 350, 50))
    assert len(glob.glob(str(run / "tensorboard" / "events.*"))) == 2

    tb = _tensorboard(run)
    for tag, rows in expected.items():
        assert [s for s, _ in tb[tag]] == [s for s, _ in rows], tag
        assert [v for _, v in tb[tag]] == [float(np.float32(v)) for _, v in rows], tag

    wb = _wandb(run)
    assert len(glob.glob(str(run / "wandb" / "wandb" / "offline-run-*"))) == 2
    for tag, rows in expected.items():
        assert [s for s, _ in wb[tag]] == [s for s, _ in rows], tag
        if tag != "train/updates_per_s":  # step 200 keeps the first session's (identical) values
            assert wb[tag] == rows, tag


@pytest.mark.fast
def test_backend_names_and_missing_package(tmp_path, monkeypatch):
    from qdot.errors import DataError, QdotError

    assert loggers.parse_backends("tensorboard") == ["jsonl", "tensorboard"]
    assert loggers.parse_backends("jsonl,wandb,wandb") == ["jsonl", "wandb"]
    with pytest.raises(DataError, match="unknown backend"):
        loggers.parse_backends("jsonl,mlflow")
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # as if not installed
    with pytest.raises(QdotError, match=r"pip install 'qdot\[logging\]'"):
        loggers.open_loggers("tensorboard", tmp_path)
