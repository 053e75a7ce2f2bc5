"""What every physics engine shares: the plant protocol, the one simulation loop, the result.

An engine is a *plant*: an object with ``reset`` / ``observe`` / ``step`` (:class:`PlantProtocol`).
:func:`run` drives any plant with any controller of :mod:`traydesign.controllers.base` and
records one :class:`SimResult`, the same fields and units for every engine.  Two plants
implement the protocol: :class:`traydesign.sim.Plant` (the rigid-object model integrated by the
Lie-Euler scheme, with the friction-margin SOCP ``s*`` at every step) and
:class:`traydesign.sim_mujoco.MujocoPlant` (MuJoCo's contact model: the object may slide).

Each step of :func:`run`: ``obs = plant.observe()`` (the state at ``t_k = k dt``, recorded),
``u = controller(t_k, Observation(...))`` (the pivot acceleration, world frame, m/s^2, checked),
``plant.step(t_k, u, dt)`` (the engine's own outputs of that step, recorded; the plant advances
to ``t_{k+1}``).

Frames: world z up, ``g = [0, 0, -9.81]``; the tray (body) frame is the tray body's, origin at
the pivot, aligned with the world at rest (:mod:`traydesign.params`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, NamedTuple, Protocol

import numpy as np

from . import __version__, limits
from .controllers.base import Controller, Observation
from .io import atomic_savez, jsonable
from .models import so3_exp_rows, so3_log, tray_tilt_rad
from .params import TraySystem, from_dict, to_dict


# --------------------------------------------------------------------------- input checks
def positive(name: str, val) -> float:
    """``val`` as a float; ``ValueError`` naming ``name`` unless it is a finite number > 0."""
    if isinstance(val, bool):
        raise ValueError(f"{name} must be a positive number, got {val!r}")
    try:
        f = float(val)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {val!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be a positive number, got {val}")
    return f


def vec3(name: str, val) -> np.ndarray:
    """``val`` as a new float array of shape (3,); ``ValueError`` naming ``name`` unless it is
    3 finite numbers."""
    try:
        a = np.asarray(val, dtype=float)
    except (TypeError, ValueError, OverflowError):  # not numbers, or an integer beyond any float
        raise ValueError(f"{name} must be 3 finite numbers, got {val!r}") from None
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {val!r}")
    return a.copy()


def optional_vec3(name: str, val) -> np.ndarray | None:
    return None if val is None else vec3(name, val)


# --------------------------------------------------------------------------- protocol
class PlantState(NamedTuple):
    """The state a plant reports at one sample, world frame unless said.

    ``r``, ``r_dot``: pivot (m, m/s); ``C`` (3, 3): tray orientation (tray body to world);
    ``omega``: tray angular velocity, tray frame (rad/s); ``r_tray``, ``v_tray``: the tray body's
    CoM (m, m/s); ``extra``: the plant's own per-sample values, in the order of its
    :attr:`PlantProtocol.observed` channels.  (A tuple rather than a dataclass: one is made per
    step of the loop.)
    """

    r: np.ndarray
    r_dot: np.ndarray
    C: np.ndarray
    omega: np.ndarray
    r_tray: np.ndarray
    v_tray: np.ndarray
    extra: tuple = ()


class Channel(NamedTuple):
    """A per-sample quantity a plant adds to the record: its ``name``, the ``shape`` of one
    sample and the ``fill`` of samples the plant gives no value for (``None``)."""

    name: str
    shape: tuple[int, ...] = ()
    fill: float = 0.0


class StepOutput(NamedTuple):
    """What one :meth:`PlantProtocol.step` gives: the values of its :attr:`PlantProtocol.stepped`
    channels (``None`` for no value) and whether the step ``violated`` the engine's validity
    condition (the rigid model: ``s* < 0``, the object would start to slide)."""

    values: tuple = ()
    violated: bool = False


class PlantProtocol(Protocol):
    """An engine as :func:`run` drives it.

    Attributes
    ----------
    system : TraySystem
    mode : str
        ``'hanging'``, ``'static'`` or, for the rigid model, ``'point-mass'``.
    engine : str
        The engine's name in results (``'traydesign'``, ``'mujoco'``).
    observed, stepped : tuple of Channel
        The plant's own per-sample outputs of :meth:`observe` and of :meth:`step`.
    keeps_matrices : bool
        ``True``: the result keeps the (N, 3, 3) orientations the plant reports (its ``C`` is
        them); ``False``: it keeps only their rotation vectors and ``C`` is their exponential.
    """

    system: TraySystem
    mode: str
    engine: str
    observed: tuple[Channel, ...]
    stepped: tuple[Channel, ...]
    keeps_matrices: bool

    def prepare(self, dt: float, n_steps: int) -> None:
        """``ValueError`` unless the engine can take ``n_steps`` control steps of ``dt`` s."""

    def reset(self, initial_rotvec: np.ndarray | None, initial_omega_body: np.ndarray | None,
              rest_rotvec: np.ndarray | None) -> None:
        """Back to the start: the pivot at the origin at rest; tray and object at rest in the
        orientation ``rest_rotvec`` (rad, default level: an equilibrium, e.g. that of an offset
        object), then turned about the pivot by ``initial_rotvec`` (rad, world frame) and set
        turning at ``initial_omega_body`` (rad/s, tray frame); all ignored for a rigidly held
        tray."""

    def observe(self) -> PlantState:
        """The current state (fresh arrays or ones the plant will not change again)."""

    def step(self, t: float, u_world: np.ndarray, dt: float) -> StepOutput:
        """Advance from ``t`` by ``dt`` s with the pivot acceleration ``u_world`` (3, world,
        m/s^2, finite) held."""

    def describe(self) -> dict[str, Any]:
        """The plant's settings and the run's own counters, for the result's ``meta``."""

    def fields(self, recorded: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The result fields (``tensions`` and the engine's optional ones) from the recorded
        channels."""


# --------------------------------------------------------------------------- the loop
def run(plant: PlantProtocol, controller: Controller, duration: float = 16.0, dt: float = 0.01, *,
        initial_rotvec: np.ndarray | None = None, initial_omega_body: np.ndarray | None = None,
        rest_rotvec: np.ndarray | None = None, target_world: np.ndarray | None = None,
        stop_on_violation: bool = False,
        progress: Callable[[int, int], None] | None = None, meta: dict[str, Any] | None = None) -> "SimResult":
    """Run ``controller`` on ``plant`` for ``duration`` s with control step ``dt``.

    Parameters
    ----------
    plant : PlantProtocol
        The engine (it is reset first).
    controller : Controller
        ``reset()`` is called once before the first step; ``__call__(t, obs)`` must return 3
        finite numbers, the pivot acceleration (world frame, m/s^2), held over the step.  The
        observation holds copies of the pivot state, so a controller cannot change it.
    duration, dt : float
        Seconds; ``round(duration / dt)`` steps (at most :data:`traydesign.limits.SIM_STEPS`).
    initial_rotvec, initial_omega_body, rest_rotvec : array (3,), optional
        The start (:meth:`PlantProtocol.reset`): the rest orientation, the turn away from it
        (rotation vectors, rad) and the angular velocity (tray frame, rad/s).
    target_world : array (3,), optional
        Desired final pivot position (world, m), for :attr:`SimResult.pivot_error_final`.
    stop_on_violation : bool
        Stop after the first step that violates the engine's validity condition
        (:class:`StepOutput`); ``final`` is then the state at that step.
    progress : callable(k, n), optional
        Called after each step with the steps done and the total.
    meta : dict, optional
        Extra metadata stored with the result.
    """
    duration, dt = positive("duration", duration), positive("dt", dt)
    if dt > duration:
        raise ValueError(f"dt must not exceed duration ({dt} > {duration})")
    n = limits.steps("duration", duration, dt)
    plant.prepare(dt, n)
    x0 = optional_vec3("initial_rotvec", initial_rotvec)
    w0 = optional_vec3("initial_omega_body", initial_omega_body)
    x_rest = optional_vec3("rest_rotvec", rest_rotvec)
    tgt = optional_vec3("target_world", target_world)
    T = np.arange(n) * dt
    U, R, RD, W, RT, VT = (np.zeros((n, 3)) for _ in range(6))
    CS = np.zeros((n, 3, 3))
    obs_rec = [np.full((n, *c.shape), c.fill) for c in plant.observed]
    step_rec = [np.full((n, *c.shape), c.fill) for c in plant.stepped]
    plant.reset(x0, w0, x_rest)
    controller.reset()
    wall0 = time.perf_counter()
    k_end = n
    observe, step, isfinite = plant.observe, plant.step, math.isfinite  # local names: this loop is hot
    s = observe()
    stopped = None
    for k in range(n):
        t = k * dt  # == T[k], as a Python float
        R[k], RD[k], W[k], RT[k], VT[k], CS[k] = s.r, s.r_dot, s.omega, s.r_tray, s.v_tray, s.C
        if obs_rec:
            for arr, v in zip(obs_rec, s.extra):
                arr[k] = v
        u = controller(t, Observation(t, s.r.copy(), s.r_dot.copy(), s.r_tray, s.v_tray))
        try:
            u = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"controller: must return 3 numbers, got {u!r} at t = {t:g} s") from None
        if u.shape != (3,) or not (isfinite(u[0]) and isfinite(u[1]) and isfinite(u[2])):
            _refuse_input(u, t)
        U[k] = u
        values, violated = step(t, u, dt)
        if step_rec:
            for arr, v in zip(step_rec, values):
                if v is not None:
                    arr[k] = v
        if progress is not None:
            progress(k + 1, n)
        if stop_on_violation and violated:
            k_end, stopped = k + 1, s
            break
        s = observe()
    wall = time.perf_counter() - wall0
    if stopped is None:
        t_final = k_end * dt
    else:
        s, t_final = stopped, float(T[k_end - 1])
    final = {"t": np.array(t_final), "r": np.array(s.r), "r_dot": np.array(s.r_dot), "C": np.array(s.C),
             "omega": np.array(s.omega), "r_tray": s.r_tray, "v_tray": s.v_tray}
    md = {"engine": plant.engine, "system": to_dict(plant.system), "mode": plant.mode, "dt": dt,
          "duration": duration, **plant.describe(), "version": __version__, "wall_s": wall, "steps": k_end,
          "stopped_on_violation": bool(k_end < n), "target_world": None if tgt is None else [float(v) for v in tgt]}
    md.update(meta or {})
    sl = slice(0, k_end)
    recorded = {c.name: a[sl] for c, a in zip(plant.observed + plant.stepped, obs_rec + step_rec)}
    RV = so3_log(CS[sl]) if k_end else np.zeros((0, 3))
    return SimResult(T[sl], U[sl], R[sl], RD[sl], RV, W[sl], RT[sl], VT[sl], final=final, meta=md,
                     C_kept=CS[sl] if plant.keeps_matrices else None, **plant.fields(recorded))


def _refuse_input(u: np.ndarray, t: float) -> None:
    """The ``ValueError`` for a controller output that is not 3 finite numbers."""
    if u.shape != (3,):
        raise ValueError(f"controller: must return shape (3,), got {u.shape} at t = {t:g} s")
    raise ValueError(f"controller: returned a non-finite acceleration {u} at t = {t:g} s")


# --------------------------------------------------------------------------- the result
@dataclass
class SimResult:
    """Time series of one run on any engine, N samples at ``t_k = k dt`` (state before step k).

    Every engine: ``u`` (N, 3, world, m/s^2, held over step k); ``r``, ``r_dot`` (pivot, world,
    m, m/s); ``rotvec`` (N, 3, the tray orientation as a rotation vector, rad; :attr:`C` the
    matrices); ``omega`` (N, 3, tray frame, rad/s); ``r_tray``, ``v_tray`` (N, 3, world: the tray
    body's CoM); ``tensions`` (N, n_a, N; n_a = 0 for a static tray).  ``final``: ``t``, ``r``,
    ``r_dot``, ``C``, ``omega``, ``r_tray``, ``v_tray`` after the last step (at a stop on
    violation: the state at the violating step).  ``meta``: engine, system, mode, dt, duration,
    the engine's settings, version, ``wall_s``, ``steps``, ``target_world`` and whatever the
    caller added.

    The rigid-object engine (:mod:`traydesign.sim`) only, ``None`` on the others: ``s_star``
    (N, N; ``-inf`` where the ropes cannot carry the demand, NaN on a solver error) and
    ``f_contact`` (N, n_c, 3, tray frame, N; NaN where no solve succeeded).  MuJoCo
    (:mod:`traydesign.sim_mujoco`) only: ``obj_disp`` (N, 3, the object's displacement from its
    settled place, tray frame, m) and ``obj_yaw`` (N, its rotation about the tray normal, rad).
    ``C_kept``: the engine's own (N, 3, 3) orientations when it keeps them
    (:attr:`PlantProtocol.keeps_matrices`), else ``None``; read :attr:`C`.
    """

    t: np.ndarray
    u: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    rotvec: np.ndarray
    omega: np.ndarray
    r_tray: np.ndarray
    v_tray: np.ndarray
    tensions: np.ndarray
    final: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    s_star: np.ndarray | None = None
    f_contact: np.ndarray | None = None
    obj_disp: np.ndarray | None = None
    obj_yaw: np.ndarray | None = None
    C_kept: np.ndarray | None = field(default=None, repr=False)

    ARRAYS = ("t", "u", "r", "r_dot", "rotvec", "omega", "r_tray", "v_tray", "tensions", "s_star", "f_contact",
              "obj_disp", "obj_yaw")

    # -- orientation and swing --------------------------------------------------------
    @cached_property
    def C(self) -> np.ndarray:
        """Tray orientation per sample, (N, 3, 3), tray body to world: the engine's own matrices
        when it keeps them (MuJoCo), else the exponential of :attr:`rotvec`."""
        return self.C_kept if self.C_kept is not None else so3_exp_rows(self.rotvec)

    @property
    def tray_tilt(self) -> np.ndarray:
        """Tilt of the tray's normal from world z per sample, (N,), rad
        (:func:`traydesign.models.tray_tilt_rad`)."""
        return tray_tilt_rad(self.C)

    @property
    def tray_tilt_deg_max(self) -> float:
        """Largest :attr:`tray_tilt` of the run, deg (0 for an empty run)."""
        return float(np.degrees(np.max(self.tray_tilt))) if len(self.t) else 0.0

    # -- the pivot and the tray at rest --------------------------------------------------
    @property
    def target_world(self) -> np.ndarray | None:
        """The desired final pivot position (3, world, m) the run was given, or ``None``."""
        tgt = self.meta.get("target_world")
        return None if tgt is None else np.asarray(tgt, dtype=float)

    @property
    def pivot_error_final(self) -> float | None:
        """Horizontal distance of the final pivot position from the target (m); ``None``
        without a target."""
        tgt = self.target_world
        if tgt is None:
            return None
        return float(np.linalg.norm((self.final["r"] - tgt)[:2]))

    @property
    def tray_speed_final(self) -> float:
        """Final speed of the tray CoM, world frame (m/s)."""
        return float(np.linalg.norm(self.final["v_tray"]))

    def relative_tray_speed(self) -> np.ndarray:
        """Speed of the tray CoM relative to the pivot, shape (N,), m/s."""
        return np.linalg.norm(self.v_tray - self.r_dot, axis=1)

    def sample_at(self, t: float) -> int:
        """Index of the first sample at or after ``t`` (s), the last one if ``t`` is past the end."""
        return min(int(math.ceil(t / self.meta["dt"] - 1e-9)), len(self.t) - 1)

    def rest_speed_after(self, t: float) -> float:
        """Largest :meth:`relative_tray_speed` from the sample at ``t`` (s) on, m/s: how still
        the tray is after a move that ends at ``t``."""
        return float(np.max(self.relative_tray_speed()[self.sample_at(t):]))

    def settling_time(self, t_from: float, threshold: float = 0.01) -> float | None:
        """First time ``>= t_from`` from which the tray's speed relative to the pivot stays
        below ``threshold`` (m/s) to the end of the run; ``None`` if never."""
        return settling_time(self.t, self.relative_tray_speed(), t_from, threshold)

    # -- the friction margin (rigid-object engine) ----------------------------------------
    @property
    def s_min(self) -> float | None:
        """Smallest friction margin along the run (N); ``nan`` if no solve succeeded; ``None``
        on an engine without the margin."""
        if self.s_star is None:
            return None
        s = self.s_star[np.isfinite(self.s_star) | (self.s_star == -np.inf)]
        return float(np.min(s)) if s.size else math.nan

    @property
    def t_fail(self) -> float | None:
        """First time with ``s* < 0`` (s), or ``None``."""
        if self.s_star is None:
            return None
        bad = np.nonzero(self.s_star < 0)[0]
        return float(self.t[bad[0]]) if bad.size else None

    @property
    def solver_errors(self) -> int:
        """Steps whose friction problem the solver failed on (their ``s_star`` is NaN)."""
        if self.s_star is None:
            return 0
        return int(self.meta.get("solver_errors", int(np.isnan(self.s_star).sum())))

    @property
    def margin_established(self) -> bool:
        """``True`` when the run has a margin and every step's friction problem was solved: only
        then is :attr:`s_min` the run's margin (a failed solve could hide a violation)."""
        return self.s_star is not None and self.solver_errors == 0

    # -- the object on the tray (MuJoCo) --------------------------------------------------
    @property
    def slip(self) -> np.ndarray | None:
        """Distance of the object from its initial place in the tray's plane, (N,), m."""
        return None if self.obj_disp is None else np.linalg.norm(self.obj_disp[:, :2], axis=1)

    @property
    def slip_max_m(self) -> float | None:
        """Largest :attr:`slip`, m (0 for an empty run)."""
        if self.obj_disp is None:
            return None
        return float(np.max(self.slip)) if len(self.t) else 0.0

    @property
    def yaw_max_rad(self) -> float | None:
        """Largest rotation of the object about the tray normal, rad."""
        if self.obj_yaw is None:
            return None
        return float(np.max(np.abs(self.obj_yaw))) if len(self.t) else 0.0

    def summary(self) -> dict[str, Any]:
        """The run in a few numbers (the engine's own ones where it has them)."""
        out: dict[str, Any] = {}
        if self.s_star is not None:
            out.update(s_min=self.s_min, t_fail=self.t_fail, margin_established=self.margin_established)
        if self.obj_disp is not None:
            out.update(object_slip_max_m=self.slip_max_m, object_yaw_max_rad=self.yaw_max_rad)
        out.update(pivot_error_final=self.pivot_error_final, tray_speed_final=self.tray_speed_final,
                   steps=int(len(self.t)), wall_s=self.meta.get("wall_s"), swing_deg_max=self.tray_tilt_deg_max)
        return out

    # -- storage ----------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """npz of the series, with the metadata (parameters, version) as embedded JSON."""
        arrays = {k: getattr(self, k) for k in self.ARRAYS if getattr(self, k) is not None}
        if self.C_kept is not None:
            arrays["C"] = self.C_kept
        arrays.update({f"final_{k}": v for k, v in self.final.items()})
        arrays["meta_json"] = np.array(json.dumps(jsonable(self.meta)))
        atomic_savez(Path(path), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "SimResult":
        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data.pop("meta_json")))
        final = {k[6:]: data.pop(k) for k in list(data) if k.startswith("final_")}
        return cls(**{k: data.get(k) for k in cls.ARRAYS}, final=final, meta=meta, C_kept=data.get("C"))

    @property
    def system(self) -> TraySystem:
        return from_dict(self.meta["system"])


def settling_time(t: np.ndarray, rel_speed: np.ndarray, t_from: float, threshold: float = 0.01) -> float | None:
    """First time ``>= t_from`` of ``t`` (N,) from which ``rel_speed`` (N,) stays below
    ``threshold`` to the end; ``None`` if never."""
    idx = np.nonzero(t >= t_from - 1e-9)[0]
    if not idx.size:
        return None
    above = np.nonzero(rel_speed[idx] >= threshold)[0]
    if not above.size:
        return float(t[idx[0]])
    k = idx[above[-1]] + 1
    return float(t[k]) if k < len(t) else None
