"""Print the REALM generator's size: parameters per module and the compute of one forward (JSON).

Usage:
    realm-sim model-info --preset vico
    realm-sim model-info --preset robot --config run/config.json
    realm-sim model-info --checkpoint assets/realm_robot.pt
"""

from __future__ import annotations

import json
from pathlib import Path

from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument("--preset", choices=("vico", "l2l", "robot"), default="vico",
                        help="data dimensions (default vico: 768-d audio, 64 expression + 6 pose)")
    parser.add_argument("--config", help="JSON with REALM model fields (or a run's config.json) to override")
    parser.add_argument("--checkpoint", help="report the model stored in this checkpoint instead")


def run(args) -> int:
    from policies.realm.model import RealmConfig, check_fits_in_memory
    from policies.realm.size import model_size

    if args.checkpoint:
        from policies.realm.checkpoint import read_checkpoint
        data = read_checkpoint(args.checkpoint)
        try:
            cfg, preset = RealmConfig.from_dict(data.get("config")), data["preset"]
        except (ValueError, TypeError) as err:
            raise InputError(f"{args.checkpoint}: REALM config: {err}") from None
    else:
        overrides = {}
        if args.config:
            try:
                overrides = json.loads(Path(args.config).read_text())
            except (OSError, ValueError) as err:
                raise InputError(f"{args.config}: not a readable JSON file ({err})") from None
            if not isinstance(overrides, dict) or not isinstance(overrides.get("model", overrides), dict):
                raise InputError(f"{args.config}: expected an object of REALM model fields (or a run's config.json)")
            overrides = dict(overrides.get("model", overrides))
            preset_dims = RealmConfig.for_preset(args.preset).to_dict()
            for key in ("audio_dim", "expression_dim", "pose_dim"):  # a run's config.json repeats its data's
                if key in overrides and overrides.pop(key) != preset_dims[key]:
                    raise InputError(f"{args.config}: {key} comes from --preset {args.preset} "
                                     f"({preset_dims[key]}); pick the preset instead of setting it")
        try:
            base = RealmConfig.for_preset(args.preset).to_dict()
            cfg, preset = RealmConfig.from_dict({**base, **overrides}), args.preset
        except (ValueError, TypeError) as err:
            raise InputError(f"{args.config}: {err}") from None
    try:
        check_fits_in_memory(cfg, bytes_per_parameter=4)
    except ValueError as err:
        raise InputError(f"{args.checkpoint or args.config}: {err}") from None
    report = {"preset": preset, **model_size(cfg)}
    print(json.dumps(report, indent=2))
    return 0
