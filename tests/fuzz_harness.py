"""Loads fuzzed files one after the other in this process and reports each outcome
(run by tests/project/test_fuzz_files.py in a subprocess, so a crash or a hang is caught).

``python fuzz_harness.py MANIFEST`` where MANIFEST is a JSON file
``{"kind": "state" | "scenario" | "run", "cases": [{"id", "path"}, ...], ...}``. One JSON
line per case on stdout, written as soon as the case ends (each also has ``seconds``):
``{"id", "status": "ok"}``, ``{"id", "status": "error", "stage", "type", "message"}`` (a
refusal of an expected type) or ``{"id", "status": "unexpected", "stage", "type",
"message", "traceback"}``; ``stage`` is ``"load"`` (reading the file) or ``"use"``
(running what was accepted). A case that runs longer than ``case_timeout`` seconds ends
the process (faulthandler prints ``Timeout`` and every thread's stack on stderr), as does
a fatal signal.

- ``state``: load: ``formation_env.state_io.load`` into a fresh simulator (``preset``,
  ``overrides``, ``batch_size``, ``controller``); use: two steps.
- ``scenario``: load: ``formation_env.presets.load_config``; use: a simulator of one
  environment built from it, reset and stepped.
- ``run``: load: ``training.learning.train.check_config``, everything ``formation train
  --config`` checks before it trains; use: nothing.
"""

from __future__ import annotations

import faulthandler
import json
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

EXPECTED = (ValueError,)
"""Refusals: ValueError and its subclasses (training.common.errors.UserError is one)."""


Stages = tuple[Callable[[str], Any], Callable[[Any], None]]


def _state_stages(manifest: dict[str, Any]) -> Stages:
    import numpy as np

    from formation_env import get_preset, state_io
    from formation_env.core import FormationSim

    cfg = get_preset(manifest["preset"], **manifest["overrides"])
    n = manifest["batch_size"]

    def load(path: str) -> Any:
        sim = FormationSim(cfg, batch_size=n, controller=manifest["controller"])
        sim.reset(list(range(7, 7 + n)))
        state_io.load(sim, path)
        return sim

    def use(sim: Any) -> None:
        for _ in range(2):
            if sim.require_state().done.any():  # (a flag flipped: the env asks for a reset)
                break
            out = sim.step(np.zeros((n, sim.num_followers, 2)))
            if (out.terminated | out.truncated).any():
                break

    return load, use


def _scenario_stages(manifest: dict[str, Any]) -> Stages:
    import numpy as np

    from formation_env.core import FormationSim
    from formation_env.presets import load_config

    def use(cfg: Any) -> None:
        sim = FormationSim(cfg, batch_size=1)
        sim.reset([0])
        sim.step(np.zeros((1, sim.num_followers, 2)))

    return load_config, use


def _run_stages(manifest: dict[str, Any]) -> Stages:
    from training.learning.train import check_config

    return check_config, lambda cfg: None


STAGES = {"state": _state_stages, "scenario": _scenario_stages, "run": _run_stages}


def main(manifest_path: str) -> int:
    faulthandler.enable()
    with open(manifest_path, encoding="utf-8") as fh:
        manifest = json.load(fh)
    load, use = STAGES[manifest["kind"]](manifest)
    timeout = float(manifest.get("case_timeout", 30))
    for case in manifest["cases"]:
        faulthandler.dump_traceback_later(timeout, exit=True)
        stage, start = "load", time.perf_counter()
        try:
            loaded = load(case["path"])
            stage = "use"
            use(loaded)
            out: dict[str, Any] = {"status": "ok"}
        except EXPECTED as exc:
            out = {
                "status": "error",
                "stage": stage,
                "type": type(exc).__name__,
                "message": str(exc)[:2000],
            }
        except Exception as exc:
            out = {
                "status": "unexpected",
                "stage": stage,
                "type": type(exc).__name__,
                "message": str(exc)[:2000],
                "traceback": traceback.format_exc()[-4000:],
            }
        finally:
            faulthandler.cancel_dump_traceback_later()
        out["seconds"] = round(time.perf_counter() - start, 3)
        print(json.dumps({"id": case["id"], **out}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
