"""SIGINT and SIGTERM of the Ray commands, as a person or a job scheduler sends them:
``formation sweep`` and ``formation train --backend rllib`` end with one line on stderr
(no traceback, none of Ray's C++ stack traces), exit code 130 / 143, what they finished
written (the sweep's partial ``summary.json``, the run's newest complete checkpoint),
and no Ray process (GCS, raylet, agents, workers) left running.

Every process a command starts inherits a marker in its environment; the test polls
/proc while the command runs and follows each process it found (and their descendants)
by pid and start time, so the check for processes left behind finds them also after they
were re-parented to init or rewrote their command line (it first checks that it does see
the raylet and the GCS while the command runs). The command tests start a local Ray
instance in a subprocess (10-40 s each, more on a busy machine): marked ``slow`` and
``ray`` (run them with ``pytest -m slow tests/train/test_sweep_signals.py``); skipped
without Ray. The machinery itself (``interrupts.library_start``) is tested in-process
against a stand-in for Ray, in the default run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

import training
from training.common import interrupts

PACKAGE = Path(training.__file__).resolve().parent  # the installed package (CI: the wheel)
RLLIB_TINY = PACKAGE / "configs" / "rllib_tiny.yaml"
MARKER = "FORMATION_TEST_SIGNAL_MARKER"


def _subprocess_test(test: Callable[[Path], None]) -> Callable[[Path], None]:
    """Marks of the tests that run a command with a local Ray instance."""
    for mark in (
        pytest.mark.ray,
        pytest.mark.slow,
        pytest.mark.skipif(
            not Path("/proc/self/environ").exists(),
            reason="finds the processes left behind through /proc",
        ),
    ):
        test = mark(test)
    return test


# --------------------------------------------------------------------------- the machinery
class _Library:
    """Stands in for Ray: its start-up installs a SIGTERM handler of its own
    (``ray.init``: ``sys.exit(15)``), once through its setter and once directly."""

    @staticmethod
    def set_sigterm_handler(handler: Callable[..., None]) -> None:
        signal.signal(signal.SIGTERM, handler)

    def init(self, then: Callable[[], None] = lambda: None) -> None:
        self.set_sigterm_handler(lambda signum, frame: sys.exit(signum))
        then()


def test_library_start_keeps_our_handler_and_holds_a_signal_until_the_start_ends() -> None:
    lib, reached = _Library(), []
    before = signal.getsignal(signal.SIGTERM)  # not SIG_DFL after a test that ran ray.init
    with interrupts.signals_interrupt():
        with pytest.raises(interrupts.Interrupted) as info:
            with interrupts.library_start(hold=True, setters=[(lib, "set_sigterm_handler")]):
                lib.init(then=lambda: os.kill(os.getpid(), signal.SIGTERM))
                time.sleep(0.05)  # the handler runs here: held, not raised
                reached.append("end of the start-up")
        assert info.value.signum == signal.SIGTERM and reached
        assert lib.set_sigterm_handler is _Library.set_sigterm_handler  # put back
        assert signal.getsignal(signal.SIGTERM) is interrupts._handler
    assert signal.getsignal(signal.SIGTERM) is before


def test_library_start_takes_its_handler_back_and_turns_its_exit_into_an_interruption() -> None:
    def install_directly() -> None:  # bypasses any setter: replaced once the block ends
        signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(signum))

    with interrupts.signals_interrupt():
        with interrupts.library_start(hold=False):
            install_directly()
        assert signal.getsignal(signal.SIGTERM) is interrupts._handler
        with pytest.raises(interrupts.Interrupted) as info:
            with interrupts.library_start(hold=False):
                install_directly()
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)  # the library's handler: SystemExit(15)
        assert info.value.signum == signal.SIGTERM
        assert interrupts.exit_code(info.value) == 143
    with pytest.raises(SystemExit):  # outside signals_interrupt nothing is converted
        with interrupts.library_start(hold=False):
            raise SystemExit(15)


# --------------------------------------------------------------------------- commands


class _Processes:
    """The processes of one command: every process whose environment carries the tag or
    that descends from one that does, seen at any poll. Ray's agents rewrite their
    command line and environment area (setproctitle), so a process once seen is followed
    by pid and start time: found again after it was re-parented to init."""

    def __init__(self, tag: str) -> None:
        self.needle = f"{MARKER}={tag}".encode()
        self.seen: dict[int, tuple[str, str]] = {}  # pid -> (start time, last command line)

    @staticmethod
    def _stat(pid: int) -> tuple[int, str, str] | None:
        """(parent pid, start time, state) of a live process; None when gone or a zombie."""
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return None if fields[0] in ("Z", "X") else (int(fields[1]), fields[19], fields[0])

    def poll(self) -> dict[int, str]:
        """pid -> command line of every process of the command alive now."""
        stats: dict[int, tuple[int, str, str]] = {}
        for entry in os.listdir("/proc"):
            if entry.isdigit() and (st := self._stat(int(entry))) is not None:
                stats[int(entry)] = st
        ours = {
            pid
            for pid, (_, start, _) in stats.items()
            if pid in self.seen and self.seen[pid][0] == start
        }
        for pid in stats:
            try:
                with open(f"/proc/{pid}/environ", "rb") as fh:
                    if self.needle in fh.read().split(b"\0"):
                        ours.add(pid)
            except OSError:  # gone meanwhile, or not ours to read
                continue
        grew = True
        while grew:  # and their descendants
            more = {pid for pid, (ppid, _, _) in stats.items() if ppid in ours} - ours
            ours |= more
            grew = bool(more)
        for pid in ours:  # the command line read anew: a child is its parent until exec
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as fh:
                    cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                cmd = ""
            self.seen[pid] = (stats[pid][1], cmd or self.seen.get(pid, ("", "?"))[1])
        return {pid: self.seen[pid][1] for pid in ours}


def _is_agent(cmdline: str) -> bool:
    """One of the agents a raylet starts (dashboard agent, runtime-env agent)?"""
    words = cmdline.split()[:3]  # the program, or python [-u] and its script
    return (cmdline.startswith("ray::") and "Agent" in cmdline) or any(
        w.endswith(("/dashboard/agent.py", "/runtime_env/agent/main.py")) for w in words
    )


def _run_and_signal(
    argv: list[str],
    cwd: Path,
    ready: Callable[[dict[int, str]], bool],
    sig: int,
    timeout: float = 300.0,
) -> tuple[int, str, str]:
    """Start ``formation ARGV``, send ``sig`` once ``ready(processes)`` holds (after
    checking that its raylet and GCS are found among its processes); (exit code, stdout,
    stderr), and none of its processes left (10 s of grace for those that are exiting)."""
    tag = uuid.uuid4().hex
    procs = _Processes(tag)
    out_path, err_path = cwd / "stdout.txt", cwd / "stderr.txt"
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "training.cli", *argv],
            cwd=cwd,
            env={**os.environ, MARKER: tag},
            stdout=out,
            stderr=err,
        )
    left: dict[int, str] = {}
    try:
        t0 = time.monotonic()
        while not ready(running := procs.poll()):
            assert proc.poll() is None, (err_path.read_text(), out_path.read_text())
            assert time.monotonic() - t0 < timeout, "the command did not get there in time"
            time.sleep(0.05)
        names = " ".join(running.values())
        assert "raylet" in names and "gcs_server" in names, names
        proc.send_signal(sig)
        t1 = time.monotonic()
        while proc.poll() is None:  # follow the processes it starts meanwhile too
            procs.poll()
            assert time.monotonic() - t1 < 120, "no exit within 120 s of the signal"
            time.sleep(0.05)
        deadline = time.monotonic() + 10.0
        while (left := procs.poll()) and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in procs.poll():  # none left to the next test, also when this one failed
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    assert not left, f"processes left behind: {left}"
    return proc.returncode, out_path.read_text(), err_path.read_text()


def _last_line(err: str) -> str:
    assert "Traceback" not in err and "*** SIG" not in err, err  # ours, not Ray's C++ trace
    return [line for line in err.splitlines() if line.strip()][-1]


def _sweep_file(tmp_path: Path) -> Path:
    """24 cells of one 4-second episode each (about 0.5 s a cell on one CPU)."""
    path = tmp_path / "signals.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "signals",
                "cpus_per_task": 1,
                "grid": {
                    "policies": ["ppc", "zero"],
                    "scenarios": ["default"],
                    "overrides": {"short": {"sim.duration": 4.0}},
                    "seed": 0,
                    "episodes": 12,
                    "episodes_per_cell": 1,
                },
            }
        )
    )
    return path


@_subprocess_test
def test_sigterm_of_a_sweep_writes_the_finished_cells_and_stops_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "out"
    results = out / "results.jsonl"
    rc, _, err = _run_and_signal(
        ["sweep", "--config", str(_sweep_file(tmp_path)), "--out", str(out), "--num-cpus", "1"],
        tmp_path,
        lambda _: results.exists() and results.read_bytes().count(b"\n") >= 1,
        signal.SIGTERM,
    )
    assert rc == 143, err
    last = _last_line(err)
    finished = [json.loads(line)["cell_id"] for line in results.read_text().splitlines()]
    assert last.startswith(
        f"formation sweep: interrupted by SIGTERM: {len(finished)} of 24 cells finished"
    ), err
    doc = json.loads((out / "summary.json").read_text())
    assert doc["incomplete"], "the sweep ended before the signal"
    listed = {c for g in doc["groups"] + doc["incomplete"] for c in g["cells"]}
    missing = {c for g in doc["incomplete"] for c in g["missing"]}
    assert len(listed) == 24 and listed - missing == set(finished)
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + len(finished)  # one episode a cell


@_subprocess_test
def test_sigint_while_ray_starts_ends_cleanly_once_it_is_up(tmp_path: Path) -> None:
    """A signal inside ``ray.init`` waits for it to end: an init cut short once the raylet
    has started its agents leaves them running for good (they wait for a GCS that is
    gone). The signal goes out as soon as the first agent process exists."""
    pytest.importorskip("ray")
    out = tmp_path / "out"
    rc, stdout, err = _run_and_signal(
        ["sweep", "--config", str(_sweep_file(tmp_path)), "--out", str(out), "--num-cpus", "1"],
        tmp_path,
        lambda running: any(map(_is_agent, running.values())),
        signal.SIGINT,
    )
    assert stdout.startswith("formation sweep 'signals': 24 cells"), stdout
    assert rc == 130, err
    assert _last_line(err).startswith(
        "formation sweep: interrupted by SIGINT: 0 of 24 cells finished"
    ), err
    doc = json.loads((out / "summary.json").read_text())
    assert not doc["results"] and len(doc["incomplete"]) == 2
    assert not (out / "results.jsonl").exists()  # no cell ran: the signal came first


@_subprocess_test
def test_sigterm_of_an_rllib_run_keeps_its_checkpoint_and_stops_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    pytest.importorskip("torch")
    from training.learning.rllib_backend import is_checkpoint

    out = tmp_path / "run"
    rc, _, err = _run_and_signal(
        [
            "train",
            "--backend",
            "rllib",
            "--config",
            str(RLLIB_TINY),
            "--out",
            str(out),
            "--iterations",
            "100000",
        ],
        tmp_path,
        lambda _: is_checkpoint(out / "checkpoint"),
        signal.SIGTERM,
    )
    assert rc == 143, err
    last = _last_line(err)
    assert last.startswith("formation train (rllib): interrupted by SIGTERM after iteration "), err
    assert "checkpoint holds iteration " in last and "--resume" in last, err
    assert is_checkpoint(out / "checkpoint") and (out / "checkpoint.json").is_file()
    assert not (out / "checkpoint.tmp").exists() and not (out / "checkpoint.old").exists()
    progress = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    assert progress and [r["iteration"] for r in progress] == list(range(1, len(progress) + 1))
    saved = int(last.split("checkpoint holds iteration ")[1].split(";")[0])
    assert 1 <= saved <= len(progress)
