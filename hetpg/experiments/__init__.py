"""The paper's experiments (Sec. 3.2-3.6) as kinds, and the registry hetpg-reproduce reads.

    fig2   point / usv: het and gp, N = 5, 10, 20, 10 trials, U = 200 (learning curves)
    fig2-paper  point / usv: fig2's het runs at N = 10 with the other E-step estimator (Alg. 1)
    fig2-seeds  point / usv: fig2's grid on seeds 10-19 (not a paper figure: a check)
    fig3a  point / usv / auv: Sec. 3.2's model test, N = 1..20 random-policy trajectories of
           T = 20, 10 trials (model error against N)
    fig3a-policy  point: the same on trajectories of random policies of the policy class
    fig3b  auv, T = 100, N = 5, het and gp, 10 trials, U = 200 (learning curves, log scale)
    fig4   point / usv: paths of one fig2 run's policies as they improve, over the noise field

A kind (``registry.KINDS[name]``, ``registry.get(name)``) builds its experiments, one per domain
(``kind.build(...)``: each a sweep of ``hetpg.sweeps`` points); ``kind.summarise`` reads their
finished results (``results/<experiment>/``, never the work directories, so a fresh clone can do
it) and writes ``results/<experiment>.csv`` and ``.png``; ``kind.markdown`` formats those CSVs
as Markdown tables for docs/results.md. Quick experiments (``quick=True``: a few runs of a few
updates with cheap model settings) are named ``<experiment>-quick`` so that they never mix with
the paper-scale ones. The rooms:

    registry.py     the paper's kinds (FIG2, FIG2_PAPER, FIG2_SEEDS, FIG3A, FIG3A_POLICY, FIG3B,
                    FIG4, their scales): KINDS, get
    base.py         Scale, Experiment, the Kind skeleton (build, covering, summarise,
                    markdown), the model x N x trial grid and its run names
    training.py     TrainingFigure (fig2, fig2-paper, fig2-seeds, fig3b): learning curves, the
                    goal region, the success rules, the tables
    reference.py    the hand-made controllers the return rule compares with, and their return
    model_error.py  ModelErrorFigure (fig3a): model error against N, its table and figure
    paths.py        PathsFigure (fig4): one run's policies as paths
    model_test.py   the Sec. 3.2 model test itself (random-policy data, rollout errors,
                    the no-change reference)
    tasks.py        the sweep tasks: TrainTask (a training run), ModelErrorTask (a model test)
    tables.py       what the tables share: mean and SE, CSV cells, provenance, Markdown cells

This package imports none of its rooms: a sweep's worker that unpickles a task imports
``tasks`` and what it needs, not the figures' matplotlib.
"""
