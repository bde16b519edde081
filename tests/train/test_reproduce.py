"""The one command behind docs/results.md (training/reproduce.py): every step is a command
its own CLI accepts, every output lands under --dest, and bad arguments are refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from training import reproduce
from training.studies import sensitivity, study
from training.suite import cli as suite
from training.suite import suite_marl
from training.suite.plan import selected

PARSERS = {
    "training.studies.study": study.build_parser,
    "training.studies.sensitivity": sensitivity.build_parser,
    "training.suite.cli": suite.build_parser,
}


@pytest.mark.parametrize("step", reproduce.STEPS, ids=lambda s: s.name)
def test_every_step_parses_with_its_cli_and_writes_under_dest(step, tmp_path: Path) -> None:
    dest, runs = tmp_path / "dest", tmp_path / "runs"
    argv = reproduce.command(step, dest, runs, jobs=2)
    assert argv[1:3] == ["-m", step.module]
    args = PARSERS[step.module]().parse_args(argv[3:])  # SystemExit on a rejected argument
    suite_cmd = getattr(args, "command", None)
    for key in ("out", "figures", "json"):  # every output under dest (the runs: under runs)
        value = getattr(args, key, None)
        home = runs if key == "out" and suite_cmd is not None else dest
        for v in value if isinstance(value, list) else [value] if value is not None else []:
            assert Path(v).is_relative_to(home), (step.name, key, v)
    if step.stdout is not None:
        assert not Path(step.stdout).is_absolute()


def test_training_covers_the_reported_configurations() -> None:
    names = {name for name, _ in suite.PLAN}
    for prefix in reproduce.TRAINED:
        assert any(n.startswith(prefix) for n in names), prefix
    for prefix in reproduce.TRAINED_MARL:  # BenchMARL configurations, in their own step
        assert any(n.startswith(prefix) and n in suite_marl.MARL for n in names), prefix
    for model in reproduce.SHIPPED:  # the generalisation step's models are shipped
        assert (Path(suite.__file__).parents[2] / model).exists(), model


def test_every_trained_configuration_lands_in_one_evaluate_document() -> None:
    """The evaluate steps' ``--tasks`` and ``--only`` filters (the suite's substring rule)
    split the trained configurations of the plan: each is evaluated in exactly one
    document (one that names no ``--only`` takes every configuration of its tasks)."""
    trained = [
        (n, t) for n, t in suite.PLAN if n.startswith(reproduce.TRAINED + reproduce.TRAINED_MARL)
    ]
    parser = suite.build_parser()
    documents: dict[str, list[str]] = {}
    for step in (s for s in reproduce.STEPS if s.module == "training.suite.cli"):
        args = parser.parse_args(reproduce.command(step, Path("d"), Path("r"), 2)[3:])
        if getattr(args, "command", None) != "evaluate":
            continue
        for name, task in trained:
            if task in args.tasks and selected(name, args.only):
                documents.setdefault(name, []).append(step.name)
    assert {n for n, _ in trained} == set(documents)
    assert {n: d for n, d in documents.items() if len(d) != 1} == {}
    assert documents["lagc_faults_heavy"] == ["evaluate-faults-heavy-lagc"]
    assert documents["lagc_loop_explore_obstacle_behind"] == ["evaluate-obstacle-behind-explore"]
    assert documents["lagc_loop_obstacle_behind"] == ["evaluate-obstacles"]


def test_list_prints_every_step(capsys, tmp_path: Path) -> None:
    assert reproduce.main(["--list", "--dest", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for s in reproduce.STEPS:
        assert f"# {s.name} (" in text
    assert f"> {tmp_path}/docs/results_data/ladder/tables_test.md" in text


@pytest.mark.parametrize(
    "argv, word",
    [(["--steps", "nope"], "unknown step"), (["--jobs", "0", "--list"], "--jobs must be")],
)
def test_bad_arguments_are_refused_naming_them(argv, word, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        reproduce.main(argv)
    assert e.value.code == 2 and word in capsys.readouterr().err


def test_ship_never_takes_an_ablation_or_a_marl_run(monkeypatch, tmp_path: Path) -> None:
    from training.suite import suite_report

    seen = {}
    monkeypatch.setattr(
        suite_report,
        "select_and_ship",
        lambda out, models, plan, seeds, tasks=None, keep_absent=False: seen.update(plan=plan),
    )
    monkeypatch.setattr(suite_report, "record_shipped", lambda models: None)
    assert suite.main(["ship", "--out", str(tmp_path), "--models", str(tmp_path)]) == 0
    names = [name for name, _ in seen["plan"]]
    assert names and not any(n.startswith(suite.ABLATION) for n in names)
    assert any(n.startswith(suite.ABLATION) for n, _ in suite.PLAN)  # there are some to skip
    assert not any(n in suite_marl.MARL for n in names)  # BenchMARL policies are no SB3 zips
