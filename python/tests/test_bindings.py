"""The bindings against independent routes: a solve's value is the rollout of its plan,
a run log adds up, bad input raises ValueError naming the field."""

import math
import pathlib

import pytest

import lcv


def test_solve_value_is_the_rollout_of_its_plan_and_beats_holding():
    inst = lcv.snapshot("paper-2mat", step=30, speed_m_s=0.3, seed=2)
    hold = lcv.rollout(inst, [0.0] * inst["horizon"])
    rep = lcv.solve(inst, solver="lbfgs-adjoint", max_time_s=5.0)
    assert len(rep["plan"]) == inst["horizon"]
    assert math.isclose(lcv.rollout(inst, rep["plan"])["total"], rep["value"], rel_tol=1e-12)
    assert rep["value"] >= hold["total"] - 1e-12
    assert rep["status"] in ("converged", "stalled", "iteration-limit", "time-limit")


def test_rollout_steps_add_up_to_the_total():
    inst = lcv.snapshot("paper-3mat", step=10)
    tr = lcv.rollout(inst, [0.01] * inst["horizon"])
    assert math.isclose(sum(s["value"] for s in tr["steps"]) + tr["terminal"], tr["total"], rel_tol=1e-12, abs_tol=1e-12)
    assert len(tr["r"]) == inst["horizon"]


def test_settings_and_start_reach_the_solver():
    inst = lcv.snapshot("paper-2mat", step=30)
    t = inst["horizon"]
    a = lcv.solve(inst, solver="constant", start=[0.0] * t)
    assert a["plan"] == [0.0] * t
    with pytest.raises(ValueError, match="solver.lbfgs-adjoint"):
        lcv.solve(inst, solver="lbfgs-adjoint", settings={"memory": 10**9})
    with pytest.raises(ValueError, match="start"):
        lcv.solve(inst, start=[0.0] * (t - 1))
    with pytest.raises(ValueError, match="solver"):
        lcv.solve(inst, solver="magic")


def test_simulate_logs_add_up_and_follow_the_seed():
    a = lcv.simulate("paper-2mat", controller="constant", hours=0.05, seed=3, observer="truth")
    b = lcv.simulate("paper-2mat", controller="constant", hours=0.05, seed=3, observer="truth")
    assert a == b
    assert len(a["steps"]) == 180
    assert all(s["speed_m_s"] == a["steps"][0]["speed_m_s"] for s in a["steps"])
    c = lcv.simulate("paper-2mat", controller="constant", hours=0.05, seed=4, observer="truth")
    assert sum(s["value"] for s in a["steps"]) != sum(s["value"] for s in c["steps"])


def test_bad_documents_raise_value_error_naming_the_field():
    here = pathlib.Path(__file__).resolve().parents[2]
    text = (here / "formulations" / "paper-2mat.toml").read_text()
    assert "\nvolumes = 40\n" in text
    with pytest.raises(ValueError, match="belt.volumes"):
        lcv.simulate(text.replace("\nvolumes = 40\n", "\nvolumes = 0\n"))
    with pytest.raises(ValueError, match="length_m"):
        lcv.simulate("name = 'x'\n[belt]\nvolumes = 4\n")
    with pytest.raises(ValueError):
        lcv.rollout('{"schema": "lcv-instance/1"}', [])
    with pytest.raises(ValueError, match="hours"):
        lcv.simulate("paper-2mat", hours=-1.0)
    assert "paper-3mat" in lcv.formulations()
    assert any(name == "lbfgs-adjoint" for name, _ in lcv.solvers())
