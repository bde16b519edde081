"""The validated form of a sweep file and the stable ids of its cells.

:func:`load_sweep_config` reads a sweep YAML file (format in :mod:`training.sweeps.sweep`) into a
frozen :class:`SweepConfig` of :class:`SweepCell` s, checking every key, policy,
scenario and override once; :func:`cell_id` hashes a cell's canonical spec (with the
model files and the code that produces the numbers) into the key of the results store.
Nothing here imports Ray.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from formation_env.validation import check

SCHEMA = 1
"""Version of the results.jsonl line format (part of every cell id)."""
_TOP_KEYS = ("name", "batch_size", "cpus_per_task", "grid", "cells")
_GRID_KEYS = ("policies", "scenarios", "overrides", "seed", "episodes", "episodes_per_cell")
_CELL_KEYS = ("policy", "scenario", "seed", "episodes", "overrides", "label")


# --------------------------------------------------------------------------- config
@dataclasses.dataclass(frozen=True)
class SweepCell:
    """One Ray task: ``evaluate(policy, scenario, episodes, seed, overrides=overrides)``.

    Attributes:
        policy: a policy name of :func:`training.evaluation.policies.policy_names` (any registered
            controller, plug-ins included, or ``zero``) or a model path
            (SB3 ``.zip`` or an RLlib checkpoint folder), as written in the sweep file.
        scenario: preset name or scenario file, as written.
        seed: first episode seed S >= 0; the cell runs seeds S .. S + episodes - 1.
        episodes: K >= 1.
        overrides: dotted scenario overrides (e.g. ``{"sim.duration": 10.0}``).
        label: name of the override set ("" for none); part of the group key.
    """

    policy: str
    scenario: str
    seed: int
    episodes: int
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    label: str = ""

    @property
    def group(self) -> tuple[str, str, str, str]:
        """Cells with the same group key are summarised together."""
        return (self.policy, self.scenario, self.label, _canonical(self.overrides))

    @property
    def seeds(self) -> range:
        return range(self.seed, self.seed + self.episodes)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A validated sweep (see the module docstring for the file format).

    Attributes:
        name: sweep name (default output folder ``sweeps/<name>``).
        cells: every cell, grid cells first (policy, scenario, overrides, seed order),
            then the explicit cells.
        batch_size: episodes stepped together inside a cell (None: all of the cell).
        cpus_per_task: Ray CPUs each cell's task reserves (> 0).
    """

    name: str
    cells: tuple[SweepCell, ...]
    batch_size: int | None = None
    cpus_per_task: float = 1.0


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_keys(data: Any, allowed: Sequence[str], where: str) -> None:
    check(isinstance(data, Mapping), where, "a mapping", data)
    unknown = sorted(set(data) - set(allowed))
    check(
        not unknown,
        where,
        f"a mapping with keys from {list(allowed)} (unknown: {unknown})",
        dict(data),
    )


def _check_policy(policy: Any, where: str) -> None:
    from training.evaluation.policies import policy_names

    names = policy_names()
    check(
        isinstance(policy, str) and (policy in names or Path(policy).exists()),
        where,
        f"one of {names} or an existing model path (.zip or RLlib checkpoint folder)",
        policy,
    )


def _check_overrides(scenario: str, overrides: Any, where: str) -> dict[str, Any]:
    """Dotted overrides that apply to the scenario (so a misspelled key fails here, once)."""
    from formation_env.presets import resolve

    check(
        isinstance(overrides, Mapping) and all(isinstance(k, str) for k in overrides),
        where,
        "a mapping of dotted config keys to values",
        overrides,
    )
    try:
        cfg = resolve(scenario)
    except (ValueError, OSError) as exc:
        raise ValueError(f"{where.rsplit('.', 1)[0]}.scenario: {exc}") from exc
    try:
        if overrides:
            cfg.replace(**dict(overrides))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where} (scenario {scenario!r}): {exc}") from exc
    return dict(overrides)


def _make_cell(
    policy: Any, scenario: Any, seed: Any, episodes: Any, overrides: Any, label: Any, where: str
) -> SweepCell:
    _check_policy(policy, f"{where}.policy")
    check(
        isinstance(scenario, str), f"{where}.scenario", "a preset name or scenario file", scenario
    )
    check(_is_int(seed) and seed >= 0, f"{where}.seed", "an integer >= 0", seed)
    check(_is_int(episodes) and episodes >= 1, f"{where}.episodes", "an integer >= 1", episodes)
    check(isinstance(label, str), f"{where}.label", "a string", label)
    ov = _check_overrides(scenario, overrides, f"{where}.overrides")
    return SweepCell(
        policy=policy, scenario=scenario, seed=seed, episodes=episodes, overrides=ov, label=label
    )


def _grid_cells(grid: Any) -> list[SweepCell]:
    _check_keys(grid, _GRID_KEYS, "sweep.grid")
    for key in ("policies", "scenarios", "episodes"):
        check(key in grid, f"sweep.grid.{key}", "given", None)
    policies, scenarios = grid["policies"], grid["scenarios"]
    for key, val in (("policies", policies), ("scenarios", scenarios)):
        check(isinstance(val, list) and len(val) > 0, f"sweep.grid.{key}", "a non-empty list", val)
    sets = grid.get("overrides") or {"": {}}
    check(
        isinstance(sets, Mapping) and all(isinstance(k, str) for k in sets),
        "sweep.grid.overrides",
        "a mapping of set names to dotted overrides",
        sets,
    )
    seed, episodes = grid.get("seed", 0), grid["episodes"]
    per_cell = grid.get("episodes_per_cell", episodes)
    check(
        _is_int(per_cell) and per_cell >= 1,
        "sweep.grid.episodes_per_cell",
        "an integer >= 1",
        per_cell,
    )
    check(_is_int(episodes) and episodes >= 1, "sweep.grid.episodes", "an integer >= 1", episodes)
    cells = []
    for pi, policy in enumerate(policies):
        for si, scenario in enumerate(scenarios):
            for name, ov in sets.items():
                for start in range(0, episodes, per_cell):
                    cells.append(
                        _make_cell(
                            policy,
                            scenario,
                            seed + start if _is_int(seed) else seed,
                            min(per_cell, episodes - start),
                            ov,
                            name,
                            f"sweep.grid[policies[{pi}], scenarios[{si}], overrides[{name!r}]]",
                        )
                    )
    return cells


def sweep_config_from_dict(data: Mapping[str, Any], default_name: str = "sweep") -> SweepConfig:
    """Validate a sweep mapping (the YAML file's content) into a :class:`SweepConfig`.

    Raises ``ValueError`` naming the field and its allowed values on any bad entry,
    unknown key, policy, scenario or override, duplicate cell, or a group whose seeds
    overlap or are not one contiguous range.
    """
    _check_keys(data, _TOP_KEYS, "sweep")
    name = data.get("name", default_name)
    check(isinstance(name, str) and name != "", "sweep.name", "a non-empty string", name)
    batch = data.get("batch_size")
    check(
        batch is None or (_is_int(batch) and batch >= 1),
        "sweep.batch_size",
        "null or an integer >= 1",
        batch,
    )
    cpus = data.get("cpus_per_task", 1)
    check(
        not isinstance(cpus, bool)
        and isinstance(cpus, (int, float))
        and cpus > 0
        and math.isfinite(cpus),
        "sweep.cpus_per_task",
        "a number > 0",
        cpus,
    )
    cells = _grid_cells(data["grid"]) if data.get("grid") is not None else []
    explicit = data.get("cells") or []
    check(isinstance(explicit, list), "sweep.cells", "a list of cells", explicit)
    for i, c in enumerate(explicit):
        where = f"sweep.cells[{i}]"
        _check_keys(c, _CELL_KEYS, where)
        for key in ("policy", "scenario", "episodes"):
            check(key in c, f"{where}.{key}", "given", None)
        cells.append(
            _make_cell(
                c["policy"],
                c["scenario"],
                c.get("seed", 0),
                c["episodes"],
                c.get("overrides") or {},
                c.get("label", ""),
                where,
            )
        )
    check(len(cells) > 0, "sweep", "a grid or a non-empty cells list", dict(data))
    _check_groups(cells)
    return SweepConfig(name=name, cells=tuple(cells), batch_size=batch, cpus_per_task=float(cpus))


def _check_groups(cells: Sequence[SweepCell]) -> None:
    for key, members in group_cells(cells).items():
        seeds = sorted(s for c in members for s in c.seeds)
        what = f"cells of policy {key[0]!r} on scenario {key[1]!r}" + (
            f" [{key[2]}]" if key[2] else ""
        )
        check(
            len(set(seeds)) == len(seeds),
            "sweep cells",
            f"free of repeated episodes ({what} run some seeds twice)",
            seeds,
        )
        check(
            seeds == list(range(seeds[0], seeds[0] + len(seeds))),
            "sweep cells",
            f"one contiguous seed range per group ({what}); give other ranges another label",
            seeds,
        )


def load_sweep_config(path: str | Path) -> SweepConfig:
    """Read and validate a sweep YAML file."""
    from formation_env import yamlio

    path = Path(path)
    data = yamlio.load_file(path)  # names the file; limits, no duplicate keys
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a sweep file must hold a mapping")
    return sweep_config_from_dict(data, default_name=path.stem)


def group_cells(cells: Iterable[SweepCell]) -> dict[tuple[str, str, str, str], list[SweepCell]]:
    """Cells by group key, groups in first-appearance order, cells in seed order."""
    out: dict[tuple[str, str, str, str], list[SweepCell]] = {}
    for c in cells:
        out.setdefault(c.group, []).append(c)
    return {k: sorted(v, key=lambda c: c.seed) for k, v in out.items()}


# --------------------------------------------------------------------------- cell ids
def _canonical(obj: Any) -> str:
    from training.common.jsonio import jsonable

    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"))


def sha256_path(path: Path) -> str:
    """Hash of a file, or of every file under a folder (relative names and contents)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for p in files:
        h.update(str(p.relative_to(path) if p != path else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


@functools.cache
def policy_fingerprint(policy: str) -> str | None:
    """Hash of a saved policy (model file or checkpoint folder, plus its sidecar); for a
    named reference policy None (``zero`` and this project's controllers:
    :func:`code_fingerprint` covers them), or the hash of the source of the package that
    registered it (another installed package's controller: a change of its code is a new
    cell)."""
    from training.evaluation.policies import policy_names, sidecar_path

    if policy in policy_names():
        return _plugin_fingerprint(policy)
    path = Path(policy)
    side = sidecar_path(path)
    return sha256_path(path) + (sha256_path(side) if side.is_file() else "")


def _plugin_fingerprint(name: str) -> str | None:
    """sha256 over the ``.py`` files of the top-level package of controller ``name``'s
    factory, or None for ``zero`` and for this project's own packages."""
    import importlib
    import inspect

    from formation_env import registry

    if name not in registry.controller_names():
        return None  # "zero"
    factory = registry.spec(name).load()
    top = str(getattr(factory, "__module__", "") or "").split(".")[0]
    if top in ("formation_env", "baselines", "training", ""):
        return None
    module = importlib.import_module(top)
    source = inspect.getsourcefile(module) if module.__spec__ is not None else None
    if source is None:
        return None
    root = Path(source)
    files = sorted(root.parent.rglob("*.py")) if root.name == "__init__.py" else [root]
    h = hashlib.sha256()
    for p in files:  # sources only: compiled caches change with every recompilation
        h.update(str(p.relative_to(root.parent)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


EVALUATION_MODULES = (
    "training.evaluation.evaluate",
    "training.evaluation.policies",
    "training.evaluation.episodes",
    "training.evaluation.statistics",
)
"""The modules of ``training`` that turn episodes into a cell's numbers."""


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> dict[str, Any]:
    """What makes the numbers: package version, sha256 over the simulator's, the
    controllers' and the evaluation's source files (:data:`EVALUATION_MODULES`), and
    whether the compiled (numba) physics path is on (it agrees with numpy to 1e-9, not bit
    for bit)."""
    import importlib

    import baselines
    import formation_env
    from formation_env.compiled import jit

    h = hashlib.sha256()
    roots = [Path(formation_env.__file__).parent, Path(baselines.__file__).parent]
    files = [p for r in roots for p in sorted(r.rglob("*.py"))]
    files += [Path(str(importlib.import_module(m).__file__)) for m in EVALUATION_MODULES]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return {
        "version": formation_env.__version__,
        "source_sha256": h.hexdigest()[:16],
        "numba": bool(jit.AVAILABLE),
    }


@functools.cache
def _config_dict(scenario: str, overrides_json: str) -> dict[str, Any]:
    from formation_env.config import to_dict
    from formation_env.presets import resolve

    cfg = resolve(scenario)
    overrides = json.loads(overrides_json)
    return to_dict(cfg.replace(**overrides) if overrides else cfg)


def cell_spec(cell: SweepCell) -> dict[str, Any]:
    """The canonical description a cell id hashes (the sweep's ``batch_size`` is not part
    of it: the results do not depend on it)."""
    return {
        "schema": SCHEMA,
        "policy": cell.policy,
        "policy_sha256": policy_fingerprint(cell.policy),
        "scenario": cell.scenario,
        "config": copy.deepcopy(_config_dict(cell.scenario, _canonical(cell.overrides))),
        "seed": cell.seed,
        "episodes": cell.episodes,
        "overrides": dict(cell.overrides),
        "label": cell.label,
        "code": code_fingerprint(),
    }


def cell_id(cell: SweepCell) -> str:
    """Stable id of a cell: the first 20 hex digits of sha256(canonical cell spec)."""
    return hashlib.sha256(_canonical(cell_spec(cell)).encode()).hexdigest()[:20]


__all__ = [
    "SCHEMA",
    "SweepCell",
    "SweepConfig",
    "cell_id",
    "cell_spec",
    "code_fingerprint",
    "group_cells",
    "load_sweep_config",
    "policy_fingerprint",
    "sha256_path",
    "sweep_config_from_dict",
]
