"""realm-sim: a MuJoCo digital twin of the Ameca face and neck, driven by REALM.

The main job's steps are exported here (docs/api.md): `load_policy`, `generate`, `generate_split`, `ground`,
`run_twin`, `render_video`, `evaluate`, with `FaceMotion`, `TwinRun`, `load_motion` and `save_motion`.
They are loaded from `realm_sim.api` on first use, so `import realm_sim` imports neither torch, mujoco nor
the policies (which themselves import `realm_sim`'s modules).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

__all__ = ["FaceMotion", "TwinRun", "evaluate", "generate", "generate_split", "ground", "load_motion",
           "load_policy", "render_video", "run_twin", "save_motion"]

if TYPE_CHECKING:
    from realm_sim.api import (
        FaceMotion,
        TwinRun,
        evaluate,
        generate,
        generate_split,
        ground,
        load_motion,
        load_policy,
        render_video,
        run_twin,
        save_motion,
    )


def __getattr__(name: str):
    if name not in __all__:
        raise AttributeError(f"module 'realm_sim' has no attribute {name!r}")
    value = getattr(importlib.import_module("realm_sim.api"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
