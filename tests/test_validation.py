"""x8jax against JSBSim: the generated aircraft, JSBSim's random numbers, the validation loop
and the quick validation run (thresholds in the flat-Earth mode, report and metrics shape)."""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import PID, PIDGains, fixed_target, make_params

from x8jax.sim import atmosphere
from x8jax.task.evaluate import rollout
from x8jax.sim.params import FT
from validation.jsbsim_model import EARTHS, FLAT_RADIUS, SLUG, write_aircraft
from validation.jsbsim_rng import JSBSimNormals, turbulence_normals
from validation.runner import STATES, fly_jax, load_x8, make_plan, start_jsbsim
from validation.scenarios import KINDS, VARIANTS, Scenario, scenarios, variant_params

# Slow tier: the JSBSim validation (tests/conftest.py)
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_generated_aircraft_loads_in_jsbsim_for_every_variant_and_earth(variant, tmp_path):
    p = variant_params(variant)
    for earth in EARTHS:
        fdm = load_x8(write_aircraft(p, tmp_path / earth, earth))
        start_jsbsim(fdm, make_plan(1, inputs=np.zeros((1, 3))))
        assert fdm.run()
        assert fdm["inertia/mass-slugs"] * SLUG == pytest.approx(p.mass, rel=1e-12)
        assert fdm["metrics/bw-ft"] * FT == pytest.approx(p.span, rel=1e-12)
        assert fdm["simulation/dt"] == 0.01
        radius = fdm["inertial/sea-level-radius_ft"] * FT
        if earth == "flat":
            assert radius == pytest.approx(FLAT_RADIUS, rel=1e-12)
        else:
            assert radius == pytest.approx(6378137.0, rel=1e-9)  # WGS84, at the equator


def test_jsbsim_model_rejects_unknown_earth_and_variant():
    with pytest.raises(ValueError, match="flat"):
        write_aircraft(variant_params("icinco"), tempfile.mkdtemp(), "round")
    with pytest.raises(ValueError, match="gryte"):
        variant_params("skywalker")
    with pytest.raises(ValueError, match="not both"):
        make_plan(10, inputs=np.zeros((10, 3)), target=(0.0, 0.0))


def test_minstd_rand0_port_matches_the_cpp_standard():
    stream = JSBSimNormals(1)
    for _ in range(9999):
        stream.draw()
    assert stream.draw() == 1043618065  # [rand.predef]: the 10000th value of minstd_rand0
    normals = turbulence_normals(7, 5000, skipped_frames=0)
    assert normals.shape == (5000, 4)
    assert abs(normals.mean()) < 0.03 and abs(normals.std() - 1.0) < 0.03
    assert np.array_equal(turbulence_normals(7, 3, skipped_frames=2), normals[2:5])


def test_atmosphere_matches_jsbsim_density(tmp_path):
    fdm = load_x8(write_aircraft(variant_params("icinco"), tmp_path, "flat"))
    start_jsbsim(fdm, make_plan(1, inputs=np.zeros((1, 3))))
    jsbsim_rho = fdm["atmosphere/rho-slugs_ft3"] * SLUG / FT**3
    with jax.enable_x64(True):
        ours = float(atmosphere.density(jnp.asarray(fdm["position/h-sl-ft"] * FT)))
    assert ours == pytest.approx(jsbsim_rho, rel=1e-9)


def test_validation_loop_is_the_environment_step():
    """The JAX side of the validation flies exactly what AttitudeEnv.step_env flies."""
    with jax.enable_x64(True):
        target = np.deg2rad((-13.52, -11.71))
        steady, gust = np.array([4.0, -6.0, 2.0]), np.array([0.0, 9.0, -12.0])
        env_params = fixed_target(make_params(
            "gusts", "moderate", steady_speed=(np.linalg.norm(steady),) * 2,
            steady_direction=steady, gust_peak=(15.0, 15.0), gust_direction=gust), target)
        gains = PIDGains()
        traj = jax.jit(lambda: rollout(PID, gains, env_params, jax.random.PRNGKey(0), 2000))()
        plan = make_plan(2000, target=target, steady_ned=steady,
                         gust_ned=15.0 * gust / np.linalg.norm(gust), gust_steps=(500, 1500))
        ours = fly_jax(env_params.x8, plan)
        attitude = np.stack([ours["phi"][1:], ours["theta"][1:]], axis=-1)
        np.testing.assert_allclose(attitude, np.asarray(traj.attitude), rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.stack([ours["aileron"][1:], ours["elevator"][1:]], -1),
                                   np.asarray(traj.surfaces), rtol=0, atol=1e-10)
        assert np.abs(np.asarray(traj.attitude)[-1] - target).max() < 0.05  # it did fly


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """``python -m validation --quick`` once, in its own process (it enables float64)."""
    out = tmp_path_factory.mktemp("validation")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    done = subprocess.run([sys.executable, "-m", "validation", "--quick", "--out", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    return out, done


def test_quick_run_meets_the_flat_earth_thresholds(quick_run):
    out, done = quick_run
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    rows = json.loads((out / "metrics.json").read_text())["scenarios"]
    flat = {(r["kind"], r["name"]): r["max_abs_err"] for r in rows if r["earth"] == "flat"}
    checked = 0
    for (kind, name), err in flat.items():
        if kind in ("open_loop", "pid", "wind", "gust"):
            for state in ("phi", "theta", "alpha", "beta"):
                assert err[state] <= 1e-5, (name, state, err[state])
            assert err["Va"] <= 1e-4, (name, err["Va"])
            checked += 1
        elif kind == "turbulence_trace":
            for state in ("phi", "theta", "alpha", "beta"):
                assert err[state] <= 1e-4, (name, state, err[state])
            checked += 1
    assert checked >= 6
    # The rotating Earth is a different model: its differences are real, not round-off.
    wgs84 = [r for r in rows if r["earth"] == "wgs84" and r["kind"] == "pid"]
    assert wgs84 and all(r["max_abs_err"]["theta"] > 1e-5 for r in wgs84)


def test_quick_run_writes_report_metrics_and_figures(quick_run):
    out, done = quick_run
    assert done.returncode == 0, done.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    rows = metrics["scenarios"]
    assert {r["kind"] for r in rows} == set(KINDS)
    assert {r["earth"] for r in rows} == set(EARTHS)
    assert {r["variant"] for r in rows} >= {"icinco", "icinco-rate-limited", "gryte"}
    for r in rows:
        assert set(r) == {"name", "kind", "earth", "variant", "max_abs_err"}
        assert set(r["max_abs_err"]) == set(STATES)
        assert all(np.isfinite(v) and v >= 0 for v in r["max_abs_err"].values())
    assert metrics["speed"]["x8jax_env_steps_per_s"] > 0
    assert metrics["speed"]["jsbsim_env_like_steps_per_s"] > 0
    report = (out / "report.md").read_text()
    assert "All thresholds hold" in report and "Why `wgs84` differs" in report
    assert "## The paper's agents in x8jax" in report
    names = {r["name"] for r in rows}
    for name in names:
        assert name in report
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    assert names == {s.name for s in scenarios(quick=True)}


def test_quick_run_compares_the_stationary_start_with_developed_jsbsim(quick_run):
    """x8jax episodes started stationary carry JSBSim's long-run turbulence intensity, within
    three combined standard errors per channel."""
    out, done = quick_run
    assert done.returncode == 0, done.stderr[-3000:]
    stats = json.loads((out / "metrics.json").read_text())["turbulence_statistics"]
    flat = [r for r in stats if r["developed"] is not None]
    assert flat and all(r["earth"] == "flat" for r in flat)
    for r in flat:
        d = r["developed"]
        for channel in ("u", "v", "w"):
            ours, jsb = d["jax_stationary"][channel], d["jsbsim_developed"][channel]
            assert ours["rms"] > 1.1 * r["jax"][channel]["rms"]  # more than the zero start's
            assert jsb["rms"] > 1.0  # m/s: the burn-in developed the moderate turbulence
            tolerance = 3.0 * np.hypot(ours["rms_se"], jsb["rms_se"])
            assert abs(ours["rms"] - jsb["rms"]) <= tolerance, (channel, ours, jsb)
    assert "Stationary start against developed turbulence" in (out / "report.md").read_text()


def test_report_summarises_the_paper_agents_run_when_there_is_one(tmp_path):
    from validation.report import paper_agents_section
    assert "Not run yet" in "\n".join(paper_agents_section(tmp_path / "none"))
    record = {"controller": "ppo", "variant": "gusts", "scenario": "gusts", "level": "severe",
              "refs": "easy", "rmse_rel_error": -0.16, "replay_rel_error": -0.001}
    (tmp_path / "summary.json").write_text(json.dumps([record]))
    text = "\n".join(paper_agents_section(tmp_path))
    assert "| ppo | gusts | gusts |" in text and "-16.00 %" in text and "-0.10 %" in text


def test_scenarios_cover_every_kind_level_and_variant():
    everything = scenarios()
    assert {s.kind for s in everything} == set(KINDS)
    assert {s.variant for s in everything} == set(VARIANTS)
    for kind, attribute in (("wind", "wind_level"), ("gust", "gust_level"),
                            ("turbulence_trace", "turbulence_level"),
                            ("turbulence_stats", "turbulence_level")):
        levels = {getattr(s, attribute) for s in everything if s.kind == kind}
        assert levels == {"light", "moderate", "severe"}, kind
    with pytest.raises(ValueError, match="kind"):
        Scenario("x", "loop", profile="aileron_doublet")
