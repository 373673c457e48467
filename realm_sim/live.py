"""Live: speech arriving in chunks drives the listening twin in real time, with a watchdog and latency accounting.

The loop runs at the servo rate on a clock (`RealClock` for real time, `VirtualClock` to run as fast as
possible, deterministically). Each servo tick it takes the audio chunks that have arrived, pushes them
into the streaming model (`RealmStream`), and turns every frame the model releases into a target:
retarget -> causal Savitzky–Golay -> online calibration (`calibration.OnlineReference`). At every
frame boundary the `Limiter` gets one frame's target and returns that frame's ticks; each tick the
twin is commanded and stepped.

Playout schedule: frame k is due at the servo tick at  origin + k / fps + model latency + margin,
where origin is the audio clock's zero (the start of the first chunk) and the model latency is
`RealmStream.latency_s` ((W + 1) / fps). Servo tick n of the run is at origin + model latency + margin
+ n / servo_hz, so frame k's ticks are n = k * ticks_per_frame ... (k + 1) * ticks_per_frame - 1. In
that slot the Limiter's target runs from frame k-1's state to frame k's (offline, where the next frame
is known, frame k's slot runs from frame k's state to frame k+1's): the live command is one frame
(33 ms at 30 fps) behind the offline one. Watchdog: a frame not ready when its slot starts is a deadline
miss; the slot brings the target to rest where a jerk-limited stop from its last state ends
(`Limiter.rest_state`) and holds it there, so the command decelerates within its limits and never turns
back, and the frame, when it comes, is dropped (the schedule never slips, so the face
stays a fixed delay behind the speech). Dropped frames still go through the smoother and calibration,
so that the filters see every frame. A servo tick run late (the loop was busy) is counted apart.

End of input: the stream is padded with silence to (T + W) / fps (at most W frames), paced like audio, so that every
frame of the clip (T = floor(duration x fps)) is released and played on schedule. An input that
delivers nothing for `stall_timeout_s` ends the run where it is (the frames not yet produced are
not played); Ctrl-C ends it the same way. Either way the run folder is written.

Latency (latency.json): per frame, from the moment the audio chunk that released it was complete to
the first servo tick that used it (clock time: wall time in real time). The model's built-in delay
(audio of frame k to its release) is stated separately.
"""

from __future__ import annotations

import json
import math
import os
import queue
import struct
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import BinaryIO

import numpy as np

from realm_sim import calibration, retarget, runlog
from realm_sim.atomic import atomic_path
from realm_sim.audio import MAX_SAMPLE_RATE_HZ, MIN_SAMPLE_RATE_HZ
from realm_sim.errors import InputError
from realm_sim.limiter import Limiter
from realm_sim.motion import FaceMotion
from realm_sim.sim import SimResult, SimulationError
from realm_sim.smoothing import CausalSavgol
from realm_sim.spec import ChannelSpec

LATENCY_FILE = "latency.json"
CHUNK_S = 0.02  # default audio chunk
MARGIN_S = 0.06  # default playout margin beyond the model's built-in delay
MAX_MARGIN_S = 10.0  # a larger margin is a recording, not a live run
STALL_TIMEOUT_S = 2.0  # no audio for this long ends the run
KEY_CHANNELS = ("jaw_pitch", "eyelid_upper_left", "head_pitch", "head_yaw", "lip_corner_raise_left")
PCM_RATES_HZ = (MIN_SAMPLE_RATE_HZ, MAX_SAMPLE_RATE_HZ)  # accepted --stdin-pcm rates


# --- clocks ------------------------------------------------------------------------------------------

class RealClock:
    """Wall time (time.perf_counter) in seconds since construction; `sleep_until` really sleeps."""

    name = "wall"

    def __init__(self):
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep_until(self, t_s: float) -> None:
        delay = t_s - self.now()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """Simulated time: `sleep_until` jumps there at once, so a run is as fast as the CPU and deterministic."""

    name = "virtual"

    def __init__(self):
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def sleep_until(self, t_s: float) -> None:
        self._t = max(self._t, float(t_s))


# --- audio sources -----------------------------------------------------------------------------------

@dataclass
class Chunk:
    """Mono float samples and the clock time at which the chunk was complete (its last sample in)."""

    samples: np.ndarray
    available_s: float


class WavSource:
    """Audio in memory delivered in chunks at its real rate: chunk i (samples [i n, (i + 1) n)) is complete
    at (i + 1) n / rate on the clock. `delays_s` {chunk index: seconds} holds a chunk back (a stalled
    input); the chunks after it come no earlier than it does, as from a buffered stream."""

    def __init__(self, samples: np.ndarray, sample_rate_hz: int, chunk_s: float = CHUNK_S,
                 delays_s: dict[int, float] | None = None, name: str = "audio"):
        self.samples = np.asarray(samples, dtype=np.float32).reshape(-1)
        self.sample_rate_hz, self.name = int(sample_rate_hz), name
        self.chunk_samples = chunk_samples(chunk_s, self.sample_rate_hz)
        ends = np.minimum(np.arange(1, -(-len(self.samples) // self.chunk_samples) + 1) * self.chunk_samples,
                          len(self.samples))
        available = ends / self.sample_rate_hz
        for i, delay in (delays_s or {}).items():
            available[int(i)] += float(delay)
        self._available = np.maximum.accumulate(available)
        self._next = 0

    @classmethod
    def from_file(cls, path: str | os.PathLike, chunk_s: float = CHUNK_S) -> "WavSource":
        from realm_sim.audio import load_audio

        samples, rate = load_audio(path)
        return cls(samples, rate, chunk_s, name=str(path))

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self._available)

    def poll(self, now_s: float) -> list[Chunk]:
        out = []
        while not self.exhausted and self._available[self._next] <= now_s:
            i = self._next
            out.append(Chunk(self.samples[i * self.chunk_samples:(i + 1) * self.chunk_samples],
                             float(self._available[i])))
            self._next += 1
        return out

    def close(self) -> None:
        pass


class PcmSource:
    """Raw signed 16-bit little-endian mono PCM from a binary stream (standard input), read by a thread.

    With `paced_by_arrival` (real time) a chunk is complete when its last byte was read (clock time);
    otherwise (as fast as possible) at its position in the stream, (samples so far) / rate, and the
    loop waits for it in real time for at most `stall_timeout_s`. Raw PCM carries no rate, so a wrong
    RATE cannot be told from the samples; a stream that starts with a RIFF/WAVE header is checked
    against RATE (and must be 16-bit mono PCM): a mismatch is an InputError, a match has its header
    skipped. A trailing odd byte (half a sample) is dropped.
    """

    def __init__(self, stream: BinaryIO, sample_rate_hz: int, clock, chunk_s: float = CHUNK_S,
                 paced_by_arrival: bool = True, stall_timeout_s: float = STALL_TIMEOUT_S, name: str = "stdin"):
        lo, hi = PCM_RATES_HZ
        if not (lo <= int(sample_rate_hz) <= hi):
            raise InputError(f"{name}: PCM rate {sample_rate_hz} Hz is outside [{lo}, {hi}] Hz")
        self.sample_rate_hz, self.name, self.clock = int(sample_rate_hz), name, clock
        self.chunk_samples = chunk_samples(chunk_s, self.sample_rate_hz)
        self.paced_by_arrival, self.stall_timeout_s = paced_by_arrival, float(stall_timeout_s)
        self._queue: queue.Queue = queue.Queue()
        self._pending: Chunk | None = None
        self._received = 0
        self.exhausted = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(stream,), name="pcm-reader", daemon=True)
        self._thread.start()

    def _read(self, stream: BinaryIO) -> None:
        try:
            fd = stream.fileno()
            read = lambda n: os.read(fd, n)  # noqa: E731  (returns what is there: no buffering delay)
        except (AttributeError, OSError, ValueError):
            read = stream.read
        want = 2 * self.chunk_samples
        buffer = b""
        try:
            first = True
            while not self._stop.is_set():
                data = read(want - len(buffer))
                if not data:
                    break
                buffer += data
                if first and len(buffer) >= 12:
                    first = False
                    if buffer[:4] == b"RIFF" and buffer[8:12] == b"WAVE":
                        buffer = self._skip_wav_header(buffer, read)
                while len(buffer) >= want:
                    self._queue.put((buffer[:want], self.clock.now()))
                    buffer = buffer[want:]
            if len(buffer) >= 2:
                self._queue.put((buffer[:len(buffer) // 2 * 2], self.clock.now()))
            self._queue.put(None)
        except InputError as err:
            self._queue.put(err)
        except OSError as err:
            self._queue.put(InputError(f"{self.name}: read failed ({err})"))

    def _skip_wav_header(self, buffer: bytes, read) -> bytes:
        """Check a RIFF/WAVE header against the PCM flags and return the bytes after it."""
        def need(n: int) -> bytes:
            nonlocal buffer
            while len(buffer) < n:
                data = read(n - len(buffer))
                if not data:
                    raise InputError(f"{self.name}: the stream starts with a WAV header that is cut short")
                buffer += data
            return buffer

        pos, fmt = 12, None
        while True:
            head = need(pos + 8)[pos:pos + 8]
            kind, size = head[:4], struct.unpack("<I", head[4:])[0]
            if kind == b"data":
                break
            body = need(pos + 8 + size)[pos + 8:pos + 8 + size]
            if kind == b"fmt ":
                fmt = struct.unpack("<HHIIHH", body[:16])
            pos += 8 + size + (size & 1)
        if fmt is None:
            raise InputError(f"{self.name}: the stream starts with a WAV header without a 'fmt ' chunk")
        audio_format, channels, rate, _, _, bits = fmt
        if rate != self.sample_rate_hz:
            raise InputError(f"{self.name}: the stream starts with a WAV header at {rate} Hz, but --stdin-pcm "
                             f"says {self.sample_rate_hz} Hz (send raw s16le PCM at the flag's rate, or fix the flag)")
        if audio_format not in (1, 0xFFFE) or bits != 16 or channels != 1:
            raise InputError(f"{self.name}: the stream's WAV header says {channels} channel(s) of {bits}-bit "
                             f"format {audio_format}; --stdin-pcm takes 16-bit mono PCM")
        return need(pos + 8)[pos + 8:]

    def _take(self, timeout_s: float | None) -> bool:
        """Move the next item of the reader into `_pending`; False when none came in `timeout_s`."""
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s is None or timeout_s > 0 else \
                self._queue.get_nowait()
        except queue.Empty:
            return False
        if isinstance(item, InputError):
            raise item
        if item is None:
            self.exhausted = True
            return True
        data, read_s = item
        samples = np.frombuffer(data, dtype="<i2").astype(np.float32) / 32768.0
        self._received += len(samples)
        available = read_s if self.paced_by_arrival else self._received / self.sample_rate_hz
        self._pending = Chunk(samples, available)
        return True

    def poll(self, now_s: float) -> list[Chunk]:
        out = []
        while not self.exhausted:
            if self._pending is None:
                # Real time: take what has been read. As fast as possible: wait (really) for the next chunk.
                if not self._take(0 if self.paced_by_arrival else self.stall_timeout_s):
                    break
                if self._pending is None:
                    continue
            if self._pending.available_s > now_s:
                break
            out.append(self._pending)
            self._pending = None
        return out

    @property
    def stalled(self) -> bool:
        """As fast as possible only: the reader delivered nothing for stall_timeout_s of real time."""
        return not self.paced_by_arrival and self._pending is None and not self.exhausted

    def close(self) -> None:
        self._stop.set()


def chunk_samples(chunk_s: float, sample_rate_hz: int) -> int:
    if not (math.isfinite(chunk_s) and 0 < chunk_s <= 1.0 and round(chunk_s * sample_rate_hz) >= 1):
        raise InputError(f"chunk length {chunk_s * 1e3:g} ms: must be between one sample and 1000 ms")
    return int(round(float(chunk_s) * sample_rate_hz))


# --- the live view (Rerun over gRPC, loopback only) --------------------------------------------------

class LiveView:
    """A Rerun gRPC server on 127.0.0.1:`port` fed with the face video and key channels as the run goes.

    Entities as in `realm_sim.recording`: `camera/<camera>` (frames), `channels/<name>/{target,command,
    achieved}` (key channels at the servo rate), plus `live/latency_ms` and `live/deadline_misses`, on
    the `time` timeline (run time, s). Connect with `rerun --connect rerun+http://127.0.0.1:PORT/proxy`.
    """

    def __init__(self, twin, port: int = 9876, camera: str = "front", size: tuple[int, int] = (320, 240),
                 channels=KEY_CHANNELS):
        import socket

        import rerun as rr

        from realm_sim.render import FaceRenderer

        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:  # a clear error for a busy port
            try:
                probe.bind(("127.0.0.1", int(port)))
            except OSError as err:
                raise InputError(f"--rerun-port {port}: cannot serve on 127.0.0.1 ({err.strerror})") from None
        self.rr, self.port, self.camera = rr, int(port), camera
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.stream = rr.RecordingStream("realm_sim_live")
        self.stream.set_log_time_enabled(False)
        self.stream.set_sinks(rr.RelayServerSink(bind_ip="127.0.0.1", port=self.port))
        self.index = [twin.spec.index(n) for n in channels if n in twin.spec.names]
        self.names = [twin.spec.names[i] for i in self.index]
        self.renderer = FaceRenderer(twin, camera, *size)
        self.frames_rendered = 0

    def frame(self, time_s: float) -> None:
        self.stream.set_time("time", duration=float(time_s))
        self.stream.log(f"camera/{self.camera}", self.rr.Image(self.renderer.render()).compress(jpeg_quality=80))
        self.frames_rendered += 1

    def ticks(self, time_s: np.ndarray, target: np.ndarray, command: np.ndarray, achieved: np.ndarray) -> None:
        times = [self.rr.TimeColumn("time", duration=np.asarray(time_s, dtype=np.float64))]
        for i, name in zip(self.index, self.names):
            for series, values in (("target", target), ("command", command), ("achieved", achieved)):
                self.stream.send_columns(f"channels/{name}/{series}", indexes=times,
                                         columns=self.rr.Scalars.columns(scalars=np.asarray(values)[:, i]))

    def status(self, time_s: float, latency_s: float | None, misses: int) -> None:
        self.stream.set_time("time", duration=float(time_s))
        if latency_s is not None:
            self.stream.log("live/latency_ms", self.rr.Scalars([1e3 * latency_s]))
        self.stream.log("live/deadline_misses", self.rr.Scalars([float(misses)]))

    def close(self) -> None:
        self.renderer.close()
        self.stream.flush()
        self.stream.disconnect()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- the loop ----------------------------------------------------------------------------------------

@dataclass
class LiveConfig:
    """Settings of one live run (times in seconds)."""

    chunk_s: float = CHUNK_S
    margin_s: float = MARGIN_S
    stall_timeout_s: float = STALL_TIMEOUT_S
    neutral_frames: int | None = None  # calibration reference frames (default: calibration's 1 s)
    seed: int = 0

    def check(self) -> None:
        if not (math.isfinite(self.margin_s) and 0 <= self.margin_s <= MAX_MARGIN_S):
            raise InputError(f"margin: must be 0 to {MAX_MARGIN_S:g} s, got {self.margin_s}")
        if not (math.isfinite(self.stall_timeout_s) and self.stall_timeout_s > self.chunk_s):
            raise InputError(f"stall timeout: must be longer than one chunk ({self.chunk_s:g} s), "
                             f"got {self.stall_timeout_s}")


@dataclass
class _Frame:
    target: np.ndarray  # calibrated (unclamped) target position, C
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass
class LiveResult:
    """What a live run produced: the twin's log, the targets, the motion and the latency record."""

    sim: SimResult
    target: np.ndarray  # ticks x C, the target at the servo rate (the Limiter's segments; held ones included)
    saturated: np.ndarray  # frames x C
    motion: FaceMotion | None
    latency: dict
    guard_count: int
    ended: str
    frames: int  # frame slots played


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if len(v) == 0:
        return {"count": 0, "median": None, "p95": None, "p99": None, "max": None, "mean": None}
    return {"count": int(len(v)), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max()), "mean": float(v.mean())}


def run_live(policy, source, spec: ChannelSpec, clock, config: LiveConfig | None = None,
             rules: retarget.RetargetRules | None = None, view_port: int | None = None,
             view_size: tuple[int, int] = (320, 240)) -> LiveResult:
    """Stream `source` through `policy` (a REALM robot-preset policy) to the twin on `clock`.

    `view_port`: serve a live Rerun view on 127.0.0.1 at that port while the run goes.
    """
    from policies.realm.inference import RealmStream
    from realm_sim.twin import Twin

    config = config or LiveConfig()
    config.check()
    fps = float(policy.fps)
    if abs(fps - spec.timing.fps) > 1e-6:
        raise InputError(f"checkpoint runs at {fps:g} fps but {spec.path or 'the spec'} has fps {spec.timing.fps:g}")
    rules = rules if rules is not None else retarget.load_rules(channels=spec.names)
    stream = RealmStream(policy, source.sample_rate_hz, seed=config.seed)
    window = policy.cfg.window
    neutral = (config.neutral_frames if config.neutral_frames is not None
               else calibration.default_neutral_frames(fps))
    reference = calibration.OnlineReference(neutral)
    smoother, limiter, twin = CausalSavgol(fps), Limiter(spec, fps), Twin(spec)
    q0 = spec.vector("q0")
    tpf, steps = limiter.ticks_per_frame, spec.timing.steps_per_tick
    dt = 1.0 / spec.timing.servo_hz
    delay_s = stream.latency_s + config.margin_s
    sr = source.sample_rate_hz

    frames: dict[int, _Frame] = {}
    motions: list[FaceMotion] = []
    produced = 0  # frames released by the model so far
    total_frames = None  # T, known once the input has ended
    samples_in = 0
    padding: list[Chunk] = []
    origin = None  # clock time of the audio clock's zero
    last_chunk_s = 0.0
    first_tick: dict[int, float] = {}  # frame -> clock time of the first servo tick that used it
    chunk_end: dict[int, float] = {}  # frame -> clock time its releasing chunk was complete
    ready: dict[int, float] = {}  # frame -> clock time its target was ready
    compute: dict[int, float] = {}  # frame -> process time from the push to its target (s)
    missed, dropped = [], []
    commands, targets, achieved, forces, saturated = [], [], [], [], []
    late_ticks, max_late = 0, 0.0
    block = block_target = None
    ended = "input ended"
    view = None

    def process(chunk: Chunk) -> None:
        nonlocal produced
        started = time.perf_counter()
        out = stream.push(chunk.samples)
        if out is None:
            return
        motions.append(out)
        q = retarget.retarget(out, rules, spec)
        for row in q:
            position, velocity, acceleration = smoother.update(row)
            target = calibration.calibrate(position, reference.update(position), q0)
            k = produced
            produced += 1
            frames[k] = _Frame(target, velocity, acceleration)
            chunk_end[k], ready[k], compute[k] = chunk.available_s, clock.now(), time.perf_counter() - started

    def ingest(now: float) -> None:
        nonlocal total_frames, samples_in, last_chunk_s, origin
        chunks = source.poll(now)
        if chunks and origin is None:
            origin = chunks[0].available_s - len(chunks[0].samples) / sr
        for chunk in chunks:
            samples_in += len(chunk.samples)
            last_chunk_s = chunk.available_s
            process(chunk)
        if source.exhausted and total_frames is None and origin is not None:
            from realm_sim.audio import frames_for_samples

            total_frames = frames_for_samples(samples_in, sr, fps)
            if total_frames == 0:
                raise InputError(f"{source.name}: {samples_in} samples is shorter than one frame ({1 / fps:.3f} s)")
            need = math.ceil(Fraction(total_frames + window) * sr / Fraction(fps).limit_denominator(10**6))
            pad, n = max(0, need - samples_in), source.chunk_samples
            padding.extend(Chunk(np.zeros(min(n, pad - i), np.float32), last_chunk_s + (i + min(n, pad - i)) / sr)
                           for i in range(0, pad, n))
        while padding and padding[0].available_s <= now:
            process(padding.pop(0))

    try:
        from realm_sim.demo import torch_threads
        from threadpoolctl import threadpool_limits

        # One thread each: batch-1 inference and small FFTs / matrix products are slower with thread
        # hand-offs on a busy machine (docs/BENCHMARKS.md, "Live").
        with torch_threads(1), threadpool_limits(1):
            # Wait for the first chunk: it fixes the audio clock's zero and so the schedule.
            while origin is None:
                now = clock.now()
                ingest(now)
                if origin is None:
                    if source.exhausted:
                        raise InputError(f"{source.name}: no audio arrived (the input is empty)")
                    if now > config.stall_timeout_s or getattr(source, "stalled", False):
                        raise InputError(f"{source.name}: no audio arrived within {config.stall_timeout_s:g} s")
                    clock.sleep_until(now + dt)
            if view_port is not None:
                view = LiveView(twin, view_port, size=view_size)
            twin.reset()
            n = 0
            while True:
                tick_s = origin + delay_s + n * dt
                clock.sleep_until(tick_s)
                slot = n // tpf
                ingest(clock.now())
                now = clock.now()
                if n % tpf == 0:
                    for k in [k for k in frames if k < slot]:  # came after their slot: dropped
                        del frames[k]
                        dropped.append(k)
                    if total_frames is not None and slot >= total_frames:
                        break
                    silent_s = now - max(last_chunk_s, origin)
                    if not source.exhausted and (silent_s > config.stall_timeout_s
                                                 or getattr(source, "stalled", False)):
                        ended = f"input stalled for more than {config.stall_timeout_s:g} s"
                        break
                    frame = frames.pop(slot, None)
                    if frame is not None:
                        state = (frame.target, frame.velocity, frame.acceleration)
                        first_tick[slot] = now
                    else:  # the watchdog: bring the target to rest and hold it there
                        missed.append(slot)
                        state = limiter.rest_state()
                    block, block_target, mask = limiter.push(*state)
                    saturated.append(mask)
                    if view is not None:
                        if slot and commands:
                            view.ticks((np.arange(n - tpf, n)) * dt, np.array(targets[-tpf:]),
                                       np.array(commands[-tpf:]), np.array(achieved[-tpf:]))
                        if now - tick_s < 0.5 * tpf * dt:  # render only when the loop is on time
                            view.frame(n * dt)
                        view.status(n * dt, (now - chunk_end[slot]) if frame else None, len(missed))
                late = now - tick_s
                if late > dt:
                    late_ticks += 1
                max_late = max(max_late, late)
                u = block[n % tpf]
                achieved.append(twin.achieved())
                twin.set_command(u)
                twin.step(steps)
                forces.append(twin.actuator_force())
                commands.append(u)
                targets.append(block_target[n % tpf])
                if n % tpf == tpf - 1 and (warned := twin.warnings()):
                    name, count = next(iter(warned.items()))
                    raise SimulationError(f"simulation diverged: MuJoCo warning {name} (x{count}) by tick {n} "
                                          f"(t = {n * dt:.4f} s)")
                n += 1
    except KeyboardInterrupt:
        ended = "interrupted"
        n_full = len(commands) // tpf * tpf  # keep whole frames only
        del commands[n_full:], targets[n_full:], achieved[n_full:], forces[n_full:], saturated[n_full // tpf:]
    finally:
        source.close()
        if view is not None:
            view.close()

    ticks = len(commands)
    if ticks == 0:
        raise InputError(f"{source.name}: the run ended before its first servo tick ({ended})")
    played = ticks // tpf
    # an interrupted run keeps whole frames only: so do its latency records
    first_tick = {k: t for k, t in first_tick.items() if k < played}
    missed = [k for k in missed if k < played]
    sim = SimResult(time_s=np.arange(ticks) * dt, command=np.array(commands), achieved=np.array(achieved),
                    force=np.array(forces), servo_hz=float(spec.timing.servo_hz))
    motion = None
    if motions:
        cut = min(sum(m.frames for m in motions), played)
        x = np.concatenate([m.expression for m in motions])[:cut]
        r = np.concatenate([m.pose for m in motions])[:cut]
        g = None if motions[0].gate is None else np.concatenate([m.gate for m in motions])[:cut]
        motion = FaceMotion(x, r, fps, motions[0].names, g)
    latency = {
        "mode": "realtime" if clock.name == "wall" else "as-fast-as-possible",
        "clock": clock.name,
        "source": source.name,
        "sample_rate_hz": sr,
        "chunk_s": source.chunk_samples / sr,
        "fps": fps,
        "servo_hz": float(spec.timing.servo_hz),
        "model_latency_s": stream.latency_s,
        "model_latency_rule": f"frame k is released when the audio clock reaches (k + W + 1) / fps, W = {window}",
        "margin_s": config.margin_s,
        "playout_delay_s": delay_s,
        "calibration_neutral_frames": neutral,
        "stall_timeout_s": config.stall_timeout_s,
        "ended": ended,
        "frames": played,
        "clip_frames": total_frames,
        "frames_played": len(first_tick),
        "deadline_misses": len(missed),
        "missed_frames": missed,
        "late_frames_dropped": len(dropped),
        "late_ticks": late_ticks,
        "max_tick_lateness_s": max_late,
        "latency_s": _stats(first_tick[k] - chunk_end[k] for k in sorted(first_tick)),
        "compute_s": _stats(compute.values()),
        "audio_to_motion_s": _stats(first_tick[k] - origin - k / fps for k in sorted(first_tick)),
        "video_frames_rendered": None if view is None else view.frames_rendered,
        "per_frame": _per_frame(played, origin, fps, delay_s, chunk_end, ready, first_tick, compute),
    }
    return LiveResult(sim=sim, target=np.array(targets), saturated=np.array(saturated, dtype=bool), motion=motion,
                      latency=latency, guard_count=limiter.guard_count, ended=ended, frames=played)


def _per_frame(played, origin, fps, delay_s, chunk_end, ready, first_tick, compute) -> dict:
    """Columns over frames 0..played-1, times relative to the audio clock's zero (null: not produced / not used)."""
    rel = lambda d, k: None if k not in d else float(d[k] - origin)  # noqa: E731
    frames = range(played)
    return {
        "frame": list(frames),
        "due_s": [float(k / fps + delay_s) for k in frames],
        "chunk_end_s": [rel(chunk_end, k) for k in frames],
        "ready_s": [rel(ready, k) for k in frames],
        "first_tick_s": [rel(first_tick, k) for k in frames],
        "latency_s": [float(first_tick[k] - chunk_end[k]) if k in first_tick else None for k in frames],
        "compute_s": [float(compute[k]) if k in compute else None for k in frames],
    }


def write_live_run(folder: str | os.PathLike, result: LiveResult, spec: ChannelSpec, force_limit: np.ndarray,
                   source: str | None = None) -> dict:
    """The run folder of `play` (runlog: violations counted from commands.npz read back) plus latency.json."""
    summary = runlog.write_run(folder, result.sim, spec, fps=result.latency["fps"], force_limit=force_limit,
                               target=result.target, saturated=result.saturated, motion=result.motion,
                               source=source)
    with atomic_path(Path(folder) / LATENCY_FILE) as tmp:
        tmp.write_text(json.dumps(result.latency, indent=1) + "\n")
    return summary
