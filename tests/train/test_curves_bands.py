"""Seed bands of the learning-curve plotter (training/learning/curves.py): grouping of
``<config>-s<seed>`` runs, the mean / min / max band on a common grid of environment
steps, and plotting with ``bands=True``. Runs are synthetic ``load_run``-shaped dicts (and
monitor CSVs for the CLI), so nothing here needs TensorBoard or a training run."""

from __future__ import annotations

import numpy as np
import pytest

from training.learning import curves

TAG = "formation/abs_distance_error"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(name, scalars, followers=1, boundaries=()):
    """A dict shaped like ``curves.load_run``'s result."""
    return {
        "name": name,
        "followers": followers,
        "segments": [],
        "boundaries": list(boundaries),
        "path": f"/runs/{name}",
        "scalars": {
            t: (np.asarray(s, dtype=np.int64), np.asarray(v, dtype=float))
            for t, (s, v) in scalars.items()
        },
    }


def test_group_by_config_strips_only_a_trailing_seed_suffix():
    names = [
        "ref_faults_heavy-s0",
        "res_faults_heavy-s0",
        "ref_faults_heavy-s12",
        "a-s1-b",
        "x-s0-s1",
        "pure-s",
        "plain",
        "cfg-seed1",
        "x-s0-s7",
    ]
    runs = [run(n, {TAG: ([1], [0.0])}) for n in names]
    groups = curves.group_by_config(runs)
    assert list(groups) == [
        "ref_faults_heavy",
        "res_faults_heavy",
        "a-s1-b",
        "x-s0",
        "pure-s",
        "plain",
        "cfg-seed1",
    ]
    members = {k: [r["name"] for r in v] for k, v in groups.items()}
    assert members["ref_faults_heavy"] == ["ref_faults_heavy-s0", "ref_faults_heavy-s12"]
    assert members["x-s0"] == ["x-s0-s1", "x-s0-s7"]
    assert members["a-s1-b"] == ["a-s1-b"]
    assert members["plain"] == ["plain"]


def test_unsuffixed_run_never_joins_a_seed_group():
    runs = [
        run("cfg", {TAG: ([1], [0.0])}),
        run("cfg-s0", {TAG: ([1], [0.0])}),
        run("cfg-s1", {TAG: ([1], [0.0])}),
        run("solo", {TAG: ([1], [0.0])}),
        run("solo", {TAG: ([1], [0.0])}),
    ]
    groups = curves.group_by_config(runs)
    sizes = {k: len(v) for k, v in groups.items()}
    assert sizes["cfg"] == 2 and [r["name"] for r in groups["cfg"]] == ["cfg-s0", "cfg-s1"]
    assert sorted(sizes.values()) == [1, 1, 1, 2]
    assert sum(sizes.values()) == len(runs)


def test_band_on_differing_grids_and_followers():
    # A: env steps 0, 10, 20 (1 follower). B: SB3 steps 15, 45, 75 with 3 followers ->
    # env steps 5, 15, 25. Common range [5, 20]; grid 5, 10, 15, 20.
    a = run("c-s0", {TAG: ([0, 10, 20], [0.0, 10.0, 20.0])}, followers=1)
    b = run("c-s1", {TAG: ([15, 45, 75], [1.0, 1.0, 4.0])}, followers=3)
    other = run("c-s2", {"rollout/ep_rew_mean": ([0, 100], [0.0, 1.0])})  # lacks TAG
    x, mean, low, high, n = curves.band([a, b, other], TAG, points=4)
    # A on the grid: 5, 10, 15, 20; B: 1, 1, 1, 1 + 3 * (20 - 15) / (25 - 15) = 2.5
    np.testing.assert_allclose(x, [5.0, 10.0, 15.0, 20.0])
    np.testing.assert_allclose(mean, [3.0, 5.5, 8.0, 11.25])
    np.testing.assert_allclose(low, [1.0, 1.0, 1.0, 2.5])
    np.testing.assert_allclose(high, [5.0, 10.0, 15.0, 20.0])
    assert n == 2
    assert x.shape == mean.shape == low.shape == high.shape == (4,)


def test_band_default_grid_spans_the_common_range():
    a = run("c-s0", {TAG: ([100, 200, 900], [1.0, 2.0, 3.0])})
    b = run("c-s1", {TAG: ([300, 600, 1200], [3.0, 2.0, 1.0])}, followers=1)
    x, mean, low, high, n = curves.band([a, b], TAG)
    assert len(x) == 200 and x[0] == 300.0 and x[-1] == 900.0
    assert np.all(low <= mean) and np.all(mean <= high) and n == 2


def test_band_errors_name_the_tag():
    a = run("c-s0", {TAG: ([0, 10], [0.0, 1.0])})
    b = run("c-s1", {TAG: ([20, 30], [0.0, 1.0])})
    with pytest.raises(ValueError, match=TAG):  # 10 < 20: no common range
        curves.band([a, b], TAG)
    touching = run("c-s2", {TAG: ([10, 30], [0.0, 1.0])})
    with pytest.raises(ValueError, match=TAG):  # a single common step is no range
        curves.band([a, touching], TAG)
    with pytest.raises(ValueError, match="train/std"):
        curves.band([a, b], "train/std")
    with pytest.raises(ValueError, match="train/std"):
        curves.band([], "train/std")


def _labels(fig):
    return fig.axes[0].get_legend_handles_labels()[1]


def _seeds():
    steps = np.arange(1, 11) * 30
    s0 = run("cfg-s0", {TAG: (steps, np.linspace(1.0, 0.1, 10))}, followers=3)
    s1 = run("cfg-s1", {TAG: (steps[:8], np.linspace(1.2, 0.3, 8))}, followers=3, boundaries=[120])
    single = run("other-s0", {TAG: (steps, np.full(10, 0.5))}, followers=3)
    return [s0, s1, single]


def test_figure_with_bands_draws_mean_band_and_plain_single_run():
    fig = curves.build_figure(_seeds(), tags=[TAG], bands=True)
    ax = fig.axes[0]
    assert _labels(fig) == ["cfg (n=2 seeds)", "other-s0 (3 followers/env)"]
    assert len(ax.collections) == 1  # one shaded band, none for the single run
    mean_line = ax.get_lines()[0]
    x, mean, *_ = curves.band(_seeds()[:2], TAG)
    np.testing.assert_allclose(mean_line.get_xdata(), x / 1e6)
    np.testing.assert_allclose(mean_line.get_ydata(), mean)
    # the band ends where the shorter seed ends: 8 * 30 SB3 steps / 3 followers
    assert mean_line.get_xdata()[-1] == pytest.approx(80 / 1e6)


def test_figure_default_is_one_line_per_run():
    fig = curves.build_figure(_seeds(), tags=[TAG])
    assert _labels(fig) == [f"{n} (3 followers/env)" for n in ("cfg-s0", "cfg-s1", "other-s0")]
    assert len(fig.axes[0].collections) == 0


def test_plot_runs_with_bands_writes_png(tmp_path):
    out = curves.plot_runs(
        _seeds(), tmp_path / "sub" / "bands.png", tags=[TAG], bands=True, smooth=3
    )
    assert out == tmp_path / "sub" / "bands.png"
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    plain = curves.plot_runs(_seeds(), tmp_path / "plain.png", tags=[TAG])
    assert plain.read_bytes() != data


def test_cli_bands_from_monitor_csvs(tmp_path, capsys, monkeypatch):
    dirs = []
    for seed, lengths in enumerate(([10, 10, 10, 10], [5, 15, 20])):
        d = tmp_path / f"mon-s{seed}"
        d.mkdir()
        rows = [f"{float(i)},{n},{0.1 * (i + 1)}" for i, n in enumerate(lengths)]
        (d / "0.monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + "\n".join(rows) + "\n")
        dirs.append(str(d))
    calls = []
    real_band = curves.band

    def spy(runs, tag, *args, **kwargs):
        result = real_band(runs, tag, *args, **kwargs)
        calls.append((tag, result[4], result[0][0], result[0][-1]))
        return result

    monkeypatch.setattr(curves, "band", spy)
    out = tmp_path / "cli.png"
    assert curves.main([*dirs, "--bands", "--out", str(out)]) == 0
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert f"wrote {out}" in capsys.readouterr().out
    # monitor steps: s0 10, 20, 30, 40; s1 5, 20, 40 -> common range [10, 40]
    assert ("monitor/episode_return", 2, 10.0, 40.0) in calls
    calls.clear()
    assert curves.main([*dirs, "--out", str(tmp_path / "plain.png")]) == 0
    assert calls == []
