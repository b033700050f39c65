"""The test session's shared JAX compilation cache (tests/conftest.py) is in effect, in this process
and in the subprocesses the tests start, and the opt-out turns it off."""

import os
import subprocess
import sys

import jax
import pytest

pytestmark = pytest.mark.slow  # subprocesses


@pytest.mark.skipif("QDOT_TEST_NO_JAX_CACHE" in os.environ, reason="the cache is turned off")
def test_the_session_compiles_into_one_shared_cache():
    d = os.environ["JAX_COMPILATION_CACHE_DIR"]
    assert jax.config.jax_compilation_cache_dir == d
    probe = "import jax; print(jax.config.jax_compilation_cache_dir)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == d  # a `qdot` subprocess inherits it


def test_the_opt_out_leaves_jax_without_a_cache(tmp_path):
    """conftest.py imported with QDOT_TEST_NO_JAX_CACHE set (and no cache of the user's) sets none."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env["QDOT_TEST_NO_JAX_CACHE"] = "1"
    probe = ("import runpy, os; runpy.run_path('tests/conftest.py');"
             "print(os.environ.get('JAX_COMPILATION_CACHE_DIR', 'none'))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    run = lambda: subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                                 env=env, cwd=root).stdout
    assert run().strip() == "none"
    env.pop("QDOT_TEST_NO_JAX_CACHE")
    assert "qdot-test-jax-cache-pid" in run()
