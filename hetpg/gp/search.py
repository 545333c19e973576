"""The maximisation of Eq. 6 (``hetpg.gp.evidence.Evidence``) in its box.

* ``maximise``: L-BFGS-B, or the paper's CG run on the projection onto the box, from the best
  of some starts plus random restarts; what ``GP.fit`` and ``search="full"`` use.
* ``ascend``: for the EM's repeated maximisations of one output (``search="carried"``), a
  projected trust-region BFGS ascent from the curvature the last maximisation left, stopped as
  ``Stopping`` says; L-BFGS-B where there is no curvature to carry or it misleads.

The constants of the ascent were tuned on the learner's refits (docs/notes/refit-speed.md);
gains are in nats, "per point" ones multiplied by n.
"""

import dataclasses

import numpy as np
from scipy import optimize

from hetpg.gp.evidence import EvidencePoint

__all__ = ["OPTIMIZERS", "Stopping", "ascend", "maximise"]

OPTIMIZERS = ("L-BFGS-B", "CG")
"""The methods ``maximise`` accepts."""

TRUST_RADIUS = 1.0
"""Initial trust radius (log units)."""

MAX_STEP = 4.0
"""Largest trust radius (log units)."""

TRIALS = 6
"""Rejected trial steps in a row after which the ascent gives up (or hands over)."""

STALL_GAIN = 1e-4
"""Per point: an ascent whose trial steps keep failing with more predicted gain than this hands
over to L-BFGS-B (a carried curvature that misleads); below it, the failures are the evidence's
rounding noise near the optimum (a stop)."""

PGTOL = 1e-5
"""An ascent that has not moved stops only where the free gradient is below this (scipy's
L-BFGS-B projected-gradient test), or its step below ``Stopping.step_tol``."""

GAIN_FRACTION = 0.01
"""An ascent that has moved stops when the gain it predicts is below this fraction of the gain
it made (and below ``Stopping.gain_tol``): about 10 % of its distance on a quadratic."""


@dataclasses.dataclass(frozen=True)
class Stopping:
    """When ``ascend`` stops. Gains are per data point (``ascend`` multiplies them by n).

    An ascent that has moved stops when the gain its quadratic model still predicts is below
    ``gain_floor`` (a crawl along a plateau), or below ``gain_tol`` and either below
    ``GAIN_FRACTION`` of the gain it made or with a quasi-Newton step below
    ``max(step_tol, rel_step_tol * distance moved)`` (directions flatter than ``flat_gain``
    over a unit step are not counted in that step, only their gain). Before its first step it
    stops only at an optimum: a free gradient below ``PGTOL``, a step below ``step_tol`` or a
    gain below ``start_gain_tol``. ``max_steps`` caps the accepted and rejected steps.
    """

    step_tol: float = 1e-5
    rel_step_tol: float = 0.0
    gain_tol: float = np.inf
    gain_floor: float = 0.0
    start_gain_tol: float = 0.0
    flat_gain: float = 1e-6
    max_steps: int = 200


def maximise(evidence, start, method="L-BFGS-B", extra_starts=(), n_restarts=0, rng=None):
    """Maximise Eq. 6 of `evidence` within its bounds; returns the best (theta, lml) found.

    start: (p,) the first start (clipped to the box). extra_starts: further candidate starts of
    which, with `start`, only the one of highest evidence is optimised. n_restarts: further
    starts drawn uniformly from the central part of the box with `rng` (a
    numpy.random.Generator, required when n_restarts > 0). method: "L-BFGS-B" (bounded) or "CG"
    (the paper's; unbounded, so it is run on the projection onto the box). Raises the named
    numpy.linalg.LinAlgError when no point tried can be factorised.
    """
    if method not in OPTIMIZERS:
        raise ValueError(f"method must be one of {OPTIMIZERS}; got {method!r}")
    if n_restarts and rng is None:
        raise ValueError("n_restarts > 0 needs rng, a numpy.random.Generator")
    bounds = evidence.bounds
    lo, hi = np.array(bounds).T

    def objective(theta):
        try:
            return negative(theta)
        except np.linalg.LinAlgError:
            # A point the search probes where even max_jitter cannot make K positive definite
            # is rejected like an infinitely bad one and the line search backs off, as
            # scikit-learn does; if nothing can be factorised we raise below.
            return np.inf, np.zeros_like(theta)

    def negative(theta):
        if method == "CG":
            # CG has no bounds: evaluate at the projection; clipped coordinates get zero slope.
            clipped = np.clip(theta, lo, hi)
            lml, grad = evidence.value_and_grad(clipped)
            grad = np.where(clipped == theta, grad, 0.0)
        else:
            lml, grad = evidence.value_and_grad(theta)
        return -lml, -grad

    def value(theta):
        """Evidence at a point of the box, without the gradient; -inf where K fails."""
        try:
            return evidence.value_and_grad(theta, eval_gradient=False)[0]
        except np.linalg.LinAlgError:
            return -np.inf

    starts = [np.clip(start, lo, hi)]
    if len(extra_starts):
        # one evaluation per candidate instead of one optimisation each
        candidates = starts + [np.clip(s, lo, hi) for s in extra_starts]
        starts = [candidates[int(np.argmax([value(c) for c in candidates]))]]
    for _ in range(n_restarts):
        # restarts within the central part of the box, where data-scaled optima live
        starts.append(rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5)))
    best_theta, best_lml = None, -np.inf
    for x0 in starts:
        if method == "CG":
            result = optimize.minimize(objective, x0, jac=True, method="CG",
                                       options={"gtol": 1e-5, "maxiter": 1000})
            theta = np.clip(result.x, lo, hi)
        else:
            result = optimize.minimize(objective, x0, jac=True, method="L-BFGS-B",
                                       bounds=bounds, options={"maxiter": 1000})
            theta = result.x
        lml = -result.fun
        if lml > best_lml:
            best_theta, best_lml = theta, lml
    if best_theta is None:  # nothing could be factorised: raise the named LinAlgError
        negative(starts[0])
    return best_theta, best_lml


def ascend(evidence, start, curvature=None, extra_starts=(), stopping=Stopping(),
           keep_factor=False):
    """Maximise Eq. 6 of `evidence` in its box from a carried curvature, as exactly as
    `stopping` asks.

    For the EM's repeated maximisations of one output, whose optimum moves a little from one
    to the next: starts from the best (one factorisation each) of `start` and `extra_starts`;
    with `curvature` (p, p), an approximation of the -Hessian left by the last maximisation of
    this output (or None), runs a projected trust-region BFGS ascent from it, where a Newton
    step or two reach a nearby optimum. Without a curvature (a cold start), or when the ascent
    stalls with much gain predicted (a curvature that misleads), runs L-BFGS-B as ``maximise``
    does and keeps its final curvature estimate. Returns (point, curvature): the
    ``EvidencePoint`` reached, its gradient computed (so its alpha and inv_diag serve the E
    step; keep_factor keeps its factor L too), and the curvature to carry on (None if L-BFGS-B
    left none that is positive definite).
    """
    lo, hi = np.array(evidence.bounds, dtype=float).T
    n = len(evidence.y)

    def evaluate(theta):
        try:
            return EvidencePoint(evidence, theta, keep_factor)
        except np.linalg.LinAlgError:
            return None  # rejected like an infinitely bad point (see maximise)

    candidates = [np.clip(start, lo, hi)] + [np.clip(s, lo, hi) for s in extra_starts]
    points = [evaluate(c) for c in candidates]
    values = [-np.inf if p is None else p.lml for p in points]
    point = points[int(np.argmax(values))]
    if point is None:  # nothing could be factorised: raise the named LinAlgError
        EvidencePoint(evidence, candidates[0])
    if curvature is not None and curvature.shape == (len(lo), len(lo)):
        point, curvature, stalled = _bfgs_ascent(point, evaluate, lo, hi, curvature, stopping,
                                                 n)
        if not stalled:
            return point, curvature
    # no curvature to carry, or the ascent stalled far from an optimum (docs/notes/gp.md)
    return _lbfgsb(point, evaluate, evidence.bounds)


def _lbfgsb(point, evaluate, bounds):
    """L-BFGS-B from `point` as ``maximise`` runs it; returns (final point, gradient computed;
    the inverse of L-BFGS-B's last inverse-Hessian estimate, or None)."""
    last = {"point": point}

    def objective(theta):
        p = last["point"]
        if p is None or not np.array_equal(p.theta, theta):
            p = evaluate(np.array(theta))
            last["point"] = p
        if p is None:
            return np.inf, np.zeros_like(theta)
        return -p.lml, -p.gradient()

    result = optimize.minimize(objective, point.theta, jac=True, method="L-BFGS-B",
                               bounds=bounds, options={"maxiter": 1000})
    final = last["point"]
    if final is None or not np.array_equal(final.theta, result.x):
        final = evaluate(np.array(result.x))
        if final is None:
            final = point
    final.gradient()
    try:
        inverse = result.hess_inv.todense()
        curvature = np.linalg.inv(0.5 * (inverse + inverse.T))
        curvature = 0.5 * (curvature + curvature.T)
        np.linalg.cholesky(curvature)
    except (AttributeError, np.linalg.LinAlgError):
        curvature = None
    return final, curvature


def _trust_region_step(w, V, g, radius):
    """argmax g.s - s.H.s / 2 subject to ||s|| <= radius; H = V diag(w) V^T, w > 0."""
    c = V.T @ g
    mu = 0.0  # Newton's method on 1 / ||s(mu)|| - 1 / radius (the secular equation)
    for _ in range(50):
        s = c / (w + mu)
        norm = np.linalg.norm(s)
        if norm <= radius * (1 + 1e-3) and (mu == 0.0 or norm >= radius * (1 - 1e-3)):
            break
        mu = max(mu + (norm / radius - 1.0) * norm ** 2 / np.sum(c ** 2 / (w + mu) ** 3), 0.0)
    return V @ (c / (w + mu))


def _bfgs_ascent(point, evaluate, lo, hi, curvature, stopping, n):
    """Projected trust-region BFGS ascent on the box [lo, hi] from `point` with the -Hessian
    approximation `curvature` (see ``ascend``; `stopping` per point, n points).

    The trust region (radius TRUST_RADIUS at first, at most MAX_STEP) keeps the steps short
    along directions the curvature knows little about (a length scale on a plateau); a
    rejected trial costs one factorisation, no inverse. Powell's damping keeps the BFGS update
    positive definite. Returns (final point, updated curvature, stalled): stalled when TRIALS
    trials in a row were rejected while the predicted gain exceeded STALL_GAIN (a failure at a
    smaller gain is the evidence's rounding noise near the optimum: a stop).
    """
    first, H = point, curvature.copy()
    gain_tol, gain_floor = stopping.gain_tol * n, stopping.gain_floor * n
    start_gain_tol, flat_gain = stopping.start_gain_tol * n, stopping.flat_gain * n
    g = point.gradient()
    radius, rejected = TRUST_RADIUS, 0
    for _ in range(stopping.max_steps):
        x = point.theta
        free = ~(((x <= lo) & (g < 0)) | ((x >= hi) & (g > 0)))
        if not free.any():
            break
        w, V = np.linalg.eigh(H[np.ix_(free, free)])
        if not w[0] > 1e-12 * abs(w[-1]):  # lost definiteness: restart from a scaled identity
            H = np.eye(len(x)) * max(np.linalg.norm(g), 1e-8)
            w, V = np.linalg.eigh(H[np.ix_(free, free)])
        c = V.T @ g[free]
        gains = 0.5 * c ** 2 / w
        # Plateaus (curvature below 2 flat_gain: less than flat_gain of evidence over a unit
        # step, e.g. the length scale of an irrelevant input) are not crawled along: their gain
        # must be small, their step length does not count.
        flat = w < 2.0 * flat_gain
        size = np.linalg.norm((c / w)[~flat])
        gain, flat_ok = gains.sum(), gains[flat].sum() <= flat_gain
        if point is first:  # no step taken: stop only at an optimum (L-BFGS-B's pgtol)
            if (np.abs(g[free]).max() <= PGTOL or (size <= stopping.step_tol and flat_ok)
                    or gain <= start_gain_tol):
                break
        elif (gain <= gain_floor
              or (gain <= gain_tol and gain <= GAIN_FRACTION * (point.lml - first.lml))
              or (gain <= gain_tol and flat_ok
                  and size <= max(stopping.step_tol,
                                  stopping.rel_step_tol * np.linalg.norm(x - first.theta)))):
            break
        step = np.zeros_like(x)
        step[free] = V @ (c / w) if np.linalg.norm(c / w) <= radius else \
            _trust_region_step(w, V, g[free], radius)
        s = np.clip(x + step, lo, hi) - x
        predicted = g @ s - 0.5 * s @ H @ s
        trial = evaluate(x + s) if predicted > 0 else None
        ratio = -np.inf if trial is None else (trial.lml - point.lml) / predicted
        if ratio < 0.25:
            radius = 0.25 * np.linalg.norm(s)
        elif ratio > 0.75 and np.linalg.norm(s) > 0.99 * radius:
            radius = min(2.0 * radius, MAX_STEP)
        if not ratio > 1e-4:
            rejected += 1
            if rejected >= TRIALS or radius < 1e-10:
                return point, H, gain > STALL_GAIN * n
            continue
        rejected = 0
        g_new = trial.gradient()
        v = g - g_new  # change of the gradient of -lml
        Hs = H @ s
        sHs, sv = s @ Hs, s @ v
        if sHs > 0:
            if sv < 0.2 * sHs:  # Powell's damping keeps H positive definite
                w = 0.8 * sHs / (sHs - sv)
                v = w * v + (1.0 - w) * Hs
                sv = s @ v
            H = H - np.outer(Hs, Hs) / sHs + np.outer(v, v) / sv
        point, g = trial, g_new
    return point, H, False
