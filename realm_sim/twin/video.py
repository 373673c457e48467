"""A run's video: the face over the signal strip (audio waveform, gate, key channels commanded vs
achieved), with the speaker's audio track and the middle frame as a still; optionally a Rerun recording.
`realm-sim demo`, `play --video` and `realm_sim.render_video` make it through `RunRender`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

VIDEO_FILE = "video.mp4"
STILL_FILE = "still.png"  # the video frame in the middle of the clip (for a README or a report)
# The audio track is written this much longer than the video: ffmpeg's -shortest (VideoWriter) then ends
# the file with the video's last frame; an audio track exactly as long as the video loses that frame.
AUDIO_TAIL_S = 0.1
RECORDING_FILE = "recording.rrd"


def write_audio_track(path: Path, samples: np.ndarray, sample_rate_hz: int, frames: int, fps: float) -> Path:
    """The WAV a video of `frames` frames carries: `samples` cut or padded with silence to the
    video's duration plus AUDIO_TAIL_S."""
    from realm_sim.audio import save_wav

    n = int(round((frames / fps + AUDIO_TAIL_S) * sample_rate_hz))
    track = np.zeros(n, dtype=np.float32)
    track[:min(n, len(samples))] = samples[:n]
    save_wav(path, track, sample_rate_hz)
    return path


def key_traces(spec, command: np.ndarray, rate_hz: float):
    """Strip traces of the key channels: the commanded stream at the servo rate, each scaled to its own
    range of motion (within [q_min, q_max])."""
    from realm_sim.twin.strip import KEY_CHANNELS, Trace

    time_s = np.arange(command.shape[0]) / rate_hz
    traces = []
    for name in KEY_CHANNELS:
        if name in spec.names:
            channel = spec[name]
            u = command[:, spec.index(name)]
            # Zoom on what moves (with the neutral in view), but never closer than 5% of the span.
            lo, hi = min(u.min(), channel.q0), max(u.max(), channel.q0)
            pad = max(0.1 * (hi - lo), 0.025 * channel.span)
            traces.append(Trace(name, time_s, u, max(channel.q_min, lo - pad), min(channel.q_max, hi + pad)))
    return traces


def strip_height(face_height: int) -> int:
    """The strip's height (px) under a face `face_height` tall: half of it, even, at least 16."""
    return 2 * max(8, round(face_height / 4))


class RunRender:
    """A run's frames, rendered by `renderer` as its twin plays (`frame` is simulate's on_frame): with
    `video`, video.mp4 (or `video_path`) of the face over the strip (with `strip`: the `audio` (samples,
    rate) waveform, the `gate`, the key channels of `command`, ticks x C at `rate_hz`) and the audio track,
    its middle frame kept for still.png (with `still`); with `rerun`, recording.rrd. The audio track is
    written to `folder` while the video encodes. `finish` encodes the video; leaving the block before that
    discards it."""

    def __init__(self, folder: Path, renderer, *, fps: float, frames: int, command: np.ndarray, rate_hz: float,
                 video: bool = True, rerun: bool = False, strip: bool = True,
                 audio: tuple[np.ndarray, int] | None = None, gate: np.ndarray | None = None, still: bool = False,
                 video_path: Path | None = None):
        from realm_sim.twin.recording import RunRecording
        from realm_sim.twin.render import VideoWriter
        from realm_sim.twin.strip import Strip

        self.folder, self.renderer, self.twin = Path(folder), renderer, renderer.twin
        self.fps, self.frames = fps, frames
        self.still, self.writer, self.track, self.middle, self.strip = still, None, None, None, None
        if video and strip:
            samples, sample_rate_hz = audio if audio is not None else (None, None)
            self.strip = Strip(renderer.width, strip_height(renderer.height), frames / fps, audio=samples,
                               sample_rate_hz=sample_rate_hz, gate=gate, fps=fps,
                               traces=key_traces(self.twin.spec, command, rate_hz))
        self.key_index = [self.twin.spec.index(t.label) for t in self.strip.traces] if self.strip else []
        self.recording = RunRecording(self.folder / RECORDING_FILE) if rerun else None
        try:
            if video:
                if audio is not None:
                    self.track = write_audio_track(self.folder / ".audio_track.wav", *audio, frames, fps)
                height = renderer.height + (self.strip.height if self.strip is not None else 0)
                path = self.folder / VIDEO_FILE if video_path is None else video_path
                self.writer = VideoWriter(path, fps, renderer.width, height, audio=self.track)
        except BaseException:
            self.__exit__()
            raise

    def frame(self, k: int) -> None:
        """Render frame k (the twin at k / fps) into the outputs."""
        t_s = k / self.fps
        image = self.renderer.render()
        if self.writer is not None:
            frame = image
            if self.strip is not None:
                self.strip.add_achieved(t_s, self.twin.achieved()[self.key_index])
                frame = np.concatenate([image, self.strip.frame(t_s)], axis=0)
            self.writer.write(frame)
            if k == self.frames // 2:
                self.middle = frame
        if self.recording is not None:
            self.recording.log_frame(t_s, image, self.renderer.camera)

    def finish(self) -> None:
        """Encode the video and write still.png (with `still`)."""
        from realm_sim.twin.render import write_png

        self.writer.close()
        if self.track is not None:
            self.track.unlink()
        if self.still:
            write_png(self.folder / STILL_FILE, self.middle)

    def __enter__(self) -> RunRender:
        return self

    def __exit__(self, *exc) -> None:
        if self.writer is not None:
            self.writer.close(ok=False)  # discards a partial video; a no-op once finished
        if self.recording is not None:
            self.recording.close()
