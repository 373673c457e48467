"""argparse types and options shared by the commands: checked integers, so a bad value is a usage error, not a
traceback, and the one --face option."""

from __future__ import annotations

import argparse

from realm_sim.constants import FACE_SCENES

SEED_LIMIT = 2**32  # seeds are 0 .. 2^32 - 1 (torch, numpy and the batch mode's seed + clip index all take them)
DEFAULT_FACE = "skin"


def at_least(least: int):
    """An integer type that refuses values below `least`."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got '{text}'") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
        return value
    return parse


def between(least: int, most: int):
    """An integer type that refuses values outside [least, most]."""
    def parse(text: str) -> int:
        value = at_least(least)(text)
        if value > most:
            raise argparse.ArgumentTypeError(f"must be at most {most}, got {value}")
        return value
    return parse


def seed(text: str) -> int:
    """A random seed: an integer in [0, 2^32)."""
    value = at_least(0)(text)
    if value >= SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be below 2^32, got {value}")
    return value


def add_face_argument(parser: argparse.ArgumentParser) -> None:
    """Add --face: the face variant, a key of constants.FACE_SCENES (default skin), checked by
    realm_sim.twin.face_scene (an InputError, exit 2)."""
    names = [f"{name} (default)" if name == DEFAULT_FACE else name for name in FACE_SCENES]
    parser.add_argument("--face", default=DEFAULT_FACE, help="face variant: " + " or ".join(names))
