"""Upper limits on every size a user can set, each with the reason it exists.

One place for all of them: the API checks them (``ValueError``) and the command line shows them
in its one-line errors before any work starts, so a mistyped ``1e9`` is refused at once instead
of filling the memory or running for hours.  Each limit is a :class:`Limit`: its value, unit and
why; :func:`check_count` / :func:`check_range` raise with that reason.

The values are far beyond any use of this workbench (the paper's experiments, the studies and
the hardware loop stay one to three orders of magnitude below them) and well below what would
exhaust a laptop: raise one here, with its reason, if a real use needs more.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


@dataclass(frozen=True)
class Limit:
    """``value`` (in ``unit``) and ``why`` it is the limit."""

    value: float
    unit: str
    why: str

    def text(self) -> str:
        v = f"{int(self.value):,}" if float(self.value).is_integer() else f"{self.value:g}"
        return f"{v}{' ' + self.unit if self.unit else ''}"


# --- simulation ----------------------------------------------------------------------------
#: steps of one simulation (duration / dt); each step stores ~60 floats of series
SIM_STEPS = Limit(200_000, "steps", "2,000 s at the default 10 ms: about 15 s of computation and 100 MB of series "
                  "per run")
#: the time step must resolve the tray's swing: at least this many steps per small-swing period
STEPS_PER_SWING = Limit(20, "steps per swing period",
                        "coarser steps miss the swing; the semi-implicit Euler step goes unstable near 2 rad per step")
#: a generated controller's base period must sample the swing at least this often
PERIODS_PER_SWING = Limit(10, "periods per swing period", "a slower loop cannot damp the swing it samples (25 Hz "
                          "gives 27 per period of the paper's tray)")
#: profile acceleration of the base
ACCEL = Limit(100.0, "m/s^2", "about 10 g, beyond any mobile base; the model ignores what would break first")

# --- physical parameters (checked when a configuration is made or loaded) -------------------
PARAM_RANGES = {  # name -> (smallest, largest, unit, why)
    "length": (1e-3, 10.0, "m", "ropes from 1 mm to 10 m"),
    "size": (1e-4, 10.0, "m", "bodies from 0.1 mm to 10 m"),
    "mass": (1e-4, 1000.0, "kg", "0.1 g to a tonne"),
    "mu": (0.0, 10.0, "", "friction coefficients of real materials stay below ~2; larger ones make the friction "
                          "problem badly scaled"),
}
#: ropes anchored on the tray rim
ROPES = Limit(64, "ropes", "each rope is a variable of the friction problem at every step")
#: contact points on a cylinder's base rim
CONTACTS = Limit(64, "contacts", "each contact is three variables of the friction problem at every step")

# --- code generation -----------------------------------------------------------------------
#: tray-position noise a generated step's estimator may be designed for (each axis)
NOISE_STD = Limit(0.05, "m", "5 cm of noise on a tray position is no tray measurement; a Kalman gain designed for "
                  "it barely looks at the measurement")
#: MPC prediction steps (horizon / period): the condensed QP grows with their square
MPC_STEPS = Limit(150, "prediction steps", "6 s at 25 Hz, generated in ~7 s with a 2 MB solver arena; the "
                  "condensed QP grows with the square of the steps, 1,000 s would need ~93 GiB")
#: daqp iterations of one QP solve (an MPC's per-step budget is at most this)
QP_ITERATIONS = Limit(1000, "iterations", "daqp's own limit per solve (its default settings); a solve of the MPC's "
                      "QP needs at most a few hundred")
#: random inputs of the codegen verification
VERIFY = Limit(200_000, "inputs", "each input is one Python and one C evaluation, about 1 ms for the MPC, and all are kept for "
               "the comparison")
#: periods of a planned move (its table is compiled into the generated function)
PLAN_PERIODS = Limit(250, "periods", "10 s at 25 Hz; the plan is one IPOPT solve over all of them (a 5 m plan takes "
                     "~15 s; a 55 m one ran 2.5 min and did not converge) and a table in the generated C")
#: shortest base period of a generated controller
PERIOD_MIN = Limit(1e-3, "s", "a 1 kHz base loop; shorter periods turn the finite differences into noise")

# --- runs of many things ---------------------------------------------------------------------
#: repeats of a benchmark
REPEATS = Limit(100, "repeats", "a nominal run takes ~0.1 s on the fast path and ~2 s on CVXPY")
#: samples of a Monte Carlo study (each one a full simulation of a task)
SAMPLES = Limit(100_000, "samples", "each is a full simulation, ~0.2 s: 100,000 take hours on a laptop")
#: worker processes
JOBS = Limit(256, "worker processes", "each loads numpy, CasADi and the simulator, ~200 MB resident; more than the cores only adds overhead")
#: seconds allowed to connect to a Dask scheduler and see a worker (connect, handshake, first worker)
SCHEDULER_TIMEOUT = Limit(3600.0, "s", "an hour covers any cluster that is starting up; beyond it a typo in the "
                          "address would keep a run waiting without saying so")
#: indentation of --json output
INDENT = Limit(16, "spaces", "wider indents help no reader")


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    f = float(value)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {value}")
    return f


def check_count(name: str, value, limit: Limit, minimum: int = 1) -> int:
    """``value`` as an int in ``[minimum, limit]``; ``ValueError`` naming ``name`` and the limit's reason."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    if value > limit.value:
        raise ValueError(f"{name}: {value:,} is above the limit of {limit.text()} ({limit.why})")
    return value


def check_at_most(name: str, value, limit: Limit) -> float:
    """``value`` (a finite number) at most ``limit``; ``ValueError`` with the limit's reason."""
    f = _number(name, value)
    if f > limit.value:
        raise ValueError(f"{name}: {value:g} {limit.unit} is above the limit of {limit.text()} ({limit.why})")
    return f


def check_param(name: str, value, kind: str, positive: bool = True) -> float:
    """A physical parameter within :data:`PARAM_RANGES` ``[kind]``."""
    lo, hi, unit, why = PARAM_RANGES[kind]
    f = _number(name, value)
    u = f" {unit}" if unit else ""
    if positive and f <= 0:
        raise ValueError(f"{name} must be positive, got {value}")
    if f < lo or f > hi:
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}]{u} ({why}), got {value:g}")
    return f


def check_resolves(name: str, dt: float, swing_period: float, limit: Limit) -> None:
    """``ValueError`` unless ``dt`` is at most ``swing_period / limit`` (s)."""
    if dt > swing_period / limit.value:
        raise ValueError(f"{name}: {dt:g} s cannot resolve the swing: its small-swing period is {swing_period:.3g} s "
                         f"and a step may be at most 1/{limit.value:g} of it, {swing_period / limit.value:.3g} s "
                         f"({limit.why})")


def steps(name: str, duration: float, dt: float, limit: Limit = SIM_STEPS) -> int:
    """``round(duration / dt)`` steps, refused above ``limit`` before anything is allocated."""
    n = duration / dt
    if not n <= limit.value + 0.5:
        raise ValueError(f"{name}: {duration:g} s at dt = {dt:g} s is {n:,.0f} steps, above the limit of "
                         f"{limit.text()} ({limit.why})")
    return max(1, int(round(n)))
