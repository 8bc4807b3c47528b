"""A one-slot mailbox and worker thread: perception runs on the newest stereo pair only.

Why: on a small computer a pipeline can be slower than the camera. A queue would make every
result later than the one before; keeping only the newest pair bounds the lag to one frame. A pair
replaced before it was taken counts as dropped. The gear and marker nodes both use it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from cormorant.msgs.stereo import StereoPair


class NewestFrameWorker:
    """Calls ``handle(pair)`` in a thread of its own with the newest pair offered."""

    def __init__(self, name: str, handle: Callable[[StereoPair], None]) -> None:
        self._name = name
        self._handle = handle
        self._cond = threading.Condition()
        self._pending: StereoPair | None = None
        self._stop = False
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []
        self.received = 0
        self.dropped = 0
        self.last_received_stamp: float | None = None

    def offer(self, pair: StereoPair) -> None:
        """Called from the bus callback: never blocks on the pipeline."""
        with self._cond:
            self.received += 1
            self.last_received_stamp = pair.stamp
            if self._pending is not None:
                self.dropped += 1
            self._pending = pair
            self._cond.notify()

    @property
    def waiting(self) -> bool:
        """A pair is waiting to be taken."""
        with self._cond:
            return self._pending is not None

    def start(self, declare: Callable[[], list[Any]] = list) -> None:
        """Start the thread, then ``declare()`` the node's subscriptions and tokens (idempotent).

        The handles ``declare`` returns are undeclared by :meth:`close` before the thread stops,
        so no pair arrives once closing has begun.
        """
        if self._thread is not None:
            return
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        self._handles = list(declare())

    def close(self, timeout_s: float = 5.0) -> None:
        handles, self._handles = self._handles, []
        for h in handles:
            try:
                h.undeclare()
            except Exception:  # the session may already be closed
                pass
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait(timeout=0.5)
                if self._stop:
                    return
                pair, self._pending = self._pending, None
            self._handle(pair)


class NewestFrameNode:
    """What a node built on a :class:`NewestFrameWorker` (``self._worker``) shows of it: the pairs
    received and dropped, and the bus callback that offers each pair."""

    _worker: NewestFrameWorker

    @property
    def received(self) -> int:
        return self._worker.received

    @property
    def dropped(self) -> int:
        return self._worker.dropped

    def _on_pair(self, pair: StereoPair) -> None:
        self._worker.offer(pair)
