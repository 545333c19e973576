"""Learns a policy for a suite task with the heteroscedastic or the standard GP model (Alg. 2).

    hetpg-train --domain usv --model het --trajectories 10 --updates 200 --seed 0 \\
        --out runs/usv-het-n10-s0
    hetpg-train --out runs/usv-het-n10-s0 --resume      # continue a killed run

Unset settings take the domain's defaults (hetpg.domains); every value used is written to
<out>/config.json. The run directory layout is described in hetpg/runs.py.
"""

import argparse
import dataclasses
import pathlib
import sys

from tqdm import tqdm

from hetpg import checks, cli
from hetpg.files import LinkError
from hetpg.pg import Config, setting_default
from hetpg.runs import Run, RunDirectoryError


def option(name):
    """The command-line option of Config field `name`."""
    return "--" + name.replace("_", "-")


def parser():
    p = argparse.ArgumentParser(prog="hetpg-train", description=__doc__.splitlines()[0],
                                epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=pathlib.Path, required=True, help="run directory")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out (or only repair its files when it is done); "
                        "--updates may extend it")
    # One option per Config field, its type, choices and help from the field itself. Every
    # option defaults to None so that we know which ones were given (for --resume).
    for field in dataclasses.fields(Config):
        check = field.metadata["check"]
        choices = getattr(check, "choices", None)
        if check is checks.flag:  # --accumulate / --no-accumulate
            kwargs = dict(action=argparse.BooleanOptionalAction)
        else:
            kwargs = dict(choices=choices) if choices else dict(type=cli.TYPES[check])
        p.add_argument(option(field.name), default=None, **kwargs,
                       help=f"{field.metadata['help']} (default: {setting_default(field.name)})")
    return p


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config)
             if getattr(args, f.name) is not None}
    try:
        if args.resume:
            run = Run.resume(args.out, given)
        else:
            run = Run.create(args.out, Config(**given))
    except checks.SettingError as error:
        p.error(f"argument {option(error.name)}: expected {error.expected}, got {error.value!r}")
    except (RunDirectoryError, ValueError) as error:
        p.error(str(error))
    except OSError as error:
        p.exit(1, f"{p.prog}: error: --out {args.out}: {error.strerror or error} "
                  f"({error.filename or args.out})\n")
    with run:
        try:
            return _train(run)
        except OSError as error:  # a full disk, a directory made read-only mid-run
            p.exit(1, f"{p.prog}: error: {error.filename or run.path}: {error.strerror or error}; "
                      "every completed update is kept: fix the cause and pass --resume\n")
        except LinkError as error:  # a folder of the run replaced by a link mid-run
            p.exit(1, f"{p.prog}: error: {error}; every completed update is kept\n")


def _train(run):
    cfg = run.trainer.config
    bar = tqdm(total=cfg.updates, initial=run.trainer.update, unit="update",
               desc=f"{cfg.domain}/{cfg.model} N={cfg.trajectories}")
    bar.set_postfix(true_return=f"{run.rows[-1]['true_return']:.0f}")
    while not run.done:
        row = run.step()
        bar.update(1)
        bar.set_postfix(true_return=f"{row['true_return']:.0f}", fit=f"{row['fit_time']:.2f}s",
                        em=row["em_iterations"])
    bar.close()
    first, last = run.rows[0]["true_return"], run.rows[-1]["true_return"]
    updates = run.trainer.update
    print(f"{run.path}: true return {first:.1f} (initial) -> {last:.1f} after {updates} "
          f"update{'' if updates == 1 else 's'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
