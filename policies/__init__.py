"""Listener-motion policies: REALM and the baselines, found by name through one registry.

A policy module in this package registers its class with `@register_policy("name")`; modules
are imported on first look-up, so adding a file is all a new baseline needs.
"""

from __future__ import annotations

import importlib
import os
import pkgutil

import torch

from policies.base import Policy
from realm_sim.errors import InputError

_REGISTRY: dict[str, type[Policy]] = {}


def register_policy(name: str):
    """Class decorator: make `cls` available as `name` to `make_policy` and `load_policy`."""
    def wrap(cls):
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return wrap


def _discover() -> None:
    for module in pkgutil.iter_modules(__path__):
        if module.name != "base" and not module.name.startswith("_"):
            importlib.import_module(f"{__name__}.{module.name}")


def policy_names() -> list[str]:
    _discover()
    return sorted(_REGISTRY)


def make_policy(name: str) -> Policy:
    """A fresh (untrained) policy of the registered `name`."""
    _discover()
    if name not in _REGISTRY:
        raise InputError(f"unknown policy '{name}' (known: {', '.join(sorted(_REGISTRY))})")
    return _REGISTRY[name]()


def load_policy(path: str | os.PathLike) -> Policy:
    """Load a saved policy file, dispatching on its "policy" entry."""
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(f"{path}: checkpoint not found") from None
    except Exception as err:  # truncated zip, pickle refused by weights_only, not a torch file
        raise InputError(f"{path}: not a readable checkpoint ({type(err).__name__}: {str(err)[:120]})") from None
    name = data.get("policy") if isinstance(data, dict) else None
    _discover()
    if name not in _REGISTRY:
        raise InputError(f"{path}: checkpoint names no known policy (got {name!r})")
    return _REGISTRY[name].load(path)
