"""``formation sweep --config FILE [--address ADDR]``: evaluation sweeps as Ray tasks.

A sweep is a list of *cells*; a cell is ``(policy, scenario, seed range, overrides)`` and is
evaluated by one Ray task that calls :func:`training.evaluation.evaluate.evaluate` (the same code as
``formation eval``; nothing here computes a metric). Because evaluation is a pure function
of ``(policy, scenario, episodes, seed)`` and episode k uses seed ``seed + k`` whatever the
batching, the per-episode rows of the cells of one *group* (same policy, scenario and
overrides), put in seed order, are exactly the rows ``formation eval`` gives for the whole
seed range, and :func:`training.evaluation.evaluate.summarize` of them is its summary.

Sweep file (YAML; every key checked, unknown keys are errors)::

    name: faults                 # default output folder: sweeps/<name>
    batch_size: null             # episodes stepped together inside a cell (no effect on results)
    cpus_per_task: 1             # Ray CPUs reserved by each cell's task
    grid:                        # optional: policies x scenarios x overrides x seed chunks
      policies: [ppc, classical, training/models/ppo_base_faults_heavy.zip]
      scenarios: [default, faults-heavy]
      overrides:                 # optional: named sets of dotted scenario overrides
        nominal: {}
        weak-wheels: {faults.kind: random, faults.effectiveness_floor: 0.2}
      seed: 0                    # episodes use seeds seed .. seed + episodes - 1
      episodes: 32
      episodes_per_cell: 8       # -> 4 cells per (policy, scenario, overrides)
    cells:                       # optional: explicit cells, evaluated as given
      - {policy: ppc, scenario: obstacles, seed: 100, episodes: 4,
         overrides: {sim.duration: 10.0}, label: short}

``label`` names the override set (the grid's keys); cells with equal (policy, scenario,
label, overrides) form a group whose seeds must be one contiguous range without overlaps.
Paths (saved models, RLlib checkpoint folders, scenario files) are relative to the
working directory, as for ``formation eval``; on a cluster every node needs them at the
same absolute path (a shared file system) and the same installed ``formation-env``.

Output folder::

    results.jsonl   one line per finished cell: cell id, cell, the evaluate() result with
                    its per-episode rows, host, seconds. The store of record: a re-run
                    skips every cell already in it. Non-finite floats are written as
                    NaN / Infinity (Python's json), so the rows round-trip exactly.
    episodes.csv    every per-episode row with its cell's columns (one flat table)
    summary.json    the ``formation eval`` results document of each group (strict JSON,
                    non-finite -> null) plus the groups' cells and configs

The cell id is a hash of the canonical cell spec: policy as written plus a hash of the
model file(s), scenario, the resolved scenario config, seed, episodes, overrides, the
package version and a hash of the code that produces the numbers (``formation_env``,
``baselines`` and the evaluation modules of ``training``: evaluate, policies, episodes,
statistics). Changing any of them gives new cells; the old lines stay in the file and
are ignored. Each finished cell is appended as one line
(one write, flushed and fsynced) as soon as its task returns (a ``ray.wait`` loop), so an
interruption loses at most the cells still running; a torn last line (a crash inside
the write) is dropped on the next run and that cell recomputed.

Without ``--address`` a local Ray instance is started on this machine (``--num-cpus``
limits it); with ``--address auto`` (a ``ray start --head`` on this machine) or
``--address ray://HOST:10001`` the same code runs on that cluster. Ray is imported only
when a sweep runs (``pip install 'formation-env[ray]'``).

SIGINT and SIGTERM (training/common/interrupts.py, whose handlers are kept across ``ray.init``)
end a sweep with one line on stderr, ``summary.json`` and ``episodes.csv`` of the finished
cells written, Ray shut down and exit code 130 / 143; a signal while a local instance
starts takes effect once it is up (docs/scaleout.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import socket
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from training.common.jsonio import plain
from training.sweeps.sweep_config import (  # re-exported: the sweep's public names
    SCHEMA,
    SweepCell,
    SweepConfig,
    cell_id,
    cell_spec,
    code_fingerprint,
    group_cells,
    load_sweep_config,
    policy_fingerprint,
    sweep_config_from_dict,
)
from training.sweeps.sweep_summary import (  # re-exported too
    EPISODES_FILE,
    SUMMARY_FILE,
    group_result,
    summary_document,
    write_episodes_csv,
    write_outputs,
)

RESULTS_FILE = "results.jsonl"


# --------------------------------------------------------------------------- the task
def evaluate_cell(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one cell (in a Ray worker): ``evaluate`` on its seeds, labels as written.

    ``task``: ``policy`` and ``scenario`` as they resolve on the worker (absolute paths),
    ``policy_label`` / ``scenario_label`` as written in the sweep file, ``seed``,
    ``episodes``, ``overrides``, ``batch_size``. Returns ``{"result": evaluate(...),
    "code": code_fingerprint(), "host", "pid", "seconds"}``.
    """
    from training.evaluation.evaluate import evaluate

    t0 = time.perf_counter()
    result = evaluate(
        task["policy"],
        task["scenario"],
        int(task["episodes"]),
        int(task["seed"]),
        batch_size=task.get("batch_size"),
        overrides=task.get("overrides") or None,
    )
    result["policy"] = task["policy_label"]
    result["scenario"] = task["scenario_label"]
    import formation_env

    return {
        "result": result,
        "code": code_fingerprint(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "seconds": time.perf_counter() - t0,
        "package": str(Path(formation_env.__file__).resolve().parent),
    }


def _task_of(cell: SweepCell, batch_size: int | None) -> dict[str, Any]:
    from training.evaluation.policies import policy_names

    def absolute(p: str) -> str:
        return str(Path(p).resolve()) if Path(p).exists() else p

    return {
        "policy": cell.policy if cell.policy in policy_names() else absolute(cell.policy),
        "scenario": absolute(cell.scenario) if Path(cell.scenario).suffix else cell.scenario,
        "policy_label": cell.policy,
        "scenario_label": cell.scenario,
        "seed": cell.seed,
        "episodes": cell.episodes,
        "overrides": dict(cell.overrides),
        "batch_size": batch_size,
    }


# --------------------------------------------------------------------------- the store
class ResultsStore:
    """``results.jsonl``: one JSON line per finished cell, keyed by ``cell_id``.

    :meth:`load` reads every complete line (a torn last line, from a crash inside a
    write, is cut off so that the next append starts on a fresh line); :meth:`append`
    writes one line with a single ``write`` on an ``O_APPEND`` descriptor, then fsyncs.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, dict[str, Any]]:
        """cell id -> record of every finished cell (the last line wins)."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        keep = data if data.endswith(b"\n") or not data else data[: data.rfind(b"\n") + 1]
        if len(keep) != len(data):
            print(
                f"formation sweep: dropping a torn last line of {self.path} "
                f"({len(data) - len(keep)} bytes); that cell runs again",
                file=sys.stderr,
            )
            with open(self.path, "r+b") as fh:
                fh.truncate(len(keep))
        out: dict[str, dict[str, Any]] = {}
        for n, line in enumerate(keep.decode().splitlines(), 1):
            if line.strip():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{self.path}:{n}: not a JSON line ({exc})") from exc
                out[rec["cell_id"]] = rec
        return out

    def append(self, record: Mapping[str, Any]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(record, sort_keys=True, default=plain) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):  # pragma: no cover - a full disk
                raise OSError(f"short write to {self.path}")
            os.fsync(fd)
        finally:
            os.close(fd)


# --------------------------------------------------------------------------- running
@dataclasses.dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        records: cell id -> record of every finished cell of this sweep.
        ran: ids of the cells computed in this call (in completion order).
        skipped: ids of the cells found finished in the results file.
        seconds: wall time of the Ray part (task submission to last result) [s].
        cluster_cpus: CPUs Ray reported for the cluster.
    """

    records: dict[str, dict[str, Any]]
    ran: tuple[str, ...]
    skipped: tuple[str, ...]
    seconds: float
    cluster_cpus: float


def _connect(address: str | None, num_cpus: int | None) -> None:
    """Start a local Ray instance or join ``address``, keeping the handlers of
    :func:`training.common.interrupts.signals_interrupt`: ``ray.init`` would install SIGTERM
    handlers of its own (a ``sys.exit(15)`` and, in Ray's C++ core, one that prints a stack
    trace), so that SIGTERM raises ``Interrupted`` like Ctrl-C and the caller's ``finally``
    shuts Ray down. A signal while a local instance starts takes effect once it is up (a
    start cut short leaves Ray's agents running); joining a cluster can be interrupted."""
    import ray

    from training.common import interrupts
    try:  # what ray.init installs its Python SIGTERM handler with (Ray 2.6x)
        import ray._private.utils as ray_utils

        setters: list[tuple[Any, str]] = [(ray_utils, "set_sigterm_handler")]
    except ImportError:  # another Ray: its handler is replaced once ray.init returns
        setters = []

    if address is not None and num_cpus is not None:
        raise ValueError(
            "--num-cpus applies to a local Ray instance only; the cluster at "
            f"{address!r} has its own CPUs (ray start --num-cpus)"
        )
    with interrupts.library_start(hold=address is None, setters=setters):
        if address is None:
            ray.init(
                address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=True
            )
        else:
            ray.init(address=address)


def _record(
    ray: Any, ref: Any, cid: str, cell: SweepCell, mine: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(record, task result) of a finished cell's task; RuntimeError when the task failed
    or its worker runs other code than this driver."""
    try:
        got = ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        raise RuntimeError(
            f"cell {cell.policy} on {cell.scenario} seeds {cell.seed}.."
            f"{cell.seed + cell.episodes - 1} failed: {exc}"
        ) from exc
    if got["code"] != mine:
        import formation_env

        here = Path(formation_env.__file__).resolve().parent
        raise RuntimeError(
            f"a worker on {got['host']} runs other code ({got['code']}, imported "
            f"from {got['package']}) than this driver ({mine}, from {here}): "
            "install the same formation-env on every node; Ray also puts the "
            "driver's working directory first on the workers' path, so run the "
            "sweep outside a source tree that differs from the installed package"
        )
    rec = {
        "cell_id": cid,
        "cell": dataclasses.asdict(cell),
        "result": got["result"],
        "code": got["code"],
        "host": got["host"],
        "pid": got["pid"],
        "seconds": round(got["seconds"], 3),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    return rec, got


def _print_done(got: Mapping[str, Any], cell: SweepCell, done: int, total: int) -> None:
    print(
        f"[{done}/{total}] {cell.policy} on "
        f"{cell.scenario}{' [' + cell.label + ']' if cell.label else ''} "
        f"seeds {cell.seed}..{cell.seed + cell.episodes - 1}: "
        f"{got['seconds']:.1f} s ({got['host']}:{got['pid']})",
        flush=True,
    )


def run_sweep(
    config: SweepConfig,
    out: str | Path,
    address: str | None = None,
    num_cpus: int | None = None,
    max_in_flight: int | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    verbose: bool = True,
) -> SweepOutcome:
    """Evaluate every unfinished cell of ``config`` as a Ray task; append each result to
    ``out/results.jsonl`` as it completes.

    Args:
        config: the sweep.
        out: output folder (created).
        address: None: start a local Ray instance (or use the one this process already
            runs); ``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:10001"``: join that cluster.
        num_cpus: CPUs of a started local instance (default: all of this machine).
        max_in_flight: cells submitted at once (default: 2 x the cluster's CPUs).
        on_record: called with each new record after it is written (progress, tests).
        verbose: one line per finished cell on stdout.
    """
    import ray

    store = ResultsStore(Path(out) / RESULTS_FILE)
    done = store.load()
    ids = [cell_id(c) for c in config.cells]
    by_id = dict(zip(ids, config.cells, strict=True))
    if len(by_id) != len(ids):
        raise ValueError("sweep cells must be distinct (two cells have the same id)")
    skipped = tuple(i for i in ids if i in done)
    todo = [i for i in ids if i not in done]
    records = {i: done[i] for i in skipped}
    if verbose:
        print(
            f"formation sweep {config.name!r}: {len(ids)} cells, {len(skipped)} already in "
            f"{store.path}, {len(todo)} to run",
            flush=True,
        )
    if not todo:
        return SweepOutcome(records, (), skipped, 0.0, 0.0)
    from training.common import interrupts
    started = not ray.is_initialized()  # this call starts Ray, so it shuts it down
    ran: list[str] = []
    pending: dict[Any, str] = {}
    try:
        if started:
            _connect(address, num_cpus)
        cpus = float(ray.cluster_resources().get("CPU", 1.0))
        window = max_in_flight or max(1, int(2 * cpus / config.cpus_per_task))
        remote = ray.remote(num_cpus=config.cpus_per_task)(evaluate_cell)
        mine = code_fingerprint()
        queue = list(todo)
        t0 = time.perf_counter()
        while queue or pending:
            while queue and len(pending) < window:
                cid = queue.pop(0)
                pending[remote.remote(_task_of(by_id[cid], config.batch_size))] = cid
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                cid = pending.pop(ref)
                rec, got = _record(ray, ref, cid, by_id[cid], mine)
                store.append(rec)
                records[cid] = rec
                ran.append(cid)
                if verbose:
                    _print_done(got, by_id[cid], len(skipped) + len(ran), len(ids))
                if on_record is not None:
                    on_record(rec)
        seconds = time.perf_counter() - t0
    finally:
        # interrupted (Ctrl-C, SIGTERM: training.common.interrupts) or failed: the running cells are
        # lost, nothing else; a second signal waits until Ray is shut down (no process left).
        # Ray started here: shutting it down ends the job and its workers (a force-cancel
        # of a task that is just finishing can crash Ray 2.61's driver: "Tried to complete
        # task that was not pending"); Ray of the caller's: cancel this sweep's tasks.
        with interrupts.deferred():
            if started:
                ray.shutdown()
            else:
                for ref in pending:
                    ray.cancel(ref, force=True)
    return SweepOutcome(records, tuple(ran), skipped, seconds, cpus)


# --------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="formation sweep",
        description="Evaluation sweeps (policies x scenarios x seeds x "
        "overrides) as Ray tasks; see docs/scaleout.md.",
    )
    p.add_argument("--config", required=True, help="sweep file (YAML, see training/sweeps/sweep.py)")
    p.add_argument(
        "--out",
        default=None,
        help="output folder (default sweeps/<sweep name>); re-running into it "
        "skips the finished cells",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: auto (a `ray start --head` here), HOST:PORT or "
        "ray://HOST:10001; default: start a local Ray instance",
    )
    p.add_argument(
        "--num-cpus",
        type=int,
        default=None,
        help="CPUs of the local Ray instance (default: all); not with --address",
    )
    p.add_argument(
        "--max-in-flight",
        type=int,
        default=None,
        help="cells submitted at once (default 2 x cluster CPUs)",
    )
    p.add_argument("--quiet", action="store_true", help="no line per finished cell")
    return p


def main(argv: list[str] | None = None) -> int:
    """``formation sweep``. SIGINT and SIGTERM (training/common/interrupts.py; also once Ray is
    up, whose own SIGTERM handlers are replaced) end it with one line on stderr, the
    outputs of the finished cells written, Ray shut down and exit code 130 / 143."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.num_cpus is not None and args.num_cpus < 1:
        raise SystemExit("formation sweep: --num-cpus must be >= 1")
    from training.common import interrupts
    session: dict[str, Any] = {}  # what the command has reached, for the interruption's report
    with interrupts.signals_interrupt():  # SIGINT, SIGTERM -> KeyboardInterrupt
        try:
            try:
                import ray  # noqa: F401
            except ImportError:
                print(
                    "formation sweep: needs Ray: pip install 'formation-env[ray]'", file=sys.stderr
                )
                return 2
            return _run(args, argv, session)
        except KeyboardInterrupt as exc:
            with interrupts.deferred():  # a second signal does not cut the summary short
                print(_interrupted(exc, session), file=sys.stderr, flush=True)
            return interrupts.exit_code(exc)


def _run(args: argparse.Namespace, argv: list[str], session: dict[str, Any]) -> int:
    from training.evaluation.eval_table import format_table

    try:
        config = load_sweep_config(args.config)
    except (ValueError, OSError) as exc:
        print(f"formation sweep: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("sweeps") / config.name
    command = shlex.join(["formation", "sweep", *argv])
    session.update(config=config, out=out, command=command)
    try:
        outcome = run_sweep(
            config,
            out,
            address=args.address,
            num_cpus=args.num_cpus,
            max_in_flight=args.max_in_flight,
            verbose=not args.quiet,
        )
    except ValueError as exc:  # e.g. --num-cpus with --address, a broken results file
        print(f"formation sweep: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a failed cell or a node with other code; finished cells kept
        print(
            f"formation sweep: error: {exc}\nfinished cells are kept in "
            f"{out / RESULTS_FILE}; fix the cause and run the same command again",
            file=sys.stderr,
        )
        return 1
    doc = write_outputs(config, out, outcome.records, command)
    session["finished"] = True
    by_scenario: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for res, grp in zip(doc["results"], doc["groups"], strict=True):
        by_scenario.setdefault((grp["scenario"], grp["label"]), []).append(res)
    for (scenario, label), results in by_scenario.items():
        print(f"\n== scenario {scenario}" + (f" [{label}]" if label else ""))
        print(format_table(results))
    if outcome.ran:
        print(
            f"\nran {len(outcome.ran)} cells in {outcome.seconds:.1f} s on "
            f"{outcome.cluster_cpus:g} CPUs; skipped {len(outcome.skipped)} finished cells"
        )
    else:
        print(f"\nall {len(outcome.skipped)} cells were already finished; nothing recomputed")
    print(f"results: {out / RESULTS_FILE}, {out / EPISODES_FILE}, {out / SUMMARY_FILE}")
    return 0


def _interrupted(exc: BaseException, session: Mapping[str, Any]) -> str:
    """The one line that reports an interruption; once the sweep started, also writes
    ``summary.json`` and ``episodes.csv`` of the cells in the results file (atomically)."""
    from training.common import interrupts
    head = f"formation sweep: interrupted by {interrupts.signal_name(exc)}"
    config, out = session.get("config"), session.get("out")
    if config is None or out is None:
        return f"{head} before the sweep started"
    if session.get("finished"):
        return f"{head} after the sweep finished ({out / SUMMARY_FILE})"
    try:
        records = ResultsStore(out / RESULTS_FILE).load()
        doc = write_outputs(config, out, records, session.get("command"))
    except (ValueError, OSError) as err:
        return f"{head}; no summary written ({' '.join(str(err).split())})"
    ids = {cell_id(c) for c in config.cells}
    finished = sum(1 for i in ids if i in records)
    return (
        f"{head}: {finished} of {len(ids)} cells finished ({out / RESULTS_FILE}); "
        f"{out / SUMMARY_FILE} has {len(doc['results'])} complete groups, "
        f"{len(doc['incomplete'])} incomplete; run the same command again to finish "
        "(finished cells are skipped)"
    )


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "EPISODES_FILE",
    "RESULTS_FILE",
    "SCHEMA",
    "SUMMARY_FILE",
    "ResultsStore",
    "SweepCell",
    "SweepConfig",
    "SweepOutcome",
    "cell_id",
    "cell_spec",
    "code_fingerprint",
    "evaluate_cell",
    "group_cells",
    "group_result",
    "load_sweep_config",
    "main",
    "policy_fingerprint",
    "run_sweep",
    "summary_document",
    "sweep_config_from_dict",
    "write_episodes_csv",
    "write_outputs",
]
