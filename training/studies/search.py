"""A budgeted joint search over a few real parameters: a full coarse grid, then a local
refinement (compass search) around its best point.

The objective maps a candidate (a dict name -> value) to a score tuple, smaller is
better (compared lexicographically); ties go to the simpler candidate, the one with the
smaller sum of |value| / step over the parameters. The budget is the number of distinct
candidates evaluated (each costs one objective call; repeated candidates are answered
from memory):

1. **Grid.** Every combination of the parameters' ``grid`` values (their product): the
   joint grid, so no parameter is fixed while another is searched.
2. **Refinement.** From the grid's best point, a compass search: per parameter in turn,
   one step up and one down (``step`` for a linear parameter; times and over ``factor``
   for a logarithmic one, which stays at 0 if it is 0); the first strictly better
   candidate is moved to. After a sweep over all parameters without improvement every
   step is halved (a factor f becomes sqrt(f)), at most ``halvings`` times. It stops
   when the budget is spent or the steps are at their finest.

:func:`grid_then_compass` returns the best candidate, its score and every evaluation in
order, each marked with its phase, so the search can be recorded and audited.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

Score = tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One searched parameter.

    Attributes:
        name: its name in a candidate.
        grid: its values in the coarse grid (phase 1).
        step: the refinement's first step: additive (linear) or, with ``log``, a factor
            > 1 (the value is multiplied and divided by it).
        lower, upper: the bounds no candidate leaves.
        log: refine multiplicatively (gains spanning decades); a value of 0 stays 0.
    """

    name: str
    grid: tuple[float, ...]
    step: float
    lower: float = -1.0
    upper: float = 1.0
    log: bool = False

    def __post_init__(self) -> None:
        if not self.grid:
            raise ValueError(f"parameter {self.name}: grid must not be empty")
        if any(not self.lower <= g <= self.upper for g in self.grid):
            raise ValueError(
                f"parameter {self.name}: grid values must lie in "
                f"[{self.lower}, {self.upper}]; got {self.grid}"
            )
        if not (self.step > 1.0 if self.log else self.step > 0.0):
            raise ValueError(
                f"parameter {self.name}: step must be "
                f"{'a factor > 1' if self.log else '> 0'}; got {self.step}"
            )


@dataclasses.dataclass
class SearchResult:
    """What a search found: ``best`` candidate, its ``score``, and ``points`` (every
    evaluation in order: ``{"phase": "grid" | "refine", "candidate": {...}, "score":
    [...]}``)."""

    best: dict[str, float]
    score: Score
    points: list[dict[str, Any]]

    @property
    def evaluated(self) -> int:
        return len(self.points)


def grid_size(params: Sequence[Parameter]) -> int:
    """Number of candidates of the coarse grid (the product of the grid sizes)."""
    return math.prod(len(p.grid) for p in params)


class _Budgeted:
    """The objective with memory and a budget of distinct candidates."""

    def __init__(
        self,
        objective: Callable[[dict[str, float]], Score],
        params: Sequence[Parameter],
        budget: int,
    ) -> None:
        self.objective, self.params, self.budget = objective, params, budget
        self.seen: dict[tuple[float, ...], Score] = {}
        self.points: list[dict[str, Any]] = []

    @property
    def left(self) -> int:
        return self.budget - len(self.seen)

    def key(self, cand: Mapping[str, float]) -> tuple[float, ...]:
        return tuple(round(float(cand[p.name]), 9) for p in self.params)

    def __call__(self, cand: dict[str, float], phase: str) -> Score | None:
        """The candidate's score; None when it is new and the budget is spent."""
        k = self.key(cand)
        if k in self.seen:
            return self.seen[k]
        if self.left <= 0:
            return None
        s = tuple(float(v) for v in self.objective(dict(cand)))
        self.seen[k] = s
        self.points.append({"phase": phase, "candidate": dict(cand), "score": list(s)})
        return s

    def rank(self, cand: Mapping[str, float], s: Score) -> tuple[Score, float]:
        """Sort key: the score, then simplicity (sum of |value| / step)."""
        simple = sum(abs(float(cand[p.name])) / (1.0 if p.log else p.step) for p in self.params)
        return s, simple


def grid_then_compass(
    objective: Callable[[dict[str, float]], Score],
    params: Sequence[Parameter],
    budget: int,
    halvings: int = 4,
) -> SearchResult:
    """Search ``params`` (module docstring) with at most ``budget`` objective calls.

    Raises ValueError when ``budget`` is smaller than the coarse grid (:func:`grid_size`).
    """
    n_grid = grid_size(params)
    if not isinstance(budget, int) or budget < n_grid:
        raise ValueError(
            f"budget must be an integer >= {n_grid} (the coarse grid's candidates); got {budget!r}"
        )
    run = _Budgeted(objective, params, budget)
    best: dict[str, float] | None = None
    best_rank: tuple[Score, float] | None = None
    for values in itertools.product(*(p.grid for p in params)):
        cand = {p.name: float(v) for p, v in zip(params, values, strict=True)}
        s = run(cand, "grid")
        assert s is not None  # the budget covers the grid
        r = run.rank(cand, s)
        if best_rank is None or r < best_rank:
            best, best_rank = cand, r
    assert best is not None and best_rank is not None
    steps = [p.step for p in params]
    for _ in range(halvings + 1):
        improved = True
        while improved and run.left > 0:
            improved = False
            for i, p in enumerate(params):
                for sign in (1.0, -1.0):
                    cand = dict(best)
                    x = best[p.name]
                    if p.log:
                        if x == 0.0:
                            continue
                        y = x * steps[i] ** sign
                    else:
                        y = x + sign * steps[i]
                    y = round(y, 9)
                    if not p.lower <= y <= p.upper or y == x:
                        continue
                    cand[p.name] = y
                    s = run(cand, "refine")
                    if s is None:
                        break
                    r = run.rank(cand, s)
                    if r[0] < best_rank[0]:  # strictly better score
                        best, best_rank, improved = cand, r, True
                        break
                if improved or run.left <= 0:
                    break
        if run.left <= 0:
            break
        steps = [math.sqrt(s) if p.log else s / 2 for p, s in zip(params, steps, strict=True)]
    return SearchResult(best=best, score=best_rank[0], points=run.points)


__all__ = ["Parameter", "Score", "SearchResult", "grid_size", "grid_then_compass"]
