"""Markdown tables of a sensitivity run (:mod:`training.studies.sensitivity`), as pasted into
docs/sensitivity.md. Input: the JSON-safe results document."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

OBJECTIVES = (
    "objectives (1)-(3): every edge connected at every sub-step, no pair closer "
    "than R_m, every |z| < 1, no obstacle collision"
)


def _num(x: Any, digits: int = 2) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if abs(x) >= 1000:
        return f"{x:.3g}"
    return f"{x:.{digits}f}"


def _zmax(res: Mapping[str, Any]) -> str:
    mz = res.get("max_abs_z")
    return "-" if not mz else _num(max(mz.values()))


def _events(res: Mapping[str, Any]) -> str:
    """``ok/n (c x, r y, o z, f w)``: episodes that hold; disconnected, robot, obstacle,
    funnel events."""
    n = res["episodes"]
    fv = res["funnel_violation"]
    return (
        f"{res['episodes_ok']}/{n} (d {n - res['connected']}, r {res['robot_collision']},"
        f" o {res['obstacle_collision']}, f {'-' if fv is None else fv})"
    )


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)]


def axes_tables(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out: list[str] = []
    names = list(dict.fromkeys(r["axis"] for r in rows))
    for name in names:
        sel = [r for r in rows if r["axis"] == name]
        unit = f" [{sel[0]['unit']}]" if sel[0]["unit"] else ""
        out += [f"**{name}** (`{sel[0]['key']}`, default {sel[0]['default']})", ""]
        body = []
        for r in sel:
            res = r["result"]
            value = f"{r['value']:g}" + (" (default)" if r["value"] == r["default"] else "")
            body.append(
                [
                    value,
                    r["scene"],
                    _events(res),
                    _zmax(res),
                    _num(res["min_clearance"]),
                    _num(res["min_pair_distance"]),
                    _num(res["distance_error_rms"], 3),
                    _num(res["torque_variation"], 1),
                    _num(res["tv_start"], 1),
                ]
            )
        out += _table(
            [
                f"value{unit}",
                "scene",
                "episodes ok (d, r, o, f)",
                "max abs z",
                "min clearance [m]",
                "min pair distance [m]",
                "e_d RMS [m]",
                "TV [N m/s]",
                "TV 0-5 s [N m/s]",
            ],
            body,
        ) + [""]
    return out


def map_tables(maps: Sequence[Mapping[str, Any]]) -> list[str]:
    out: list[str] = []
    for m in maps:
        xu = f" [{m['x_unit']}]" if m["x_unit"] else ""
        yu = f" [{m['y_unit']}]" if m["y_unit"] else ""
        out += [
            f"**{m['map']}** (scene `{m['scene']}`; episodes that hold / episodes; `*` = default)",
            "",
        ]
        header = [f"{m['y']}{yu} \\ {m['x']}{xu}"] + [
            f"{x:g}" + ("*" if x == m["x_default"] else "") for x in m["x_values"]
        ]
        body = []
        for y, row in zip(m["y_values"], m["cells"], strict=True):
            body.append(
                [f"{y:g}" + ("*" if y == m["y_default"] else "")]
                + [f"{c['episodes_ok']}/{c['episodes']}" for c in row]
            )
        out += _table(header, body) + [""]
    return out


def tuning_tables(t: Mapping[str, Any]) -> list[str]:
    cands = t["candidates"]
    header = ["region cell"] + [f"`{c['name']}`" for c in cands]
    body = []
    for i, label in enumerate(t["region"]):
        body.append(
            [label]
            + [
                f"{c['cells'][i]['result']['episodes_ok']}/{c['cells'][i]['result']['episodes']}"
                + ("" if c["cells"][i]["result"]["holds"] else " x")
                for c in cands
            ]
        )
    body.append(
        ["**cells that hold**"] + [f"**{c['cells_held']}/{len(t['region'])}**" for c in cands]
    )
    body.append(["episodes that hold"] + [str(c["episodes_ok"]) for c in cands])
    out = [f"Episodes that hold ({OBJECTIVES}) per region cell; `x` = the cell does not hold.", ""]
    out += _table(header, body)
    out += [
        "",
        f"Ranking: {', '.join('`' + n + '`' for n in t['ranking'])}. Recommended: "
        f"`{t['recommended']}` ({t['recommended_cells_held']}/{len(t['region'])} "
        f"cells); today's default holds {t['default_cells_held']}/"
        f"{len(t['region'])}" + (" (it is among the widest)." if t["default_is_widest"] else "."),
        "",
    ]
    return out


def transient_tables(tr: Mapping[str, Any]) -> list[str]:
    body = []
    for c in tr["cells"]:
        r = c["result"]
        rev = r.get("reversal_share") or {}
        body.append(
            [
                f"`{c['name']}`",
                f"{1000 * c['period']:g}",
                _num(r["tv_start"], 1),
                _num(r["tv_start_worst_wheel"], 1),
                _num(r["tv_late"], 2),
                " / ".join(_num(v, 3) for v in rev.values()) or "-",
                _num(r["torque_variation"], 2),
                _num(r["peak_torque"], 1),
                _events(r),
                _zmax(r),
                _num(r["distance_error_rms"], 4),
                _num(r["bearing_error_rms"], 4),
            ]
        )
    out = _table(
        [
            "controller",
            "period [ms]",
            "TV 0-5 s [N m/s]",
            "worst wheel 0-5 s",
            "TV 10 s-end",
            "reversal share 0-5 s / 10 s-end",
            "TV whole episode",
            "peak [N m]",
            "episodes ok (d, r, o, f)",
            "max abs z",
            "e_d RMS [m]",
            "e_psi RMS [rad]",
        ],
        body,
    ) + [""]
    body = []
    for chk in tr["checks"]:
        for name, r in chk["results"].items():
            pair = chk["paired"].get(name)
            change = (
                "-"
                if pair is None
                else ", ".join(
                    f"{k.split('_')[0]} -{v['removed']}/+{v['introduced']}" for k, v in pair.items()
                )
            )
            body.append(
                [
                    chk["preset"],
                    f"`{name}`",
                    _events(r),
                    change,
                    _zmax(r),
                    _num(r["min_clearance"]),
                    _num(r["distance_error_rms"], 4),
                    _num(r["torque_variation"], 2),
                    _num(r["tv_start"], 1),
                ]
            )
    out += [
        "The remedy against the PPC on further presets (same seeds; removed / introduced "
        "episodes per event):",
        "",
    ]
    out += _table(
        [
            "preset",
            "controller",
            "episodes ok (d, r, o, f)",
            "vs the first row: removed/introduced",
            "max abs z",
            "min clearance [m]",
            "e_d RMS [m]",
            "TV [N m/s]",
            "TV 0-5 s [N m/s]",
        ],
        body,
    ) + [""]
    return out


def depth_tables(dp: Mapping[str, Any]) -> list[str]:
    names = list(dict.fromkeys(r["name"] for r in dp["rows"]))
    header = ["depth (chain of n)"] + [f"`{n}`" for n in names]
    body = []
    for d in dp["depths"]:
        row = [str(d)]
        for n in names:
            r = next(x["result"] for x in dp["rows"] if x["name"] == n and x["depth"] == d)
            row.append(f"{_events(r)}, z {_zmax(r)}, e_psi {_num(r['bearing_error_rms'], 3)}")
        body.append(row)
    body.append(
        ["**deepest chain with 100 % connected (all shallower too)**"]
        + [f"**{dp['limits'][n]['connected']}**" for n in names]
    )
    body.append(
        ["deepest chain where (1)-(3) hold"] + [str(dp["limits"][n]["holds"]) for n in names]
    )
    out = _table(header, body) + [""]
    header = ["depth_relax \\ chain of n"] + [str(d) for d in dp["depths"]]
    body = [
        [f"{k:g}"] + [f"{c['episodes_ok']}/{c['episodes']}" for c in row]
        for k, row in zip(dp["relax_values"], dp["relax"], strict=True)
    ]
    out += (
        [
            "`ppc-deep` with `depth_relax` swept (episodes that hold / episodes; 0 is its "
            "smooth start alone):",
            "",
        ]
        + _table(header, body)
        + [""]
    )
    if dp.get("beyond"):
        body = [
            [
                f"`{x['name']}`",
                str(x["depth"]),
                _events(x["result"]),
                _zmax(x["result"]),
                _num(x["result"]["distance_error_rms"], 3),
                _num(x["result"]["bearing_error_rms"], 3),
            ]
            for x in dp["beyond"]
        ]
        out += (
            ["Longer chains:", ""]
            + _table(
                [
                    "controller",
                    "chain of n",
                    "episodes ok (d, r, o, f)",
                    "max abs z",
                    "e_d RMS [m]",
                    "e_psi RMS [rad]",
                ],
                body,
            )
            + [""]
        )
    if dp["large"]:
        body = [
            [
                f"`{x['name']}`",
                _events(x["result"]),
                _zmax(x["result"]),
                _num(x["result"]["distance_error_rms"], 3),
                _num(x["result"]["bearing_error_rms"], 3),
                _num(x["result"]["torque_variation"], 1),
            ]
            for x in dp["large"]
        ]
        out += (
            ["Preset `large` (16 followers, two chains of 8 at +-pi/4):", ""]
            + _table(
                [
                    "controller",
                    "episodes ok (d, r, o, f)",
                    "max abs z",
                    "e_d RMS [m]",
                    "e_psi RMS [rad]",
                    "TV [N m/s]",
                ],
                body,
            )
            + [""]
        )
    return out


def tables_markdown(doc: Mapping[str, Any]) -> str:
    """Every table of the run, with a header naming the command and the seeds."""
    out = [
        f"Produced by `{doc['command']}` (git {doc['git_commit']}, formation_env "
        f"{doc['version']}); episode k of every cell uses seed {doc['seed']} + k; "
        f"{doc['episodes']} episodes per cell ({doc['map_episodes']} in the maps, the "
        f"region and the relaxation sweep); wall time {doc['wall_time_s']:.0f} s for "
        f"{doc['cells']} cells. `episodes ok (d, r, o, f)`: episodes where {OBJECTIVES}; "
        "in brackets the episodes with a disconnected edge, a robot-robot collision, an "
        "obstacle collision, a funnel violation.",
        "",
    ]
    if "axes" in doc:
        out += ["## One knob at a time", ""] + axes_tables(doc["axes"])
    if "maps" in doc:
        out += ["## Maps", ""] + map_tables(doc["maps"])
    if "tuning" in doc:
        out += ["## Tuning over the region", ""] + tuning_tables(doc["tuning"])
    if "transient" in doc:
        out += ["## Start transient", ""] + transient_tables(doc["transient"])
    if "depth" in doc:
        out += ["## Tree depth", ""] + depth_tables(doc["depth"])
    return "\n".join(out) + "\n"


__all__ = ["tables_markdown"]
