"""Model predictive control of the hanging tray.

* :mod:`.qp` -- the problem: :class:`MPCConfig`, the friction surrogate (:func:`shear_model`)
  and the condensed QP (:func:`build_qp`);
* :mod:`.workspace` -- a persistent, hot-started daqp workspace of one condensed QP;
* :mod:`.linear` -- the controller :class:`LinearMPC` (and :func:`make_mpc`,
  :func:`make_safety_filter`);
* :mod:`.tuning` -- its weight design on the sampled linear hardware loop
  (:data:`FAST_WEIGHTS`, :func:`tune_weights`);
* :mod:`.nonlinear` -- :class:`NonlinearMPC`, the same task on the nonlinear model.
"""

from .linear import LinearMPC, gravity_period, make_mpc, make_safety_filter
from .nonlinear import NL_SOLVERS, NonlinearMPC
from .qp import (CODEGEN_PLUGINS, CondensedQP, MPCConfig, ShearModel, build_qp, default_blocks, discretize,
                 shear_model, state_weights)
from .tuning import (FAST_WEIGHTS, QUIET_WEIGHTS, REST_POSITION, REST_SPEED, TUNED_SLACK_WEIGHT, WEIGHT_BOX, blend_amplitudes,
                     damping_objective, hardware_jitter, hardware_loop_matrices, linear_settle_time, tune_weights,
                     unconstrained_gain)
from .workspace import QPWorkspace

__all__ = ["CODEGEN_PLUGINS", "CondensedQP", "FAST_WEIGHTS", "LinearMPC", "MPCConfig", "NL_SOLVERS", "NonlinearMPC",
           "QPWorkspace", "QUIET_WEIGHTS", "REST_POSITION", "REST_SPEED", "ShearModel", "TUNED_SLACK_WEIGHT", "WEIGHT_BOX",
           "blend_amplitudes", "build_qp", "damping_objective", "default_blocks", "discretize", "gravity_period",
           "hardware_jitter", "hardware_loop_matrices", "linear_settle_time", "make_mpc", "make_safety_filter",
           "shear_model", "state_weights", "tune_weights", "unconstrained_gain"]
