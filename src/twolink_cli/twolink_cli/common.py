"""Shared pieces of the twolink verbs: one-line errors, angle units, JSON output."""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any
from typing import NoReturn

import numpy as np

EXIT_USAGE = 2


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line and exits with status 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        sys.exit(EXIT_USAGE)


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite: {text!r}')
    return value


def add_angle_unit(parser: argparse.ArgumentParser) -> None:
    """--rad: joint angles and rates are in radians instead of degrees."""
    parser.add_argument('--rad', action='store_true',
                        help='angles in rad (rad/s, rad/s^2) instead of degrees')
    parser.add_argument('--json', action='store_true', help='machine-readable output')


def to_rad(values: list[float], rad: bool) -> list[float]:
    """Command-line angles to radians."""
    return list(values) if rad else [math.radians(v) for v in values]


def from_rad(values, rad: bool) -> list[float]:
    """Radians to the command line's angle unit."""
    return [float(v) if rad else math.degrees(float(v)) for v in values]


def jsonable(value: Any) -> Any:
    """Numpy arrays and scalars to plain JSON types."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def emit(payload: dict, as_json: bool, text: str) -> None:
    """Print JSON or the human text."""
    print(json.dumps(jsonable(payload), indent=2) if as_json else text)
