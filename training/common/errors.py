"""User errors of the ``formation`` command line: one line naming the field or the file,
exit code 2, found before any expensive work.

- :class:`UserError`: a mistake in the command line or in a file it names.
- :func:`report`: ``formation <cmd>: error: <message>`` on stderr, returns 2.
- :func:`parse_set`: ``--set KEY=VALUE`` (VALUE is YAML; ``1e-3`` is a float).
- :func:`check_output_file` / :func:`check_output_dir`: an output path that can be written,
  checked before the work that produces it.
- :func:`check_policies`: every ``--policy`` exists before the first one runs; and a
  warning when a saved model was trained on another scenario.
- :func:`check_episodes_start_clear`: no obstacle overlaps a follower at the start of an
  episode that is about to be evaluated.
- :func:`exit_on_sigterm`: SIGTERM raises SystemExit, so ``finally`` blocks (shutting a
  local Ray instance down) run when a driver is terminated.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from formation_env import yamlio


class UserError(ValueError):
    """A mistake in the command line or in a file it names (reported in one line)."""


def report(prog: str, exc: BaseException | str) -> int:
    """Print ``<prog>: error: <one line>`` to stderr; return the exit code 2."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    print(f"{prog}: error: {text}", file=sys.stderr)
    return 2


def warn(prog: str, message: str) -> None:
    print(f"{prog}: warning: {message}", file=sys.stderr, flush=True)


def parse_set(items: Sequence[str] | None) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> dotted overrides; VALUE is YAML (numbers including
    ``1e-3``, lists, booleans, null)."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--set expects KEY=VALUE (e.g. sim.duration=10); got {item!r}")
        out[key.strip()] = yamlio.loads(value, f"--set {item}")
    return out


def check_output_file(path: str | None, option: str) -> Path | None:
    """``path`` if a file can be written there (its folder is created); UserError naming
    ``option`` otherwise. The check leaves no file behind."""
    if path is None:
        return None
    if not str(path).strip():
        raise UserError(f"{option} needs a file name; got an empty string")
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{option} {p}: is a folder, not a file")
    check_output_dir(str(p.parent), f"{option} {p}")
    if p.exists() and not os.access(p, os.W_OK):
        raise UserError(f"{option} {p}: the file is not writable")
    return p


def check_output_dir(path: str, option: str) -> Path:
    """``path`` as a folder that exists (created) and is writable; UserError naming
    ``option`` otherwise."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{option}: {p} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option}: folder {p} cannot be created ({exc.strerror or exc})") from None
    probe = p / f".formation-write-test-{os.getpid()}"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{option}: folder {p} is not writable ({exc.strerror or exc})") from None
    return p


def check_policies(policies: Sequence[str], scenario: str, prog: str) -> None:
    """Every policy is a known name or an existing model, before any runs; a warning line
    for each saved model whose sidecar names another training scenario."""
    from training.evaluation.policies import (
        LEARNED_POLICY_FILE_KINDS,
        POLICY_FILE_KINDS,
        policy_file_kind,
        policy_names,
        read_model_metadata,
        read_policy_file,
    )

    names = policy_names()  # every registered controller, plug-ins included, and zero
    for policy in policies:
        if policy in names:
            continue
        p = Path(policy)
        if p.suffix.lower() == ".json":
            if policy_file_kind(p) is None:
                raise UserError(
                    f"--policy: {policy!r} is not a "
                    f"{' or '.join([*POLICY_FILE_KINDS, *LEARNED_POLICY_FILE_KINDS])} policy "
                    "file (formation calibrate and python -m training.learning.marl write them)"
                    + ("" if p.is_file() else " (file not found)")
                )
            try:
                read_policy_file(p)
            except ValueError as exc:
                raise UserError(f"--policy: {exc}") from None
            continue
        rllib = p.is_dir() and (p / "rllib_checkpoint.json").is_file()
        if not rllib and not (p.suffix.lower() == ".zip" and p.is_file()):
            hint = " (file not found)" if p.suffix.lower() == ".zip" else ""
            raise UserError(
                f"--policy: policy must be one of {', '.join(names)}, a "
                "saved model (.zip), a policy file of formation calibrate "
                f"(.json) or an RLlib checkpoint folder; got {policy!r}{hint}"
            )
        meta = read_model_metadata(p)
        trained = meta.get("scenario")
        if trained is not None and str(trained) != str(scenario):
            warn(
                prog,
                f"model {policy} was trained on scenario {trained!r} (its sidecar "
                f"{meta.get('_path')}); it is evaluated on {scenario!r}",
            )


def check_episodes_start_clear(config: Any, seeds: Sequence[int]) -> None:
    """UserError if the episodes ``seeds`` of ``config`` cannot be sampled, e.g. because an
    obstacle cannot be placed clear of the followers' start (scenario sampling redraws a
    random obstacle that would start in collision; a fixed one cannot be moved)."""
    if config.obstacles.count == 0:
        return
    import numpy as np

    from formation_env.scenario import sample_batch

    try:
        sample_batch(config, np.asarray(list(seeds), dtype=np.int64))
    except ValueError as exc:
        raise UserError(str(exc)) from None


def check_run_numbers(data: Any, source: str) -> None:
    """Every field present in a run config (raw or resolved) has the right type and range
    (:func:`training.learning.run_checks.check_run_fields`: numbers, booleans, the run name, the
    network layout, the device), UserError naming ``source`` and the field otherwise.
    Whole floats (``1e6``) in integer fields become ints."""
    from training.learning.run_checks import check_run_fields

    try:
        check_run_fields(data)
    except ValueError as exc:
        raise UserError(f"{source}: {exc}") from None


def check_run_scenario(cfg: dict[str, Any], source: str) -> None:
    """The run's scenario builds (preset or file, overrides, action mode) and its inner
    controller exists: UserError naming the field otherwise."""
    from formation_env.presets import resolve
    from training.evaluation.policies import check_controller_name
    from training.learning.ppo import controller_of, scenario_overrides

    env = cfg["env"]
    try:
        resolve(env["scenario"]).replace(**scenario_overrides(cfg))
    except ValueError as exc:
        raise UserError(
            f"{source}: env.scenario {env['scenario']!r} with env.scenario_overrides: {exc}"
        ) from None
    controller = controller_of(cfg)
    if controller is not None:
        try:  # every registered controller, those of other installed packages included
            check_controller_name(controller, "env.controller")
        except ValueError as exc:
            raise UserError(f"{source}: {exc}") from None


def exit_on_sigterm() -> None:
    """Make SIGTERM raise ``SystemExit(143)`` in the main thread, so that ``finally``
    blocks and ``atexit`` handlers (e.g. ``ray.shutdown()``) run when the process is
    terminated. A SIGKILL cannot be caught: then ``ray stop`` ends what is left."""

    def _handler(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _handler)


__all__ = [
    "UserError",
    "check_episodes_start_clear",
    "check_run_numbers",
    "check_run_scenario",
    "check_output_dir",
    "check_output_file",
    "check_policies",
    "exit_on_sigterm",
    "parse_set",
    "report",
    "warn",
]
