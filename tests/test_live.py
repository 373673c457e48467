"""`realm-sim live`: streaming against the offline path, an injected stall, stdin PCM, bad input, the live view."""

from __future__ import annotations

import json
import math
import os
import socket
import threading
import time

import numpy as np
import pytest
import torch

from realm_sim import constants
from realm_sim.apps import live
from realm_sim.audio import audio_features, load_wav, save_wav
from realm_sim.cli import main
from realm_sim.errors import InputError
from realm_sim.spec import load_spec
from realm_sim.twin.runlog import count_violations, load_commands

SECONDS = 4.0
FPS = 30.0


def _checkpoint(path, samples, rate, audio_dim=None, preset="robot", refine_std=0.0):
    """A randomly initialised REALM checkpoint whose output moves smoothly (a listener's slow drift).

    The output heads start at zero (the model would hold the neutral face), so they get small random
    weights (the refinement's with `refine_std`); normalisation from the test audio's own features."""
    from policies.realm.checkpoint import (
        Normalization,
        generator_payload,
        save_checkpoint,
    )
    from policies.realm.model import RealmConfig, RealmGenerator

    torch.manual_seed(0)
    overrides = {} if audio_dim is None else {"audio_dim": audio_dim}
    cfg = RealmConfig.for_preset(preset, **overrides)
    model = RealmGenerator(cfg).eval()
    with torch.no_grad():
        for head in (model.coarse.decoder.expression_head, model.coarse.decoder.pose_head):
            head.weight.normal_(0.0, 0.05)
        model.coarse.decoder.queries.normal_(0.0, 0.02)
        model.refiner.output.weight.normal_(0.0, refine_std)
    features = torch.from_numpy(audio_features(samples, rate, FPS))
    if cfg.audio_dim != features.shape[1]:
        features = torch.zeros(2, cfg.audio_dim)
    d_x, d = cfg.expression_dim, cfg.motion_dim
    mean = torch.cat([torch.full((d_x,), 0.15), torch.zeros(d - d_x)])
    std = torch.cat([torch.full((d_x,), 0.1), torch.full((d - d_x,), 0.05)])
    norm = Normalization(features.mean(0), features.std(0) + 1e-3, mean, std, torch.zeros(d), torch.ones(d))
    names = list(constants.ARKIT_BLENDSHAPES) if preset == "robot" else [f"exp{i}" for i in range(d_x)]
    save_checkpoint(path, generator_payload(model, norm, preset, FPS, names))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("live")
    samples, rate = load_wav(constants.ASSETS_DIR / "example_speech.wav")
    samples = samples[: int(SECONDS * rate)]
    save_wav(root / "speech.wav", samples, rate)
    samples, rate = load_wav(root / "speech.wav")  # as 16-bit PCM, like every source sees it
    return {"root": root, "wav": root / "speech.wav", "samples": samples, "rate": rate,
            "ckpt": _checkpoint(root / "realm.pt", samples, rate)}


@pytest.fixture(scope="module")
def fast_run(files):
    out = files["root"] / "fast"
    assert main(["live", "--audio", str(files["wav"]), "--checkpoint", str(files["ckpt"]), "--out", str(out),
                 "--as-fast-as-possible"]) == 0
    return out


def _policy(files):
    from policies.realm.inference import RealmPolicy

    return RealmPolicy.load(files["ckpt"])


def test_live_as_fast_as_possible_matches_the_offline_path(files, fast_run):
    from realm_sim.grounding import ground
    from realm_sim.motion import load_motion_npz

    spec = load_spec()
    for name in ("commands.npz", "tracking.csv", "summary.json", "motion.npz", "latency.json"):
        assert (fast_run / name).is_file(), name
    summary = json.loads((fast_run / "summary.json").read_text())
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0  # runlog's own count
    commands = load_commands(fast_run / "commands.npz", spec)  # refuses anything out of range

    policy = _policy(files)
    offline_motion = policy.generate(audio_features(files["samples"], files["rate"], FPS), FPS, seed=0)
    offline = ground(offline_motion, spec)
    frames = math.floor(SECONDS * FPS)
    assert offline.command.shape == commands.shape == (frames * 10, len(spec))  # same length

    # Offline equals live: the causal model's frames, made frame by frame as their audio came in, are the
    # offline rollout's (to float rounding), every frame of the clip.
    motion = load_motion_npz(fast_run / "motion.npz")
    assert policy.cfg.causal and motion.frames == frames
    np.testing.assert_allclose(motion.blendshapes, offline_motion.blendshapes, atol=1e-5)
    np.testing.assert_allclose(motion.head, offline_motion.head, atol=1e-5)

    # Close once past the calibration second: causal vs centred Savitzky–Golay (the causal fit ends at the
    # newest frame, so it lags and overshoots a little where the centred one interpolates), and the online
    # reference (a running mean until frame N, then the mean of N causally smoothed frames).
    span = spec.vector("q_max") - spec.vector("q_min")
    # the live command runs one frame (10 ticks) behind the offline one (realm_sim.apps.live: playout schedule)
    error = np.abs(commands[10:] - offline.command[:-10])[30 * 10:] / span
    assert error.max() < 0.03, (error.max(), spec.names[int(error.max(axis=0).argmax())])
    assert np.sqrt((error ** 2).mean(axis=0)).max() < 0.01
    assert (np.ptp(offline.command, axis=0) / span).max() > 0.1  # the comparison is not of a still face

    latency = json.loads((fast_run / "latency.json").read_text())
    assert latency["mode"] == "as-fast-as-possible" and latency["clock"] == "virtual"
    assert latency["frames"] == frames and latency["deadline_misses"] == 0 and latency["late_frames_dropped"] == 0
    assert latency["model_latency_s"] == pytest.approx(1.5 / FPS, abs=1 / files["rate"])
    assert latency["faults"] == []
    # On the virtual clock the latency is the schedule's: frame k's first tick is at k / fps + look-ahead +
    # margin; its first sample came with a chunk that ended up to one chunk (20 ms) after the frame's start.
    delay = latency["model_latency_s"] + latency["margin_s"]
    a2c = latency["audio_to_command_s"]
    assert a2c["count"] == frames and delay - 0.02 - 1e-9 <= a2c["median"] <= a2c["p99"] <= a2c["max"] <= delay + 1e-9
    assert len(latency["per_frame"]["audio_to_command_s"]) == frames
    assert 0 < latency["compute_s"]["mean"] < 1.0 and latency["machine"]["cpus"] >= 1


def _run(files, source, config=None, clock=None):
    return live.run_live(_policy(files), source, load_spec(), clock or live.VirtualClock(), config or live.LiveConfig())


def _safe_and_recovered(result, from_s: float):
    """Nothing outside the range or rate limits, and every frame from `from_s` on played on time."""
    spec = load_spec()
    violations = count_violations(result.sim.command, spec, 300.0, start=spec.vector("q0"))
    assert (violations.limit, violations.rate) == (0, 0), violations.first
    assert result.guard_count == 0
    per = result.latency["per_frame"]
    after = [k for k in per["frame"] if k / FPS >= from_s]
    assert after and all(per["first_tick_s"][k] is not None for k in after), "the stream did not recover"
    delay = result.latency["playout_delay_s"]
    assert all(per["audio_to_command_s"][k] <= delay + 1e-6 for k in after)  # none played late


def _faults(result, kind):
    return [f for f in result.latency["faults"] if f["kind"] == kind]


def test_a_stalled_chunk_becomes_held_targets_and_counted_misses(files, tmp_path):
    from realm_sim.twin import Twin

    spec = load_spec()
    config = live.LiveConfig()
    delay_at, delay_s = 100, 0.41  # chunk 100 (audio 2.00-2.02 s) arrives 410 ms late: ~12 frame deadlines
    source = live.WavSource(files["samples"], files["rate"], config.chunk_s, delays_s={delay_at: delay_s})
    result = _run(files, source, config)
    lat = result.latency
    missed = lat["missed_frames"]
    assert len(missed) >= 10 and missed == list(range(missed[0], missed[0] + len(missed)))
    assert 1.9 <= missed[0] / FPS <= 2.1
    # The audio held back came in a burst: its frames were made, but too late for their slots, and skipped.
    assert lat["frames_skipped"] + lat["late_frames_dropped"] >= len(missed) - 2
    assert all(lat["per_frame"]["first_tick_s"][k] is None for k in missed)
    [stall] = _faults(result, "input_stall")
    assert stall["duration_s"] == pytest.approx(delay_s + 0.02, abs=0.021) and 1.9 < stall["time_s"] < 2.1
    assert _faults(result, "deadline_miss")[0]["frames"] == len(missed)

    # Held: in the first missed slot the target comes to rest (where a jerk-limited stop from its last state
    # ends), then stays there, and the command comes to rest there too.
    first = lat["per_frame"]["first_tick_s"][missed[0] - 1]
    start = int(round((first - lat["per_frame"]["first_tick_s"][0]) * 300)) + 10
    held = result.target[start + 10:start + 10 * len(missed)]
    assert np.array_equal(held, np.repeat(held[:1], len(held), axis=0))
    velocity = np.abs(np.diff(result.sim.command[start - 1:start + 10 * len(missed)], axis=0)) * 300
    assert (velocity[-1] <= 0.05 * spec.vector("v_max") + 1e-9).all()
    assert (velocity[-1] <= velocity[0] + 1e-9).all()
    _safe_and_recovered(result, 2.6)
    summary = live.write_live_run(tmp_path, result, spec, Twin(spec).force_limit(), source="stalled")
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0
    assert json.loads((tmp_path / "latency.json").read_text())["deadline_misses"] == len(missed)


class ListSource:
    """Chunks with given arrival times (a scripted input for fault tests)."""

    def __init__(self, chunks, sample_rate_hz, name="scripted"):
        self.chunks, self.sample_rate_hz, self.name = list(chunks), sample_rate_hz, name
        self.chunk_samples = len(self.chunks[0].samples)

    @property
    def exhausted(self):
        return not self.chunks

    def poll(self, now_s):
        out = []
        while self.chunks and self.chunks[0].available_s <= now_s:
            out.append(self.chunks.pop(0))
        return out

    def close(self):
        pass


def _chunks(files, edit=None):
    """The clip's 20 ms chunks, arriving at their audio time; `edit(i, chunk)` -> list of chunks in its place."""
    samples, rate = files["samples"], files["rate"]
    n = live.chunk_samples(live.CHUNK_S, rate)
    out = []
    for i in range(0, len(samples) // n):
        chunk = live.Chunk(samples[i * n:(i + 1) * n].copy(), (i + 1) * n / rate)
        out.extend(edit(i, chunk) if edit else [chunk])
    return out


def test_faults_an_audio_gap_a_duplicate_and_bad_samples(files):
    # 0.5 s of audio lost (1.5-2.0 s): nothing arrives, then the stream goes on with later audio.
    gap = _run(files, ListSource([c for c in _chunks(files) if not 1.5 < c.available_s <= 2.0], files["rate"]))
    [stall] = _faults(gap, "input_stall")
    assert stall["duration_s"] == pytest.approx(0.52, abs=0.021) and stall["time_s"] == pytest.approx(1.5, abs=0.03)
    assert gap.latency["deadline_misses"] >= 10
    _safe_and_recovered(gap, 2.2)

    # A chunk delivered twice (at 1.0 s): dropped as a duplicate, and nothing else changes.
    twice = _run(files, ListSource(_chunks(files, lambda i, c: [c, live.Chunk(c.samples.copy(), c.available_s)]
                                           if i == 50 else [c]), files["rate"]))
    [dup] = _faults(twice, "duplicate_chunk")
    assert dup["time_s"] == pytest.approx(1.02, abs=0.01)
    plain = _run(files, ListSource(_chunks(files), files["rate"]))
    np.testing.assert_array_equal(twice.sim.command, plain.sim.command)

    # NaN and inf samples (at 1.0-1.1 s): zeroed, the frames that read them are not played (the robot eases
    # to rest), and the stream goes on.
    def poison(i, chunk):
        if 50 <= i < 55:
            chunk.samples[::7] = np.nan
            chunk.samples[3::11] = np.inf
        return [chunk]

    bad = _run(files, ListSource(_chunks(files, poison), files["rate"]))
    [fault, *more] = _faults(bad, "non_finite_samples")
    assert len(more) == 4 and fault["time_s"] == pytest.approx(1.02, abs=0.01)
    missed = bad.latency["missed_frames"]
    assert missed and 0.95 <= missed[0] / FPS and missed[-1] / FPS <= 1.25
    _safe_and_recovered(bad, 1.3)


def test_faults_a_model_step_that_overruns_its_deadline(files, monkeypatch):
    from policies.realm.inference import RealmStream

    clock = live.VirtualClock()
    push = RealmStream.push

    def slow_push(self, samples):  # the step that completes 2.0 s of audio takes 300 ms
        out = push(self, samples)
        if self.received - len(samples) < 2.0 * self.sr <= self.received:
            clock.sleep_until(clock.now() + 0.3)
        return out

    monkeypatch.setattr(RealmStream, "push", slow_push)
    result = _run(files, live.WavSource(files["samples"], files["rate"]), clock=clock)
    misses = _faults(result, "deadline_miss")
    assert misses and 1.9 < misses[0]["time_s"] < 2.2 and result.latency["deadline_misses"] >= 5
    _safe_and_recovered(result, 2.5)


def test_the_live_chain_is_causal(files, tmp_path):
    """Changing the audio after time t changes no frame whose feature support ends by t, and no command
    before the first servo tick of the first frame that could see it: features, model (the refinement's
    output switched on), events, grounding and the limiter."""
    from policies.realm.inference import RealmPolicy
    from realm_sim.audio import support_end

    rate = files["rate"]
    policy = RealmPolicy.load(_checkpoint(tmp_path / "refined.pt", files["samples"], rate, refine_std=0.02))
    t_s = 2.0
    changed = files["samples"].copy()
    cut = int(t_s * rate)
    changed[cut:] = np.random.default_rng(3).uniform(-0.5, 0.5, len(changed) - cut).astype(np.float32)
    spec = load_spec()
    a, b = (live.run_live(policy, live.WavSource(x, rate), spec, live.VirtualClock(), live.LiveConfig())
            for x in (files["samples"], changed))
    first_changed = next(k for k in range(10**6) if support_end(k, rate, FPS) > cut)
    assert first_changed == pytest.approx(t_s * FPS - 1, abs=1)
    for field in ("expression", "pose"):
        x, y = getattr(a.motion, field), getattr(b.motion, field)
        assert np.array_equal(x[:first_changed], y[:first_changed])
        assert not np.allclose(x[first_changed:], y[first_changed:])  # the change does reach the output
    tick = int(round((a.latency["per_frame"]["first_tick_s"][first_changed]
                      - a.latency["per_frame"]["first_tick_s"][0]) * 300))
    assert np.array_equal(a.sim.command[:tick], b.sim.command[:tick])
    assert not np.array_equal(a.sim.command, b.sim.command)


def test_a_stall_longer_than_the_timeout_ends_the_run_cleanly(files, tmp_path):
    spec = load_spec()
    config = live.LiveConfig(stall_timeout_s=0.5)
    samples = files["samples"][: int(2.5 * files["rate"])]
    source = live.WavSource(samples, files["rate"], config.chunk_s, delays_s={50: 5.0})  # stops at 1.0 s
    result = live.run_live(_policy(files), source, spec, live.VirtualClock(), config)
    assert result.ended.startswith("input stalled")
    assert 0 < result.frames < math.floor(2.5 * FPS) and result.sim.ticks >= 10 * result.frames
    assert result.latency["deadline_misses"] > 0
    violations = count_violations(result.sim.command, spec, 300.0, start=spec.vector("q0"))
    assert (violations.limit, violations.rate) == (0, 0)


def _pipe(data: bytes):
    """A readable binary pipe fed with `data` by a thread."""
    read_fd, write_fd = os.pipe()

    def feed():
        try:
            with os.fdopen(write_fd, "wb") as w:
                w.write(data)
        except BrokenPipeError:  # the reader refused the stream and closed it
            pass

    threading.Thread(target=feed, daemon=True).start()
    return os.fdopen(read_fd, "rb")


def test_stdin_pcm_with_a_matching_wav_header_gives_the_wav_runs_commands(files, fast_run):
    spec = load_spec()
    clock = live.VirtualClock()
    with _pipe(files["wav"].read_bytes()) as stream:
        source = live.PcmSource(stream, files["rate"], clock, paced_by_arrival=False)
        result = live.run_live(_policy(files), source, spec, clock, live.LiveConfig())
    np.testing.assert_array_equal(result.sim.command, load_commands(fast_run / "commands.npz", spec))


def test_raw_stdin_pcm_runs_and_bad_pcm_is_refused(files, tmp_path):
    spec = load_spec()
    pcm = np.round(files["samples"][: int(1.0 * files["rate"])] * 32768).clip(-32768, 32767).astype("<i2")
    clock = live.VirtualClock()
    with _pipe(pcm.tobytes() + b"\x01") as stream:  # a trailing half sample is dropped
        result = live.run_live(_policy(files), live.PcmSource(stream, files["rate"], clock, paced_by_arrival=False),
                               spec, clock, live.LiveConfig())
    assert result.frames == 30 and result.latency["deadline_misses"] == 0

    with _pipe(files["wav"].read_bytes()) as stream:  # a WAV header whose rate is not the flag's
        with pytest.raises(InputError, match="WAV header at 16000 Hz, but --stdin-pcm says 48000 Hz"):
            live.run_live(_policy(files), live.PcmSource(stream, 48000, clock, paced_by_arrival=False),
                          spec, clock, live.LiveConfig())
    with _pipe(b"") as stream:
        with pytest.raises(InputError, match="no audio arrived"):
            live.run_live(_policy(files), live.PcmSource(stream, 16000, clock, paced_by_arrival=False),
                          spec, clock, live.LiveConfig())
    with pytest.raises(InputError, match="outside"):
        live.PcmSource(_pipe(b""), 100, clock)
    for margin_s in (-1.0, 1e9, float("nan")):
        with pytest.raises(InputError, match="margin: must be 0 to 10 s"):
            live.LiveConfig(margin_s=margin_s).check()
    for chunk_s in (float("nan"), float("inf"), 0.0, 2.0, 1e-6):
        with pytest.raises(InputError, match="must be between one sample and 1000 ms"):
            live.chunk_samples(chunk_s, 16000)


def test_checkpoints_without_a_streaming_mode_are_refused(files, tmp_path, capsys):
    wav2vec = _checkpoint(tmp_path / "wav2vec.pt", files["samples"], files["rate"], audio_dim=768)
    vico = _checkpoint(tmp_path / "vico.pt", files["samples"], files["rate"], preset="vico")
    cases = [(wav2vec, "no streaming mode"), (vico, "preset vico"), (tmp_path / "none.pt", "checkpoint not found")]
    for checkpoint, message in cases:
        out = tmp_path / "out"
        assert main(["live", "--audio", str(files["wav"]), "--checkpoint", str(checkpoint), "--out", str(out),
                     "--as-fast-as-possible"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
        assert not out.exists()
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    assert main(["live", "--audio", str(files["wav"]), "--checkpoint", str(files["ckpt"]), "--out", str(existing)]) == 2
    assert "--overwrite" in capsys.readouterr().err and (existing / "keep.txt").read_text() == "mine"


def test_realtime_run_is_paced_by_the_wall_clock(files, tmp_path):
    spec = load_spec()
    seconds = 1.5
    source = live.WavSource(files["samples"][: int(seconds * files["rate"])], files["rate"])
    started = time.perf_counter()
    result = live.run_live(_policy(files), source, spec, live.RealClock(), live.LiveConfig())
    wall = time.perf_counter() - started
    lat = result.latency
    assert lat["mode"] == "realtime" and lat["clock"] == "wall" and result.frames == 45
    # The last frame plays at 45/30 s + the built-in delay + margin, on the wall clock.
    assert wall >= seconds + lat["model_latency_s"] + lat["margin_s"] - 0.05
    a2c = lat["audio_to_command_s"]
    assert a2c["count"] + lat["deadline_misses"] == 45 and a2c["median"] > 0
    violations = count_violations(result.sim.command, spec, 300.0, start=spec.vector("q0"))
    assert (violations.limit, violations.rate) == (0, 0)


def test_microphone_path_catches_up_a_backlog_and_a_stall_through_a_pipe(files):
    """A writer paces speech into a pipe in real time from before the run starts (what arrives while the
    model loads queues up) and stops for 1 s after 4 s of speech; the run skips the backlog and places its
    schedule afresh after the stall: no frame plays late against the moment its audio reached the process."""
    spec = load_spec()
    samples, rate = load_wav(constants.ASSETS_DIR / "example_speech.wav")
    pcm = np.round(samples[: 7 * rate] * 32768).clip(-32768, 32767).astype("<i2")
    n = rate // 50  # 20 ms writes
    clock = live.RealClock()
    read_fd, write_fd = os.pipe()

    def writer():
        with os.fdopen(write_fd, "wb", buffering=0) as w:
            for i in range(0, len(pcm), n):
                clock.sleep_until(i / rate + (1.0 if i >= 4 * rate else 0.0))
                w.write(pcm[i:i + n].tobytes())

    threading.Thread(target=writer, daemon=True).start()
    time.sleep(0.5)  # the model loading: the first half second queues up in the pipe
    with os.fdopen(read_fd, "rb") as stream:
        source = live.PcmSource(stream, rate, clock, paced_by_arrival=True)
        result = live.run_live(_policy(files), source, spec, clock, live.LiveConfig())
    lat = result.latency
    per = lat["per_frame"]
    played = [k for k in per["frame"] if per["first_tick_s"][k] is not None]
    assert min(played) / FPS >= 0.4 and lat["frames_skipped"] >= 12  # the backlog was skipped
    slack = 0.25  # scheduling noise of a loaded test machine; the figure itself is a benchmark
    assert max(per["audio_to_command_s"][k] for k in played) <= lat["playout_delay_s"] + slack  # none late
    assert any(abs(f["duration_s"] - 1.0) <= slack and abs(f["time_s"] - 4.0) <= slack
               for f in _faults(result, "input_stall"))
    after = [k for k in played if k / FPS >= 4.5]
    assert len(after) >= 0.9 * 2.5 * FPS  # it plays on after the stall
    violations = count_violations(result.sim.command, spec, 300.0, start=spec.vector("q0"))
    assert (violations.limit, violations.rate) == (0, 0)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) listening on `port`."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if os.path.exists(table):
            for line in open(table).read().splitlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    found.add(address)
    return found


def test_rerun_view_serves_on_loopback_only_and_stops(files):
    from realm_sim.twin import Twin

    port = _free_port()
    view = live.LiveView(Twin(load_spec()), port, size=(64, 48))
    try:
        deadline = time.monotonic() + 5
        while not _listening_addresses(port) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else
        with socket.create_connection(("127.0.0.1", port), timeout=2):
            pass
        view.frame(0.0)
        view.status(0.0, 0.05, 0)
        with pytest.raises(InputError, match="cannot serve"):
            live.LiveView(Twin(load_spec()), port)
    finally:
        view.close()
    deadline = time.monotonic() + 5
    while _listening_addresses(port) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _listening_addresses(port)


def test_live_run_with_the_view(files, tmp_path):
    spec = load_spec()
    source = live.WavSource(files["samples"][: int(1.0 * files["rate"])], files["rate"])
    result = live.run_live(_policy(files), source, spec, live.VirtualClock(), live.LiveConfig(),
                           view_port=_free_port(), view_size=(64, 48))
    assert result.frames == 30 and result.latency["video_frames_rendered"] == 30
