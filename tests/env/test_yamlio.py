"""YAML from anywhere (scenario files, run configs, --set): limits before anything is
built, duplicate keys refused, and a ValueError naming the file, never a hang."""

from __future__ import annotations

import pytest

from formation_env import yamlio
from formation_env.presets import load_config


def _alias_bomb(levels: int = 9) -> str:
    text = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    for x, y in zip("abcdefghij"[: levels - 1], "bcdefghijk"[: levels - 1], strict=True):
        text += f"{y}: &{y} [" + ",".join([f"*{x}"] * 9) + "]\n"
    return text


def test_an_alias_bomb_is_refused_before_it_expands(tmp_path):
    bomb = _alias_bomb()
    assert len(bomb) < 500  # 9 ** 9 values once expanded
    with pytest.raises(ValueError, match="bomb.yaml: .*aliases are expanded"):
        yamlio.loads(bomb, "bomb.yaml")
    # also through a scenario file, hidden in the free-text description
    path = tmp_path / "scenario.yaml"
    path.write_text(
        "preset: default\ndescription: "
        + bomb.split("\n", 1)[0][3:]
        + "\n"
        + "\n".join("x" + line for line in bomb.splitlines()[1:])
        + "\n"
    )
    with pytest.raises(ValueError, match="scenario.yaml: .*aliases are expanded"):
        load_config(path)


def test_shared_aliases_within_the_limit_still_load():
    data = yamlio.loads("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\nlist: [*b, *b]\n")
    assert data["other"] == {"x": 1, "y": 3} and data["list"] == [{"x": 1, "y": 2}] * 2


def test_duplicate_keys_are_errors_with_the_line():
    with pytest.raises(ValueError, match=r"dup.yaml: not valid YAML \(line 3.*duplicate key 'a'"):
        yamlio.loads("a: 1\nb: 2\na: 3\n", "dup.yaml")
    with pytest.raises(ValueError, match="duplicate key 'k'"):
        yamlio.loads("outer:\n  k: 1\n  k: 2\n")


def test_deep_nesting_and_huge_files_are_refused():
    with pytest.raises(ValueError, match="deep.yaml: .*(nesting|deeper)"):
        yamlio.loads("[" * 100_000 + "]" * 100_000, "deep.yaml")
    with pytest.raises(ValueError, match=f"deeper than {yamlio.MAX_DEPTH}"):
        yamlio.loads("[" * (yamlio.MAX_DEPTH + 2) + "]" * (yamlio.MAX_DEPTH + 2))
    with pytest.raises(ValueError, match="big.yaml: .*characters"):
        yamlio.loads("x: " + "y" * (yamlio.MAX_BYTES + 1), "big.yaml")
    assert yamlio.loads("[" * 10 + "]" * 10) == [[[[[[[[[[]]]]]]]]]]


def test_long_flat_lists_and_wide_mappings_are_not_deep():
    """The nesting limit counts levels, not values (a list of 5000 numbers was refused as
    "nesting deeper than 64 levels")."""
    assert len(yamlio.loads("x: [" + ", ".join(["1"] * 5000) + "]")["x"]) == 5000
    assert len(yamlio.loads("x:\n" + "".join(f"  k{i}: {i}\n" for i in range(3000)))["x"]) == 3000
    depth = yamlio.MAX_DEPTH
    assert yamlio.loads("[" * depth + "]" * depth) is not None
    with pytest.raises(ValueError, match=f"deeper than {depth}"):
        yamlio.loads("[" * (depth + 1) + "]" * (depth + 1))
