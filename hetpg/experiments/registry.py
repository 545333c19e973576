"""The paper's experiment kinds, the one list hetpg-reproduce reads (subcommands, domains,
help texts, the order of ``all``)."""

from hetpg import checks
from hetpg.experiments.base import Scale
from hetpg.experiments.baselines import BUDGETS, LEARNER_N, BaselineFigure
from hetpg.experiments.model_error import ModelErrorFigure
from hetpg.experiments.paths import PathsFigure
from hetpg.experiments.training import TrainingFigure

FIG2 = TrainingFigure(
    "fig2", ("point", "usv"), help="learning curves of point and usv",
    paper=Scale((5, 10, 20), 10, 200), quick=Scale((2,), 2, 3, dict(n_samples=10, max_iter=2)))
FIG2_PAPER = TrainingFigure(
    "fig2-paper", ("point", "usv"),
    help="fig2's heteroscedastic runs at N = 10 with the other E-step estimator (Alg. 1's)",
    # Issue 25: the learner's estimator ("leverage") was chosen by the grid at N = 10; the
    # other one, Alg. 1 as the paper writes it, runs at N = 10 beside it with fig2's
    # configuration otherwise.
    paper=Scale((10,), 10, 200, dict(estimator="paper")),
    quick=Scale((2,), 2, 3, dict(estimator="paper", n_samples=10, max_iter=2)),
    models=("het",))  # the standard GP has no E step
FIG2_SEEDS = TrainingFigure(
    "fig2-seeds", ("point", "usv"),
    help="fig2's grid on seeds 10-19, which no learner was designed or chosen on",
    # Issue 25: the learner was designed on failing trials of seeds 0-9 and its estimator
    # chosen by that grid; the same grid on seeds it never saw says whether it generalises.
    paper=Scale((5, 10, 20), 10, 200, first_trial=10),
    quick=Scale((2,), 2, 3, dict(n_samples=10, max_iter=2), first_trial=10),
    paper_experiment=False)
FIG3A = ModelErrorFigure(
    "fig3a", ("point", "usv", "auv"), help="model error against N (Sec. 3.2)",
    # Sec. 3.2: HeteroscedasticGP(tol=1e-4) with its default max_iter and M.
    paper=Scale(tuple(range(1, 21)), 10, None,
                dict(horizon=20, tol=1e-4, max_iter=1000, n_samples=100)),
    quick=Scale((1, 2, 4), 2, None, dict(horizon=20, tol=1e-4, max_iter=3, n_samples=10)))
FIG3A_POLICY = ModelErrorFigure(
    "fig3a-policy", ("point",),
    help="fig3a's model test on trajectories of random policies of the policy class",
    # Issue 25: the other reading of Sec. 3.2's "a test trajectory produced from a random
    # policy initialization" (hetpg.experiments.model_test.ACTIONS), beside fig3a's uniform
    # random actions; the rest is fig3a's.
    paper=Scale(tuple(range(1, 21)), 10, None,
                dict(horizon=20, tol=1e-4, max_iter=1000, n_samples=100, actions="policy")),
    quick=Scale((1, 2, 4), 2, None,
                dict(horizon=20, tol=1e-4, max_iter=3, n_samples=10, actions="policy")))
FIG3B = TrainingFigure(
    "fig3b", ("auv",), help="auv learning curves, T = 100",
    # The paper does not state U for the AUV (Fig. 3b): 200 as for Fig. 2, an option.
    paper=Scale((5,), 10, 200, dict(horizon=100)),
    quick=Scale((1,), 2, 2, dict(horizon=100, n_samples=10, max_iter=2)), log_scale=True,
    overlay="model")  # the paper's Fig. 3b compares the two models on one plot
FIG4 = PathsFigure(
    "fig4", ("point", "usv"), help="paths as the policy improves", source=FIG2,
    trajectories=10)  # N of the fig2 run whose policies Fig. 4 shows (the paper does not say)

BASELINES = BaselineFigure(
    "baselines", ("point", "usv"),
    help="model-free SAC and PPO (stable-baselines3) at the learner's episode budget and 10x",
    # Issue 27: 10 seeds to 10x the learner's 2000 training episodes (N = 10 x U = 200), one
    # evaluation every N episodes as the learner's one per update; the 2000-episode budget is
    # the same runs' row at 2000 (nothing in either agent's setting depends on the budget).
    paper=Scale((), 10, None, dict(episodes=max(BUDGETS), eval_every=LEARNER_N)),
    quick=Scale((), 1, None, dict(episodes=100, eval_every=LEARNER_N)), source=FIG2)

KINDS = {kind.name: kind for kind in (FIG2, FIG2_PAPER, FIG2_SEEDS, FIG3A, FIG3A_POLICY,
                                      FIG3B, FIG4, BASELINES)}


def paper_kinds():
    """The kinds of the paper's experiments, in order (``hetpg-reproduce all``)."""
    return [kind for kind in KINDS.values() if kind.paper]


def get(name):
    """The kind called `name` (a key of ``KINDS``)."""
    return KINDS[checks.choice("figure", name, KINDS)]
