"""realm-sim: a MuJoCo digital twin of the Ameca face and neck, driven by REALM."""

__version__ = "0.1.0"
