"""Type hints of the compiled module (documents as JSON text; see lcv/__init__.py)."""

from typing import List, Optional, Tuple

def solve(
    instance: str,
    solver: str = ...,
    settings_json: Optional[str] = ...,
    start: Optional[List[float]] = ...,
    max_iterations: int = ...,
    max_time_s: float = ...,
) -> str: ...
def rollout(instance: str, plan: List[float]) -> str: ...
def snapshot(formulation_spec: str, step: int, speed_m_s: Optional[float] = ..., seed: Optional[int] = ...) -> str: ...
def simulate(
    formulation_spec: str,
    controller: str = ...,
    hours: float = ...,
    seed: Optional[int] = ...,
    plant: Optional[str] = ...,
    observer: str = ...,
    settings_json: Optional[str] = ...,
) -> str: ...
def formulations() -> List[str]: ...
def solvers() -> List[Tuple[str, str]]: ...

class Line:
    """A simulated sorting line stepped by the caller (the Gymnasium environment's core)."""

    def __init__(self, formulation_spec: str, steps: int, seed: int = ..., plant: Optional[str] = ..., observer: str = ...) -> None: ...
    def reset(self, seed: int) -> List[float]: ...
    def step(self, u: float) -> Tuple[List[float], float, bool]: ...
    @property
    def obs_len(self) -> int: ...
    @property
    def action_bounds(self) -> Tuple[float, float]: ...
    @property
    def speed(self) -> float: ...
    @property
    def step_index(self) -> int: ...

class Controller:
    """The MPC controller (see lcv.Controller)."""

    def __init__(
        self,
        formulation_spec: str,
        solver: str = ...,
        settings_json: Optional[str] = ...,
        deadline_s: Optional[float] = ...,
        observer: str = ...,
    ) -> None: ...
    def step(self, time_s: float, speed_m_s: float, frame_json: Optional[str] = ..., vector: Optional[List[float]] = ...) -> str: ...
    def estimate(self) -> List[float]: ...
