"""Model-free baselines against the model-based learner (issue 27): stable-baselines3's SAC and
PPO (``hetpg.baselines``) on the point robot and the USV, at the learner's episode budget and
10x it, beside fig2's N = 10 runs of both models.

Every curve is read against **training episodes**: a baseline's evaluation k comes after
k * eval_every (10) training episodes, the learner's update u after u * N (10) trajectories, so
evaluation k and update k are after the same number of true-environment training episodes
(the learner's evaluation episodes, one per update, are not counted for either).

Tables (``results/baselines-<domain>.csv``), one row per method (het and gp from
``results/fig2-<domain>``, N = 10; each agent and setting) and budget (2000 and 20000
training episodes, where reached): the trials, the success rules of Fig. 2 over the last 20
evaluations before the budget (``hetpg.experiments.training``: (a) the median goal distance
within 10 m, (b) 18 of 20 within, (c) the return within 5 % of the hand-made controller's),
the mean true return there, ``episodes_to_majority`` (the first budget at which rule (a)
holds in more than half of the method's trials: "the episodes it needs in most seeds"),
``episodes_to_majority_ratio`` (that, as a multiple of the heteroscedastic learner's at its
own budget, 2000: "how much the model saves"; NaN where either never holds) and
``wall_seconds_mean`` (the training seconds to that budget, on the runs' machine). The
per-run table: ``-trials.csv``.
"""

import dataclasses
import math

import numpy as np

from hetpg import baselines, checks, plot, runs, sweeps
from hetpg.experiments import training
from hetpg.experiments.base import MAX_TRIALS, Experiment, Kind
from hetpg.experiments.reference import reference_return
from hetpg.experiments.tables import (count_of, finished, markdown_table, mean_and_se, mean_se,
                                      number)

LEARNER_N = 10  # fig2's runs that share the baselines' budget: N = 10 trajectories per update
BUDGETS = (2000, 20000)  # training episodes: the learner's own (N = 10 x U = 200) and 10x
METHODS = tuple(f"{a}-{s}" for a in baselines.AGENTS for s in baselines.SETTINGS)


class BaselineTask:
    """A baseline run (``hetpg.baselines.train``) of ``Settings(**settings)``."""

    FILES = (baselines.CONFIG, baselines.METRICS)

    @staticmethod
    def settings(settings):
        checks.known_settings(settings, [f.name for f in dataclasses.fields(baselines.Settings)],
                              "a hetpg.baselines.Settings setting")
        return baselines.Settings(**settings)

    @classmethod
    def check(cls, settings):
        cls.settings(settings)

    @classmethod
    def cost(cls, settings):
        s = cls.settings(settings)
        return s.episodes * (20.0 if s.agent == "sac" else 1.0)  # SAC: a gradient step a step

    @classmethod
    def run(cls, point, folder, on_update=None):
        baselines.train(folder, cls.settings(point.settings), on_evaluation=on_update)
        return {name: (folder / name).read_bytes() for name in cls.FILES}

    @classmethod
    def finished(cls, point, folder):
        return cls.left_out(point, folder) is None and folder.is_dir()

    @classmethod
    def left_out(cls, point, folder):
        """Why results folder `folder` does not hold this run finished (None when it does or
        there is no folder); SweepError when it holds another run."""
        if not folder.is_dir():
            return None
        settings = cls.settings(point.settings)
        if not (folder / baselines.CONFIG).is_file():
            return f"no {baselines.CONFIG}"
        try:
            written = baselines.read_config(folder)
        except baselines.BaselineError as error:
            return str(error)
        if not written.same_run(settings):
            raise sweeps.SweepError(f"{folder / baselines.CONFIG}: the settings {written} are "
                                    f"not the sweep's {settings}: remove it or choose another "
                                    "results directory")
        try:
            rows = len(baselines.read_metrics(folder)["update"])
        except baselines.BaselineError as error:
            return str(error)
        if rows < settings.evaluations + 1:
            return (f"{baselines.METRICS} holds {rows - 1} of the {settings.evaluations} evaluations "
                    f"of a {settings.episodes}-episode run (a shorter run, or one still going)")
        return None

    @staticmethod
    def summary(folder):
        m = baselines.read_metrics(folder)
        return (f"true return {m['true_return'][-1]:.1f} after {m['episodes'][-1]:.0f} "
                f"episodes, closest approach {m['closest_distance'][-1]:.1f} m")


def _picked(name, chosen, allowed):
    """Of `allowed`, in its order, those in `chosen` (None: all); SettingError naming `name`
    for an unknown value or an empty choice."""
    if chosen is None:
        return tuple(allowed)
    chosen = [checks.choice(name, value, allowed) for value in chosen]
    if not chosen:
        raise checks.SettingError(name, f"at least one {name[:-1]}", chosen)
    return tuple(value for value in allowed if value in chosen)


def run_name(domain, agent, setting, seed):
    return f"{domain}-{agent}-{setting}-s{seed}"


class BaselineFigure(Kind):
    """SAC and PPO, each with its default, zoo and normalized setting, seeds 0..trials-1,
    against fig2's het and gp runs at N = 10."""

    trains = False  # --updates does not apply: the budget is --episodes
    options = ("agents", "settings", "episodes")

    def __init__(self, name, domains, help, paper, quick, source):
        # not one of the paper's experiments: ``hetpg-reproduce all`` leaves it out
        super().__init__(name, domains, help, paper_experiment=False)
        self.paper_scale, self.quick_scale = paper, quick
        self.source = source  # the training kind of the learner's runs (fig2)

    def scale(self, quick=False):
        return self.quick_scale if quick else self.paper_scale

    def scale_text(self):
        p, q = self.paper_scale, self.quick_scale
        return (f"The grid: SAC and PPO, {', '.join(baselines.SETTINGS)} settings, "
                f"{p.trials} seeds, "
                f"{p.fixed['episodes']} training episodes (--quick: {q.trials} seed, "
                f"{q.fixed['episodes']} episodes).")

    def check_options(self, trajectories, models):
        if trajectories is not None:
            raise checks.SettingError("trajectories", "no N for baselines (their budget is "
                                      "--episodes)", list(trajectories))
        if models is not None:
            raise checks.SettingError("models", "no model for baselines (the learner's runs "
                                      "come from fig2)", list(models))

    def build(self, domain=None, quick=False, trials=None, updates=None, trajectories=None,
              models=None, agents=None, settings=None, episodes=None):
        """As ``Kind.build``; `agents` picks of ``hetpg.baselines.AGENTS`` (default both),
        `settings` of ``hetpg.baselines.SETTINGS`` (default all), `episodes` the budget
        (default the scale's; a run extends to a larger one)."""
        if updates is not None:
            raise checks.SettingError("updates", "no U for baselines (use --episodes)", updates)
        self.check_options(trajectories, models)
        names = self.domains if domain is None else (checks.choice("domain", domain,
                                                                   self.domains),)
        if trials is not None:
            checks.positive_int("trials", trials)
            if trials > MAX_TRIALS:
                raise checks.SettingError("trials", f"at most {MAX_TRIALS}", trials)
        agents = _picked("agents", agents, baselines.AGENTS)
        settings = _picked("settings", settings, baselines.SETTINGS)
        scale = self.scale(quick)
        fixed = dict(scale.fixed)
        if episodes is not None:
            fixed["episodes"] = episodes
        return [self._experiment(d, quick, trials or scale.trials, agents, settings, fixed)
                for d in names]

    def _experiment(self, domain, quick, trials, agents, settings, fixed):
        baselines.Settings(domain=domain, **fixed)  # the budget's checks, before any run
        name = self.experiment_name(domain, quick)
        points = [sweeps.Point(name, run_name(domain, a, s, t), BaselineTask,
                               dict(fixed, domain=domain, agent=a, setting=s, seed=t))
                  for a in agents for s in settings for t in range(trials)]
        return Experiment(self, domain, name, points, None, quick)

    def covering(self, experiment):
        """`experiment` with every point of its whole grid (every agent and setting) after
        its own."""
        (whole,) = self.build(experiment.domain, quick=experiment.quick)
        own = {p.key for p in experiment.points}
        return dataclasses.replace(experiment, points=experiment.points + [
            p for p in whole.points if p.key not in own])

    def left_out(self, experiment, results="results"):
        """As ``Kind.left_out``, less the runs the tables read to where they got: a run short
        of the grid's budget (2000 of 20000 episodes) is in the tables at every budget it has
        reached, not left out. A damaged folder, or one without an evaluation past 0, is."""
        read = {p.key for p in self._finished_any(experiment, results)}
        return [(key, why) for key, why in super().left_out(experiment, results)
                if key not in read]

    # -- what the tables read -------------------------------------------------------------

    def curves(self, experiment, results):
        """{method: [per-trial dict of arrays: episodes, true_return, goal distance,
        seconds]} of the finished runs: the baselines' (to their budget or beyond) and fig2's
        N = 10 het and gp runs (``source``)."""
        column = training.goal_distance_column(experiment.domain)
        curves = {}
        for point in self._finished_any(experiment, results):
            m = baselines.read_metrics(sweeps.results_folder(results, point))
            method = f"{point.settings['agent']}-{point.settings['setting']}"
            curves.setdefault(method, []).append(dict(
                run=point.key, episodes=m["episodes"], true_return=m["true_return"],
                distance=m[column], seconds=m["train_seconds"]))
        (learner,) = self.source.build(experiment.domain, quick=experiment.quick,
                                       trajectories=(LEARNER_N,))
        for point in finished(learner.points, results):
            m = runs.read_metrics(sweeps.results_folder(results, point))
            seconds = np.nancumsum(sum(np.nan_to_num(m.get(c, 0.0)) for c in (
                "collect_time", "fit_time", "gradient_time")))
            curves.setdefault(point.settings["model"], []).append(dict(
                run=point.key, episodes=m["update"] * LEARNER_N, true_return=m["true_return"],
                distance=m[column], seconds=seconds))
        return curves

    def _finished_any(self, experiment, results):
        """The baseline points whose results folder holds at least their first evaluation
        row past 0 (a budget smaller than the grid's is read to where it got)."""
        out = []
        for p in experiment.points:
            folder = sweeps.results_folder(results, p)
            try:
                if (folder.is_dir() and baselines.read_config(folder).same_run(
                        BaselineTask.settings(p.settings))
                        and len(baselines.read_metrics(folder)["update"]) > 1):
                    out.append(p)
            except baselines.BaselineError:
                continue
        return out

    def tables(self, experiment, results):
        curves = self.curves(experiment, results)
        if not any(m in curves for m in METHODS):
            return {}
        reference = reference_return(experiment.domain)
        learner = learner_episodes(curves)
        rows, trials = [], []
        for method in ("het", "gp", *METHODS):
            for budget in budgets(experiment):
                per_trial = [t for t in curves.get(method, []) if t["episodes"][-1] >= budget]
                if not per_trial:
                    continue
                judged = [_judge(t, budget, reference) for t in per_trial]
                episodes = _episodes_to_majority(per_trial, budget)
                final_mean, final_se = mean_and_se([j["return"] for j in judged])
                rows.append(dict(
                    domain=experiment.domain, method=method, budget_episodes=budget,
                    trials=len(judged), final_return_mean=final_mean, final_return_se=final_se,
                    success_median_share=np.mean([j["a"] for j in judged]),
                    success_within_share=np.mean([j["b"] for j in judged]),
                    success_return_share=(math.nan if reference is None else
                                          np.mean([j["c"] for j in judged])),
                    last_median_distance_median=float(np.median([j["median"] for j in judged])),
                    episodes_to_majority=episodes, episodes_to_majority_ratio=episodes / learner,
                    wall_seconds_mean=mean_and_se([j["seconds"] for j in judged])[0],
                    reference_return=math.nan if reference is None else reference))
                trials += [dict(run=t["run"], method=method, budget_episodes=budget,
                                final_return=j["return"], last_median_distance=j["median"],
                                success_median=int(j["a"]), success_within=int(j["b"]),
                                success_return=math.nan if j["c"] is None else int(j["c"]),
                                wall_seconds=j["seconds"])
                           for t, j in zip(per_trial, judged)]
        return {"": rows, "-trials": trials}

    def figure(self, experiment, results, tables):
        curves = self.curves(experiment, results)
        return plot.baselines_figure(
            {m: [(t["episodes"], t["true_return"], t["distance"], t["seconds"]) for t in c]
             for m, c in curves.items()},
            radius=training.GOAL_RADIUS, window=training.SUCCESS_WINDOW,
            reference=reference_return(experiment.domain),
            title=f"{experiment.name}: model-free agents against the model-based learner "
                  f"(N = {LEARNER_N})")

    def markdown_rows(self, experiment, rows, results):
        return markdown_table(
            ["method", "training episodes", "trials", "true return, mean ± se",
             "(a) median of the last 20 within 10 m", "(b) 18 of the last 20",
             "(c) return within 5 %", "median of the last 20 [m], median",
             "episodes until (a) holds in most trials", "x het's", "training s, mean"],
            [[r["method"], r["budget_episodes"], r["trials"],
              mean_se(r["final_return_mean"], r["final_return_se"], "{:.0f}"),
              count_of(r["success_median_share"], r["trials"]),
              count_of(r["success_within_share"], r["trials"]),
              count_of(r["success_return_share"], r["trials"]),
              number(r["last_median_distance_median"], "{:.1f}"),
              number(r["episodes_to_majority"], "{:.0f}"),
              number(r["episodes_to_majority_ratio"], "{:.1f}"),
              number(r["wall_seconds_mean"], "{:.0f}")] for r in rows])


def learner_episodes(curves):
    """The heteroscedastic learner's episodes until rule (a) holds in most of its trials, at
    its own budget (``BUDGETS[0]``): what the ratio column divides by. NaN if it never holds,
    or without learner runs that reach that budget (a quick sweep's)."""
    het = [t for t in curves.get("het", []) if t["episodes"][-1] >= BUDGETS[0]]
    return _episodes_to_majority(het, BUDGETS[0]) if het else math.nan


def budgets(experiment):
    """The budgets the tables judge at: the grid's (`BUDGETS`, the learner's 2000 training
    episodes and 10x) and each point's own where that is another (a sweep run with
    ``--episodes 500`` is judged at 500 too). A sweep with ``--episodes 2000`` writes the same
    tables as ``--aggregate-only`` on the same runs: the budgets do not follow the option."""
    own = {BaselineTask.settings(p.settings).episodes for p in experiment.points}
    return tuple(sorted(set(BUDGETS) | own))


def _index_at(trial, budget):
    """The evaluation row at `budget` training episodes."""
    return int(np.flatnonzero(np.asarray(trial["episodes"]) == budget)[0])


def _judge(trial, budget, reference):
    """The success rules of Fig. 2 over the last 20 evaluations up to `budget` episodes."""
    k = _index_at(trial, budget)
    distance = trial["distance"]
    within = training.within_share(distance, k)
    by_return = training.success_return(float(trial["true_return"][k]), reference)
    return dict(a=training.success_median(distance, k),
                b=within >= training.WITHIN_THRESHOLD, c=by_return,
                median=float(np.median(training.last_evaluations(distance, k))),
                **{"return": float(trial["true_return"][k])},
                seconds=float(trial["seconds"][k]))


def _episodes_to_majority(trials, budget):
    """The first evaluation's training episodes (up to `budget`) at which rule (a) holds, over
    the 20 evaluations before it, in more than half of `trials`; NaN if none."""
    last = min(_index_at(t, budget) for t in trials)
    for k in range(training.SUCCESS_WINDOW, last + 1):
        passing = sum(training.success_median(t["distance"], k) for t in trials)
        if passing > len(trials) / 2:
            return float(trials[0]["episodes"][k])
    return math.nan

