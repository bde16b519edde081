"""``formation demo --readme DIR``: one command writes exactly the README's images (the
episode animation and the funnel figure) under fixed names."""

from __future__ import annotations

import pytest

from training import cli


def test_readme_option_is_parsed():
    args = cli.build_parser().parse_args(["demo", "--readme", "docs/figures"])
    assert args.readme == "docs/figures"
    assert cli.build_parser().parse_args(["demo"]).readme is None
    assert cli.README_FIGURES == ("readme_episode.gif", "readme_funnels.png")


def test_readme_writes_exactly_the_two_images(tmp_path, capsys):
    image = pytest.importorskip("PIL.Image")
    out = tmp_path / "figures"
    argv = ["demo", "--readme", str(out), "--episodes", "1", "--duration", "2", "--no-progress"]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted(cli.README_FIGURES)
    assert not (tmp_path / "demo_out").exists()
    gif_path, png_path = (out / name for name in cli.README_FIGURES)
    assert str(gif_path) in printed and str(png_path) in printed
    with image.open(gif_path) as gif:
        assert gif.format == "GIF" and gif.size == (560, 300)
        assert 1 < gif.n_frames <= 81
    with image.open(png_path) as png:
        assert png.format == "PNG"
        png.load()


def test_readme_no_gif_writes_the_funnels_only(tmp_path):
    out = tmp_path / "figures"
    argv = ["demo", "--readme", str(out), "--episodes", "1", "--duration", "1", "--no-progress"]
    assert cli.main([*argv, "--no-gif"]) == 0
    assert [p.name for p in out.iterdir()] == ["readme_funnels.png"]
