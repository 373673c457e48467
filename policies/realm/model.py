"""The REALM network: speaker encoder, reactive gated fusion, reaction decoder, stochastic refinement.

Time axes (one window of W frames; the window being generated covers absolute frames t0 .. t0+W-1;
P = `speaker_context_windows`):
- audio row j (keys of the fusion cross-attention), j = -P W .. W-1, is speaker feature frame t0 + j:
  the speaker memory holds the window's own audio and the P windows before it;
- history row i (queries) is the listener's frame t0 - W + i, the same phase one window earlier;
  the fused context row i, the gate g_i and the output row i all stand for output frame t0 + i.
So the causal mask j <= i lets the context of output frame t0+i see speaker frames up to t0+i only,
and the shifted-ALiBi bias -m_h |(i - j) - tau| centres that attention on speaker frame t0 + i - tau,
which for i < tau lies in the previous window (with P = 0, the paper code's span, it is cut off).

With `causal` (the default) every other stage is causal along time as well: the speaker encoder's
convolution and self-attention, the decoder's cross-attention to Z, and the refinement's convolutions,
channel attention and self-attention. Output row i then depends on speaker rows <= i and the history
only, so a window can be generated frame by frame from its partial audio (`inference.RealmStream`),
and equals the whole window's rows to float rounding.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import asdict, dataclass, fields, replace

import torch
import torch.nn.functional as F
from torch import nn

from policies.realm.events import REACTIONS, EventStatistics, event_count
from realm_sim.errors import InputError

PRESET_DIMS = {  # preset -> (audio feature dim, expression dim, pose dim)
    "robot": (81, 52, 3),  # 80 log-mel + log energy; 52 ARKit blendshapes; head pitch/yaw/roll (rad)
    "vico": (768, 64, 6),  # wav2vec2; Deep3DFaceRecon expression; rotation + translation
    "l2l": (512, 50, 6),  # 4 mel steps x 128 bins per frame; DECA expression; head + jaw rotation
}


CONFIG_MOST = {"speaker_layers": 64, "decoder_layers": 64, "window": 1024}  # upper bounds of config fields
ARKIT_EXPRESSION_DIM = 52
# The paper code's choices where the paper is silent: what a checkpoint written before these fields meant.
PAPER_CODE_CHOICES = {"speaker_context_windows": 0, "decoder_queries": "learned", "rest_pull": 0.0,
                      "event_sampler": False, "reaction_events": False, "causal": False}


class ConfigError(InputError, ValueError):
    """A config that is not an object of known fields: an InputError (one line, exit 2) and a ValueError,
    so that callers that name the file it came from catch it with a config's other errors."""


def checked_fields(cls, data, what: str) -> dict:
    """`data` as keyword arguments of the dataclass `cls`; ConfigError if it is not a mapping of its fields."""
    if not isinstance(data, dict):
        raise ConfigError(f"{what}: expected an object of fields, got {type(data).__name__}")
    known = [f.name for f in fields(cls)]
    unknown = sorted(str(k) for k in set(data) - set(known))
    if unknown:
        raise ConfigError(f"{what}: unknown fields {', '.join(unknown)} (known: {', '.join(known)})")
    return dict(data)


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
    # Choices the paper leaves open (docs/realm.md, "Departures"); the value after "paper code:" restores it.
    speaker_context_windows: int = 1  # windows of audio before the window in the speaker memory (paper code: 0)
    decoder_queries: str = "memory"  # "memory": per-frame queries from Z plus learned ones (paper code: "learned")
    rest_pull: float = 0.1  # share of the last frame's deviation from the rest removed per window (paper code: 0)
    event_sampler: bool | None = None  # blinks and gaze shifts sampled as events (None: on for the robot preset)
    reaction_events: bool | None = None  # nods sampled as events too (None, or no event_sampler: as event_sampler)
    causal: bool = True  # output frame t sees speaker frames <= t only, inside the window too (paper code: False)

    def __post_init__(self):
        for f in fields(self):  # types and ranges first: a bad value must not reach a layer's constructor
            value = getattr(self, f.name)
            if f.type == "bool" and not isinstance(value, bool):
                raise ValueError(f"{f.name} must be true or false, got {value!r}")
            least = {"delay_frames": 0, "window": 2, "speaker_context_windows": 0}.get(f.name, 1)
            if f.type == "int" and (isinstance(value, bool) or not isinstance(value, int) or value < least):
                raise ValueError(f"{f.name} must be an integer >= {least}, got {value!r}")
            if f.name in CONFIG_MOST and value > CONFIG_MOST[f.name]:  # layers and the W x W bias are built eagerly
                raise ValueError(f"{f.name} must be at most {CONFIG_MOST[f.name]}, got {value}")
        if self.event_sampler is None:  # ARKit blendshapes: the events' channels exist
            object.__setattr__(self, "event_sampler", self.expression_dim == ARKIT_EXPRESSION_DIM)
        if not isinstance(self.event_sampler, bool):
            raise ValueError(f"event_sampler must be true, false or null, got {self.event_sampler!r}")
        if self.reaction_events is None or not self.event_sampler:  # reactions are events of the event sampler
            object.__setattr__(self, "reaction_events", self.event_sampler)
        if not isinstance(self.reaction_events, bool):
            raise ValueError(f"reaction_events must be true, false or null, got {self.reaction_events!r}")
        if self.event_sampler and self.expression_dim != ARKIT_EXPRESSION_DIM:
            raise ValueError(f"event_sampler needs the robot preset's {ARKIT_EXPRESSION_DIM} ARKit blendshapes, "
                             f"got expression_dim {self.expression_dim}")
        if self.decoder_queries not in ("memory", "learned"):
            raise ValueError(f"decoder_queries must be 'memory' or 'learned', got {self.decoder_queries!r}")
        if self.speaker_context_windows > 8:
            raise ValueError(f"speaker_context_windows must be at most 8, got {self.speaker_context_windows}")
        if not (isinstance(self.rest_pull, (int, float)) and not isinstance(self.rest_pull, bool)
                and 0 <= self.rest_pull <= 1):
            raise ValueError(f"rest_pull must be a number in [0, 1], got {self.rest_pull!r}")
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

    @property
    def context_frames(self) -> int:
        """Speaker frames a window's fusion may attend to: its own W and the P windows before."""
        return (self.speaker_context_windows + 1) * self.window

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alibi_slopes"] = list(self.alibi_slopes)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RealmConfig":
        d = checked_fields(cls, d, "REALM config")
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
    """Additive cross-attention bias, heads x W x (P+1)W: -m_h |(i-j) - tau| where j <= i, -inf where j > i,
    speaker row j counted from the window's first frame (negative in the P windows before it)."""
    i = torch.arange(cfg.window)[:, None]
    j = torch.arange(cfg.context_frames)[None, :] - (cfg.context_frames - cfg.window)
    causal = torch.zeros(cfg.window, cfg.context_frames).masked_fill(j > i, float("-inf"))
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


class CausalConv1d(nn.Conv1d):
    """Conv1d whose output row t sees input rows <= t: padded on both sides as an ordinary 'same'
    convolution of `padding` = (kernel - 1) x dilation, then cut to the input's length, so that its
    parameters are those of the symmetric form."""

    def __init__(self, channels_in: int, channels_out: int, kernel_size: int, dilation: int = 1):
        super().__init__(channels_in, channels_out, kernel_size, padding=(kernel_size - 1) * dilation,
                         dilation=dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # B x C x L -> B x C' x L
        return super().forward(x)[..., : x.shape[-1]]


def temporal_conv(channels_in: int, channels_out: int, kernel_size: int, dilation: int, causal: bool) -> nn.Conv1d:
    """A 'same'-length convolution along time: causal (`CausalConv1d`) or centred."""
    if causal:
        return CausalConv1d(channels_in, channels_out, kernel_size, dilation)
    return nn.Conv1d(channels_in, channels_out, kernel_size, padding=(kernel_size - 1) // 2 * dilation,
                     dilation=dilation)


class FeedForward(nn.Sequential):
    def __init__(self, width: int, hidden: int, dropout: float):
        super().__init__(nn.Linear(width, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, width))


class EncoderLayer(nn.Module):
    """Transformer encoder layer (post-norm): self-attention (causal: row i sees rows <= i), feed-forward."""

    def __init__(self, width: int, heads: int, ff: int, dropout: float, causal: bool = False):
        super().__init__()
        self.causal = causal
        self.attention = Attention(width, heads, dropout, self_attention=True)
        self.ff = FeedForward(width, ff, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(width), nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x + self.drop(self.attention(x, causal=self.causal)))
        return self.norm2(x + self.drop(self.ff(x)))


class DecoderLayer(nn.Module):
    """Transformer decoder layer (post-norm): self-attention, cross-attention to memory, feed-forward.
    `causal_memory`: query row i attends to memory rows <= i (memory as long as the queries)."""

    def __init__(self, width: int, heads: int, ff: int, dropout: float, causal_memory: bool = False):
        super().__init__()
        self.causal_memory = causal_memory
        self.self_attention = Attention(width, heads, dropout, self_attention=True)
        self.cross_attention = Attention(width, heads, dropout, self_attention=False)
        self.ff = FeedForward(width, ff, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(width), nn.LayerNorm(width), nn.LayerNorm(width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, memory_bias: torch.Tensor | None = None,
                causal: bool = False) -> torch.Tensor:
        x = self.norm1(x + self.drop(self.self_attention(x, causal=causal)))
        x = self.norm2(x + self.drop(self.cross_attention(x, memory, bias=memory_bias,
                                                          causal=self.causal_memory)))
        return self.norm3(x + self.drop(self.ff(x)))


class SpeakerEncoder(nn.Module):
    """Conv1D (k = 3) + GELU, sinusoidal positions, 2-layer Transformer encoder, LayerNorm: E_A."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.conv = temporal_conv(cfg.audio_dim, cfg.width, 3, 1, cfg.causal)
        self.transformer = nn.Sequential(*(EncoderLayer(cfg.width, cfg.heads, cfg.speaker_ff, cfg.dropout, cfg.causal)
                                           for _ in range(cfg.speaker_layers)))
        self.norm = nn.LayerNorm(cfg.width)
        self.register_buffer("positions", sinusoidal_positions(cfg.context_frames, cfg.width), persistent=False)

    def forward(self, audio: torch.Tensor) -> torch.Tensor:  # B x (P+1)W x F -> B x (P+1)W x D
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
        """C_fused, B x W x D: row i attends to speaker rows j <= i only (speaker: B x (P+1)W x D)."""
        return self.layer(history, speaker, memory_bias=self.bias)

    def forward(self, history: torch.Tensor, speaker: torch.Tensor):
        """Z (B x W x 2D, [(1-g) E_H ; g C] per frame), the gate g (B x W, None when off) and C (B x W x D)."""
        c = self.context(history, speaker)
        if self.gate is None:
            return torch.cat([history, c], dim=-1), None, c
        g = self.gate(c)
        return torch.cat([(1 - g) * history, g * c], dim=-1), g.squeeze(-1), c


class ReactionDecoder(nn.Module):
    """Queries, 3 Transformer decoder layers over Z, 1 LSTM layer; expression, pose and event-hazard heads.

    Queries: W learned vectors, plus a projection of Z itself with `decoder_queries = "memory"`, so
    that each output frame's query carries what the fusion found for that frame. The blink and gaze
    hazards read the LSTM's output; the reactions' (nods) read it with the fused context C of the same
    frame (ungated): from the LSTM's output alone they stayed at the base rate for epochs (measured).
    """

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(cfg.window, cfg.width) * 0.02)
        self.memory = nn.Linear(2 * cfg.width, cfg.width)
        self.queries_from_memory = cfg.decoder_queries == "memory"
        self.transformer = nn.ModuleList(DecoderLayer(cfg.width, cfg.heads, cfg.decoder_ff, cfg.dropout, cfg.causal)
                                         for _ in range(cfg.decoder_layers))
        self.lstm = nn.LSTM(cfg.width, cfg.lstm_hidden, num_layers=1, batch_first=True)
        self.expression_head = nn.Linear(cfg.lstm_hidden, cfg.expression_dim)
        self.pose_head = nn.Linear(cfg.lstm_hidden, cfg.pose_dim)
        for head in (self.expression_head, self.pose_head):  # start by (nearly) holding the last frame
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)
        self.event_head = nn.Linear(cfg.lstm_hidden, event_count(False)) if cfg.event_sampler else None  # blink, gaze
        self.reaction_head = nn.Linear(cfg.lstm_hidden + cfg.width, len(REACTIONS)) if cfg.reaction_events else None
        for head in (self.event_head, self.reaction_head):  # start at about one event every 100 frames
            if head is not None:
                nn.init.zeros_(head.weight)
                nn.init.constant_(head.bias, -4.6)

    def forward(self, z: torch.Tensor, context: torch.Tensor):
        """Expression B x W x d_x and pose B x W x d_r (offsets from the pulled last history frame), and
        event-hazard logits B x W x n_events (None without the event sampler), from Z and C."""
        b, w = z.shape[0], z.shape[1]
        memory = self.memory(z)
        y = self.queries[:w].expand(b, -1, -1)
        if self.queries_from_memory:
            y = y + memory
        for layer in self.transformer:
            y = layer(y, memory, causal=True)
        y, _ = self.lstm(y)
        hazards = None if self.event_head is None else self.event_head(y)
        if self.reaction_head is not None:
            hazards = torch.cat([hazards, self.reaction_head(torch.cat([y, context], dim=-1))], dim=-1)
        return self.expression_head(y), self.pose_head(y), hazards


def _trace(module: nn.Module, *example: torch.Tensor):
    """`module` traced (torch.jit.trace) and frozen for inference: the same operations as its forward, with
    the weights folded in as constants, and a few microseconds less per op than eager, which at 16 rows
    is most of the cost. The traced graph is derived from the module, never written by hand."""
    modes = [(m, m.training) for m in module.modules()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript's deprecation and tracer warnings
        traced = torch.jit.freeze(torch.jit.trace(module.eval(), example, check_trace=False))
    for m, training in modes:  # tracing needs eval mode (no dropout); every module keeps its own
        m.train(training)
    return traced


def _cached(module: nn.Module, build):
    """build(module), kept while no parameter's data changes (in place, by `load_state_dict` or by
    `.to()`); replacing a submodule is not followed."""
    cached = getattr(module, "_eval_path", None)
    if cached is None or cached[1] != _data_key(cached[0]):
        params = list(module.parameters()) + list(module.buffers())
        with torch.no_grad():
            module._eval_path = params, _data_key(params), build(module)
    return module._eval_path[2]


def _data_key(params: list[torch.Tensor]) -> list:
    """Changes whenever one of these tensors is written to or gets new storage."""
    try:
        return [(p.data_ptr(), p._version) for p in params]
    except RuntimeError:  # inference tensors have no version counter
        return [p.data_ptr() for p in params]


def context_windows(audio: torch.Tensor, cfg: RealmConfig) -> torch.Tensor:
    """Each window's speaker context: audio B x (P+K)W x F (P windows before the first) -> B x K x (P+1)W x F."""
    return audio.unfold(1, cfg.context_frames, cfg.window).transpose(-1, -2)


class CoarseModel(nn.Module):
    """Stage I pathway: audio + history -> coarse expression and pose, gate, speaker encoding, event hazards."""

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
        """One window from its speaker context's encoding (B x (P+1)W x D) and history (B x W x d_m): coarse
        motion B x W x d_m (normalised units: 0 is the training mean, the listener's rest), gate B x W (or
        None), event-hazard logits (or None). The decoder's outputs are offsets from the last history frame
        pulled `rest_pull` of the way back to the rest, so that nothing integrates window after window
        unless the decoder keeps pushing."""
        z, gate, context = self.fusion(self.encode_history(history), speaker)
        d_x, d_r, hazards = self.decoder(z, context)
        out = (1.0 - self.cfg.rest_pull) * history[:, -1:, :] + torch.cat([d_x, d_r], dim=-1)
        return out, gate, hazards

    def encode_speaker(self, audio: torch.Tensor) -> torch.Tensor:
        """E_A of every window's speaker context: audio B x (P+K)W x F -> B x K x (P+1)W x D."""
        windows = context_windows(audio, self.cfg)
        b, k = windows.shape[:2]
        return self.speaker(windows.flatten(0, 1)).reshape(b, k, self.cfg.context_frames, -1)

    def forward(self, audio: torch.Tensor, history: torch.Tensor):
        """Window-by-window rollout over K windows, each conditioned on the previous coarse window.

        audio: B x (P+K)W x F (the P windows before the first window, then the K windows), history:
        B x W x d_m (the W frames before the first window). Returns coarse motion B x K x W x d_m, gate
        B x K x W (or None), the speaker encoding of each window's own frames B x K x W x D and event-hazard
        logits B x K x W x n_events (or None).
        """
        speaker = self.encode_speaker(audio)
        motion, gates, hazards = [], [], []
        for i in range(speaker.shape[1]):
            history, gate, hazard = self.step(speaker[:, i], history)
            motion.append(history)
            gates.append(gate)
            hazards.append(hazard)
        stack = lambda xs: None if xs[0] is None else torch.stack(xs, dim=1)  # noqa: E731
        return torch.stack(motion, dim=1), stack(gates), speaker[:, :, -self.cfg.window:], stack(hazards)


class Refinement(nn.Module):
    """Expression-only stochastic residual: Z^r = Z^c + beta + gamma * eps, SE, Transformer, zero output
    (causal: convolutions, the SE mean and the self-attention over the rows so far)."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        c = cfg.refine_channels
        self.channels, self.causal = c, cfg.causal
        self.encoder = nn.Sequential(  # F_temp: dilated temporal convolution
            temporal_conv(cfg.expression_dim, c, 3, 1, cfg.causal), nn.GELU(),
            temporal_conv(c, c, 3, 2, cfg.causal), nn.GELU())
        if cfg.modulated_noise:  # F_mod(E_A): per-frame gamma, beta over the latent channels
            self.modulator = nn.Linear(cfg.width, 2 * c)
        else:
            self.modulator = None
            self.gamma = nn.Parameter(torch.ones(c))
            self.beta = nn.Parameter(torch.zeros(c))
        hidden = max(1, c // cfg.se_reduction)
        self.squeeze = nn.Sequential(nn.Linear(c, hidden), nn.ReLU(), nn.Linear(hidden, c), nn.Sigmoid())
        self.transformer = EncoderLayer(c, cfg.heads, cfg.refine_ff, cfg.dropout, cfg.causal)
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
        if self.causal:  # SE channel attention on the mean of the rows so far
            rows = torch.arange(1, z_r.shape[1] + 1, dtype=z_r.dtype, device=z_r.device)[None, :, None]
            z_a = self.squeeze(z_r.cumsum(dim=1) / rows) * z_r
        else:  # on the window's mean
            z_a = self.squeeze(z_r.mean(dim=1))[:, None, :] * z_r
        return self.output(self.transformer(z_a))


class RealmGenerator(nn.Module):
    """The inference-time model: coarse pathway plus (optional) refinement; pose never refined; and, with
    the event sampler, the data's blink shape and gaze-fixation statistics (`events.EventStatistics`)."""

    def __init__(self, cfg: RealmConfig):
        super().__init__()
        self.cfg = cfg
        self.coarse = CoarseModel(cfg)
        self.refiner = Refinement(cfg) if cfg.refinement else None
        self.events = EventStatistics(cfg.reaction_events) if cfg.event_sampler else None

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
        """Rollout of K windows: (motion, coarse, gate, event-hazard logits), motion and coarse B x K x W x d_m."""
        coarse, gate, speaker, hazards = self.coarse(audio, history)
        if self.refiner is not None and noise is None:
            noise = torch.randn(self.noise_shape(coarse.shape[:2]))
        return self.refine(coarse, speaker, noise), coarse, gate, hazards


class _Step(nn.Module):
    """One window of the coarse pathway at batch 1, outputs as a tuple of tensors (traced)."""

    def __init__(self, coarse: CoarseModel):
        super().__init__()
        self.coarse = coarse

    def forward(self, speaker: torch.Tensor, history: torch.Tensor):
        motion, gate, hazards = self.coarse.step(speaker[None], history[None])
        empty = motion.new_zeros(0)
        return motion[0], empty if gate is None else gate[0], empty if hazards is None else hazards[0]


class _Refine(nn.Module):
    """`RealmGenerator.refine` of K windows at once (traced)."""

    def __init__(self, generator: RealmGenerator):
        super().__init__()
        self.generator = generator

    def forward(self, coarse: torch.Tensor, speaker: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.generator.refine(coarse, speaker, noise)


class GeneratorEval:
    """Eval-only, batch-1 rollout of the generator, derived from its modules: the speaker encoder over all
    windows, one window step and the refinement, each traced and frozen (`_trace`), with a Python loop over
    the windows. A change of the modules changes it with them. `RealmGenerator.fast()` keeps it current."""

    def __init__(self, generator: RealmGenerator):
        cfg, coarse = generator.cfg, generator.coarse
        dev = coarse.positions.device
        self.cfg, self.has_gate = cfg, cfg.gated_fusion
        self.encode = _trace(coarse.speaker, torch.zeros(2, cfg.context_frames, cfg.audio_dim, device=dev))
        self.step = _trace(_Step(coarse), torch.zeros(cfg.context_frames, cfg.width, device=dev),
                           torch.zeros(cfg.window, cfg.motion_dim, device=dev))
        self.refine = None if generator.refiner is None else _trace(
            _Refine(generator), torch.zeros(2, cfg.window, cfg.motion_dim, device=dev),
            torch.zeros(2, cfg.window, cfg.width, device=dev),
            torch.zeros(2, cfg.window, cfg.refine_channels, device=dev))

    def __call__(self, audio: torch.Tensor, history: torch.Tensor, noise: torch.Tensor | None):
        """Speaker features (P+K)W x F, history W x d_m and eps K x W x C (None without refinement) -> motion
        K x W x d_m, gate K x W (None without gated fusion), event-hazard logits K x W x n_events (None
        without the event sampler) and the last coarse window (the next history)."""
        windows = context_windows(audio[None], self.cfg)[0]
        speaker = self.encode(windows)
        motion, gates, hazards = [], [], []
        for window in speaker:
            history, gate, hazard = self.step(window, history)
            motion.append(history)
            gates.append(gate)
            hazards.append(hazard)
        coarse = torch.stack(motion)
        out = coarse if self.refine is None else self.refine(coarse, speaker[:, -self.cfg.window:], noise)
        return (out, torch.stack(gates) if self.has_gate else None,
                torch.stack(hazards) if self.cfg.event_sampler else None, coarse[-1])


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
