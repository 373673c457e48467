"""Small helpers shared by the commands and applications: sizes, output checks, torch threads."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from realm_sim.errors import InputError


def parse_size(text: str, even: bool = True) -> tuple[int, int]:
    """'WxH' -> (W, H) in pixels, each at least 16 (the renderer's smallest frame); with `even` (a video:
    H.264 yuv420p) both even, which a still image does not need."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text}: expected WxH (e.g. 640x480)") from None
    if w < 16 or h < 16:
        raise InputError(f"--size {w}x{h}: must be within 16x16 .. the renderer's off-screen buffer")
    if even and (w % 2 or h % 2):
        raise InputError(f"--size {w}x{h}: width and height must be even (H.264 video)")
    return w, h


def check_writable(path: Path, overwrite: bool, what: str = "output") -> None:
    """Fail now, before any long work, if `path` cannot be written (exists without --overwrite, or
    its parent folder cannot be created or written)."""
    if path.exists() and not overwrite and (not path.is_dir() or any(path.iterdir())):
        raise InputError(f"{path}: {what} exists (pass --overwrite to replace it)")
    parent = path.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write the {what} here ({parent} is not a writable folder)")


@contextmanager
def torch_threads(n: int):
    """Run torch with `n` intra-op threads inside the block. Batch-1 window-by-window generation is many
    small operations: on a busy 2-core machine one thread was 40x faster than two (docs/BENCHMARKS.md)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
