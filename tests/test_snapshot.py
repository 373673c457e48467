"""`realm-sim snapshot`: a pose to a PNG of any size the renderer takes, odd sides included."""

import numpy as np
import pytest

from realm_sim.cli import main


def test_snapshot_writes_an_odd_sized_png(tmp_path):
    import cv2

    out = tmp_path / "face.png"
    assert main(["snapshot", "--set", "head_yaw=0.3", "--size", "97x73", "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (73, 97, 3) and np.ptp(image) > 0


@pytest.mark.parametrize("size, message", [("640", "--size 640: expected WxH"),
                                           ("8x8", "--size 8x8: must be within 16x16")])
def test_bad_size_is_one_line_naming_it(tmp_path, capsys, size, message):
    out = tmp_path / "face.png"
    assert main(["snapshot", "--size", size, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()
