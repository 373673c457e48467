"""REALM (paper section 3): model, size, training, checkpoints and inference, one module per stage."""

from policies.realm.inference import RealmPolicy, RealmStream  # noqa: F401  (registers "realm")
