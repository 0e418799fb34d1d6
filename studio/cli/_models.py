"""Shared CLI options for choosing a camera-pair model (library names or a saved JSON)."""

from __future__ import annotations

from studio.cli import CliError


def add_model_options(p) -> None:
    g = p.add_argument_group("camera-pair model")
    g.add_argument("--model", metavar="PAIR.json", help="a saved camera-pair model (JSON)")
    g.add_argument("--camera", help="measured camera of the library (default: Nikon 5100 (NPL))")
    g.add_argument("--filter", dest="filter_name", help="built-in filter name or a CSV path")
    g.add_argument("--illuminant", help="light source (default: LED-B3)")


def model_from_args(args):
    """The SixPrimaryModel chosen by ``--model`` or ``--camera/--filter/--illuminant``."""
    from studio.core.primaries import SixPrimaryModel

    try:
        if args.model:
            if args.camera or args.filter_name or args.illuminant:
                raise CliError("give either --model or --camera/--filter/--illuminant, not both")
            return SixPrimaryModel.load(args.model)
        return SixPrimaryModel.from_library(args.camera, args.filter_name, args.illuminant)
    except (KeyError, ValueError, FileNotFoundError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
