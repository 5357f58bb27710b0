"""The ``avis`` command line.

``avis check``  cross-check the equations of motion and print the derived (3.11);
``avis urdf``   write the URDF from a parameter set.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .model import DEFAULT_URDF, AvisModel
from .parameters import NOMINAL_PATH, ParameterError, load_parameters
from .urdf import UrdfError, urdf_from_parameters

__all__ = ["main"]


def _parse_value(text: str) -> object:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _changes(pairs: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ParameterError(f"--param '{pair}': expected key=value, e.g. stage.mass=0.2")
        out[key.strip()] = _parse_value(value.strip())
    return out


def _model(args: argparse.Namespace) -> AvisModel:
    params = load_parameters(args.params, _changes(args.param))
    urdf = args.urdf
    if urdf is None and args.params == NOMINAL_PATH and not args.param:
        urdf = DEFAULT_URDF
    return AvisModel(params, urdf)


def _cmd_check(args: argparse.Namespace) -> int:
    from .check import cross_check, feedforward_equations, format_table

    model = _model(args)
    print(f"avis model: URDF {model.urdf_source}, parameters {model.params.source}")
    freqs = model.natural_frequencies()
    print("Natural frequencies of the 8 dynamic coordinates at rest [Hz]: "
          + ", ".join(f"{f:.2f}" for f in freqs))
    print()
    rows = cross_check(model, n=args.n, seed=args.seed, tilt=args.tilt)
    print(format_table(rows, args.n, args.tilt))
    print()
    print(feedforward_equations(model.params))
    failed = [r for r in rows if not r.ok]
    print()
    print(f"{len(rows) - len(failed)} of {len(rows)} cross-checks within tolerance.")
    return 1 if failed else 0


def _cmd_urdf(args: argparse.Namespace) -> int:
    params = load_parameters(args.params, _changes(args.param))
    text = urdf_from_parameters(params)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``avis`` command."""
    parser = argparse.ArgumentParser(prog="avis", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--params", type=Path, default=NOMINAL_PATH, help="parameter file (TOML)")
        p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                       help="change one parameter, e.g. stage.mass=0.2 (repeatable)")

    p = sub.add_parser("check", help="cross-check the equations of motion, print the derived (3.11)")
    common(p)
    p.add_argument("--urdf", type=Path, default=None, help="URDF file (default: the shipped one for the "
                   "nominal parameters, else written from the parameters)")
    p.add_argument("--n", type=int, default=25, help="number of random states (default 25)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tilt", type=float, default=0.5, help="largest random rotation [rad] (default 0.5)")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("urdf", help="write the URDF from a parameter set")
    common(p)
    p.add_argument("--out", default="-", help="output file (default: standard output)")
    p.set_defaults(func=_cmd_urdf)

    args = parser.parse_args(argv)
    np.set_printoptions(precision=4, linewidth=120)
    try:
        return int(args.func(args))
    except (ParameterError, UrdfError) as exc:
        print(f"avis: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
