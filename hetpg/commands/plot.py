"""Figures from run directories: learning curves (Fig. 2), trajectories (Fig. 4), model error (Fig. 3a).

    hetpg-plot curves runs/usv-*-s* --out fig2.png --pdf
    hetpg-plot trajectories runs/usv-het-n10-s0 --out fig4.png
    hetpg-plot model-error runs/usv-*-n*-s* --out fig3a.png

curves: one panel per (domain, model), one line per N, each panel on its own y scale: the mean
and a band over seeds (one standard error; --band std: one standard deviation, --band ci: the
95 % interval of the mean). trajectories: the initial and final
policies (and evenly spaced updates when the run keeps policies.npz), simulated in the true
environment from the fixed start. model-error: mean one-step MSE per state variable against N.
"""

import argparse
import pathlib
import sys

from hetpg import plot
from hetpg.cli import existing_path, non_negative_int
from hetpg.runs import RunDirectoryError


def png(text):
    """--out's type: a .png path (a PDF, with --pdf, goes beside it)."""
    if pathlib.Path(text).suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"expected a .png path, got {text}")
    return pathlib.Path(text)


def parser():
    p = argparse.ArgumentParser(prog="hetpg-plot", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[1:]))
    sub = p.add_subparsers(dest="figure", required=True)

    def common(name, help, many=True):
        s = sub.add_parser(name, help=help)
        s.add_argument("runs", nargs="+" if many else 1, type=existing_path, metavar="RUN",
                       help="run directory" + ("(s)" if many else ""))
        s.add_argument("--out", type=png, required=True, help="PNG file")
        s.add_argument("--pdf", action="store_true", help="also write a PDF beside the PNG")
        return s

    curves = common("curves", "true return against update (Fig. 2)")
    curves.add_argument("--band", choices=tuple(plot.BANDS), default="se",
                        help="band over seeds: one s.e. (se), one s.d. (std) or the 95%% CI of "
                        "the mean (ci)")
    trajectories = common("trajectories", "x-y paths over sigma(r) (Fig. 4)", many=False)
    trajectories.add_argument("--seed", type=non_negative_int, default=0,
                              help="environment seed")
    trajectories.add_argument("--snapshots", type=non_negative_int, default=4,
                              help="intermediate updates shown (needs policies.npz)")
    common("model-error", "one-step MSE against N (Fig. 3a)")
    return p


def make_figure(args):
    if args.figure == "curves":
        return plot.learning_curves_figure(plot.load_runs(args.runs), band=args.band)
    if args.figure == "model-error":
        return plot.model_error_figure(plot.load_runs(args.runs))
    (run,) = args.runs
    config = plot.load_run(run).config
    policies = plot.run_policies(run, snapshots=args.snapshots)
    return plot.trajectories_figure(config.domain, policies, seed=args.seed,
                                    title=f"{run.name}: true paths over the noise field")


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    try:
        fig = make_figure(args)
        written = plot.save_figure(fig, args.out, pdf=args.pdf)
    except (RunDirectoryError, ValueError, OSError) as error:
        p.error(str(error))
    print("wrote " + ", ".join(str(w) for w in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
