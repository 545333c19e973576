"""What every experiment kind shares: its scale, the experiments it builds (one per domain),
the grid of points they sweep, and the skeleton of its files (tables, figure, Markdown)."""

import dataclasses
import pathlib

from hetpg import checks, plot, sweeps
from hetpg.experiments.tables import left_out, read_table, write_table
from hetpg.pg import MODELS

MAX_TRIALS = 10_000
MAX_POINTS = 1_000_000  # an experiment's grid (the paper's largest: 400 points)


@dataclasses.dataclass(frozen=True)
class Scale:
    """How big an experiment is: N values, trials, U (training experiments) and fixed
    settings; first_trial: the seed of its first trial (trial t has seed t)."""

    trajectories: tuple
    trials: int
    updates: int = None
    fixed: dict = dataclasses.field(default_factory=dict)
    first_trial: int = 0

    def words(self):
        """The scale in words: "N = 5, 10, 20; 10 trials; U = 200" ("10 trials (seeds
        10-19)" when the first trial is not 0)."""
        ns = self.trajectories
        n = f"{ns[0]}..{ns[-1]}" if len(ns) > 3 else ", ".join(map(str, ns))
        seeds = (f" (seeds {self.first_trial}-{self.first_trial + self.trials - 1})"
                 if self.first_trial else "")
        return (f"N = {n}; {self.trials} trials{seeds}"
                + (f"; U = {self.updates}" if self.updates else ""))


@dataclasses.dataclass
class Experiment:
    """One kind on one domain.

    kind: the :class:`Kind` that built it and writes its files; name: results/<name>.csv and
    .png; points: its sweep (Fig. 4: the one fig2 point it shows, which lives in that fig2
    experiment); updates: U of its training runs; quick: built at the kind's quick scale.
    """

    kind: object
    domain: str
    name: str
    points: list
    updates: int = None
    quick: bool = False


def run_name(domain, model, trajectories, trial):
    """The run's name of a grid point: ``usv-het-n10-t3``."""
    return f"{domain}-{model}-n{trajectories}-t{trial}"


def grid(experiment, task, domains, models, trajectories, trials, first_trial=0, **fixed):
    """Points of `task` for domain x model x N x trial (`trials` of them from `first_trial`;
    trial t: seed t), each with the `fixed` settings."""
    return [sweeps.Point(experiment, run_name(d, m, n, t), task,
                         dict(fixed, domain=d, model=m, trajectories=n, seed=t))
            for d in domains for m in models for n in trajectories
            for t in range(first_trial, first_trial + trials)]


def points_of(experiments):
    """The points of `experiments`, each once (fig4 shares its point with fig2)."""
    unique = {}
    for experiment in experiments:
        for point in experiment.points:
            unique.setdefault(point.key, point)
    return list(unique.values())


class Kind:
    """An experiment kind of the paper: a figure's sweep on each of its domains, its tables,
    its figure and their Markdown.

    name: the subcommand of hetpg-reproduce and the experiments' prefix; domains: the domains
    it runs on; help: its line in the command's help; paper_experiment (its attribute
    ``paper``): one of the paper's experiments, which ``hetpg-reproduce all`` runs. A kind
    provides ``experiment(domain, quick, trials, updates, trajectories, models)`` (one
    Experiment), ``tables(experiment, results)`` ({file suffix: rows}, the main table's suffix
    "" first; {} while nothing has finished), ``figure(experiment, results, tables)``,
    ``markdown_rows(experiment, rows, results)`` (rows: the main CSV's) and ``scale_text()``
    (its grid in words).
    """

    trains = True  # its runs are training runs: U applies
    options = ()  # further keyword arguments of its build, each a hetpg-reproduce option
    models = MODELS  # the models its grid runs (of hetpg.pg.MODELS; a kind may run fewer)

    def __init__(self, name, domains, help, paper_experiment=True):
        self.name = name
        self.domains = tuple(domains)
        self.help = help
        self.paper = paper_experiment

    def experiment_name(self, domain, quick=False):
        return f"{self.name}-{domain}" + ("-quick" if quick else "")

    def build(self, domain=None, quick=False, trials=None, updates=None, trajectories=None,
              models=None):
        """The experiments of this kind (one per domain; `domain` picks one), at the paper's
        scale or `quick`, with trials, U, the N values or the models (of the kind's ``models``)
        overridden when given."""
        names = self.domains
        if domain is not None:
            checks.choice("domain", domain, names)
            names = (domain,)
        if trials is not None:
            checks.positive_int("trials", trials)
            if trials > MAX_TRIALS:
                raise checks.SettingError("trials", f"at most {MAX_TRIALS}", trials)
        if updates is not None:
            checks.positive_int("updates", updates)
        if trajectories is not None:
            trajectories = tuple(checks.positive_int("trajectories", n) for n in trajectories)
            if not trajectories:
                raise checks.SettingError("trajectories", "at least one N", trajectories)
        if models is not None:
            models = tuple(checks.choice("models", m, self.models) for m in models)
            if not models:
                raise checks.SettingError("models", "at least one model", models)
        self.check_options(trajectories, models)
        models = [m for m in self.models if m in models] if models else list(self.models)
        self.check_size(quick, trials, trajectories, models)
        return [self.experiment(d, quick, trials, updates, trajectories, models) for d in names]

    def check_size(self, quick, trials, trajectories, models):
        """SettingError for a grid of more than MAX_POINTS points (checked before it is
        built)."""

    def check_options(self, trajectories, models):
        """SettingError for options this kind cannot honour (trajectories, models: checked
        tuples or None)."""

    def covering(self, experiment):
        """`experiment` with every point the tables should cover (itself by default)."""
        return experiment

    def left_out(self, experiment, results="results"):
        """[(run, why)] of the results folders of `experiment`'s points that its tables leave
        out because they do not hold the run finished."""
        return left_out(experiment.points, pathlib.Path(results))

    def summarise(self, experiment, results="results"):
        """Writes results/<experiment>.csv (and each further table: <experiment>-<table>.csv)
        and .png from the finished results; the paths written ([] when nothing is finished
        yet)."""
        results = pathlib.Path(results)
        tables = self.tables(experiment, results)
        if not tables:
            return []
        written = [write_table(results / f"{experiment.name}{suffix}.csv", rows)
                   for suffix, rows in tables.items()]
        return written + plot.save_figure(self.figure(experiment, results, tables),
                                          results / f"{experiment.name}.png")

    def markdown(self, experiment, results="results"):
        """`experiment`'s tables as Markdown (for docs/results.md), read from the CSVs
        ``summarise`` wrote. "" when there is no table yet."""
        results = pathlib.Path(results)
        path = results / f"{experiment.name}.csv"
        if not path.is_file():
            return ""
        return self.markdown_rows(experiment, read_table(path), results)


class GridKind(Kind):
    """A kind whose experiment is a grid of model x N x trial points of one task, at the paper's
    scale (`paper`, a :class:`Scale`) or a quick one (`quick`)."""

    task = None  # the sweep task class of its points

    def __init__(self, name, domains, help, paper, quick, paper_experiment=True):
        super().__init__(name, domains, help, paper_experiment)
        self.paper_scale = paper
        self.quick_scale = quick

    def scale(self, quick=False):
        return self.quick_scale if quick else self.paper_scale

    def check_size(self, quick, trials, trajectories, models):
        scale = self.scale(quick)
        size = len(models) * len(trajectories or scale.trajectories) * (trials or scale.trials)
        if size > MAX_POINTS:
            raise checks.SettingError(
                "trials", f"a grid of at most {MAX_POINTS} points per domain (models x N x "
                f"trials is {size})", trials or scale.trials)

    def left_out(self, experiment, results="results"):
        """As ``Kind.left_out``, and every other folder in results/<experiment>/: a run of
        another grid (more trials, other N) the tables do not cover."""
        results = pathlib.Path(results)
        out = super().left_out(experiment, results)
        folder = results / experiment.name
        names = {p.name for p in experiment.points if p.experiment == experiment.name}
        if folder.is_dir():
            out += [(f"{experiment.name}/{f.name}", "not a run of the grid tabulated")
                    for f in sorted(folder.iterdir())
                    if f.is_dir() and not f.name.startswith(".") and f.name not in names]
        return out

    def scale_text(self):
        """The grid sizes in words, for --help."""
        return (f"The paper's grid: {self.paper_scale.words()} "
                f"(--quick: {self.quick_scale.words()}).")

    def points(self, experiment, domain, models, trajectories, trials, scale, updates=None):
        """The grid of `experiment` (a name) with `scale`'s fixed settings and, when given,
        U = `updates`."""
        fixed = {} if updates is None else dict(updates=updates)
        return grid(experiment, self.task, [domain], models, trajectories, trials,
                    scale.first_trial, **fixed, **scale.fixed)

    def experiment(self, domain, quick, trials, updates, trajectories, models):
        scale = self.scale(quick)
        name = self.experiment_name(domain, quick)
        u = (updates or scale.updates) if self.trains else None
        points = self.points(name, domain, models, trajectories or scale.trajectories,
                             trials or scale.trials, scale, u)
        return Experiment(self, domain, name, points, u, quick)

    def covering(self, experiment):
        """`experiment` with the points of its kind's whole grid (at its scale and U) added
        after its own: the tables of a sweep run on part of a grid (fewer trials, some N, one
        model) then cover every finished run of the experiment, not that part alone."""
        (whole,) = self.build(experiment.domain, quick=experiment.quick,
                              updates=experiment.updates)
        own = {p.key for p in experiment.points}
        return dataclasses.replace(experiment, points=experiment.points + [
            p for p in whole.points if p.key not in own])
