"""Before/after table from pair_all.py JSON files (warm fits, same init for both codes)."""
import json, sys
import numpy as np
for path in sys.argv[1:]:
    recs = json.load(open(path))
    print(f"== {path}")
    print(f"{'data':9s} {'n x m':8s} {'fits':4s} {'s before':>8s} {'s after':>8s} {'x':>5s} {'u before':>8s} {'u after':>8s} "
          f"{'EM it b/a (max out)':>19s} {'grads/out b/a':>14s} {'facts/out b/a':>14s} {'lml/pt b (sum out)':>18s} {'a':>8s} {'noisy d min/mean':>17s} {'clean d min/mean':>17s}")
    for ds in dict.fromkeys(r["ds"] for r in recs):
        rs = [r for r in recs if r["ds"] == ds]
        m = len(rs[0]["lml_new"])
        n = None
        to = np.mean([r["t_orig"] for r in rs]); tn = np.mean([r["t_new"] for r in rs])
        uo = np.mean([r["t_orig"] / r["unit"] for r in rs]); un = np.mean([r["t_new"] / r["unit"] for r in rs])
        ito = np.mean([max(r["it_orig"]) for r in rs]); itn = np.mean([max(r["it_new"]) for r in rs])
        go = np.mean([r["g_orig"] for r in rs]) / m; gn = np.mean([r["g_new"] for r in rs]) / m
        fo = np.mean([r["f_orig"] for r in rs]) / m; fn = np.mean([r["f_new"] for r in rs]) / m
        lo = np.mean([sum(r["lml_orig"]) for r in rs]); ln = np.mean([sum(r["lml_new"]) for r in rs])
        noisy = [r["lml_new"][j] - r["lml_orig"][j] for r in rs for j in range(m) if r["lml_orig"][j] < 3]
        clean = [r["lml_new"][j] - r["lml_orig"][j] for r in rs for j in range(m) if r["lml_orig"][j] >= 3]
        print(f"{ds:9s} {'':8s} {len(rs):4d} {to:8.2f} {tn:8.2f} {to/tn:5.2f} {uo:8.0f} {un:8.0f} {ito:9.1f}/{itn:<9.1f} {go:6.0f}/{gn:<7.0f} {fo:6.0f}/{fn:<7.0f} {lo:18.4f} {ln:8.4f} "
              f"{min(noisy):+.4f}/{np.mean(noisy):+.4f}  {min(clean):+.4f}/{np.mean(clean):+.4f}")
    noisy = [r["lml_new"][j] - r["lml_orig"][j] for r in recs for j in range(len(r["lml_new"])) if r["lml_orig"][j] < 3]
    clean = [r["lml_new"][j] - r["lml_orig"][j] for r in recs for j in range(len(r["lml_new"])) if r["lml_orig"][j] >= 3]
    print(f"  noisy outputs: {len(noisy)} fits, worse by >1e-3: {sum(v < -1e-3 for v in noisy)}, better by >1e-3: {sum(v > 1e-3 for v in noisy)}, "
          f"min {min(noisy):+.4f} max {max(noisy):+.4f} mean {np.mean(noisy):+.4f}")
    print(f"  noise-free outputs: {len(clean)} fits, worse by >1e-3: {sum(v < -1e-3 for v in clean)}, better by >1e-3: {sum(v > 1e-3 for v in clean)}, "
          f"min {min(clean):+.4f} max {max(clean):+.4f} mean {np.mean(clean):+.4f}")
