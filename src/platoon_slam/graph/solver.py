"""Batch Levenberg-Marquardt on a GTSAM factor graph, driven from Python.

GTSAM's own LevenbergMarquardtOptimizer hands its internal Values to every Python
CustomFactor call, and pybind11 copies a C++-owned Values on each call: the cost of one
linearisation grows as (custom factors) x (variables), 2.5 s per step on the 1 km tube's
8,230 factors where the same graph linearised from Python takes 0.15 s (a Values that Python
owns is passed by reference). So this loop does what GTSAM's does — linearise, damp with
lambda I, solve, accept the step if the cost falls as the linear model predicts — with every
call into the graph made from Python; linearisation and elimination stay in GTSAM's C++.

The damped system is solved by QR of the whitened Jacobian, not by Cholesky of its Hessian:
a kilometre's chain bends at almost no cost, and the Hessian squares that conditioning. By
Cholesky the 1 km tube's undamped system is "indeterminate", so only well-damped steps
succeeded, short along the bend: Levenberg-Marquardt stopped after 100 iterations with the end
29 m off, where by QR it reaches the optimum (11 m off, a lower cost) in 12.
tests/test_solver.py checks it against a known optimum and GTSAM's optimizer.
"""

from __future__ import annotations

import logging

import gtsam
import numpy as np

log = logging.getLogger(__name__)


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    max_iterations: int = 100,
    relative_tolerance: float = 1e-5,
    absolute_tolerance: float = 1e-5,
    lambda_initial: float = 1e-5,
    lambda_factor: float = 10.0,
    lambda_max: float = 1e5,
    min_fidelity: float = 1e-3,
) -> gtsam.Values:
    """The local optimum from ``values``, with GTSAM's default parameters and stopping rules."""
    error, lam = graph.error(values), lambda_initial
    dims = _dimensions(values)
    damping: dict[float, gtsam.GaussianFactorGraph] = {}  # by lambda, which takes few values
    for iteration in range(max_iterations):
        linear = graph.linearize(values)
        predicted_base = linear.error(values.zeroVectors())
        while True:
            try:
                if lam not in damping:
                    damping[lam] = _damping(dims, lam)
                damped = linear.clone()
                damped.push_back(damping[lam])
                delta = solve_qr(damped)
            except RuntimeError as err:  # numerically indeterminate at this damping: damp more, as GTSAM does
                if "Indeterminate" not in str(err):
                    raise
                delta = None
            if delta is not None:
                candidate = values.retract(delta)
                new_error = graph.error(candidate)
                predicted = predicted_base - linear.error(delta)
                fidelity = (error - new_error) / predicted if predicted > 0 else -1.0
            if delta is not None and new_error <= error and fidelity >= min_fidelity:
                lam = max(lam / lambda_factor, 1e-20)
                break
            lam *= lambda_factor
            if lam > lambda_max:
                log.debug("Levenberg-Marquardt: no step lowers the cost (lambda %.0e)", lam)
                return values
        decrease = error - new_error
        if decrease < absolute_tolerance or decrease < relative_tolerance * error:
            values, error = candidate, new_error
            break
        values, error = candidate, new_error
    log.debug("Levenberg-Marquardt: %d iterations, cost %.6g", iteration + 1, error)
    return values


def eliminate_qr(linear: gtsam.GaussianFactorGraph) -> gtsam.GaussianBayesTree:
    """A linear graph eliminated by QR (COLAMD order): its Bayes tree."""
    return linear.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(linear), gtsam.EliminateQR)


def solve_qr(linear: gtsam.GaussianFactorGraph) -> gtsam.VectorValues:
    """The least-squares solution of a linear graph, eliminated by QR."""
    return eliminate_qr(linear).optimize()


def _dimensions(values: gtsam.Values) -> dict[int, int]:
    zero = values.zeroVectors()
    return {key: zero.at(key).shape[0] for key in values.keys()}


def _damping(dims: dict[int, int], lam: float) -> gtsam.GaussianFactorGraph:
    """lambda |delta|^2 as factors: one unit prior per variable, added to the linear system."""
    damping = gtsam.GaussianFactorGraph()
    root = np.sqrt(lam)
    for key, dim in dims.items():
        damping.add(key, root * np.eye(dim), np.zeros(dim), gtsam.noiseModel.Unit.Create(dim))
    return damping
