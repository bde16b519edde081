"""``formation bench``: every section is an importable module of the installed package, the
driver runs the chosen sections and writes the report, the JSON and the docs block."""

from __future__ import annotations

import importlib
import json

import pytest

from training import bench
from training.benchmarks import report

SINGLE = {"scenario": "default", "controller": "ppc", "note": None, "controller_dt": 0.01,
          "physics_dt": 0.005, "env_dt": 0.05,
          "rows": [{"path": "fast", "env_steps": 200, "wall_s": 0.3, "env_steps_per_s": 629.4,
                    "realtime_factor": 31.47}]}


def test_every_section_is_a_module_of_the_package():
    assert set(report.MODULES) == set(bench.SECTIONS) == set(report.REPORT_ORDER)
    for section in bench.SECTIONS:
        mod = report.section_module(section)
        assert mod.__name__.startswith("training.benchmarks."), mod.__name__
        assert callable(mod.run) and callable(mod.markdown), section
    for section in report.STANDALONE:
        mod = report.section_module(section)
        assert callable(mod.target_rows) and callable(mod.main), section


@pytest.mark.parametrize("only,bad", [("single,nope", "'nope'"), ("bogus", "'bogus'"),
                                      ("", "''")])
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
    assert bench.main(["--quick", "--only", "single,vmas", "--json", str(out),
                       "--doc", str(doc)]) == 0
    text = capsys.readouterr().out
    assert "| single default episode, real-time factor | 31.5 | >= 100 | no |" in text
    assert "| fast | 200 | 629 | 31.5 |" in text
    assert "vmas: no vmas here" in text
    res = json.loads(out.read_text())
    assert res["quick"] is True and res["command"].startswith("formation bench --quick")
    assert res["single_env_realtime_factor"] == pytest.approx(31.47)
    assert res["summary"]["targets"] == {"single_ge_100x_realtime": False}
    assert set(res["vmas"]) == {"available", "note", "section_wall_s", "load_average_end"}
    assert res["vmas"]["available"] is False
    written = doc.read_text()
    assert written.startswith("# Performance\n\n<!-- bench:begin -->\nRun of ")
    assert "old" not in written and written.endswith("<!-- bench:end -->\ntail\n")
