"""Names and paths shared by every stage: ARKit blendshapes, robot channels, model files."""

from importlib.resources import files
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT_DIR = PACKAGE_DIR.parent  # the repository root in a checkout (site-packages when installed)


def _data_dir(name: str) -> Path:
    """models/ or assets/: the wheel's copy (realm_sim/_data/NAME, pyproject.toml maps it there) when
    installed, else the checkout's top-level folder (an editable install, or the source tree on sys.path)."""
    installed = files("realm_sim") / "_data" / name
    return Path(str(installed)) if installed.is_dir() else ROOT_DIR / name


MODELS_DIR = _data_dir("models")
ASSETS_DIR = _data_dir("assets")

ROBOT_XML = MODELS_DIR / "ameca_head_skin.xml"  # the skinned face (the default)
SCENE_XML = MODELS_DIR / "scene.xml"
PRIMITIVE_ROBOT_XML = MODELS_DIR / "ameca_head.xml"  # the face built from primitives (speed comparisons)
PRIMITIVE_SCENE_XML = MODELS_DIR / "scene_primitive.xml"
FACE_SCENES = {"skin": SCENE_XML, "primitive": PRIMITIVE_SCENE_XML}  # --face choices
FACE_LANDMARKS = ASSETS_DIR / "ameca_face_landmarks.json"
CHANNEL_SPEC = MODELS_DIR / "ameca_channels.yaml"
RETARGET_RULES = MODELS_DIR / "ameca_retarget.yaml"

# The 52 ARKit blendshapes in ARKit / Live Link Face export order.
ARKIT_BLENDSHAPES = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawRight", "jawLeft", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthRight", "mouthLeft",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)
assert len(ARKIT_BLENDSHAPES) == 52

# Head rotation of the robot face-motion preset, radians, camera frame of the paper's appendix.
HEAD_AXES = ("pitch", "yaw", "roll")

# The 21 control channels of the paper's actuator table (tab:ctrl_range), in this order.
CHANNELS = (
    "jaw_pitch", "jaw_yaw",
    "brow_inner_left", "brow_inner_right", "brow_outer_left", "brow_outer_right",
    "eyelid_upper_left", "eyelid_upper_right", "eyelid_lower_left", "eyelid_lower_right",
    "gaze_pitch", "gaze_yaw",
    "head_pitch", "head_yaw", "head_roll",
    "lip_corner_raise_left", "lip_corner_raise_right",
    "lip_top_raise_left", "lip_top_raise_right", "lip_top_raise_mid",
    "nose_wrinkle",
)
assert len(CHANNELS) == 21

DEFAULT_FPS = 30.0
DEFAULT_SERVO_HZ = 300.0
DEFAULT_PHYSICS_HZ = 600.0
FACE_SIZE = (640, 480)  # the face's video frame, pixels (W, H): demo, play, render_video
