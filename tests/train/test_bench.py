"""``formation bench``: every section is an importable module of the installed package, the
driver runs the chosen sections and writes the report, the JSON and the docs block."""

from __future__ import annotations

import contextlib
import importlib
import json
import subprocess
from pathlib import Path

import pytest

from training import bench
from training.benchmarks import report

SINGLE = {
    "scenario": "default",
    "controller": "ppc",
    "note": None,
    "controller_dt": 0.01,
    "physics_dt": 0.005,
    "env_dt": 0.05,
    "rows": [
        {
            "path": "fast",
            "env_steps": 200,
            "wall_s": 0.3,
            "env_steps_per_s": 629.4,
            "realtime_factor": 31.47,
        }
    ],
}


def test_every_section_is_a_module_of_the_package():
    assert set(report.MODULES) == set(bench.SECTIONS) == set(report.REPORT_ORDER)
    for section in bench.SECTIONS:
        mod = report.section_module(section)
        assert mod.__name__.startswith("training.benchmarks."), mod.__name__
        assert callable(mod.run) and callable(mod.markdown), section
    for section in report.STANDALONE:
        mod = report.section_module(section)
        assert callable(mod.target_rows) and callable(mod.main), section


STANDALONE_SCRIPTS = (
    "kernel_vs_numpy",
    "profile_step",
    "reference_command_noise",
    "reference_rates",
    "sense_kernel",
    "torchrl_compare",
)
"""Modules of ``training.benchmarks`` outside ``formation bench``, run with ``python -m``."""


@pytest.mark.parametrize("name", STANDALONE_SCRIPTS)
def test_standalone_modules_take_argv_and_print_help(name, capsys):
    mod = importlib.import_module(f"training.benchmarks.{name}")
    with pytest.raises(SystemExit) as exc:
        mod.main(["--help"])
    assert exc.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("only,bad", [("single,nope", "'nope'"), ("bogus", "'bogus'"), ("", "''")])
def test_unknown_section_is_one_line_listing_the_valid_names(only, bad, capsys, monkeypatch):
    import formation_env.warmup

    def no_work(*args, **kwargs):
        raise AssertionError("the benchmarks started although --only was bad")

    monkeypatch.setattr(formation_env.warmup, "warm_up", no_work)
    assert bench.main(["--only", only]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith("formation bench: error: --only: unknown section") and bad in err
    assert ",".join(bench.SECTIONS) in err  # the valid names


def test_driver_writes_report_json_and_doc_block(tmp_path, monkeypatch, capsys):
    single = importlib.import_module("training.benchmarks.single_bench")
    vmas = importlib.import_module("training.benchmarks.vmas_compare")
    monkeypatch.setattr(single, "run", lambda quick: json.loads(json.dumps(SINGLE)))
    monkeypatch.setattr(vmas, "run", lambda quick: {"available": False, "note": "no vmas here"})
    monkeypatch.setattr("formation_env.warmup.warm_up", lambda *args: 0.0)  # no kernel loading
    doc = tmp_path / "perf.md"
    doc.write_text("# Performance\n\n<!-- bench:begin -->\nold\n<!-- bench:end -->\ntail\n")
    out = tmp_path / "bench.json"
    assert (
        bench.main(
            [
                "--quick",
                "--only",
                "single,vmas",
                "--repeats",
                "1",
                "--json",
                str(out),
                "--doc",
                str(doc),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| single default episode, real-time factor | 31.5 | >= 100 | no |" in text
    assert "| fast | 200 | 629 | 31.5 |" in text
    assert "vmas: no vmas here" in text
    res = json.loads(out.read_text())
    assert res["quick"] is True and res["command"].startswith("formation bench --quick")
    assert res["single_env_realtime_factor"] == pytest.approx(31.47)
    assert res["summary"]["targets"] == {"single_ge_100x_realtime": False}
    assert set(res["vmas"]) == {
        "available",
        "note",
        "section_wall_s",
        "load_average_end",
        "section_wall_s_repeats",
        "load_average_end_repeats",
    }
    assert res["vmas"]["available"] is False
    written = doc.read_text()
    assert written.startswith("# Performance\n\n<!-- bench:begin -->\nRun of ")
    assert "old" not in written and written.endswith("<!-- bench:end -->\ntail\n")


# --------------------------------------------------------------------------- --repeats
def test_merge_rounds_keeps_the_old_keys_as_medians_and_lists_the_rounds():
    from training.benchmarks.repeats import merge_rounds, spread

    rounds = [
        {
            "rate": 3.0,
            "n": 200,
            "path": "fast",
            "rows": [{"b": 1, "x": 1.0}],
            "samples": [[0.0, 1.0]],
        },
        {
            "rate": 1.0,
            "n": 200,
            "path": "numpy",
            "rows": [{"b": 1, "x": 5.0}],
            "samples": [[9.0, 9.0]],
            "rate_repeats": [7.0],
        },  # recomputed, not merged
        {"rate": 2.0, "n": 201, "rows": [{"b": 1, "x": 2.0}]},
    ]
    out = merge_rounds(rounds)
    assert out["rate"] == 2.0 and out["rate_repeats"] == [3.0, 1.0, 2.0]
    assert out["n"] == 200.0 and out["n_repeats"] == [200.0, 200.0, 201.0]  # ints that differ
    assert out["path"] == "fast" and out["samples"] == [[0.0, 1.0]]  # first round's
    assert out["rows"] == [{"b": 1, "x": 2.0, "x_repeats": [1.0, 5.0, 2.0]}]
    assert merge_rounds([{"n": 4}, {"n": 4}]) == {"n": 4}  # equal ints stay ints
    assert spread(out, "rate") == "2 (1 .. 3)"  # fmt_rate: 3 significant digits
    assert spread(out, "rate", ".1f") == "2.0 (1.0 .. 3.0)"
    assert spread({"rate": 2.5, "rate_repeats": [2.5]}, "rate") == "2.5"  # measured once
    assert spread({}, "missing") == "-"


def _fake_single(values):
    """A ``single`` section whose env steps/s are ``values`` round after round."""
    calls = iter(values)

    def run(quick):
        res = json.loads(json.dumps(SINGLE))
        v = next(calls)
        res["rows"][0].update(env_steps_per_s=v, realtime_factor=v / 20)
        return res

    return run


def test_repeats_report_median_and_range_and_judge_the_median(tmp_path, monkeypatch, capsys):
    single = importlib.import_module("training.benchmarks.single_bench")
    float32 = importlib.import_module("training.benchmarks.float32_bench")
    once = []
    monkeypatch.setattr(single, "run", _fake_single([1000.0, 3000.0, 2200.0]))
    monkeypatch.setattr(
        float32,
        "run",
        lambda quick: (
            once.append(1)
            or {
                "batch": 2,
                "followers": 3,
                "float64_robot_steps_per_s": 1.0,
                "float32_robot_steps_per_s": 2.0,
                "speedup": 2.0,
                "max_position_error_m": 0.0,
                "max_heading_error_rad": 0.0,
            }
        ),
    )
    monkeypatch.setattr("formation_env.warmup.warm_up", lambda *args: 0.0)
    out = tmp_path / "bench.json"
    # --quick: 3 rounds by default; float32 is measured in the first round only
    assert bench.main(["--quick", "--only", "float32,single", "--json", str(out)]) == 0
    assert len(once) == 1
    text = capsys.readouterr().out
    assert "| fast | 200 | 2200 (1000 .. 3000) | 110 (50 .. 150) |" in text
    assert "| single default episode, real-time factor | 110 (50 .. 150) | >= 100 | yes |" in text
    assert "median of 3 rounds" in text and "first round only" in text and "float32" in text
    res = json.loads(out.read_text())
    assert res["repeats"] == 3 and res["measured_once"] == ["float32"]
    assert res["single_env_steps_per_s"] == 2200.0  # the old key: the median
    assert res["single_env_steps_per_s_repeats"] == [1000.0, 3000.0, 2200.0]
    assert res["summary"]["spread"]["single_env_steps_per_s"] == [1000.0, 3000.0]
    assert res["summary"]["targets"] == {"single_ge_100x_realtime": True}  # 110 >= 100
    row = res["single"]["rows"][0]
    assert row["env_steps_per_s"] == 2200.0 and row["env_steps"] == 200
    assert len(res["single"]["section_wall_s_repeats"]) == 3
    assert res["float32"]["speedup_repeats"] == [2.0]


@pytest.mark.parametrize("value", ["0", "-2", "x", "1.5", ""])
def test_bad_repeats_is_one_line_before_any_work(value, capsys, monkeypatch):
    monkeypatch.setattr("formation_env.warmup.warm_up", _no_work)
    assert bench.main(["--repeats", value, "--only", "single"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("formation bench: error: --repeats:"), err


def _no_work(*args, **kwargs):
    raise AssertionError("the benchmarks started although the command line was bad")


# --------------------------------------------------------------------------- --against
def _worktrees():
    from training.benchmarks import against

    out = subprocess.run(
        ["git", "worktree", "list", "--porcelain"],
        capture_output=True,
        text=True,
        cwd=against.source_root(),
        check=True,
    ).stdout
    return {line.split(" ", 1)[1] for line in out.splitlines() if line.startswith("worktree ")}


def _in_git_checkout():
    from training.benchmarks import against

    try:
        against.resolve("HEAD")
    except against.AgainstError:
        return False
    return True


needs_git = pytest.mark.skipif(not _in_git_checkout(), reason="not a git checkout")


@needs_git
@pytest.mark.parametrize(
    "rev,says", [("no-such-rev-zz9", "unknown git revision"), ("-x", "expected a git revision")]
)
def test_against_unknown_revision_is_one_line_naming_it(rev, says, capsys, monkeypatch):
    from training.benchmarks import against

    monkeypatch.setattr("formation_env.warmup.warm_up", _no_work)
    monkeypatch.setattr(against, "worktree", _no_work)
    assert bench.main(["--quick", "--only", "single", f"--against={rev}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith(f"formation bench: error: --against {rev}: {says}"), err


def test_against_outside_a_git_checkout_is_one_line(tmp_path, capsys, monkeypatch):
    from training.benchmarks import against

    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    monkeypatch.setattr(against, "source_root", lambda: tmp_path)
    monkeypatch.setattr("formation_env.warmup.warm_up", _no_work)
    assert bench.main(["--only", "single", "--against", "HEAD"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith(
        f"formation bench: error: --against HEAD: {tmp_path} is not a git checkout"
    ), err


def test_probe_refuses_a_tree_whose_imports_resolve_elsewhere(tmp_path):
    from training.benchmarks import against

    # an empty folder: `training` is found in the installed (editable) tree instead
    with pytest.raises(against.AgainstError, match="imports from .* not from"):
        against.probe(tmp_path, "old", "--against X")


def test_child_command_passes_repeats_only_where_the_tree_has_it(tmp_path):
    from training.benchmarks import against

    tree = against.Tree("old", tmp_path, {}, ("single",), has_repeats=False)
    cmd = against.child_command(tree, ("single", "reset"), True, tmp_path / "r.json")
    assert cmd[1:] == [
        "-m",
        "training.bench",
        "--only",
        "single,reset",
        "--json",
        str(tmp_path / "r.json"),
        "--quick",
    ]
    tree.has_repeats = True
    assert against.child_command(tree, ("single",), False, tmp_path / "r.json")[-2:] == [
        "--repeats",
        "1",
    ]


@needs_git
def test_worktree_is_removed_when_the_run_is_interrupted(monkeypatch):
    from training.benchmarks import against

    before, seen = _worktrees(), []

    def fake_probe(root, label, option):
        seen.append(root)
        assert (root / "training" / "bench.py").is_file()
        return against.Tree(label, root, {}, ("single",), True)

    def interrupted(*args, **kwargs):
        assert {str(p) for p in seen} - before  # the worktree exists during the run
        raise KeyboardInterrupt

    monkeypatch.setattr(against, "probe", fake_probe)
    monkeypatch.setattr(against, "run_tree", interrupted)
    with pytest.raises(KeyboardInterrupt):
        bench.main(["--quick", "--only", "single", "--repeats", "1", "--against", "HEAD"])
    assert len(seen) == 2 and not seen[1].exists()  # new tree, then the worktree: gone
    assert _worktrees() == before


@needs_git
def test_against_alternates_the_trees_and_reports_old_new_and_ratio(tmp_path, monkeypatch, capsys):
    from training.benchmarks import against

    calls = []

    @contextlib.contextmanager
    def fake_worktree(plan):
        yield tmp_path

    def fake_probe(root, label, option):
        return against.Tree(label, root, {"training": str(root)}, tuple(bench.SECTIONS), True)

    def fake_run(tree, sections, quick, json_path):
        calls.append((tree.label, sections))
        rate = (100.0 if tree.label == "old" else 150.0) + len(calls)
        single = json.loads(json.dumps(SINGLE))
        single["rows"][0]["env_steps_per_s"] = rate
        res = {"single": single, "machine": {"git_commit": tree.label}}
        res["summary"] = report.summarise(res)
        return res

    monkeypatch.setattr(against, "worktree", fake_worktree)
    monkeypatch.setattr(against, "probe", fake_probe)
    monkeypatch.setattr(against, "run_tree", fake_run)
    out = tmp_path / "a.json"
    assert (
        bench.main(
            [
                "--quick",
                "--only",
                "single,memory",
                "--repeats",
                "3",
                "--against",
                "HEAD",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert [c[0] for c in calls] == ["new", "old", "old", "new", "new", "old"]
    assert [c[1] for c in calls[:2]] == [("single", "memory")] * 2  # memory: round 1 only
    assert {c[1] for c in calls[2:]} == {("single",)}
    comp = json.loads(out.read_text())["against"]
    assert comp["order"] == ["new", "old", "old", "new", "new", "old"]
    row = comp["headlines"]["single_env_steps_per_s"]
    assert row["old_repeats"] == [102.0, 103.0, 106.0] and row["old"] == 103.0
    assert row["new_repeats"] == [151.0, 154.0, 155.0] and row["new"] == 154.0
    assert row["ratio"] == pytest.approx(154.0 / 103.0)
    text = capsys.readouterr().out
    assert text.startswith("### Against `HEAD`")
    assert "| single_env_steps_per_s | 103 (102 .. 106) | 154 (151 .. 155) | 1.5 |" in text
    assert "### Single environment" in text  # the new tree's own report follows


@needs_git
def test_against_head_round_trip_through_a_real_worktree(tmp_path, monkeypatch, capsys):
    """One round of the cheapest section (reset, --quick, numpy path) in this tree and in
    a worktree of HEAD, each in a fresh interpreter."""
    from training.benchmarks import against

    monkeypatch.setenv("FORMATION_ENV_DISABLE_NUMBA", "1")  # no kernel compiling in the tree
    before = _worktrees()
    out = tmp_path / "a.json"
    assert (
        bench.main(
            [
                "--quick",
                "--only",
                "reset",
                "--repeats",
                "1",
                "--against",
                "HEAD",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert _worktrees() == before
    res = json.loads(out.read_text())
    comp = res["against"]
    old_files, new_files = comp["imports"]["old"], comp["imports"]["new"]
    root = against.source_root()
    assert all(Path(f).is_relative_to(root) for f in new_files.values() if f)
    tree = Path(old_files["training"]).parent.parent
    assert "formation-bench-against-" in str(tree) and not tree.exists()
    assert Path(old_files["formation_env"]).is_relative_to(tree)
    assert comp["old_commit"] == comp["commit"] and comp["order"] == ["new", "old"]
    row = comp["headlines"]["obstacle_reset_ms"]
    assert (
        row["old"] > 0 and row["new"] > 0 and row["ratio"] == pytest.approx(row["new"] / row["old"])
    )
    assert res["reset"]["rows"][0]["preset"] == "default"  # the new tree's section data
    assert "| obstacle_reset_ms |" in capsys.readouterr().out
