"""InProcessBus: the Bus protocol on threads and queues, for tests; sessions share an InProcessNetwork."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

from common.wire.bus import Handle, LivelinessCallback, QueryHandler, SampleCallback

log = logging.getLogger(__name__)

QUEUE_DEPTH = 256
"""Messages a receiver may lag behind before reliable publishers block (and others drop)."""

_STOP = object()


def key_matches(key_expr: str, key: str) -> bool:
    """Whether the zenoh key expression `key_expr` (chunks, `*` = one chunk, `**` = any) matches `key`."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    return bool(chunks) and head in ("*", chunks[0]) and _match(rest, chunks[1:])


def _concrete(key: str) -> str:
    if not key or any(c in key for c in "*$?#") or "" in key.split("/"):
        raise ValueError(f"{key!r} is not a concrete key (wildcards are for subscriptions)")
    return key


class _Worker:
    """One receiver: a thread calling `deliver` on each queued item, in order."""

    def __init__(
        self,
        key_expr: str,
        deliver: Callable[[Any], None],
        on_close: Callable[[_Worker], None],
        depth: int = QUEUE_DEPTH,
    ) -> None:
        self.key_expr = key_expr
        self._deliver = deliver
        self._on_close = on_close
        self._queue: queue.Queue[Any] = queue.Queue(depth)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"inprocess:{key_expr}", daemon=True)
        self._thread.start()

    def offer(self, item: Any, block: bool) -> None:
        """Queue `item`: block (re-checking for close) while the queue is full, or drop it."""
        if not block:
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                log.debug("dropped a message for %s (receiver behind)", self.key_expr)
            return
        while not self._closed.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return
            except queue.Full:
                continue

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                self._deliver(item)
            except Exception:  # a receiver's bug must not stop the bus (zenoh logs and goes on too)
                log.exception("callback on %s raised", self.key_expr)

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._on_close(self)
        while True:  # the stop marker must get in even when the queue is full
            try:
                self._queue.put(_STOP, timeout=0.05)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    break
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)


class _Token:
    def __init__(self, network: InProcessNetwork, key: str) -> None:
        self.key = key
        self._network = network
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._network._remove_token(self)


class InProcessNetwork:
    """What the sessions of one test share: their subscribers, queryables and tokens."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: list[_Worker] = []
        self._queryables: list[_Worker] = []
        self._liveliness: list[_Worker] = []
        self._tokens: list[_Token] = []

    def _matching(self, workers: list[_Worker], key: str) -> list[_Worker]:
        with self._lock:
            return [w for w in workers if key_matches(w.key_expr, key)]

    def _add(self, workers: list[_Worker], worker: _Worker) -> None:
        with self._lock:
            workers.append(worker)

    def _discard(self, worker: _Worker) -> None:
        with self._lock:
            for workers in (self._subscribers, self._queryables, self._liveliness):
                if worker in workers:
                    workers.remove(worker)

    def _add_token(self, token: _Token) -> None:
        with self._lock:
            self._tokens.append(token)
            watchers = [w for w in self._liveliness if key_matches(w.key_expr, token.key)]
        for watcher in watchers:
            watcher.offer((token.key, True), block=True)

    def _remove_token(self, token: _Token) -> None:
        with self._lock:
            self._tokens.remove(token)
            watchers = [w for w in self._liveliness if key_matches(w.key_expr, token.key)]
        for watcher in watchers:
            watcher.offer((token.key, False), block=True)

    def _watch(self, worker: _Worker) -> None:
        with self._lock:  # history and registration at once, so no change falls between them
            for token in self._tokens:
                if key_matches(worker.key_expr, token.key):
                    worker.offer((token.key, True), block=True)
            self._liveliness.append(worker)


class InProcessBus:
    """One session on an InProcessNetwork (a fresh private one when none is given)."""

    def __init__(self, network: InProcessNetwork | None = None) -> None:
        self.network = network or InProcessNetwork()
        self._handles: list[Handle] = []
        self._lock = threading.Lock()
        self._closed = False

    def _keep(self, handle: Handle) -> Handle:
        with self._lock:
            if self._closed:
                handle.close()
                raise RuntimeError("the bus session is closed")
            self._handles.append(handle)
        return handle

    def _open(self) -> None:
        if self._closed:
            raise RuntimeError("the bus session is closed")

    def publish(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        """Queue `payload` for every matching subscriber (see Bus.publish)."""
        self._open()
        item = (_concrete(key), bytes(payload))
        for worker in self.network._matching(self.network._subscribers, key):
            worker.offer(item, block=reliable)

    def matched(self, key: str) -> bool:
        """Whether a subscriber of `key` exists."""
        return bool(self.network._matching(self.network._subscribers, _concrete(key)))

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """See Bus.subscribe."""
        self._open()
        worker = _Worker(key_expr, lambda item: callback(*item), self.network._discard)
        self.network._add(self.network._subscribers, worker)
        return self._keep(worker)

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Handle:
        """See Bus.declare_queryable."""
        self._open()

        def answer(item: tuple[bytes, Future[bytes]]) -> None:
            payload, future = item
            try:
                future.set_result(handler(payload))
            except Exception as exc:
                future.set_exception(exc)
                raise

        worker = _Worker(key_expr, answer, self.network._discard)
        self.network._add(self.network._queryables, worker)
        return self._keep(worker)

    def query(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> list[bytes]:
        """See Bus.query: every matching queryable is asked; replies come in declaration order."""
        self._open()
        futures: list[Future[bytes]] = []
        for worker in self.network._matching(self.network._queryables, _concrete(key)):
            future: Future[bytes] = Future()
            worker.offer((bytes(payload), future), block=True)
            futures.append(future)
        replies = []
        deadline = time.monotonic() + timeout
        for future in futures:
            try:
                replies.append(future.result(timeout=max(0.0, deadline - time.monotonic())))
            except FutureTimeout:
                log.warning("a queryable of %s did not answer within %.1f s", key, timeout)
            except Exception as exc:
                log.warning("a queryable of %s answered with an error: %s", key, exc)
        return replies

    def declare_token(self, key: str) -> Handle:
        """See Bus.declare_token."""
        self._open()
        token = _Token(self.network, _concrete(key))
        self.network._add_token(token)
        return self._keep(token)

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        """See Bus.subscribe_liveliness."""
        self._open()
        # Unbounded: token changes are few, and they are queued while the network's lock is held.
        worker = _Worker(key_expr, lambda item: callback(*item), self.network._discard, depth=0)
        self.network._watch(worker)
        return self._keep(worker)

    def close(self) -> None:
        """See Bus.close."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            handles, self._handles = self._handles, []
        for handle in reversed(handles):
            handle.close()

    def __enter__(self) -> InProcessBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
