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

__all__ = ["solve", "rollout", "snapshot", "simulate", "formulations", "solvers", "Line"]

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
