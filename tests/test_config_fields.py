"""The strict from_dict of RealmConfig, TrainConfig and Normalization: one error type, one message."""

import json

import pytest
import torch

from policies.realm.checkpoint import Normalization
from policies.realm.model import ConfigError, RealmConfig, checked_fields
from policies.realm.train import TrainConfig
from realm_sim import cli
from realm_sim.data import synth
from realm_sim.errors import InputError


@pytest.mark.parametrize("cls, what", [(RealmConfig, "REALM config"), (TrainConfig, "training config"),
                                       (Normalization, "normalization")])
def test_unknown_fields_are_one_error_naming_them_and_the_known_ones(cls, what):
    with pytest.raises(ConfigError) as info:
        cls.from_dict({"zeta": 1, "alpha": 2})
    message = str(info.value)
    assert message.startswith(f"{what}: unknown fields alpha, zeta (known: ")
    assert all(name in message for name in cls.__dataclass_fields__) and "\n" not in message
    assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)
    with pytest.raises(ConfigError, match=f"{what}: expected an object of fields, got list"):
        cls.from_dict([1, 2])


def test_known_fields_pass_unchanged():
    assert checked_fields(TrainConfig, {"seed": 3}, "training config") == {"seed": 3}
    assert TrainConfig.from_dict({"seed": 3}).seed == 3
    assert RealmConfig.from_dict({"alibi_slopes": [1, 0.5, 0.25, 0.125]}).alibi_slopes == (1.0, 0.5, 0.25, 0.125)
    norm = Normalization.from_dict({k: [1.0, 2.0] for k in Normalization.__dataclass_fields__})
    assert torch.equal(norm.motion_std, torch.tensor([1.0, 2.0]))


def test_cli_reports_an_unknown_field_in_one_line_with_exit_2(tmp_path, capsys):
    """train --config: exit 2 before any training; model-info --config: the message names the file."""
    synth.generate_dataset(synth.SynthConfig(clips=3, seed=0, duration_s=(4.0, 4.0)), tmp_path / "data")
    config = tmp_path / "train.json"
    config.write_text(json.dumps({"stage1_epochs": 1, "epochs": 3}))
    assert cli.main(["train", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run"),
                     "--config", str(config), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "training config: unknown fields epochs (known: " in err and "\n" not in err
    assert not (tmp_path / "run").exists()
    model = tmp_path / "model.json"
    model.write_text(json.dumps({"lstm_width": 8}))
    assert cli.main(["model-info", "--preset", "robot", "--config", str(model)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{model}: REALM config: unknown fields lstm_width (known: " in err and "\n" not in err
