"""Mission, fence and rally of one vehicle over the mission protocol, downloaded and overheard.

Whoever transfers a list (the view asking, or a ground station uploading in a tlog), the items are
assembled here from MISSION_COUNT and MISSION_ITEM_INT; a list is taken when it is complete. The
view asks for the three types in turn (MISSION_REQUEST_LIST with ``mission_type``), one
MISSION_REQUEST_INT at a time, resent after ``RETRY_S`` up to ``RETRIES`` times; a NACK (fence and
rally are MAV_MISSION_UNSUPPORTED on mavquad) or silence ends that type with an empty list.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mavquad.view.fleet import Item

__all__ = ["MissionSync", "Request"]

TYPES = (0, 1, 2)  # MAV_MISSION_TYPE_MISSION, _FENCE, _RALLY
RETRY_S = 1.0
RETRIES = 3
MAX_ITEMS = 2000


@dataclass(frozen=True, slots=True)
class Request:
    """A message the view should send: ``("list", type, 0)`` or ``("item", type, seq)``, or an ACK."""

    kind: str  # "list" | "item" | "ack"
    mission_type: int
    seq: int = 0


@dataclass
class _Transfer:
    count: int
    items: dict[int, Item] = field(default_factory=dict)


class MissionSync:
    """The lists of one vehicle: ``done`` holds each complete one; ``wanted`` the types still to ask for."""

    def __init__(self) -> None:
        self.done: dict[int, list[Item]] = {}
        self.wanted: list[int] = []
        self._open: dict[int, _Transfer] = {}
        self._asked_at = -1e9
        self._tries = 0

    def request_all(self) -> None:
        """Fetch mission, fence and rally (again)."""
        self.wanted = list(TYPES)
        self._tries = 0
        self._asked_at = -1e9

    def on_count(self, mission_type: int, count: int) -> Request | None:
        if mission_type not in TYPES or not 0 <= count <= MAX_ITEMS:
            return None
        self._open[mission_type] = _Transfer(count)
        self._tries = 0
        return self._finish(mission_type) if count == 0 else None

    def on_item(self, mission_type: int, item: Item) -> Request | None:
        t = self._open.get(mission_type)
        if t is None or not 0 <= item.seq < t.count:
            return None
        t.items[item.seq] = item
        self._tries = 0
        return self._finish(mission_type) if len(t.items) == t.count else None

    def on_nack(self, mission_type: int) -> None:
        """The vehicle refused (or ended) a transfer of this type: nothing to wait for."""
        self._open.pop(mission_type, None)
        if self.wanted and self.wanted[0] == mission_type:
            self.done.setdefault(mission_type, [])
            self.wanted.pop(0)
            self._tries, self._asked_at = 0, -1e9

    def _finish(self, mission_type: int) -> Request:
        t = self._open.pop(mission_type)
        self.done[mission_type] = [t.items[i] for i in range(t.count)]
        if self.wanted and self.wanted[0] == mission_type:
            self.wanted.pop(0)
            self._tries, self._asked_at = 0, -1e9
        return Request("ack", mission_type)

    def next_request(self, now_s: float) -> Request | None:
        """What to send now for the type being fetched (None: nothing, or not yet)."""
        if not self.wanted or now_s - self._asked_at < RETRY_S:
            return None
        mission_type = self.wanted[0]
        if self._tries >= RETRIES:  # silence: give up on this type
            self.on_nack(mission_type)
            return self.next_request(now_s)
        self._tries += 1
        self._asked_at = now_s
        t = self._open.get(mission_type)
        if t is None:
            return Request("list", mission_type)
        missing = next(i for i in range(t.count) if i not in t.items)
        return Request("item", mission_type, missing)

    def nudge(self) -> None:
        """Ask for the next piece at once (after an answer arrived)."""
        self._asked_at = -1e9
