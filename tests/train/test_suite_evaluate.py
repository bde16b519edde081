"""``python -m training.suite evaluate``'s selection of configurations (``--only``)."""

from __future__ import annotations

from pathlib import Path


def test_evaluate_only_takes_the_matching_configurations_and_records_them(tmp_path, monkeypatch):
    """``only``: the plan's configurations whose name contains one of the strings are
    evaluated (the ladder always); the document records the filter."""
    from training.evaluation import evaluate as evaluation
    from training.suite import cli as suite_cli

    real = evaluation.evaluate
    seen = []

    def fake(policy, cfg, episodes, seed):  # a run's model is evaluated as the PPC
        seen.append(Path(str(policy)).parent.name if str(policy).endswith(".zip") else policy)
        return real("ppc" if str(policy).endswith(".zip") else policy, cfg, episodes, seed)

    monkeypatch.setattr(evaluation, "evaluate", fake)
    monkeypatch.setattr(suite_cli, "PLAN", (("a_default", "default"), ("b_default", "default")))
    monkeypatch.setattr(suite_cli, "SEEDS", (0,))
    monkeypatch.setattr(suite_cli, "train_info", lambda d: {"wall_clock_s": 1.0, "timesteps": 1})
    for name in ("a_default", "b_default"):
        (tmp_path / "runs" / f"{name}-s0").mkdir(parents=True)
        (tmp_path / "runs" / f"{name}-s0" / "summary.json").write_text("{}")
    cfg = tmp_path / "ladder.yaml"
    cfg.write_text("tasks: [default]\ncontrollers: [ppc]\ncalibrated: {}\n")
    kw = dict(episodes=1, ladder=cfg, models=tmp_path, tasks=["default"])
    kw["overrides"] = {"sim.duration": 0.5}
    doc = suite_cli.evaluate_suite(tmp_path / "runs", only=["b_"], **kw)
    assert doc["only"] == ["b_"] and seen == ["ppc", "b_default-s0"]
    entry = doc["tasks"]["default"]
    assert list(entry["configs"]) == ["b_default"] and "a_default-s0" not in entry["results"]
    seen.clear()
    doc = suite_cli.evaluate_suite(tmp_path / "runs", **kw)
    assert "only" not in doc and seen == ["ppc", "a_default-s0", "b_default-s0"]
    assert list(doc["tasks"]["default"]["configs"]) == ["a_default", "b_default"]
