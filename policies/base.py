"""The policy interface every listener-motion generator (REALM and the baselines) implements."""

from __future__ import annotations

import os

import numpy as np

from realm_sim.motion import FaceMotion


class Policy:
    """Speaker features (T x F) + optional listener history -> T frames of listener face motion.

    A policy is made with no arguments (`cls()`), trained with `fit`, and saved to one file that
    `torch.load(path, weights_only=True)` reads as a dict whose "policy" entry is the registered
    name, so `policies.load_policy` can dispatch on it. `generate` is what `realm-sim generate`
    calls once per clip: `history` is the listener's motion before the clip (in batch mode its
    first ground-truth frame; None means the neutral face), `seed` makes stochastic policies
    repeatable. The returned motion has exactly T frames at `fps`; `gate` (T) is optional.
    """

    name: str = ""
    fps: float  # frame rate of the motion it makes (set by `fit` or `load`)
    preset: str  # "robot" or "vico": the motion's channels (set by `fit` or `load`)

    def fit(self, dataset) -> None:
        """Learn from `dataset.clips("train")` (a `realm_sim.data.datasets.ListenerDataset`)."""
        raise NotImplementedError

    def generate(self, speaker_features: np.ndarray, fps: float, history: FaceMotion | None = None,
                 seed: int = 0) -> FaceMotion:
        raise NotImplementedError

    def save(self, path: str | os.PathLike) -> None:
        raise NotImplementedError

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Policy":
        raise NotImplementedError
