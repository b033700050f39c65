"""Reading run directories: every damaged file is a DataError naming it (line numbers for JSONL),
except the partial last line an interrupted append leaves, which is dropped."""

import json

import pytest

from qdot.errors import DataError
from qdot.training.rundir import RunDir, read_jsonl, truncate_jsonl

pytestmark = pytest.mark.fast

A, B = json.dumps({"step": 100, "x": 0.1}), json.dumps({"step": 200, "x": 0.30000000000000004})


def test_a_partial_last_line_is_dropped_and_truncation_keeps_the_bytes(tmp_path):
    p = tmp_path / "metrics.jsonl"
    p.write_text(A + "\n" + B + "\n" + '{"step": 3')  # killed while appending
    assert read_jsonl(p) == [json.loads(A), json.loads(B)]
    truncate_jsonl(p, 150)
    assert p.read_text() == A + "\n"
    p.write_text(A + "\n" + B + "\n")
    truncate_jsonl(p, 200)
    assert p.read_text() == A + "\n" + B + "\n"


@pytest.mark.parametrize("text, needle", [
    (A + "\ngarbage\n" + B + "\n", "line 2: not valid JSON"),
    (A + "\n" + '{"step": 3\n', "line 2: not valid JSON"),  # complete (newline-ended) but broken
    (A + "\n[1, 2]\n", "line 2: expected a JSON object, found list"),
])
def test_a_damaged_jsonl_line_is_named(tmp_path, text, needle):
    p = tmp_path / "evaluations.jsonl"
    p.write_text(text)
    with pytest.raises(DataError) as err:
        read_jsonl(p)
    assert str(err.value).startswith(f"{p}: {needle}")


def test_truncation_refuses_a_record_without_a_step(tmp_path):
    p = tmp_path / "metrics.jsonl"
    p.write_text(A + "\n" + json.dumps({"x": 1}) + "\n")
    with pytest.raises(DataError, match="record 2: key 'step'"):
        truncate_jsonl(p, 100)


@pytest.mark.parametrize("text, needle", [("{", "not valid JSON"), ("[1]", "expected a JSON object"),
                                          ('"x"', "expected a JSON object")])
def test_a_damaged_final_json_is_named(tmp_path, text, needle):
    (tmp_path / "final.json").write_text(text)
    with pytest.raises(DataError) as err:
        RunDir(tmp_path).final()
    assert str(err.value).startswith(f"{tmp_path / 'final.json'}: {needle}")


def test_a_config_with_a_bad_value_is_refused_like_the_option(tmp_path):
    from qdot.training.config import RunConfig
    import dataclasses

    from qdot import agents

    run = dataclasses.asdict(RunConfig(algo="iql", dataset="x"))
    cfg = {"algo": "iql", "run": run | {"steps": "abc"}, "data": {"obs_dim": 11, "act_dim": 3},
           "agent": dataclasses.asdict(agents.get("iql").config_cls())}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(DataError) as err:
        RunDir(tmp_path).configs()
    assert str(err.value) == f"{tmp_path / 'config.json'}: --steps abc: expected an integer in [1, 2147483647]"
    cfg["run"]["steps"], cfg["agent"]["actor_lr"] = 10, -1.0
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(DataError, match="--actor-lr -1.0"):
        RunDir(tmp_path).configs()
    cfg["agent"]["actor_lr"] = 3e-4
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    assert RunDir(tmp_path).configs()[1].steps == 10
