"""Pair comparison over the four learner data sets: the new code's own chain (cold fit on
update 1, warm after, carrying curvature); at each warm update, the baseline also refits from
the new chain's previous model. Summarises evidence differences per point (new - orig) for
noisy outputs (lml/pt < 3) and noise-free ones, evaluations, seconds.
    python tmp-scripts/pair_all.py [--updates 4] [--set NAME=VALUE ...] [--datasets usv10 ...]
"""
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse, copy, json, pathlib, sys, time, warnings
import numpy as np
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from refit_bench import load_impl, seeds, Counter, lapack_unit
from hetpg.data import Transitions

MAXITER = {"usv10": 5, "usv20": 5, "point20": 10, "auv5": 10, "usv10s1": 5, "point20s1": 10}
p = argparse.ArgumentParser()
p.add_argument("--updates", type=int, default=4)
p.add_argument("--set", nargs="*", default=[])
p.add_argument("--datasets", nargs="*", default=["usv10", "point20", "usv20", "auv5"])
p.add_argument("--new", default="new")
p.add_argument("--json", default=None)
p.add_argument("--perturb-new", type=float, default=0.0,
               help="the 'new' side sees X * (1 + this): rounding-only change (noise floor)")
args = p.parse_args()
orig = load_impl("orig")
new = load_impl("orig_copy") if args.new == "orig" else load_impl(args.new)
for s in args.set:
    k, v = s.split("=")
    old = getattr(new, k); setattr(new, k, (float(v) != 0) if isinstance(old, bool) else type(old)(float(v)))
co, cn = Counter(orig), Counter(new)


def convert(model, mod):
    if model is None:
        return None
    out = mod.HeteroscedasticGP.__new__(mod.HeteroscedasticGP)
    out.__dict__.update(copy.deepcopy(model.__dict__))
    return out


def fit(mod, c, X, Y, k, mi, init):
    c.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        m = mod.HeteroscedasticGP(n_samples=100, tol=1e-4, max_iter=mi, seed=seeds(0, k, 4)[1],
                                  h_optimize="first").fit(X, Y, init=init)
        dt = time.perf_counter() - t0
    grads = sum(sum(v.values()) for v in c.grads.values())
    facts = sum(sum(v.values()) for v in c.evals.values())
    return m, dt, grads, facts


records = []
for ds in args.datasets:
    files = sorted(pathlib.Path("/tmp/hetdata", ds, "transitions").glob("update-*.npz"))[:args.updates]
    prev = None
    for k, f in enumerate(files):
        d = Transitions.load(f)
        X, Y = d.inputs(), d.targets()
        unit = lapack_unit(len(X))
        Xn = X * (1.0 + args.perturb_new) if args.perturb_new else X
        mn, tn, gn, fn = fit(new, cn, Xn, Y, k, MAXITER[ds], convert(prev, new))
        if k > 0:
            mo, to, go, fo = fit(orig, co, X, Y, k, MAXITER[ds], convert(prev, orig))
            lo = mo.log_marginal_likelihood() / len(X)
            ln = mn.log_marginal_likelihood() / len(X)
            rec = dict(ds=ds, update=k + 1, t_orig=to, t_new=tn, unit=unit, g_orig=go, g_new=gn,
                       f_orig=fo, f_new=fn, lml_orig=lo.tolist(), lml_new=ln.tolist(),
                       it_orig=mo.n_iter_per_output_.tolist(), it_new=mn.n_iter_per_output_.tolist())
            records.append(rec)
            print(f"{ds} u{k+1}: t {to:6.2f}->{tn:6.2f}s ({to/tn:4.1f}x) units {to/unit:5.0f}->{tn/unit:5.0f} "
                  f"grads {go}->{gn} facts {fo}->{fn} diff/pt " + " ".join(f"{v:+.4f}" for v in ln - lo), flush=True)
        prev = mn
noisy = [(r["lml_new"][j] - r["lml_orig"][j]) for r in records for j in range(len(r["lml_new"])) if r["lml_orig"][j] < 3]
clean = [(r["lml_new"][j] - r["lml_orig"][j]) for r in records for j in range(len(r["lml_new"])) if r["lml_orig"][j] >= 3]
print(f"SUMMARY set={args.set}: noisy outputs n={len(noisy)} mean {np.mean(noisy):+.4f} min {np.min(noisy):+.4f} "
      f"worse>1e-3: {sum(v < -1e-3 for v in noisy)} | noise-free n={len(clean)} mean {np.mean(clean):+.4f} "
      f"min {np.min(clean):+.4f} worse>1e-3: {sum(v < -1e-3 for v in clean)} better>1e-3: {sum(v > 1e-3 for v in clean)}")
for ds in args.datasets:
    rs = [r for r in records if r["ds"] == ds]
    print(f"  {ds}: time ratio {np.sum([r['t_orig'] for r in rs]) / np.sum([r['t_new'] for r in rs]):.2f}x, "
          f"units/fit {np.mean([r['t_orig']/r['unit'] for r in rs]):.0f} -> {np.mean([r['t_new']/r['unit'] for r in rs]):.0f}, "
          f"grads/fit {np.mean([r['g_orig'] for r in rs]):.0f} -> {np.mean([r['g_new'] for r in rs]):.0f}, "
          f"factorisations/fit {np.mean([r['f_orig'] for r in rs]):.0f} -> {np.mean([r['f_new'] for r in rs]):.0f}")
if args.json:
    json.dump(records, open(args.json, "w"), indent=1)
