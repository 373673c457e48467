"""Live: speech arriving in chunks drives the listening twin in real time, with a watchdog, fault records
and latency accounting.

The loop runs at the servo rate on a clock (`RealClock` for real time, `VirtualClock` to run as fast as
possible, deterministically). Each servo tick it takes the audio chunks that have arrived and pushes them
into the streaming model (`RealmStream`: with a causal checkpoint, frame k comes out as soon as its
feature's support is in, 1.5 frame periods after the frame's start), and each frame out through the
causal grounding stages (`grounding.StreamingGrounder`: retarget, causal Savitzky–Golay, online
calibration). At each slot the `Limiter` gets one frame's target state and returns its ticks; each tick
the twin is commanded and stepped. Every stage is causal, so audio after time t changes nothing before
the first tick of the first frame whose support reaches past t (tests/test_live.py).

Playout schedule: frame k is due at  k / fps + playout delay + offset,  playout delay = the model's
look-ahead + margin, offset = where the audio clock lies on the run's clock (`AudioAnchor`: arrival time
less audio time, the least over the last second of arrivals, placed afresh after a stall). A slot plays
the newest frame due; its ticks run the target from the previous frame's state to this one's (offline,
frame k's slot runs from frame k's state to frame k+1's: the live command is one frame, 33 ms at 30 fps,
behind the offline one). Frames never play late: a frame made after its slot, or whose audio arrived more
than the playout delay + half a frame before, is dropped, and frames the schedule has passed (audio that
came in a burst: a backlog read at start-up, after a stall) are skipped; the filters still see every
frame. While the twin is at rest the slots are re-timed (single held ticks) so that the next frame plays
at its own tick.

Watchdog: a slot whose frame is not there (not made yet, made late, or read from non-finite samples)
is a deadline miss; the slot brings the target to rest where a jerk-limited stop from its last state ends
(`Limiter.rest_state`) and holds it there, so the command decelerates within its limits and never turns
back. Faults are recorded with their time in latency.json: input stalls (no audio for 100 ms), duplicated
chunks (dropped), non-finite samples (zeroed; the frames that read them are not played) and deadline
misses. A servo tick run more than one servo period late (the loop was busy) is counted apart.

End of input: the stream is padded with silence, paced like audio, until every frame of the clip
(T = floor(duration x fps)) is out. An input that delivers nothing for `stall_timeout_s` ends the run
where it is; Ctrl-C ends it the same way. Either way the run folder is written.

Latency (latency.json): per frame, audio-to-command = its first servo tick less the arrival of the chunk
that brought its first sample; compute = the model's and the grounding's time per frame; the machine's
load around the run.
"""

from __future__ import annotations

import math
import os
import pickle
import queue
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from realm_sim.atomic import write_json
from realm_sim.audio import MAX_SAMPLE_RATE_HZ, MIN_SAMPLE_RATE_HZ
from realm_sim.errors import InputError
from realm_sim.grounding import retarget
from realm_sim.grounding.limiter import Limiter, clamp_excess
from realm_sim.motion import FaceMotion
from realm_sim.spec import ChannelSpec
from realm_sim.twin import runlog
from realm_sim.twin.sim import SimResult, SimulationError

LATENCY_FILE = "latency.json"
CHUNK_S = 0.02  # default audio chunk
MARGIN_S = 0.04  # default playout margin beyond the model's look-ahead: a chunk, arrival jitter and the compute
ANCHOR_WINDOW_S = 1.0  # the audio clock's offset is the least lag over this span of arrivals
STALL_S = 0.1  # no audio for this long is an input stall: recorded, and the audio clock placed afresh
POLL_S = 0.001  # the model thread looks for new audio this often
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
    """Audio in memory delivered in chunks at its real rate, from the first poll on (the recording starts
    playing when the run starts listening): chunk i (samples [i n, (i + 1) n)) is complete (i + 1) n / rate
    after that. `delays_s` {chunk index: seconds} holds a chunk back (a stalled input); the chunks after it
    come no earlier than it does, as from a buffered stream."""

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
        self._start_s: float | None = None

    @classmethod
    def from_file(cls, path: str | os.PathLike, chunk_s: float = CHUNK_S) -> "WavSource":
        from realm_sim.audio import load_audio

        samples, rate = load_audio(path)
        return cls(samples, rate, chunk_s, name=str(path))

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self._available)

    def poll(self, now_s: float) -> list[Chunk]:
        if self._start_s is None:
            self._start_s = float(now_s)
        out = []
        while not self.exhausted and self._start_s + self._available[self._next] <= now_s:
            i = self._next
            out.append(Chunk(self.samples[i * self.chunk_samples:(i + 1) * self.chunk_samples],
                             self._start_s + float(self._available[i])))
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


# --- the live view (Rerun over gRPC, loopback only), in a process of its own --------------------------

class LiveView:
    """A Rerun gRPC server on 127.0.0.1:`port` fed with the face video and key channels as the run goes.

    Entities as in `realm_sim.twin.recording`: `camera/<camera>` (frames), `channels/<name>/{target,command,
    achieved}` (key channels at the servo rate), plus `live/latency_ms` and `live/deadline_misses`, on
    the `time` timeline (run time, s). Connect with `rerun --connect rerun+http://127.0.0.1:PORT/proxy`.
    A live run drives it from its own process (`ViewProcess`), so that rendering never holds up a tick.
    """

    def __init__(self, twin, port: int = 9876, camera: str = "front", size: tuple[int, int] = (320, 240),
                 channels=KEY_CHANNELS):
        import rerun as rr

        from realm_sim.twin.render import FaceRenderer

        check_port(port)
        self.rr, self.port, self.camera, self.twin = rr, int(port), camera, twin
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


def check_port(port: int) -> None:
    """InputError unless 127.0.0.1:`port` is free to serve on."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", int(port)))
        except OSError as err:
            raise InputError(f"--rerun-port {port}: cannot serve on 127.0.0.1 ({err.strerror})") from None


def _serve_view() -> None:
    """The view process (`python -c "from realm_sim.apps.live import _serve_view; _serve_view()"`): reads
    pickled messages from standard input (the spec, port and size first, then one frame's state each,
    None to stop), poses a twin of its own from them and serves it as a `LiveView`; writes "ready" (or
    the error that stopped it) and, at the end, the number of frames it rendered to standard output."""
    import mujoco

    from realm_sim.twin import Twin

    inbox, outbox = sys.stdin.buffer, os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # anything a library prints goes to standard error, not into the replies
    try:
        os.nice(10)  # the control loop comes first
    except OSError:
        pass
    spec, port, size = _read_message(inbox)
    try:
        twin = Twin(spec)
        view = LiveView(twin, port, size=size)
    except Exception as err:  # noqa: BLE001  (reported by the run, which refuses to start)
        print(str(err).replace("\n", " "), file=outbox, flush=True)
        return
    print("ready", file=outbox, flush=True)
    with view:
        while (item := _read_message(inbox)) is not None:
            time_s, qpos, ticks, latency_s, misses = item
            twin.data.qpos[:] = qpos
            mujoco.mj_forward(twin.model, twin.data)
            if ticks is not None:
                view.ticks(*ticks)
            view.frame(time_s)
            view.status(time_s, latency_s, misses)
    print(view.frames_rendered, file=outbox, flush=True)


def _read_message(stream: BinaryIO):
    size = stream.read(4)
    if len(size) < 4:
        return None
    return pickle.loads(stream.read(struct.unpack("<I", size)[0]))


def _write_message(stream: BinaryIO, item) -> None:
    data = pickle.dumps(item)
    stream.write(struct.pack("<I", len(data)) + data)
    stream.flush()


class ViewProcess:
    """The live view in a process of its own (`_serve_view`): `send` hands it one frame's state through a
    small queue and a writer thread, without waiting when `blocking` is False (a frame it is still busy
    with makes the next one be skipped, never the servo loop wait); `close` stops it and returns the
    frames it rendered."""

    def __init__(self, spec: ChannelSpec, port: int, size: tuple[int, int], blocking: bool):
        import subprocess

        check_port(port)
        serve = "from realm_sim.apps.live import _serve_view; _serve_view()"
        self.process = subprocess.Popen([sys.executable, "-c", serve],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=False)
        _write_message(self.process.stdin, (spec, int(port), tuple(size)))
        reply = self.process.stdout.readline().decode().strip()
        if reply != "ready":
            self.process.wait(timeout=10)
            raise InputError(reply or f"--rerun-port {port}: the view process ended at start-up")
        self.blocking, self.skipped = blocking, 0
        self.queue: queue.Queue = queue.Queue(maxsize=1 if not blocking else 4)
        self.writer = threading.Thread(target=self._write, name="realm-sim-view-feed", daemon=True)
        self.writer.start()

    def _write(self) -> None:
        while True:
            item = self.queue.get()
            try:
                _write_message(self.process.stdin, item)
            except (BrokenPipeError, OSError):
                return
            if item is None:
                return

    def send(self, time_s: float, qpos: np.ndarray, ticks, latency_s: float | None, misses: int) -> None:
        item = (time_s, qpos, ticks, latency_s, misses)
        if self.blocking:
            self.queue.put(item)
            return
        try:
            self.queue.put_nowait(item)
        except queue.Full:
            self.skipped += 1

    def close(self) -> int:
        self.queue.put(None)
        self.writer.join(timeout=30)
        try:
            self.process.stdin.close()
            frames = int(self.process.stdout.readline().decode().strip() or 0)
        finally:
            try:
                self.process.wait(timeout=10)
            except Exception:  # noqa: BLE001
                self.process.kill()
        return frames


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
    saturated: np.ndarray  # slots x C
    excess: np.ndarray  # slots x C: how far each slot's target lay beyond the range before the clamp
    motion: FaceMotion | None
    latency: dict
    guard_count: int
    ended: str
    frames: int  # frame slots played (a frame or the watchdog's rest each)


class AudioAnchor:
    """Where the audio clock lies on the run's clock: `offset_s` = arrival time - audio time, the least over
    the arrivals of the last `window_s` (an input that runs late counts as jitter until its lateness has
    lasted that long), started afresh after a stall (the input is late from then on). Audio that comes
    early (a backlog read at once, a burst after a stall) lowers it at once: the frames it makes due in
    the past are skipped, not played late."""

    def __init__(self, window_s: float = ANCHOR_WINDOW_S):
        self.window_s = float(window_s)
        self._lags: deque[tuple[float, float]] = deque()  # (arrival, lag), lags increasing: a sliding minimum
        self.offset_s: float | None = None

    def update(self, arrival_s: float, audio_end_s: float, restart: bool = False) -> None:
        if restart:
            self._lags.clear()
        lag = arrival_s - audio_end_s
        while self._lags and self._lags[-1][1] >= lag:
            self._lags.pop()
        self._lags.append((arrival_s, lag))
        while self._lags[0][0] < arrival_s - self.window_s:
            self._lags.popleft()
        self.offset_s = self._lags[0][1]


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

    `view_port`: serve a live Rerun view on 127.0.0.1 at that port while the run goes (its own process).
    """
    return _LiveRun(policy, source, spec, clock, config or LiveConfig(), rules, view_port, view_size).run()


class _LiveRun:
    """One live run: ingest (`_take`), slots (`_slot`), servo ticks (`run`) and the record (`_result`)."""

    def __init__(self, policy, source, spec: ChannelSpec, clock, config: LiveConfig, rules, view_port, view_size):
        from policies.realm.inference import RealmStream
        from realm_sim.grounding import StreamingGrounder
        from realm_sim.twin import Twin

        config.check()
        self.fps = float(policy.fps)
        if abs(self.fps - spec.timing.fps) > 1e-6:
            raise InputError(f"checkpoint runs at {self.fps:g} fps but {spec.path or 'the spec'} "
                             f"has fps {spec.timing.fps:g}")
        self.source, self.spec, self.clock, self.config = source, spec, clock, config
        self.view_port, self.view_size = view_port, view_size
        self.sr = source.sample_rate_hz
        self.stream = RealmStream(policy, self.sr, seed=config.seed)
        self.grounder = StreamingGrounder(spec, self.fps, rules, config.neutral_frames)
        self.limiter, self.twin = Limiter(spec, self.fps), Twin(spec)
        self.tpf, self.steps = self.limiter.ticks_per_frame, spec.timing.steps_per_tick
        self.dt = 1.0 / spec.timing.servo_hz
        self.q_min, self.q_max = spec.vector("q_min"), spec.vector("q_max")
        self.delay_s = self.stream.latency_s + config.margin_s
        self.anchor = AudioAnchor()
        self.samples_in = 0
        self.spans: deque[tuple[int, float]] = deque()  # (end sample, arrival) of the chunks not yet looked up
        self.bad: list[tuple[int, int]] = []  # sample spans that were not finite (zeroed)
        self.previous: np.ndarray | None = None
        self.last_arrival_s: float | None = None
        self.total_frames: int | None = None
        self.padding: list[Chunk] = []
        self.motions: list[FaceMotion] = []
        self.frames: dict[int, _Frame] = {}
        self.produced = 0
        self.last_slot_frame = -1  # the frame of the last slot played
        self.arrival, self.ready, self.compute, self.first_tick = {}, {}, {}, {}
        self.missed, self.dropped, self.skipped, self.faults = [], [], [], []
        self.miss_s: list[float] = []  # when each of `missed` was missed
        self.commands, self.targets, self.achieved, self.forces, self.saturated = [], [], [], [], []
        self.excess: list[np.ndarray] = []  # per slot: how far its target lay beyond the range (the summary's)
        self.late_ticks = self.late_after_model = 0
        self.max_late = 0.0
        self.view = None
        # In real time the model runs in a thread of its own (torch and numpy release the GIL in their
        # kernels), so that its step never holds up a servo tick; on the virtual clock it runs in line.
        self.threaded = clock.name == "wall"
        self.lock = threading.Lock()  # the frames, their records and the anchor, shared by the two threads
        self.model_busy = False
        self.error: BaseException | None = None

    # -- input ------------------------------------------------------------------------------------------
    def _fault(self, kind: str, time_s: float, **detail) -> None:
        self.faults.append({"kind": kind, "time_s": float(time_s), **detail})

    def _ingest(self, now: float) -> bool:
        """Take the audio that has arrived (and the end-of-input padding that is due); True if the model ran."""
        ran = False
        for chunk in self.source.poll(now):
            ran |= self._take(chunk)
        if self.source.exhausted and self.total_frames is None and self.last_arrival_s is not None:
            from realm_sim.audio import frames_for_samples

            self.total_frames = frames_for_samples(self.samples_in, self.sr, self.fps)
            if self.total_frames == 0:
                raise InputError(f"{self.source.name}: {self.samples_in} samples is shorter than one frame "
                                 f"({1 / self.fps:.3f} s)")
            pad, n = max(0, self.stream.samples_needed(self.total_frames) - self.samples_in), self.source.chunk_samples
            self.padding.extend(Chunk(np.zeros(min(n, pad - i), np.float32),
                                      self.last_arrival_s + (i + min(n, pad - i)) / self.sr) for i in range(0, pad, n))
        while self.padding and self.padding[0].available_s <= now:
            ran |= self._take(self.padding.pop(0), padded=True)
        return ran

    def _step_model(self, now: float) -> bool:
        """On the virtual clock, take the audio that has arrived; in real time, raise what the model thread
        met. True if the model was running."""
        if not self.threaded:
            return self._ingest(now)
        if self.error is not None:
            raise self.error
        return self.model_busy

    def _model_loop(self, stop: threading.Event) -> None:
        """The model thread (real time): take the audio as it arrives until `stop`."""
        from threadpoolctl import threadpool_limits

        from realm_sim.util import torch_threads

        try:
            with torch_threads(1), threadpool_limits(1):
                while not stop.is_set():
                    self._ingest(self.clock.now())
                    time.sleep(POLL_S)
        except BaseException as err:  # noqa: BLE001  (raised again by the servo loop)
            self.error = err

    def _take(self, chunk: Chunk, padded: bool = False) -> bool:
        with self.lock:
            samples = self._admit(chunk) if not padded else chunk.samples
            if samples is None:
                return False
            self.samples_in += len(samples)
            self.spans.append((self.samples_in, chunk.available_s))
        started = time.perf_counter()
        self.model_busy = True
        out = self.stream.push(samples)
        states = [] if out is None else self.grounder.push(out)
        self.model_busy = False
        if out is None:
            return True
        ready, each = self.clock.now(), (time.perf_counter() - started) / len(states)
        with self.lock:
            self.motions.append(out)
            for state in states:
                k = self.produced
                self.produced += 1
                self.arrival[k], self.ready[k], self.compute[k] = self._arrival(k), ready, each
                if k <= self.last_slot_frame:
                    self.dropped.append(k)  # its slot has passed
                elif not self._corrupt(k):
                    self.frames[k] = _Frame(*state)
        return True

    def _admit(self, chunk: Chunk) -> np.ndarray | None:
        """An arrived chunk's samples as the model gets them (None: dropped), its faults recorded and the
        audio clock's anchor moved."""
        samples = chunk.samples
        previous, self.previous = self.previous, samples
        if previous is not None and np.array_equal(samples, previous) and np.ptp(samples) > 0:
            self._fault("duplicate_chunk", chunk.available_s, samples=int(len(samples)))
            return None
        gap = None if self.last_arrival_s is None else chunk.available_s - self.last_arrival_s
        if gap is not None and gap > STALL_S:
            self._fault("input_stall", self.last_arrival_s, duration_s=float(gap))
            # The slots of the stall held the rest (deadline misses); the frames they stood for are due
            # afresh on the new anchor.
            self.last_slot_frame = max(self.first_tick, default=-1)
        bad = ~np.isfinite(samples)
        if bad.any():
            where = np.flatnonzero(bad)
            self.bad.append((self.samples_in + int(where[0]), self.samples_in + int(where[-1]) + 1))
            self._fault("non_finite_samples", chunk.available_s, samples=int(bad.sum()),
                        audio_s=[self.bad[-1][0] / self.sr, self.bad[-1][1] / self.sr])
            samples = np.where(bad, np.float32(0.0), samples)
        self.anchor.update(chunk.available_s, (self.samples_in + len(samples)) / self.sr,
                           restart=gap is not None and gap > STALL_S)
        self.last_arrival_s = chunk.available_s
        return samples

    def _arrival(self, k: int) -> float:
        """When the first sample of frame k reached the process (its chunk's arrival)."""
        first = math.ceil(k * self.sr / self.fps - 1e-9)
        while len(self.spans) > 1 and self.spans[0][0] <= first:
            self.spans.popleft()
        return self.spans[0][1]

    def _corrupt(self, k: int) -> bool:
        """Whether frame k's features (its support and the two frames before, the encoder's kernel) read
        zeroed non-finite samples."""
        from realm_sim.audio import support

        lo, hi = support(max(0, k - 2), self.sr, self.fps)[0], support(k, self.sr, self.fps)[1]
        return any(a < hi and b > lo for a, b in self.bad)

    # -- slots -------------------------------------------------------------------------------------------
    def _due(self, k: int) -> float:
        return k / self.fps + self.anchor.offset_s + self.delay_s

    def _slot(self, tick_s: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """The ticks of the slot that starts at `tick_s` (command, target each): the newest frame due, the
        watchdog's rest if it is not there (a deadline miss), or, while the twin is at rest, one tick held
        until the next frame is due."""
        with self.lock:
            k = self._pick(tick_s)
            frame = None if k is None else self.frames.pop(k, None)
            if frame is not None and (self.ready[k] > tick_s + 0.5 * self.dt  # made after its slot (the loop was late)
                                      or tick_s - self.arrival[k] > self.delay_s + 0.5 / self.fps):  # its audio is old
                self.dropped.append(k)
                frame = None
            if frame is not None:
                self.first_tick[k] = tick_s
            elif k is not None:
                self.missed.append(k)
                self.miss_s.append(tick_s)
        if k is None:
            hold = self.limiter.command_position
            return [(hold, hold)]
        if frame is not None:
            state = (frame.target, frame.velocity, frame.acceleration)
        else:  # the watchdog: bring the target to rest and hold it there
            state = self.limiter.rest_state()
        block, block_target, mask = self.limiter.push(*state)
        self.saturated.append(mask)
        self.excess.append(clamp_excess(state[0], self.q_min, self.q_max))
        if self.view is not None:
            n = len(self.commands)
            ticks = None if not n else ((np.arange(n - self.tpf, n)) * self.dt, np.array(self.targets[-self.tpf:]),
                                        np.array(self.commands[-self.tpf:]), np.array(self.achieved[-self.tpf:]))
            latency = None if frame is None else tick_s - self.arrival[k]
            self.view.send(n * self.dt, self.twin.data.qpos.copy(), ticks, latency, len(self.missed))
        return list(zip(block, block_target))

    def _pick(self, tick_s: float) -> int | None:
        """The frame whose slot starts at `tick_s` (None: hold one tick), the frames it passes over
        recorded as skipped."""
        newest = math.floor((tick_s + 0.5 * self.dt - self.anchor.offset_s - self.delay_s) * self.fps + 1e-9)
        k = self.last_slot_frame + 1
        at_rest = self.limiter.at_rest
        if at_rest and newest >= k and self._due(newest) < tick_s - 0.5 * self.dt:
            newest += 1  # at rest the slots are re-timed: a frame plays at its own tick, never late
        if newest < k:
            if at_rest:
                return None
            newest = k  # moving: the next frame, within a frame of its time
        if self.total_frames is not None:
            newest = min(newest, self.total_frames - 1)
        for j in range(k, newest):  # skipped: the schedule moved on (input that came early, or a backlog)
            self.frames.pop(j, None)
            self.skipped.append(j)
        self.last_slot_frame = max(k, newest)
        return self.last_slot_frame

    # -- the servo loop ------------------------------------------------------------------------------------
    def run(self) -> LiveResult:
        from threadpoolctl import threadpool_limits

        from realm_sim.util import torch_threads

        config, source, clock = self.config, self.source, self.clock
        start_s, cpu_start, load_start = clock.now(), time.process_time(), os.getloadavg()
        ended, block, block_ticks = "input ended", [], 0
        stop, model = threading.Event(), None
        try:
            if self.view_port is not None:
                self.view = ViewProcess(self.spec, self.view_port, self.view_size, blocking=not self.threaded)
            if self.threaded:
                model = threading.Thread(target=self._model_loop, args=(stop,), name="realm-sim-model", daemon=True)
                model.start()
            # One thread each: batch-1 inference and small FFTs / matrix products are slower with thread
            # hand-offs on a busy machine (docs/BENCHMARKS.md, "Live").
            with torch_threads(1), threadpool_limits(1):
                self._await_first_audio(start_s)
                self.twin.reset()
                t0, n = max(self._due(0), clock.now()), 0
                while True:
                    tick_s = t0 + n * self.dt
                    clock.sleep_until(tick_s)
                    ran = self._step_model(clock.now())
                    now = clock.now()
                    if not block:
                        if self.total_frames is not None and self.last_slot_frame + 1 >= self.total_frames:
                            break
                        silent_s = now - self.last_arrival_s
                        if not source.exhausted and (silent_s > config.stall_timeout_s
                                                     or getattr(source, "stalled", False)):
                            ended = f"input stalled for more than {config.stall_timeout_s:g} s"
                            break
                        block = self._slot(tick_s)
                        block_ticks = len(block)
                    late = now - tick_s
                    if late > self.dt:
                        self.late_ticks += 1
                        self.late_after_model += ran
                    self.max_late = max(self.max_late, late)
                    u, target = block.pop(0)
                    self.achieved.append(self.twin.achieved())
                    self.twin.set_command(u)
                    self.twin.step(self.steps)
                    self.forces.append(self.twin.actuator_force())
                    self.commands.append(u)
                    self.targets.append(target)
                    if not block and (warned := self.twin.warnings()):
                        name, count = next(iter(warned.items()))
                        raise SimulationError(f"simulation diverged: MuJoCo warning {name} (x{count}) by tick {n} "
                                              f"(t = {n * self.dt:.4f} s)")
                    n += 1
        except KeyboardInterrupt:
            ended = "interrupted"
            self._drop_partial_slot(block, block_ticks)
        finally:
            stop.set()
            if model is not None:
                model.join(timeout=5)
            source.close()
            frames_rendered = None if self.view is None else self.view.close()
        load = {"loadavg_start": list(load_start), "loadavg_end": list(os.getloadavg()), "cpus": os.cpu_count(),
                "process_cpu_s": time.process_time() - cpu_start}
        return self._result(ended, frames_rendered, load)

    def _await_first_audio(self, start_s: float) -> None:
        """Step the model until the first chunk arrives (it places the audio clock); InputError if none comes."""
        config, source, clock = self.config, self.source, self.clock
        while self.last_arrival_s is None:
            now = clock.now()
            self._step_model(now)
            if self.last_arrival_s is None:
                if source.exhausted:
                    raise InputError(f"{source.name}: no audio arrived (the input is empty)")
                if now - start_s > config.stall_timeout_s or getattr(source, "stalled", False):
                    raise InputError(f"{source.name}: no audio arrived within {config.stall_timeout_s:g} s")
                clock.sleep_until(now + self.dt)

    def _drop_partial_slot(self, block: list, block_ticks: int) -> None:
        """After an interrupt, keep whole slots only: drop the ticks of the slot being played."""
        if not block:
            return
        cut = len(self.commands) - (block_ticks - len(block))
        for log in (self.commands, self.targets, self.achieved, self.forces):
            del log[cut:]
        if block_ticks == self.tpf:
            self.saturated.pop()
            self.excess.pop()
            self.first_tick.pop(self.last_slot_frame, None)

    # -- the record ----------------------------------------------------------------------------------------
    def _result(self, ended: str, frames_rendered: int | None, load: dict) -> LiveResult:
        ticks = len(self.commands)
        if ticks == 0:
            raise InputError(f"{self.source.name}: the run ended before its first servo tick ({ended})")
        spec, fps = self.spec, self.fps
        sim = SimResult(time_s=np.arange(ticks) * self.dt, command=np.array(self.commands),
                        achieved=np.array(self.achieved), force=np.array(self.forces),
                        servo_hz=float(spec.timing.servo_hz))
        played = sorted(self.first_tick)
        last = max(self.last_slot_frame, -1)
        motion = None
        if self.motions:
            cut = min(sum(m.frames for m in self.motions), last + 1)
            x = np.concatenate([m.expression for m in self.motions])[:cut]
            r = np.concatenate([m.pose for m in self.motions])[:cut]
            g = None if self.motions[0].gate is None else np.concatenate([m.gate for m in self.motions])[:cut]
            motion = FaceMotion(x, r, fps, self.motions[0].names, g)
        missed = [k for k in self.missed if k <= last]
        skipped = set(self.skipped)
        faults = self.faults + [{"kind": "deadline_miss", "time_s": float(self.miss_s[i]), "frames": n}
                                for i, n in _runs(missed)]
        faults.sort(key=lambda f: f["time_s"])
        at = lambda d, k: None if k not in d else float(d[k])  # noqa: E731
        frames = range(last + 1)
        latency = {
            "mode": "realtime" if self.clock.name == "wall" else "as-fast-as-possible",
            "clock": self.clock.name,
            "source": self.source.name,
            "sample_rate_hz": self.sr,
            "chunk_s": self.source.chunk_samples / self.sr,
            "fps": fps,
            "servo_hz": float(spec.timing.servo_hz),
            "model_latency_s": self.stream.latency_s,
            "model_latency_rule": "frame k is computed once its feature's support is in: (k + 1.5) / fps on the audio "
                                  "clock (causal checkpoint; a non-causal one waits for its window's last frame)",
            "margin_s": self.config.margin_s,
            "playout_delay_s": self.delay_s,
            "times": "seconds on the run's clock (real time: since the clock started, before the model loaded)",
            "schedule_rule": "frame k plays at the first servo tick after k / fps + playout delay + the audio clock's "
                             "offset (arrival - audio time, the least over the last second, restarted after a stall)",
            "calibration_neutral_frames": self.grounder.neutral_frames,
            "stall_timeout_s": self.config.stall_timeout_s,
            "ended": ended,
            "frames": len(self.saturated),
            "clip_frames": self.total_frames,
            "frames_played": len(played),
            "deadline_misses": len(missed),
            "missed_frames": missed,
            "late_frames_dropped": len([k for k in self.dropped if k <= last and k not in skipped]),
            "frames_skipped": len(skipped),
            "ticks": ticks,
            "late_ticks": self.late_ticks,
            "late_ticks_after_model": self.late_after_model,
            "late_tick_rule": f"a servo tick whose command went out more than one servo period "
                              f"({1e3 * self.dt:.2f} ms) after its time: the loop was busy (the model's step when "
                              "after_model, else the OS or the interpreter); the twin still steps it, a servo would "
                              "have held the last command that long",
            "max_tick_lateness_s": self.max_late,
            "audio_to_command_s": _stats(self.first_tick[k] - self.arrival[k] for k in played),
            "compute_s": _stats(self.compute.values()),
            "machine": load,
            "faults": faults,
            "video_frames_rendered": frames_rendered,
            "video_frames_skipped": None if self.view is None else self.view.skipped,
            "per_frame": {
                "frame": list(frames),
                "due_s": [float(self._due(k)) for k in frames],
                "arrival_s": [at(self.arrival, k) for k in frames],
                "ready_s": [at(self.ready, k) for k in frames],
                "first_tick_s": [at(self.first_tick, k) for k in frames],
                "audio_to_command_s": [float(self.first_tick[k] - self.arrival[k]) if k in self.first_tick else None
                                       for k in frames],
                "compute_s": [float(self.compute[k]) if k in self.compute else None for k in frames],
            },
        }
        return LiveResult(sim=sim, target=np.array(self.targets), saturated=np.array(self.saturated, dtype=bool),
                          excess=np.array(self.excess).reshape(len(self.excess), len(self.spec)),
                          motion=motion, latency=latency, guard_count=self.limiter.guard_count, ended=ended,
                          frames=len(self.saturated))


def _runs(frames: list[int]) -> list[tuple[int, int]]:
    """Runs of consecutive frame indices -> (position of the run's first in `frames`, length)."""
    runs: list[tuple[int, int]] = []
    for i, k in enumerate(frames):
        if runs and k == frames[i - 1] + 1:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((i, 1))
    return runs


def write_live_run(folder: str | os.PathLike, result: LiveResult, spec: ChannelSpec, force_limit: np.ndarray,
                   source: str | None = None) -> dict:
    """The run folder of `play` (runlog: violations counted from commands.npz read back) plus latency.json."""
    summary = runlog.write_run(folder, result.sim, spec, fps=result.latency["fps"], force_limit=force_limit,
                               target=result.target, saturated=result.saturated, excess=result.excess,
                               motion=result.motion, source=source)
    write_json(result.latency, Path(folder) / LATENCY_FILE)
    return summary
