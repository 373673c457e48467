"""Crash-safe files: written under a temporary name, then renamed; `.npz` and JSON written in one place."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import yaml

from realm_sim.errors import InputError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a file name")
    make_parent(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    except OSError as err:
        raise InputError(f"{path}: cannot write a file in {path.parent} ({err.strerror})") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        try:
            os.replace(tmp, path)
        except OSError as err:
            raise InputError(f"{path}: cannot replace it ({err.strerror})") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def output_folder(path: str | os.PathLike, overwrite: bool = False, inputs=()):
    """Yield a temporary folder that becomes `path` when the block succeeds.

    An existing non-empty `path` is refused unless `overwrite` is set, so nothing the user
    has is replaced without being asked, and so is a `path` that is or holds one of the command's
    `inputs` (paths; None skipped) even with it; on failure the temporary folder is removed.
    """
    path = Path(path)
    refuse_overwriting_inputs(path, inputs)
    if path.exists() and (not path.is_dir() or any(path.iterdir())) and not overwrite:
        raise InputError(f"{path}: output exists and is not empty (pass --overwrite to replace it)")
    make_parent(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as err:
        raise InputError(f"{path}: cannot make a folder in {path.parent} ({err.strerror})") from None
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; give the usual folder mode
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
            try:
                os.replace(tmp, path)
            except OSError:
                os.replace(old / path.name, path)  # put the user's folder back
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def refuse_overwriting_inputs(out: str | os.PathLike, inputs) -> None:
    """InputError if the existing output `out` (a file or a folder) is, or holds, one of the `inputs` (paths;
    None skipped): --overwrite replaces an old output, never the data the command reads."""
    out = Path(out)
    if out.exists():
        for given in inputs:
            if given is None or not Path(given).exists():
                continue
            if out.is_file() and os.path.samefile(out, given):
                raise InputError(f"{out}: is one of this command's inputs; write the output elsewhere")
            if os.path.samefile(out, given) or out.resolve() in Path(given).resolve().parents:
                raise InputError(f"{out}: is or holds this command's input {given}; write the output elsewhere")


def make_parent(path: Path) -> None:
    """Create the folders above `path`; one that cannot be made is an InputError naming it."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        blocker = next((p for p in [path.parent, *path.parent.parents] if p.exists()), path.parent)
        if not blocker.is_dir():
            raise InputError(f"{path}: cannot create its folder, {blocker} is a file") from None
        raise InputError(f"{path}: cannot create its folder {path.parent} ({err.strerror})") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_npz(path: str | os.PathLike, arrays: dict) -> None:
    """Write arrays as a compressed `.npz`, atomically and reproducibly: the zip entries carry a fixed date,
    so the same arrays give the same bytes (np.savez stamps the current time)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w") as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


def load_npz(path: str | os.PathLike) -> dict:
    """Every array of an `.npz` file; a missing or unreadable file is an InputError naming it."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except Exception as err:  # zipfile, pickle and value errors of a corrupt file
        raise InputError(f"{path}: not a readable .npz file ({err})") from None


def json_safe(x):
    """`x` in JSON's types: mappings with string keys, lists for tuples and arrays, Python numbers, and None
    for NaN and infinities."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def write_json(obj, path: str | os.PathLike) -> None:
    """Write `obj`, cleaned by `json_safe`, as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading 6e3 and 1e-6 as numbers too (YAML 1.2; YAML 1.1 wants 6.0e+3)."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float",
                              re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
                              list("-+0123456789."))


def load_yaml(path: str | os.PathLike, what: str):
    """The parsed content of a YAML file; a missing or unreadable file is an InputError naming it and `what`
    it should be (e.g. "spec file")."""
    path = Path(path)
    try:
        return yaml.load(path.read_text(encoding="utf-8"), Loader=_Loader)
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: cannot read {what} (not UTF-8 text)") from None
    except (OSError, yaml.YAMLError) as err:
        raise InputError(f"{path}: cannot read {what} ({str(err).splitlines()[0]})") from None
