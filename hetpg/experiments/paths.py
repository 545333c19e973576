"""The paths experiment (Fig. 4): one training run's policies as they improve, their true paths
over the noise field, and a table of each path's return and distances to the goal."""

import numpy as np

from hetpg import checks, domains, plot, runs, sweeps
from hetpg.experiments.base import Experiment, Kind
from hetpg.experiments.tables import markdown_table, number


class PathsFigure(Kind):
    """The paths of one het run of the training kind `source`'s grid (trial 0, N =
    `trajectories`, or the grid's largest N when it has none), which lives in (and is run for)
    that kind's experiment."""

    def __init__(self, name, domains, help, source, trajectories):
        super().__init__(name, domains, help)
        self.source = source
        self.trajectories = trajectories

    def check_options(self, trajectories, models):
        if models is not None and models != ("het",):
            raise checks.SettingError("models", f"het for {self.name} (it shows a het run)",
                                      list(models))
        if trajectories is not None and len(trajectories) != 1:
            raise checks.SettingError("trajectories", f"one N for {self.name} (it shows one "
                                      "run)", list(trajectories))

    def scale_text(self):
        return (f"One het run of the {self.source.name} grid (trial 0, N = {self.trajectories}, "
                "or the grid's largest N when it has none; --trajectories N picks it), run here "
                f"when {self.source.name} has not run it.")

    def experiment(self, domain, quick, trials, updates, trajectories, models):
        scale = self.source.scale(quick)
        n = trajectories[0] if trajectories else (
            self.trajectories if self.trajectories in scale.trajectories
            else scale.trajectories[-1])
        u = updates or scale.updates
        (point,) = self.source.points(self.source.experiment_name(domain, quick), domain,
                                      ["het"], [n], 1, scale, u)
        return Experiment(self, domain, self.experiment_name(domain, quick), [point], u, quick)

    def tables(self, experiment, results):
        """{"": a row per policy shown: its true return, its path's final and closest distance
        to the goal} ({} while the run has not finished)."""
        (point,) = experiment.points
        folder = sweeps.results_folder(results, point)
        if not point.task.finished(point, folder):
            return {}
        goal = domains.get(experiment.domain).goal[:2]
        metrics = runs.read_metrics(folder)
        rows = []
        for label, (true, _) in plot.simulate_paths(experiment.domain,
                                                    plot.run_policies(folder)).items():
            update = 0 if label == "initial" else int(label.split()[1])
            distance = np.linalg.norm(true - goal, axis=1)
            rows.append(dict(run=point.key, policy=label, update=update,
                             true_return=float(metrics["true_return"][update]),
                             path_final_distance=float(distance[-1]),
                             path_closest_distance=float(distance.min())))
        return {"": rows}

    def figure(self, experiment, results, tables):
        (point,) = experiment.points
        return plot.trajectories_figure(
            experiment.domain, plot.run_policies(sweeps.results_folder(results, point)),
            title=f"{experiment.name}: {point.key}\ntrue paths as the policy improves")

    def markdown_rows(self, experiment, rows, results):
        return markdown_table(
            ["policy", "update", "true return", "final distance [m]", "closest approach [m]"],
            [[r["policy"], r["update"], number(r["true_return"], "{:.0f}"),
              number(r["path_final_distance"], "{:.1f}"),
              number(r["path_closest_distance"], "{:.1f}")] for r in rows])
