"""The controller through the bindings: the recorded camera frames of the fixtures go in
one per step, commands come out within the speed bounds and rate limits; a missing or
NaN frame is answered by a logged fallback, never by a NaN."""

import json
import math
import pathlib

import pytest

import lcv

FIXTURES = pathlib.Path(__file__).resolve().parents[2] / "tests" / "fixtures"


def frames():
    return [json.loads(line) for line in (FIXTURES / "paper3-items.jsonl").read_text().splitlines() if line.strip()]


def test_frames_in_commands_out_within_the_limits():
    ctrl = lcv.Controller("paper-3mat", deadline_s=0.5)
    r_scale = 1.0 / 0.25  # paper-3mat: 0.25 m volumes, 1 s steps -> volumes per step per m/s
    lo, hi = 0.1, 0.5  # m/s, the formulation's speed range
    first = ctrl.step(0.0, 0.3)
    assert first["fallback"] is None and first["status"] is not None
    speed = first["speed_m_s"]
    for fr in frames():
        cmd = ctrl.step(fr["time_s"], speed, frame=fr)
        assert cmd["fallback"] is None, cmd["fallback"]
        assert lo - 1e-12 <= cmd["speed_m_s"] <= hi + 1e-12
        assert abs(cmd["speed_m_s"] - speed) * r_scale <= 0.08 + 1e-9
        assert len(cmd["plan"]) == 100
        assert cmd["timings"]["step_s"] >= cmd["timings"]["solve_s"] >= 0.0
        speed = cmd["speed_m_s"]
    est = ctrl.estimate()
    assert len(est) == 3 * 40 and all(math.isfinite(v) and v >= 0.0 for v in est)


def test_missing_and_nan_frames_fall_back_with_a_reason():
    ctrl = lcv.Controller("paper-3mat")
    ctrl.step(0.0, 0.3)
    missing = ctrl.step(1.0, 0.3)
    assert missing["fallback"] is not None and "frame" in missing["fallback"], missing["fallback"]
    bad = frames()[1]
    bad["detections"][0]["bbox"][0] = float("nan")
    # Python writes the NaN token, which the log reader reads; the controller refuses the
    # frame and says so.
    cmd = ctrl.step(bad["time_s"], 0.3, frame=json.dumps(bad))
    assert math.isfinite(cmd["speed_m_s"])
    assert cmd["fallback"] == "bad-measurement->shifted-plan", cmd["fallback"]


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="deadline_s"):
        lcv.Controller("paper-3mat", deadline_s=-1.0)
    with pytest.raises(ValueError, match="solver"):
        lcv.Controller("paper-3mat", solver="magic")
    ctrl = lcv.Controller("paper-3mat")
    with pytest.raises(ValueError, match="frame"):
        ctrl.step(0.0, 0.3, frame="{not json")
    with pytest.raises(ValueError, match="not both"):
        ctrl.step(0.0, 0.3, frame=frames()[0], vector=[0.0])
