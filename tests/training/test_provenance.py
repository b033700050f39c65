"""The machine record of a run: the CPU model that ``tests/golden.json`` keys agent hashes by."""

import pytest

import os

from qdot.training.provenance import cpu_model, machine, niceness

pytestmark = pytest.mark.fast


def test_cpu_model_reads_the_first_processor(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 143\n"
                    "model name\t: Intel(R) Xeon(R)\nflags\t\t: fpu avx512f\n\n"
                    "processor\t: 1\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n")
    assert cpu_model(info) == "GenuineIntel-6-143"  # "model name" is not "model"; the second CPU not read


def test_cpu_model_without_the_fields(tmp_path):
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nBogoMIPS\t: 50.00\nFeatures\t: fp asimd\nCPU implementer\t: 0x41\n")
    assert cpu_model(arm) == ""
    assert cpu_model(tmp_path / "missing") == ""


def test_machine_records_the_model():
    assert machine()["cpu_model"] == cpu_model()


def test_machine_records_the_niceness():
    assert niceness() == os.nice(0) and machine()["niceness"] == niceness()
