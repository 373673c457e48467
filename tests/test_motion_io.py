"""Face-motion I/O: Live Link Face CSV (columns by name, timecodes, head unit, bad input) and read_face_motion."""

import numpy as np
import pytest

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.motion import (
    FaceMotion,
    read_face_motion,
    read_live_link_csv,
    save_motion_npz,
)

LLF_NAMES = [n[0].upper() + n[1:] for n in constants.ARKIT_BLENDSHAPES]
HEAD = ["HeadYaw", "HeadPitch", "HeadRoll"]
EYES = ["LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]


def timecode(frame: int, rate: int = 60, start_s: int = 14 * 3600 + 3 * 60 + 52, sub: float = 0.207) -> str:
    s, f = divmod(frame, rate)
    s += start_s
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}:{f:02d}.{int(round(sub * 1000)):03d}"


def write_llf(path, frames=90, rate=60, columns=None, codes=None, values=None):
    """A Live Link Face take: header Timecode, BlendShapeCount, 52 shapes, head, eyes."""
    columns = columns or ["Timecode", "BlendShapeCount", *LLF_NAMES, *HEAD, *EYES]
    rng = np.random.default_rng(1)
    data = rng.uniform(0, 1, (frames, len(columns))) if values is None else values
    codes = codes or [timecode(k, rate) for k in range(frames)]
    lines = [",".join(columns)]
    for k in range(frames):
        cells = []
        for j, name in enumerate(columns):
            cells.append(codes[k] if name == "Timecode" else "61" if name == "BlendShapeCount" else f"{data[k, j]:.6f}")
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return data, columns


def test_reads_a_60_fps_take(tmp_path):
    path = tmp_path / "take.csv"
    data, columns = write_llf(path)
    motion = read_live_link_csv(path)
    assert motion.fps == 60.0 and motion.frames == 90 and motion.is_robot_preset
    assert np.allclose(motion.blendshapes[:, 0], data[:, columns.index("EyeBlinkLeft")], atol=1e-6)
    assert np.allclose(motion.head[:, 0], data[:, columns.index("HeadPitch")], atol=1e-6)  # pitch, yaw, roll
    assert np.allclose(motion.head[:, 1], data[:, columns.index("HeadYaw")], atol=1e-6)


def test_columns_out_of_order_are_matched_by_name(tmp_path):
    path = tmp_path / "shuffled.csv"
    columns = ["Timecode", "BlendShapeCount", *HEAD[::-1], *EYES, *LLF_NAMES[::-1]]
    data, _ = write_llf(path, columns=columns)
    motion = read_live_link_csv(path)
    for name in ("JawOpen", "NoseSneerRight", "EyeBlinkLeft"):
        i = constants.ARKIT_BLENDSHAPES.index(name[0].lower() + name[1:])
        assert np.allclose(motion.blendshapes[:, i], data[:, columns.index(name)], atol=1e-6)
    assert np.allclose(motion.head[:, 2], data[:, columns.index("HeadRoll")], atol=1e-6)


def test_30_fps_take_and_degree_option(tmp_path):
    path = tmp_path / "take30.csv"
    data, columns = write_llf(path, frames=70, rate=30)
    rad = read_live_link_csv(path)
    deg = read_face_motion(path, llf_head_unit="deg")
    assert rad.fps == 30.0
    assert np.allclose(deg.head, np.deg2rad(rad.head))


def test_short_take_uses_the_timecode_rate_option(tmp_path):
    path = tmp_path / "short.csv"
    write_llf(path, frames=20, rate=30, codes=[timecode(k, 30, sub=0.0) for k in range(20)])
    assert read_live_link_csv(path, timecode_fps=30).fps == 30.0
    assert read_live_link_csv(path).fps == 60.0  # never crosses a second: the app's default rate


def test_missing_column_is_named(tmp_path):
    path = tmp_path / "missing.csv"
    write_llf(path, columns=["Timecode", "BlendShapeCount", *[n for n in LLF_NAMES if n != "JawOpen"], *HEAD])
    with pytest.raises(InputError, match="missing column 'JawOpen'"):
        read_live_link_csv(path)


def test_missing_head_column_is_named(tmp_path):
    path = tmp_path / "nohead.csv"
    write_llf(path, columns=["Timecode", "BlendShapeCount", *LLF_NAMES, "HeadYaw", "HeadRoll"])
    with pytest.raises(InputError, match="missing column 'HeadPitch'"):
        read_live_link_csv(path)


def test_bad_timecode_names_frame(tmp_path):
    path = tmp_path / "badtc.csv"
    codes = [timecode(k) for k in range(30)]
    codes[7] = "14:03:xx:07.000"
    write_llf(path, frames=30, codes=codes)
    with pytest.raises(InputError, match=r"frame 7, column 'Timecode': bad timecode"):
        read_live_link_csv(path)


def test_inconsistent_rate_names_frame(tmp_path):
    path = tmp_path / "gap.csv"
    codes = [timecode(k) for k in range(80) if k != 40]  # a dropped frame
    write_llf(path, frames=79, codes=codes)
    with pytest.raises(InputError, match=r"frame 40, column 'Timecode'.*inconsistent frame rate"):
        read_live_link_csv(path)


@pytest.mark.parametrize("bad", ["nan", "inf", "abc"])
def test_non_finite_value_names_frame_and_column(tmp_path, bad):
    path = tmp_path / "nan.csv"
    write_llf(path, frames=10)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[4].split(",")
    row[header.index("MouthSmileLeft")] = bad
    lines[4] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"frame 3, column 'MouthSmileLeft'"):
        read_live_link_csv(path)


def test_empty_and_header_only_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(InputError, match="empty file"):
        read_live_link_csv(empty)
    header = tmp_path / "header.csv"
    header.write_text(",".join(["Timecode", "BlendShapeCount", *LLF_NAMES, *HEAD]) + "\n")
    with pytest.raises(InputError, match="no frames"):
        read_live_link_csv(header)


def test_read_face_motion_dispatches_on_suffix(tmp_path):
    motion = FaceMotion(np.full((5, 52), 0.25), np.zeros((5, 3)), 30.0)
    save_motion_npz(tmp_path / "m.npz", motion)
    assert np.allclose(read_face_motion(tmp_path / "m.npz").blendshapes, 0.25)
    (tmp_path / "m.bvh").write_text("x")
    with pytest.raises(InputError, match="unknown face-motion format"):
        read_face_motion(tmp_path / "m.bvh")
    with pytest.raises(InputError, match="head unit"):
        read_face_motion(tmp_path / "x.csv", llf_head_unit="grad")
