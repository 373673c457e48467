"""Render tests: frames are not blank, eyelids and head pose change the right pixels, snapshot and video."""

from __future__ import annotations

import subprocess
import wave

import cv2
import imageio_ffmpeg
import numpy as np
import pytest

from realm_sim import cli
from realm_sim.errors import InputError
from realm_sim.spec import load_spec
from realm_sim.twin import Twin
from realm_sim.twin.render import FaceRenderer, VideoWriter

SPEC = load_spec()
W, H = 320, 240


@pytest.fixture(scope="module")
def twin():
    return Twin(SPEC)


@pytest.fixture(scope="module")
def renderer(twin):
    with FaceRenderer(twin, "front", W, H) as r:
        yield r


def pose(twin, **values):
    u = SPEC.vector("q0")
    for name, value in values.items():
        u[SPEC.index(name)] = value
    twin.settle(u, 0.5)


def eye_boxes(renderer):
    """Bounding box (row0, row1, col0, col1), with a margin, of each eye's visible pixels."""
    seg = renderer.segmentation()
    boxes = {}
    for label, side in enumerate(("left", "right"), start=1):
        ids = np.where(seg[..., 1] >= 0, seg[..., 0], -1)
        rows, cols = np.nonzero(renderer._eye_label[ids] == label)
        boxes[side] = (rows.min() - 3, rows.max() + 4, cols.min() - 3, cols.max() + 4)
    return boxes


def test_frames_are_not_blank(twin, renderer):
    for camera in ("front", "three_quarter", "side"):
        pose(twin)
        with FaceRenderer(twin, camera, W, H) as r:
            image = r.render()
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        assert image.std() > 10
        background = image[0, 0].astype(int)
        assert (np.abs(image.astype(int) - background).sum(-1) > 30).mean() > 0.1, camera


def test_closing_one_upper_lid_changes_only_that_eye(twin, renderer):
    pose(twin)
    boxes = eye_boxes(renderer)
    open_image, open_counts = renderer.render().astype(int), renderer.visible_eye_pixels()
    pose(twin, eyelid_upper_left=-1.0)
    closed_image, closed_counts = renderer.render().astype(int), renderer.visible_eye_pixels()
    diff = np.abs(closed_image - open_image).sum(-1)
    r0, r1, c0, c1 = boxes["left"]
    assert (diff[r0:r1, c0:c1] > 30).mean() > 0.2
    r0, r1, c0, c1 = boxes["right"]
    assert diff[r0:r1, c0:c1].max() == 0
    assert open_counts["left"] > 100 and closed_counts["left"] == 0
    assert closed_counts["right"] == open_counts["right"]
    # The robot's left eye is on the image's right in the front view.
    assert boxes["left"][2] > boxes["right"][3]


def test_head_yaw_moves_the_face(twin, renderer):
    def eye_centre_col():
        seg = renderer.segmentation()
        ids = np.where(seg[..., 1] >= 0, seg[..., 0], -1)
        return np.nonzero(renderer._eye_label[ids] > 0)[1].mean()

    pose(twin)
    neutral = eye_centre_col()
    pose(twin, head_yaw=0.4)
    left = eye_centre_col()
    pose(twin, head_yaw=-0.4)
    right = eye_centre_col()
    # Yaw to the robot's left turns the face toward the image's right (front camera faces the robot).
    assert left > neutral + 10 and right < neutral - 10


def test_renderer_rejects_unknown_camera_and_bad_size(twin):
    with pytest.raises(InputError, match="camera 'top'"):
        FaceRenderer(twin, "top")
    with pytest.raises(InputError, match="frame size"):
        FaceRenderer(twin, "front", 8, 8)


def test_snapshot_writes_png(tmp_path):
    out = tmp_path / "face.png"
    assert cli.main(["snapshot", "--set", "eyelid_upper_left=-1", "--set", "head_yaw=0.3",
                     "--size", "160x120", "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (120, 160, 3) and image.std() > 10
    assert cli.main(["snapshot", "--size", "160x120", "--out", str(out)]) == 2  # exists, not asked
    assert list(tmp_path.iterdir()) == [out]


@pytest.mark.parametrize("args, message", [
    (["--set", "eyebrow_left=0.5"], "unknown channel 'eyebrow_left'"),
    (["--set", "head_yaw=0.9"], "head_yaw: 0.9 is outside"),
    (["--set", "head_yaw"], "expected CHANNEL=VALUE"),
    (["--set", "head_yaw=0.1", "--set", "head_yaw=0.2"], "channel head_yaw is already set to 0.1"),
    (["--size", "big"], "expected WxH"),
])
def test_snapshot_rejects_bad_input(tmp_path, capsys, args, message):
    out = tmp_path / "face.png"
    assert cli.main(["snapshot", *args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _write_wav(path, seconds=0.5, rate=16000):
    t = np.arange(int(seconds * rate)) / rate
    samples = (0.3 * np.sin(2 * np.pi * 220 * t) * 32767).astype(np.int16)
    with wave.open(str(path), "wb") as f:
        f.setnchannels(1)
        f.setsampwidth(2)
        f.setframerate(rate)
        f.writeframes(samples.tobytes())


def _streams(path):
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                           capture_output=True, text=True)
    return probe.stderr


def test_video_is_h264_with_optional_audio(twin, renderer, tmp_path):
    pose(twin)
    wav = tmp_path / "speech.wav"
    _write_wav(wav)
    for audio in (None, wav):
        out = tmp_path / f"clip_{audio is not None}.mp4"
        with VideoWriter(out, 30, W, H, audio=audio) as video:
            for _ in range(15):
                twin.step(20)
                video.write(renderer.render())
        info = _streams(out)
        assert "h264" in info and "yuv420p" in info
        assert ("Audio: aac" in info) == (audio is not None)
        frames = sum(1 for _ in imageio_ffmpeg.read_frames(str(out))) - 1  # first item is metadata
        assert frames == 15


def test_video_failure_leaves_no_file(renderer, tmp_path):
    out = tmp_path / "clip.mp4"
    with pytest.raises(InputError, match="frame 1"):
        with VideoWriter(out, 30, W, H) as video:
            video.write(renderer.render())
            video.write(np.zeros((10, 10, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
