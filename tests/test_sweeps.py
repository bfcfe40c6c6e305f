import pytest

from experiments.sweeps import SWEEPS, expand, paper_runs
from x8jax.agents import registry


def test_paper_sweep_trains_each_distinct_run_once_with_all_its_evaluations():
    runs = paper_runs(registry.paper_names(), None)
    keys = [(r.controller, r.variant, r.train_scenario) for r in runs]
    assert len(keys) == len(set(keys))
    pid = next(r for r in runs if r.controller == "pid")
    assert len(pid.evaluations) == len(set(pid.evaluations)) == 3 + 8 + 8
    assert ("ppo", "caps", "turbulence_mix") in keys and ("tdmpc2", "avp", "gusts_mix") in keys
    ppo_base = next(r for r in runs if r.controller == "ppo" and r.variant == "base")
    assert {e.refs for e in ppo_base.evaluations} == {"easy", "medium", "hard"}
    assert len(runs) == 1 + 3 + 3 + 2 + 3 * 2  # smoothing runs + three wind-mix runs per scenario


def test_nominal_variants_and_algos_filter():
    runs = SWEEPS["nominal"](registry.paper_names(), ("base", "caps", "avp"))
    assert {(r.controller, r.variant) for r in runs} >= {("ppo", "caps"), ("sac", "avp"),
                                                         ("tdmpc2", "avp"), ("pid", "base")}
    only_pid = expand("nominal", algos=["pid"], variants=["base", "caps"])
    assert [(r.controller, r.variant) for r in only_pid] == [("pid", "base")]


def test_paper_sweep_flies_the_paper_controllers_and_the_rest_where_named():
    """The paper's PID, PPO, SAC and TD-MPC2 by default; what is beyond the paper (LQR, oracle
    MPPI, APG) runs only where ``--algos`` names it, in every sweep but ``pid``."""
    assert set(registry.paper_names()) == {"pid", "ppo", "sac", "tdmpc2"}
    assert {r.controller for r in expand("paper")} == set(registry.paper_names())
    beyond = sorted(set(registry.names()) - set(registry.paper_names()))
    assert beyond == ["apg", "lqr", "mppi-oracle"]
    assert {r.controller for r in expand("nominal", algos=["pid"] + beyond)} == {"pid", *beyond}
    gusts = expand("gusts", algos=["lqr", "apg"])
    assert {(r.controller, r.train_scenario) for r in gusts} == {("lqr", "nominal"),
                                                                 ("apg", "gusts_mix")}


def test_expansion_errors_name_what_exists():
    with pytest.raises(ValueError, match="smoothing"):
        expand("tables")
    with pytest.raises(ValueError, match="caps"):
        expand("nominal", variants=["smooth"])
    with pytest.raises(ValueError, match="pid"):
        expand("nominal", algos=["a2c"])


def test_robustness_sweep_trains_each_memory_on_gusts_and_airframes():
    runs = expand("robustness")
    keys = [(r.controller, r.variant, r.train_scenario) for r in runs]
    assert keys[:2] == [("pid", "base", "nominal"), ("ppo", "caps", "nominal")]
    assert set(keys[2:]) == {("ppo", v, t) for v in ("caps", "hist-caps", "gru-caps")
                             for t in ("gusts_mix", "airframe_mix")}
    for run in runs:
        scenarios = {(e.scenario, e.level) for e in run.evaluations}
        assert ("gusts", "severe") in scenarios and ("turbulence", "light") in scenarios
        assert ("airframes", "severe") in scenarios and ("airframes", "off") not in scenarios
    gru_only = expand("robustness", variants=["gru-caps"])
    assert {(r.controller, r.variant) for r in gru_only} == {("ppo", "gru-caps")}
    assert [r.variant for r in expand("nominal", algos=["ppo"], variants=["gru"])] == ["gru"]
