"""IPOPT, as bundled in casadi's wheels, driven by a ``SparseNLP``'s JAX functions.

casadi is the carrier only: its ``nlpsol("ipopt")`` gets the objective and constraints as
``casadi.Callback`` objects whose Jacobians are again callbacks (JAX's ``jacobian``
values on the transcription's pattern), and the Lagrangian Hessian as the ``hess_lag``
function (JAX's ``hessian`` values on the upper triangle).  No derivative is computed by
casadi or by finite differences.  ``pip install 'uavwind[optimal]'`` installs it.
"""

from __future__ import annotations

import threading
import time
from typing import NamedTuple

import numpy as np

from uavwind.errors import SetupError
from uavwind.optimal.sparse import SparseNLP


class Solution(NamedTuple):
    """IPOPT's answer.

    Attributes:
        z: the final point (n,).
        objective: f(z).
        status: IPOPT's return status, e.g. ``"Solve_Succeeded"``, ``"Infeasible_Problem_Detected"``.
        success: whether IPOPT converged to a point satisfying its tolerances.
        iterations: IPOPT iterations.
        wall_s: wall time of the solve [s] (compiles of the JAX functions included).
        constraint_multipliers: (m,) lambda_g at z.
    """

    z: np.ndarray
    objective: float
    status: str
    success: bool
    iterations: int
    wall_s: float
    constraint_multipliers: np.ndarray


def _casadi():
    try:
        import casadi
    except ImportError:
        raise SetupError("optimal control needs casadi (it carries IPOPT): pip install 'uavwind[optimal]'") from None
    return casadi


def require_solver() -> None:
    """Raise ``SetupError`` (with the install command) unless casadi, which carries IPOPT, imports."""
    _casadi()


def _sparsity(ca, pattern):
    return ca.Sparsity.triplet(pattern.shape[0], pattern.shape[1], pattern.rows.tolist(), pattern.cols.tolist())


def _callback_class(ca):
    class Callback(ca.Callback):
        """Outputs ``evaluate(x)`` on given sparsities; optionally a Jacobian callback."""

        def __init__(self, name, n, outputs, evaluate, jacobian=None, extra_inputs=()):
            ca.Callback.__init__(self)
            self.n, self.outputs, self.evaluate, self.jacobian = n, outputs, evaluate, jacobian
            self.extra_inputs = list(extra_inputs)
            self._children = []
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 2 + len(self.extra_inputs)

        def get_n_out(self):
            return len(self.outputs)

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(self.n, 1) if i == 0 else (ca.Sparsity.dense(0, 1) if i == 1 else self.extra_inputs[i - 2])

        def get_sparsity_out(self, i):
            return self.outputs[i]

        def eval(self, args):
            values = self.evaluate(*[np.asarray(a, dtype=float).ravel() for a in (args[:1] + args[2:])])
            return [ca.DM(sp, np.asarray(v, dtype=float).ravel().tolist()) for sp, v in zip(self.outputs, values)]

        def has_jacobian(self):
            return self.jacobian is not None

        # Without these casadi takes the Jacobian to be dense and projects the callback's
        # values onto it: IPOPT then factorizes a dense (m, n) block (348,486 nonzeros for
        # the 41-node window_energy, against the transcription's 14,205).
        def has_jac_sparsity(self, oind, iind):
            return self.jacobian is not None

        def get_jac_sparsity(self, oind, iind, symmetric):
            return self.jacobian[0] if iind == 0 else ca.Sparsity(self.outputs[oind].nnz(), 0)

        def get_jacobian(self, name, inames, onames, opts):
            sparsity, values = self.jacobian
            child = Callback(name + "_values", self.n, [sparsity, ca.Sparsity(self.outputs[0].size1(), 0)],
                             lambda x: [values(x), []])
            self._children.append(child)  # casadi holds a reference only; keep it alive
            x, p = ca.MX.sym("x", self.n), ca.MX.sym("p", 0)
            nominal = ca.MX.sym("out", self.outputs[0])
            return ca.Function(name, [x, p, nominal], child(x, p), inames, onames, opts)

    return Callback


def solve(nlp: SparseNLP, z0, lbz, ubz, lbg, ubg, parameters=(), *, tolerance: float = 1e-8,
          max_iterations: int = 1000, verbose: bool = False) -> Solution:
    """Solve ``nlp`` at ``parameters`` (its p) from ``z0`` with bounds ``lbz <= z <= ubz``,
    ``lbg <= g(z) <= ubg``.  The casadi solver of an NLP and options is built once (0.3 s)
    and reused: the parameters are read by its callbacks at each call."""
    with _LOCK:  # one solver per NLP, its parameters in one list: one solve at a time
        solver, current = _solver(nlp, float(tolerance), int(max_iterations), bool(verbose))
        current[:] = [parameters]
        to_np = lambda v: np.asarray(v, dtype=float)
        start = time.perf_counter()
        try:
            out = solver(x0=to_np(z0), lbx=to_np(lbz), ubx=to_np(ubz), lbg=to_np(lbg), ubg=to_np(ubg))
        finally:
            current[:] = []
        wall = time.perf_counter() - start
        stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    return Solution(to_np(out["x"]).ravel(), float(out["f"]), status,
                    bool(stats.get("success", False)) and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
                    int(stats.get("iter_count", -1)), wall, to_np(out["lam_g"]).ravel())


_SOLVERS: dict = {}
_LOCK = threading.RLock()


def _solver(nlp: SparseNLP, tolerance: float, max_iterations: int, verbose: bool):
    """``(casadi solver, [parameters])`` of ``nlp``: its callbacks read the parameters from
    the one-element list, which ``solve`` fills for the duration of a call."""
    key = (id(nlp), tolerance, max_iterations, verbose)
    if key in _SOLVERS and _SOLVERS[key][0] is nlp:
        return _SOLVERS[key][1:]
    ca = _casadi()
    Callback = _callback_class(ca)
    n, m = nlp.n, nlp.m
    scalar = ca.Sparsity.dense(1, 1)
    to_np = lambda v: np.asarray(v, dtype=float)
    current: list = []
    f = Callback("uavwind_f", n, [scalar], lambda x: [to_np(nlp.objective(x, current[0]))],
                 jacobian=(ca.Sparsity.dense(1, n), lambda x: to_np(nlp.gradient(x, current[0]))))
    g = Callback("uavwind_g", n, [ca.Sparsity.dense(m, 1)], lambda x: [to_np(nlp.constraints(x, current[0]))],
                 jacobian=(_sparsity(ca, nlp.jacobian_pattern), lambda x: to_np(nlp.jacobian(x, current[0]))))
    hess = Callback("uavwind_hess", n, [_sparsity(ca, nlp.hessian_pattern)],
                    lambda x, sigma, lam: [to_np(nlp.hessian(x, sigma[0], lam, current[0]))],
                    extra_inputs=[scalar, ca.Sparsity.dense(m, 1)])
    x, p = ca.MX.sym("x", n), ca.MX.sym("p", 0)
    sigma, lam = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", m)
    hess_lag = ca.Function("nlp_hess_l", [x, p, sigma, lam], [hess(x, p, sigma, lam)],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    options = {"hess_lag": hess_lag, "print_time": False,
               "ipopt": {"tol": tolerance, "max_iter": max_iterations, "print_level": 5 if verbose else 0,
                         "sb": "yes"}}
    solver = ca.nlpsol("uavwind_optimal", "ipopt", {"x": x, "p": p, "f": f(x, p), "g": g(x, p)}, options)
    # The callbacks must outlive the solver (casadi holds references only).
    solver._uavwind_callbacks = (f, g, hess)
    _SOLVERS[key] = (nlp, solver, current)
    return solver, current
