"""Per-fit comparison from the same init: for each update k, the init is the model of update
k-1 from the chain of --chain (new or orig); both implementations refit from it.
Prints evidence per point per output (orig, new, new - orig) and counts.
    python tmp-scripts/pair_compare.py /tmp/hetdata/usv10 --max-iter 5 [--chain new]
"""
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse, copy, pathlib, sys, time, warnings
import numpy as np
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from refit_bench import load_impl, seeds
from hetpg.data import Transitions

p = argparse.ArgumentParser()
p.add_argument("run"); p.add_argument("--max-iter", type=int, required=True)
p.add_argument("--updates", type=int, default=5); p.add_argument("--chain", default="new")
p.add_argument("--new", default="new")
args = p.parse_args()
mods = {"orig": load_impl("orig"), "new": load_impl(args.new)}


def convert(model, mod):
    if model is None:
        return None
    out = mod.HeteroscedasticGP.__new__(mod.HeteroscedasticGP)
    out.__dict__.update(copy.deepcopy(model.__dict__))
    return out


files = sorted(pathlib.Path(args.run, "transitions").glob("update-*.npz"))[:args.updates]
prev = None
tot = {"orig": [], "new": []}
for k, f in enumerate(files):
    d = Transitions.load(f)
    X, Y = d.inputs(), d.targets()
    res = {}
    for name, mod in mods.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            mdl = mod.HeteroscedasticGP(n_samples=100, tol=1e-4, max_iter=args.max_iter,
                                        seed=seeds(0, k, 4)[1], h_optimize="first").fit(
                X, Y, init=convert(prev, mod))
            res[name] = (mdl, time.perf_counter() - t0)
    lo = np.atleast_1d(res["orig"][0].log_marginal_likelihood()) / len(X)
    ln = np.atleast_1d(res["new"][0].log_marginal_likelihood()) / len(X)
    print(f"update {k+1}: orig {res['orig'][1]:.2f}s it {res['orig'][0].n_iter_per_output_}  new {res['new'][1]:.2f}s it {res['new'][0].n_iter_per_output_}")
    print("   orig " + " ".join(f"{v:9.4f}" for v in lo))
    print("   new  " + " ".join(f"{v:9.4f}" for v in ln))
    print("   diff " + " ".join(f"{v:9.4f}" for v in ln - lo))
    prev = res[args.chain][0]
