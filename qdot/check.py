"""``qdot check RUN``: a certificate for a trained Q-DOT map on the run's own dataset.

T(s, .) = grad_a psi(s, .) is an optimal-transport map (Brenier) only if psi(s, .) is convex in a
for each fixed state s. The checks, on states and actions drawn from the run's dataset:

* convexity along segments: the largest violation of
  psi(s, (1-t) a0 + t a1) <= (1-t) psi(s, a0) + t psi(s, a1) over random segments [a0, a1] in the
  action box and t in (0, 1), relative to max(1, |psi(s, a0)|, |psi(s, a1)|);
* the smallest eigenvalue of the Hessian grad_a^2 psi(s, a) at sampled dataset points, relative to
  max(1, the largest |eigenvalue| at that point);
* exact-OT optimality at fixed states: for each of K dataset states, M actions (the dataset actions
  of its M/2 nearest neighbours in observation space and M/2 uniform samples in the box) and their
  images T(s, a); POT's exact solver ``ot.emd2`` gives the optimal cost of coupling {a} with {T(s, a)}
  (uniform weights, squared Euclidean cost); ratio = cost of the identity pairing a_i -> T(s, a_i)
  / optimal cost, which is 1 exactly when the pairing is optimal (cyclically monotone);
* mean ||a - T(s, a)||, the W_2^2 estimate E||a - T||^2 and the fraction of T outside the action box,
  on a sample of the dataset's transitions.

The first three and the outside fraction have thresholds (options of :class:`CheckConfig`); the
command exits with status 1 when a check fails. Needs POT: ``pip install 'qdot[check]'``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from qdot.errors import DataError
from qdot.errors import require

ACTION_LOW, ACTION_HIGH = -1.0, 1.0


@dataclasses.dataclass
class CheckConfig:
    states: int = 32
    """K: dataset states of the exact-OT check."""
    actions: int = 32
    """M: actions per state in the exact-OT check (half nearest-neighbour dataset actions, half uniform)."""
    segments: int = 2000
    """Random segments of the convexity check."""
    hessian_points: int = 500
    """Dataset points of the Hessian check."""
    sample: int = 20000
    """Dataset transitions for the transport statistics and the nearest-neighbour search."""
    seed: int = 0
    """Seed of every draw."""
    convexity_tol: float = 1e-4
    """Fail if the largest relative convexity violation exceeds this."""
    hessian_tol: float = 1e-4
    """Fail if the smallest relative Hessian eigenvalue is below -hessian_tol."""
    ot_tol: float = 1e-3
    """Fail if the largest identity / optimal cost ratio exceeds 1 + ot_tol."""
    max_outside_frac: float = 0.5
    """Fail if more than this fraction of T(s, a) lies outside the action box."""


def potential(run):
    """psi(s, a) of a loaded Q-DOT run as a function of batches (s, a) -> (batch,)."""
    agent = run.agent
    if run.algo.transport is None:
        raise DataError(f"{run.workdir}: a {run.config['algo']} run has no potential psi (qdot check needs a "
                        f"Q-DOT run)")
    return lambda s, a: agent.psi.apply_fn(agent.psi.params, s, a)


def _dataset(run):
    from qdot.data import load_dataset
    from qdot.training.rundir import run_config_from_dict

    rc = run_config_from_dict(run.config["run"])
    return load_dataset(run.config["data"]["path"], rc.preprocessing, env_id=run.config["data"]["env_id"],
                        check_env=False).transitions


def certify(run, cfg: CheckConfig = CheckConfig(), psi=None) -> dict:
    """Every check on a loaded run; ``psi`` overrides the run's potential (tests)."""
    ot = require("ot", "check", "qdot check")
    psi = psi or potential(run)
    t = _dataset(run)
    rng = np.random.default_rng(cfg.seed)
    idx = rng.choice(len(t), size=min(cfg.sample, len(t)), replace=False)
    obs, act = np.asarray(t.observations[idx], np.float32), np.asarray(t.actions[idx], np.float32)
    d = act.shape[1]
    psi_j = jax.jit(psi)
    grad = jax.jit(lambda s, a: jax.grad(lambda x: jnp.sum(psi(s, x)))(a))

    # transport statistics on the sample
    moved = np.concatenate([np.asarray(grad(obs[i:i + 4096], act[i:i + 4096])) for i in range(0, len(obs), 4096)])
    dist_sq = np.sum((act.astype(np.float64) - moved) ** 2, axis=-1)
    outside = float(np.mean(np.any((moved < ACTION_LOW) | (moved > ACTION_HIGH), axis=-1)))

    # convexity along random segments
    s_seg = obs[rng.integers(len(obs), size=cfg.segments)]
    a0, a1 = (rng.uniform(ACTION_LOW, ACTION_HIGH, (cfg.segments, d)).astype(np.float32) for _ in range(2))
    ts = np.linspace(0.0, 1.0, 11)[1:-1]
    p0, p1 = np.asarray(psi_j(s_seg, a0), np.float64), np.asarray(psi_j(s_seg, a1), np.float64)
    scale = np.maximum(1.0, np.maximum(np.abs(p0), np.abs(p1)))
    worst_abs, worst_rel = -np.inf, -np.inf
    for tt in ts:
        mid = np.asarray(psi_j(s_seg, ((1 - tt) * a0 + tt * a1).astype(np.float32)), np.float64)
        gap = mid - ((1 - tt) * p0 + tt * p1)
        worst_abs, worst_rel = max(worst_abs, float(gap.max())), max(worst_rel, float((gap / scale).max()))

    # Hessian eigenvalues at dataset points
    hp = rng.choice(len(obs), size=min(cfg.hessian_points, len(obs)), replace=False)
    hess = jax.jit(jax.vmap(jax.hessian(lambda a, s: psi(s[None], a[None])[0]), in_axes=(0, 0)))
    eig = np.linalg.eigvalsh(np.asarray(hess(act[hp], obs[hp]), np.float64))
    rel_min = eig[:, 0] / np.maximum(1.0, np.abs(eig).max(axis=1))

    # exact OT at fixed states
    k = min(cfg.states, len(obs))
    m_nn = min(cfg.actions // 2, len(obs))
    ratios, id_costs, ot_costs = [], [], []
    for i in rng.choice(len(obs), size=k, replace=False):
        s = obs[i]
        nn_idx = np.argsort(np.sum((obs - s) ** 2, axis=-1))[:m_nn]
        a = np.concatenate([act[nn_idx], rng.uniform(ACTION_LOW, ACTION_HIGH, (cfg.actions - m_nn, d))]).astype(np.float32)
        ta = np.asarray(grad(np.repeat(s[None], len(a), 0), a), np.float64)
        cost = np.sum((a.astype(np.float64)[:, None, :] - ta[None, :, :]) ** 2, axis=-1)
        w = np.full(len(a), 1.0 / len(a))
        identity = float(np.trace(cost) / len(a))
        optimal = float(ot.emd2(w, w, cost))
        ratios.append(1.0 if identity <= optimal + 1e-15 else identity / max(optimal, 1e-300))
        id_costs.append(identity)
        ot_costs.append(optimal)

    checks = {
        "convexity": {"max_violation": worst_abs, "max_relative_violation": worst_rel,
                      "threshold": cfg.convexity_tol, "passed": worst_rel <= cfg.convexity_tol},
        "hessian": {"min_eigenvalue": float(eig[:, 0].min()), "min_relative_eigenvalue": float(rel_min.min()),
                    "max_eigenvalue": float(eig[:, -1].max()), "threshold": -cfg.hessian_tol,
                    "passed": float(rel_min.min()) >= -cfg.hessian_tol},
        "ot_optimality": {"max_ratio": float(max(ratios)), "mean_ratio": float(np.mean(ratios)),
                          "mean_identity_cost": float(np.mean(id_costs)), "mean_optimal_cost": float(np.mean(ot_costs)),
                          "threshold": 1.0 + cfg.ot_tol, "passed": max(ratios) <= 1.0 + cfg.ot_tol},
        "action_box": {"outside_frac": outside, "threshold": cfg.max_outside_frac,
                       "passed": outside <= cfg.max_outside_frac},
    }
    return {"run": str(run.workdir), "step": run.step, "dataset": run.config["data"]["id"],
            "transport": {"mean_dist": float(np.mean(np.sqrt(dist_sq))), "w2_sq": float(np.mean(dist_sq)),
                          "outside_frac": outside, "transitions": int(len(obs))},
            "checks": checks, "passed": all(c["passed"] for c in checks.values()),
            "config": dataclasses.asdict(cfg)}


def format_report(out: dict) -> str:
    c, tr = out["checks"], out["transport"]
    mark = lambda ok: "ok  " if ok else "FAIL"
    lines = [f"qdot check {out['run']} (step {out['step']}, {out['dataset']})",
             f"  {mark(c['convexity']['passed'])} convexity along segments: max relative violation "
             f"{c['convexity']['max_relative_violation']:.3g} (absolute {c['convexity']['max_violation']:.3g}; "
             f"threshold {c['convexity']['threshold']:g})",
             f"  {mark(c['hessian']['passed'])} Hessian of psi in a: smallest eigenvalue {c['hessian']['min_eigenvalue']:.4g} "
             f"(relative {c['hessian']['min_relative_eigenvalue']:.3g}; threshold {c['hessian']['threshold']:g})",
             f"  {mark(c['ot_optimality']['passed'])} exact OT at fixed states: identity / optimal cost "
             f"max {c['ot_optimality']['max_ratio']:.6f}, mean {c['ot_optimality']['mean_ratio']:.6f} "
             f"(threshold {c['ot_optimality']['threshold']:g})",
             f"  {mark(c['action_box']['passed'])} T outside the action box: {c['action_box']['outside_frac']:.4f} "
             f"(threshold {c['action_box']['threshold']:g})",
             f"  mean ||a - T|| {tr['mean_dist']:.4f}, W2^2 {tr['w2_sq']:.5f} over {tr['transitions']} transitions",
             "certificate: " + ("passed" if out["passed"] else "FAILED")]
    return "\n".join(lines)


def validate_check(cfg: CheckConfig) -> None:
    """Refuse counts below 1, a bad seed, and tolerances that are negative or not finite (a NaN
    tolerance would fail every certificate; a negative one, every honest map)."""
    from qdot.training.validate import MAX_SEED, check_float, check_int

    for name in ("states", "actions", "segments", "hessian_points"):
        check_int(name, getattr(cfg, name), 1)
    check_int("sample", cfg.sample, 2)
    check_int("seed", cfg.seed, 0, MAX_SEED)
    for name in ("convexity_tol", "hessian_tol", "ot_tol"):
        check_float(name, getattr(cfg, name), (0.0, True, float("inf"), False))
    check_float("max_outside_frac", cfg.max_outside_frac, (0.0, True, 1.0, True))


def check_run(run_dir, cfg: CheckConfig = CheckConfig()) -> dict:
    """Load, certify, write <run>/check.json; returns the report."""
    import qdot

    validate_check(cfg)
    out = certify(qdot.load_run(run_dir), cfg)
    (Path(run_dir) / "check.json").write_text(json.dumps(out, indent=2))
    return out
