"""Fuzzed files: a few hundred seeded random mutations of a saved env state (``.npz`` +
``.json``), of scenario files (YAML / JSON) and of SB3 run configs (YAML), each loaded the
way the package loads it, in subprocesses (tests/fuzz_harness.py) so that a fatal signal,
an abort or a hang is caught. Every load either succeeds (a state or scenario then also
steps) or is refused with a ValueError (``training.common.errors.UserError`` is one) whose message
names the file (a scenario refused only when it is built or reset: naming the field);
never a crash, a hang or another exception. A subprocess that dies has its unreported
cases rerun one per subprocess, naming the culprit.

Mutations: truncation, byte flips, inserted garbage (NUL, invalid UTF-8, YAML tags and
aliases, brackets), duplicated or deleted slices and keys, unknown keys, values of the
wrong type, NaN / inf, huge numbers and sizes, deep nesting; for the state also arrays of
the wrong shape or dtype, pickled object arrays, an ``.npy`` header claiming a huge shape
and a zip entry lying about its size. Deterministic (``numpy.random.default_rng(SEED)``).
What it found is kept as fixed cases in tests/project/test_fuzz_found.py.
"""

from __future__ import annotations

import copy
import importlib.util
import io
import json
import math
import os
import re
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from fuzz_cases import STATE, lie_about_size, npy_with_header, write_zip

import training
from formation_env import get_preset, state_io
from formation_env.config import to_dict
from formation_env.core import FormationSim

ROOT = Path(__file__).resolve().parents[2]  # the repository (this file is tests/project/)
HARNESS = ROOT / "tests" / "fuzz_harness.py"
SEED = 20_250_101
COUNTS = {"state": 140, "scenario": 130, "run": 130}
CASE_TIMEOUT = 60.0
"""Seconds one load may take before the harness ends itself (a hang; generous, since a
loaded 2-core machine runs the slowest legitimate case, ~3 s alone, 5-10x slower)."""
BATCH_TIMEOUT = 900.0
"""Seconds one subprocess may take for its whole batch (a backstop)."""
CONFIGS = Path(training.__file__).resolve().parent / "configs"  # the installed package
RUN_CONFIGS = sorted(p for p in (CONFIGS / "suite").glob("*.yaml") if p.name != "ladder.yaml") + [
    CONFIGS / "tiny.yaml"
]
assert len(RUN_CONFIGS) > 5, RUN_CONFIGS  # the suite's configs were found

HOSTILE: list[Any] = [
    None,
    True,
    False,
    0,
    -1,
    1,
    2**63,
    10**30,
    -(10**30),
    1e308,
    -1e308,
    math.nan,
    math.inf,
    -math.inf,
    0.5,
    "",
    "x",
    "nan",
    "1e999",
    "../../../etc/passwd",
    "/dev/zero",
    [],
    [0],
    [1, 2, 3],
    [[[]]],
    {},
    {"a": 1},
    list(range(5000)),
    "y" * 10_000,
]
NASTY = [
    b"\x00",
    b"\xff\xfe\xfd",
    b"\xc3\x28",
    b"\xef\xbb\xbf",
    b"{",
    b"}",
    b"[",
    b"]]]]",
    b"&a ",
    b"*a",
    b"*undefined",
    b"!!python/object/apply:os.system ['echo pwned']",
    b"!!binary AAAA",
    b"\t",
    b"\n- ",
    b"\n  - [",
    b"NaN",
    b"1e999",
    b": :",
    b'"',
    b"'",
    b"%YAML 1.1\n",
    b"---\n",
    b"? ",
    b"<<: *a\n",
    b"\r",
    b"\\u0000",
    b"\n...\n",
]
DUP, DEEP = "__fuzz_dup__", "__fuzz_deep__"
FIELD = re.compile(
    r"\b(model|disturbance|faults?|leader|formation|obstacles?|sensing|initial|"
    r"reward|sim|action|termination|success|observation)\b"
)
"""A scenario field (its section) named in a message."""


# ------------------------------------------------------------------- generic mutations
def mutate_bytes(rng: np.random.Generator, data: bytes) -> tuple[bytes, str]:
    """One byte-level mutation of ``data`` and its description."""
    n = max(len(data), 1)
    kind = int(rng.integers(6))
    if kind == 0:
        cut = int(rng.integers(0, n))
        return data[:cut], f"truncated at {cut}"
    if kind == 1:
        buf = bytearray(data)
        for _ in range(int(rng.integers(1, 9))):
            if buf:
                buf[int(rng.integers(len(buf)))] ^= int(rng.integers(1, 256))
        return bytes(buf), "bytes flipped"
    if kind == 2:
        at = int(rng.integers(0, n))
        junk = (
            NASTY[int(rng.integers(len(NASTY)))]
            if rng.random() < 0.6
            else rng.bytes(int(rng.integers(1, 64)))
        )
        return data[:at] + junk + data[at:], f"garbage {junk[:20]!r} at {at}"
    a = int(rng.integers(0, n))
    b = min(n, a + int(rng.integers(1, 200)))
    if kind == 3:
        return data[:b] + data[a:b] * int(rng.integers(1, 4)) + data[b:], f"[{a}:{b}] duplicated"
    if kind == 4:
        return data[:a] + data[b:], f"[{a}:{b}] deleted"
    return b"", "empty"


def tree_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys and indices) of a nested dict/list document."""
    out: list[tuple] = []
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    )
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(tree_paths(v, prefix + (k,)))
    return out


def _at(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def hostile_value(rng: np.random.Generator, old: Any) -> Any:
    """A value of the wrong type, out of range, non-finite, huge, or a near miss of ``old``."""
    if rng.random() < 0.6 or old is None:
        return copy.deepcopy(HOSTILE[int(rng.integers(len(HOSTILE)))])
    if isinstance(old, bool):
        return int(old)
    if isinstance(old, (int, float)):
        return [-old, old * 1e12, old + 0.5, str(old), [old], old * 10**20][int(rng.integers(6))]
    if isinstance(old, str):
        return [old + "x", old[::-1], old.upper(), 5, [old]][int(rng.integers(5))]
    if isinstance(old, list):
        return [old[:-1], old + old[-1:], old * 100, [old], {}][int(rng.integers(5))]
    if isinstance(old, dict):
        return [{}, list(old), {k: None for k in old}][int(rng.integers(3))]
    return None


def mutate_tree(rng: np.random.Generator, doc: Any) -> tuple[Any, str]:
    """One structural mutation of ``doc`` (a copy): a value replaced, a key or item deleted,
    an unknown key, a duplicated key (marker DUP, spelled out by :func:`spell`) or deep
    nesting (marker DEEP)."""
    doc = copy.deepcopy(doc)
    paths = tree_paths(doc)
    path = paths[int(rng.integers(len(paths)))]
    parent, key = _at(doc, path[:-1]), path[-1]
    where = ".".join(map(str, path))
    kind = int(rng.integers(10))
    if kind < 5:
        parent[key] = hostile_value(rng, parent[key])
        return doc, f"{where} = {str(parent[key])[:60]}"
    if kind < 7:
        del parent[key]
        return doc, f"{where} deleted"
    if kind == 7:
        if isinstance(parent, dict):
            parent[DUP] = key
            return doc, f"{where} duplicated"
        parent[key] = DEEP
        return doc, f"{where} nested deeply"
    if kind == 8:
        target = parent if isinstance(parent, dict) else doc
        target["fuzz_unknown"] = hostile_value(rng, None)
        return doc, f"unknown key beside {where}"
    parent[key] = DEEP
    return doc, f"{where} nested deeply"


def spell(text: str, doc: Any, rng: np.random.Generator, json_syntax: bool) -> str:
    """Replace the markers of :func:`mutate_tree` in the serialised ``text``."""
    depth = int(rng.choice([70, 300, 950, 5000] if json_syntax else [70, 300, 1200]))
    deep = "[" * depth + "]" * depth
    text = text.replace(f'"{DEEP}"' if json_syntax else DEEP, deep)
    for path in tree_paths(doc):
        if path[-1] == DUP:
            dup_key = _at(doc, path)
            if not isinstance(dup_key, str) or dup_key not in _at(doc, path[:-1]):
                continue  # mutated again since: left as an unknown key
            value = json.dumps(_at(doc, path[:-1]).get(dup_key))
            old = f'"{DUP}": "{dup_key}"' if json_syntax else f"{DUP}: {dup_key}"
            new = f"{json.dumps(dup_key)}: {value}" if json_syntax else f"{dup_key}: {value}"
            text = text.replace(old, new, 1)
    return text


def dump(doc: Any, suffix: str) -> str:
    if suffix == ".json":
        return json.dumps(doc, indent=1)
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, width=10**6)


def text_cases(
    rng: np.random.Generator, bases: list[tuple[dict, str]], folder: Path, prefix: str, count: int
) -> list[dict]:
    """``count`` mutated YAML/JSON documents of ``bases`` (document, suffix) in ``folder``."""
    folder.mkdir()
    cases = []
    for i in range(count):
        doc, suffix = bases[int(rng.integers(len(bases)))]
        path = folder / f"{prefix}{i:03d}{suffix}"
        steps = []
        if rng.random() < 0.35:
            data, what = mutate_bytes(rng, dump(doc, suffix).encode())
            steps.append(what)
        else:
            for _ in range(int(rng.integers(1, 3))):
                doc, what = mutate_tree(rng, doc)
                steps.append(what)
            data = spell(dump(doc, suffix), doc, rng, suffix == ".json").encode()
        if rng.random() < 0.03:
            data += b"# " + b"z" * (1 << 20) + b"\n"
            steps.append("padded past 1 MiB")
        path.write_bytes(data)
        cases.append({"id": path.name, "path": str(path), "what": "; ".join(steps)})
    return cases


# ---------------------------------------------------------------------- saved states
def mutate_arrays(rng: np.random.Generator, clean: dict[str, np.ndarray], npz: Path) -> str:
    """Write to ``npz`` the saved arrays with one array-level mutation; its description."""
    arrays = {k: v.copy() for k, v in clean.items()}
    keys = sorted(arrays)
    k = keys[int(rng.integers(len(keys)))]
    a = arrays[k]
    kind = int(rng.integers(11))
    if kind == 0:
        arrays[k] = np.zeros(tuple(int(d) for d in rng.integers(0, 40, rng.integers(0, 4))))
        what = f"{k} shape {arrays[k].shape}"
    elif kind == 1 and a.size and a.dtype.kind in "fiu":
        flat = a.reshape(-1).copy()
        pool = (
            [np.nan, np.inf, -np.inf, 1e308, -1e308]
            if a.dtype.kind == "f"
            else [np.iinfo(a.dtype).max, np.iinfo(a.dtype).min, -1]
        )
        flat[int(rng.integers(flat.size))] = pool[int(rng.integers(len(pool)))]
        arrays[k] = flat.reshape(a.shape)
        what = f"{k} extreme value"
    elif kind == 2:
        dtype = [
            np.float32,
            np.int32,
            np.int8,
            np.bool_,
            np.complex128,
            "<U4",
            np.uint64,
            np.float16,
        ][int(rng.integers(8))]
        with np.errstate(invalid="ignore"):  # (inf -> an integer dtype)
            arrays[k] = a.astype(dtype)
        what = f"{k} dtype {np.dtype(dtype)}"
    elif kind == 3:
        del arrays[k]
        what = f"{k} deleted"
    elif kind == 4:
        arrays[k] = a.reshape(-1)[: max(a.size - 1, 0)]
        what = f"{k} one value short"
    elif kind == 5:
        arrays[k] = np.array(a.tolist() if a.ndim else [a.item()], dtype=object)
        np.savez(npz, **arrays)  # an object array: pickled, refused by allow_pickle=False
        return f"{k} object array"
    elif kind == 6:
        arrays["fuzz/extra"] = np.zeros(3)
        arrays[k] = np.asarray(a.reshape(-1)[:1].sum() if a.size else 0, dtype=a.dtype)
        what = f"{k} 0-d, extra array"
    elif kind == 7:
        shape = [(10**12,), (2**40, 2**40), (-1, 3), (2**62,), (3, 10**9, 10**9)][
            int(rng.integers(5))
        ]
        descr = ["<f8", "<i8", "|V100000000", "<U100000000"][int(rng.integers(4))]
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        with zipfile.ZipFile(io.BytesIO(buf.getvalue())) as z:
            members = {n: z.read(n) for n in z.namelist()}
        members[f"{k}.npy"] = npy_with_header(shape, descr)
        write_zip(npz, members)
        return f"{k} header claims shape {shape} of {descr}"
    elif kind == 8:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        npz.write_bytes(lie_about_size(buf.getvalue()))
        return "zip entry claims 4 GiB"
    elif kind == 9:
        arrays[k] = np.broadcast_to(
            a.reshape(-1)[:1] if a.size else np.zeros(1), (int(rng.integers(1000, 200_000)),)
        ).astype(a.dtype)
        what = f"{k} huge {arrays[k].shape}"
    else:
        arrays[k] = np.full(a.shape, rng.uniform(-1e6, 1e6)).astype(a.dtype)
        what = f"{k} filled with junk"
    np.savez(npz, **arrays)
    return what


def state_cases(rng: np.random.Generator, folder: Path, count: int) -> list[dict]:
    sim = FormationSim(
        get_preset(STATE["preset"], **STATE["overrides"]),
        batch_size=STATE["batch_size"],
        controller=STATE["controller"],
    )
    sim.reset([3, 4])
    for _ in range(5):
        sim.step(np.zeros((2, sim.num_followers, 2)))
    npz0, js0 = state_io.save(sim, folder / "clean")
    npz_bytes, js_text = npz0.read_bytes(), js0.read_text()
    meta = json.loads(js_text)
    with np.load(npz0) as data:
        clean = {k: data[k] for k in data.files}
    cases = []
    for i in range(count):
        base = folder / f"state{i:03d}"
        npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
        npz.write_bytes(npz_bytes)
        js.write_text(js_text)
        r = rng.random()
        if r < 0.2:
            data, what = mutate_bytes(rng, npz_bytes)
            npz.write_bytes(data)
            what = f"npz {what}"
        elif r < 0.35:
            data, what = mutate_bytes(rng, js_text.encode())
            js.write_bytes(data)
            what = f"json {what}"
        elif r < 0.55:
            doc, what = mutate_tree(rng, meta)
            js.write_text(spell(json.dumps(doc), doc, rng, True))
            what = f"json {what}"
        elif r < 0.6:  # nodes of the format nested deeply (the decoder recurses)
            depth = int(rng.choice([300, 900, 3000]))
            name = sorted(meta["state"]["object"])[int(rng.integers(len(meta["state"]["object"])))]
            node = '{"dict": {"k": ' * depth + '{"value": 1}' + "}}" * depth
            js.write_text(js_text.replace(json.dumps(meta["state"]["object"][name]), node, 1))
            what = f"json state.{name} nested {depth} deep"
        else:
            what = mutate_arrays(rng, clean, npz)
        cases.append({"id": base.name, "path": str(base), "what": what})
    return cases


# ------------------------------------------------------------ scenarios and run configs
def scenario_bases() -> list[tuple[dict, str]]:
    small = {
        "preset": "faults-heavy",
        "sim": {"duration": 2.0},
        "faults": {"kind": "random", "max_bias": 2.0},
    }
    full = to_dict(get_preset("obstacles", **{"sim.duration": 2.0}))
    switch = to_dict(get_preset("formation-switch", **{"sim.duration": 2.0}))
    return [(d, s) for d in (small, full, switch) for s in (".yaml", ".json")]


def run_cases(
    rng: np.random.Generator, folder: Path, count: int, scenarios: list[dict]
) -> list[dict]:
    """Mutated run configs; some name a fuzzed scenario file or get hostile overrides."""
    bases = [(yaml.safe_load(p.read_text()), ".yaml") for p in RUN_CONFIGS]
    cases = text_cases(rng, bases, folder, "run", count)
    flat = _dotted(to_dict(get_preset("faults-heavy")))
    for case in cases[::4]:  # a quarter: the scenario side of the run config
        doc = copy.deepcopy(bases[int(rng.integers(len(bases)))][0])
        if rng.random() < 0.5:
            pick = scenarios[int(rng.integers(len(scenarios)))]
            doc["env"]["scenario"] = pick["path"]
            case["what"] = f"env.scenario = fuzzed {pick['id']} ({pick['what']})"
        else:
            key = flat[int(rng.integers(len(flat)))]
            value = hostile_value(rng, None)
            doc["env"]["scenario_overrides"] = {
                **doc["env"].get("scenario_overrides", {}),
                key: value,
            }
            case["what"] = f"env.scenario_overrides {key} = {str(value)[:60]}"
        Path(case["path"]).write_text(dump(doc, ".yaml"))
    return cases


def _dotted(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(_dotted(v, f"{prefix}{k}."))
        else:
            out.append(f"{prefix}{k}")
    return out


# -------------------------------------------------------------------------- running
def _start(kind: str, cases: list[dict], folder: Path, tag: str) -> subprocess.Popen:
    manifest = folder / f"manifest-{kind}-{tag}.json"
    manifest.write_text(
        json.dumps({"kind": kind, "cases": cases, "case_timeout": CASE_TIMEOUT, **STATE})
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        ),
    }
    return subprocess.Popen(
        [sys.executable, str(HARNESS), str(manifest)],
        cwd=folder,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc: subprocess.Popen, timeout: float) -> tuple[dict[str, dict], str]:
    """(results by case id, how the process ended: '' when it exited normally)."""
    try:
        out, err = proc.communicate(timeout=timeout)
        ended = ""
        if proc.returncode < 0:
            ended = f"killed by signal {-proc.returncode}"
        elif proc.returncode != 0:
            ended = (
                "hung (faulthandler timeout)"
                if "Timeout (" in err
                else f"exit code {proc.returncode}"
            )
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        ended = f"timed out after {timeout:.0f} s"
    results = {}
    for line in out.splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and "id" in row:
            results[row["id"]] = row
    return results, ended + (f"\n{err[-3000:]}" if ended else "")


def _culprits(kind: str, cases: list[dict], folder: Path) -> list[str]:
    """Each unreported case alone in its own subprocess (the first few): which one dies."""
    lines = []
    for case in cases[:4]:
        results, ended = _finish(_start(kind, [case], folder, case["id"]), CASE_TIMEOUT + 30)
        row = results.get(case["id"])
        lines.append(
            f"  {case['id']} ({case['what']}): "
            + (ended if ended else json.dumps(row)[:500] if row else "no result")
        )
    return lines


def _problems(case: dict, row: dict) -> str | None:
    """What is wrong with a case's outcome: an unexpected exception; a refusal while
    loading that does not name the file, or one while running what was loaded that names
    no field of the scenario."""
    name = Path(case["path"]).name
    if row["status"] == "unexpected":
        return f"{row['type']} ({row['stage']}): {row['message'][:300]}\n{row['traceback'][-1500:]}"
    if row["status"] == "error" and row["stage"] == "load" and name not in row["message"]:
        return f"message does not name {name}: {row['message'][:300]!r}"
    if row["status"] == "error" and row["stage"] == "use" and not FIELD.search(row["message"]):
        return f"refused when run, naming no field: {row['message'][:300]!r}"
    return None


def test_fuzzed_files_are_loaded_or_refused_naming_the_file(tmp_path):
    """Every mutated state, scenario file and run config loads (and steps) or is refused
    with a ValueError naming the file (or, once loaded, the field): no signal, no hang, no
    other exception."""
    pytest.importorskip("baselines")
    start = time.monotonic()
    rng = np.random.default_rng(SEED)
    (tmp_path / "state").mkdir()
    batches = {"state": state_cases(rng, tmp_path / "state", COUNTS["state"])}
    batches["scenario"] = text_cases(
        rng, scenario_bases(), tmp_path / "scenario", "scenario", COUNTS["scenario"]
    )
    run_cases_built = run_cases(rng, tmp_path / "run", COUNTS["run"], batches["scenario"])
    if importlib.util.find_spec("stable_baselines3") is not None:  # run configs need train
        batches["run"] = run_cases_built
    procs = {kind: _start(kind, cases, tmp_path, "all") for kind, cases in batches.items()}
    failures: list[str] = []
    tally: dict[str, dict[str, int]] = {}
    try:
        for kind, proc in procs.items():
            cases = batches[kind]
            results, ended = _finish(proc, BATCH_TIMEOUT)
            missing = [c for c in cases if c["id"] not in results]
            if ended or missing:
                failures.append(
                    f"{kind}: the subprocess {ended or 'ended early'}; "
                    f"{len(missing)} cases unreported; alone:\n"
                    + "\n".join(_culprits(kind, missing, tmp_path))
                )
            counts = tally.setdefault(kind, {"ok": 0, "error": 0, "unexpected": 0})
            for case in cases:
                row = results.get(case["id"])
                if row is None:
                    continue
                counts[row["status"]] += 1
                problem = _problems(case, row)
                if problem:
                    failures.append(f"{kind} {case['id']} ({case['what']}): {problem}")
    finally:
        for proc in procs.values():  # only ours, and only if the loop above was cut short
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert not failures, "\n".join(failures[:40]) + f"\n({len(failures)} failures; {tally})"
    for kind, counts in tally.items():  # the mutations themselves: most refused, some load
        assert counts["error"] >= COUNTS[kind] // 3 and counts["ok"] >= 1, (kind, counts)
    files = sum(len(c) for c in batches.values())
    print(f"fuzzed {files} files in {time.monotonic() - start:.1f} s: {tally}")
