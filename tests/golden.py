"""Recorded episodes: a fixed set of short episodes per preset, stored step by step, that
every later version of the code must reproduce to a stated tolerance on any machine.

What is promised where (docs/reproducibility.md):

- on any machine, with any supported versions of numpy/numba/Python: every recorded
  float to ``RTOL`` relative plus ``ATOL`` absolute (``|got - want| <= ATOL + RTOL*|want|``),
  every flag and count exactly (``tests/env/test_golden.py``);
- on one machine, within one run: bit for bit (``tests/env/test_determinism.py``, and
  ``python tests/golden.py --against REV``, which compares the working tree with a commit
  on this machine, bit for bit, for refactors).

Each case runs a small batch (2 environments) from fixed seeds with fixed actions (zero,
or uniform random from a fixed numpy generator, whose stream is the same on every
platform) and records at every env step the rewards, costs, termination flags,
distance/bearing errors, clearances, funnel flags, connectivity and collisions, a summary
of every observation (its sum and a position-weighted sum, so a changed or permuted
feature shows), and at the end the episode statistics.

After a deliberate change of results, record anew (and say why in the commit)::

    python tests/golden.py --write
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).with_name("data")
TRAJECTORIES = DATA / "golden_trajectories.npz"
META = DATA / "golden_meta.json"
STEPS = 40
# Stated tolerance for results that travel between machines: the largest difference
# measured between CPU code paths (numpy's AVX-512 vs AVX2 kernels, numba's host vs a
# generic x86-64 target) and between the numpy and compiled engines on these episodes was
# below 1e-12 relative; the bound leaves three orders of magnitude for libm and compiler
# versions (docs/reproducibility.md has the measurement).
RTOL = 1e-9
ATOL = 1e-9
# Whole episodes (every preset's own duration, 4 seeds, the PPC with zero residual,
# termination off): the episode statistics to LONG_RTOL. Measured: below 1e-13 relative
# between CPU code paths. Two presets are left out because their closed loop is chaotic
# over a whole episode, so no tolerance holds between CPUs: in `large` one seed's loop
# diverges (torque to 1e9) and its statistics differ by a factor ~400 between numpy's
# AVX-512 and AVX2 kernels; in `chain-4` they differ by 4 %. Their first STEPS steps are
# recorded above like every preset's.
LONG_RTOL = 1e-6
CHAOTIC = ("large", "chain-4")
LONG_STATS = (
    "substeps",
    "torque_sq_sum",
    "torque_variation",
    "steady_distance_sq",
    "steady_bearing_sq",
    "min_clearance",
    "peak_torque",
    "ever_collided",
    "ever_obstacle_hit",
    "ever_disconnected",
)
FIELDS = (
    "reward",
    "cost",
    "terminated",
    "truncated",
    "distance_error",
    "bearing_error",
    "obstacle_clearance",
    "funnel_violation",
    "connected",
    "collision",
)
STATS = (
    "substeps",
    "torque_sq_sum",
    "torque_variation",
    "steady_distance_sq",
    "steady_bearing_sq",
    "min_clearance",
    "peak_torque",
    "ever_disconnected",
    "ever_collided",
    "ever_obstacle_hit",
)

Case = tuple[str, str, dict[str, Any], Any, str, bool]


def versions() -> dict[str, str]:
    """The versions and CPU code paths a recording was made with (for the record only)."""
    import numba

    try:  # what numpy's runtime dispatch found on this CPU (as np.show_runtime() prints)
        from numpy._core._multiarray_umath import __cpu_features__ as cpu
    except ImportError:  # numpy < 2
        cpu = {}
    found = sorted(k for k, v in cpu.items() if v and k.startswith(("AVX512", "X86_V")))
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "machine": platform.machine(),
        "numpy_simd_found": " ".join(found),
        "NPY_DISABLE_CPU_FEATURES": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "NUMBA_CPU_NAME": os.environ.get("NUMBA_CPU_NAME", ""),
    }


def cases() -> list[Case]:
    """(label, preset, overrides, controller, actions, fast) of every case."""
    from formation_env.presets import list_presets

    out: list[Case] = []
    for preset in list_presets():
        out.append((f"{preset}/residual-ppc", preset, {}, "ppc", "zero", True))
        out.append(
            (f"{preset}/reference-ppc", preset, {"action.mode": "reference"}, "ppc", "random", True)
        )
    for preset in ("default", "faults-heavy"):
        out.append((f"{preset}/torque", preset, {"action.mode": "torque"}, None, "random", True))
        out.append((f"{preset}/residual-ppc-random", preset, {}, "ppc", "random", True))
    for ctrl in ("classical", "ppc-safe", "potential-field"):
        out.append(
            (
                f"faults-heavy/reference-{ctrl}",
                "faults-heavy",
                {"action.mode": "reference"},
                ctrl,
                "random",
                True,
            )
        )
    out.append(
        (
            "faults-heavy/features-relative",
            "faults-heavy",
            {
                "action.mode": "reference",
                "observation.neighbors": True,
                "observation.controller_state": True,
                "reward.relative": True,
                "reward.w_cost": 1.0,
            },
            "ppc",
            "random",
            True,
        )
    )
    out.append(
        (
            "faults-heavy/residual-linear",
            "faults-heavy",
            {"action.residual_hold": "linear"},
            "ppc",
            "random",
            True,
        )
    )
    # 1 s episodes: each environment truncates and resets twice inside the record
    out.append(
        (
            "faults-heavy/reference-ppc-resets",
            "faults-heavy",
            {"action.mode": "reference", "sim.duration": 1.0, "initial.distance_offset": 1.4},
            "ppc",
            "random",
            True,
        )
    )
    out.append(("default/residual-ppc-numpy", "default", {}, "ppc", "random", False))
    out.append(
        (
            "obstacles/reference-ppc-numpy",
            "obstacles",
            {"action.mode": "reference"},
            "ppc",
            "random",
            False,
        )
    )
    return out


def _observation_summary(obs: np.ndarray) -> np.ndarray:
    """(B, F, 2): per robot the sum of its features and their position-weighted sum."""
    obs = np.asarray(obs, dtype=np.float64)
    weights = np.arange(1, obs.shape[-1] + 1, dtype=np.float64)
    return np.stack([obs.sum(axis=-1), obs @ weights], axis=-1)


def record(
    preset: str, overrides: dict[str, Any], controller: Any, actions: str, fast: bool
) -> dict[str, np.ndarray]:
    """Every recorded array of one case, by name (module docstring). Per-step arrays are
    stacked over steps: (STEPS, B, F) or (STEPS, B); observations (STEPS, B, F, 2)."""
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    cfg = get_preset(preset, **{"sim.duration": 4.0, **overrides})
    b, f = 2, cfg.num_followers
    sim = FormationSim(cfg, b, controller, fast=fast)
    out_obs = [_observation_summary(sim.reset([11, 12]))]
    steps: dict[str, list[np.ndarray]] = {name: [] for name in FIELDS}
    resets: list[np.ndarray] = []
    rng = np.random.default_rng(2024)
    for _ in range(STEPS):
        a = np.zeros((b, f, 2)) if actions == "zero" else rng.uniform(-1.0, 1.0, (b, f, 2))
        out = sim.step(a)
        out_obs.append(_observation_summary(out.observation))
        for name in FIELDS:
            steps[name].append(np.array(getattr(out, name)))
        done = out.terminated | out.truncated
        reset_obs = np.zeros((b, f, 2))
        if done.any():
            new = sim.reset(np.flatnonzero(done) + 100, mask=done)
            reset_obs[done] = _observation_summary(new)[done]
        resets.append(reset_obs)
    assert sim.state is not None
    result = {"observation": np.stack(out_obs), "reset_observation": np.stack(resets)}
    result.update({name: np.stack(v) for name, v in steps.items()})
    for name in STATS:
        result[f"stats.{name}"] = np.array(getattr(sim.state.stats, name))
    return result


def long_presets() -> list[str]:
    """The presets whose whole episodes are recorded (every preset but CHAOTIC)."""
    from formation_env.presets import list_presets

    return [p for p in list_presets() if p not in CHAOTIC]


def record_long(preset: str) -> dict[str, np.ndarray]:
    """The episode statistics of one preset's whole episodes (4 seeds, PPC, zero residual,
    termination on collision off), by name."""
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    cfg = get_preset(preset, **{"termination.on_collision": False})
    sim = FormationSim(cfg, 4, "ppc")
    sim.reset([1, 2, 3, 4])
    zero = np.zeros((4, cfg.num_followers, 2))
    steps = 0
    while True:
        out = sim.step(zero)
        steps += 1
        if (out.terminated | out.truncated).any():
            break
    assert sim.state is not None
    result = {"steps": np.array(steps), "truncated": np.array(out.truncated)}
    for name in LONG_STATS:
        result[f"stats.{name}"] = np.array(getattr(sim.state.stats, name))
    return result


def compute_long() -> dict[str, dict[str, np.ndarray]]:
    """Every whole-episode record, by label ``long/PRESET``."""
    return {f"long/{p}": record_long(p) for p in long_presets()}


def compute(
    labels: list[str] | None = None, fast: bool | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Every case's record (or only the named cases'), by label; ``fast`` True or False runs
    every case on the compiled or the numpy engine instead of the case's own."""
    return {
        label: record(preset, overrides, controller, actions, own_fast if fast is None else fast)
        for label, preset, overrides, controller, actions, own_fast in cases()
        if labels is None or label in labels
    }


def load() -> dict[str, dict[str, np.ndarray]]:
    """The recorded cases, by label, from ``TRAJECTORIES``."""
    out: dict[str, dict[str, np.ndarray]] = {}
    with np.load(TRAJECTORIES) as data:
        for key in data.files:
            label, name = key.split("|", 1)
            out.setdefault(label, {})[name] = data[key]
    return out


def differences(
    got: dict[str, np.ndarray], want: dict[str, np.ndarray], rtol: float = RTOL, atol: float = ATOL
) -> list[str]:
    """What of ``got`` is outside the tolerance of ``want`` (an empty list when all holds):
    floats to ``atol + rtol*|want|`` (NaN only where NaN was recorded), everything else
    (flags, counts) exactly, and every name and shape the same."""
    problems = [f"{name}: not computed" for name in sorted(set(want) - set(got))]
    problems += [f"{name}: not recorded" for name in sorted(set(got) - set(want))]
    for name in sorted(set(got) & set(want)):
        g, w = got[name], want[name]
        if g.shape != w.shape:
            problems.append(f"{name}: shape {g.shape}, recorded {w.shape}")
        elif w.dtype.kind == "f":
            bad = ~np.isclose(g, w, rtol=rtol, atol=atol, equal_nan=True)
            if bad.any():
                first = np.argwhere(bad)[0]
                err = np.abs(g - w)[bad]
                problems.append(
                    f"{name}: {int(bad.sum())} of {w.size} values off (largest "
                    f"difference {np.nanmax(err):.3g}; first at index "
                    f"{tuple(int(i) for i in first)}: {g[tuple(first)]!r} vs "
                    f"recorded {w[tuple(first)]!r})"
                )
        elif g.dtype != w.dtype or not np.array_equal(g, w):
            problems.append(f"{name}: differs from the record (exact: {w.dtype})")
    return problems


def largest_relative_difference(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> float:
    """max |got - want| / (1 + |want|) over every float of one case (NaN pairs skipped)."""
    worst = 0.0
    for name, w in want.items():
        if w.dtype.kind == "f" and name in got and got[name].shape == w.shape:
            both = np.isfinite(got[name]) & np.isfinite(w)
            d = np.abs(got[name][both] - w[both]) / (1.0 + np.abs(w[both]))
            if d.size:
                worst = max(worst, float(d.max()))
    return worst


def digests() -> dict[str, str]:
    """sha256 (16 hex digits) of every case's raw bytes: bit-for-bit identity on one
    machine (``--against``)."""
    out = {}
    for label, arrays in {**compute(), **compute_long()}.items():
        h = hashlib.sha256()
        for name in sorted(arrays):
            a = np.ascontiguousarray(arrays[name])
            h.update(name.encode() + str(a.dtype).encode() + a.tobytes())
        out[label] = h.hexdigest()[:16]
    return out


def write() -> None:
    """Record every case (``--write``)."""
    DATA.mkdir(exist_ok=True)
    flat = {
        f"{label}|{name}": a
        for label, arrays in {**compute(), **compute_long()}.items()
        for name, a in arrays.items()
    }
    np.savez_compressed(TRAJECTORIES, **flat)  # type: ignore[arg-type]
    META.write_text(
        json.dumps(
            {
                "recorded_with": versions(),
                "steps": STEPS,
                "rtol": RTOL,
                "atol": ATOL,
                "long_rtol": LONG_RTOL,
                "cases": [c[0] for c in cases()],
                "long_cases": [f"long/{p}" for p in long_presets()],
            },
            indent=1,
        )
        + "\n"
    )


def against(rev: str) -> int:
    """Compare this tree's episodes bit for bit with commit ``rev``'s, on this machine
    (each tree in its own interpreter; the commit through a temporary git worktree)."""
    root = Path(__file__).resolve().parent.parent
    # each interpreter must import its own tree's packages (not an installed copy)
    snippet = (
        "import json, sys, pathlib; sys.path.insert(0, 'tests'); import golden; "
        "import formation_env, baselines; "
        "assert all(pathlib.Path(m.__file__).resolve().is_relative_to(pathlib.Path.cwd()"
        ".resolve()) for m in (formation_env, baselines)), 'imported another tree'; "
        "print(json.dumps(golden.digests()))"
    )
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev],
            check=True,
            capture_output=True,
        )
        try:
            # the commit's tests/golden.py may predate digests(): use this tree's module
            (tree / "tests" / "golden.py").write_text(Path(__file__).read_text())
            results = []
            for where in (tree, root):
                env = {**os.environ, "PYTHONPATH": str(where)}
                run = subprocess.run(
                    [sys.executable, "-c", snippet],
                    cwd=where,
                    env=env,
                    check=True,
                    capture_output=True,
                    text=True,
                )
                results.append(json.loads(run.stdout.strip().splitlines()[-1]))
        finally:
            subprocess.run(
                ["git", "-C", str(root), "worktree", "remove", "--force", str(tree)],
                check=False,
                capture_output=True,
            )
    old, new = results
    changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    for label in changed:
        print(f"differs from {rev}: {label}")
    print(f"{len(new) - len(changed)} of {len(new)} cases bit for bit the same as {rev}")
    return 1 if changed else 0


def main(argv: list[str]) -> int:
    if argv == ["--write"]:
        write()
        print(f"wrote {TRAJECTORIES} and {META}")
        return 0
    if len(argv) == 2 and argv[0] == "--against":
        return against(argv[1])
    if argv and argv[0] == "--check" and set(argv[1:]) <= {"--numpy", "--compiled"}:
        want = load()
        worst = 0.0
        fast = None if len(argv) == 1 else argv[1] == "--compiled"
        for label, got in compute(fast=fast).items():
            problems = differences(got, want.get(label, {}))
            worst = max(worst, largest_relative_difference(got, want.get(label, {})))
            for p in problems:
                print(f"{label}: {p}")
        for label, got in compute_long().items():
            for p in differences(got, want.get(label, {}), rtol=LONG_RTOL):
                print(f"{label}: {p}")
            worst = max(worst, largest_relative_difference(got, want.get(label, {})))
        print(f"largest relative difference to the record: {worst:.3g}")
        return 0
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main(sys.argv[1:]))
