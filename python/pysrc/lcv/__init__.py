"""lcv: estimation and model-predictive control of recycling sorting lines on the
Longitudinal Control Volume model, from Python.

Documents are the crate's own: an instance is ``lcv-instance/1`` JSON (from
:func:`snapshot` or ``lcv snapshot``), a formulation a built-in name (``"paper-3mat"``),
a path, or TOML text. Units follow the crate: speeds in volumes per step, speed changes
in volumes per step per step, values in $.

>>> import lcv
>>> inst = lcv.snapshot("paper-2mat", step=30)
>>> rep = lcv.solve(inst, solver="lbfgs-adjoint")
>>> abs(lcv.rollout(inst, rep["plan"])["total"] - rep["value"]) < 1e-9
True
"""

import json as _json
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

from . import _lcv
from ._lcv import Line

__all__ = ["solve", "rollout", "snapshot", "simulate", "formulations", "solvers", "Line", "Controller"]

Instance = Union[str, Dict[str, Any]]


def _doc(instance: Instance) -> str:
    return instance if isinstance(instance, str) else _json.dumps(instance)


def _settings(settings: Optional[Union[str, Dict[str, Any]]]) -> Optional[str]:
    if settings is None or isinstance(settings, str):
        return settings
    return _json.dumps(settings)


def solve(
    instance: Instance,
    solver: str = "lbfgs-adjoint",
    settings: Optional[Union[str, Dict[str, Any]]] = None,
    start: Optional[Sequence[float]] = None,
    max_iterations: int = 200,
    max_time_s: float = 0.5,
) -> Dict[str, Any]:
    """Solves one MPC instance with a named solver (see :func:`solvers`).

    Returns ``{"plan", "value", "status", "iterations", "evaluations", "time_s", "bound"}``:
    the plan of speed changes, its value on the true model ($), the status string, and the
    wall time (s). ``start`` defaults to holding the speed. Raises ``ValueError`` on bad
    input (the field is named).
    """
    return _json.loads(
        _lcv.solve(_doc(instance), solver, _settings(settings), None if start is None else list(start), max_iterations, max_time_s)
    )


def rollout(instance: Instance, plan: Sequence[float]) -> Dict[str, Any]:
    """Scores a plan on the instance's true model: ``{"total", "steps", ...}`` ($ and
    every step's account)."""
    return _json.loads(_lcv.rollout(_doc(instance), list(plan)))


def snapshot(formulation: str, step: int, speed_m_s: Optional[float] = None, seed: Optional[int] = None) -> Dict[str, Any]:
    """The planning problem at ``step`` of a constant-speed run of ``formulation`` (as
    ``lcv snapshot``), an ``lcv-instance/1`` document."""
    return _json.loads(_lcv.snapshot(formulation, step, speed_m_s, seed))


def simulate(
    formulation: str,
    controller: str = "mpc",
    hours: float = 1.0,
    seed: Optional[int] = None,
    plant: Optional[str] = None,
    observer: str = "camera",
    settings: Optional[Union[str, Dict[str, Any]]] = None,
) -> Dict[str, Any]:
    """One closed-loop run (as ``lcv run``): ``controller`` is ``mpc[:SOLVER]``,
    ``oracle-mpc[:SOLVER]``, ``constant[:SPEED_M_S]``, ``best-constant`` or ``local``;
    ``plant`` ``lcv`` or ``items``; ``observer`` ``camera`` or ``truth``. Returns the run
    log: ``{"controller", "formulation", "seed", "dt_s", "steps": [...]}``, each step with
    its speed (m/s), loads, picks, value ($) and solve time (s)."""
    return _json.loads(_lcv.simulate(formulation, controller, hours, seed, plant, observer, _settings(settings)))


def formulations() -> List[str]:
    """Names of the built-in formulations."""
    return list(_lcv.formulations())


def solvers() -> List[Tuple[str, str]]:
    """Solver names with a one-line description each."""
    return list(_lcv.solvers())


class Controller:
    """The MPC controller for a real line: camera model, Kalman filter, forecast, solver
    and warm plan, with the fallback chain (shifted plan, local rule, hold) on a failed,
    late or NaN solve or a missing, stale or NaN frame.

    ``step(time_s, speed_m_s, frame=...)`` takes what the line reports after each step,
    ``frame`` a dict or JSON text as one line of a JSON Lines detection log
    (``{"frame", "time_s", "coords", "detections": [{"class", "score", "bbox"}]}``), or
    ``vector`` the camera window's quantities, or neither (a missing frame), and returns
    ``{"speed_m_s", "speed", "speed_change", "status", "iterations", "fallback", "plan",
    "timings"}``: the speed to run the next step at (always within the bounds and rate
    limits), the solve's status, the fallback used (``reason->action``) or ``None``.
    """

    def __init__(
        self,
        formulation: str,
        solver: str = "lbfgs-adjoint",
        settings: Optional[Union[str, Dict[str, Any]]] = None,
        deadline_s: Optional[float] = None,
        observer: str = "camera",
    ) -> None:
        self._inner = _lcv.Controller(formulation, solver, _settings(settings), deadline_s, observer)

    def step(
        self,
        time_s: float,
        speed_m_s: float,
        frame: Optional[Union[str, Dict[str, Any]]] = None,
        vector: Optional[Sequence[float]] = None,
    ) -> Dict[str, Any]:
        """One control step (see the class documentation)."""
        fj = None if frame is None else (frame if isinstance(frame, str) else _json.dumps(frame))
        return _json.loads(self._inner.step(time_s, speed_m_s, fj, None if vector is None else list(vector)))

    def estimate(self) -> List[float]:
        """The current estimate of material per control volume (material-major, units)."""
        return list(self._inner.estimate())
