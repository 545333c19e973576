"""Refit chain on a run's own transition files: cold fit on update 1, warm fits after, as
hetpg.pg.Trainer.fit does. Reports seconds, LAPACK units (dpotrf+dpotrs+dpotri of the same n,
measured in this process), EM iterations, evidence evaluations per output, evidence per point.

    python tmp-scripts/refit_bench.py /tmp/hetdata/usv10 --max-iter 5 --impl orig new
"""
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse, collections, importlib.util, json, pathlib, sys, time, warnings
import numpy as np
from scipy.linalg import lapack

HERE = pathlib.Path(__file__).resolve().parent


def load_impl(name):
    if name == "orig":
        spec = importlib.util.spec_from_file_location("gp_orig", HERE / "gp_orig.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    if name == "new":
        import hetpg.gp as mod
        return mod
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def seeds(seed, update, count):
    return [int(s) for s in np.random.SeedSequence([seed, update]).generate_state(count)]


def lapack_unit(n, reps=9):
    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, 6))
    K = np.exp(-0.5 * ((A[:, None, :] - A[None, :, :]) ** 2).sum(-1)) + 1e-2 * np.eye(n)
    y = rng.standard_normal(n)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        L, _ = lapack.dpotrf(K, lower=1, clean=1)
        lapack.dpotrs(L, y, lower=1)
        lapack.dpotri(L, lower=1)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


class Counter:
    """Counts hetpg.kernels.EvidencePoint factorisations and gradients per process and output."""

    def __init__(self, mod):
        import hetpg.kernels as kernels
        self.reset()
        counter = self
        cls = kernels.EvidencePoint
        init0, grad0 = cls.__init__, cls.gradient

        def init(pt, evidence, theta, keep_factor=True):
            pt._count_key = ("f" if evidence.fixed_noise is not None else "h", evidence.output)
            counter.evals[(pt._count_key[0], False)][evidence.output] += 1
            return init0(pt, evidence, theta, keep_factor)

        def gradient(pt):
            if pt._grad is None:
                counter.grads[pt._count_key[0]][pt._count_key[1]] += 1
            return grad0(pt)
        cls.__init__, cls.gradient = init, gradient
        self.lapack = collections.Counter()

    def reset(self):
        self.evals = collections.defaultdict(lambda: collections.Counter())
        self.lapack = collections.Counter()
        self.grads = collections.defaultdict(lambda: collections.Counter())


def main():
    p = argparse.ArgumentParser()
    p.add_argument("run")
    p.add_argument("--max-iter", type=int, required=True)
    p.add_argument("--impl", nargs="+", default=["orig", "new"])
    p.add_argument("--updates", type=int, default=5)
    p.add_argument("--target", default="delta")
    p.add_argument("--json", default=None)
    p.add_argument("--no-count", action="store_true")
    p.add_argument("--search", default=None)
    p.add_argument("--perturb", type=float, default=0.0,
                   help="scale X by (1 + perturb): a rounding-only change of the same data")
    args = p.parse_args()
    sys.path.insert(0, str(HERE.parent))
    from hetpg.data import Transitions
    files = sorted(pathlib.Path(args.run, "transitions").glob("update-*.npz"))[:args.updates]
    data = [Transitions.load(f) for f in files]
    n = len(data[0])
    unit0 = lapack_unit(n)
    out = []
    for impl in args.impl:
        mod = load_impl(impl)
        counter = None if args.no_count else Counter(mod)
        model = None
        for k, d in enumerate(data):
            X, Y = d.inputs(), d.targets(args.target)
            if args.perturb:
                X = X * (1.0 + args.perturb)
            seed = seeds(0, k, 4)[1]
            if counter:
                counter.reset()
            unit_here = lapack_unit(n)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                new = mod.HeteroscedasticGP(n_samples=100, tol=1e-4, max_iter=args.max_iter,
                                            seed=seed, h_optimize="first", estimator="paper",
                                            **({"search": args.search} if args.search else {})
                                            ).fit(X, Y, init=model)
                dt = time.perf_counter() - t0
            lml = np.atleast_1d(new.log_marginal_likelihood())
            rec = dict(impl=impl, update=k + 1, warm=model is not None, n=len(X), m=Y.shape[1],
                       d=X.shape[1], seconds=dt, n_iter=int(new.n_iter_),
                       iters=new.n_iter_per_output_.tolist(), lml_per_point=(lml / len(X)).tolist(),
                       lml_sum_per_point=float(lml.sum() / len(X)),
                       dtheta=np.asarray(new.delta_theta_).tolist())
            if counter:
                ev = counter.evals
                rec["f_grad_evals"] = [counter.grads["f"][j] for j in range(Y.shape[1])]
                rec["f_value_evals"] = [ev[("f", False)][j] for j in range(Y.shape[1])]
                rec["h_evals"] = [ev[("h", False)][j] for j in range(Y.shape[1])]
                rec["h_grad_evals"] = [counter.grads["h"][j] for j in range(Y.shape[1])]
                rec["lapack"] = dict(counter.lapack)
            rec["unit"] = unit_here
            rec["units"] = dt / unit_here
            out.append(rec)
            model = new
            print(json.dumps(rec), flush=True)
    unit1 = lapack_unit(n)
    print(f"# LAPACK unit n={n}: {unit0*1e3:.2f} ms (start) {unit1*1e3:.2f} ms (end)")
    unit = float(np.median([r["unit"] for r in out] + [unit0, unit1]))
    print(f"# median LAPACK unit {unit*1e3:.2f} ms; units column = seconds / unit measured before each fit")
    print(f"{'impl':>6} {'upd':>3} {'warm':>4} {'s':>7} {'units':>7} {'EMit':>10} "
          f"{'f factorisations/gradients per output':>37} {'h ev':>12} {'lml/pt per output':>40}")
    for r in out:
        print(f"{r['impl']:>6} {r['update']:>3} {str(r['warm'])[0]:>4} {r['seconds']:7.2f} "
              f"{r['units']:7.0f} {str(r['iters']):>10} "
              f"{str(r.get('f_value_evals', '')):>18}/{str(r.get('f_grad_evals', '')):<18} {str(r.get('h_evals','')):>12} "
              f"{' '.join(f'{v:9.4f}' for v in r['lml_per_point'])}")
    if args.json:
        json.dump(dict(unit=unit, unit0=unit0, unit1=unit1, records=out), open(args.json, "w"), indent=1)


if __name__ == "__main__":
    main()
