"""realm_sim.atomic.json_safe and write_json: the one JSON cleaner of reports and tuning results."""

import json
import math

import numpy as np

from realm_sim.atomic import json_safe, write_json


def test_json_safe_gives_plain_json_types():
    data = {1: np.float32(0.5), "nan": float("nan"), "inf": np.float64(np.inf), "flag": np.bool_(True),
            "count": np.int64(7), "array": np.arange(3), "pair": (1.5, None), "nested": [{"x": np.nan}], "name": "a"}
    clean = json_safe(data)
    assert clean == {"1": 0.5, "nan": None, "inf": None, "flag": True, "count": 7, "array": [0, 1, 2],
                     "pair": [1.5, None], "nested": [{"x": None}], "name": "a"}
    assert type(clean["count"]) is int and type(clean["flag"]) is bool and type(clean["1"]) is float
    assert json_safe(True) is True and json_safe(math.pi) == math.pi


def test_write_json_is_atomic_and_strict(tmp_path):
    path = tmp_path / "sub" / "report.json"
    write_json({"value": np.float64("nan"), "rows": [np.int32(2)]}, path)
    assert path.read_text() == json.dumps({"value": None, "rows": [2]}, indent=2) + "\n"
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]
