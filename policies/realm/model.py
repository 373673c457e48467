"""The REALM network: speaker encoder, reactive gated fusion, reaction decoder, stochastic refinement.

Time axes (one window of W frames; the window being generated covers absolute frames t0 .. t0+W-1):
- audio row j (keys of the fusion cross-attention) is speaker feature frame t0 + j;
- history row i (queries) is the listener's frame t0 - W + i, the same phase one window earlier;
  the fused context row i, the gate g_i and the output row i all stand for output frame t0 + i.
So the causal mask j <= i lets the context of output frame t0+i see speaker frames t0 .. t0+i only,
and the shifted-ALiBi bias -m_h |(i - j) - tau| centres that attention on speaker frame t0 + i - tau.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import asdict, dataclass, fields, replace

import torch
from torch import nn
import torch.nn.functional as F

PRESET_DIMS = {  # preset -> (audio feature dim, expression dim, pose dim)
    "robot": (81, 52, 3),  # 80 log-mel + log energy; 52 ARKit blendshapes; head pitch/yaw/roll (rad)
    "vico": (768, 64, 6),  # wav2vec2; Deep3DFaceRecon expression; rotation + translation
    "l2l": (512, 50, 6),  # 4 mel steps x 128 bins per frame; DECA expression; head + jaw rotation
}


CONFIG_MOST = {"speaker_layers": 64, "decoder_layers": 64, "window": 1024}  # upper bounds of config fields


@dataclass(frozen=True)
class RealmConfig:
    """Widths, layer counts and ablation switches of one REALM generator."""

    audio_dim: int = 81
    expression_dim: int = 52
    pose_dim: int = 3
    width: int = 128  # shared latent dimension D
    heads: int = 4
    window: int = 16  # W frames per window
    delay_frames: int = 8  # tau, centre of the shifted-ALiBi prior
    alibi_slopes: tuple[float, ...] = (1 / 2, 1 / 4, 1 / 8, 1 / 16)  # m_h per head
    speaker_layers: int = 2
    speaker_ff: int = 128
    fusion_ff: int = 128
    decoder_layers: int = 3  # Transformer decoder layers; + 1 LSTM layer = 4 in all
    decoder_ff: int = 128
    lstm_hidden: int = 96  # runs frame by frame: its width weighs on a window's latency (docs/realm.md)
    refine_channels: int = 96
    refine_ff: int = 192
    se_reduction: int = 4
    discriminator_channels: int = 64
    dropout: float = 0.1
    # Ablation switches (paper section 4): each False removes exactly one idea.
    gated_fusion: bool = True  # False: Z = [E_H ; C], no gate module at all
    shifted_attention: bool = True  # False: causal mask only, no distance bias (not tau = 0)
    refinement: bool = True  # False: the coarse output is the output
    modulated_noise: bool = True  # False: gamma, beta are learned constants, not functions of audio

    def __post_init__(self):
        for f in fields(self):  # types and ranges first: a bad value must not reach a layer's constructor
            value = getattr(self, f.name)
            if f.type == "bool" and not isinstance(value, bool):
                raise ValueError(f"{f.name} must be true or false, got {value!r}")
            least = {"delay_frames": 0, "window": 2}.get(f.name, 1)
            if f.type == "int" and (isinstance(value, bool) or not isinstance(value, int) or value < least):
                raise ValueError(f"{f.name} must be an integer >= {least}, got {value!r}")
            if f.name in CONFIG_MOST and value > CONFIG_MOST[f.name]:  # layers and the W x W bias are built eagerly
                raise ValueError(f"{f.name} must be at most {CONFIG_MOST[f.name]}, got {value}")
        if not (isinstance(self.dropout, (int, float)) and not isinstance(self.dropout, bool)
                and 0 <= self.dropout < 1):
            raise ValueError(f"dropout must be a number in [0, 1), got {self.dropout!r}")
        if self.delay_frames >= self.window:  # no query-key pair of a window is that far apart
            raise ValueError(f"delay_frames {self.delay_frames} must be below the window ({self.window} frames)")
        if self.width % 2:  # the sinusoidal positional code pairs sine and cosine channels
            raise ValueError(f"width {self.width} must be even")
        for name in ("width", "refine_channels"):
            if getattr(self, name) % self.heads:
                raise ValueError(f"{name} {getattr(self, name)} is not a multiple of heads {self.heads}")
        if self.shifted_attention and len(self.alibi_slopes) != self.heads:
            raise ValueError(f"alibi_slopes has {len(self.alibi_slopes)} slopes for {self.heads} heads")
        if not all(isinstance(m, (int, float)) and math.isfinite(m) and m >= 0 for m in self.alibi_slopes):
            raise ValueError(f"alibi_slopes must be finite numbers >= 0, got {list(self.alibi_slopes)}")

    @property
    def motion_dim(self) -> int:
        return self.expression_dim + self.pose_dim

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alibi_slopes"] = list(self.alibi_slopes)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RealmConfig":
        if not isinstance(d, dict):
            raise ValueError(f"expected an object of REALM config fields, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown REALM config fields: {', '.join(unknown)}")
        d = dict(d)
        if "alibi_slopes" in d:
            slopes = d["alibi_slopes"]
            if not isinstance(slopes, (list, tuple)) or not all(
                    isinstance(m, (int, float)) and not isinstance(m, bool) for m in slopes):
                raise ValueError(f"alibi_slopes must be a list of numbers, got {slopes!r}")
            d["alibi_slopes"] = tuple(float(m) for m in slopes)
        return cls(**d)

    @classmethod
    def for_preset(cls, preset: str, **overrides) -> "RealmConfig":
        audio, exp, pose = PRESET_DIMS[preset]
        return replace(cls(audio_dim=audio, expression_dim=exp, pose_dim=pose), **overrides)


def sinusoidal_positions(length: int, width: int) -> torch.Tensor:
    """Fixed sine/cosine positional code, length x width."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, width, 2, dtype=torch.float32) * (-math.log(10000.0) / width))
    code = torch.zeros(length, width)
    code[:, 0::2] = torch.sin(pos * freq)
    code[:, 1::2] = torch.cos(pos * freq)
    return code


def fusion_attention_bias(cfg: RealmConfig) -> torch.Tensor:
    """Additive cross-attention bias, heads x W x W: -m_h |(i-j) - tau| where j <= i, -inf where j > i."""
    i = torch.arange(cfg.window)[:, None]
    j = torch.arange(cfg.window)[None, :]
    causal = torch.zeros(cfg.window, cfg.window).masked_fill(j > i, float("-inf"))
    if not cfg.shifted_attention:
        return causal.expand(cfg.heads, -1, -1).clone()
    slopes = torch.tensor(cfg.alibi_slopes, dtype=torch.float32)[:, None, None]
    distance = ((i - j) - cfg.delay_frames).abs().float()
    return -slopes * distance + causal


class Attention(nn.Module):
    """Multi-head attention with an additive bias (heads x L x S, or None), batch first."""

    def __init__(self, width: int, heads: int, dropout: float, self_attention: bool):
        super().__init__()
        self.heads, self.dropout, self.self_attention = heads, dropout, self_attention
        if self_attention:
            self.qkv = nn.Linear(width, 3 * width)
        else:
            self.q = nn.Linear(width, width)
            self.kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None, bias: torch.Tensor | None = None,
                causal: bool = False) -> torch.Tensor:
        b, l, e = x.shape
        split = lambda t: t.view(b, t.shape[1], self.heads, e // self.heads).transpose(1, 2)  # noqa: E731
        if self.self_attention:
            q, k, v = self.qkv(x).chunk(3, dim=-1)
        else:
            q = self.q(x)
            k, v = self.kv(memory).chunk(2, dim=-1)
        y = F.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=bias,
                                           dropout_p=self.dropout if self.training else 0.0,
                                           is_causal=causal and bias is None)
        return self.out(y.transpose(1, 2).reshape(b, l, e))


class FeedForward(nn.Sequential):
    def __init__(self, width: int, hidden: int, dropout: float):
        super().__init__(nn.Linear(width, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, width))


class EncoderLayer(nn.Module):
    """Transformer encoder layer (post-norm): self-attention, feed-forward."""

    def __init__(self, width: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.attention = Attention(width, heads, dropout, self_attention=True)
        self.ff = FeedForward(width, ff, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(width), nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x + self.drop(self.attention(x)))
        return self.norm2(x + self.drop(self.ff(x)))


class DecoderLayer(nn.Module):
    """Transformer decoder layer (post-norm): self-attention, cross-attention to memory, feed-forward."""

    def __init__(self, width: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.self_attention = Attention(width, heads, dropout, self_attention=True)
        self.cross_attention = Attention(width, heads, dropout, self_attention=False)
        self.ff = FeedForward(width, ff, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(width), nn.LayerNorm(width), nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, memory_bias: torch.Tensor | None = None,
                causal: bool = False) -> torch.Tensor:
        x = self.norm1(x + self.drop(self.self_attention(x, causal=causal)))
        x = self.norm2(x + self.drop(self.cross_attention(x, memory, bias=memory_bias)))
        return self.norm3(x + self.drop(self.ff(x)))


class SpeakerEncoder(nn.Module):
    """Conv1D (k = 3) + GELU, sinusoidal positions, 2-layer Transformer encoder, LayerNorm: E_A."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.conv = nn.Conv1d(cfg.audio_dim, cfg.width, kernel_size=3, padding=1)
        self.transformer = nn.Sequential(*(EncoderLayer(cfg.width, cfg.heads, cfg.speaker_ff, cfg.dropout)
                                           for _ in range(cfg.speaker_layers)))
        self.norm = nn.LayerNorm(cfg.width)
        self.register_buffer("positions", sinusoidal_positions(cfg.window, cfg.width), persistent=False)

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # B x W x F -> B x W x D
        x = F.gelu(self.conv(audio.transpose(1, 2))).transpose(1, 2)
        return self.norm(self.transformer(x + self.positions[: x.shape[1]]))


class ReactiveFusion(nn.Module):
    """One Transformer decoder layer (history queries, speaker memory, shifted ALiBi) and the gate."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.heads = cfg.heads
        self.layer = DecoderLayer(cfg.width, cfg.heads, cfg.fusion_ff, cfg.dropout)
        self.gate = nn.Sequential(nn.Linear(cfg.width, cfg.width), nn.GELU(), nn.Linear(cfg.width, 1),
                                  nn.Sigmoid()) if cfg.gated_fusion else None
        if self.gate is not None:
            nn.init.zeros_(self.gate[2].bias)
        self.register_buffer("bias", fusion_attention_bias(cfg), persistent=False)

    def context(self, history: torch.Tensor, speaker: torch.Tensor) -> torch.Tensor:
        """C_fused, B x W x D: row i attends to speaker rows j <= i only."""
        w = history.shape[1]
        return self.layer(history, speaker, memory_bias=self.bias[:, :w, : speaker.shape[1]])

    def forward(self, history: torch.Tensor, speaker: torch.Tensor):
        """Z (B x W x 2D, [(1-g) E_H ; g C] per frame) and the gate g (B x W, None when off)."""
        c = self.context(history, speaker)
        if self.gate is None:
            return torch.cat([history, c], dim=-1), None
        g = self.gate(c)
        return torch.cat([(1 - g) * history, g * c], dim=-1), g.squeeze(-1)


class ReactionDecoder(nn.Module):
    """W learned queries, 3 Transformer decoder layers over Z, 1 LSTM layer, expression and pose heads."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(cfg.window, cfg.width) * 0.02)
        self.memory = nn.Linear(2 * cfg.width, cfg.width)
        self.transformer = nn.ModuleList(DecoderLayer(cfg.width, cfg.heads, cfg.decoder_ff, cfg.dropout)
                                         for _ in range(cfg.decoder_layers))
        self.lstm = nn.LSTM(cfg.width, cfg.lstm_hidden, num_layers=1, batch_first=True)
        self.expression_head = nn.Linear(cfg.lstm_hidden, cfg.expression_dim)
        self.pose_head = nn.Linear(cfg.lstm_hidden, cfg.pose_dim)
        for head in (self.expression_head, self.pose_head):  # start by predicting "hold the last frame"
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def forward(self, z: torch.Tensor):
        """Per-frame offsets from the last history frame: expression B x W x d_x, pose B x W x d_r."""
        b, w = z.shape[0], z.shape[1]
        y, memory = self.queries[:w].expand(b, -1, -1), self.memory(z)
        for layer in self.transformer:
            y = layer(y, memory, causal=True)
        y, _ = self.lstm(y)
        return self.expression_head(y), self.pose_head(y)


# Eval-only building blocks of the fast inference paths (`CoarseRollout`, `RefinementEval`): plain
# tensor ops on weights taken (detached: a traced graph keeps them as constants) from the modules,
# no Dropout, no module calls, rows = frames.

def _linear(linear: nn.Linear) -> tuple:  # (W^T, b): torch.addmm(b, x, W^T) == linear(x)
    return linear.weight.t().contiguous(), linear.bias.detach()


def _norm(norm: nn.LayerNorm) -> tuple:  # torch.layer_norm's arguments after the input
    return norm.normalized_shape, norm.weight.detach(), norm.bias.detach(), norm.eps, False


def _qkv(attention: "Attention") -> tuple:
    """A q|k|v projection as (W^T, b), the attention scale 1/sqrt(d_head) folded into its q part."""
    d = attention.qkv.in_features
    s = torch.ones(3 * d, device=attention.qkv.weight.device)
    s[:d] = (d // attention.heads) ** -0.5
    return (attention.qkv.weight * s[:, None]).t().contiguous(), attention.qkv.bias * s


def _conv_taps(conv: nn.Conv1d) -> tuple:
    """A 'same' Conv1d of kernel 3 as (F x 3C matrix of its taps side by side, bias, dilation)."""
    return conv.weight.permute(1, 2, 0).reshape(conv.in_channels, -1).contiguous(), conv.bias.detach(), conv.dilation[0]


def _conv(x: torch.Tensor, taps: tuple) -> torch.Tensor:
    """The convolution of `_conv_taps` on N x T x F: one product, then frame t sums tap 0 of frame
    t - dilation, tap 1 of t and tap 2 of t + dilation (zero padding at the ends)."""
    w, b, dilation = taps
    n, t = x.shape[0], x.shape[1]
    y = torch.mm(x.reshape(n * t, -1), w).view(n, t, 3, -1)
    out = y[:, :, 1] + b
    out[:, dilation:] += y[:, :-dilation, 0]
    out[:, :-dilation] += y[:, dilation:, 2]
    return out


def _add_norm(x: torch.Tensor, y: torch.Tensor, linear: tuple, norm: tuple) -> torch.Tensor:  # norm(x + linear(y))
    return torch.layer_norm(torch.addmm(linear[1], y, linear[0]).add_(x), *norm)


def _gelu_pair(first: nn.Linear, second: nn.Linear) -> tuple:
    """Linear, GELU, linear with 1/sqrt(2) folded into both maps, for `_gelu_between`."""
    r = 0.5 ** 0.5
    w1, w2 = (first.weight.t() * r).contiguous(), (second.weight.t() * r).contiguous()
    return w1, first.bias * r, w2, second.bias.detach()


def _gelu_between(x: torch.Tensor, pair: tuple) -> torch.Tensor:
    """second(GELU(first(x))) with GELU(u) = (v + v erf(v)) / sqrt(2), v = u / sqrt(2): two cheap ops
    instead of F.gelu, whose fixed cost dominates at 16 rows."""
    w1, b1, w2, b2 = pair
    return torch.addmm(b2, _gelu_scaled(torch.addmm(b1, x, w1)), w2)


def _gelu_scaled(v: torch.Tensor) -> torch.Tensor:  # sqrt(2) GELU(sqrt(2) v)
    return torch.addcmul(v, v, torch.erf(v))


def _feed_forward(x: torch.Tensor, p: dict) -> torch.Tensor:
    return torch.layer_norm(_gelu_between(x, p["ff"]).add_(x), *p["norm3"])


def _encoder_params(layer: "EncoderLayer") -> dict:
    return dict(qkv=_qkv(layer.attention), out=_linear(layer.attention.out), ff=_gelu_pair(layer.ff[0], layer.ff[3]),
                norm1=_norm(layer.norm1), norm3=_norm(layer.norm2), heads=layer.attention.heads)


def _encoder_layer(x: torch.Tensor, p: dict, n: int, t: int) -> torch.Tensor:
    """`EncoderLayer` on N sequences of T frames, rows (N T) x D."""
    qkv = torch.addmm(p["qkv"][1], x, p["qkv"][0]).view(n, t, 3, p["heads"], -1).permute(2, 0, 3, 1, 4)
    y = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2], scale=1.0)  # the scale is in the q rows
    return _feed_forward(_add_norm(x, y.transpose(1, 2).reshape(n * t, -1), p["out"], p["norm1"]), p)


def _trace(fn, *example: torch.Tensor):
    """fn traced into a TorchScript graph with the weights as constants: a few microseconds less per
    op than eager, which at 16 rows is most of the cost. Call it under
    `torch.jit.optimized_execution(False)`: the profiling executor's passes fail on these graphs."""
    return _torchscript(torch.jit.trace, fn, example, check_trace=False)


def _torchscript(compiler, *args, **kwargs):
    """compiler(*args, **kwargs) without TorchScript's deprecation warning (TorchScript is deprecated;
    torch.compile measured slower on these paths)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return compiler(*args, **kwargs)


def _window_loop(step):
    """The traced window `step` applied window after window, each on the previous one's motion, scripted into
    one TorchScript call (no Python between windows): (fusion memory of K windows, history) -> motion
    K x W x d_m and gate K x W (K x 0 when the step has no gate)."""

    def loop(scores_w: torch.Tensor, scores_b: torch.Tensor, values_out: torch.Tensor,
             history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        motion: list[torch.Tensor] = []
        gates: list[torch.Tensor] = []
        for k in range(scores_w.shape[0]):
            out = step(scores_w[k], scores_b[k], values_out[k], history)
            history = out[0]
            motion.append(history)
            gates.append(out[-1] if len(out) > 1 else history.new_empty(0))
        return torch.stack(motion), torch.stack(gates)

    return _torchscript(torch.jit.script, loop)  # calls to the traced graph stay single calls


def _cached(module: nn.Module, build):
    """build(module), kept while no parameter's data changes (in place, by `load_state_dict` or by
    `.to()`); replacing a submodule is not followed."""
    cached = getattr(module, "_eval_path", None)
    if cached is None or cached[1] != _data_key(cached[0]):
        params = list(module.parameters())
        with torch.no_grad():
            module._eval_path = params, _data_key(params), build(module)
    return module._eval_path[2]


def _data_key(params: list[torch.Tensor]) -> list:
    """Changes whenever one of these tensors is written to or gets new storage."""
    try:
        return [(p.data_ptr(), p._version) for p in params]
    except RuntimeError:  # inference tensors have no version counter
        return [p.data_ptr() for p in params]


class CoarseModel(nn.Module):
    """Stage I pathway: audio + history -> coarse expression and pose, gate, speaker encoding."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.cfg = cfg
        self.speaker = SpeakerEncoder(cfg)
        self.history = nn.Linear(cfg.motion_dim, cfg.width)
        self.fusion = ReactiveFusion(cfg)
        self.decoder = ReactionDecoder(cfg)
        self.register_buffer("positions", sinusoidal_positions(cfg.window, cfg.width), persistent=False)

    def encode_history(self, history: torch.Tensor) -> torch.Tensor:  # B x W x d_m -> E_H
        return self.history(history) + self.positions[: history.shape[1]]

    def step(self, speaker: torch.Tensor, history: torch.Tensor):
        """One window: coarse motion B x W x d_m (normalised units) and gate B x W (or None)."""
        z, gate = self.fusion(self.encode_history(history), speaker)
        d_x, d_r = self.decoder(z)
        last = history[:, -1:, :]
        return last + torch.cat([d_x, d_r], dim=-1), gate

    def forward(self, audio: torch.Tensor, history: torch.Tensor):
        """Window-by-window rollout over K windows, each conditioned on the previous coarse window.

        audio: B x K x W x F, history: B x W x d_m (the W frames before the first window).
        Returns coarse motion B x K x W x d_m, gate B x K x W (or None), speaker encoding B x K x W x D.
        """
        b, k, w, f = audio.shape
        speaker = self.speaker(audio.reshape(b * k, w, f)).reshape(b, k, w, -1)
        motion, gates = [], []
        for i in range(k):
            history, gate = self.step(speaker[:, i], history)
            motion.append(history)
            gates.append(gate)
        gate = None if gates[0] is None else torch.stack(gates, dim=1)
        return torch.stack(motion, dim=1), gate, speaker

    def fast_rollout(self) -> "CoarseRollout":
        """The eval-only `CoarseRollout` of the current weights."""
        return _cached(self, CoarseRollout)


class CoarseRollout:
    """Eval-only, batch-1 speaker encoder and coarse rollout: the same outputs as `SpeakerEncoder` and
    `CoarseModel.step` window after window (to float rounding), with far fewer operations.

    At batch 1 a window is a chain of 16-row matrix products, so per-op cost dominates; this path
    removes ops without changing the function. Dropout (the identity in eval) and module calls are
    skipped; the attention scale is folded into the query weights; the reaction decoder's first
    self-attention block reads only its learned queries, so it and that layer's query projection
    are computed once; consecutive linear maps are composed (history projection -> fusion q, k, v
    and the E_H half of the decoder memory) and maps of the same input share one product (the
    gate's hidden layer and the C half of the memory; the decoder layers' keys and values); the
    gated memory [(1-g) E_H ; g C] enters as lerp(E_H part, C part, g), g being one scalar per
    frame; the fusion's cross-attention keys and values (the speaker is known for all windows) are
    folded into per-window score and output matrices. Built from the weights at construction, with
    the speaker encoding and one window step traced (`_trace`) and the loop over windows scripted
    (`_window_loop`): `CoarseModel.fast_rollout()` keeps it current.
    """

    def __init__(self, coarse: "CoarseModel"):
        cfg, fusion, dec = coarse.cfg, coarse.fusion.layer, coarse.decoder
        self.d, self.heads, self.w = cfg.width, cfg.heads, cfg.window
        dev, d = coarse.positions.device, cfg.width
        fusion_qkv, fusion_qkv_b = _qkv(fusion.self_attention)  # as (W^T, b)
        memory_e, memory_c = dec.memory.weight[:, :d].t(), dec.memory.weight[:, d:].t().contiguous()
        # from e = E_H: [e | fusion q k v | E_H half of the decoder memory], a D x 5D map
        from_e = torch.cat([torch.eye(d, device=dev), fusion_qkv, memory_e], dim=1).double()
        e_b = torch.cat([torch.zeros(d, device=dev), fusion_qkv_b, dec.memory.bias]).double()
        hist_b = coarse.history.bias.double() + coarse.positions[: self.w].double()  # W x D
        self.first_w = (coarse.history.weight.t().double() @ from_e).float()
        self.first_b = (hist_b @ from_e + e_b).float()  # W x 5D
        gate = coarse.fusion.gate
        if gate is None:  # from C: its half of the memory
            self.from_c, self.gate = (memory_c, None), None
        else:  # from C: [gate hidden layer | its half of the memory (with the memory bias)]
            w1, b1, w2, b2 = _gelu_pair(gate[0], gate[2])
            self.from_c = torch.cat([w1, memory_c], dim=1), torch.cat([b1, dec.memory.bias])
            self.gate = w2, b2
        self.memory_kv = (torch.cat([layer.cross_attention.kv.weight for layer in dec.transformer]).t().contiguous(),
                          torch.cat([layer.cross_attention.kv.bias for layer in dec.transformer]))
        self.conv = _conv_taps(coarse.speaker.conv)
        self.speaker_positions = coarse.speaker.positions[: self.w]
        self.encoder = [_encoder_params(layer) for layer in coarse.speaker.transformer]
        self.speaker_norm = _norm(coarse.speaker.norm)
        self.fusion = self._layer(fusion)
        self.fusion_kv = fusion.cross_attention.kv.weight.detach(), fusion.cross_attention.kv.bias.detach()
        self.fusion_bias = coarse.fusion.bias[:, : self.w, : self.w]
        self.fusion_out = fusion.cross_attention.out.weight.detach().view(d, self.heads, -1)  # D x heads x D/heads
        self.layers = [self._layer(layer) for layer in dec.transformer]
        self.causal = torch.full((1, self.w, self.w), float("-inf"), device=dev).triu(1)
        p, queries = self.layers[0], dec.queries[: self.w]
        self.y0 = self._self_attention(queries, torch.addmm(p["qkv"][1], queries, p["qkv"][0]), p, self.causal)
        self.q0 = self._split(torch.addmm(p["q"][1], self.y0, p["q"][0]))
        self.lstm = [w.detach() for w in dec.lstm._flat_weights]
        self.lstm_h0 = torch.zeros(1, 1, cfg.lstm_hidden, device=dev)
        self.head = (torch.cat([dec.expression_head.weight, dec.pose_head.weight]).t().contiguous(),
                     torch.cat([dec.expression_head.bias, dec.pose_head.bias]))
        hw = self.heads * self.w
        self.encode = _trace(self._encode, torch.zeros(2, self.w, cfg.audio_dim, device=dev))
        self.step = _trace(self._step, torch.zeros(d, hw, device=dev), torch.zeros(self.w, hw, device=dev),
                           torch.zeros(hw, d, device=dev), torch.zeros(self.w, cfg.motion_dim, device=dev))
        self.windows = _window_loop(self.step)

    def _layer(self, layer: DecoderLayer) -> dict:
        q, scale = layer.cross_attention.q, (self.d // self.heads) ** -0.5
        return dict(qkv=_qkv(layer.self_attention), self_out=_linear(layer.self_attention.out),
                    q=((q.weight * scale).t().contiguous(), q.bias * scale),
                    cross_out=_linear(layer.cross_attention.out), ff=_gelu_pair(layer.ff[0], layer.ff[3]),
                    norm1=_norm(layer.norm1), norm2=_norm(layer.norm2), norm3=_norm(layer.norm3))

    def _split(self, x: torch.Tensor) -> torch.Tensor:  # W x D -> heads x W x D/heads
        return x.view(self.w, self.heads, -1).transpose(0, 1)

    def _attend(self, q: torch.Tensor, k_t: torch.Tensor, v: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        s = torch.bmm(q, k_t) if bias is None else torch.baddbmm(bias, q, k_t)
        return torch.bmm(s.softmax(-1), v).transpose(0, 1).reshape(self.w, self.d)

    def _self_attention(self, x: torch.Tensor, qkv: torch.Tensor, p: dict, bias: torch.Tensor | None):
        q, k, v = qkv.view(self.w, 3, self.heads, -1).permute(1, 2, 0, 3).unbind(0)
        return _add_norm(x, self._attend(q, k.transpose(1, 2), v, bias), p["self_out"], p["norm1"])

    def encode_speaker(self, audio: torch.Tensor) -> torch.Tensor:
        """E_A of K windows at once, K x W x F -> K x W x D, as `SpeakerEncoder`."""
        k, w = audio.shape[0], self.w
        x = (F.gelu(_conv(audio, self.conv)) + self.speaker_positions).view(k * w, self.d)
        for p in self.encoder:
            x = _encoder_layer(x, p, k, w)
        return torch.layer_norm(x, *self.speaker_norm).view(k, w, self.d)

    def __call__(self, audio: torch.Tensor, history: torch.Tensor):
        """Speaker features K x W x F and history W x d_m -> coarse motion K x W x d_m, gate K x W (or None)
        and the speaker encodings E_A, K x W x D."""
        with torch.jit.optimized_execution(False):
            speaker, *fusion_memory = self.encode(audio)
            motion, gate = self.windows(*fusion_memory, history)
        return motion, gate if self.gate is not None else None, speaker

    def _encode(self, audio: torch.Tensor) -> tuple:
        """Traced into `self.encode`: E_A of all windows and their fusion memory (`_fusion_memory`)."""
        speaker = self.encode_speaker(audio)
        return speaker, *self._fusion_memory(speaker)

    def _fusion_memory(self, speaker: torch.Tensor):
        """The fusion's cross-attention with its speaker keys and values folded in, for K windows at once:
        scores = x A + c (A: D x (heads W), c: W x (heads W), bias included) from the fusion state x, and
        output = softmax(scores) VO with VO ((heads W) x D) = values times the output projection."""
        k, w, h = speaker.shape[0], self.w, self.heads
        keys, values = F.linear(speaker, *self.fusion_kv).view(k, w, 2, h, -1).unbind(2)  # K x W x heads x D/heads
        q_w, q_b = self.fusion["q"]  # D x D (transposed), D
        a = torch.einsum("chd,kjhd->kchj", q_w.view(self.d, h, -1), keys).reshape(k, self.d, h * w)
        c = torch.einsum("hd,kjhd->khj", q_b.view(h, -1), keys)[:, None] + self.fusion_bias.transpose(0, 1)
        vo = torch.einsum("kjhd,ehd->khje", values, self.fusion_out).reshape(k, h * w, self.d)
        return a, c.reshape(k, w, h * w), vo

    def _step(self, scores_w: torch.Tensor, scores_b: torch.Tensor, values_out: torch.Tensor, history: torch.Tensor):
        """One window, traced into `self.step`: (motion W x d_m, gate W) or (motion,) without the gate."""
        d, f = self.d, self.fusion
        first = torch.addmm(self.first_b, history, self.first_w)  # [E_H | fusion q k v | E_H half of the memory]
        x = self._self_attention(first[:, :d], first[:, d:4 * d], f, None)
        weights = torch.addmm(scores_b, x, scores_w).view(self.w, self.heads, -1).softmax(-1).view(self.w, -1)
        x = _add_norm(x, weights, (values_out, f["cross_out"][1]), f["norm2"])
        c = _feed_forward(x, f)
        g = None
        if self.gate is None:
            memory = torch.addmm(first[:, 4 * d:], c, self.from_c[0])
        else:
            from_c = torch.addmm(self.from_c[1], c, self.from_c[0])
            g = torch.sigmoid(torch.addmm(self.gate[1], _gelu_scaled(from_c[:, :d]), self.gate[0]))
            memory = torch.lerp(first[:, 4 * d:], from_c[:, d:], g)
        y, q = self.y0, self.q0
        memory_kv = torch.addmm(self.memory_kv[1], memory, self.memory_kv[0])
        memory_kv = memory_kv.view(self.w, len(self.layers), 2, self.heads, -1).permute(1, 2, 3, 0, 4)
        for n, (p, kv) in enumerate(zip(self.layers, memory_kv.unbind(0))):
            k, v = kv.unbind(0)  # heads x W x D/heads
            if n > 0:
                y = self._self_attention(y, torch.addmm(p["qkv"][1], y, p["qkv"][0]), p, self.causal)
                q = self._split(torch.addmm(p["q"][1], y, p["q"][0]))
            y = _add_norm(y, self._attend(q, k.transpose(1, 2), v, None), p["cross_out"], p["norm2"])
            y = _feed_forward(y, p)
        # what nn.LSTM.forward calls, without its argument checks
        y = torch.lstm(y[None], (self.lstm_h0, self.lstm_h0), self.lstm, True, 1, 0.0, False, False, True)[0][0]
        motion = torch.addmm(self.head[1], y, self.head[0]).add_(history[-1])
        return (motion,) if g is None else (motion, g[:, 0])


class Refinement(nn.Module):
    """Expression-only stochastic residual: Z^r = Z^c + beta + gamma * eps, SE, Transformer, zero output."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        c = cfg.refine_channels
        self.channels = c
        self.encoder = nn.Sequential(  # F_temp: dilated temporal convolution
            nn.Conv1d(cfg.expression_dim, c, kernel_size=3, padding=1), nn.GELU(),
            nn.Conv1d(c, c, kernel_size=3, padding=2, dilation=2), nn.GELU())
        if cfg.modulated_noise:  # F_mod(E_A): per-frame gamma, beta over the latent channels
            self.modulator = nn.Linear(cfg.width, 2 * c)
        else:
            self.modulator = None
            self.gamma = nn.Parameter(torch.ones(c))
            self.beta = nn.Parameter(torch.zeros(c))
        hidden = max(1, c // cfg.se_reduction)
        self.squeeze = nn.Sequential(nn.Linear(c, hidden), nn.ReLU(), nn.Linear(hidden, c), nn.Sigmoid())
        self.transformer = EncoderLayer(c, cfg.heads, cfg.refine_ff, cfg.dropout)
        self.output = nn.Linear(c, cfg.expression_dim)
        nn.init.zeros_(self.output.weight)
        nn.init.zeros_(self.output.bias)

    def modulation(self, speaker: torch.Tensor):
        """gamma, beta: N x W x C (broadcast constants when the noise is unmodulated)."""
        if self.modulator is None:
            shape = speaker.shape[:-1] + (self.channels,)
            return self.gamma.expand(shape), self.beta.expand(shape)
        return self.modulator(speaker).chunk(2, dim=-1)

    def forward(self, expression: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor):
        """Delta x, N x W x d_x, from coarse expression (N x W x d_x), E_A (N x W x D), eps (N x W x C)."""
        z_c = self.encoder(expression.transpose(1, 2)).transpose(1, 2)
        gamma, beta = self.modulation(speaker)
        z_r = z_c + beta + gamma * noise
        z_a = self.squeeze(z_r.mean(dim=1))[:, None, :] * z_r  # SE channel attention
        return self.output(self.transformer(z_a))

    def fast(self) -> RefinementEval:
        """The eval-only `RefinementEval` of the current weights."""
        return _cached(self, RefinementEval)


class RefinementEval:
    """Eval-only `RealmGenerator.refine` (the same outputs to float rounding): coarse motion in, motion out,
    the refinement's convolutions as matrix products, Dropout skipped, no module calls, traced (`_trace`).
    `Refinement.fast()` keeps it current."""

    def __init__(self, refiner: Refinement):
        self.convs = [_conv_taps(refiner.encoder[0]), _conv_taps(refiner.encoder[2])]
        self.modulator = None if refiner.modulator is None else _linear(refiner.modulator)
        self.constants = None if refiner.modulator is not None else (refiner.gamma.detach(), refiner.beta.detach())
        self.squeeze = (_linear(refiner.squeeze[0]), _linear(refiner.squeeze[2]))
        self.transformer = _encoder_params(refiner.transformer)
        self.output = _linear(refiner.output)
        self.d_x = refiner.encoder[0].in_channels
        speaker_dim = 1 if refiner.modulator is None else refiner.modulator.in_features
        dev = refiner.output.weight.device
        self.refine = _trace(self._refine, torch.zeros(2, 8, self.d_x + 1, device=dev),
                             torch.zeros(2, 8, speaker_dim, device=dev), torch.zeros(2, 8, refiner.channels, device=dev))

    def __call__(self, coarse: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Motion N x W x d_m from coarse motion (N x W x d_m), E_A (N x W x D) and eps (N x W x C)."""
        with torch.jit.optimized_execution(False):
            return self.refine(coarse, speaker, noise)

    def _refine(self, coarse: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """`__call__`, traced into `self.refine`: expression + Delta x, pose the same."""
        x = coarse[:, :, :self.d_x]
        return torch.cat([x + self._delta(x, speaker, noise), coarse[:, :, self.d_x:]], dim=-1)

    def _delta(self, expression: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Delta x, N x W x d_x, as `Refinement.forward`."""
        n, t = expression.shape[0], expression.shape[1]
        z = F.gelu(_conv(F.gelu(_conv(expression, self.convs[0])), self.convs[1]))
        if self.modulator is None:
            gamma, beta = self.constants
        else:
            gamma, beta = torch.addmm(self.modulator[1], speaker.reshape(n * t, -1), self.modulator[0]).view(
                n, t, 2, -1).unbind(2)
        z = torch.addcmul(beta, gamma, noise).add_(z)
        (w1, b1), (w2, b2) = self.squeeze
        z = z * torch.sigmoid(torch.addmm(b2, torch.relu(torch.addmm(b1, z.mean(dim=1), w1)), w2))[:, None]
        z = _encoder_layer(z.view(n * t, -1), self.transformer, n, t)
        return torch.addmm(self.output[1], z, self.output[0]).view(n, t, -1)


class RealmGenerator(nn.Module):
    """The inference-time model: coarse pathway plus (optional) refinement; pose never refined."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.cfg = cfg
        self.coarse = CoarseModel(cfg)
        self.refiner = Refinement(cfg) if cfg.refinement else None

    def refine(self, coarse: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        """Final motion from coarse motion (... x W x d_m): expression + Delta x, pose the same tensor."""
        if self.refiner is None:
            return coarse
        lead = coarse.shape[:-2]
        w = coarse.shape[-2]
        d_x = self.cfg.expression_dim
        x = coarse[..., :d_x].reshape(-1, w, d_x)
        delta = self.refiner(x, speaker.reshape(-1, w, speaker.shape[-1]), noise.reshape(-1, w, noise.shape[-1]))
        expression = coarse[..., :d_x] + delta.reshape(*lead, w, d_x)
        return torch.cat([expression, coarse[..., d_x:]], dim=-1)

    def fast(self) -> "GeneratorEval":
        """The eval-only `GeneratorEval` of the current weights."""
        return _cached(self, GeneratorEval)

    def noise_shape(self, batch_shape: tuple[int, ...]) -> tuple[int, ...]:
        return (*batch_shape, self.cfg.window, self.cfg.refine_channels)

    def forward(self, audio: torch.Tensor, history: torch.Tensor, noise: torch.Tensor | None = None):
        """Rollout of K windows: (motion, coarse, gate), motion and coarse B x K x W x d_m."""
        coarse, gate, speaker = self.coarse(audio, history)
        if self.refiner is not None and noise is None:
            noise = torch.randn(self.noise_shape(coarse.shape[:2]))
        return self.refine(coarse, speaker, noise), coarse, gate


class GeneratorEval:
    """Eval-only, batch-1 rollout of the whole generator (`inference.rollout`): `CoarseRollout`'s speaker
    encoding and loop over windows and `RefinementEval` in one scripted TorchScript call (no Python between
    them). `RealmGenerator.fast()` keeps it current."""

    def __init__(self, generator: RealmGenerator):
        self.coarse, self.run = generator.coarse.fast_rollout(), None
        if generator.refiner is not None:
            encode, windows, refine = self.coarse.encode, self.coarse.windows, generator.refiner.fast().refine

            def run(audio: torch.Tensor, history: torch.Tensor,
                    noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
                speaker, scores_w, scores_b, values_out = encode(audio)
                coarse, gate = windows(scores_w, scores_b, values_out, history)
                return refine(coarse, speaker, noise), gate, coarse[-1]

            self.run = _torchscript(torch.jit.script, run)

    def __call__(self, audio: torch.Tensor, history: torch.Tensor, noise: torch.Tensor | None):
        """Speaker features K x W x F, history W x d_m and eps K x W x C (None without refinement) -> motion
        K x W x d_m, gate K x W (None without gated fusion) and the last coarse window (the next history)."""
        if self.run is None:
            coarse, gate, _ = self.coarse(audio, history)
            return coarse, gate, coarse[-1]
        with torch.jit.optimized_execution(False):
            motion, gate, last = self.run(audio, history, noise)
        return motion, gate if self.coarse.gate is not None else None, last


class Discriminator(nn.Module):
    """Temporal conv discriminator on expression sequences and their frame differences (LSGAN scores),
    optionally with every convolution spectrally normalised (Miyato et al. 2018)."""

    def __init__(self, cfg: RealmConfig, spectral_norm: bool = False):
        super().__init__()
        c = cfg.discriminator_channels
        convs = [nn.Conv1d(2 * cfg.expression_dim, c, kernel_size=3, padding=1),
                 nn.Conv1d(c, 2 * c, kernel_size=4, stride=2, padding=1),
                 nn.Conv1d(2 * c, 2 * c, kernel_size=4, stride=2, padding=1),
                 nn.Conv1d(2 * c, 1, kernel_size=3, padding=1)]
        if spectral_norm:
            convs = [nn.utils.parametrizations.spectral_norm(conv) for conv in convs]
        layers = [m for conv in convs[:-1] for m in (conv, nn.LeakyReLU(0.2))]
        self.net = nn.Sequential(*layers, convs[-1])

    def forward(self, expression: torch.Tensor) -> torch.Tensor:
        """Patch scores B x T' for expression sequences B x T x d_x."""
        velocity = expression[:, 1:] - expression[:, :-1]
        x = torch.cat([expression[:, 1:], velocity], dim=-1).transpose(1, 2)
        return self.net(x).squeeze(1)


def check_fits_in_memory(cfg: RealmConfig, bytes_per_parameter: int) -> None:
    """ValueError if the generator and discriminator, at `bytes_per_parameter` each (4 for the weights,
    16 for training: weights, gradients and AdamW's two moments), exceed this machine's physical memory.
    The count builds the modules on the meta device, so nothing is allocated."""
    with torch.device("meta"):
        count = sum(p.numel() for m in (RealmGenerator(cfg), Discriminator(cfg)) for p in m.parameters())
    memory_bytes = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if count * bytes_per_parameter > memory_bytes:
        raise ValueError(f"a model of {count:,} parameters needs {count * bytes_per_parameter / 2**30:,.1f} GiB, "
                         f"more than this machine's {memory_bytes / 2**30:.1f} GiB")
