"""MAVSDK (asyncio) helpers shared by the end-to-end tests: a session with the first autopilot, and a
subscription waited on with a timeout."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk


async def until(agen: AsyncIterator[Any], cond: Callable[[Any], bool], timeout_s: float = 3.0) -> Any:
    """The first value of ``agen`` that satisfies ``cond`` (None if it ends); TimeoutError after ``timeout_s``."""
    async def run() -> Any:
        async for value in agen:
            if cond(value):
                return value
        return None

    return await asyncio.wait_for(run(), timeout_s)


async def session(port: int, body: Callable[[Any], Awaitable[None]]) -> None:
    """Run ``body(drone)`` with MAVSDK listening on ``port`` and connected to the first autopilot."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        drone = await mavsdk.first_autopilot(timeout_s=10)
        assert drone is not None, "MAVSDK found no autopilot"
        await body(drone)
