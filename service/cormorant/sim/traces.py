"""Seeded four-channel pressure traces with truth, modelled on seed 000 Fig. 6.

Fig. 6 (landing): a sharp rise at 1.1 s on contact, settling near 9 N, with hydrodynamic
fluctuation throughout. (Take-off): a sustained rise from 1.6 s as the vehicle presses down, then a
rapid drop to the empty baseline by 5.2 s. Real sensors have an empty-platform offset (tare) per
channel, white noise, and the platform itself sees flow noise; the vehicle's load spreads unevenly
over the four sensors and the fluctuation (1-5 Hz) is partly common, partly rocking.

Every generator returns a :class:`Trace` (stamps in seconds, forces in newtons, shape N x 4) and
its truth: the times at which each event *happened* (onsets), against which detection delays are
measured. "Settled" is when the vehicle's load (the landing's rise and bounce, from the
generator's own signal, without the fluctuation) comes to stay within ``SETTLE_BAND`` of its
settled value. The detector is never tuned to these: they are one plausible family among many.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

EVENT_TYPES = ("contact", "settled", "release_intent", "detached", "static_load")


@dataclass
class Trace:
    """One synthetic recording with its truth."""

    t: np.ndarray
    forces: np.ndarray
    truth: list[tuple[float, str]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    def truth_time(self, kind: str) -> float | None:
        for t, k in self.truth:
            if k == kind:
                return t
        return None

    def to_csv(self, path: Any) -> None:
        """Write ``t,p1,p2,p3,p4`` (seconds, newtons)."""
        data = np.column_stack([self.t, self.forces])
        np.savetxt(path, data, delimiter=",", header="t,p1,p2,p3,p4", comments="", fmt="%.6f")


def band_noise(n: int, fs: float, lo: float, hi: float, rms: float, rng: np.random.Generator):
    """Gaussian noise band-limited to [lo, hi] Hz with the given RMS (FFT shaping)."""
    if n == 0 or rms == 0:
        return np.zeros(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    spec[(freqs < lo) | (freqs > hi)] = 0.0
    x = np.fft.irfft(spec, n)
    s = x.std()
    return x * (rms / s) if s > 0 else x


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


SETTLE_BAND = 0.1  # the load has settled once it stays within this share of its settled value


def settled_at(t: np.ndarray, level: np.ndarray, after: float, before: float = np.inf) -> float:
    """When the vehicle's load ``level`` (its weight's share, 1 = settled; the landing's rise
    and bounce, without the fluctuation or noise) has come to stay within ``SETTLE_BAND`` of
    1, between ``after`` (the contact) and ``before`` (the next change, e.g. the press)."""
    sel = (t >= after) & (t < before)
    out = np.abs(level[sel] - 1.0) > SETTLE_BAND
    ts = t[sel]
    if not out.any():
        return float(ts[0]) if ts.size else float(after)
    last = int(np.flatnonzero(out)[-1])
    return float(ts[min(last + 1, ts.size - 1)])


def _platform(n: int, fs: float, rng: np.random.Generator, noise: dict[str, float]) -> np.ndarray:
    """Empty platform: per-channel tare, white sensor noise, flow noise (common + own)."""
    tare = rng.uniform(noise.get("tare_min", 0.0), noise.get("tare_max", 0.5), 4)
    sigma = rng.uniform(noise.get("sensor_min", 0.005), noise.get("sensor_max", 0.03), 4)
    flow = noise.get("flow_rms", rng.uniform(0.002, 0.01))
    common = band_noise(n, fs, 0.5, 5.0, flow, rng)
    f = np.empty((n, 4))
    for k in range(4):
        own = band_noise(n, fs, 0.5, 5.0, flow * 0.5, rng)
        f[:, k] = tare[k] + common + own + rng.normal(0.0, sigma[k], n)
    return f


def _weights(rng: np.random.Generator, asym: float = 0.3) -> np.ndarray:
    w = 1.0 + rng.uniform(-asym, asym, 4)
    return w / w.sum()


def landing_takeoff(
    seed: int,
    rate_hz: float = 200.0,
    load_n: float | None = None,
    t_contact: float | None = None,
    hold_s: float | None = None,
    push: float | None = None,
    fluctuation: float | None = None,
    press_s: float | None = None,
    drop_s: float | None = None,
    jitter_s: float = 0.015,
    tail_s: float = 2.0,
    noise: dict[str, float] | None = None,
) -> Trace:
    """Landing, locked hold, take-off push and lift-off (the full Fig. 6 cycle).

    ``load_n`` vehicle weight in water on the platform (random 3-20 N); ``push`` the take-off
    press-down as a fraction of the load (random 0.3-0.8); ``fluctuation`` the hydrodynamic
    fluctuation RMS as a fraction of the load (random 0.015-0.035).
    """
    rng = np.random.default_rng(seed)
    load = float(load_n if load_n is not None else rng.uniform(3.0, 20.0))
    tc = float(t_contact if t_contact is not None else rng.uniform(1.5, 3.0))
    hold = float(hold_s if hold_s is not None else rng.uniform(4.0, 8.0))
    pu = float(push if push is not None else rng.uniform(0.3, 0.8))
    fl = float(fluctuation if fluctuation is not None else rng.uniform(0.015, 0.035))
    rise_s = rng.uniform(0.02, 0.05)
    push_ramp = rng.uniform(0.08, 0.2)
    t_push = tc + hold
    press = float(press_s if press_s is not None else rng.uniform(1.0, 3.6))
    drop = float(drop_s if drop_s is not None else rng.uniform(0.1, 0.3))
    t_lift = t_push + press
    t_gone = t_lift + drop
    dur = t_gone + tail_s
    n = int(dur * rate_hz)
    t = np.arange(n) / rate_hz
    f = _platform(n, rate_hz, rng, noise or {})
    w = _weights(rng)
    fluct = band_noise(n, rate_hz, 1.0, 5.0, fl * load, rng)
    rock = band_noise(n, rate_hz, 1.0, 5.0, 0.5 * fl * load, rng)
    # landing bounce: damped oscillation after touchdown
    bounce_f = rng.uniform(6.0, 12.0)
    bounce_a = rng.uniform(0.1, 0.3)
    landed = np.zeros(n)  # the vehicle's weight share on the four sensors, 1 = settled
    for k in range(4):
        on = tc + rng.uniform(0.0, jitter_s)
        x = smoothstep((t - on) / rise_s)
        tau = np.maximum(t - on - rise_s, 0.0)
        bounce = bounce_a * np.exp(-tau / 0.15) * np.sin(2 * np.pi * bounce_f * tau) * (t > on)
        level = x * (1.0 + bounce)
        landed += w[k] * level
        level = level + pu * smoothstep((t - t_push) / push_ramp)
        off = smoothstep((t - t_lift) / drop)
        present = level * (1.0 - off)
        sign = 1.0 if k in (0, 1) else -1.0
        f[:, k] += present * (w[k] * load + w[k] * fluct + sign * 0.25 * rock)
    truth = [
        (tc, "contact"),
        (settled_at(t, landed, tc, t_push), "settled"),
        (t_push, "release_intent"),
        (t_gone, "detached"),
    ]
    info = dict(load_n=load, push=pu, fluctuation=fl, rate_hz=rate_hz, push_ramp_s=push_ramp)
    return Trace(t, f, truth, info)


def fig6(seed: int = 0, rate_hz: float = 200.0) -> Trace:
    """The Fig. 6 figures: contact at 1.1 s settling near 9 N; the take-off phase starts at 8 s
    (its own clock's zero), pressing from 1.6 s and back at the empty baseline by 5.2 s."""
    rng = np.random.default_rng(seed + 7919)
    takeoff = 8.0
    drop = 0.2
    return landing_takeoff(
        seed,
        rate_hz=rate_hz,
        load_n=9.0 + rng.uniform(-0.3, 0.3),
        t_contact=1.1,
        hold_s=takeoff + 1.6 - 1.1,
        press_s=5.2 - 1.6 - drop,
        drop_s=drop,
        push=rng.uniform(0.35, 0.6),
        fluctuation=rng.uniform(0.015, 0.025),
    )


def empty_noise(seed: int, duration_s: float, rate_hz: float = 200.0, **noise: float) -> Trace:
    """An empty platform under hydrodynamic flow noise: no event is true."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    return Trace(t, _platform(n, rate_hz, rng, noise), [], dict(rate_hz=rate_hz))


def locked_noise(
    seed: int, duration_s: float, rate_hz: float = 200.0, fluctuation: float | None = None
) -> Trace:
    """A vehicle landed and then held for ``duration_s`` under hydrodynamic fluctuation only.

    Truth: contact and settled; nothing after (a release intent or detachment would be false)."""
    rng = np.random.default_rng(seed)
    load = rng.uniform(3.0, 20.0)
    fl = fluctuation if fluctuation is not None else rng.uniform(0.015, 0.035)
    tc = 2.0
    n = int((tc + duration_s) * rate_hz)
    t = np.arange(n) / rate_hz
    f = _platform(n, rate_hz, rng, {})
    w = _weights(rng)
    fluct = band_noise(n, rate_hz, 1.0, 5.0, fl * load, rng)
    rock = band_noise(n, rate_hz, 1.0, 5.0, 0.5 * fl * load, rng)
    landed = np.zeros(n)
    for k in range(4):
        x = smoothstep((t - tc - rng.uniform(0, 0.015)) / 0.03)
        landed += w[k] * x
        sign = 1.0 if k in (0, 1) else -1.0
        f[:, k] += x * (w[k] * load + w[k] * fluct + sign * 0.25 * rock)
    truth = [(tc, "contact"), (settled_at(t, landed, tc), "settled")]
    return Trace(t, f, truth, dict(load_n=load, rate_hz=rate_hz))


def debris(
    seed: int, rate_hz: float = 200.0, load_n: float | None = None, duration_s: float = 10.0
) -> Trace:
    """Something that is not a live vehicle settles on the platform and stays: no fluctuation
    beyond the platform's own flow noise. Truth: contact, settled, static_load."""
    rng = np.random.default_rng(seed)
    load = float(load_n if load_n is not None else rng.uniform(0.5, 10.0))
    tc = rng.uniform(2.5, 4.0)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    f = _platform(n, rate_hz, rng, {})
    w = _weights(rng)
    landed = np.zeros(n)
    for k in range(4):
        x = smoothstep((t - tc - rng.uniform(0, 0.01)) / 0.03)
        landed += w[k] * x
        f[:, k] += x * w[k] * load
    t_settled = settled_at(t, landed, tc)
    truth = [(tc, "contact"), (t_settled, "settled"), (t_settled, "static_load")]
    return Trace(t, f, truth, dict(load_n=load, rate_hz=rate_hz))


def with_dead_channel(tr: Trace, channel: int, t_fail: float, mode: str = "stuck") -> Trace:
    """A copy where ``channel`` is stuck at its last value (``stuck``), reads 0 (``zero``) or
    reads electrical noise around 0 (``zero_noisy``, 1 mN std) from ``t_fail`` on."""
    f = tr.forces.copy()
    i = int(np.searchsorted(tr.t, t_fail))
    if i < f.shape[0]:
        if mode == "zero_noisy":
            f[i:, channel] = np.random.default_rng(channel).normal(0.0, 0.001, f.shape[0] - i)
        else:
            f[i:, channel] = 0.0 if mode == "zero" else f[max(i - 1, 0), channel]
    info = dict(tr.info, dead_channel=channel, dead_mode=mode, t_fail=t_fail)
    return Trace(tr.t.copy(), f, list(tr.truth), info)


def with_spikes(tr: Trace, count: int, seed: int, height_n: float | None = None) -> Trace:
    """A copy with ``count`` single-sample spikes (all channels at once), away from truth."""
    rng = np.random.default_rng(seed)
    f = tr.forces.copy()
    n = f.shape[0]
    h = height_n if height_n is not None else 5.0 * max(1.0, float(np.abs(f).max()))
    for i in rng.integers(0, n, count):
        f[i, :] += h * rng.choice([-1.0, 1.0])
    return Trace(tr.t.copy(), f, list(tr.truth), dict(tr.info, spikes=count))
