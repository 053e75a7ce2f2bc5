"""Weight design of the linear MPC on the sampled linear hardware loop.

The MPC's weights are this project's design (unlike the LQR's paper weights ``Q = 1``,
``R = 0.1``): per-pair state weights ``q_diag`` (gamma, r, delta, r_dot, delta_dot) with
``r = 0.1``, tuned on design criteria on the sampled linear loop, never on the scoreboard
(:func:`tune_weights`, :func:`damping_objective`):

* :data:`FAST_WEIGHTS` -- the fastest settle (1 cm/s, 1 cm) within ``||u|| <= a_max``: worst
  case over a 5 degree swing at rest (plant length 0.8 / 1 / 1.2 x the model's, exact states;
  nominal through the hardware estimator) and a constant 0.09 rad bias of the measured tray
  direction (what a 5 cm CoM offset does to the measurement; the integral mode must remove
  it).  It approaches the minimum-time damping bound (0.62 s from 5 degrees on the nonlinear
  model) while keeping the integral fast.  Its noise-induced tray speed (1 mm position noise
  through the hardware estimator, stationary RMS by a Lyapunov equation,
  :func:`hardware_jitter`) is 3.1 mm/s, within a third of the 1 cm/s settle speed.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from ...models import linearize_reduced
from ..base import saturate
from .linear import LinearMPC
from .qp import MPCConfig, default_blocks


# --------------------------------------------------------------------------- linear loop analysis
def unconstrained_gain(mpc: "LinearMPC", quiet: bool = False) -> np.ndarray:
    """The MPC's first move without active constraints, ``u_0 = -K x0``: ``K`` (2, nx) from the
    condensed QP (``z = -H^-1 G x0``; exact with move blocking, where ``K`` differs from the
    Riccati gain); ``quiet``: of the quiet QP (scheduled mode)."""
    qp = mpc.quiet_qp if quiet else mpc.qp
    nw = qp.n_u
    return np.linalg.solve(qp.H[:nw, :nw], qp.G[:nw, :qp.nx])[:2]


def _full_gain(K: np.ndarray) -> np.ndarray:
    """``K`` (2, 10) or (2, 8) without the integral, as (2, 10) on the full reduced state."""
    K = np.asarray(K, float)
    if K.shape == (2, 10):
        return K
    if K.shape == (2, 8):
        return np.hstack([np.zeros((2, 2)), K])
    raise ValueError(f"K must be 2x10 or 2x8, got shape {K.shape}")


def _plant(plant_length: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    A, B = linearize_reduced(plant_length)
    n = A.shape[0]
    M = sla.expm(np.block([[A, B], [np.zeros((2, n + 2))]]) * period)
    return M[:n, :n], M[:n, n:]


def hardware_loop_matrices(K: np.ndarray, plant_length: float, tray_distance: float, estimator,
                           period: float = 0.04) -> dict:
    """The sampled linear loop of a gain ``u = -K x_hat`` with the hardware measurement.

    Plant: the reduced linear pendulum of ``plant_length`` (m), exact ZOH at ``period``.
    Measurement: tray centre ``p = r + tray_distance * delta + n`` (xy, m) with white noise
    ``n``, through ``estimator`` (a :class:`~traydesign.controllers.measurement.Estimator`, or
    ``None`` for exact states); ``x_hat = [gamma, r, (p_hat - r) / L_t, r_dot, (v_hat - r_dot)
    / L_t]`` as :func:`traydesign.controllers.lqr.measured_state` linearized; pivot states exact
    (odometry).  Returns ``{"A": (n, n), "E": (n, 2), "speed": (2, n)}``: ``xi+ = A xi + E n``
    and the tray's xy velocity relative to the pivot ``L_t delta_dot = speed @ xi`` (m/s).
    """
    Ad, Bd = _plant(plant_length, period)
    K = _full_gain(K)
    Lt = float(tray_distance)
    Mp = np.zeros((2, 10))
    Mp[:, 2:4], Mp[:, 4:6] = np.eye(2), Lt * np.eye(2)
    speed = np.zeros((2, 10))
    speed[:, 8:10] = Lt * np.eye(2)
    if estimator is None:
        Acl = Ad - Bd @ K
        return {"A": Acl, "E": np.zeros((10, 2)), "speed": speed}  # exact states: no noise enters
    Ae, Be, Ce, De = estimator.linear_form(period)
    ne = len(Ae)
    I2 = np.eye(2)
    A_e, B_e = np.kron(I2, Ae), np.kron(I2, Be)  # states ordered [axis x (ne), axis y (ne)]
    Cp, Dp = np.kron(I2, Ce[:1]), np.kron(I2, De[:1])  # p_hat = Cp s + Dp p
    Cv, Dv = np.kron(I2, Ce[1:]), np.kron(I2, De[1:])
    # x_hat = Sx x + Sp p_hat + Sv v_hat
    Sx = np.zeros((10, 10))
    Sx[0:4, 0:4] = np.eye(4)
    Sx[6:8, 6:8] = np.eye(2)
    Sx[4:6, 2:4] = -I2 / Lt
    Sx[8:10, 6:8] = -I2 / Lt
    Sp = np.zeros((10, 2))
    Sp[4:6] = I2 / Lt
    Sv = np.zeros((10, 2))
    Sv[8:10] = I2 / Lt
    # with p = Mp x + n:  x_hat = (Sx + (Sp Dp + Sv Dv) Mp) x + (Sp Cp + Sv Cv) s + (Sp Dp + Sv Dv) n
    Dn = Sp @ Dp + Sv @ Dv
    Xx, Xs = Sx + Dn @ Mp, Sp @ Cp + Sv @ Cv
    A = np.block([[Ad - Bd @ K @ Xx, -Bd @ K @ Xs], [B_e @ Mp, A_e]])
    E = np.vstack([-Bd @ K @ Dn, B_e])
    return {"A": A, "E": E, "speed": np.hstack([speed, np.zeros((2, 2 * ne))])}


def hardware_jitter(K: np.ndarray, plant_length: float, tray_distance: float, estimator, sigma: float = 1e-3,
                    period: float = 0.04) -> float:
    """Stationary RMS (m/s) of the tray's speed relative to the pivot, ``||L_t delta_dot_xy||``,
    caused by white tray-position noise of std ``sigma`` (m, each axis) in the linear hardware
    loop of :func:`hardware_loop_matrices` (discrete Lyapunov equation).  ``inf`` if the loop is
    unstable."""
    m = hardware_loop_matrices(K, plant_length, tray_distance, estimator, period)
    if np.max(np.abs(np.linalg.eigvals(m["A"]))) >= 1:
        return math.inf
    X = sla.solve_discrete_lyapunov(m["A"], sigma**2 * m["E"] @ m["E"].T)
    return float(math.sqrt(max(0.0, np.trace(m["speed"] @ X @ m["speed"].T))))


def linear_settle_time(mpc: "LinearMPC", plant_length: float, tray_distance: float, estimator=None,
                       tilt_deg: float = 5.0, duration: float = 4.0, bias=(0.0, 0.0), speed_tol: float = 0.01,
                       position_tol: float = 0.01) -> float:
    """Settle time (s) of ``mpc`` (its QP, constraints active) on the sampled linear loop.

    The pivot starts at rest at the target with the tray tilted ``tilt_deg`` (degrees, a swing
    along x) and at rest; the plant is the linear pendulum of ``plant_length`` (m), the
    measurement is exact or, with ``estimator``, noise-free through it (its lag only).
    ``bias`` (2,): a constant error of the measured tray direction (rad), e.g. an unmodelled
    object offset.  Settled: ``||L_t delta_dot|| < speed_tol`` (m/s) and ``||r|| <
    position_tol`` (m) from that sample on; ``inf`` if not within ``duration``.
    """
    Ad, Bd = _plant(plant_length, mpc.cfg.dt)
    h, Lt = mpc.cfg.dt, float(tray_distance)
    x = np.zeros(10)
    x[4] = math.sin(math.radians(tilt_deg))
    bias = np.asarray(bias, float)
    s = None
    ok = []
    for _ in range(int(round(duration / h)) + 1):
        p = x[2:4] + Lt * (x[4:6] + bias)
        if estimator is None:
            p_hat, v_hat = p, x[6:8] + Lt * x[8:10]
        elif s is None:
            s, p_hat, v_hat = estimator.initial(p), p, np.zeros(2)
        else:
            s, p_hat, v_hat = estimator.update(s, p, h)
        xh = np.concatenate([x[0:4], (p_hat - x[2:4]) / Lt, x[6:8], (v_hat - x[6:8]) / Lt])
        u = saturate(mpc.control(xh if mpc.cfg.integral else xh[2:]), mpc.cfg.a_max)
        ok.append(Lt * np.linalg.norm(x[8:10]) < speed_tol and np.linalg.norm(x[2:4]) < position_tol)
        x = Ad @ x + Bd @ u
    bad = np.nonzero(~np.array(ok))[0]
    if not bad.size:
        return 0.0
    return math.inf if bad[-1] + 1 >= len(ok) else float((bad[-1] + 1) * h)


# --------------------------------------------------------------------------- tuned weights
REST_SPEED = 0.01  #: m/s, "at rest": tray speed relative to the pivot below this (the study's settle speed)
REST_POSITION = 0.01  #: m, "at the target": pivot closer than this

#: Fast-damping weights (gamma, r, delta, r_dot, delta_dot) per xy pair, ``r = 0.1``: the MPC's
#: design for settling quickly within ``||u|| <= a_max`` (approaching the minimum-time damping
#: bound) while removing an offset.  Tuning rule: :func:`tune_weights` (seed 0, 120 random
#: samples in :data:`WEIGHT_BOX` + pattern search) minimizing :func:`damping_objective` with
#: ``tilt_deg = 5``, ``offset_tilt = 0.09`` rad (the measured tray tilt of the scoreboard's 5 cm CoM
#: offset on the paper tray: 0.0906 rad), no noise bound, ``slack_weight = 1e7``, for the paper's
#: tray (model length 0.2988 m identified from the period, tray centre 0.3005 m below the pivot)
#: and the hardware estimator holt(0.4, 0.35).  Result (rounded weights, re-measured): worst
#: 1.24 s (the offset case; 5 degree swing: 0.96 s nominal, 0.72 / 1.12 s at plant length x0.8 /
#: x1.2, 0.88 s through the estimator).  The paper weights (q = 1) take 3.48 s for the swing and
#: 4.88 s for the offset; the minimum-time damping bound from 5 degrees (nonlinear model) is
#: 0.62 s.  Noise-induced relative tray speed with 1 mm noise through the estimator:
#: 3.1 mm/s RMS (:func:`hardware_jitter`), within a third of the settle speed without a bound
#: being imposed (paper weights: 5.4 mm/s).  Without the offset case the same search reaches
#: 0.88 s nominal / 1.00 s worst but 5.5 mm/s of noise and a 4 s integral mode.
FAST_WEIGHTS = (1.0e3, 78.5, 38.5, 3.82, 1e-3)
#: Near-rest ("quiet") weights of the scheduled MPC in a noisy loop (``MPCConfig.quiet_q_diag``):
#: :data:`FAST_WEIGHTS` times :data:`QUIET_SCALE` (the input ten times dearer), blended in below
#: the swing amplitudes of :func:`blend_amplitudes` (3x the amplitude the estimator's noise
#: alone shows at rest).  Why: with the fast weights alone a settled tray measured through 1.5-2
#: mm of noise is kept jittering at 2-10 mm/s with peaks over the 1 cm/s settle speed (the loop
#: feeds the noise back at full gain).  Measured on the robustness study's runs
#: (``studies.robustness.run_candidate``, fastest+mpc, ``hardware`` uncertainty, the Kalman filter
#: designed for 2 mm; without the schedule: ``loop_mpc_options`` giving no options), samples 0-119
#: plus the 4 of 400 that never settled: unsettled 4 of those 4 and 0 of the others without it;
#: with the schedule at scales 0.05 / 0.1 / 0.2 / 0.3: 0 / 0 / 0 / 1 unsettled, median task time
#: 4.12 / 4.04 / 4.02 / 4.03 s against 3.98 s, 90th percentile 5.29 / 5.26 / 5.24 / 5.24 s against
#: 5.84 s (0.1: the middle of the range that settles every sample); blending from 4x or 6x the
#: noise amplitude instead of 3x: median 4.25 / 4.49 s.
QUIET_SCALE = 0.1
QUIET_WEIGHTS = tuple(QUIET_SCALE * w for w in FAST_WEIGHTS)
TUNED_SLACK_WEIGHT = 1e7


def blend_amplitudes(estimator, sigma: float, period: float, tray_distance: float, omega: float,
                     k: float = 3.0) -> tuple[float, float]:
    """Scheduling amplitudes ``(a0, a1)`` (rad) of the scheduled MPC: ``a0 = k`` times the RMS of
    the swing amplitude the controller measures at rest from noise alone (estimator position
    and velocity noise, :meth:`Estimator.noise_std`, over both axes: ``sqrt(2 (s_p^2 + s_v^2 /
    omega^2)) / L_t``), so that noise seldom leaves the quiet QP, and ``a1 = 2 a0``."""
    sp, sv = estimator.noise_std(sigma, period)
    a = math.sqrt(2 * (sp**2 + (sv / omega) ** 2)) / tray_distance
    return k * a, 2 * k * a


# --------------------------------------------------------------------------- weight tuning
#: log10 box of the per-pair state weights (gamma, r, delta, r_dot, delta_dot) searched by
#: :func:`tune_weights`; the input weight is fixed at ``r = 0.1`` (only ratios matter).
WEIGHT_BOX = ((-2.0, -1.0, -1.0, -1.0, -3.0), (3.0, 6.0, 6.0, 5.0, 3.0))


def damping_objective(log_q, length: float, tray_distance: float, estimator, jitter_max: float | None = None,
                      plant_scales=(0.8, 1.0, 1.2), tilt_deg: float = 5.0, offset_tilt: float | None = None,
                      **cfg_kw) -> tuple[float, dict]:
    """Design criterion of the MPC weights ``q_diag = 10**log_q`` (5,), ``r = 0.1``.

    ``damping``: the worst :func:`linear_settle_time` from a ``tilt_deg`` swing over the plant
    lengths ``plant_scales * length`` with exact measurement and at the nominal length through
    ``estimator`` (noise-free), and, with ``offset_tilt`` (rad), from rest with that constant
    bias of the measured tray direction (what an unmodelled CoM offset does; the integral mode
    has to remove the pivot error it causes; 8 s runs).  ``jitter``: :func:`hardware_jitter` of the unconstrained gain
    with 1 mm noise through ``estimator``.  Objective = damping (s), ``inf`` if ``jitter >
    jitter_max``.  ``cfg_kw`` go to :class:`MPCConfig` (default horizon 2 s, move blocking).
    """
    kw = {"horizon": 2.0} | cfg_kw
    kw.setdefault("blocks", default_blocks(int(round(kw["horizon"] / kw.get("dt", 0.04)))))
    cfg = MPCConfig(length=length, q_diag=tuple(float(10.0 ** v) for v in log_q), r=0.1, **kw)
    mpc = LinearMPC(cfg, target_world=(0, 0, 0))
    jit = hardware_jitter(unconstrained_gain(mpc), length, tray_distance, estimator, period=cfg.dt)
    info = {"jitter": jit, "q_diag": cfg.q_diag}
    if jitter_max is not None and jit > jitter_max:
        return math.inf, info | {"damping": None}
    times = {f"exact x{s:g}": linear_settle_time(mpc, s * length, tray_distance, None, tilt_deg) for s in plant_scales}
    times["estimator"] = linear_settle_time(mpc, length, tray_distance, estimator, tilt_deg)
    if offset_tilt is not None:
        times["offset"] = linear_settle_time(mpc, length, tray_distance, None, 0.0, duration=8.0,
                                             bias=(offset_tilt, 0.0))
    worst = max(times.values())
    return worst, info | {"damping": worst, "times": times}


def tune_weights(length: float, tray_distance: float, estimator, jitter_max: float | None = None,
                 n_random: int = 120, n_rounds: int = 4, seed: int = 0, box=WEIGHT_BOX, **kw) -> dict:
    """Weights minimizing :func:`damping_objective` (ties: lower jitter): ``n_random`` log-uniform
    samples in :data:`WEIGHT_BOX`, then ``n_rounds`` of a coordinate pattern search from the best
    (steps 0.5, 0.25, ... decades).  Deterministic for a ``seed``.  Returns ``{"log_q", "q_diag",
    "damping", "jitter", "times", "evaluations"}``."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(box[0], float), np.array(box[1], float)
    n_eval = 0

    def f(x):
        nonlocal n_eval
        n_eval += 1
        obj, info = damping_objective(x, length, tray_distance, estimator, jitter_max, **kw)
        return (obj, info["jitter"]), info

    best_x, (best_key, best_info) = None, ((math.inf, math.inf), None)
    for _ in range(n_random):
        x = rng.uniform(lo, hi)
        key, info = f(x)
        if key < best_key:
            best_x, best_key, best_info = x, key, info
    step = 0.5
    for _ in range(n_rounds):
        improved = True
        while improved:
            improved = False
            for i in range(len(best_x)):
                for sgn in (1, -1):
                    x = best_x.copy()
                    x[i] = np.clip(x[i] + sgn * step, lo[i], hi[i])
                    key, info = f(x)
                    if key < best_key:
                        best_x, best_key, best_info, improved = x, key, info, True
        step /= 2
    return {"log_q": [round(float(v), 4) for v in best_x], "q_diag": best_info["q_diag"],
            "damping": best_info["damping"], "jitter": best_info["jitter"], "times": best_info.get("times"),
            "evaluations": n_eval}

