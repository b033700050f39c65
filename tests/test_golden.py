"""The computation the experiments depend on does not change unnoticed: every agent's parameters
after 200 updates and the bytes of two small generated datasets match ``tests/golden.json``
bit for bit (single-threaded XLA, as the sweeps run)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def hashes():
    env = dict(os.environ, XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    out = subprocess.run([sys.executable, str(HERE / "golden.py")], capture_output=True, text=True, env=env,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["agents", "datasets"])
def test_matches_the_recorded_hashes(hashes, kind):
    golden = json.loads((HERE / "golden.json").read_text())
    sys.path.insert(0, str(HERE))
    try:
        from golden import expected_agents, expected_datasets
    finally:
        sys.path.remove(str(HERE))
    if kind == "agents":  # XLA's CPU numerics differ between CPU classes, and models: a record per model
        key, record = expected_agents(golden, hashes["agents_class"], hashes["machine_class"])
        assert record is not None, (f"no agent hashes are recorded for this machine ({hashes['agents_class']}) "
                                    f"or its CPU class (recorded: {sorted(golden['agents'])}); record them "
                                    "with python tests/golden.py --update on unchanged code")
        golden = {"agents": record, "versions": golden["versions"]}  # the record under key
    else:  # the d4rl recipe's medium differs between classes: those classes' own hashes
        golden = dict(golden, datasets=expected_datasets(golden, hashes["machine_class"]))
    changed = {k: (golden[kind].get(k), v) for k, v in hashes[kind].items() if golden[kind].get(k) != v}
    drift = {k: (golden["versions"].get(k), v) for k, v in hashes["versions"].items() if golden["versions"].get(k) != v}
    assert not changed, (f"{kind} changed bit for bit: {sorted(changed)}; "
                         + (f"installed versions differ from the recorded ones (recorded, installed): {drift}; "
                            "install with -c constraints.txt" if drift else "if meant, run tests/golden.py --update"))
    assert set(hashes[kind]) == set(golden[kind])


def _pins(text: str) -> dict:
    return dict(line.split("==") for line in text.splitlines() if "==" in line and not line.startswith("#"))


@pytest.mark.fast
def test_the_pins_agree():
    """constraints.txt pins what golden.json was recorded with; pyproject.toml pins the same MuJoCo (it
    decides the generated data); the README's commands and CI install with the constraints."""
    root = HERE.parent
    pins = _pins((root / "constraints.txt").read_text())
    assert json.loads((HERE / "golden.json").read_text())["versions"] == pins
    from qdot.training.provenance import PACKAGES  # every run records the versions of the same packages
    assert set(PACKAGES) == set(pins)
    deps = (root / "pyproject.toml").read_text()
    assert f'"mujoco=={pins["mujoco"]}"' in deps
    readme = (root / "README.md").read_text().split("```bash", 1)[1].split("```", 1)[0]
    assert readme.count("-c constraints.txt") == 2  # the setup command and the test command
    assert "-c constraints.txt" in (root / ".ci" / "run").read_text()


@pytest.mark.fast
def test_agent_hashes_are_recorded_per_machine_class():
    """--update replaces only this CPU class's agent hashes; every class records the same variants
    or a subset of them (a class recorded before a variant existed lacks it), and none is stale."""
    sys.path.insert(0, str(HERE))
    try:
        import golden as g
    finally:
        sys.path.remove(str(HERE))
    import platform

    cls = g.machine_class()
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    assert cls.startswith(platform.machine())
    assert cls.endswith("-avx512") == (" avx512f" in flags)
    recorded = json.loads((HERE / "golden.json").read_text())
    for name, hashes in recorded["agents"].items():
        assert set(hashes) <= set(g.VARIANTS), (name, set(hashes) - set(g.VARIANTS))
    new = g.updated(recorded, {"machine_class": "test-class", "agents": {"bc": "x"}, "datasets": {"d": "y"},
                               "versions": recorded["versions"]})
    assert new["agents"]["test-class"] == {"bc": "x"}
    assert {k: v for k, v in new["agents"].items() if k != "test-class"} == recorded["agents"]
    # a model's record: written under class/model (and the class's where the class has none); read
    # before the class's, which stands for the class's other models
    two = g.updated(new, {"machine_class": "test-class", "agents_class": "test-class/M-1-2", "agents": {"bc": "z"},
                          "datasets": {"d": "y"}, "versions": recorded["versions"]})
    assert two["agents"]["test-class"] == {"bc": "x"} and two["agents"]["test-class/M-1-2"] == {"bc": "z"}
    assert g.expected_agents(two, "test-class/M-1-2", "test-class") == ("test-class/M-1-2", {"bc": "z"})
    assert g.expected_agents(two, "test-class/M-9-9", "test-class") == ("test-class", {"bc": "x"})
    assert g.expected_agents(two, "none/M-1-2", "none") == (None, None)
    first = g.updated({**recorded, "agents": {}}, {"machine_class": "c", "agents_class": "c/M-1-2",
                                                    "agents": {"bc": "w"}, "datasets": {"d": "y"},
                                                    "versions": recorded["versions"]})
    assert first["agents"] == {"c": {"bc": "w"}, "c/M-1-2": {"bc": "w"}}
    from qdot.training.provenance import cpu_model
    model = cpu_model()
    assert g.agents_class() == (f"{cls}/{model}" if model else cls)
    if " avx" in flags:  # x86 Linux: vendor, family and model from /proc/cpuinfo
        assert model.count("-") == 2 and model.split("-")[1].isdigit(), model
    assert new["datasets"] == {"d": "y"}
    # datasets: shared once; a class whose bytes differ records its own, which only it must reproduce
    base = {**recorded, "datasets": {"a": "1", "b": "2"}, "datasets_by_class": {"other": {"a": "0"}}}
    mine = g.updated(base, {"machine_class": "mine", "agents": {}, "datasets": {"a": "1", "b": "3"},
                            "versions": recorded["versions"]})
    assert mine["datasets"] == {"a": "1", "b": "2"}
    assert mine["datasets_by_class"] == {"other": {"a": "0"}, "mine": {"b": "3"}}
    assert g.expected_datasets(mine, "mine") == {"a": "1", "b": "3"}
    assert g.expected_datasets(mine, "other") == {"a": "0", "b": "2"}
    assert g.expected_datasets(mine, "third") == {"a": "1", "b": "2"}
    same = g.updated(mine, {"machine_class": "mine", "agents": {}, "datasets": {"a": "1", "b": "2"},
                            "versions": recorded["versions"]})  # back to the shared bytes: no override
    assert same["datasets_by_class"] == {"other": {"a": "0"}}
