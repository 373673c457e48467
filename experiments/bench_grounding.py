"""Grounding benchmarks and the reference motions behind the default rate limits.

Usage:
    python experiments/bench_grounding.py            # throughput, Ruckig cost, limits table
    git show 26bc5b7:realm_sim/limiter.py > /tmp/limiter_base.py
    python experiments/bench_grounding.py --baseline /tmp/limiter_base.py   # also ground() with that limiter
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import time

import numpy as np
from ruckig import InputParameter, OutputParameter, Ruckig, Synchronization

from realm_sim import grounding, machine
from realm_sim import spec as spec_module
from realm_sim.data import synth
from realm_sim.grounding import retarget
from realm_sim.motion import FaceMotion

BLINK_S = 0.29  # raised-cosine blink duration (paper: 292 ms average)
FAST_CLOSE = 1 / 3  # fast-close blink: closed at one third of its duration
NOD_HZ, NOD_RAD = 2.0, 0.15
# limits = MARGIN x the reference motion's peaks (the issue allows up to about 1.5). The nod gets 1.5:
# the twin's neck servo adds ~27 ms of lag, so the limiter may add only ~20 ms to stay under 50 ms.
MARGIN = {"blink": 1.25, "fast-close blink": 1.25, "nod": 1.5}


def blink_shape(t_s: np.ndarray, duration_s: float = BLINK_S, close_fraction: float = 0.5) -> np.ndarray:
    """Blink activation in [0, 1]: a raised cosine, time-warped so it peaks at `close_fraction` of its span."""
    s = np.clip(t_s / duration_s, 0.0, 1.0)
    beta = (close_fraction - 0.5) * -np.pi / np.sin(np.pi * close_fraction) if close_fraction != 0.5 else 0.0
    w = s + (beta / np.pi) * np.sin(np.pi * s)
    return np.where((t_s >= 0) & (t_s <= duration_s), 0.5 * (1 - np.cos(2 * np.pi * w)), 0.0)


def reference_peaks() -> dict[str, tuple[float, float, float]]:
    """Peaks of the reference motions per channel group, in channel units (fine 100 kHz sampling)."""
    dt = 1e-5
    t = np.arange(-0.01, BLINK_S + 0.01, dt)
    inner = (t > 1e-3) & (t < BLINK_S - 1e-3)  # the raised cosine's start/end acceleration steps excluded
    out = {}
    for name, frac in (("blink", 0.5), ("fast-close blink", FAST_CLOSE)):
        x = blink_shape(t, BLINK_S, frac)
        v, a, j = (np.abs(d)[inner].max() for d in _derivs(x, dt))
        out[name] = (float(v), float(a), float(j))
    tn = np.arange(0, 1.0, dt)
    v, a, j = (np.abs(d)[100:-100].max() for d in _derivs(NOD_RAD * np.sin(2 * np.pi * NOD_HZ * tn), dt))
    out["nod"] = (float(v), float(a), float(j))
    return out


def _derivs(x, dt):
    v = np.gradient(x, dt)
    a = np.gradient(v, dt)
    return v, a, np.gradient(a, dt)


def limits_table(spec) -> list[tuple]:
    """Per channel: the reference motion, its travel, its peaks, and its MARGIN x peaks."""
    ref = reference_peaks()
    rows = []
    for c in spec.channels:
        travel = max(c.q_max - c.q0, c.q0 - c.q_min)  # full travel from q0 to the farther bound
        if c.name.startswith("head_"):
            motion, travel = "nod", 1.0  # nod peaks are already in rad
        elif c.name.startswith("eyelid_upper"):
            motion = "fast-close blink"  # the blink itself, its most demanding shape
        else:
            motion = "blink"  # an action as fast as a blink over the channel's full travel
        v, a, j = (travel * p for p in ref[motion])
        m = MARGIN[motion]
        rows.append((c.name, motion, travel, v, a, j, m * v, m * a, m * j))
    return rows


def bench_ruckig(dofs: int = 21, updates: int = 18000, hz: float = 300.0, ticks_per_target: int = 10):
    """Mean µs per Ruckig update for `dofs` DoFs, Synchronization.No, a new target every 10 ticks."""
    rng = np.random.default_rng(0)
    r, inp, out = Ruckig(dofs, 1 / hz), InputParameter(dofs), OutputParameter(dofs)
    inp.synchronization = Synchronization.No
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [5.0] * dofs, [100.0] * dofs, [3000.0] * dofs
    targets = np.cumsum(rng.normal(0, 0.02, (updates // ticks_per_target + 1, dofs)), axis=0).tolist()
    t0 = time.perf_counter()
    for k in range(updates):
        if k % ticks_per_target == 0:
            inp.target_position = targets[k // ticks_per_target]
        r.update(inp, out)
        out.pass_to_input(inp)
    return (time.perf_counter() - t0) / updates * 1e6


def listener_clip(seconds: float = 60.0, fps: float = 30.0, seed: int = 0) -> FaceMotion:
    """A listener's face motion as the synthetic benchmark draws it (sway, gaze, blinks, nods, brow raises,
    smiles after the speaker's cues): clip 0 of `realm-sim dataset synth --seed SEED`, `seconds` long."""
    x, head = synth.draw_clip(synth.SynthConfig(clips=3, seed=seed, fps=fps, duration_s=(seconds, seconds)),
                              0)["listener"]
    return FaceMotion(x, head, fps)


def random_clip(seconds: float = 60.0, fps: float = 30.0) -> FaceMotion:
    """A stress clip no face makes: all 52 blendshapes and the head wandering at once (smoothed noise)."""
    from scipy.ndimage import gaussian_filter1d
    rng = np.random.default_rng(0)
    frames = int(seconds * fps)
    x = gaussian_filter1d(np.clip(rng.normal(0.3, 0.2, (frames, 52)), 0, 1), 3, axis=0)
    head = gaussian_filter1d(rng.normal(0, 0.1, (frames, 3)), 5, axis=0)
    return FaceMotion(x, head, fps)


def bench_ground(clips: dict[str, FaceMotion], repeats: int = 5,
                 baseline: str | None = None) -> dict[tuple[str, str], tuple[float, float]]:
    """Best-of-`repeats` (wall, CPU) seconds of `ground` per (clip, limiter): this one, and the limiter module
    file `baseline` where given (the runs interleaved).

    CPU time (`time.process_time`) is what one core spends; wall time also counts waiting when other
    processes share the machine."""
    spec = spec_module.load_spec()
    rules = retarget.load_rules()
    limiters = {"this limiter": grounding.limiter}
    if baseline is not None:
        module_spec = importlib.util.spec_from_file_location("baseline_limiter", baseline)
        limiters[baseline] = importlib.util.module_from_spec(module_spec)
        module_spec.loader.exec_module(limiters[baseline])
    best = {(clip, name): (np.inf, np.inf) for clip in clips for name in limiters}
    try:
        for _ in range(repeats):
            for (clip, name) in best:
                grounding.limiter = limiters[name]
                t0, c0 = time.perf_counter(), time.process_time()
                grounding.ground(clips[clip], spec, rules)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                best[clip, name] = (min(best[clip, name][0], wall), min(best[clip, name][1], cpu))
    finally:
        grounding.limiter = limiters["this limiter"]
    return best


def causal_lag() -> list[tuple[float, float, float]]:
    """(frequency Hz, gain, delay ms) of the causal SG(5, 2) at 30 fps, and its white-noise gain."""
    from scipy.signal import freqz, savgol_coeffs
    fps = 30.0
    c = savgol_coeffs(5, 2, pos=4, use="dot")[::-1]  # impulse response, newest sample first
    rows = []
    for f in (0.5, 1.0, 2.0, 4.0, 6.0):
        w, h = freqz(c, worN=[2 * np.pi * f / fps])
        rows.append((f, float(abs(h[0])), float(-np.angle(h[0]) / (2 * np.pi * f) * 1e3)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="a limiter module file to time ground() with as well")
    args = parser.parse_args()
    spec = spec_module.load_spec()
    print(f"machine: {machine.cpu_model()}, python {platform.python_version()}")
    for name, (v, a, j) in reference_peaks().items():
        print(f"reference {name}: peak v {v:.3f}/s, a {a:.1f}/s^2, j {j:.0f}/s^3 (per unit travel; nod in rad)")
    print("channel, motion, travel, peak v, a, j, limit v, a, j (spec now: v, a, j)")
    for row in limits_table(spec):
        c = spec[row[0]]
        print(f"{row[0]}, {row[1]}, {row[2]:.2f}, " + ", ".join(f"{x:.4g}" for x in row[3:])
              + f" ({c.v_max:g}, {c.a_max:g}, {c.j_max:g})")
    print(f"Ruckig, 21 DoFs, Synchronization.No, 300 Hz, new target every 10 ticks: "
          f"{bench_ruckig():.2f} µs per update")
    clips = {"listener motion (synthetic benchmark)": listener_clip(), "random stress clip": random_clip()}
    for (clip, name), (wall, cpu) in bench_ground(clips, baseline=args.baseline).items():
        print(f"ground() ({name}), {clip}: 60 s of 30 fps motion, 21 channels, Ruckig at 300 Hz: "
              f"{wall:.3f} s wall, {cpu:.3f} s CPU (best of 5)")
    from scipy.signal import savgol_coeffs
    for f, gain, delay in causal_lag():
        print(f"causal SG(5,2) at 30 fps, {f:g} Hz: gain {gain:.3f}, delay {delay:.1f} ms")
    causal, centred = (np.sqrt((savgol_coeffs(5, 2, pos=pos) ** 2).sum()) for pos in (4, None))
    print(f"noise gain (rms out / rms in, white noise): causal {causal:.3f}, centred {centred:.3f}")


if __name__ == "__main__":
    main()
