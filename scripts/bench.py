"""Speed benchmarks, each against a reference measured in the same run.

    python scripts/bench.py                    # every section
    python scripts/bench.py --only gp predict  # some sections
    python scripts/bench.py --quick            # smaller sizes
    python scripts/bench.py --blas-threads 1   # pin BLAS threads (needs threadpoolctl)

Sections are functions ``bench_<name>(args)`` registered in ``SECTIONS``; each prints an aligned
table with the reference and the ratio. Timing goals live here, never in tests.
"""

import argparse
import contextlib
import os
import sys
import time
import warnings

import numpy as np

try:
    import hetpg  # noqa: F401
except ImportError:  # running from a checkout without installing: put the repo root on the path
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hetpg.gp import GP, ConvergenceWarning, HeteroscedasticGP  # noqa: E402


def _synthetic(rng, n, d=5, m=4):
    """Smooth outputs with input-dependent noise sd = 0.05 + 0.15 (x_1^2 + x_2^2): (n, d), (n, m)."""
    X = rng.uniform(-1.0, 1.0, (n, d))
    W = np.random.default_rng(123).standard_normal((d, m))
    F = np.sin(X @ W) + 0.5 * X[:, :m] ** 2
    sd = 0.05 + 0.15 * np.sum(X[:, :2] ** 2, axis=1, keepdims=True)
    return X, F + sd * rng.standard_normal((n, m))


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _table(title, header, rows):
    print(f"\n== {title}")
    cells = [header] + [[c if isinstance(c, str) else f"{c:.4g}" for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))


def _sklearn_gpr(d):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    kernel = ConstantKernel(1.0) * RBF(np.ones(d)) + WhiteKernel(0.1)
    return GaussianProcessRegressor(kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=0)


def bench_gp(args):
    """Standard GP fit: ours vs scikit-learn, d = 5, one output, no restarts."""
    rows = []
    for n in ([100, 200] if args.quick else [200, 800]):
        X, Y = _synthetic(np.random.default_rng(n), n, m=1)
        y = Y[:, 0]
        ours, t_ours = _timed(lambda: GP().fit(X, y))
        Xs = (X - X.mean(0)) / X.std(0)  # same standardised inputs for the reference
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sk, t_sk = _timed(lambda: _sklearn_gpr(X.shape[1]).fit(Xs, y))
        sk_lml = sk.log_marginal_likelihood_value_ - n * np.log(y.std())  # original units
        rows.append([str(n), t_ours, t_sk, t_sk / t_ours, ours.log_marginal_likelihood(), sk_lml,
                     ours.log_marginal_likelihood() - sk_lml])
    _table("GP fit (d=5, m=1, no restarts): goal speedup >= 3 at evidence no worse",
           ["n", "ours s", "sklearn s", "speedup", "ours lml", "sklearn lml", "lml diff"], rows)


def bench_hetgp(args):
    """HeteroscedasticGP, 4 outputs: cold fit, then warm refit on a new draw of the same size."""
    rows = []
    for n in ([100, 200] if args.quick else [200, 400, 800]):
        rng = np.random.default_rng(n)
        X, Y = _synthetic(rng, n)
        X2, Y2 = _synthetic(rng, n)
        _, t_gp = _timed(lambda: GP().fit(X2, Y2))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            cold, t_cold = _timed(
                lambda: HeteroscedasticGP(seed=0, max_iter=args.het_max_iter).fit(X, Y))
            warm, t_warm = _timed(lambda: HeteroscedasticGP(
                seed=1, max_iter=args.het_max_iter).fit(X2, Y2, init=cold))
        em_steps = int(warm.n_iter_per_output_.sum())  # M steps summed over outputs
        rows.append([str(n), t_gp, t_cold, str(cold.n_iter_), t_warm, str(warm.n_iter_),
                     str(warm.converged_), t_warm / em_steps, t_warm / t_gp,
                     float(np.sum(warm.log_marginal_likelihood()))])
    _table(f"HeteroscedasticGP (d=5, m=4, tol=1e-4, max_iter={args.het_max_iter}): goal warm "
           "refit of n=800 < 2 s; reference = GP fit",
           ["n", "GP s", "cold s", "cold EM it", "warm s", "warm EM it", "converged",
            "s/EM step/output", "warm/GP", "warm lml sum"], rows)


def bench_predict(args):
    """predict throughput at n training points, 4 outputs, vs scikit-learn predict per output."""
    n, k = (200, 2000) if args.quick else (800, 10000)
    rng = np.random.default_rng(0)
    X, Y = _synthetic(rng, n)
    Xq = rng.uniform(-1.0, 1.0, (k, X.shape[1]))
    gp = GP().fit(X, Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        hgp = HeteroscedasticGP(seed=0, max_iter=5).fit(X, Y)
        sks = [_sklearn_gpr(X.shape[1]).set_params(optimizer=None).fit(X, Y[:, j])
               for j in range(Y.shape[1])]
    _, t_sk = _timed(lambda: [s.predict(Xq, return_std=True) for s in sks])
    rows = []
    for name, model in (("GP", gp), ("HeteroscedasticGP", hgp)):
        _, t = _timed(lambda: model.predict(Xq))
        rows.append([name, t, k / t, t_sk, t_sk / t])
    _table(f"predict (n={n}, m=4, {k} query points, mean + var)",
           ["model", "ours s", "points/s", "sklearn s", "speedup"], rows)


SECTIONS = {"gp": bench_gp, "hetgp": bench_hetgp, "predict": bench_predict}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(SECTIONS), metavar="NAME",
                        help=f"sections to run, of {sorted(SECTIONS)}")
    parser.add_argument("--quick", action="store_true", help="smaller sizes")
    parser.add_argument("--het-max-iter", type=int, default=1000,
                        help="EM iteration cap of the hetgp section (default 1000, Sec. 3.1)")
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="limit BLAS threads (threadpoolctl); default: leave as is")
    args = parser.parse_args(argv)
    limit = contextlib.nullcontext()
    if args.blas_threads is not None:
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(args.blas_threads, user_api="blas")
    print(f"cores: {os.cpu_count()}, BLAS threads: "
          f"{args.blas_threads if args.blas_threads is not None else 'default'}")
    with limit:
        for name in args.only or SECTIONS:
            SECTIONS[name](args)


if __name__ == "__main__":
    main()
