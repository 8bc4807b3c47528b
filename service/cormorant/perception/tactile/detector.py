"""Tactile interaction-state recognition of seed 000 Sec. II.D-E, driven by sample stamps.

Four pressure channels are aggregated into one load ``p(t)`` (the healthy channels' sum, rescaled
by 4 / n_healthy). Two sliding windows over it, the reference window R (eq 9, length W_r, ending
W_d before now) and the detection window D (eq 10, length W_d), give means and standard deviations
from running sums carried across calls (O(1) per sample). The windows are in seconds of sample
time, so any rate >= 100 Hz and irregular stamps work.

Phases (internal) and the events between them::

    empty --sharp rise--> candidate --held confirm_s, all channels within the activation window-->
        contact (event) --stable W_r + W_d [and locked]--> settled (event, B = eq 11)
        settled --eta >= theta, rise--> rise --level >= (1 + theta) B held intent_s-->
        releasing (event release_intent) --load <= theta B held detach_s--> empty (event detached)
    candidate --channels not together--> occupied (a load, not a valid vehicle contact)
    any loaded phase --live fluctuation < live_fluctuation held static_s--> static (static_load)
    any loaded phase --gone--> empty (detached)

Every threshold is relative: the contact rise to the noise measured in R (with a floor at the
sensor resolution), release intent and detachment to B, the static-load test to the load. The
empty platform's offset (tare) is the reference window's mean just before the contact, per channel,
and every load is measured above it. What already lies on the deck (pebbles there before the
landing, or settling while the detector warms up) is part of that tare; the step of a load that
settled before the detector was warm is no noise of the empty platform either.

Batches: :meth:`TactileDetector.feed` computes the window statistics for a whole batch with
numpy, then walks the phase machine by jumping from one transition to the next, so feeding N
samples at once or one at a time yields the same events (cumulative sums are accumulated
sequentially and re-based at fixed sample counts, so even the rounding is the same).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cormorant.config import TactileConfig
from cormorant.msgs.types import TactileEvent
from cormorant.perception.tactile.runs import NAN, first_true, held_for, latch, run_start

EMPTY, CANDIDATE, OCCUPIED, CONTACT, SETTLED, RISE, RELEASING, STATIC = range(8)
PHASE_NAMES = (
    "empty",
    "candidate",
    "occupied",
    "contact",
    "settled",
    "rise",
    "releasing",
    "static",
)
STATE_NAMES = ("empty", "contact", "stable", "interaction")
S_EMPTY, S_CONTACT, S_STABLE, S_INTERACTION = range(4)
_LOADED = (OCCUPIED, CONTACT, SETTLED, RISE, RELEASING, STATIC)

REBASE_EVERY = 1 << 16  # running sums are re-based every this many samples (global index)
HEALTH_EVERY = 32  # channel health is judged on every 32nd sample (global index)
BLOCK = 16384  # the phase machine looks ahead at most this many samples at a time


@dataclass
class TactileSnapshot:
    """The detector's view after the last sample (what the bus result carries)."""

    stamp: float = NAN
    state: str = "empty"
    phase: str = "empty"
    total_n: float = 0.0
    eta: float = 0.0
    baseline_n: float | None = None
    tare_n: float = 0.0
    mu_ref_n: float = 0.0
    mu_det_n: float = 0.0
    channels_ok: tuple[bool, bool, bool, bool] = (True, True, True, True)
    valid: bool = True


@dataclass
class TactileTrace:
    """Per-sample outputs of one :meth:`TactileDetector.feed` call (when asked for)."""

    t: np.ndarray
    state: np.ndarray  # codes into STATE_NAMES
    eta: np.ndarray
    load_n: np.ndarray  # aggregate above the tare
    mu_ref_n: np.ndarray
    mu_det_n: np.ndarray
    baseline_n: np.ndarray  # NaN until B is taken
    tare_n: np.ndarray
    phase: np.ndarray  # codes into PHASE_NAMES


@dataclass
class _Seg:
    """Window statistics of one segment of samples with a fixed channel mask."""

    t: np.ndarray
    raw: np.ndarray
    mu_d: np.ndarray
    mu_r: np.ndarray
    sd_r: np.ndarray
    warm: np.ndarray
    # per-channel access for the candidate phase
    ib: np.ndarray
    ia_d: np.ndarray
    ia_r: np.ndarray
    sk: np.ndarray
    qk: np.ndarray
    kk: np.ndarray
    tt: np.ndarray  # stamps of the history + chunk (the index space of ib, ia_d, ia_r)
    s_agg: np.ndarray  # aggregate running sums in that index space
    # outputs
    state: np.ndarray = field(init=False)
    eta: np.ndarray = field(init=False)
    load: np.ndarray = field(init=False)
    tare: np.ndarray = field(init=False)
    base: np.ndarray = field(init=False)
    phase: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = self.t.size
        self.state = np.zeros(n, np.int8)
        self.eta = np.zeros(n)
        self.load = np.zeros(n)
        self.tare = np.zeros(n)
        self.base = np.full(n, NAN)
        self.phase = np.zeros(n, np.int8)

    def mu_d_channels(self, i: int, e: int) -> np.ndarray:
        """Per-channel detection-window means of positions [i, e), shape (e - i, 4)."""
        nd = (self.ib[i:e] - self.ia_d[i:e]).astype(float)[:, None]
        return (self.sk[self.ib[i:e]] - self.sk[self.ia_d[i:e]]) / nd + self.kk


class TactileDetector:
    """Interaction-state recognition on four pressure channels (seed 000 eqs 9-13).

    ``feed(t, forces)`` takes stamps (seconds, non-decreasing) and forces (N x 4, newtons) and
    returns the events they complete. ``set_locked`` tells it the clamp's lock state (the chart's
    leaf ``locked``); until it is called the detector infers "settled" on its own from a stable
    segment. Not thread-safe by itself except ``set_locked``; one feeder at a time.
    """

    def __init__(self, cfg: TactileConfig | None = None) -> None:
        self.cfg = cfg or TactileConfig()
        self._lock_mx = threading.Lock()
        self.reset()

    # -- public ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (a new run, or stamps that went backwards)."""
        c = self.cfg
        self._span = c.w_ref_s + c.w_det_s
        self._n_seen = 0
        self._t_first = NAN
        self._t_last = -math.inf
        self._ht = np.array([-math.inf])
        self._hf = np.zeros((1, 4))
        self._hs = np.zeros(1)
        self._hq = np.zeros(1)
        self._hsk = np.zeros((1, 4))
        self._hqk = np.zeros((1, 4))
        self._k = 0.0
        self._kk = np.zeros(4)
        self._ok = np.ones(4, bool)  # the mask in effect
        self._judged = np.ones(4, bool)  # the latest judgement (applies from the next sample)
        self._bad_run = np.full(4, NAN)
        self._good_run = np.full(4, NAN)
        self._ch_mu_r = np.zeros(4)  # per-channel reference means at the last health check
        self._floor = np.full(4, np.inf)  # lowest reference mean of each channel so far
        self._phase = EMPTY
        self._runs: dict[str, float] = {}
        self._informed = False
        self._locked = False
        self._pending_lock: bool | None = None
        self._t_lock = NAN
        self.baseline_n: float | None = None
        self._b = NAN
        self._sd_b = NAN
        self._t_b0 = NAN  # where the stable segment of B (eq 11) began
        self._b_final = True  # B no longer grows with the stable segment
        self._e_k = np.zeros(4)
        self._se_k = np.zeros(4)
        self._e = 0.0
        self._se = 0.0
        self._t_cand = NAN
        self._onset = np.full(4, NAN)
        self._t_onset = NAN
        self._t_rise = NAN
        self._sd_rise = 0.0
        self._t_entry = -math.inf
        self._l_max = 0.0
        self._episode_events = 0
        self._static_done = False
        self._last_tare = 0.0
        self._sd_empty = 0.0
        self._t_deck_step = -math.inf  # the last load change on the deck before it was warm
        self.snapshot = TactileSnapshot()
        self.trace: TactileTrace | None = None
        self._events: list[TactileEvent] = []

    def start_loaded(self, tare_n: Any, noise_n: float = 0.0) -> None:
        """Begin as if a vehicle had landed before the first sample, on an empty platform whose
        per-channel offsets were ``tare_n`` (noise std of the aggregate ``noise_n``).

        For recordings that start with the vehicle on the platform (the offline tool estimates
        the tare from the whole file). Call before the first :meth:`feed`.
        """
        if self._n_seen:
            raise RuntimeError("start_loaded() must come before the first sample")
        self._e_k = np.asarray(tare_n, float).reshape(4).copy()
        self._se_k = np.full(4, self.cfg.noise_floor_n)
        self._e = float(self._e_k.sum())
        self._se = float(max(noise_n, self._floor_agg()))
        self._sd_empty = self._se
        self._t_cand = -math.inf
        self._start_episode(-math.inf)
        self._enter(CONTACT, -math.inf)

    def set_locked(self, locked: bool) -> None:
        """The clamp is (not) locked; applied from the next sample fed. Thread-safe."""
        with self._lock_mx:
            self._pending_lock = bool(locked)

    @property
    def phase(self) -> str:
        return PHASE_NAMES[self._phase]

    @property
    def channels_ok(self) -> tuple[bool, bool, bool, bool]:
        # the ignore below: a tuple from a generator has no length for mypy; _ok has the four
        # channels
        return tuple(bool(x) for x in self._ok)  # type: ignore[return-value]

    def feed_one(self, t: float, forces: Any) -> list[TactileEvent]:
        """One sample (stamp in seconds, four forces in newtons)."""
        return self.feed(np.array([t], float), np.asarray(forces, float).reshape(1, 4))

    def feed(self, t: Any, forces: Any, trace: bool = False) -> list[TactileEvent]:
        """Process a batch; return the events it completes (in time order).

        With ``trace=True`` the per-sample outputs of this batch are left in :attr:`trace`.
        Raises ValueError on bad shapes, non-finite values or stamps going backwards.
        """
        t = np.ascontiguousarray(t, dtype=float).reshape(-1)
        f = np.ascontiguousarray(forces, dtype=float)
        if f.ndim != 2 or f.shape[1] != 4 or f.shape[0] != t.size:
            raise ValueError(f"forces must have shape ({t.size}, 4), got {f.shape}")
        if t.size and not (np.isfinite(t).all() and np.isfinite(f).all()):
            raise ValueError("stamps and forces must be finite numbers")
        if t.size and (t[0] < self._t_last or (t.size > 1 and bool(np.any(np.diff(t) < 0)))):
            raise ValueError("stamps must not go backwards")
        with self._lock_mx:
            pending, self._pending_lock = self._pending_lock, None
        if pending is not None and t.size:
            self._informed = True
            if pending and not self._locked:
                self._t_lock = float(t[0])
            if not pending:
                self._t_lock = NAN
            self._locked = pending
        self._events = []
        traces: list[_Seg] = []
        i = 0
        while i < t.size:
            if self._n_seen and self._n_seen % REBASE_EVERY == 0:
                self._rebase(channels=True)
            room = REBASE_EVERY - self._n_seen % REBASE_EVERY
            j = min(t.size, i + room)
            traces += self._chunk(t[i:j], f[i:j])
            i = j
        if trace:
            self.trace = _join(traces, t)
        events, self._events = self._events, []
        return events

    # -- running sums -------------------------------------------------------------------------
    def _aggregate(self, f: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Healthy channels summed (in channel order, elementwise: batch-independent), x 4/n."""
        a = np.zeros(f.shape[0])
        n = int(mask.sum())
        if n == 0:
            return a
        for k in range(4):
            if mask[k]:
                a += f[:, k]
        return a * (4.0 / n)

    def _sentinel(self, ht: np.ndarray, t_prev: float) -> int:
        """First history index any future window can need (the trimming rule)."""
        return max(0, int(np.searchsorted(ht, t_prev - self._span, "right")) - 1)

    def _rebase(self, channels: bool, upto: int | None = None) -> None:
        """Recompute the running sums of the retained history from zero with fresh shifts."""
        h = self._ht.size if upto is None else upto
        s0 = self._sentinel(self._ht[:h], float(self._ht[h - 1]))
        ht, hf = self._ht[s0:], self._hf[s0:]
        a = self._aggregate(hf, self._ok)
        self._k = float(a[-1]) if np.isfinite(self._ht[-1]) else 0.0
        d = a - self._k
        d[0] = 0.0
        self._hs = np.cumsum(d)
        self._hq = np.cumsum(d * d)
        if channels:
            self._kk = hf[-1].copy() if np.isfinite(ht[-1]) else np.zeros(4)
            dk = hf - self._kk
            dk[0] = 0.0
            self._hsk = np.cumsum(dk, axis=0)
            self._hqk = np.cumsum(dk * dk, axis=0)
        else:
            self._hsk, self._hqk = self._hsk[s0:], self._hqk[s0:]
        self._ht, self._hf = ht, hf

    def _trim(self) -> None:
        s0 = self._sentinel(self._ht, self._t_last)
        if s0 > 0:
            self._ht, self._hf = self._ht[s0:], self._hf[s0:]
            self._hs, self._hq = self._hs[s0:], self._hq[s0:]
            self._hsk, self._hqk = self._hsk[s0:], self._hqk[s0:]

    # -- one chunk (no periodic re-base inside) -------------------------------------------------
    def _chunk(self, t: np.ndarray, f: np.ndarray) -> list[_Seg]:
        c = self.cfg
        n = t.size
        if math.isnan(self._t_first):
            self._t_first = float(t[0])
        h = self._ht.size
        g0 = self._n_seen
        dk = f - self._kk
        tt = np.concatenate([self._ht, t])
        sk = _extend_cumsum(self._hsk, dk)
        qk = _extend_cumsum(self._hqk, dk * dk)
        ib = np.arange(h, h + n)
        ia_d = _last_at_or_before(tt, t - c.w_det_s, h)
        ia_r = _last_at_or_before(tt, t - self._span, h)
        warm = (t - self._t_first) >= self.cfg.w_det_s + min(self.cfg.warmup_s, self.cfg.w_ref_s)

        # channel health on the grid of global indices, applied from the next sample
        masks, src, grid_mu = self._health(t, sk, qk, ib, ia_d, ia_r, warm, g0)

        # history grows by the whole chunk; aggregate sums are filled segment by segment
        self._ht = tt
        self._hf = np.vstack([self._hf, f])
        self._hsk, self._hqk = sk, qk
        s_full = np.concatenate([self._hs, np.empty(n)])
        q_full = np.concatenate([self._hq, np.empty(n)])
        segs: list[_Seg] = []
        cuts = np.flatnonzero((masks[1:] != masks[:-1]).any(axis=1)) + 1
        bounds = [0, *cuts.tolist(), n]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            m = masks[a]
            if not (m == self._ok).all():
                self._hs, self._hq = s_full[: h + a], q_full[: h + a]
                old = self._ok.copy()
                self._ok = m.copy()
                # re-base the aggregate sums for the new mask over what windows still need
                ht_keep, hf_keep = self._ht, self._hf
                hsk_keep, hqk_keep = self._hsk, self._hqk
                self._ht, self._hf = tt[: h + a], self._hf[: h + a]
                self._hsk, self._hqk = sk[: h + a], qk[: h + a]
                s0 = self._sentinel(self._ht, float(self._ht[-1]))
                self._rebase(channels=False)
                pad = s0
                s_full[:pad] = 0.0
                q_full[:pad] = 0.0
                s_full[pad : h + a] = self._hs
                q_full[pad : h + a] = self._hq
                self._ht, self._hf, self._hsk, self._hqk = ht_keep, hf_keep, hsk_keep, hqk_keep
                ch_mu = grid_mu[src[a]] if src[a] >= 0 else self._ch_mu_r
                self._on_mask_change(old, ch_mu, float(t[a]))
            raw = self._aggregate(f[a:b], self._ok)
            d = raw - self._k
            base_s = s_full[h + a - 1]
            base_q = q_full[h + a - 1]
            # sequential accumulation from the carried sum: the same rounding for any batching
            s_full[h + a - 1] = base_s
            s_full[h + a : h + b] = d
            np.cumsum(s_full[h + a - 1 : h + b], out=s_full[h + a - 1 : h + b])
            q_full[h + a - 1] = base_q
            q_full[h + a : h + b] = d * d
            np.cumsum(q_full[h + a - 1 : h + b], out=q_full[h + a - 1 : h + b])
            seg = self._stats(t[a:b], raw, s_full, q_full, ib[a:b], ia_d[a:b], ia_r[a:b])
            seg.warm = warm[a:b]
            seg.sk, seg.qk = sk, qk
            seg.tt, seg.s_agg = tt, s_full
            self._phases(seg)
            segs.append(seg)
        self._hs, self._hq = s_full, q_full
        if grid_mu.size:
            self._ch_mu_r = grid_mu[-1].copy()
        self._n_seen += n
        self._t_last = float(t[-1])
        self._trim()
        return segs

    def _stats(
        self,
        t: np.ndarray,
        raw: np.ndarray,
        s: np.ndarray,
        q: np.ndarray,
        ib: np.ndarray,
        ia_d: np.ndarray,
        ia_r: np.ndarray,
    ) -> _Seg:
        nd = (ib - ia_d).astype(float)
        nr = (ia_d - ia_r).astype(float)
        mu_d = (s[ib] - s[ia_d]) / nd + self._k
        with np.errstate(invalid="ignore", divide="ignore"):
            m_r = (s[ia_d] - s[ia_r]) / nr
            v_r = (q[ia_d] - q[ia_r]) / nr - m_r * m_r
        mu_r = m_r + self._k
        sd_r = np.sqrt(np.maximum(v_r, 0.0))
        warm = np.ones(t.size, bool)
        return _Seg(t, raw, mu_d, mu_r, sd_r, warm, ib, ia_d, ia_r, s, s, self._kk, s, s)

    def _health(
        self,
        t: np.ndarray,
        sk: np.ndarray,
        qk: np.ndarray,
        ib: np.ndarray,
        ia_d: np.ndarray,
        ia_r: np.ndarray,
        warm: np.ndarray,
        g0: int,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-sample channel masks (n, 4): flat or zero channels held dead_s are dropped."""
        c = self.cfg
        n = t.size
        first = (-g0) % HEALTH_EVERY
        gp = np.arange(first, n, HEALTH_EVERY)
        gp = gp[warm[gp]] if gp.size else gp
        masks = np.empty((n, 4), bool)
        src = np.full(n, -1)
        if gp.size == 0:
            masks[:] = self._judged
            return masks, src, np.empty((0, 4))
        nr = (ia_d[gp] - ia_r[gp]).astype(float)[:, None]
        # a window without samples (the stream stalled) has no statistics: NaN, which no test
        # below calls flat or zero, and which the floor skips
        with np.errstate(divide="ignore", invalid="ignore"):
            m = (sk[ia_d[gp]] - sk[ia_r[gp]]) / nr
            v = (qk[ia_d[gp]] - qk[ia_r[gp]]) / nr - m * m
        sd = np.sqrt(np.maximum(v, 0.0))
        mu = m + self._kk
        tg = t[gp]
        ok_g = np.empty((gp.size, 4), bool)
        sd_others = _median_of_others(sd)
        # "the others are loaded": above the lowest level each has shown (its tare, or less)
        floor = np.fmin.accumulate(np.vstack([self._floor[None, :], mu]), axis=0)[1:]
        self._floor = floor[-1].copy()
        mu_others = _median_of_others(mu - floor)
        for k in range(4):
            sd_o, mu_o = sd_others[:, k], mu_others[:, k]
            flat = (sd[:, k] <= c.flat_ratio * sd_o) & (sd_o > 0)
            zero = (np.abs(mu[:, k]) <= c.zero_n) & (mu_o >= 50.0 * c.zero_n)
            bad = flat | zero
            if not bad.any() and self._judged[k]:  # healthy throughout: nothing to decide
                self._bad_run[k] = NAN
                if math.isnan(self._good_run[k]):
                    self._good_run[k] = tg[0]
                ok_g[:, k] = True
                continue
            held_bad, rs_b = held_for(bad, tg, float(self._bad_run[k]))
            held_good, rs_g = held_for(~bad, tg, float(self._good_run[k]))
            self._bad_run[k] = rs_b[-1]
            self._good_run[k] = rs_g[-1]
            dead = latch(held_bad >= c.dead_s, held_good >= c.dead_s, not self._judged[k])
            ok_g[:, k] = ~dead
        if (ok_g == self._judged).all():  # no change of judgement in this chunk
            masks[:] = self._judged
            return masks, src, mu
        # sample p uses the judgement of the last grid point before it
        is_grid = np.zeros(n, np.int64)
        is_grid[gp] = 1
        src = np.empty(n, np.int64)
        src[0] = -1
        np.cumsum(is_grid[:-1], out=src[1:])
        src[1:] -= 1
        masks[:] = self._judged
        has = src >= 0
        masks[has] = ok_g[src[has]]
        self._judged = ok_g[-1].copy()
        return masks, src, mu

    def _on_mask_change(self, old: np.ndarray, ch_mu: np.ndarray, t: float) -> None:
        """Carry the tare and B over to the new channel set (ratio of reference-window loads)."""
        new = self._ok
        n_old, n_new = int(old.sum()), int(new.sum())
        if self._phase == CANDIDATE:
            self._enter(EMPTY, t)
        if self._phase == OCCUPIED and n_new >= self.cfg.min_channels and self._episode_events == 0:
            # the channel that did not activate was dead: the others may have landed together
            on = self._onset[new]
            if np.isfinite(on).all() and on.max() - on.min() <= self.cfg.activation_window_s:
                self._emit(
                    t,
                    "contact",
                    onset_t=round(self._t_cand, 6),
                    tare_n=round(float(self._e_k[new].sum() * 4.0 / n_new), 6),
                    channels=[bool(x) for x in new],
                    late=True,
                )
                self._enter(CONTACT, t)
        if self._phase not in _LOADED or n_new == 0 or n_old == 0:
            return
        load_old = (ch_mu[old] - self._e_k[old]).sum() * 4.0 / n_old
        load_new = (ch_mu[new] - self._e_k[new]).sum() * 4.0 / n_new
        self._e = float(self._e_k[new].sum() * 4.0 / n_new)
        self._se = float(np.sqrt((self._se_k[new] ** 2).sum()) * 4.0 / n_new)
        if load_old > 0 and load_new > 0:
            r = load_new / load_old
            self._l_max *= r
            if not math.isnan(self._b):
                self._b *= r
                self._sd_b *= r
                self.baseline_n = self._b

    # -- the phase machine ----------------------------------------------------------------------
    def _emit(self, t: float, kind: str, **detail: Any) -> None:
        plain = {k: float(v) if isinstance(v, np.floating) else v for k, v in detail.items()}
        self._events.append(TactileEvent(t=float(t), type=kind, detail=plain))
        self._episode_events += 1

    def _enter(self, phase: int, t: float) -> None:
        if phase == EMPTY and self._phase != CANDIDATE:
            self._sd_empty = 0.0
        self._phase = phase
        self._t_entry = t
        for name in ("stable", "level", "rearm", "up"):
            self._runs.pop(name, None)

    def _run(self, name: str) -> float:
        return self._runs.get(name, NAN)

    def _phases(self, s: _Seg) -> None:
        n = s.t.size
        i = 0
        handlers = {
            EMPTY: self._h_empty,
            CANDIDATE: self._h_candidate,
        }
        block = 256  # small after a transition (the next may be near), doubling up to BLOCK
        while i < n:
            e = min(n, i + block)
            handler = handlers.get(self._phase, self._h_loaded)
            nxt = handler(s, i, e)
            block = min(2 * block, BLOCK) if nxt == e else 256
            i = nxt
        last = n - 1
        st = int(s.state[last])
        self.snapshot = TactileSnapshot(
            stamp=float(s.t[last]),
            state=STATE_NAMES[st],
            phase=PHASE_NAMES[self._phase],
            total_n=float(s.load[last]),
            eta=float(s.eta[last]),
            baseline_n=None if math.isnan(self._b) else self._b,
            tare_n=float(s.tare[last]),
            mu_ref_n=float(s.mu_r[last] - s.tare[last]) if np.isfinite(s.mu_r[last]) else 0.0,
            mu_det_n=float(s.mu_d[last] - s.tare[last]),
            channels_ok=self.channels_ok,
            valid=self._phase != OCCUPIED and int(self._ok.sum()) >= self.cfg.min_channels,
        )

    def _floor_agg(self) -> float:
        n = max(1, int(self._ok.sum()))
        return self.cfg.noise_floor_n * 4.0 / math.sqrt(n)

    def _h_empty(self, s: _Seg, i: int, e: int) -> int:
        c = self.cfg
        mu_d, mu_r, sd_r = s.mu_d[i:e], s.mu_r[i:e], s.sd_r[i:e]
        tare = mu_r.copy()
        # fill the tare output with the running empty reference
        fin = np.isfinite(tare)
        if not fin.all():
            idx = np.where(fin, np.arange(tare.size), -1)
            np.maximum.accumulate(idx, out=idx)
            tare = np.where(idx >= 0, tare[np.maximum(idx, 0)], self._last_tare)
        ok_n = int(self._ok.sum()) >= c.min_channels
        # a load that comes or goes before the detector is warm (pebbles settling on the deck as
        # it starts) is no contact it could judge: it is part of the empty platform, and its
        # step is no noise of it. Such a step moves D away from R as a contact would.
        t_seg = s.t[i:e]
        with np.errstate(invalid="ignore"):
            moved = np.abs(mu_d - mu_r) > c.k_sigma * np.maximum(sd_r, self._floor_agg())
        step_t = np.where(~s.warm[i:e] & moved, t_seg, -math.inf)
        step_t = np.maximum(np.maximum.accumulate(step_t), self._t_deck_step) if e > i else step_t
        # the empty platform's noise: peak of the reference std once R holds only empty samples
        # of the deck as it is now
        since = np.maximum(step_t, self._t_entry)
        quiet = s.warm[i:e] & ((t_seg - self._span) >= since) & np.isfinite(sd_r)
        peak = np.maximum.accumulate(np.where(quiet, sd_r, 0.0)) if e > i else sd_r
        peak = np.maximum(peak, self._sd_empty)
        # (the same noise the candidate is then held to, so it cannot fail on its first sample)
        thr = c.k_sigma * np.maximum(np.maximum(sd_r, peak), self._floor_agg())
        cand = s.warm[i:e] & ((mu_d - mu_r) > thr) if ok_n else np.zeros(e - i, bool)
        j = first_true(cand)
        stop = e if j < 0 else i + j
        sl = slice(i, stop)
        s.state[sl] = S_EMPTY
        s.phase[sl] = EMPTY
        s.tare[sl] = tare[: stop - i]
        s.load[sl] = s.raw[sl] - s.tare[sl]
        if stop > i:
            self._last_tare = float(tare[stop - i - 1])
        if j < 0:
            self._sd_empty = float(peak[-1])
            self._t_deck_step = float(step_t[-1]) if e > i else self._t_deck_step
            return e
        self._sd_empty = float(peak[j])
        self._t_deck_step = float(step_t[j])
        # freeze the empty reference of each channel and of the aggregate at the candidate
        jj = i + j
        self._freeze_tare(s, jj)
        self._t_cand = float(s.t[jj])
        self._onset[:] = NAN
        self._enter(CANDIDATE, float(s.t[jj]))
        return jj

    def _freeze_tare(self, s: _Seg, j: int) -> None:
        """Empty baseline per channel and aggregate: the reference window at the candidate."""
        c = self.cfg
        # per-channel reference stats from the channel sums (window ending W_d before t_j)
        ia_d, ia_r = int(s.ia_d[j]), int(s.ia_r[j])
        nr = max(1, ia_d - ia_r)
        sk, qk = s.sk, s.qk
        m = (sk[ia_d] - sk[ia_r]) / nr
        v = (qk[ia_d] - qk[ia_r]) / nr - m * m
        self._e_k = m + self._kk
        self._se_k = np.maximum(np.sqrt(np.maximum(v, 0.0)), c.noise_floor_n)
        self._e = float(s.mu_r[j])
        self._se = float(max(s.sd_r[j], self._sd_empty, self._floor_agg()))

    def _h_candidate(self, s: _Seg, i: int, e: int) -> int:
        c = self.cfg
        t = s.t[i:e]
        up = (s.mu_d[i:e] - self._e) > c.k_sigma * self._se
        mdk = s.mu_d_channels(i, e)
        act = (mdk - self._e_k) > c.k_sigma * self._se_k
        act[:, ~self._ok] = False
        onset = np.empty((e - i, 4))
        for k in range(4):
            if not math.isnan(self._onset[k]):
                onset[:, k] = self._onset[k]
                continue
            fk = first_true(act[:, k])
            onset[:, k] = np.inf
            if fk >= 0:
                onset[fk:, k] = t[fk]
        healthy = self._ok
        all_act = np.isfinite(onset[:, healthy]).all(axis=1)
        first_on = onset[:, healthy].min(axis=1)
        last_on = np.where(all_act, onset[:, healthy].max(axis=1), np.inf)
        with np.errstate(invalid="ignore"):
            spread_ok = (last_on - first_on) <= c.activation_window_s
        confirm = (t - self._t_cand >= c.confirm_s) & all_act & spread_ok
        invalid = np.isfinite(first_on) & ~all_act & ((t - first_on) > c.activation_window_s)
        invalid |= all_act & ~spread_ok
        fail = ~up
        s.state[i:e] = S_EMPTY
        s.phase[i:e] = CANDIDATE
        s.tare[i:e] = self._e
        s.load[i:e] = s.raw[i:e] - self._e
        jf, ji, jc = first_true(fail), first_true(invalid), first_true(confirm)
        cands = [(j, k) for k, j in ((0, jf), (1, ji), (2, jc)) if j >= 0]
        if not cands:
            self._onset = np.where(np.isfinite(onset[-1]), onset[-1], NAN)
            return e
        j, kind = min(cands)
        jj = i + j
        tj = float(s.t[jj])
        if kind == 0:
            self._enter(EMPTY, tj)
            return jj + 1
        self._onset = np.where(np.isfinite(onset[j]), onset[j], NAN)
        self._start_episode(tj)
        if kind == 1:
            self._enter(OCCUPIED, tj)
        else:
            self._emit(
                tj,
                "contact",
                onset_t=round(self._t_cand, 6),
                tare_n=round(self._e, 6),
                channels=[bool(x) for x in healthy],
            )
            self._enter(CONTACT, tj)
        return jj + 1

    def _start_episode(self, t: float) -> None:
        self._t_onset = self._t_cand
        self._l_max = 0.0
        self._episode_events = 0
        self._static_done = False
        self._b = NAN
        self._runs.pop("gone", None)
        self._runs.pop("static", None)

    def _window_mean(
        self, s: _Seg, i: int, e: int, start: np.ndarray | float, end: float | None = None
    ) -> np.ndarray:
        """Mean aggregate (with the tare) of the samples after ``start`` up to each position in
        [i, e) (up to ``end`` at the latest), from the running sums; NaN when none."""
        t = s.t[i:e]
        ib = s.ib[i:e]
        if end is not None:
            ib = np.minimum(ib, np.searchsorted(s.tt, end, "right") - 1)
        ia = np.searchsorted(s.tt, np.broadcast_to(start, t.shape), "right") - 1
        ia = np.maximum(ia, 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (s.s_agg[ib] - s.s_agg[ia]) / (ib - ia) + self._k

    def _h_loaded(self, s: _Seg, i: int, e: int) -> int:
        """All phases with something on the platform share detachment and the static test."""
        c = self.cfg
        ph = self._phase
        t = s.t[i:e]
        mu_d, mu_r, sd_r = s.mu_d[i:e], s.mu_r[i:e], s.sd_r[i:e]
        load_d = mu_d - self._e
        load_r = mu_r - self._e
        has_b = not math.isnan(self._b)
        lref: np.ndarray | None = None
        gone_thr: float | np.ndarray
        if has_b:
            gone_thr = max(c.k_sigma * self._se, c.theta * self._b)
        else:
            lr = np.where(np.isfinite(load_r), load_r, 0.0)
            lref = np.maximum.accumulate(np.maximum(lr, self._l_max))
            gone_thr = np.maximum(c.k_sigma * self._se, c.theta * lref)
        gone = load_d <= gone_thr
        h_gone, rs_gone = held_for(gone, t, self._run("gone"))
        detached = h_gone >= c.detach_s
        se = c.empty_noise_margin * self._se
        rs_st: np.ndarray | None = None
        if self._static_done:
            static = np.zeros(e - i, bool)
        else:
            # live fluctuation sqrt(std_R^2 - se^2) / load below live_fluctuation, squared
            with np.errstate(invalid="ignore"):
                lf = c.live_fluctuation * load_r
                static_c = (load_r > gone_thr) & (sd_r * sd_r - se * se < lf * lf)
            if t[0] - self._span < self._t_onset:
                static_c &= (t - self._span) >= self._t_onset
            h_st, rs_st = held_for(static_c, t, self._run("static"))
            static = h_st >= c.static_s
        diff = mu_d - mu_r
        with np.errstate(invalid="ignore", divide="ignore"):
            if has_b:
                rel = diff / self._b
                eta = np.abs(rel)
            else:
                eta = np.abs(diff) / np.maximum(load_r, 1e-12)
                rel = eta
        eta = np.where(np.isfinite(eta), eta, 0.0)
        locked_ok = self._locked or not self._informed
        # phase-specific exits: (index array, name)
        exits: list[tuple[int, str]] = []
        extra: dict[str, np.ndarray] = {}
        extra_b: np.ndarray | None = None  # B at each sample while it is still being taken
        if ph == CONTACT:
            # settled: the load (the detection window's mean) stays within theta of its running
            # mean over the settle window S = the last settle_s, for settle_s, with S wholly
            # after the contact's onset
            load_s = self._window_mean(s, i, e, t - c.settle_s) - self._e
            with np.errstate(invalid="ignore"):
                stable = (load_s > gone_thr) & (np.abs(load_d - load_s) < c.theta * load_s)
            since = max(self._t_onset + c.settle_s, self._t_entry)
            if self._informed:
                stable &= self._locked
                since = max(since, self._t_lock) if self._locked else since
            h_sb, rs_sb = held_for(stable, t, self._run("stable"), since)
            extra["stable"] = rs_sb
            exits.append((first_true(h_sb >= c.settle_s), "settled"))
        elif ph == SETTLED:
            if self._informed and not self._locked:
                exits.append((0, "unlocked"))
            if not self._b_final:
                # eq 11 over the stable segment so far (at most W_r long): B grows more exact
                # while the vehicle sits; until R holds only that segment, it is the reference
                b_now = self._window_mean(s, i, e, self._t_b0, self._t_b0 + c.w_ref_s) - self._e
                ref = np.where(t - self._span >= self._t_b0, mu_r, b_now + self._e)
                with np.errstate(invalid="ignore", divide="ignore"):
                    rel = (mu_d - ref) / b_now
                    eta = np.where(np.isfinite(rel), np.abs(rel), 0.0)
                extra_b = b_now
            exits.append((first_true((rel >= c.theta) & locked_ok), "rise"))
        elif ph == RISE:
            if self._informed and not self._locked:
                exits.append((0, "unlocked"))
            level = (load_d - self._b) >= max(c.theta * self._b, c.k_intent * self._sd_rise)
            h_lv, rs_lv = held_for(level, t, self._run("level"), self._t_rise)
            extra["level"] = rs_lv
            exits.append((first_true(h_lv >= c.intent_s), "intent"))
            exits.append((first_true(~level & (t - self._t_rise >= c.intent_grace_s)), "fail"))
        elif ph == RELEASING:
            back = (np.abs(load_d - self._b) < c.theta * self._b) & locked_ok
            h_bk, rs_bk = held_for(back, t, self._run("rearm"), self._t_entry)
            extra["rearm"] = rs_bk
            exits.append((first_true(h_bk >= c.rearm_s), "rearm"))
        exits.append((first_true(detached), "detached"))
        if ph != STATIC:
            exits.append((first_true(static), "static"))
        exits = [(j, k) for j, k in exits if j >= 0]
        prio = {"detached": 0, "static": 1, "unlocked": 2}
        stop = e
        kind = ""
        if exits:
            j, kind = min(exits, key=lambda x: (x[0], prio.get(x[1], 3)))
            stop = i + j + 1
        # outputs
        m = stop - i
        sl = slice(i, stop)
        s.tare[sl] = self._e
        s.phase[sl] = ph
        s.load[sl] = s.raw[sl] - self._e
        s.eta[sl] = eta[:m]
        if extra_b is not None:
            b_last = float(extra_b[m - 1])
            if math.isfinite(b_last) and b_last > 0:
                self._b = self.baseline_n = b_last
            if t[m - 1] >= self._t_b0 + c.w_ref_s or kind == "rise":
                self._b_final = True
        if has_b:
            s.state[sl] = np.where(eta[:m] >= c.theta, S_INTERACTION, S_STABLE)
            s.base[sl] = self._b if extra_b is None else extra_b[:m]
        else:
            s.state[sl] = S_CONTACT
        if lref is not None:
            self._l_max = float(lref[m - 1])
        # carries at the last processed position
        self._runs["gone"] = float(rs_gone[m - 1])
        if rs_st is not None:
            self._runs["static"] = float(rs_st[m - 1])
        for name, rs in extra.items():
            self._runs[name] = float(rs[m - 1])
        if not kind:
            return e
        jj = stop - 1
        tj = float(s.t[jj])
        if kind == "detached":
            if self._episode_events:
                self._emit(tj, "detached", load_n=round(float(load_d[m - 1]), 6))
            self._enter(EMPTY, tj)
        elif kind == "static":
            self._static_done = True
            sdj, lj = float(sd_r[m - 1]), float(load_r[m - 1])
            live = math.sqrt(max(sdj * sdj - se * se, 0.0)) / lj
            self._emit(
                tj,
                "static_load",
                load_n=round(lj, 6),
                fluctuation=round(live, 6),
            )
            self._enter(STATIC, tj)
        elif kind == "settled":
            # B (eq 11) over the settle window to begin with, then over the stable segment
            self._t_b0 = tj - c.settle_s
            self._b_final = False
            self._b = float(self._window_mean(s, m - 1 + i, m + i, tj - c.settle_s)[0] - self._e)
            self._sd_b = float(sd_r[m - 1])
            self.baseline_n = self._b
            fl = math.sqrt(max(self._sd_b**2 - self._se**2, 0.0)) / self._b
            self._emit(tj, "settled", baseline_n=round(self._b, 6), fluctuation=round(fl, 6))
            self._enter(SETTLED, tj)
        elif kind == "rise":
            self._t_rise = tj
            self._sd_rise = float(sd_r[m - 1]) if np.isfinite(sd_r[m - 1]) else 0.0
            self._enter(RISE, tj)
        elif kind == "intent":
            rise = float(load_d[m - 1] - self._b) / self._b
            self._emit(tj, "release_intent", onset_t=round(self._t_rise, 6), rise=round(rise, 6))
            self._enter(RELEASING, tj)
        elif kind == "fail" or kind == "rearm":
            self._enter(SETTLED, tj)
        elif kind == "unlocked":
            self._enter(RELEASING, tj)
        return stop


def _last_at_or_before(tt: np.ndarray, q: np.ndarray, h: int) -> np.ndarray:
    """``searchsorted(tt, q, "right") - 1`` for sorted ``tt`` and ``q``; exact, and faster for
    evenly spaced stamps: an arithmetic guess is verified and only misses are searched."""
    n = tt.size - h
    if n < 64:
        return np.searchsorted(tt, q, "right") - 1
    t0 = tt[h]
    dt = (tt[-1] - t0) / (n - 1)
    if not dt > 0:
        return np.searchsorted(tt, q, "right") - 1
    g = np.floor((q - t0) / dt).astype(np.int64) + h
    np.clip(g, 0, tt.size - 2, out=g)
    ok = (tt[g] <= q) & (q < tt[g + 1])
    if not ok.all():
        bad = ~ok
        g[bad] = np.searchsorted(tt, q[bad], "right") - 1
    # a query at or after the last stamp, or before the first
    g[q >= tt[-1]] = tt.size - 1
    g[q < tt[0]] = -1
    return g


def _extend_cumsum(hist: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``hist`` followed by the running sum of ``d`` continued from ``hist[-1]`` (sequentially)."""
    h = hist.shape[0]
    out = np.empty((h + d.shape[0], *hist.shape[1:]))
    out[:h] = hist
    out[h:] = d
    np.cumsum(out[h - 1 :], axis=0, out=out[h - 1 :])
    return out


def _median_of_others(x: np.ndarray) -> np.ndarray:
    """For an (n, 4) array: at [i, k] the median of row i without column k.

    With the row sorted s0 <= s1 <= s2 <= s3, dropping one of the two lowest leaves s2 as the
    median, dropping one of the two highest leaves s1 (ties give the same value either way).
    """
    srt = np.sort(x, axis=1)
    return np.where(x <= srt[:, 1:2], srt[:, 2:3], srt[:, 1:2])


def _join(segs: list[_Seg], t: np.ndarray) -> TactileTrace:
    def cat(name: str) -> np.ndarray:
        if not segs:
            return np.empty(0)
        return np.concatenate([getattr(s, name) for s in segs])

    mu_r = cat("mu_r")
    tare = cat("tare")
    return TactileTrace(
        t=t.copy(),
        state=cat("state").astype(np.int8),
        eta=cat("eta"),
        load_n=cat("load"),
        mu_ref_n=mu_r - tare,
        mu_det_n=cat("mu_d") - tare,
        baseline_n=cat("base"),
        tare_n=tare,
        phase=cat("phase").astype(np.int8),
    )


__all__ = [
    "PHASE_NAMES",
    "STATE_NAMES",
    "TactileDetector",
    "TactileSnapshot",
    "TactileTrace",
    "run_start",
]
