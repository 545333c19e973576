"""Numbers behind docs/results.md's Fig. 3a AUV bullets, from the committed model tests.

    python docs/notes/fig3a-scripts/summary.py [--domain auv]     (from the repository root)

Paired het-against-gp comparison of the horizontal rollout MSE (trial t of both models has
seed t and the same data), by range of N, with a Wilcoxon signed-rank test and the count of
pairs within 0.1 % of each other; per N, the trials in which each model beats its trial's
no-change reference; EM iterations per output; the largest noise-free rollout MSE from each N
on; total fit time; how far each trial's test trajectory moves, its range from the beacon and
the USBL noise there.
"""
import argparse
import glob
import json

import numpy as np
from scipy import stats

from envs import common
from hetpg import domains
from hetpg.experiments import no_change_errors, random_policy_data

parser = argparse.ArgumentParser()
parser.add_argument("--domain", default="auv")
args = parser.parse_args()
tests = [json.load(open(f)) for f in glob.glob(f"results/fig3a-{args.domain}/*/model-error.json")]
names = tests[0]["state_names"]
spec = domains.get(args.domain)
horizontal = [names[i] for i in spec.position_index[:2]]
by = {(r["settings"]["model"], r["settings"]["trajectories"], r["settings"]["seed"]):
      np.mean([r["rollout"][v] for v in horizontal]) for r in tests}
ns = sorted({k[1] for k in by})
seeds = sorted({k[2] for k in by})
print(f"{len(tests)} tests, N = {ns[0]}..{ns[-1]}, trials {seeds}")
for lo, hi in ((ns[0], 6), (7, 13), (14, ns[-1])):
    pairs = [(by[("het", n, t)], by[("gp", n, t)]) for n in range(lo, hi + 1) for t in seeds
             if ("het", n, t) in by and ("gp", n, t) in by]
    h, g = np.array(pairs).T
    tied = np.abs(h - g) <= 1e-3 * np.maximum(h, g)
    print(f"N = {lo}-{hi}: het below gp in {(h < g).sum()} of {len(h)}, median ratio het/gp "
          f"{np.median(h / g):.2f}, Wilcoxon p = {stats.wilcoxon(h, g).pvalue:.2g}; within "
          f"0.1 %: {tied.sum()}, het worse {((h > g) & ~tied).sum()}, better "
          f"{((h < g) & ~tied).sum()}")
reference = {t: np.mean(no_change_errors(args.domain, t, tests[0]["settings"]["horizon"])
                        ["rollout"][list(spec.position_index[:2])]) for t in seeds}
print("no-change reference per trial:", ", ".join(f"{reference[t]:.3g}" for t in seeds))
for model in ("het", "gp"):
    beats = [sum(int(by[(model, n, t)] < reference[t]) for t in seeds if (model, n, t) in by)
             for n in ns]
    print(f"{model}: trials below their no-change reference, per N {ns[0]}..{ns[-1]}: {beats}; "
          f"{sum(beats)} of {sum((model, n, t) in by for n in ns for t in seeds)} tests")
het = [r for r in tests if r["settings"]["model"] == "het"]
per = np.array([r["em_iterations_per_output"] for r in het])
print("EM iterations, median per output:",
      ", ".join(f"{v} {m:g}" for v, m in zip(names, np.median(per, axis=0))))
print(f"fits with every output under 10: {(per < 10).all(axis=1).sum()} of {len(per)}; "
      f"output fits under 10: {(per < 10).mean():.1%}; at the cap: "
      f"{sum(r['em_iterations'] >= r['settings']['max_iter'] for r in het)}; "
      f"slowest output x or y: {sum(names[int(np.argmax(p))] in horizontal for p in per)}")
for lo in (1, 2, 3, 7):
    worst = max(r["rollout"][v] for r in tests if r["settings"]["trajectories"] >= lo
                for v in names if v not in horizontal)
    print(f"largest noise-free rollout MSE at N >= {lo}: {worst:.2g}")
print(f"fit seconds, all tests: {sum(r['fit_seconds'] for r in tests):.0f}")
moved, ranges = [], []
for t in seeds:
    test = random_policy_data(spec, 1, t, tests[0]["settings"]["horizon"], stream=1)
    i = [names.index(v) for v in horizontal]
    moved.append(np.hypot(*(test.true_next[-1, i] - test.true_states[0, i])))
    ranges.append(np.hypot(*test.true_states[:, i].T))
low, high = min(r.min() for r in ranges), max(r.max() for r in ranges)
alpha = common.usbl_noise_parameters(spec.make_env().physics)
print(f"test trajectories: moved {min(moved):.2f}-{max(moved):.2f} m; {low:.0f}-{high:.0f} m from "
      f"the beacon, USBL sd {common.usbl_noise_sd(low, *alpha):.1f}-"
      f"{common.usbl_noise_sd(high, *alpha):.1f} m (alpha_a, alpha_x = {alpha})")
