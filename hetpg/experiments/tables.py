"""What every kind's tables share: the statistics, the CSV cell format, which points have
finished and where they ran, and the Markdown cells of docs/results.md."""

import csv
import math

import numpy as np

from hetpg import sweeps
from hetpg.files import write_csv

# -- statistics and CSV ---------------------------------------------------------------------------


def mean_and_se(values):
    """(mean, standard error of the mean: sd with ddof 1 over sqrt(n)) of the finite values;
    NaN where undefined (no values; one value has no SE)."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    se = values.std(ddof=1) / math.sqrt(values.size) if values.size > 1 else math.nan
    return float(values.mean()), float(se)


def write_table(path, rows):
    """Writes `rows` (dicts, columns in first-seen order) as CSV atomically; NaN is blank."""
    return write_csv(path, rows, _cell)


def _cell(value):
    # every digit (the shortest repr that reads back exactly): with 8 significant digits the
    # usv's initial return -18037.4999999999 was written -18037.5 and then shown as -18038
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        text = repr(float(value))
        return text[:-2] if text.endswith(".0") else text
    return value


def read_table(path):
    """The rows of a CSV ``write_table`` wrote, as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# -- the sweep's results --------------------------------------------------------------------------


def finished(points, results):
    """The points of `points` whose results folder under `results` holds them finished."""
    return [p for p in points if p.task.finished(p, sweeps.results_folder(results, p))]


def left_out(points, results):
    """[(point key, why)] of the points of `points` whose results folder exists but does not
    hold them finished (a metrics.csv cut short, a model-error.json of another version), which
    the tables therefore leave out."""
    reasons = [(p.key, p.task.left_out(p, sweeps.results_folder(results, p))) for p in points]
    return [(key, why) for key, why in reasons if why is not None]


def provenance(results, points):
    """(wall seconds of the sessions that ran these points' experiment, the machines their runs
    ran on)."""
    experiments = {p.experiment for p in points}
    wall = sum(s.get("wall_seconds", 0.0) for e in sorted(experiments)
               for s in sweeps.read_sessions(results, e) if s.get("finished", 0) > 0)
    machines = sorted({sweeps.read_run_info(sweeps.results_folder(results, p)).get("machine")
                       for p in points} - {None})
    return wall, "; ".join(machines)


# -- Markdown -------------------------------------------------------------------------------------


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] * len(header)) + " |"]
    return "\n".join(lines + ["| " + " | ".join(map(str, row)) + " |" for row in rows])


def number(cell, fmt):
    """A CSV cell formatted with `fmt`; "-" when blank (NaN); never "-0"."""
    if cell in ("", None):
        return "-"
    text = fmt.format(float(cell))
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def mean_se(mean, se, fmt):
    """"mean ± se" of two CSV cells ("mean" alone when the SE is blank)."""
    return number(mean, fmt) + ("" if se in ("", None) else " ± " + number(se, fmt))


def count_of(share, n):
    """The count "k / n" of a share of n trials."""
    return "-" if share in ("", None) else f"{round(float(share) * int(n))} / {n}"
