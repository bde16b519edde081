"""``formation calibrate``: the non-learned rungs of the baseline ladder, tuned on training
seeds by a search with a stated budget.

    formation calibrate --task NAME [--kind offset|pi-loop] [--budget N] [--episodes M]
                        [--controller ppc] [--set action.KEY=VALUE ...]
                        [--objective auto|score] [--max-torque-ratio R] --out FILE.json

Two kinds, both in the reference interface (``action.mode = "reference"``, the inner
controller tracking a shaped reference), both written as policy files that ``formation
eval --policy FILE`` and the suite run:

- ``offset`` (default): the constant offset of :mod:`training.evaluation.offset_policy`, four
  numbers
  (distance, spread, outward, stagger) found by a *joint* search (:mod:`training.studies.search`):
  the full coarse grid :data:`OFFSET_PARAMETERS` (360 candidates), then a compass
  refinement around its best. ``--search coordinate`` runs the older one-parameter-at-a-
  time search instead (:func:`training.evaluation.offset_policy.calibrate`).
- ``pi-loop``: the integral outer loop of :mod:`training.evaluation.pi_policy` (increment command),
  three gains (distance, bearing, distance rate) found by the same search over the log
  grid :data:`PI_PARAMETERS` (80 candidates, 0 included so a channel can stay off), then a
  multiplicative refinement.

The budget ``N`` is the number of distinct candidates evaluated, each on the same ``M``
training episodes (seeds ``formation_env.tasks.TRAIN_SEED`` .. + M - 1; no task evaluates
on them); it must cover the coarse grid, the rest goes to the refinement. Defaults:
:data:`DEFAULT_BUDGET`, M = 16. Every candidate is scored by :func:`objective`
(:mod:`training.studies.calibration_objective`); the policy file's ``calibration`` record holds
the budget, the grid, the wall time and every evaluated candidate with its score and
metrics.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.tasks import TRAIN_SEED, get_task
from training.evaluation import offset_policy, pi_policy
from training.studies.calibration_objective import (
    OBJECTIVE,
    OBJECTIVES,
    TORQUE_NOTE,
    objective,
    slot_error,
    success_rate,
)
from training.studies.search import Parameter, Score, grid_size, grid_then_compass

KINDS = ("offset", "pi-loop")
SEARCHES = ("joint", "coordinate")
OFFSET_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("distance", (-0.25, -0.06, -0.03, 0.0, 0.03, 0.25), step=0.015),
    Parameter("spread", (-1.0, -0.5, 0.0, 0.5, 1.0), step=0.25),
    Parameter("outward", (-0.2, 0.0, 0.2, 0.6), step=0.1),
    Parameter("stagger", (-0.5, 0.0, 0.5), step=0.25),
)
"""The constant offset's joint search (action units in [-1, 1]; the first step of the
refinement is ``step``, halved four times at most)."""
PI_PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "k_distance", (0.0, 10.0, 30.0, 100.0, 300.0), step=3.0, lower=0.0, upper=1e4, log=True
    ),
    Parameter("k_bearing", (0.0, 0.3, 1.0, 3.0), step=3.0, lower=0.0, upper=1e3, log=True),
    Parameter("k_rate", (0.0, 3.0, 10.0, 30.0), step=3.0, lower=0.0, upper=1e4, log=True),
)
"""The pi-loop's gains (action units per m, per rad, per m/s): a log grid with 0, refined
by factors 3, sqrt(3), ... (a gain at 0 stays 0)."""
DEFAULT_BUDGET = {
    "offset": grid_size(OFFSET_PARAMETERS) + 60,
    "pi-loop": grid_size(PI_PARAMETERS) + 40,
}
METRICS = (
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
    "connectivity_rate",
    "collision_episodes",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "funnel_violation_rate",
    "success_rate",
    "slot_error_rms",
)
"""The metrics recorded per evaluated candidate (those the result has)."""


# --------------------------------------------------------------------- evaluation
class Candidates:
    """Evaluates candidates of one kind on the training episodes of a scenario.

    Args:
        cfg: the scenario (EnvConfig, reference mode, the interface overrides applied).
        controller: the inner controller's name.
        build: candidate (name -> value) -> actions function obs (B, F, n) -> (B, F, 2).
        episodes: M training episodes per candidate, seeds ``seed`` .. ``seed + M - 1``.
        torque_limit, objective: see :func:`objective` (its ``kind``).
    """

    def __init__(
        self,
        cfg: Any,
        controller: str,
        build: Callable[[dict[str, float]], Callable[[np.ndarray], np.ndarray]],
        episodes: int,
        seed: int,
        torque_limit: float | None = None,
        objective: str = "auto",
    ) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(
                f"--objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}"
            )
        self.cfg, self.controller, self.build = cfg, controller, build
        self.episodes, self.seed, self.torque_limit = episodes, seed, torque_limit
        self.objective = objective
        self.metrics: list[dict[str, Any]] = []

    def __call__(self, cand: dict[str, float]) -> Score:
        from training.evaluation.evaluate import PolicySpec, evaluate

        label = ", ".join(f"{k} {v:+.4g}" for k, v in cand.items())
        spec = PolicySpec(
            label=f"candidate({label})",
            action_mode="reference",
            controller=self.controller,
            act=self.build(cand),
        )
        r = evaluate(spec, self.cfg, self.episodes, self.seed)
        r["success_rate"] = success_rate(r)
        self.metrics.append({k: r[k] for k in METRICS if r.get(k) is not None})
        return objective(r, self.torque_limit, self.objective)


def _torque_limit(
    cfg: Any, controller: str, episodes: int, seed: int, ratio: float | None
) -> tuple[float | None, dict[str, Any]]:
    """``ratio`` x the inner controller's torque variation alone (zero offset) on the
    training episodes, and a record of it."""
    if ratio is None:
        return None, {}
    from training.evaluation.evaluate import PolicySpec, evaluate

    r = evaluate(
        PolicySpec(label=controller, action_mode="reference", controller=controller),
        cfg,
        episodes,
        seed,
    )
    limit = float(ratio) * float(r["torque_variation"])
    return limit, {
        "max_torque_ratio": float(ratio),
        "torque_limit": limit,
        "reference_torque_variation": float(r["torque_variation"]),
    }


def _record(result: Any, metrics: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {**p["candidate"], "phase": p["phase"], "score": p["score"], **m}
        for p, m in zip(result.points, metrics, strict=True)
    ]


def _check(episodes: int, budget: int | None, kind: str) -> int:
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"--episodes must be an integer >= 1; got {episodes!r}")
    return DEFAULT_BUDGET[kind] if budget is None else budget


def calibrate_offset(
    task_name: str,
    controller: str = "ppc",
    episodes: int = 16,
    seed: int = TRAIN_SEED,
    budget: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    params: Sequence[Parameter] = OFFSET_PARAMETERS,
    max_torque_ratio: float | None = None,
    objective: str = "auto",
) -> dict[str, Any]:
    """The constant-offset policy file (:mod:`training.evaluation.offset_policy`) of ``task_name``
    by
    the joint search over ``params`` (names among distance, spread, outward, stagger; the
    others 0) with at most ``budget`` candidates (default :data:`DEFAULT_BUDGET`) of
    ``episodes`` training episodes each. ``overrides``: dotted scenario overrides used in
    the calibration; the ``action.*`` ones are recorded in the file (imposed at
    evaluation)."""
    budget = _check(episodes, budget, "offset")
    task = get_task(task_name)
    overrides = dict(overrides or {})
    cfg = task.config(**{"action.mode": "reference", **overrides})

    def build(c: dict[str, float]) -> Callable[[np.ndarray], np.ndarray]:
        return offset_policy.offset_actions(
            c.get("distance", 0.0),
            c.get("outward", 0.0),
            c.get("spread", 0.0),
            c.get("stagger", 0.0),
        )

    best, record = _joint_search(
        cfg,
        controller,
        build,
        episodes,
        seed,
        max_torque_ratio,
        objective,
        params,
        budget,
        overrides,
        offset_policy.PARAMETERS,
    )
    return {
        "kind": offset_policy.KIND,
        "action_mode": "reference",
        "controller": controller,
        **best,
        "scenario_overrides": _interface(overrides),
        "task": task_name,
        "calibration": record,
    }


def calibrate_pi(
    task_name: str,
    controller: str = "ppc",
    episodes: int = 16,
    seed: int = TRAIN_SEED,
    budget: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    params: Sequence[Parameter] = PI_PARAMETERS,
    max_torque_ratio: float | None = None,
    objective: str = "auto",
) -> dict[str, Any]:
    """The pi-loop policy file (:mod:`training.evaluation.pi_policy`) of ``task_name``: the gains by
    the search over ``params`` (names among k_distance, k_bearing, k_rate; the others 0),
    at most ``budget`` candidates (default :data:`DEFAULT_BUDGET`) of ``episodes``
    training episodes each, in the increment interface (``action.reference_command`` is
    set to "increment"; the other ``action.*`` overrides are recorded in the file too).
    The axle offset is the scenario's nominal one (what the inner controller knows)."""
    from formation_env.core import controller_context

    budget = _check(episodes, budget, "pi-loop")
    task = get_task(task_name)
    overrides = {**dict(overrides or {}), **pi_policy.INCREMENT}
    cfg = task.config(**{"action.mode": "reference", **overrides})
    axle = float(controller_context(cfg).axle_offset)

    def build(c: dict[str, float]) -> Callable[[np.ndarray], np.ndarray]:
        return pi_policy.pi_actions(
            c.get("k_distance", 0.0), c.get("k_bearing", 0.0), c.get("k_rate", 0.0), axle
        )

    gains, record = _joint_search(
        cfg,
        controller,
        build,
        episodes,
        seed,
        max_torque_ratio,
        objective,
        params,
        budget,
        overrides,
        pi_policy.GAINS,
    )
    return {
        "kind": pi_policy.KIND,
        "action_mode": "reference",
        "controller": controller,
        **gains,
        "axle_offset": axle,
        "scenario_overrides": _interface(overrides),
        "task": task_name,
        "calibration": record,
    }


def _interface(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The ``action.*`` overrides: the interface a policy file records and imposes."""
    return {k: v for k, v in overrides.items() if k.startswith("action.")}


def _joint_search(
    cfg: Any,
    controller: str,
    build: Callable[[dict[str, float]], Any],
    episodes: int,
    seed: int,
    max_torque_ratio: float | None,
    objective: str,
    params: Sequence[Parameter],
    budget: int,
    overrides: Mapping[str, Any],
    names: Sequence[str],
) -> tuple[dict[str, float], dict[str, Any]]:
    """The joint search both calibrations share: (the best values of ``names``, 0 for a
    parameter not searched; the calibration record with budget, wall time and every
    candidate)."""
    t0 = time.perf_counter()
    limit, torque_record = _torque_limit(cfg, controller, episodes, seed, max_torque_ratio)
    run = Candidates(cfg, controller, build, episodes, seed, limit, objective)
    found = grid_then_compass(run, params, budget)
    best = {k: float(found.best.get(k, 0.0)) for k in names}
    return best, _calibration(
        "joint",
        params,
        budget,
        found,
        episodes,
        seed,
        overrides,
        t0,
        torque_record,
        run.metrics,
        objective,
    )


def _calibration(
    search: str,
    params: Sequence[Parameter],
    budget: int,
    found: Any,
    episodes: int,
    seed: int,
    overrides: Mapping[str, Any],
    t0: float,
    torque_record: Mapping[str, Any],
    metrics: Sequence[dict[str, Any]],
    objective: str,
) -> dict[str, Any]:
    return {
        "search": search,
        "budget": budget,
        "candidates": found.evaluated,
        "grid": {p.name: list(p.grid) for p in params},
        "grid_candidates": grid_size(params),
        "refinement": {
            p.name: {"first_step": p.step, "log": p.log, "bounds": [p.lower, p.upper]}
            for p in params
        },
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "episodes_simulated": found.evaluated * episodes,
        "objective": objective,
        "objective_rule": OBJECTIVE[objective] + (TORQUE_NOTE if torque_record else ""),
        "best_score": list(found.score),
        "overrides": dict(overrides),
        **torque_record,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "points": _record(found, metrics),
    }


def calibrate(
    task_name: str, kind: str = "offset", search: str = "joint", **kwargs: Any
) -> dict[str, Any]:
    """The policy file of ``kind`` (:data:`KINDS`) for ``task_name``; ``search`` (offset
    only, :data:`SEARCHES`); ``kwargs`` go to :func:`calibrate_offset`,
    :func:`calibrate_pi` or :func:`training.evaluation.offset_policy.calibrate` (coordinate)."""
    if kind not in KINDS:
        raise ValueError(f"--kind must be one of {', '.join(KINDS)}; got {kind!r}")
    if search not in SEARCHES:
        raise ValueError(f"--search must be one of {', '.join(SEARCHES)}; got {search!r}")
    if kind == "pi-loop":
        if search != "joint":
            raise ValueError(
                "--search coordinate is the constant offset's; the pi-loop "
                "has the joint search only"
            )
        return calibrate_pi(task_name, **kwargs)
    if search == "coordinate":
        extra = {
            k: kwargs.pop(k) for k in ("budget", "max_torque_ratio", "objective") if k in kwargs
        }
        if (
            extra.get("budget") is not None
            or extra.get("max_torque_ratio") is not None
            or extra.get("objective", "auto") != "auto"
        ):
            raise ValueError(
                "--budget, --objective and --max-torque-ratio belong to the "
                "joint search; --search coordinate has its fixed grids and the "
                "score"
            )
        return offset_policy.calibrate(task_name, **kwargs)
    return calibrate_offset(task_name, **kwargs)


# --------------------------------------------------------------------------- CLI
def _positive_int(text: str | None, option: str) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{option} must be an integer >= 1; got {text!r}") from None
    if value < 1:
        raise ValueError(f"{option} must be an integer >= 1; got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default=None, help="a task of `formation tasks` (required)")
    p.add_argument(
        "--kind", default="offset", help=f"the baseline: {' or '.join(KINDS)} (default offset)"
    )
    p.add_argument(
        "--search",
        default="joint",
        help="offset only: joint (default) or coordinate (the older search)",
    )
    p.add_argument(
        "--budget",
        default=None,
        metavar="N",
        help="candidates evaluated, at least the coarse grid's (default: "
        + ", ".join(f"{k} {v}" for k, v in DEFAULT_BUDGET.items())
        + ")",
    )
    p.add_argument(
        "--controller",
        default="ppc",
        help="inner controller: a registered name (`formation controllers`; default ppc)",
    )
    p.add_argument(
        "--episodes",
        default="16",
        metavar="M",
        help=f"training episodes per candidate (seeds {TRAIN_SEED}..; default 16)",
    )
    p.add_argument(
        "--objective",
        default="auto",
        help="score (collision episodes, connectivity, funnel violations, "
        "distance-error RMS) or auto (default: the success rate first and "
        "the slot error before the distance error, when the evaluation rows "
        "have them; else the score)",
    )
    p.add_argument(
        "--max-torque-ratio",
        default=None,
        metavar="R",
        help="penalise torque variation above R x the inner controller's on the "
        "same episodes (after safety, before accuracy; default off)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        default=[],
        help="dotted scenario override (repeatable; action.* ones are recorded "
        "in the policy file and imposed at evaluation)",
    )
    p.add_argument("--out", default=None, help="the policy file to write (.json, required)")
    return p


def _parse(args: argparse.Namespace) -> dict[str, Any]:
    """The calibration's arguments, every user error one ValueError line."""
    from training.common.errors import check_output_file, parse_set
    from training.evaluation.policies import check_controller_name

    if args.task is None:
        raise ValueError("--task NAME is required (`formation tasks` lists the tasks)")
    get_task(args.task)
    check_controller_name(args.controller, "--controller")
    if args.kind not in KINDS:
        raise ValueError(f"--kind must be one of {', '.join(KINDS)}; got {args.kind!r}")
    if args.search not in SEARCHES:
        raise ValueError(f"--search must be one of {', '.join(SEARCHES)}; got {args.search!r}")
    if args.objective not in OBJECTIVES:
        raise ValueError(
            f"--objective must be one of {', '.join(OBJECTIVES)}; got {args.objective!r}"
        )
    if args.out is None or not str(args.out).endswith(".json"):
        raise ValueError(f"--out FILE.json is required (the policy file); got {args.out!r}")
    check_output_file(args.out, "--out")
    episodes = _positive_int(args.episodes, "--episodes")
    budget = _positive_int(args.budget, "--budget")
    params = PI_PARAMETERS if args.kind == "pi-loop" else OFFSET_PARAMETERS
    if budget is not None and budget < grid_size(params):
        raise ValueError(
            f"--budget must be >= {grid_size(params)} for --kind {args.kind} "
            f"(its coarse grid); got {budget}"
        )
    ratio = None
    if args.max_torque_ratio is not None:
        try:
            ratio = float(args.max_torque_ratio)
        except ValueError:
            ratio = float("nan")
        if not (np.isfinite(ratio) and ratio > 0):
            raise ValueError(
                f"--max-torque-ratio must be a number > 0; got {args.max_torque_ratio!r}"
            )
    kwargs: dict[str, Any] = {
        "controller": args.controller,
        "episodes": episodes,
        "overrides": parse_set(args.set),
    }
    if args.search == "joint" or args.kind == "pi-loop":
        kwargs.update(budget=budget, max_torque_ratio=ratio, objective=args.objective)
    elif budget is not None or ratio is not None or args.objective != "auto":
        raise ValueError(
            "--budget, --objective and --max-torque-ratio belong to the joint "
            "search; --search coordinate has its fixed grids and the score"
        )
    return kwargs


def _summary(doc: Mapping[str, Any]) -> str:
    names = offset_policy.PARAMETERS if doc["kind"] == offset_policy.KIND else pi_policy.GAINS
    return ", ".join(f"{k} {float(doc[k]):+.4g}" for k in names)


def main(argv: list[str] | None = None) -> int:
    from training.common.errors import report
    from training.common.jsonio import write_json

    args = build_parser().parse_args(argv)
    prog = "formation calibrate"
    try:
        kwargs = _parse(args)
        doc = calibrate(args.task, args.kind, args.search, **kwargs)
    except (ValueError, OSError) as exc:
        return report(prog, exc)
    cal = doc["calibration"]
    path = write_json(doc, args.out)
    print(
        f"{prog}: {args.task} {doc['kind']} -> {_summary(doc)} ({len(cal['points'])} "
        f"candidates x {cal['episodes']} training episodes, {cal['wall_time_s']} s); {path}"
    )
    return 0


__all__ = [
    "DEFAULT_BUDGET",
    "KINDS",
    "METRICS",
    "OBJECTIVE",
    "OBJECTIVES",
    "OFFSET_PARAMETERS",
    "PI_PARAMETERS",
    "SEARCHES",
    "Candidates",
    "calibrate",
    "calibrate_offset",
    "calibrate_pi",
    "main",
    "objective",
    "slot_error",
    "success_rate",
]
