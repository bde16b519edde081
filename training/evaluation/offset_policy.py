"""The trivial baseline of reference shaping: a constant offset, calibrated on training seeds.

A learned reference-shaping policy has to beat the paper's controller, and also the same
controller with the best *constant* reference offset. The constant may depend on the side
of a follower's slot, ``side = sign(psi_des)`` (+1 left of the leader, -1 right, 0 straight
behind), as a learned policy's may: in action units ([-1, 1], the reference mode's band,
see :mod:`formation_env.reference`)::

    a = [distance + spread * side + stagger * (1 - |side|), outward * side]

``distance`` shifts every follower's desired distance, ``spread`` moves the left and right
followers apart radially (one out, one in), ``stagger`` moves the followers whose slot is
straight behind their leader (psi_des = 0, e.g. the third robot of a chain) relative to
the wings, ``outward`` widens (or narrows) every slot. Everything comes from the
observation's desired bearing (feature 12), the same for every follower on the same side.

``formation calibrate --task NAME`` (:mod:`training.studies.calibration`) picks the numbers on
training seeds (never the task's held-out seeds) by a joint search over all four (a
coarse joint grid, then a local refinement; :mod:`training.studies.search`). :func:`calibrate`
here is the older coordinate search (``--search coordinate``; ``stagger`` stays 0):
``outward`` on a grid (the others 0), then ``spread``, then ``distance`` on a grid and on
a grid four times finer around its best, each point scored by the task's objective
(:func:`score`: fewer collision episodes, then more connected episodes, then fewer funnel
violations, then the smaller distance-error RMS). ``--set`` overrides of the action
interface (e.g. a faster rate limit a learned policy is trained with) are used in the
calibration and recorded. It writes a policy file (JSON) that ``formation eval --policy
FILE`` runs (``stagger`` may be left out: 0)::

    {"kind": "constant-offset", "action_mode": "reference", "controller": "ppc",
     "distance": -0.02, "spread": 0.0, "outward": 0.0, "stagger": 0.0,
     "scenario_overrides": {}, "task": "faults-heavy", "calibration": {...}}
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.observation import DESIRED_BEARING_FEATURE
from formation_env.tasks import TRAIN_SEED, get_task

KIND = "constant-offset"
DISTANCE_GRID = tuple(np.round(np.arange(-0.08, 0.0401, 0.01), 4))
SPREAD_GRID = (-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0)
OUTWARD_GRID = (-0.4, -0.2, -0.1, 0.0, 0.1, 0.2, 0.4, 0.6)
PARAMETERS = ("distance", "spread", "outward", "stagger")


def offset_actions(
    distance: float, outward: float, spread: float = 0.0, stagger: float = 0.0
) -> Callable[[np.ndarray], np.ndarray]:
    """obs (B, F, n) -> actions (B, F, 2) in [-1, 1]: the constant offset of the module
    docstring (all four numbers in action units)."""

    def act(obs: np.ndarray) -> np.ndarray:
        side = np.sign(obs[..., DESIRED_BEARING_FEATURE]).astype(np.float64)
        out = np.empty(obs.shape[:-1] + (2,))
        out[..., 0] = np.clip(distance + spread * side + stagger * (1.0 - np.abs(side)), -1.0, 1.0)
        out[..., 1] = np.clip(outward * side, -1.0, 1.0)
        return out

    return act


def start_pairs(data: Mapping[str, Any], config: Any) -> list[list[float]]:
    """The policy file's constant actions per follower of ``config`` (its slots' sides),
    as ``action.reference_start`` takes them: an increment-command policy that starts
    there and holds (zero action) runs this baseline's episodes."""
    side = np.sign(np.asarray(config.formation.bearing, dtype=np.float64))
    obs = np.zeros((1, side.size, DESIRED_BEARING_FEATURE + 1))
    obs[0, :, DESIRED_BEARING_FEATURE] = side
    return policy_actions(data)(obs)[0].tolist()


def is_policy_file(path: str | Path) -> bool:
    """True for a JSON policy file of this module (``kind`` = constant-offset)."""
    from training.evaluation.policies import policy_file_kind

    return policy_file_kind(path) == KIND


def read_policy_file(path: str | Path) -> dict[str, Any]:
    """A policy file's contents, checked (ValueError naming the file and field)."""
    return check_policy_data(json.loads(Path(path).read_text()), str(path))


def check_policy_data(data: Any, path: str) -> dict[str, Any]:
    """A policy file's contents (a mapping), checked (ValueError naming the file and field)."""
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a policy file must be a JSON object")
    data = dict(data)
    data.setdefault("spread", 0.0)
    data.setdefault("stagger", 0.0)
    data.setdefault("scenario_overrides", {})
    for key in PARAMETERS:
        val = data.get(key)
        if not isinstance(val, (int, float)) or not -1.0 <= float(val) <= 1.0:
            raise ValueError(f"{path}: {key} must be a number in [-1, 1]; got {val!r}")
    if data.get("action_mode") != "reference":
        raise ValueError(
            f"{path}: action_mode must be 'reference'; got {data.get('action_mode')!r}"
        )
    if not isinstance(data.get("controller"), str):
        raise ValueError(f"{path}: controller must be a controller name")
    if not isinstance(data["scenario_overrides"], dict) or any(
        not str(k).startswith("action.") for k in data["scenario_overrides"]
    ):
        raise ValueError(f"{path}: scenario_overrides must be a mapping of action.* fields")
    return data


def policy_actions(data: Mapping[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The actions of a read policy file."""
    return offset_actions(
        float(data["distance"]),
        float(data["outward"]),
        float(data.get("spread", 0.0)),
        float(data.get("stagger", 0.0)),
    )


def score(result: Mapping[str, Any]) -> tuple[float, ...]:
    """Lexicographic objective of a calibration point (smaller is better)."""
    err = result.get("distance_error_rms")
    viol = result.get("funnel_violation_rate")
    return (
        float(result["collision_episodes"]),
        -float(result["connectivity_rate"]),
        0.0 if viol is None else float(viol),
        float("inf") if err is None or not np.isfinite(err) else float(err),
    )


class _Search:
    """The calibration's evaluations, each recorded (shared by the three grids)."""

    def __init__(self, cfg: Any, controller: str, episodes: int, seed: int) -> None:
        self.cfg, self.controller, self.episodes, self.seed = cfg, controller, episodes, seed
        self.points: list[dict[str, Any]] = []

    def __call__(self, distance: float, spread: float, outward: float) -> tuple[float, ...]:
        from training.evaluation.evaluate import PolicySpec, evaluate

        spec = PolicySpec(
            label=f"offset({distance:+.3f}, {spread:+.3f}, {outward:+.3f})",
            action_mode="reference",
            controller=self.controller,
            act=offset_actions(distance, outward, spread),
        )
        r = evaluate(spec, self.cfg, self.episodes, self.seed)
        s = score(r)
        self.points.append(
            {
                "distance": float(distance),
                "spread": float(spread),
                "outward": float(outward),
                "score": list(s),
                **{
                    k: r[k]
                    for k in (
                        "distance_error_rms",
                        "bearing_error_rms",
                        "torque_variation",
                        "connectivity_rate",
                        "collision_episodes",
                        "robot_collision_episodes",
                        "obstacle_collision_episodes",
                        "funnel_violation_rate",
                    )
                },
            }
        )
        return s


def calibrate(
    task_name: str,
    controller: str = "ppc",
    episodes: int = 16,
    seed: int = TRAIN_SEED,
    distance_grid: Sequence[float] = DISTANCE_GRID,
    outward_grid: Sequence[float] = OUTWARD_GRID,
    spread_grid: Sequence[float] = SPREAD_GRID,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The calibrated policy file contents (module docstring) for ``task_name``;
    ``overrides`` are dotted scenario overrides used in the calibration; those of the
    action interface (``action.*``) are recorded in the file and imposed at evaluation."""
    task = get_task(task_name)
    overrides = dict(overrides or {})
    cfg = task.config(**{"action.mode": "reference", **overrides})
    run = _Search(cfg, controller, episodes, seed)
    t0 = time.perf_counter()
    best_out = min(outward_grid, key=lambda o: (run(0.0, 0.0, o), abs(o)))
    best_spread = min(spread_grid, key=lambda v: (run(0.0, v, best_out), abs(v)))
    scored = {float(d): run(float(d), best_spread, best_out) for d in distance_grid}
    best_dist = min(scored, key=lambda d: (scored[d], abs(d)))
    if len(distance_grid) > 1:  # a grid four times finer around the best distance
        quarter = float(min(np.diff(sorted(distance_grid)))) / 4
        for k in (-3, -2, -1, 1, 2, 3):
            d = round(best_dist + k * quarter, 6)
            if -1.0 <= d <= 1.0 and d not in scored:
                scored[d] = run(d, best_spread, best_out)
        best_dist = min(scored, key=lambda d: (scored[d], abs(d)))
    interface = {k: v for k, v in overrides.items() if k.startswith("action.")}
    return {
        "kind": KIND,
        "action_mode": "reference",
        "controller": controller,
        "distance": float(best_dist),
        "spread": float(best_spread),
        "outward": float(best_out),
        "stagger": 0.0,
        "scenario_overrides": interface,
        "task": task_name,
        "calibration": {
            "search": "coordinate",
            "candidates": len(run.points),
            "episodes": episodes,
            "seeds": [seed, seed + episodes - 1],
            "overrides": overrides,
            "wall_time_s": round(time.perf_counter() - t0, 1),
            "points": run.points,
        },
    }


def main(argv: list[str] | None = None) -> int:
    """``formation calibrate`` (:func:`training.studies.calibration.main`)."""
    from training.studies.calibration import main as calibrate_main

    return calibrate_main(argv)


if __name__ == "__main__":
    sys.exit(main())
