"""The `cylsweep` command. It parses arguments and calls the library; nothing else lives here."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from cylsweep.config import ConfigError
from cylsweep.params import ParameterError


class UsageError(Exception):
    """A problem with the command line or its inputs, reported on one line with exit code 2."""


def _cmd_info(args: argparse.Namespace) -> int:
    from cylsweep.config import load_info_config
    from cylsweep.info import describe

    cfg = load_info_config(args.config)
    signal = cfg.input.to_signal() if cfg.input is not None else None
    summary = describe(cfg.theta.to_theta(), signal)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"θ* = (D*, A*, P*) = ({summary['D_star']:.6g}, {summary['A_star']:.6g}, "
        f"{summary['P_star']:.6g})"
    )
    print(f"T_s = {summary['T_s']:.6g} s    U_s = {summary['U_s']:.6g} m")
    print(
        f"velocity scale {summary['velocity_scale']:.6g} m/s, force scale "
        f"{summary['force_scale']:.6g} N, flow scale {summary['flow_scale']:.6g} m^3/s"
    )
    if signal is not None:
        fields = ", ".join(
            f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = [...]"
            for k, v in summary["input_star"].items()
        )
        print(f"input ({summary['input_kind']}, non-dimensional): {fields}")
        print(f"test period T_u* = {summary['duration_star']:.6g}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cylsweep",
        description="Compare the conventional and the proposed hydraulic-cylinder models.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="show θ*, the scales and the non-dimensional input")
    info.add_argument("config", help="YAML file with a theta: block (and optionally input:)")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ParameterError, UsageError) as exc:
        print(f"cylsweep {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cylsweep {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
