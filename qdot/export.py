"""Exporting a run's deterministic policy (what ``qdot.load_run(RUN).act`` computes).

``qdot export RUN --format onnx`` writes ``policy.onnx`` through jax2onnx: input ``observations``
(float32, batch x obs_dim, dynamic batch), output ``actions`` (float32, batch x act_dim).

``qdot export RUN --format npz`` writes ``policy.npz``: the actor's weights and the numbers of the
forward pass below, which :func:`numpy_policy` evaluates in pure NumPy. Every algorithm's
deterministic policy is the same chain:

    x = (observations - obs_mean) / obs_std        (TD3+BC's normalisation; identity for the others)
    x = relu(x @ W_i + b_i)                        for i = 0 .. n_layers - 2
    actions = clip(tanh(x @ W_last + b_last), -1, 1)

(IQL, Q-DOT, BC and 10%BC: tanh of the Gaussian mean, clipped; AdvW: tanh of the squashed
Gaussian's mu; TD3+BC: the deterministic tanh actor.) The keys of the file are ``W0, b0, ...``,
``n_layers``, ``obs_mean``, ``obs_std``, ``algo`` and ``forward`` (this description).
Decision Transformer runs are refused (one error line): their policy keeps a context of the
episode's last steps, which neither format carries.
Runs trained with ``--matmul-dtype bfloat16`` round the products' operands to bfloat16; the
exported forward pass is float32, so it matches such a run only to about 1e-2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qdot.errors import require

FORMATS = ("onnx", "npz")
FORWARD = ("x = (obs - obs_mean) / obs_std; x = relu(x @ W_i + b_i) for i < n_layers - 1; "
           "actions = clip(tanh(x @ W_last + b_last), -1, 1)")


def policy_layers(run) -> dict:
    """The actor's dense chain of a loaded run: {"layers": [(W, b), ...], "obs_mean", "obs_std"}."""
    agent, name = run.agent, run.config["algo"]
    params = agent.actor.params["params"]
    mlp = params["MLP_0"]
    hidden = [mlp[f"Dense_{i}"] for i in range(len(mlp))]
    # Gaussian actors: the MLP's layers are all hidden, the mean / mu is the module's own Dense_0;
    # TD3+BC's actor is one MLP whose last layer is the output
    chain = hidden if name == "td3bc" else hidden + [params["Dense_0"]]
    layers = [(np.asarray(d["kernel"], np.float32), np.asarray(d["bias"], np.float32)) for d in chain]
    obs_dim = layers[0][0].shape[0]
    if hasattr(agent, "obs_mean"):
        mean, std = np.asarray(agent.obs_mean, np.float32), np.asarray(agent.obs_std, np.float32)
    else:
        mean, std = np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32)
    return {"layers": layers, "obs_mean": mean.reshape(obs_dim), "obs_std": std.reshape(obs_dim)}


def numpy_forward(weights: dict, observations) -> np.ndarray:
    """The forward pass of the module docstring, in float32 NumPy."""
    x = (np.asarray(observations, np.float32) - weights["obs_mean"]) / weights["obs_std"]
    n = int(weights["n_layers"])
    for i in range(n):
        x = x @ weights[f"W{i}"] + weights[f"b{i}"]
        x = np.maximum(x, 0.0) if i < n - 1 else np.clip(np.tanh(x), -1.0, 1.0)
    return x.astype(np.float32)


def numpy_policy(npz_path):
    """A pure-NumPy policy ``observations (batch x obs_dim) -> actions`` from ``policy.npz``."""
    with np.load(npz_path, allow_pickle=False) as z:
        weights = {k: z[k] for k in z.files}
    return lambda observations: numpy_forward(weights, observations)


def export_npz(run, path) -> Path:
    chain = policy_layers(run)
    arrays = {"n_layers": np.int64(len(chain["layers"])), "obs_mean": chain["obs_mean"], "obs_std": chain["obs_std"],
              "algo": np.array(run.config["algo"]), "forward": np.array(FORWARD)}
    for i, (w, b) in enumerate(chain["layers"]):
        arrays[f"W{i}"], arrays[f"b{i}"] = w, b
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)
    return path


def export_onnx(run, path) -> Path:
    """The JAX policy ``algo.act(agent, .)`` converted by jax2onnx (parameters baked in as constants)."""
    jax2onnx = require("jax2onnx", "export", "qdot export --format onnx")
    require("onnx", "export", "qdot export --format onnx")
    algo, agent = run.algo, run.agent
    obs_dim = int(run.config["data"]["obs_dim"])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    jax2onnx.to_onnx(lambda observations: algo.act(agent, observations), [("B", obs_dim)],
                     model_name=f"qdot_{run.config['algo']}_policy", input_names=["observations"],
                     output_names=["actions"], return_mode="file", output_path=str(path))
    return path


def onnx_policy(onnx_path):
    """``observations -> actions`` through onnxruntime (for checking an exported file)."""
    ort = require("onnxruntime", "export", "running an exported ONNX policy")
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    return lambda observations: sess.run(None, {name: np.asarray(observations, np.float32)})[0]


def export_run(run_dir, fmt: str = "onnx", out=None) -> Path:
    """Write the run's policy as ``fmt`` to ``out`` (default ``<run>/policy.<fmt>``)."""
    import qdot
    from qdot.errors import DataError

    if fmt not in FORMATS:
        raise DataError(f"--format {fmt}: unknown export format (expected one of {', '.join(FORMATS)})")
    from qdot.errors import ConfigError, writing

    run = qdot.load_run(run_dir)
    if run.algo.step_context is not None:
        raise ConfigError(f"{run_dir}: qdot export does not support {run.config['algo']} runs: the policy "
                          f"acts on a context of its episode's last steps, and export writes memoryless "
                          f"observations -> actions policies only")
    out = Path(out) if out else Path(run_dir) / f"policy.{fmt}"
    with writing(f"--out {out}"):
        return export_onnx(run, out) if fmt == "onnx" else export_npz(run, out)
