"""``jaxmtt plot DIR``: the options of :func:`jaxmtt.plots.directory.write_figures`.

Imports neither matplotlib nor JAX (``jaxmtt --help`` stays fast): the figures are drawn inside
the handler.
"""

from __future__ import annotations

import argparse

from jaxmtt.cli.common import HelpFormatter, examples, out_path
from jaxmtt.plots.directory import (
    DEFAULT_POLICY_ORDER,
    DPI_RANGE,
    FORMAT_CHOICES,
    GIF_DPI,
    parse_formats,
    write_figures,
)


def plot_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt plot``: validate, draw, write and list the files."""
    write_figures(
        args.dir,
        out=args.out,
        policy=args.policy,
        trial=args.trial,
        formats=parse_formats(args.formats),
        dpi=args.dpi,
        gif=not args.no_gif,
    )
    return 0


def add_plot_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt plot DIR``."""
    p = subparsers.add_parser(
        "plot",
        help="draw the paper's figures and a trial GIF from a results directory",
        description="Draw the figures of a results directory written by `jaxmtt run --out DIR`: "
        "the scenario (paper fig. 1), one trial's UAV paths, FoVs and tracks (fig. 2), the fleet "
        "OSPA over time of every policy with 95% confidence bands (fig. 3), OSPA beside GOSPA "
        "and its missed / false parts (metrics), the chosen policy's OSPA per UAV "
        "(ospa_uavs_<policy>), the fraction of the targets held and found over time (held), "
        "with a search map its calibration (calibration) and the chosen trial's map at four "
        "instants (search_map_<policy>_<trial>), and an animated GIF of the trial (one frame per "
        "epoch). For the "
        "parking-lot and forest scenarios (the same routes) the OSPA figures shade the paper's "
        "target hand-off window, t = 15-35 s. The paths written are printed.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt plot runs/paper                      # every figure, DIR/figures",
            "jaxmtt plot runs/paper --policy base --trial 3 --formats png --no-gif",
            "jaxmtt plot runs/paper --out figs --formats svg --dpi 300",
        ),
    )
    p.add_argument("dir", metavar="DIR", help="results directory (from `jaxmtt run --out DIR`)")
    p.add_argument(
        "--out",
        type=out_path(),
        metavar="FIGDIR",
        default=None,
        help="folder for the figures (default: DIR/figures; created if missing)",
    )
    p.add_argument(
        "--policy",
        default=None,
        help="policy whose trial is drawn in the trial figure and the GIF (default: the first "
        f"present of {', '.join(DEFAULT_POLICY_ORDER)})",
    )
    p.add_argument(
        "--trial",
        type=int,
        default=None,
        metavar="K",
        help="index of that trial (default: 0, or the lowest finished trial)",
    )
    p.add_argument(
        "--formats",
        default="png,pdf",
        help=f"comma-separated figure formats out of {', '.join(FORMAT_CHOICES)} "
        "(default: png,pdf)",
    )
    p.add_argument(
        "--no-gif",
        action="store_true",
        help="do not write the animated GIF of the trial (the slowest part: about 16 s for 40 "
        "epochs on a 2-core CPU)",
    )
    p.add_argument(
        "--dpi",
        type=int,
        default=150,
        help=f"resolution of PNG figures, in [{DPI_RANGE[0]}, {DPI_RANGE[1]}] (default: 150; "
        f"the GIF uses {GIF_DPI})",
    )
    p.set_defaults(handler=plot_command)
