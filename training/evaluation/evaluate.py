"""Evaluation of reference controllers and learned policies on a scenario.

:func:`evaluate` is a pure function of ``(policy, scenario, episodes, seed)``: episode k
uses episode seed ``seed + k`` for every policy, whatever the batch size, and all
episodes run as one batch through :class:`~formation_env.core.FormationSim` by default
(no Python loop over environments inside a step). Because every episode depends only on
its own seed, batched, one-at-a-time and distributed evaluation give the same
per-episode numbers (``per_episode`` in the result) and so the same summary.

The pieces, one module each:

- :mod:`training.evaluation.policies`: what a policy is (a reference controller by name, ``zero``,
  a saved SB3 model or RLlib checkpoint with its sidecar, a policy file of ``formation
  calibrate`` (constant offset or integral loop), an InnerController) and how it runs;
- :mod:`training.evaluation.episodes`: the batched episodes and their per-episode rows (the
  per-episode metrics are defined in :mod:`formation_env.metrics`; which there are, how
  each is aggregated and printed: the table :data:`formation_env.metric_table.METRICS`);
- :mod:`training.evaluation.statistics`: the metrics over episodes and their 95 % intervals (the
  definitions of every summary metric);
- :mod:`training.evaluation.results`: the results document and recorded episodes on disk;
  :mod:`training.common.jsonio` the JSON form (non-finite numbers are written as ``null``).

Their public names are importable from here too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.presets import resolve
from training.common.config_diff import warn_differences
from training.common.jsonio import jsonable, write_json
from training.common.provenance import git_commit
from training.evaluation.episodes import PER_EPISODE_KEYS, run_episodes
from training.evaluation.policies import (
    INTERFACE_PREFIXES,
    SIDECAR_KEYS,
    PolicySpec,
    make_policy,
    policy_config,
    policy_names,
    read_model_metadata,
    reference_policies,
    sidecar_path,
    split_model_overrides,
)
from training.evaluation.results import load_record, results_document, save_record
from training.evaluation.statistics import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    CI_METHOD,
    MEAN_METRICS,
    RATE_METRICS,
    Z_CHANNELS,
    bootstrap_interval,
    summarize,
    wilson_interval,
)


def evaluate(
    policy: Any,
    scenario: Any,
    episodes: int,
    seed: int,
    batch_size: int | None = None,
    record: bool = False,
    overrides: Mapping[str, Any] | None = None,
    controller_overrides: Mapping[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``scenario`` for ``episodes`` episodes (seeds seed .. seed+K-1).

    Args:
        policy: a name of :data:`POLICY_NAMES`, a saved SB3 model path (.zip), an RLlib
            checkpoint folder, an InnerController, or a :class:`PolicySpec`.
        scenario: preset name, config file path, dict or EnvConfig.
        episodes: K >= 1.
        seed: S >= 0; episode k uses seed S + k.
        batch_size: environments stepped together (default: all K in one batch). The
            results do not depend on it.
        record: also return ``result["record"]``, time series of episode 0 at the env-step
            rate (numpy arrays; see :class:`training.evaluation.episodes.Recorder`): ``time`` (T,),
            ``poses`` (T, N, 3) of all robots (0 = root leader), ``velocities``,
            ``distance``, ``bearing``,
            their errors and desired values (T, F), ``connected``, ``obstacle_clearance``,
            ``fault_effectiveness``/``fault_bias`` (T, F, 2), ``inner_torque``,
            ``commanded_torque``, ``applied_torque`` (T, F, 2) [N m], and with a
            diagnosing controller ``diag_*`` (its diagnostics: ``diag_z``, ``diag_width``,
            ``diag_distance_lower``/``upper``, ``diag_bearing_filtered``,
            ``diag_effectiveness_estimate``, ``diag_bias_estimate``, ...), plus the static
            ``parents``, ``obstacles``, ``comm_range``, ``collision_radius``.
        overrides: dotted scenario overrides, e.g. ``{"sim.duration": 5.0}``.
        controller_overrides: fields of the inner controller's config.
        progress: show a tqdm progress bar (stderr).

    Returns:
        ``{"policy", "scenario", "episodes", "seed", "action_mode", "controller",
        ...metrics..., "per_episode": [...]}`` (+ ``"record"``).
    """
    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1; got {episodes!r}")
    top = 2**63 - 1 - (int(episodes) - 1)  # episode seeds are 64-bit integers
    if not isinstance(seed, (int, np.integer)) or not 0 <= seed <= top:
        raise ValueError(
            f"seed must be an integer in [0, {top}] (seeds seed .. seed + "
            f"episodes - 1 are 64-bit integers); got {seed!r}"
        )
    spec = make_policy(policy, controller_overrides)
    base = resolve(scenario)
    cfg = policy_config(spec, base, overrides)
    seeds = [int(seed) + k for k in range(int(episodes))]
    rows, rec = run_episodes(
        spec, cfg, seeds, batch_size=batch_size, record=record, progress=progress
    )
    result: dict[str, Any] = {
        "policy": spec.label,
        "scenario": scenario if isinstance(scenario, str) else cfg.name,
        "episodes": int(episodes),
        "seed": int(seed),
        "action_mode": spec.action_mode,
        "controller": spec.controller_name,
        "controller_overrides": dict(spec.controller_overrides),
        "policy_scenario_overrides": dict(spec.scenario_overrides),
        "ignored_model_overrides": dict(spec.ignored_overrides),
        "success_slot_error": cfg.success.slot_error,
        "training_config_differences": warn_differences(spec.training_config, cfg, spec.label),
    }
    result.update(summarize(rows))
    result["per_episode"] = rows
    if rec is not None:
        rec["policy"] = spec.label
        result["record"] = rec
    return result


def evaluate_many(
    policies: Sequence[Any],
    scenario: Any,
    episodes: int,
    seed: int,
    batch_size: int | None = None,
    record: bool = False,
    overrides: Mapping[str, Any] | None = None,
    controller_overrides: Mapping[str, Any] | None = None,
    progress: bool = False,
    command: str | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Evaluate several policies on the same seeds: (results document, raw results with
    records)."""
    raw = [
        evaluate(
            p,
            scenario,
            episodes,
            seed,
            batch_size=batch_size,
            record=record,
            overrides=overrides,
            controller_overrides=controller_overrides,
            progress=progress,
        )
        for p in policies
    ]
    cfg = resolve(scenario)
    if overrides:
        cfg = cfg.replace(**dict(overrides))
    return results_document(raw, cfg, command), raw


def __getattr__(name: str) -> tuple[str, ...]:
    """``POLICY_NAMES`` and ``REFERENCE_POLICIES`` of :mod:`training.evaluation.policies`, read when
    asked (every registered controller, plug-ins included)."""
    if name == "POLICY_NAMES":
        return policy_names()
    if name == "REFERENCE_POLICIES":
        return reference_policies()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "CI_METHOD",
    "INTERFACE_PREFIXES",
    "MEAN_METRICS",
    "PER_EPISODE_KEYS",
    "RATE_METRICS",
    "SIDECAR_KEYS",
    "Z_CHANNELS",
    "PolicySpec",
    "bootstrap_interval",
    "evaluate",
    "evaluate_many",
    "git_commit",
    "jsonable",
    "load_record",
    "make_policy",
    "policy_config",
    "policy_names",
    "read_model_metadata",
    "reference_policies",
    "results_document",
    "run_episodes",
    "save_record",
    "sidecar_path",
    "split_model_overrides",
    "summarize",
    "wilson_interval",
    "write_json",
]
# POLICY_NAMES and REFERENCE_POLICIES: module __getattr__ above (read when asked)
