"""The most-likely heteroscedastic GP (Kersting et al.; paper Alg. 1, Eq. 1, 4, 6) and its EM.

Each output runs its own EM (Alg. 1): an E step builds log-variance observations z from the
f posterior at the training inputs (how: the estimator, ``hetpg.gp.estimators``), the
h-process (Eq. 4) is fitted to z and gives K_g = diag(exp(mu_h(x_i))), and the M step maximises
Eq. 6 over theta_f with that K_g. The standard-normal base draws of the E step are taken once
per fit from the seed (common random numbers), so the EM map is a deterministic function of
the hyperparameters and the ``tol`` stopping rule of Sec. 3.1 is meaningful instead of being
defeated by Monte-Carlo noise. The model has converged when every output's ``||theta_f(t) -
theta_f(t-1)||_2 < tol``; an output that has converged is frozen while the others continue.
Measured biases and convergence speed: docs/notes/gp.md.
"""

import dataclasses
import warnings

import numpy as np

from hetpg.gp import _validation, box, estimators
from hetpg.gp.evidence import Evidence
from hetpg.gp.linalg import DEFAULT_JITTER, DEFAULT_MAX_JITTER, Posterior
from hetpg.gp.models import GP, Standardised, standardiser
from hetpg.gp.search import Stopping, ascend, maximise
from hetpg.gp.state import restorable

__all__ = ["ConvergenceWarning", "HeteroscedasticGP"]

NOISE_VARIANCE_FLOOR = 1e-8
"""Floor on the diagonal of K_g in the M step, equal to the smallest homoscedastic noise."""

# How search="carried" solves the EM's maximisations; gains are per data point. Tuned on the
# learner's refits (docs/notes/refit-speed.md).
M_STEP = Stopping(rel_step_tol=0.1, gain_tol=1e-5, gain_floor=1e-8)
"""An M step may stop when its next step is below 10 % of the distance it moved (or tol / 10,
set per fit) and the gain it leaves below 1e-5 per point: a tighter M step only refines a point
the next E step moves on from."""

FINAL_GAIN_TOL = 1e-6
"""Per point, the gain the last M step that max_iter allows may leave."""

H_STEP = Stopping(rel_step_tol=0.1, gain_tol=1e-6, gain_floor=1e-9, start_gain_tol=1e-6,
                  flat_gain=1e-9)
"""The h-process maximisation: theta_h is held for a whole fit (h_optimize="first") and sets
the EM's fixed point, and a direction flat in its evidence need not be flat in mu_h, so it is
solved tighter than an M step (docs/notes/gp.md)."""


class ConvergenceWarning(UserWarning):
    """The heteroscedastic EM stopped at ``max_iter`` before ``||delta theta_f|| < tol``."""


@restorable
class HeteroscedasticGP(Standardised):
    """Most-likely heteroscedastic GP (Kersting et al.; paper Alg. 1, Eq. 1, 4, 6).

    Parameters
    ----------
    n_samples : M, posterior samples per training point in the E step (Alg. 1 line 6).
    tol : EM stops when max over outputs of ||theta_f(t) - theta_f(t-1)||_2 < tol (Sec. 3.1).
    max_iter : EM iteration cap; reaching it emits a ConvergenceWarning.
    seed : int, numpy.random.Generator or None; all randomness (E-step draws, restarts).
    optimizer : "L-BFGS-B" (default) or "CG" for every evidence maximisation (the initial
        standard GP, the h-process, the M step), or None: no hyperparameter is optimised;
        theta_f and theta_h keep their starting values (``init``'s, or the defaults) and the
        EM makes one E step, then stops (``n_iter_ == 1``, ``converged_``).
    n_restarts, jitter, max_jitter : as for GP (restarts apply to the initial standard GP fit
        only).
    estimator : "leverage" (default) or "paper" ("paper" is Alg. 1 as the paper writes it): how
        z, the h-process and the predicted noise are built (``hetpg.gp.estimators``).
    h_optimize : "every" re-maximises the h-process evidence in every E step; "first" only in
        the first E step of a fit, later E steps re-condition the h-process on the new z with
        those hyperparameters (with a warm start, ``init``, they are already near their
        optimum: how the policy learner refits after every update). None (default): the
        estimator's ("first" for "leverage", "every" for "paper").
    h_restarts : extra random starts (drawn from ``seed``) of each h-process maximisation of a
        fit without a HeteroscedasticGP ``init`` (a warm fit starts from init's theta_h); None
        (default): the estimator's (4 for "leverage", 0 for "paper").
    search : how the EM's maximisations (M steps, the "paper" h-process) are computed; the
        model is the same. "carried": each maximisation of an output starts from the last
        one's result and curvature (BFGS, carried across EM iterations and, through ``init``,
        across fits) with a trust-region ascent, solved as exactly as the EM needs (to 10 % of
        the distance it moved or tol / 10, fully in the last iteration max_iter allows); the E
        step reuses the M step's factorisation and the h-process its factor; cold starts and
        curvatures that mislead fall back to L-BFGS-B. It needs optimizer="L-BFGS-B" and
        h_optimize="first" (the learner's setting); any other combination refuses it. "full":
        a full L-BFGS-B (or CG) maximisation every time. None (default): "carried" where
        supported, else "full"; the attribute holds the one resolved. On multimodal evidence
        surfaces (noise-free outputs above all) the optimum reached depends on the search
        path, so the two can differ there, in either direction. Speed and evidence of each:
        docs/notes/refit-speed.md.

    Attributes (after fit)
    ----------------------
    f_hyperparameters_ : (m, d + 1) ``[log l, log sigma_f]`` of the f-process, settable (it
        has no homoscedastic noise; its noise is K_g).
    h_hyperparameters_ : (m, d + 2) ``[log l, log sigma, log sigma_n]`` of the h-process, a GP
        on the standardised z, settable.
    z_ : (n, m) log-variance observations of the last E step (standardised-target units).
    z_noise_ : (n, m) the known noise variance of z (log units) the h-process of
        estimator="leverage" is conditioned with; zeros for "paper" (its h-process learns it).
    n_iter_ : EM iterations (M steps) of the slowest output; n_iter_per_output_ : (m,).
    converged_ : bool, every output met the tol rule; delta_theta_ : (m,) last ||delta theta_f||.
    """

    _STATE_CLASS = "HeteroscedasticGP"

    def __init__(self, n_samples=100, tol=1e-4, max_iter=1000, seed=None, optimizer="L-BFGS-B",
                 n_restarts=0, jitter=DEFAULT_JITTER, max_jitter=DEFAULT_MAX_JITTER,
                 h_optimize=None, search=None, estimator="leverage", h_restarts=None):
        vars(self).update(_validation.heteroscedastic_settings(
            n_samples=n_samples, tol=tol, max_iter=max_iter, optimizer=optimizer,
            n_restarts=n_restarts, jitter=jitter, max_jitter=max_jitter, h_optimize=h_optimize,
            search=search, estimator=estimator, h_restarts=h_restarts))
        self.seed = seed
        self._posteriors = None

    @property
    def _estimator(self):
        return estimators.get(self.estimator)

    # -- fitting ---------------------------------------------------------------------------------

    def fit(self, X, Y, init=None):
        """Run Alg. 1 on X: (n, d), Y: (n,) or (n, m); returns self.

        init: None (start from a standard GP fit), or a fitted HeteroscedasticGP / GP whose
        hyperparameters (and noise function, evaluated at the new X) start the EM.
        """
        self._set_data(X, Y, n_samples=self.n_samples, init=init)
        n, m = self._X.shape[0], self.n_outputs_
        rng = np.random.default_rng(self.seed)
        with _validation.data_checked():  # the standard GP that starts Alg. 1 sees these data
            theta_f, theta_h, noise = self._initial_state(init, rng)
        f_curvature = self._carried_curvature(init, "_f_curvature", theta_f.shape[1])
        h_curvature = self._carried_curvature(init, "_h_curvature", theta_h.shape[1])
        # Alg. 1 line 6's base draws, once per fit (common random numbers), for either
        # estimator: the restarts that follow draw from the same stream
        base = rng.standard_normal((m, n, self.n_samples))
        self.z_ = np.empty((n, m))
        self.z_noise_ = np.zeros((n, m))
        self.n_iter_per_output_ = np.zeros(m, dtype=int)
        self.delta_theta_ = np.full(m, np.inf)
        self._z_mean, self._z_std = np.zeros(m), np.ones(m)
        # a warm fit starts from the last fit's theta_h: no restarts (docs/notes/gp.md)
        h_restarts = 0 if isinstance(init, HeteroscedasticGP) else self.h_restarts
        for j in range(m):
            f_point = h_factor = None  # the last M step's point, the h-process' Posterior
            for t in range(1, self.max_iter + 1):
                mean, latent = self._training_posterior(theta_f[j], noise[:, j], j, f_point)
                z, self.z_noise_[:, j] = self._estimator.observations(
                    self._Y[:, j], mean, latent, noise[:, j], base[j])
                optimise = t == 1 or self.h_optimize == "every"
                theta_h[j], noise[:, j], h_factor, h_curvature[j] = self._fit_h_process(
                    theta_h[j], z, j, rng, optimise, None if optimise else h_factor,
                    h_curvature[j], h_restarts)
                f_point, f_curvature[j] = self._m_step(
                    theta_f[j], noise[:, j], j, rng, warm=(t == 1 and init is not None),
                    curvature=f_curvature[j], last=(t == self.max_iter))
                new_theta_f = f_point.theta if f_point is not None else theta_f[j].copy()
                delta = np.linalg.norm(new_theta_f - theta_f[j])
                theta_f[j] = new_theta_f
                self.delta_theta_[j] = delta
                self.n_iter_per_output_[j] = t
                if delta < self.tol:  # Sec. 3.1 stopping rule
                    break
        self._f_curvature, self._h_curvature = f_curvature, h_curvature
        self.n_iter_ = int(self.n_iter_per_output_.max())
        self.converged_ = bool(np.all(self.delta_theta_ < self.tol))
        self._theta_h = theta_h
        self.f_hyperparameters_ = theta_f  # conditions the f- and h-process posteriors
        if not self.converged_:
            warnings.warn(
                f"heteroscedastic EM did not converge in max_iter={self.max_iter} iterations: "
                f"||delta theta_f|| per output = {self.delta_theta_} (tol={self.tol})",
                ConvergenceWarning, stacklevel=2)
        return self

    def _initial_state(self, init, rng):
        """theta_f (m, d + 1), theta_h (m, d + 2) and K_g diagonals (n, m) that start Alg. 1."""
        n, d, m = self._X.shape[0], self.n_features_in_, self.n_outputs_
        theta_h = np.tile(box.default_h_start(d), (m, 1))
        if isinstance(init, HeteroscedasticGP):
            theta_f = _validation.as_hyperparameters(init.f_hyperparameters_, m, d + 1,
                                                     "init.f_hyperparameters_")
            theta_h = _validation.as_hyperparameters(init.h_hyperparameters_, m, d + 2,
                                                     "init.h_hyperparameters_")
            return theta_f, theta_h, np.maximum(self._noise_of(init), NOISE_VARIANCE_FLOOR)
        if isinstance(init, GP):
            theta_gp = _validation.as_hyperparameters(init.hyperparameters_, m, d + 2,
                                                      "init.hyperparameters_")
            gp = GP(optimizer=self.optimizer, jitter=self.jitter,
                    max_jitter=self.max_jitter).fit(self._training_inputs(), self._Y,
                                                    init=theta_gp)
        elif init is None:
            # Alg. 1 starts from a standard GP fit
            gp = GP(optimizer=self.optimizer, n_restarts=self.n_restarts, seed=rng,
                    jitter=self.jitter, max_jitter=self.max_jitter).fit(
                        self._training_inputs(), self._Y)
        else:
            raise ValueError(
                f"init must be None, a fitted GP or a fitted HeteroscedasticGP; got {type(init)}")
        theta_gp = gp.hyperparameters_
        theta_h[:, :d] = theta_gp[:, :d]
        noise = np.tile(np.exp(2.0 * theta_gp[:, d + 1]), (n, 1))
        return theta_gp[:, :d + 1].copy(), theta_h, noise

    def _gp_start(self, gp):
        """A homoscedastic noise equal to the mean heteroscedastic noise at gp's inputs."""
        theta_f = _validation.as_hyperparameters(self.f_hyperparameters_, gp.n_outputs_,
                                                 gp.n_features_in_ + 1, "init.f_hyperparameters_")
        g = gp._noise_of(self)
        return np.c_[theta_f, 0.5 * np.log(np.maximum(g.mean(0), NOISE_VARIANCE_FLOOR))]

    def _training_posterior(self, theta_f, noise, output, point=None):
        """Alg. 1 lines 4-5 for one output: the latent mean and variance (n,), (n,) of the Eq. 1
        posterior at the training inputs under theta_f: (d + 1,) and K_g diagonal noise: (n,).

        point: the last M step's hetpg.gp.evidence.EvidencePoint, at theta_f with this noise
        (the same K_f + K_g), whose alpha and inverse diagonal give the posterior without a new
        factorisation; None: factorise.
        """
        y = self._Y[:, output]
        if point is None:
            post = Posterior(self._X, y, theta_f, noise, self.jitter, self.max_jitter, output)
            return post.training_mean(y, noise), post.training_latent_variance(noise)
        # with Ky = K_f + G (G = noise + jitter): mu = K_f Ky^-1 y = y - G alpha and
        # diag(K_f - K_f Ky^-1 K_f) = g - g^2 diag(Ky^-1), as Posterior computes them
        g = noise + point.jitter
        return y - g * point.alpha, np.maximum(g - g ** 2 * point.inv_diag, 0.0)

    def _fit_h_process(self, theta_h, z, output, rng, optimise, factor=None, curvature=None,
                       restarts=0):
        """Fit the h-process of one output to z: (n,) (with the estimator's noise, z_noise_),
        maximising its evidence from theta_h if `optimise` and an optimizer is set, and
        condition it.

        factor: a Posterior of this output's h-process at theta_h on other z, which the
        estimator may re-condition with one solve; curvature: as for _m_step; restarts: random
        restarts of a full maximisation. Returns theta_h, K_g's new diagonal (n,), the
        Posterior (for the next call's factor) and the curvature to carry on.
        """
        self.z_[:, output] = z
        z_mean, z_std = standardiser(z[:, None])
        self._z_mean[output], self._z_std[output] = z_mean[0], z_std[0]
        stopping = (dataclasses.replace(H_STEP, step_tol=0.1 * self.tol)
                    if self.search == "carried" else None)
        search = estimators.HSearch(optimizer=self.optimizer if optimise else None,
                                    restarts=restarts, rng=rng, stopping=stopping,
                                    jitter=self.jitter, max_jitter=self.max_jitter,
                                    output=output)
        theta_h, factor, curvature = self._estimator.fit_h(
            self._X, (z - z_mean[0]) / z_std[0], self.z_noise_[:, output] / z_std[0] ** 2,
            theta_h, factor, curvature, search)
        factor, noise = self._condition_h_process(theta_h, output, factor)
        return theta_h, noise, factor, curvature

    def _m_step(self, theta_f, noise, output, rng, warm, curvature=None, last=False):
        """Alg. 1 line 9 for one output: theta_f (d + 1,) maximising Eq. 6 with K_g = diag(noise).

        warm: the first M step of a warm-started fit, which starts from theta_f or the default
        start, whichever has the higher evidence (the old theta_f can misfit new data so badly
        that the optimiser lands in a degenerate corner of the box). curvature: the -Hessian
        estimate the last M step of this output left (search="carried"); last: the last
        iteration max_iter allows (solved tighter). Returns (point, curvature): the
        hetpg.gp.evidence.EvidencePoint reached (None without an optimizer) and the curvature
        to carry on.
        """
        if self.optimizer is None:
            return None, curvature
        extra = [box.default_start(self.n_features_in_, False)] if warm else []
        evidence = self._evidence(output, noise)
        if self.search == "carried":
            stopping = dataclasses.replace(
                M_STEP, step_tol=0.1 * self.tol,
                gain_tol=FINAL_GAIN_TOL if last else M_STEP.gain_tol)
            return ascend(evidence, theta_f, curvature, extra_starts=extra, stopping=stopping)
        theta_f, _ = maximise(evidence, theta_f, method=self.optimizer, extra_starts=extra,
                              rng=rng)
        point = evidence.point(theta_f, keep_factor=False)
        point.gradient()
        return point, curvature

    def _carried_curvature(self, init, name, p):
        """Per output, the (p, p) search curvature a warm start carries over (None: none)."""
        carried = getattr(init, name, None) if isinstance(init, HeteroscedasticGP) else None
        if self.search != "carried" or carried is None or len(carried) != self.n_outputs_:
            return [None] * self.n_outputs_
        return [c if c is not None and c.shape == (p, p) else None for c in carried]

    def _evidence(self, j, noise=None):
        """Eq. 6 of output j's f-process with K_g = diag(noise) (default: the fitted K_g)."""
        return Evidence(self._X, self._Y[:, j], box.bounds(self.n_features_in_, False),
                        learn_noise=False,
                        fixed_noise=self._train_noise[:, j] if noise is None else noise,
                        jitter=self.jitter, max_jitter=self.max_jitter, output=j)

    def _condition_h_process(self, theta_h, output, factor=None):
        """Eq. 4 h-process of one output on its standardised z_ (the estimator's noise in K_h):
        its Posterior and K_g's diagonal exp(mu_h(x_i)) at the training inputs, floored: (n,).

        factor: a Posterior at theta_h on other z (re-conditioned: one solve), or None."""
        z_s = (self.z_[:, output] - self._z_mean[output]) / self._z_std[output]
        noise_var = self._estimator.h_noise(
            theta_h, self.z_noise_[:, output] / self._z_std[output] ** 2)
        if factor is None:
            post = Posterior(self._X, z_s, theta_h, noise_var, self.jitter, self.max_jitter,
                             output)
        else:
            post = factor.conditioned_on(z_s)
        mu_h = post.training_mean(z_s, noise_var) * self._z_std[output] + self._z_mean[output]
        return post, np.maximum(np.exp(mu_h), NOISE_VARIANCE_FLOOR)

    # -- saved state (hetpg.gp.state) ------------------------------------------------------------

    def _fitted_state(self):
        def stacked(curvatures, p):  # a zero matrix (not positive definite) stands for none
            return np.stack([np.zeros((p, p)) if c is None else c for c in curvatures])

        d = self.n_features_in_
        return {"f_hyperparameters": self._theta_f, "h_hyperparameters": self._theta_h,
                "f_curvature": stacked(self._f_curvature, d + 1),
                "h_curvature": stacked(self._h_curvature, d + 2),
                "z": self.z_, "z_mean": self._z_mean, "z_std": self._z_std,
                "z_noise": self.z_noise_,
                "n_iter_per_output": self.n_iter_per_output_, "delta_theta": self.delta_theta_,
                "n_iter": int(self.n_iter_), "converged": bool(self.converged_)}

    def _restore(self, values):
        self._restore_data(values)
        self.z_, self._z_mean, self._z_std = values["z"], values["z_mean"], values["z_std"]
        self.z_noise_ = values["z_noise"]
        self.n_iter_per_output_ = values["n_iter_per_output"]
        self.delta_theta_ = values["delta_theta"]
        self.n_iter_, self.converged_ = values["n_iter"], values["converged"]
        self._f_curvature, self._h_curvature = (
            [None if not np.any(c) else c for c in values[key]]
            for key in ("f_curvature", "h_curvature"))
        self._theta_h = values["h_hyperparameters"]
        self.f_hyperparameters_ = values["f_hyperparameters"]  # conditions both processes

    # -- hyperparameters -------------------------------------------------------------------------

    @property
    def f_hyperparameters_(self):
        self._check_fitted()
        return self._theta_f.copy()

    @f_hyperparameters_.setter
    def f_hyperparameters_(self, theta):
        if getattr(self, "_theta_h", None) is None:
            raise ValueError("f_hyperparameters_ can only be set after fit(X, Y)")
        m = self.n_outputs_
        theta = _validation.as_hyperparameters(theta, m, self.n_features_in_ + 1,
                                               "f_hyperparameters_")
        conditioned = [self._condition_h_process(self._theta_h[j], j) for j in range(m)]
        self._h_posteriors = [post for post, _ in conditioned]
        self._train_noise = np.stack([noise for _, noise in conditioned], axis=1)
        self._posteriors = [
            Posterior(self._X, self._Y[:, j], theta[j], self._train_noise[:, j], self.jitter,
                      self.max_jitter, j)
            for j in range(m)]
        self._theta_f = theta

    @property
    def h_hyperparameters_(self):
        self._check_fitted()
        return self._theta_h.copy()

    @h_hyperparameters_.setter
    def h_hyperparameters_(self, theta):
        if getattr(self, "_theta_h", None) is None:
            raise ValueError("h_hyperparameters_ can only be set after fit(X, Y)")
        self._theta_h = _validation.as_hyperparameters(theta, self.n_outputs_,
                                                       self.n_features_in_ + 2,
                                                       "h_hyperparameters_")
        self.f_hyperparameters_ = self._theta_f  # K_g changed: re-condition the f-process

    # -- prediction ------------------------------------------------------------------------------

    def _noise_variance_std(self, Xs):
        """g(Xs) in standardised-target units, (k, m); Xs in user units (the estimator's g:
        exp(mu_h), or the log-normal mean)."""
        Xs = self._query(Xs)
        predicted = [post.predict(Xs, self._X) for post in self._h_posteriors]
        log_mean = np.stack([mean for mean, _ in predicted], axis=1) * self._z_std + self._z_mean
        log_var = np.stack([var for _, var in predicted], axis=1) * self._z_std ** 2
        return np.exp(self._estimator.log_noise(log_mean, log_var))

    def noise_variance(self, Xs, y_scale=None):
        """g(x*) at Xs: (k, d) -> (k,) or (k, m): exp(mu_h(x*)) (Eq. 4 posterior mean), or for
        estimator="leverage" the log-normal mean exp(mu_h(x*) + var_h(x*) / 2).

        Original units, or with y_scale: (m,) the variance of y / y_scale (the standardised
        units of another model whose target standard deviations are y_scale).
        """
        self._check_fitted()
        if y_scale is None:
            return self._shape_output(self._noise_variance_std(Xs) * self._y_std ** 2)
        y_scale = np.asarray(y_scale, dtype=float)
        if y_scale.shape != (self.n_outputs_,) or not np.all(y_scale > 0):
            raise ValueError(f"y_scale must be {self.n_outputs_} positive numbers; got {y_scale}")
        return self._shape_output(self._noise_variance_std(Xs) * (self._y_std / y_scale) ** 2)

    def predict(self, Xs, noise=True):
        """Eq. 1 mean and variance at Xs: (k, d) -> (k,) or (k, m) each, original units.

        var = k_f** + g(x*) - k_f*^T (K_f + K_g)^-1 k_f* with g as ``noise_variance``;
        noise=False drops g.
        """
        Xq = self._query(Xs)
        mean = np.empty((Xq.shape[0], self.n_outputs_))
        var = np.empty_like(mean)
        for j, post in enumerate(self._posteriors):
            mean[:, j], var[:, j] = post.predict(Xq, self._X)
        if noise:
            var += self._noise_variance_std(Xs)
        mean = mean * self._y_std + self._y_mean
        var = var * self._y_std ** 2
        return self._shape_output(mean), self._shape_output(var)

    def log_marginal_likelihood(self, f_hyperparameters=None, eval_gradient=False):
        """Eq. 6 at the fitted K_g, per output (m,) or float, original units.

        With eval_gradient also returns d/d f_hyperparameters (standardised log space).
        """
        self._check_fitted()
        theta = (self._theta_f if f_hyperparameters is None else
                 _validation.as_hyperparameters(f_hyperparameters, self.n_outputs_,
                                                self.n_features_in_ + 1, "f_hyperparameters"))
        return self._log_marginal_likelihood(theta, eval_gradient)
