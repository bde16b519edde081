"""training.evaluation.evaluate: determinism, batch independence, policy plumbing and metric
meanings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_env import get_preset
from formation_env.config import from_dict
from training.evaluation.evaluate import (
    MEAN_METRICS,
    POLICY_NAMES,
    RATE_METRICS,
    Z_CHANNELS,
    evaluate,
    evaluate_many,
    jsonable,
    make_policy,
    read_model_metadata,
    split_model_overrides,
    summarize,
    wilson_interval,
)

SHORT = {"sim.duration": 1.0}


def dumps(obj) -> str:
    return json.dumps(jsonable(obj), sort_keys=True, allow_nan=False)


def strip(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "record"}


class FunnelStandIn:
    """A local stand-in controller with diagnostics: P control on distance and bearing
    errors, and a sticky funnel flag raised when |e_d| exceeds ``limit`` (so tests can make
    it fire or not). Reads only the sensing record."""

    def __init__(self, limit: float = 10.0) -> None:
        self.limit = limit
        self.funnel_violation = np.zeros((0, 0), dtype=bool)
        self.max_abs_z = np.zeros((0, 0, 5))

    def reset(self, mask, sensing) -> None:
        shape = sensing.distance.shape
        if self.funnel_violation.shape != shape:
            self.funnel_violation = np.zeros(shape, dtype=bool)
            self.max_abs_z = np.zeros(shape + (5,))
        self.funnel_violation[mask] = False
        self.max_abs_z[mask] = 0.0

    def step(self, sensing, dt):
        e_d = sensing.distance - sensing.desired_distance
        e_p = np.angle(np.exp(1j * (sensing.bearing - sensing.desired_bearing)))
        z = np.zeros(e_d.shape + (5,))
        z[..., 0] = e_d / self.limit
        self.max_abs_z = np.maximum(self.max_abs_z, np.abs(z))
        self.funnel_violation |= np.abs(z[..., 0]) >= 1.0
        u = 10.0 * e_d + 4.0
        return np.stack([u + 10.0 * e_p, u - 10.0 * e_p], axis=-1)

    def diagnostics(self):
        return {
            "max_abs_z": self.max_abs_z.copy(),
            "funnel_violation": self.funnel_violation.copy(),
        }


# --------------------------------------------------------------------------- reproducibility
def test_same_seeds_give_identical_json_and_other_seeds_do_not():
    a, _ = evaluate_many(["ppc", "zero"], "default", 2, 3, overrides=SHORT, command="x")
    b, _ = evaluate_many(["ppc", "zero"], "default", 2, 3, overrides=SHORT, command="x")
    c, _ = evaluate_many(["ppc", "zero"], "default", 2, 4, overrides=SHORT, command="x")
    assert dumps(a) == dumps(b)
    assert dumps(a["results"]) != dumps(c["results"])


@pytest.mark.parametrize("policy", ["ppc", "zero"])
def test_batched_equals_one_at_a_time(policy):
    """All episodes in one batch, one at a time, and uneven chunks: identical results."""
    ov = {"sim.duration": 1.5}
    full = evaluate(policy, "obstacles", 3, 11, overrides=ov)
    single = evaluate(policy, "obstacles", 3, 11, overrides=ov, batch_size=1)
    chunks = evaluate(policy, "obstacles", 3, 11, overrides=ov, batch_size=2)
    assert dumps(full) == dumps(single) == dumps(chunks)
    assert [r["seed"] for r in full["per_episode"]] == [11, 12, 13]


def test_episode_k_uses_seed_s_plus_k():
    many = evaluate("ppc", "default", 3, 20, overrides=SHORT)
    one = evaluate("ppc", "default", 1, 22, overrides=SHORT)
    assert dumps(many["per_episode"][2]) == dumps(one["per_episode"][0])
    assert dumps(many["per_episode"][0]) != dumps(one["per_episode"][0])


def test_early_termination_inside_a_batch_does_not_change_other_episodes():
    """A batch in which episodes end at different times: every episode still equals its
    one-at-a-time run (a finished slot is left as it is while the others step on). On
    `obstacle-behind` with termination on collision, seed 3's followers collide at 11 s,
    seeds 2 and 4 run the full 30 s (no episode may start in collision, so the ends come
    from the dynamics)."""
    cfg = get_preset("obstacle-behind", **{"termination.on_collision": True})
    full = evaluate("ppc", cfg, 3, 2)
    single = evaluate("ppc", cfg, 3, 2, batch_size=1)
    durations = [round(r["duration"], 6) for r in full["per_episode"]]
    assert durations == [30.0, 11.0, 30.0], durations
    assert dumps(full) == dumps(single)
    assert full["early_terminations"] == 1 and full["collision_episodes"] == 1
    # the early-ended episode has no tracking window (the second half of 30 s)
    assert full["window_episodes"] == 2
    rms = [full["per_episode"][k]["distance_error_rms"] for k in (0, 2)]
    assert full["distance_error_rms"] == pytest.approx(np.mean(rms), rel=1e-12)


# --------------------------------------------------------------------------- policies
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # ppc-printed overflows the integrator
@pytest.mark.parametrize("policy", POLICY_NAMES)
def test_every_policy_name_runs(policy):
    r = evaluate(policy, "default", 2, 0, overrides=SHORT)
    assert r["policy"] == policy and r["episodes"] == 2 and r["seed"] == 0
    if policy == "zero":
        assert r["action_mode"] == "torque" and r["controller"] is None
    else:
        assert r["action_mode"] == "residual" and r["controller"] == policy
    if r["diverged_episodes"] == 0:
        for key in MEAN_METRICS:
            assert math.isfinite(r[key]) and r[key] >= 0.0, key
    else:  # the printed law is documented to fail: then no finite mean is claimed
        assert policy == "ppc-printed"
        assert math.isnan(r["distance_error_rms"]) and jsonable(r)["distance_error_rms"] is None
    has_funnels = policy.startswith("ppc")
    assert (r["funnel_violation_rate"] is not None) == has_funnels
    assert (r["max_abs_z"] is not None) == has_funnels
    if has_funnels:
        assert set(r["max_abs_z"]) == set(Z_CHANNELS)


def test_reference_controllers_differ_from_zero():
    ppc = evaluate("ppc", "no-faults", 1, 0, overrides=SHORT)
    classical = evaluate("classical", "no-faults", 1, 0, overrides=SHORT)
    zero = evaluate("zero", "no-faults", 1, 0, overrides=SHORT)
    assert ppc["torque_rms"] > 0.0 and classical["torque_rms"] > 0.0
    assert ppc["torque_rms"] != classical["torque_rms"]
    assert zero["torque_rms"] == 0.0


def test_unknown_policy_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="policy must be one of"):
        make_policy("ppc-typo")
    with pytest.raises(ValueError, match="file not found"):
        make_policy(str(tmp_path / "missing.zip"))


def test_controller_object_as_policy_counts_funnel_violations():
    never = evaluate(FunnelStandIn(limit=10.0), "default", 2, 0, overrides=SHORT)
    always = evaluate(FunnelStandIn(limit=1e-6), "default", 2, 0, overrides=SHORT)
    assert never["funnel_violation_rate"] == 0.0
    assert always["funnel_violation_rate"] == 1.0
    assert always["max_abs_z"]["distance"] > 1.0 > never["max_abs_z"]["distance"]


# --------------------------------------------------------------------------- metric meanings
def test_zero_policy_torque_is_zero_without_faults_and_the_fault_bias_with_them():
    clean = evaluate("zero", "no-faults", 2, 0, overrides=SHORT)
    assert clean["torque_rms"] == 0.0 and clean["torque_variation"] == 0.0
    assert clean["peak_torque"] == 0.0
    # default: the paper-like faults add a bias of 1 N m; with zero command the applied
    # torque is exactly that bias (tau_f = rho * 0 + zeta).
    biased = evaluate("zero", "default", 1, 0, overrides={"sim.duration": 2.0})
    assert biased["torque_rms"] > 0.0
    assert biased["peak_torque"] == pytest.approx(1.0)


def test_connectivity_rate_is_one_when_kept_and_zero_when_the_leader_drives_away():
    kept = evaluate("ppc", "default", 2, 0, overrides=SHORT)
    assert kept["connectivity_rate"] == 1.0
    # zero torque: the followers stand still while a fast leader leaves the range D = 5 m
    lost = evaluate(
        "zero",
        "no-faults",
        3,
        0,
        overrides={"sim.duration": 4.0, "leader.speed": 2.0, "leader.ramp_time": 0.1},
    )
    assert lost["connectivity_rate"] == 0.0
    assert lost["connectivity_rate_ci95"][0] == 0.0 < lost["connectivity_rate_ci95"][1] < 1.0
    assert all(not r["connected"] for r in lost["per_episode"])


def test_obstacle_collision_terminates_early_and_is_counted_honestly():
    """`classical` has no obstacle rule: on `faults-heavy` (termination on collision) every
    episode ends at its first obstacle hit, 9-11 s into 40 s. Each is counted as a
    collision, has no steady-state window (the second half), and a negative clearance."""
    cfg = get_preset("faults-heavy", **{"termination.on_collision": True})
    r = evaluate("classical", cfg, 3, 0)
    assert r["collision_episodes"] == 3 and r["obstacle_collision_episodes"] == 3
    assert r["robot_collision_episodes"] == 0
    assert r["early_terminations"] == 3 and r["window_episodes"] == 0
    assert r["collision_rate"] == 1.0
    assert r["min_obstacle_clearance"] < 0.0
    assert math.isnan(r["distance_error_rms"])  # no window: no tracking error, not 0
    durations = [e["duration"] for e in r["per_episode"]]
    assert all(5.0 < d < cfg.sim.duration / 2 for d in durations), durations
    assert r["mean_episode_duration"] == pytest.approx(np.mean(durations))
    doc = jsonable(r)
    assert doc["distance_error_rms"] is None  # written as null, never NaN
    json.dumps(doc, allow_nan=False)


def test_no_obstacles_means_null_clearance_and_obstacles_give_a_number():
    assert evaluate("ppc", "default", 1, 0, overrides=SHORT)["min_obstacle_clearance"] is None
    r = evaluate("ppc", "obstacles", 2, 0, overrides=SHORT)
    assert isinstance(r["min_obstacle_clearance"], float)
    assert r["min_obstacle_clearance"] == min(e["min_obstacle_clearance"] for e in r["per_episode"])


def test_steady_state_errors_use_the_second_half():
    r = evaluate("ppc", "default", 1, 0, overrides={"sim.duration": 2.0})
    row = r["per_episode"][0]
    substeps = round(2.0 / get_preset("default").sim.physics_dt)
    assert abs(row["window_substeps"] - substeps / 2) <= 1
    assert r["window_episodes"] == 1


def test_confidence_intervals_bracket_the_estimates():
    r = evaluate("ppc-nonadaptive", "default", 4, 0, overrides=SHORT)
    for key in (*MEAN_METRICS, *RATE_METRICS):
        if r[key] is None:
            continue
        lo, hi = r[f"{key}_ci95"]
        assert lo <= r[key] + 1e-12 and r[key] <= hi + 1e-12, key
    assert "bootstrap" in r["ci_method"]["means"] and "Wilson" in r["ci_method"]["rates"]


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)


def test_summary_rates_are_fractions():
    rows = evaluate("zero", "default", 3, 0, overrides=SHORT)["per_episode"]
    rows[1] = {**rows[1], "connected": False, "collision": True, "robot_collision": True}
    s = summarize(rows)
    assert s["connectivity_rate"] == pytest.approx(2 / 3)
    assert s["collision_episodes"] == 1 and s["robot_collision_episodes"] == 1


# --------------------------------------------------------------------------- record
def test_record_holds_the_time_series_of_episode_zero():
    r = evaluate("ppc", "obstacles", 2, 5, overrides=SHORT, record=True)
    rec = r["record"]
    steps = round(1.0 / 0.05)
    f = 3
    assert rec["seed"] == 5
    assert rec["time"].shape == (steps,) and np.all(np.diff(rec["time"]) > 0)
    assert rec["poses"].shape == (steps, f + 1, 3)
    for key in ("distance", "bearing", "distance_error", "bearing_error", "desired_distance"):
        assert rec[key].shape == (steps, f), key
    for key in (
        "commanded_torque",
        "applied_torque",
        "fault_effectiveness",
        "fault_bias",
        "diag_effectiveness_estimate",
        "diag_bias_estimate",
    ):
        assert rec[key].shape == (steps, f, 2), key
    assert rec["diag_z"].shape == (steps, f, 5) and rec["diag_width"].shape == (steps, f, 5)
    assert rec["obstacles"].shape[1] == 3 and rec["obstacles"].shape[0] >= 1
    np.testing.assert_allclose(
        rec["distance_error"], rec["distance"] - rec["desired_distance"], atol=1e-12
    )
    # recording does not change the numbers
    plain = evaluate("ppc", "obstacles", 2, 5, overrides=SHORT)
    assert dumps(strip(r)) == dumps(plain)


def test_record_without_controller_has_no_diagnostics():
    rec = evaluate("zero", "default", 1, 0, overrides=SHORT, record=True)["record"]
    assert not rec["has_funnels"] and not any(k.startswith("diag_") for k in rec)
    assert np.all(rec["commanded_torque"] == 0.0)


# --------------------------------------------------------------------------- saved models
def test_sidecar_defaults_and_strictness(tmp_path):
    model = tmp_path / "m.zip"
    meta = read_model_metadata(model)
    assert meta["action_mode"] == "residual" and meta["controller"] == "ppc"
    (tmp_path / "m.json").write_text(json.dumps({"action_mode": "torque", "oops": 1}))
    with pytest.raises(ValueError, match="unknown key"):
        read_model_metadata(model)
    keep, ignored = split_model_overrides(
        {
            "sim.duration": 2.0,
            "action": {"residual_scale": 0.3, "mode": "torque"},
            "sensing.max_obstacles": 2,
        }
    )
    assert keep == {"action.residual_scale": 0.3, "sensing.max_obstacles": 2}
    assert ignored == {"sim.duration": 2.0, "action.mode": "torque"}


@pytest.mark.filterwarnings("ignore:The `render_mode` attribute")
def _saved_model(tmp_path, sidecar: dict, zero_actions: bool):
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    env = FormationSB3VecEnv("default", num_envs=1, controller=None, **SHORT)
    model = sb3.PPO(
        "MlpPolicy",
        env,
        n_steps=8,
        batch_size=8,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": [8]},
    )
    if zero_actions:
        with torch.no_grad():
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
    path = tmp_path / "policy.zip"
    model.save(path)
    (tmp_path / "policy.json").write_text(json.dumps(sidecar))
    return path


def test_saved_residual_model_with_zero_output_equals_the_ppc(tmp_path):
    """A learned residual policy that outputs exactly 0 runs the same machinery as
    `--policy ppc`: identical metrics."""
    path = _saved_model(
        tmp_path,
        {
            "action_mode": "residual",
            "controller": "ppc",
            "scenario": "default",
            "scenario_overrides": {"sim.duration": 99.0},
        },
        zero_actions=True,
    )
    learned = evaluate(str(path), "default", 2, 0, overrides=SHORT)
    ppc = evaluate("ppc", "default", 2, 0, overrides=SHORT)
    assert learned["action_mode"] == "residual" and learned["controller"] == "ppc"
    assert learned["ignored_model_overrides"] == {"sim.duration": 99.0}
    keys = [*MEAN_METRICS, "connectivity_rate", "peak_torque", "max_abs_z"]
    assert dumps({k: learned[k] for k in keys}) == dumps({k: ppc[k] for k in keys})


def test_saved_torque_model_runs_in_torque_mode(tmp_path):
    path = _saved_model(tmp_path, {"action_mode": "torque", "controller": None}, zero_actions=False)
    r = evaluate(str(path), "default", 2, 0, overrides=SHORT)
    assert r["action_mode"] == "torque" and r["controller"] is None
    assert r["funnel_violation_rate"] is None and r["torque_rms"] > 0.0


def test_results_document_config_round_trips():
    doc, _ = evaluate_many(["zero"], "default", 1, 0, overrides=SHORT, command="formation x")
    assert set(doc) == {"results", "version", "git_commit", "config", "command"}
    cfg = from_dict(doc["config"])
    assert cfg.sim.duration == 1.0 and cfg.name == "default"
    assert doc["command"] == "formation x"
    assert "per_episode" in doc["results"][0] and "record" not in doc["results"][0]
