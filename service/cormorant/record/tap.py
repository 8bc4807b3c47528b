"""Bus samples into a writer thread, without ever blocking a Zenoh callback.

Zenoh calls subscribers on its own threads; a recorder that compressed images or wrote files there
would stall the whole session. :class:`BusTap` only stamps the sample, decimates stereo pairs
(by key and arrival time, before their payload is even copied out of Zenoh's buffer) and appends
it to a queue bounded in bytes; a writer thread does the rest. When the queue is full the sample
is dropped and counted per key.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cormorant.bus.keys import STEREO
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.record.channels import split_key
from cormorant.record.images import Decimator

log = logging.getLogger("cormorant.record")


@dataclass(slots=True)
class Item:
    """One thing to write: a bus sample (``driver`` None) or a liveliness change."""

    key: str
    payload: bytes
    t: float
    driver: str | None = None
    alive: bool = False


class ByteQueue:
    """A FIFO bounded by the bytes it holds; ``put`` never blocks."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._items: deque[Item] = deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self.high_water = 0

    def put(self, item: Item, force: bool = False) -> bool:
        n = len(item.payload)
        with self._cond:
            if not force and self._bytes + n > self.max_bytes:
                return False
            self._items.append(item)
            self._bytes += n
            self.high_water = max(self.high_water, self._bytes)
            self._cond.notify()
            return True

    def get_batch(self, timeout: float, max_items: int = 256) -> list[Item]:
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            out = []
            while self._items and len(out) < max_items:
                it = self._items.popleft()
                self._bytes -= len(it.payload)
                out.append(it)
            return out

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    @property
    def nbytes(self) -> int:
        with self._cond:
            return self._bytes


class BusTap:
    """Subscribes ``key_expr`` (and the liveliness tokens) and feeds ``handle`` on one thread.

    ``handle(items)`` gets batches in arrival order; ``tick()`` is called at least every 0.2 s
    (for time-based flushing). ``is_control(key)`` marks keys that are never dropped (tiny,
    essential messages such as trial events).
    """

    def __init__(
        self,
        bus: Bus,
        key_expr: str,
        clock: Clock,
        handle: Callable[[list[Item]], None],
        tick: Callable[[], None],
        *,
        image_rate_hz: float,
        queue_bytes: int,
        is_control: Callable[[str], bool] = lambda key: False,
        watch_alive: bool = True,
        name: str = "recorder",
    ) -> None:
        self.bus = bus
        self.key_expr = key_expr
        self.clock = clock
        self._handle = handle
        self._tick = tick
        self._is_control = is_control
        self._watch_alive = watch_alive
        self.queue = ByteQueue(queue_bytes)
        self._decimators: dict[str, Decimator] = {}
        self._image_rate_hz = image_rate_hz
        self.received = 0
        self.received_per_key: Counter[str] = Counter()
        self.decimated = 0
        self.dropped: Counter[str] = Counter()
        self._handles: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._started = False
        self._closed = False
        self._lock = threading.Lock()

    # -- Zenoh side ---------------------------------------------------------------------------
    def _admit(self, key: str) -> bool:
        """Count a sample and decimate the stereo pairs, before the payload is copied out of
        Zenoh's buffer (:meth:`Bus.subscribe_raw`): a pair passed over costs no copy."""
        t = self.clock.now()
        with self._lock:
            self.received += 1
            self.received_per_key[key] += 1
            parsed = split_key(key)
            if parsed is not None and parsed[1] == STEREO:
                dec = self._decimators.get(key)
                if dec is None:
                    dec = self._decimators[key] = Decimator(self._image_rate_hz)
                if not dec.keep(t):
                    self.decimated += 1
                    return False
        return True

    def _on_sample(self, key: str, payload: bytes) -> None:
        """An admitted sample, stamped on arrival, into the queue (or counted as dropped)."""
        t = self.clock.now()
        if not self.queue.put(Item(key, payload, t), force=self._is_control(key)):
            with self._lock:
                self.dropped[key] += 1

    def _on_alive(self, driver: str, alive: bool) -> None:
        self.queue.put(Item("", b"", self.clock.now(), driver=driver, alive=alive), force=True)

    # -- writer side --------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            batch = self.queue.get_batch(0.2)
            if batch:
                try:
                    self._handle(batch)
                except Exception:  # a bad sample or a full disk must not end recording silently
                    log.exception("recorder failed to write a batch of %d", len(batch))
            try:
                self._tick()
            except Exception:
                log.exception("recorder flush failed")
            if self._stop.is_set() and len(self.queue) == 0:
                return

    def start(self) -> None:
        if self._started:
            return
        self._started = True
        self._thread.start()
        self._handles.append(
            self.bus.subscribe_raw(self.key_expr, self._on_sample, admit=self._admit)
        )
        if self._watch_alive:
            self._handles.append(self.bus.watch_alive(self._on_alive))

    def stop(self, timeout: float = 10.0) -> None:
        """Unsubscribe, write what is queued, stop the thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)
        self._stop.set()
        with self.queue._cond:
            self.queue._cond.notify_all()
        if self._started:
            self._thread.join(timeout)

    @property
    def dropped_total(self) -> int:
        with self._lock:
            return sum(self.dropped.values())
