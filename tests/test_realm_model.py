"""REALM network: pose untouched by refinement, seeds, causal fusion mask, gate, ablation switches, size."""

import numpy as np
import pytest
import torch
from realm_tiny import TINY, one_thread  # noqa: F401 (one_thread: autouse fixture)
from torch.utils.flop_counter import FlopCounterMode

from policies.realm.checkpoint import Normalization
from policies.realm.inference import RealmPolicy
from policies.realm.model import RealmConfig, RealmGenerator, fusion_attention_bias
from policies.realm.size import forward_macs, model_size


def tiny(**kw) -> RealmConfig:
    return RealmConfig.for_preset("robot", **{**TINY, **kw})


def policy(cfg: RealmConfig) -> RealmPolicy:
    torch.manual_seed(0)
    model = RealmGenerator(cfg).eval()
    if model.refiner is not None:  # the output projection starts at zero: give it weights so noise shows
        torch.nn.init.normal_(model.refiner.output.weight, std=0.5)
    d = cfg.motion_dim
    norm = Normalization(torch.zeros(cfg.audio_dim), torch.ones(cfg.audio_dim), torch.full((d,), 0.3),
                         torch.full((d,), 0.1), torch.zeros(d), torch.ones(d))
    return RealmPolicy(model, norm, "robot", 30.0)


def features(t=40, seed=0):
    return np.random.default_rng(seed).standard_normal((t, 81)).astype(np.float32)


def test_refinement_leaves_pose_bitwise_and_seeds_change_expression_only():
    p = policy(tiny())
    a, b = p.generate(features(), 30.0, seed=1), p.generate(features(), 30.0, seed=2)
    assert np.array_equal(a.pose, b.pose)
    assert not np.allclose(a.expression, b.expression)
    again = p.generate(features(), 30.0, seed=1)
    assert np.array_equal(a.expression, again.expression) and np.array_equal(a.gate, again.gate)
    # and the pose is exactly the coarse pose (the network's own output, before refinement)
    m = p.model
    audio = torch.randn(2, (1 + 3) * 8, 81)  # one window of context, then 3 windows
    history = torch.randn(2, 8, m.cfg.motion_dim)
    with torch.no_grad():
        motion, coarse, _, _ = m(audio, history, torch.randn(m.noise_shape((2, 3))))
    d_x = m.cfg.expression_dim
    assert torch.equal(motion[..., d_x:], coarse[..., d_x:])
    assert not torch.equal(motion[..., :d_x], coarse[..., :d_x])


@pytest.mark.parametrize("context", [0, 1, 2])
def test_fusion_is_causal_in_the_speaker_memory(context):
    cfg = tiny(speaker_context_windows=context)
    fusion = RealmGenerator(cfg).coarse.fusion.eval()
    lead = context * cfg.window  # speaker rows before the window's first frame
    history, speaker = torch.randn(1, 8, 32), torch.randn(1, lead + 8, 32)
    for t in range(cfg.window - 1):
        changed = speaker.clone()
        changed[:, lead + t + 1:] += 5.0 * torch.randn_like(changed[:, lead + t + 1:])
        with torch.no_grad():
            c0, c1 = fusion.context(history, speaker), fusion.context(history, changed)
            (z0, g0, _), (z1, g1, _) = fusion(history, speaker), fusion(history, changed)
        assert torch.allclose(c0[:, :t + 1], c1[:, :t + 1], atol=1e-6)
        assert torch.allclose(z0[:, :t + 1], z1[:, :t + 1], atol=1e-6)
        assert torch.allclose(g0[:, :t + 1], g1[:, :t + 1], atol=1e-6)
        assert not torch.allclose(c0[:, t + 1:], c1[:, t + 1:], atol=1e-4)
    if context:  # the window's first frames attend to the audio before the window
        changed = speaker.clone()
        changed[:, :lead] += 5.0 * torch.randn_like(changed[:, :lead])
        with torch.no_grad():
            assert not torch.allclose(fusion.context(history, speaker)[:, 0], fusion.context(history, changed)[:, 0],
                                      atol=1e-4)


@pytest.mark.parametrize("causal", [True, False])
def test_the_causal_generator_sees_no_later_audio(causal):
    """Every stage (speaker encoder, fusion, decoder, refinement, event hazards): with `causal`, output
    rows <= t of a window are bitwise unchanged when the audio after t changes; without it they move."""
    p = policy(tiny(causal=causal))
    m, w = p.model, p.cfg.window
    for head in (m.coarse.decoder.expression_head, m.coarse.decoder.pose_head, m.coarse.decoder.event_head):
        torch.nn.init.normal_(head.weight, std=0.3)
    audio, history = torch.randn(2 * w, 81), torch.randn(w, m.cfg.motion_dim)
    noise = torch.randn(1, w, m.cfg.refine_channels)
    for t in (0, 3, w - 2):
        changed = audio.clone()
        changed[w + t + 1:] += 5.0 * torch.randn_like(changed[w + t + 1:])
        with torch.no_grad():
            (m0, g0, h0, _), (m1, g1, h1, _) = m.fast()(audio, history, noise), m.fast()(changed, history, noise)
        same = [torch.equal(a[0, :t + 1], b[0, :t + 1]) for a, b in ((m0, m1), (g0, g1), (h0, h1))]
        assert all(same) if causal else not any(same[:1]), (t, same)
        assert not torch.allclose(m0[0, t + 1:], m1[0, t + 1:])


@pytest.mark.parametrize("context", [0, 1])
def test_shifted_alibi_bias_and_its_switch(context):
    cfg = tiny(speaker_context_windows=context)
    bias = fusion_attention_bias(cfg)
    assert bias.shape == (cfg.heads, cfg.window, (context + 1) * cfg.window)
    for h, m in enumerate(cfg.alibi_slopes):
        for i in range(cfg.window):
            for jj in range(bias.shape[2]):
                j = jj - context * cfg.window  # speaker frame relative to the window's first
                want = float("-inf") if j > i else -m * abs((i - j) - cfg.delay_frames)
                assert bias[h, i, jj].item() == pytest.approx(want)
    off = fusion_attention_bias(tiny(shifted_attention=False, speaker_context_windows=context))
    assert torch.equal(torch.isinf(off), torch.isinf(bias)) and (off[~torch.isinf(off)] == 0).all()
    # tau = 0 is a distance bias, not "off"
    zero_tau = fusion_attention_bias(tiny(delay_frames=0, speaker_context_windows=context))
    assert not torch.equal(zero_tau, off)


def test_gate_in_unit_interval_even_for_extreme_inputs():
    fusion = RealmGenerator(tiny()).coarse.fusion.eval()
    with torch.no_grad():
        _, g, _ = fusion(1e3 * torch.randn(4, 8, 32), 1e3 * torch.randn(4, 16, 32))
    assert g.shape == (4, 8) and torch.isfinite(g).all() and (g >= 0).all() and (g <= 1).all()


def test_gated_fusion_off_removes_the_gate_from_the_graph():
    m = RealmGenerator(tiny(gated_fusion=False)).eval()
    assert m.coarse.fusion.gate is None
    assert not any("gate" in name for name in m.state_dict())
    history, speaker = torch.randn(1, 8, 32), torch.randn(1, 16, 32)
    with torch.no_grad():
        z, g, _ = m.coarse.fusion(history, speaker)
        c = m.coarse.fusion.context(history, speaker)
    assert g is None and torch.equal(z, torch.cat([history, c], dim=-1))
    assert policy(tiny(gated_fusion=False)).generate(features(), 30.0).gate is None


def test_refinement_off_and_unmodulated_noise():
    p = policy(tiny(refinement=False, event_sampler=False))
    assert p.model.refiner is None
    a, b = p.generate(features(), 30.0, seed=1), p.generate(features(), 30.0, seed=2)
    assert np.array_equal(a.expression, b.expression)
    r = RealmGenerator(tiny(modulated_noise=False)).refiner
    assert r.modulator is None
    g1, b1 = r.modulation(torch.randn(2, 8, 32))
    g2, b2 = r.modulation(torch.randn(2, 8, 32))
    assert torch.equal(g1, g2) and torch.equal(b1, b2)  # constants, not functions of the audio


SWITCHES = [None, "gated_fusion", "refinement", "shifted_attention", "event_sampler", ("rest_pull", 0.0),
            ("decoder_queries", "learned"), ("speaker_context_windows", 0), ("speaker_context_windows", 2),
            "modulated_noise"]


@pytest.mark.parametrize("switch", SWITCHES)
def test_fast_generator_is_the_modules_traced(switch):
    """The fast path computes what the modules compute, window after window, to float rounding, for every
    switch: it is derived from them, so there is no second copy of the network to keep in step."""
    name, value = (switch, False) if isinstance(switch, str) else (switch or (None, None))
    cfg = tiny(**({name: value} if name else {}))
    torch.manual_seed(0)
    g = RealmGenerator(cfg).eval()
    for p in g.parameters():  # zero-initialised heads and biases would hide differences
        torch.nn.init.normal_(p, std=0.3)
    k = 3  # windows (the graphs were traced on 2)
    audio = torch.randn(cfg.context_frames - cfg.window + k * cfg.window, cfg.audio_dim)
    history = torch.randn(8, cfg.motion_dim)
    noise = None if g.refiner is None else torch.randn(k, 8, cfg.refine_channels)
    with torch.no_grad():
        motion, gate, hazards, last = g.fast()(audio, history, noise)
        ref, coarse, ref_gate, ref_hazards = g(audio[None], history[None], None if noise is None else noise[None])
        assert torch.allclose(motion, ref[0], atol=1e-5) and torch.allclose(last, coarse[0, -1], atol=1e-5)
        for fast_out, module_out in ((gate, ref_gate), (hazards, ref_hazards)):
            assert (fast_out is None) == (module_out is None)
            assert fast_out is None or torch.allclose(fast_out, module_out[0], atol=1e-5)
        if g.refiner is not None:
            assert torch.equal(motion[..., cfg.expression_dim:], coarse[0, ..., cfg.expression_dim:])
    fast = g.fast()
    assert g.fast() is fast  # cached while the weights stay
    with torch.no_grad():
        g.coarse.decoder.pose_head.bias.add_(1.0)
    assert g.fast() is not fast
    with torch.no_grad():
        assert torch.allclose(g.fast()(audio, history, noise)[0], g(audio[None], history[None],
                                                                    None if noise is None else noise[None])[0][0],
                              atol=1e-5)


def test_vico_size_within_3_percent_of_paper_and_macs_match_flop_counter():
    report = model_size(RealmConfig.for_preset("vico"))
    assert abs(report["generator_parameters"] / 1.50e6 - 1) < 0.03
    assert report["discriminator_parameters"] > 0
    assert report["forward_flops"] == 2 * report["forward_macs"]
    # cross-check the Linear / Conv1d part against torch's counter (which skips the LSTM)
    cfg = tiny()
    m = RealmGenerator(cfg).eval()
    audio, history = torch.randn(1, cfg.context_frames, 81), torch.randn(1, 8, cfg.motion_dim)
    macs = forward_macs(m, lambda: m(audio, history))
    dense = sum(v for k, v in macs.items() if isinstance(m.get_submodule(k), (torch.nn.Linear, torch.nn.Conv1d)))
    lstm_macs = macs["coarse.decoder.lstm"]
    assert lstm_macs == 8 * 4 * 32 * (32 + 32)
    with FlopCounterMode(display=False) as counter:
        m(audio, history)
    counts = {str(k): v for k, v in counter.get_flop_counts()["Global"].items()}
    assert counts["aten.convolution"] + counts.get("aten.mm", 0) + counts.get("aten.addmm", 0) == 2 * dense


def test_model_info_refuses_bad_configs_in_one_line(tmp_path, capsys):
    """model-info: a config that is not an object of fields, or whose fields are out of range, is exit 2."""
    from realm_sim import cli
    cases = {"list.json": "[1, 2]", "heads.json": '{"heads": 3}', "type.json": '{"width": "big"}',
             "nested.json": '{"train": {}, "model": {"decoder_layers": 0}}', "huge.json": '{"width": 4000000}',
             "dims.json": '{"audio_dim": 100000000}'}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        assert cli.main(["model-info", "--preset", "robot", "--config", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and name in err, err
    (tmp_path / "run.json").write_text('{"train": {}, "model": {"decoder_ff": 64}}')  # a run's config.json
    assert cli.main(["model-info", "--preset", "robot", "--config", str(tmp_path / "run.json")]) == 0
