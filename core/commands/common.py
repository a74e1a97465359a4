"""What the commands of ``python -m core`` share: argument and output checks, JSON output that
never holds NaN, progress lines, the camera intrinsics flags."""

import argparse
import json
import math
import sys

from .. import checks


def progress_printer(enabled: bool):
    def progress(fraction: float, message: str) -> None:
        if enabled:
            print(f"[{fraction:5.1%}] {message}", file=sys.stderr)

    return progress


def with_intrinsics(config, args: argparse.Namespace):
    """The solver config with a known focal length / scale from the command line, if given."""
    from dataclasses import replace

    from ..solve.config import FOCAL_PX_RANGE, SCALE_RANGE

    check_args(args, focal_px=FOCAL_PX_RANGE, scale=SCALE_RANGE)
    return replace(
        config,
        focal_px=args.focal_px if args.focal_px is not None else config.focal_px,
        scale=args.scale if args.scale is not None else config.scale,
    )


def check_args(args: argparse.Namespace, **ranges: tuple) -> None:
    """InputError naming the flag of the first argument outside its (low, high) range: floats
    must be finite (argparse takes "nan" and "1e999"), ints must be whole; None is not given."""
    for name, (lo, hi) in ranges.items():
        value = getattr(args, name)
        flag = "--" + name.replace("_", "-")
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, int):
                checks.bounded_int(v, flag, lo, hi)
            elif v is not None:
                checks.finite_number(v, flag, lo, hi)


def check_outputs(paths: list, what: str) -> None:
    """The outputs a command will write, checked before its work (``checks.output_file``)."""
    for p in paths:
        if p is not None:
            checks.output_file(p, what)


def check_result(positions, what: str) -> None:
    """InputError unless a solver's positions are finite metres within ``checks.MAX_METRES``:
    a result from degenerate input is refused, not written."""
    checks.finite_array(positions, what, checks.MAX_METRES, "m")


def json_safe(value: object) -> object:
    """``value`` with every NaN or infinity replaced by None: JSON has no such numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def json_text(value: object, indent: int | None = 1) -> str:
    return json.dumps(json_safe(value), indent=indent, allow_nan=False, default=str)


def print_json(value: object, indent: int | None = 1) -> None:
    print(json_text(value, indent))
