"""Before/after table from refit_bench.py JSON files of the two own chains (warm updates)."""
import json, sys
import numpy as np
rows = []
print(f"{'data':8s} {'n x m':7s} {'s/warm fit':>15s} {'LAPACK units':>15s} {'EM it (sum over outputs)':>25s} "
      f"{'grad evals/output':>18s} {'factorisations/output':>22s} {'lml/pt (sum of outputs) b -> a':>32s}")
for ds in ("usv10", "usv20", "auv5", "point20"):
    b = json.load(open(f"/tmp/bench_{sys.argv[1]}_{ds}.json"))
    a = json.load(open(f"/tmp/bench_{sys.argv[2]}_{ds}.json"))
    def stats(j):
        rs = [r for r in j["records"] if r["warm"]]
        m = rs[0]["m"]
        return dict(n=rs[0]["n"], m=m, s=np.mean([r["seconds"] for r in rs]),
                    u=np.mean([r["seconds"] / r.get("unit", j["unit"]) for r in rs]),
                    it=np.mean([sum(r["iters"]) for r in rs]),
                    g=np.mean([sum(r["f_grad_evals"]) + sum(r.get("h_grad_evals", r["h_evals"])) for r in rs]) / m,
                    f=np.mean([sum(r["f_value_evals"]) + sum(r["h_evals"]) + (0 if "h_grad_evals" in r else sum(r["f_grad_evals"])) for r in rs]) / m,
                    l=np.mean([r["lml_sum_per_point"] for r in rs]))
    sb, sa = stats(b), stats(a)
    print(f"{ds:8s} {sb['n']}x{sb['m']:<3d} {sb['s']:6.2f} -> {sa['s']:5.2f} {sb['u']:6.0f} -> {sa['u']:5.0f} {sb['it']:11.1f} -> {sa['it']:5.1f}     "
          f"{sb['g']:7.0f} -> {sa['g']:4.0f}   {sb['f']:9.0f} -> {sa['f']:5.0f}        {sb['l']:9.4f} -> {sa['l']:8.4f}")
