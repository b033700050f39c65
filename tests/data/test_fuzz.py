"""Property-based fuzzing of the D4RL reader: any file either loads into valid transitions or is
refused with qdot's own error class, never any other exception."""

import warnings

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qdot.data.loader import load_dataset
from qdot.errors import QdotError

KEYS = ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")
DTYPES = ("float16", "float32", "float64", "int8", "int32", "int64", "uint8", "bool", "bytes")
SPECIALS = (np.nan, np.inf, -np.inf, 1e300, -2.0, 50.0, 0.5, 2.0)


@st.composite
def d4rl_files(draw):
    n = draw(st.integers(0, 40))
    obs_dim, act_dim = draw(st.integers(0, 4)), draw(st.integers(0, 3))
    natural = {"observations": (n, obs_dim), "actions": (n, act_dim), "rewards": (n,), "terminals": (n,),
               "timeouts": (n,), "next_observations": (n, obs_dim)}
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    spec = {}
    for key in KEYS:
        mode = draw(st.sampled_from(["normal"] * 24 + ["missing", "group", "reshape", "dtype", "special",
                                                     "declared"]))
        shape = natural[key]
        dtype = "bool" if key in ("terminals", "timeouts") else "float32"
        if mode == "missing":
            continue
        if mode == "reshape":
            shape = tuple(draw(st.lists(st.integers(0, 6), min_size=0, max_size=3)))
        if mode == "dtype":
            dtype = draw(st.sampled_from(DTYPES))
        if dtype == "bool":
            value = rng.random(shape) < 0.2
        elif dtype == "bytes":
            value = np.array([b"0.5"] * int(np.prod(shape)), dtype="S3").reshape(shape)
        elif dtype.startswith(("int", "uint")):
            value = rng.integers(0, 3, shape).astype(dtype)
        else:
            value = rng.uniform(-1, 1, shape).astype(dtype)
        if mode == "special" and value.size and value.dtype.kind == "f":
            value = value.astype(np.float64)
            value.flat[draw(st.integers(0, value.size - 1))] = draw(st.sampled_from(SPECIALS))
        spec[key] = ("group" if mode == "group" else "declared" if mode == "declared" else "data", value)
    truncate = draw(st.one_of(st.none(), st.floats(0.0, 1.0)))
    return spec, truncate


def _write(path, spec, truncate):
    with h5py.File(path, "w") as f:
        for key, (how, value) in spec.items():
            if how == "group":
                f.create_group(key).create_dataset("x", data=value)
            elif how == "declared":  # a shape with no data behind it
                f.create_dataset(key, shape=(2 ** 40,) + value.shape[1:], dtype=value.dtype)
            else:
                f.create_dataset(key, data=value)
    if truncate is not None:
        b = path.read_bytes()
        path.write_bytes(b[: int(len(b) * truncate)])


def _assert_valid(t):
    n = len(t)
    assert n > 0
    for name in ("observations", "actions", "rewards", "masks", "next_observations", "dones_float"):
        arr = getattr(t, name)
        assert arr.dtype == np.float32 and arr.shape[0] == n and np.isfinite(arr).all(), name
    assert t.observations.ndim == t.actions.ndim == t.next_observations.ndim == 2
    assert t.observations.shape == t.next_observations.shape
    assert np.abs(t.actions).max() <= 1.0
    assert set(np.unique(t.masks)) <= {0.0, 1.0}


@pytest.mark.fast
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(d4rl_files())
def test_any_d4rl_file_loads_validly_or_is_a_qdot_error(tmp_path, case):
    spec, truncate = case
    path = tmp_path / "fuzz.hdf5"
    _write(path, spec, truncate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            ds = load_dataset(str(path), env_id=None, check_env=False)
        except QdotError:
            return
    _assert_valid(ds.transitions)
