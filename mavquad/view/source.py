"""What the live sources (a MAVLink connection, the simulation itself) share: a fleet behind a lock,
filled by one background thread, and no playback controls."""

from __future__ import annotations

import threading
import time

from mavquad.view.fleet import Fleet
from mavquad.view.mavlink_apply import MavlinkApplier

__all__ = ["LiveSource"]


class LiveSource:
    """Base of the live sources: ``_run`` (the subclass's) fills ``fleet`` under ``lock`` until ``_stop``."""

    def __init__(self, thread_name: str) -> None:
        self.fleet = Fleet()
        self.lock = threading.Lock()
        self.applier = MavlinkApplier(self.fleet)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=thread_name, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def now(self) -> float:
        return time.monotonic()

    def control(self, _cmd: dict[str, object]) -> None:
        """A live source takes no playback commands."""

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
