"""Interactive fleet learning from Python.

N robots share one learned policy, M humans help the robots that need it most, and every
intervention becomes training data. This package is the Rust framework itself, called from
Python: a scene run here writes the same files, byte for byte, as ``fleet run`` does.

- :func:`run`, :func:`check`, :func:`eval`, :func:`sweep`: scenes (RON files), as the command
  line runs them; a bad scene raises :class:`SceneError` with its file, line, column and field.
- Your own environment: a Gymnasium vector environment through :class:`fleet.gym.VectorEnvironment`
  (or any object with the :class:`Environment` protocol), named in a scene as
  ``environment: Python((name: "…"))`` and given to the call: ``run(scene, environment=env)``.
- Your own policy: an object with the :class:`Agent` protocol (NumPy, PyTorch, …), named
  ``agent: Python((name: "…"))`` and given as ``run(scene, agent=agent)``.
- The allocator and the priority functions as plain functions: :func:`allocate`, :class:`Priority`.
- Results as Apache Arrow tables: :func:`load` (Parquet files beside the run's CSV and JSON).
"""

from __future__ import annotations

import os
import sys
from typing import Any, Dict, Mapping, Optional, Protocol, Sequence, Union

from . import _fleet
from ._fleet import FleetError, Priority, SceneError, allocate

__all__ = [
    "Agent",
    "Environment",
    "FleetError",
    "Priority",
    "SceneError",
    "allocate",
    "check",
    "eval",
    "export",
    "load",
    "run",
    "sweep",
]
__version__ = _fleet.__version__

PathLike = Union[str, "os.PathLike[str]"]


class Environment(Protocol):
    """What the fleet calls on a Python environment (``environment: Python((name: …))``).

    Robot ``i`` is row ``i`` of every array. ``fleet.gym.VectorEnvironment`` implements it for a
    Gymnasium vector environment; implement it yourself for anything else.
    """

    name: str

    def spaces(self) -> Dict[str, Any]:
        """``{"robots": N, "observation_dims": d, "horizon": H, "action": {"low": [...],
        "high": [...]} or {"n": k}}``."""

    def reset(self, mask, seeds):
        """Resets the robots with ``mask[i]`` (bool, N), each from ``seeds[i]`` (uint64, N);
        returns ``(observations, constraint)`` of every robot: float32 ``N × d`` and bool ``N``."""

    def step(self, actions, moving):
        """Advances the robots: ``actions`` float32 ``N × a`` (a discrete action is its index).
        Robots with ``moving[i]`` false idle in the fleet (in a constraint state or being reset):
        what happens to them is ignored and they are reset before they move again. Returns
        ``(observations, constraint, reward, success)``, each with N rows."""

    def supervise(self, i: int, observation):
        """The supervisor's (the human's) action for robot ``i`` at ``observation``."""


class Agent(Protocol):
    """What the fleet calls on a Python agent (``agent: Python((name: …))``). Only ``act`` is
    required; ``estimate``, ``observe``, ``train`` and ``pretrain`` are used when present."""

    name: str

    def act(self, observations):
        """Every robot's action: ``N × d`` float32 in, ``N × a`` out."""

    def estimate(self, observations, actions) -> Mapping[str, Any]:
        """Any of ``"uncertainty"``, ``"risk"``, ``"goal_risk"`` (N values each) for the priority
        function; those left out are 0."""

    def observe(self, step: Mapping[str, Any]) -> None:
        """The step's transitions: ``robots``, ``teleop``, ``constraint``, ``success``, ``done``
        (one entry per robot that moved), and the fleet's ``observations``, executed ``actions``
        and ``next_observations``. The pairs with ``teleop`` true are the humans' dataset D."""

    def train(self, t: int) -> Optional[int]:
        """Trains after fleet step ``t``; returns the gradient steps taken."""

    def pretrain(self, observations, actions) -> None:
        """The environment's offline demonstrations, when the scene's agent asks for some
        (``demonstrations: K``)."""


def _named(role: str, obj: Any):
    if obj is None:
        return None
    name = getattr(obj, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{role}: the object needs a `name` (the scene's Python((name: …)))")
    return (name, obj)


def _overrides(overrides: Optional[Mapping[str, Any]]) -> Optional[list]:
    """``{"fleet.humans": 2, "allocation": "Random"}`` as ``--set`` assignments. A string is RON
    text as ``--set`` takes it (``"Random"`` names the variant; ``'"x"'`` is a string)."""
    if overrides is None:
        return None
    out = []
    for path, value in overrides.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, (int, float)):
            text = repr(value)
        elif isinstance(value, str):
            text = value
        else:
            raise TypeError(f"overrides[{path!r}]: a number, a bool or RON text, not {type(value).__name__}")
        out.append(f"{path}={text}")
    return out


def run(
    scene: PathLike,
    *,
    steps: Optional[int] = None,
    seed: Optional[int] = None,
    overrides: Optional[Mapping[str, Any]] = None,
    out: Optional[PathLike] = None,
    trace: bool = False,
    signals: bool = False,
    force: bool = False,
    resume: bool = False,
    quiet: bool = False,
    environment: Optional[Environment] = None,
    agent: Optional[Agent] = None,
) -> Dict[str, Any]:
    """Runs a scene as ``fleet run`` does and returns its ``summary.json`` (with ``dir``).

    ``steps``, ``seed`` and ``overrides`` are ``--steps``, ``--seed`` and ``--set``; ``out``,
    ``trace``, ``signals``, ``force`` and ``resume`` the options of the same names (``signals``
    writes ``signals.bin``, which ``fleet signals`` reads) (``resume`` continues the
    interrupted run in ``out``). Progress is shown on stderr as on the command line. An exception
    raised by a Python environment or agent stops the run after the step under way and is
    raised here; the run's directory keeps its last saved state (``DIR.incomplete``).
    """
    return _fleet.run(
        os.fspath(scene),
        _overrides(overrides),
        seed,
        steps,
        None if out is None else os.fspath(out),
        trace,
        signals,
        force,
        resume,
        quiet,
        _named("environment", environment),
        _named("agent", agent),
    )


def check(
    scene: PathLike,
    *,
    overrides: Optional[Mapping[str, Any]] = None,
    environment: Optional[Environment] = None,
    agent: Optional[Agent] = None,
) -> str:
    """Checks a scene as ``fleet check`` does and returns it resolved (``fleet check --print``);
    warnings are printed on stderr. Raises :class:`SceneError`."""
    text, warnings = _fleet.check(
        os.fspath(scene), _overrides(overrides), _named("environment", environment), _named("agent", agent)
    )
    for warning in warnings:
        print(f"warning: {os.fspath(scene)}: {warning}", file=sys.stderr)
    return text


def eval(  # noqa: A001 - the command line's name
    scene: PathLike,
    *,
    policy: str = "agent",
    episodes: int = 100,
    checkpoint: Optional[PathLike] = None,
    overrides: Optional[Mapping[str, Any]] = None,
    environment: Optional[Environment] = None,
    agent: Optional[Agent] = None,
) -> Dict[str, Any]:
    """Rolls one policy out alone (``"supervisor"`` or ``"agent"``) as ``fleet eval`` does:
    ``episodes`` side by side, each until success, violation or the horizon. With a Python
    environment, at most its N episodes."""
    return _fleet.eval(
        os.fspath(scene),
        policy,
        episodes,
        None if checkpoint is None else os.fspath(checkpoint),
        _overrides(overrides),
        _named("environment", environment),
        _named("agent", agent),
    )


def sweep(
    sweep: PathLike,
    *,
    jobs: Optional[int] = None,
    out: Optional[PathLike] = None,
    force: bool = False,
    quiet: bool = False,
    overrides: Optional[Mapping[str, Any]] = None,
) -> Dict[str, Any]:
    """Runs a sweep file as ``fleet sweep`` does: its cells as processes of the package's
    ``fleet`` command, ``jobs`` at a time (so their scenes use the built-in or registered
    parts, not Python objects). Returns ``dir``, ``ran``, ``skipped`` and the summary table."""
    from ._cli import program

    return _fleet.sweep(
        os.fspath(sweep),
        _overrides(overrides),
        jobs,
        None if out is None else os.fspath(out),
        force,
        quiet,
        program(),
    )


def export(run_dir: PathLike) -> Dict[str, str]:
    """Writes the run's tables as Parquet files beside their sources — ``metrics.parquet``,
    ``trace.parquet`` (with a trace) and ``dataset.parquet`` (the humans' pairs, D) — and
    returns their paths by name."""
    return dict(_fleet.export(os.fspath(run_dir)))


def load(run_dir: PathLike) -> Dict[str, Any]:
    """The run's tables as ``pyarrow.Table``s by name (``metrics``, ``trace``, ``dataset``), the
    same as the Parquet files :func:`export` writes, read into memory: nothing is written into
    the run's directory. ``tables["metrics"].to_pandas()`` or ``polars.from_arrow(tables["metrics"])``
    read them without conversion."""
    import tempfile

    import pyarrow.parquet as pq

    with tempfile.TemporaryDirectory(prefix="fleet-load-") as scratch:
        written = dict(_fleet.export(os.fspath(run_dir), scratch))
        return {name: pq.read_table(path).combine_chunks() for name, path in written.items()}
