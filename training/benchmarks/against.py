"""``formation bench --against REV``: an older revision's benchmarks beside this tree's, in
the same run.

:func:`resolve` checks REV and the git checkout before any work (one-line
:class:`~training.common.errors.UserError` naming ``--against REV``). :func:`run` then makes a
temporary ``git worktree add --detach`` of REV (a temp folder; removed at the end, also
on an error or an interruption, see :func:`worktree`), checks in a fresh interpreter of
each tree that ``training``, ``formation_env`` and ``baselines`` import from that tree
(:func:`probe`: cwd and ``PYTHONPATH`` = the tree), and runs the chosen sections round by
round, each round once per tree in a fresh interpreter
(``python -m training.bench --only ... --json FILE``), old and new alternating
(new-old, old-new, ...), so machine load hits both alike. :func:`compare` takes each
tree's headline numbers per round (:func:`training.benchmarks.report.headline_values`)
and gives old, new (median and per-round values) and new/old of the medians;
:func:`markdown` is its table.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from training.benchmarks.common import log
from training.benchmarks.repeats import median, spread
from training.common.errors import UserError
from training.common.formatting import fmt_rate


class AgainstError(UserError):
    """A failure of ``--against``: git, the worktree or a tree's benchmark (one line)."""


@dataclass(frozen=True)
class Plan:
    """What ``--against REV`` compares: ``commit`` (full hash of REV) in the checkout
    ``toplevel``; the new tree runs from ``new_root`` (the folder holding ``training``),
    which is ``rel`` inside the checkout (and so inside the worktree)."""

    rev: str
    commit: str
    toplevel: Path
    new_root: Path
    rel: Path

    @property
    def option(self) -> str:
        return f"--against {self.rev}"


@dataclass
class Tree:
    """One side of the comparison: ``label`` (old/new), ``root`` (cwd and PYTHONPATH of its
    interpreters), the files its packages import from, its sections, whether its
    ``formation bench`` has ``--repeats``, its rounds' results (JSON of each run) and
    their places in the run's sequence of child runs (0, 1, ...)."""

    label: str
    root: Path
    files: dict[str, str | None]
    sections: tuple[str, ...]
    has_repeats: bool
    rounds: list[dict[str, Any]] = field(default_factory=list)
    positions: list[int] = field(default_factory=list)


def source_root() -> Path:
    """The folder holding the ``training`` package that runs (the new tree)."""
    import training

    return Path(training.__file__).resolve().parent.parent


def _git(args: list[str], cwd: Path, what: str) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.SubprocessError) as exc:
        raise AgainstError(f"{what}: git cannot run ({exc})") from None


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in (text or "").splitlines() if ln.strip()]
    return lines[-1] if lines else "no message"


def resolve(rev: str, root: Path | None = None) -> Plan:
    """REV as a commit of the git checkout holding ``root`` (default :func:`source_root`);
    :class:`AgainstError` naming ``--against REV`` when ``root`` is not in a checkout or
    REV names no commit. Runs only ``git rev-parse``."""
    root = (root or source_root()).resolve()
    what = f"--against {rev}"
    if not rev.strip() or rev.startswith("-"):
        raise AgainstError(f"{what}: expected a git revision (a commit, branch or tag)")
    top = _git(["rev-parse", "--show-toplevel"], root, what)
    if top.returncode != 0:
        raise AgainstError(f"{what}: {root} is not a git checkout ({_last_line(top.stderr)})")
    toplevel = Path(top.stdout.strip()).resolve()
    found = _git(["rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], toplevel, what)
    if found.returncode != 0 or not found.stdout.strip():
        raise AgainstError(f"{what}: unknown git revision (no commit of that name in {toplevel})")
    return Plan(rev, found.stdout.strip(), toplevel, root, root.relative_to(toplevel))


@contextlib.contextmanager
def worktree(plan: Plan) -> Iterator[Path]:
    """A detached worktree of ``plan.commit`` in a new temporary folder; yields the folder
    of the old tree that corresponds to ``plan.new_root``. Removed on leaving (normally,
    on an exception or a KeyboardInterrupt): ``git worktree remove --force``, then its
    administrative folder in ``.git/worktrees`` and the temporary folder if still there."""
    tmp = Path(tempfile.mkdtemp(prefix="formation-bench-against-"))
    tree = tmp / "tree"
    admin: Path | None = None
    try:
        made = _git(
            ["worktree", "add", "--detach", str(tree), plan.commit], plan.toplevel, plan.option
        )
        if made.returncode != 0:
            raise AgainstError(
                f"{plan.option}: git worktree add failed ({_last_line(made.stderr)})"
            )
        admin = _admin_dir(tree)
        log(f"  worktree of {plan.rev} ({plan.commit[:12]}) in {tree}")
        yield tree / plan.rel
    finally:
        remove_worktree(plan.toplevel, tree, admin)
        shutil.rmtree(tmp, ignore_errors=True)


def _admin_dir(tree: Path) -> Path | None:
    """``.git/worktrees/<name>`` of a worktree (from its ``.git`` file)."""
    try:
        text = (tree / ".git").read_text().strip()
    except OSError:
        return None
    return Path(text.split(":", 1)[1].strip()) if text.startswith("gitdir:") else None


def remove_worktree(toplevel: Path, tree: Path, admin: Path | None) -> None:
    """Remove the worktree ``tree`` of the checkout ``toplevel`` and nothing else."""
    if tree.exists():
        with contextlib.suppress(AgainstError):
            _git(["worktree", "remove", "--force", str(tree)], toplevel, "worktree remove")
    shutil.rmtree(tree, ignore_errors=True)
    if admin is not None and admin.parent.name == "worktrees" and admin.exists():
        shutil.rmtree(admin, ignore_errors=True)


def child_env(root: Path) -> dict[str, str]:
    """The environment of a tree's interpreters: ``PYTHONPATH`` starts with ``root``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH")) if p)
    return env


_PROBE = r"""
import importlib, json
files = {}
for name in ("training", "formation_env", "baselines"):
    try:
        files[name] = importlib.import_module(name).__file__
    except Exception:
        files[name] = None
from training import bench
try:
    opts = {o for a in bench.build_parser()._actions for o in a.option_strings}
except Exception:
    opts = set()
print(json.dumps({"files": files, "sections": list(getattr(bench, "SECTIONS", ())),
                  "repeats": "--repeats" in opts}))
"""


def probe(root: Path, label: str, option: str) -> Tree:
    """A tree after checking, in a fresh interpreter as its benchmarks will run, that its
    packages import from ``root`` (not from the installed ones) and reading its sections;
    :class:`AgainstError` otherwise."""
    res = subprocess.run(
        [sys.executable, "-c", _PROBE],
        cwd=root,
        env=child_env(root),
        capture_output=True,
        text=True,
        timeout=600,
    )
    if res.returncode != 0:
        raise AgainstError(
            f"{option}: training.bench of the {label} tree ({root}) does not "
            f"import: {_last_line(res.stderr)}"
        )
    data = json.loads(res.stdout.strip().splitlines()[-1])
    files: dict[str, str | None] = data["files"]
    for name, path in files.items():
        if path is None and name != "baselines":
            raise AgainstError(f"{option}: {name} does not import in the {label} tree ({root})")
        if path is not None and not Path(path).resolve().is_relative_to(root.resolve()):
            raise AgainstError(
                f"{option}: {name} of the {label} tree imports from {path}, not from {root}"
            )
    return Tree(label, root, files, tuple(data["sections"]), bool(data["repeats"]))


def child_command(tree: Tree, sections: tuple[str, ...], quick: bool, json_path: Path) -> list[str]:
    """The command of one round of ``tree``: ``python -m training.bench --only ... --json
    FILE [--quick]``, and ``--repeats 1`` where that tree's bench has the option (an
    older one measures once anyway)."""
    cmd = [
        sys.executable,
        "-m",
        "training.bench",
        "--only",
        ",".join(sections),
        "--json",
        str(json_path),
    ] + (["--quick"] if quick else [])
    return cmd + (["--repeats", "1"] if tree.has_repeats else [])


def run_tree(tree: Tree, sections: tuple[str, ...], quick: bool, json_path: Path) -> dict[str, Any]:
    """One round of ``sections`` in a fresh interpreter of ``tree`` (its stderr forwarded,
    prefixed with the tree's label); its results JSON. The child runs in its own session
    and is killed with its subprocesses if this process is interrupted meanwhile."""
    cmd = child_command(tree, sections, quick, json_path)
    proc = subprocess.Popen(
        cmd,
        cwd=tree.root,
        env=child_env(tree.root),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    tail: deque[str] = deque(maxlen=20)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            log(f"  [{tree.label}] {line.rstrip()}")
            tail.append(line)
        rc = proc.wait()
    except BaseException:
        _kill(proc)
        raise
    if rc != 0:
        raise AgainstError(
            f"the {tree.label} tree's `formation bench --only "
            f"{','.join(sections)}` failed (exit {rc}): "
            f"{_last_line(''.join(tail))}"
        )
    return dict(json.loads(json_path.read_text()))


def _kill(proc: subprocess.Popen[str]) -> None:
    """End the child and its process group (it was started in a session of its own)."""
    import signal

    for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def run(
    plan: Plan,
    sections: tuple[str, ...],
    quick: bool,
    repeats: int,
    round_sections: Callable[[tuple[str, ...], int], tuple[str, ...]],
) -> tuple[Tree, Tree]:
    """Both trees after ``repeats`` rounds (round ``r`` runs ``round_sections(sections, r)``
    in each; even rounds new then old, odd rounds old then new). Sections the old tree
    does not have run in the new tree only."""
    new = probe(plan.new_root, "new", plan.option)
    with worktree(plan) as old_root, tempfile.TemporaryDirectory() as tmp:
        old = probe(old_root, "old", plan.option)
        old_sections = tuple(s for s in sections if s in old.sections)
        if not old_sections:
            raise AgainstError(
                f"{plan.option}: that revision has none of the sections {','.join(sections)}"
            )
        if len(old_sections) < len(sections):
            log(
                f"  {plan.rev} has no section(s) "
                f"{','.join(s for s in sections if s not in old_sections)}: new tree only"
            )
        for r in range(repeats):
            for tree in (new, old) if r % 2 == 0 else (old, new):
                chosen = round_sections(sections if tree is new else old_sections, r)
                if chosen:
                    log(f"== round {r + 1}/{repeats}, {tree.label} tree: {','.join(chosen)}")
                    tree.rounds.append(
                        run_tree(tree, chosen, quick, Path(tmp) / f"{tree.label}-{r}.json")
                    )
                    tree.positions.append(len(old.positions) + len(new.positions))
    return old, new


def compare(plan: Plan, old: Tree, new: Tree) -> dict[str, Any]:
    """The comparison record (JSON ``against``): for every headline number of either tree
    (:func:`~training.benchmarks.report.headline_values`; its unit is the key's), ``old``
    and ``new`` (medians over the rounds), ``old_repeats`` / ``new_repeats`` (per round,
    in order) and ``ratio`` = new / old of the medians (None when either is missing)."""
    from training.benchmarks.report import headline_values
    from training.common.provenance import git_commit

    per = {t.label: [headline_values(r) for r in t.rounds] for t in (old, new)}
    keys = list(dict.fromkeys(k for label in ("new", "old") for hv in per[label] for k in hv))
    rows: dict[str, dict[str, Any]] = {}
    for key in keys:
        o = [hv[key] for hv in per["old"] if key in hv]
        n = [hv[key] for hv in per["new"] if key in hv]
        om, nm = median(o), median(n)
        rows[key] = {
            "old": om,
            "old_repeats": o,
            "new": nm,
            "new_repeats": n,
            "ratio": nm / om if om and nm is not None else None,
        }
    return {
        "rev": plan.rev,
        "commit": plan.commit,
        "old_commit": (old.rounds[0].get("machine") or {}).get("git_commit")
        if old.rounds
        else None,
        "new_commit": git_commit(new.root),
        "rounds": {"old": len(old.rounds), "new": len(new.rounds)},
        "sections": {
            "old": sorted({s for r in old.rounds for s in r if s in old.sections}),
            "new": sorted({s for r in new.rounds for s in r if s in new.sections}),
        },
        "order": [
            t.label
            for _, t in sorted(
                [(p, t) for t in (old, new) for p in t.positions], key=lambda x: x[0]
            )
        ],
        "imports": {"old": old.files, "new": new.files},
        "headlines": rows,
    }


def markdown(comp: dict[str, Any]) -> str:
    """The table of :func:`compare`: quantity, old, new (median (min .. max)), new/old."""

    def both(row: dict[str, Any], side: str) -> str:
        return spread({"v": row[side], "v_repeats": row[f"{side}_repeats"]}, "v")

    lines = [
        f"### Against `{comp['rev']}` (`{comp['commit'][:12]}`), same run",
        "",
        f"Old: a `git worktree` of `{comp['rev']}`; new: this tree "
        f"(`{comp.get('new_commit') or '-'}`). Each tree ran {comp['rounds']['new']} "
        f"round(s) in fresh interpreters (`python -m training.bench --only ...`), old "
        "and new alternating (new-old, old-new, ...) so machine load hits both alike. "
        "Median (min .. max) over the rounds; new/old is the ratio of the medians "
        "(above 1: larger in the new tree, i.e. faster for rates, slower for times "
        "[s, ms] and a larger env share).",
        "",
        "| quantity | old | new | new/old |",
        "|---|---|---|---|",
    ]
    for key, row in comp["headlines"].items():
        lines.append(
            f"| {key} | {both(row, 'old')} | {both(row, 'new')} | {fmt_rate(row['ratio'])} |"
        )
    return "\n".join(lines)


__all__ = [
    "AgainstError",
    "Plan",
    "Tree",
    "child_command",
    "child_env",
    "compare",
    "markdown",
    "probe",
    "remove_worktree",
    "resolve",
    "run",
    "run_tree",
    "source_root",
    "worktree",
]
