"""The adapters' fast step path returns exactly what the straightforward construction
returns: every info key, its Python type, dtype, shape and bits (PettingZoo and
Gymnasium), and the PettingZoo action rule (clip finite values, reject NaN, inf and
non-numeric values naming the agent) accepts, clips and rejects exactly as a per-agent
loop does, with the same message.

The reference below is written out element by element from the StepOutput and the
simulator's state, as ``adapters/info.py`` did before it converted whole arrays at once.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest
from conftest import SHORT, TestController

import formation_env
from formation_env.adapters.gymnasium_env import FormationTrackingEnv
from formation_env.adapters.info import step_infos
from formation_env.core import FormationSim, StepOutput
from formation_env.geometry import wrap_angle

F = 3


# ----------------------------------------------------------------------------- reference
def _ref_pose(p: np.ndarray) -> np.ndarray:
    return np.array([p[0], p[1], wrap_angle(p[2])])


def reference_step_infos(sim: FormationSim, out: StepOutput, b: int = 0) -> dict[str, Any]:
    st = sim.state
    assert st is not None
    poses, vel = sim.robot_arrays()
    infos = {}
    for k in range(sim.num_followers):
        p = int(sim.parents[k])
        eff, bias = out.fault_effectiveness[b, k], out.fault_bias[b, k]
        infos[f"follower_{k}"] = {
            "pose": _ref_pose(poses[b, k + 1]),
            "velocity": vel[b, k + 1].copy(),
            "leader": p,
            "leader_pose": _ref_pose(poses[b, p]),
            "distance": float(out.distance[b, k]),
            "bearing": float(out.bearing[b, k]),
            "distance_error": float(out.distance_error[b, k]),
            "bearing_error": float(out.bearing_error[b, k]),
            "connected": bool(out.connected[b, k]),
            "collision": bool(out.collision[b, k]),
            "obstacle_collision": bool(out.obstacle_collision[b, k]),
            "obstacle_clearance": float(out.obstacle_clearance[b, k]),
            "fault_active": bool(np.any(eff < 1.0) or np.any(bias != 0.0)),
            "fault_effectiveness": eff.copy(),
            "fault_bias": bias.copy(),
            "cost": float(out.cost[b, k]),
            "algebraic_connectivity": float(out.algebraic_connectivity[b]),
            "funnel_violation": bool(out.funnel_violation[b, k]),
            "diverged": bool(out.diverged[b]),
            "inner_torque": st.inner_torque[b, k].copy(),
            "commanded_torque": st.commanded_torque[b, k].copy(),
            "applied_torque": st.applied_torque[b, k].copy(),
            "time": float(st.time[b]),
        }
    return infos


def reference_action_array(agents: list[str], actions: dict) -> np.ndarray:
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict agent -> action; got {type(actions).__name__}")
    unknown = set(actions) - set(agents)
    if unknown:
        raise ValueError(
            f"actions for unknown or finished agents {sorted(unknown)}; live agents are {agents}"
        )
    missing = [a for a in agents if a not in actions]
    if missing:
        raise ValueError(f"actions missing for agents {missing}")
    arr = np.zeros((1, len(agents), 2))
    for k, a in enumerate(agents):
        try:
            raw = np.asarray(actions[a])
        except ValueError:
            raw = np.asarray(None)
        if raw.dtype.kind not in "biuf":
            raise ValueError(
                f"action of {a} must be numeric (two wheel torques in [-1, 1]); got {actions[a]!r}"
            )
        val = raw.astype(np.float64)
        if val.shape != (2,):
            raise ValueError(f"action of {a} must have shape (2,); got {val.shape}")
        if not np.all(np.isfinite(val)):
            raise ValueError(f"action of {a} must be finite (no NaN or inf); got {val}")
        arr[0, k] = np.clip(val, -1.0, 1.0)
    return arr


# ----------------------------------------------------------------------------- comparison
def assert_identical(got: Any, ref: Any, where: str = "") -> None:
    """Same type, and for floats and arrays the same bits (-0.0, NaN and inf included)."""
    assert type(got) is type(ref), f"{where}: {type(got).__name__} != {type(ref).__name__}"
    if isinstance(ref, dict):
        assert list(got) == list(ref), f"{where}: keys {list(got)} != {list(ref)}"
        for key in ref:
            assert_identical(got[key], ref[key], f"{where}[{key!r}]")
    elif isinstance(ref, np.ndarray):
        assert (got.dtype, got.shape) == (ref.dtype, ref.shape), where
        assert got.tobytes() == ref.tobytes(), f"{where}: {got!r} != {ref!r}"
    elif isinstance(ref, float):
        assert repr(got) == repr(ref) and math.copysign(1, got) == math.copysign(1, ref), (
            f"{where}: {got!r} != {ref!r}"
        )
    else:
        assert got == ref, f"{where}: {got!r} != {ref!r}"


def assert_arrays_own_their_memory(
    infos: dict[str, Any], sim: FormationSim, out: StepOutput
) -> None:
    """No info array aliases another info array, the StepOutput or the simulator's state."""
    arrays = [
        (f"{a}.{k}", v)
        for a, info in infos.items()
        for k, v in info.items()
        if isinstance(v, np.ndarray)
    ]
    for (na, a), (nb, b) in itertools.combinations(arrays, 2):
        assert not np.shares_memory(a, b), f"{na} shares memory with {nb}"
    st = sim.state
    assert st is not None
    others = [
        st.followers,
        st.leader_pose,
        st.inner_torque,
        st.commanded_torque,
        st.applied_torque,
        st.time,
        *(v for v in vars(out).values() if isinstance(v, np.ndarray)),
    ]
    for name, a in arrays:
        assert not any(np.shares_memory(a, o) for o in others), f"{name} aliases sim or out"


class Recorder:
    """Wraps ``sim.step`` to keep the last StepOutput."""

    def __init__(self, sim: FormationSim) -> None:
        self.step, self.last = sim.step, None
        sim.step = self  # type: ignore[method-assign]

    def __call__(self, action: Any, checked: bool = False) -> StepOutput:
        self.last = self.step(action, checked=checked)
        return self.last


CASES = {
    # random faults + obstacles: fault_active flips, clearances and obstacle hits
    "faults-heavy": ("faults-heavy", {}),
    # a circling leader: headings leave (-pi, pi], so the poses' wrap matters
    "circle": ("default", {"leader.kind": "circle", "leader.turn_rate": 0.6}),
    # torque mode with no inner loop (zero inner torque, no funnel flag)
    "torque": ("obstacles", {"action.mode": "torque"}),
}


def _actions(rng: np.random.Generator, agents: list[str]) -> dict[str, np.ndarray]:
    return {a: rng.uniform(-1.0, 1.0, 2) for a in agents}


# ----------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("case", sorted(CASES))
def test_pettingzoo_step_matches_reference(case):
    scenario, overrides = CASES[case]
    env = formation_env.parallel_env(
        scenario, controller=TestController(), **{**SHORT, "sim.duration": 4.0, **overrides}
    )
    rec = Recorder(env.sim)
    rng = np.random.default_rng(5)
    env.reset(seed=11)
    seen: dict[str, set] = {
        "fault_active": set(),
        "collision": set(),
        "connected": set(),
        "funnel_violation": set(),
        "obstacle_collision": set(),
    }
    wrapped = False
    returns, length, ends = np.zeros(F), 0, 0
    for _ in range(200):
        if not env.agents:
            env.reset()
            returns, length = np.zeros(F), 0
        agents = list(env.agents)
        obs, rew, term, trunc, infos = env.step(_actions(rng, agents))
        out = rec.last
        returns, length = returns + out.reward[0], length + 1
        if not env.agents:  # the episode statistics of its last step
            ends += 1
            for k, a in enumerate(agents):
                assert_identical(
                    infos[a].pop("episode"), {"r": float(returns[k]), "l": length}, f"episode[{a}]"
                )
        assert_identical(infos, reference_step_infos(env.sim, out), "infos")
        assert_arrays_own_their_memory(infos, env.sim, out)
        assert_identical(rew, {a: float(out.reward[0, k]) for k, a in enumerate(agents)}, "rew")
        assert_identical(term, {a: bool(out.terminated[0]) for a in agents}, "term")
        assert_identical(trunc, {a: bool(out.truncated[0]) for a in agents}, "trunc")
        assert list(obs) == agents
        for k, a in enumerate(agents):
            assert_identical(obs[a], out.observation[0, k], f"obs[{a}]")
        for info in infos.values():
            for key in seen:
                seen[key].add(info[key])
        wrapped |= bool(np.any(np.abs(env.sim.robot_arrays()[0][..., 2]) > np.pi))
    assert seen["fault_active"] == {False, True} or case == "circle"
    assert ends >= 2
    if case == "circle":
        assert wrapped, "the leader never turned past pi: the wrap is not exercised"


def test_step_infos_wraps_headings_like_the_scalar_wrap():
    """Headings at and around the wrap points, far out, and -0.0 (written into the state and
    into the poses the step output carries, which the infos read)."""
    env = formation_env.parallel_env("default", controller=None, **SHORT)
    rec = Recorder(env.sim)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    st = env.sim.state
    edge = [
        np.pi,
        -np.pi,
        np.nextafter(np.pi, 4),
        np.nextafter(-np.pi, -4),
        3 * np.pi,
        -3 * np.pi,
        2 * np.pi,
        -0.0,
        0.0,
        1e3 + 0.1,
        -1e6 - 0.3,
        5e-324,
        7.0,
    ]
    for start in range(0, len(edge), F + 1):
        values = (edge[start:] + edge)[: F + 1]
        st.leader_pose[0, 2] = values[0]
        st.followers[0, :, 2] = values[1:]
        rec.last.poses[0, :, 2] = values
        assert_identical(step_infos(env.sim, rec.last), reference_step_infos(env.sim, rec.last))


def test_step_infos_of_arbitrary_step_outputs():
    """Every field set to values a run rarely shows: NaN, inf, -0.0, every flag pattern,
    faults on one wheel only (eff < 1 or bias != 0 on either wheel), every cost."""
    env = formation_env.parallel_env("obstacles", controller=TestController(), **SHORT)
    rec = Recorder(env.sim)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    st = env.sim.state
    rng = np.random.default_rng(7)
    specials = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1.0, 1.0 - 1e-16, 5e-324, -2.5])
    wheel = np.array(
        [[1.0, 1.0], [0.5, 1.0], [1.0, 0.3], [1.0, np.nan], [0.0, 0.0], [1.0, 1.0 + 1e-12]]
    )
    bias = np.array([[0.0, 0.0], [0.0, -0.0], [0.2, 0.0], [0.0, -1e-300], [np.nan, 0.0]])
    for _ in range(60):
        fields: dict[str, Any] = {
            name: rng.choice(specials, (1, F))
            for name in (
                "distance",
                "bearing",
                "distance_error",
                "bearing_error",
                "obstacle_clearance",
            )
        }
        fields.update(
            {
                name: rng.random((1, F)) < 0.5
                for name in ("connected", "collision", "obstacle_collision", "funnel_violation")
            }
        )
        fields["cost"] = rng.integers(0, 5, (1, F))
        fields["diverged"] = rng.random(1) < 0.3
        fields["fault_effectiveness"] = wheel[rng.integers(0, len(wheel), (1, F))]
        fields["fault_bias"] = bias[rng.integers(0, len(bias), (1, F))]
        out = dataclasses.replace(rec.last, **fields)
        out.__dict__["algebraic_connectivity"] = rng.choice(specials, 1)  # the cached value
        for name in ("inner_torque", "commanded_torque", "applied_torque"):
            setattr(st, name, rng.choice(specials, (1, F, 2)))
        st.time = rng.choice(specials, 1)
        infos = step_infos(env.sim, out)
        assert_identical(infos, reference_step_infos(env.sim, out))
        assert_arrays_own_their_memory(infos, env.sim, out)


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64, "list", "tuple"])
def test_pettingzoo_valid_actions_as_per_agent_loop(dtype, monkeypatch):
    from formation_env.adapters import actions as actions_module

    env = formation_env.parallel_env("default", controller=None, **SHORT)
    env.reset(seed=0)

    def per_agent(*args):
        raise AssertionError("valid actions must not need the per-agent checks")

    # the vectorised check alone accepts (and clips) them
    monkeypatch.setattr(actions_module, "check_agent_action", per_agent)
    rng = np.random.default_rng(1)
    for _ in range(20):
        raw = rng.uniform(-1.5, 1.5, (F, 2))
        raw[0, 0] = rng.choice([1.0, -1.0, 1.0 + 1e-6, 1.0 + 5e-7, 0.0, -0.0, 7.0, -1e6])
        if dtype == np.int64:
            raw = np.round(raw)
        if dtype in ("list", "tuple"):
            conv = list if dtype == "list" else tuple
            actions = {a: conv(raw[k].tolist()) for k, a in enumerate(env.agents)}
        else:
            actions = {a: raw[k].astype(dtype) for k, a in enumerate(env.agents)}
        got = env._action_array(actions)
        assert_identical(got, reference_action_array(env.agents, actions))
        assert got.flags.c_contiguous


def _bad_action_sets() -> dict[str, Any]:
    ok = [0.1, -0.2]
    sets: dict[str, Any] = {"not-a-dict": [ok] * F, "empty": {}}
    names = [f"follower_{k}" for k in range(F)]
    bad_values: dict[str, Any] = {
        "nan": [np.nan, 0.0],
        "inf": [0.0, np.inf],
        "-inf": [-np.inf, 0.0],
        "range": [1.5, 0.0],
        "range-small": [0.0, -1.0 - 2e-6],
        "shape3": [0.0, 0.0, 0.0],
        "scalar": 0.5,
        "shape12": [[0.0, 0.0]],
        "string": ["a", "b"],
        "none": None,
        "numeric-strings": ["0.5", "2"],
        "object": {"x": 1},
        "bool": [True, False],
        "complex": [1j, 0.0],
        "ragged": [[0.0], 0.0],
        "object-array": np.array([0.1, 0.2], object),
    }
    for (na, va), k in itertools.product(bad_values.items(), range(F)):
        acts = {n: list(ok) for n in names}
        acts[names[k]] = va
        sets[f"{na}@{k}"] = acts
    # two bad agents: the first in agent order is reported, whatever the kinds
    for (na, va), (nb, vb) in itertools.permutations(
        [("nan", [np.nan, 0.0]), ("range", [3.0, 0.0]), ("shape3", [0.0] * 3)], 2
    ):
        sets[f"{na}@0+{nb}@2"] = {names[0]: va, names[1]: ok, names[2]: vb}
    sets["all-scalar"] = {n: 0.3 for n in names}  # stacks to (F,), not (F, 2)
    sets["all-shape12"] = {n: [[0.0, 0.0]] for n in names}  # stacks to (F, 1, 2)
    sets["unknown"] = {**{n: ok for n in names}, "follower_9": ok}
    sets["leader"] = {**{n: ok for n in names}, "leader": ok}
    sets["missing"] = {names[0]: ok, names[2]: ok}
    return sets


BAD = _bad_action_sets()


@pytest.mark.parametrize("name", sorted(BAD))
def test_pettingzoo_bad_actions_raise_as_per_agent_loop(name):
    env = formation_env.parallel_env("default", controller=None, **SHORT)
    env.reset(seed=0)
    actions = BAD[name]
    try:
        expected: Any = reference_action_array(env.agents, actions)
    except Exception as exc:  # noqa: BLE001 - whatever the reference raises, so must we
        expected = exc
    if isinstance(expected, np.ndarray):  # e.g. out-of-range values are clipped in both
        assert_identical(env._action_array(actions), expected)
        return
    with pytest.raises(type(expected)) as got:
        env._action_array(actions)
    assert str(got.value) == str(expected)


# ----------------------------------------------------------------------------- Gymnasium
@pytest.mark.parametrize("case", sorted(CASES))
def test_gymnasium_step_matches_reference(case):
    scenario, overrides = CASES[case]
    env = FormationTrackingEnv(
        scenario, controller=TestController(), **{**SHORT, "sim.duration": 4.0, **overrides}
    )
    rec = Recorder(env.sim)
    rng = np.random.default_rng(6)
    env.reset(seed=12)
    running = True
    returns, length, ends = np.zeros(F), 0, 0
    for _ in range(150):
        if not running:
            env.reset()
            returns, length = np.zeros(F), 0
        obs, rew, term, trunc, info = env.step(rng.uniform(-1.0, 1.0, 2 * F))
        running = not (term or trunc)
        out = rec.last
        returns, length = returns + out.reward[0], length + 1
        if not running:  # the per-follower episode statistics of its last step
            ends += 1
            for k, (a, agent_info) in enumerate(info["agents"].items()):
                assert_identical(
                    agent_info.pop("episode"),
                    {"r": float(returns[k]), "l": length},
                    f"episode[{a}]",
                )
        ref = {
            "agents": reference_step_infos(env.sim, out),
            "cost": float(out.cost[0].sum()),
            "algebraic_connectivity": float(out.algebraic_connectivity[0]),
            "diverged": bool(out.diverged[0]),
            "episode_seed": int(env.sim.state.episode.seeds[0]),
        }
        assert_identical(info, ref, "info")
        assert_arrays_own_their_memory(info["agents"], env.sim, out)
        assert_identical(rew, float(out.reward[0].mean()), "reward")
        assert_identical(obs, out.observation[0].reshape(-1), "obs")
        assert_identical((term, trunc), (bool(out.terminated[0]), bool(out.truncated[0])))
    assert ends >= 1
