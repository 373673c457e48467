"""Model size: parameters per module and the compute of one forward (multiply-accumulates, FLOPs).

Compute is counted with forward hooks on the modules that do the arithmetic (Linear, Conv1d,
LSTM, and each attention's two matrix products), with analytic formulas from their configuration
and the shapes they see. So the LSTM, which torch's flop counter skips, is included, and nothing
depends on which kernel runs (our Transformer layers are plain modules over
`scaled_dot_product_attention`, so no fused fast path can hide them). FLOPs = 2 x MACs (a multiply
and an add each); element-wise work (activations, norms, softmax) is not counted, as usual.
"""

from __future__ import annotations

from collections import defaultdict

import torch
from torch import nn

from policies.realm.model import Attention, Discriminator, RealmConfig, RealmGenerator


def parameter_count(module: nn.Module | None) -> int:
    return 0 if module is None else sum(p.numel() for p in module.parameters())


def _layer_macs(module: nn.Module, inputs: tuple) -> int:
    """MACs of one call (batch included): Linear, Conv1d, LSTM, or an attention's two matrix products."""
    x = inputs[0]
    if isinstance(module, nn.Linear):
        return x.numel() // x.shape[-1] * module.in_features * module.out_features
    if isinstance(module, nn.Conv1d):
        k, d, p, s = module.kernel_size[0], module.dilation[0], module.padding[0], module.stride[0]
        out_len = (x.shape[-1] + 2 * p - d * (k - 1) - 1) // s + 1
        return x.shape[0] * out_len * module.out_channels * module.in_channels // module.groups * k
    if isinstance(module, nn.LSTM):  # 4 gates, each W_ih x + W_hh h, per step
        steps = x.numel() // x.shape[-1]
        h, size, macs = module.hidden_size, module.input_size, 0
        for _ in range(module.num_layers):
            macs += steps * 4 * h * (size + h)
            size = h
        return macs
    if isinstance(module, Attention):  # Q K^T and softmax(.) V; the projections are Linear layers
        b, l_q, e = x.shape
        l_k = l_q if module.self_attention else inputs[1].shape[1]
        return b * 2 * l_q * l_k * e
    raise TypeError(type(module))


_COUNTED = (nn.Linear, nn.Conv1d, nn.LSTM, Attention)


def forward_macs(model: nn.Module, run) -> dict[str, int]:
    """MACs per named module of one call `run()` (hooks, so every path the call takes is counted)."""
    totals: dict[str, int] = defaultdict(int)
    handles = []
    for name, module in model.named_modules():
        if isinstance(module, _COUNTED):
            def hook(mod, inputs, output, name=name):
                totals[name] += _layer_macs(mod, inputs)
            handles.append(module.register_forward_hook(hook))
    try:
        with torch.no_grad():
            run()
    finally:
        for h in handles:
            h.remove()
    return dict(totals)


def _group(name: str) -> str:
    parts = name.split(".")
    return ".".join(parts[:2]) if parts[0] in ("coarse", "refiner") else parts[0]


def model_size(cfg: RealmConfig) -> dict:
    """Per-module parameters and compute of one forward at batch 1, one window of W frames."""
    torch.manual_seed(0)
    model = RealmGenerator(cfg).eval()
    disc = Discriminator(cfg)
    audio = torch.randn(1, cfg.context_frames, cfg.audio_dim)  # one window and its context
    history = torch.randn(1, cfg.window, cfg.motion_dim)
    macs = forward_macs(model, lambda: model(audio, history))
    rows = defaultdict(lambda: {"parameters": 0, "macs": 0})
    for name, p in model.named_parameters():
        rows[_group(name)]["parameters"] += p.numel()
    for name, value in macs.items():
        rows[_group(name)]["macs"] += value
    table = [{"module": k, "parameters": v["parameters"], "macs": v["macs"], "flops": 2 * v["macs"]}
             for k, v in rows.items() if v["parameters"] or v["macs"]]
    total_macs = sum(macs.values())
    return {
        "config": cfg.to_dict(),
        "window_frames": cfg.window,
        "modules": table,
        "generator_parameters": parameter_count(model),
        "discriminator_parameters": parameter_count(disc),
        "forward_macs": total_macs,
        "forward_flops": 2 * total_macs,
        "forward_gmacs": round(total_macs / 1e9, 4),
        "forward_gflops": round(2 * total_macs / 1e9, 4),
        "flops_note": "one forward, batch 1, one window of W frames; FLOPs = 2 x MACs; "
                      "element-wise ops not counted; the LSTM and every attention product included",
    }
