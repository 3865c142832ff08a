"""Waiting on MAVSDK telemetry, for the tests and for the flight scripts they start as
processes (those put this folder on PYTHONPATH)."""

import asyncio


async def first(gen_factory, cond, timeout, what):
    """The first value of a fresh subscription `gen_factory()` that satisfies `cond`; after
    `timeout` seconds an AssertionError naming `what` (a test failure under pytest, exit
    status 1 in a script)."""
    async def scan():
        gen = gen_factory()
        try:
            async for value in gen:
                if cond(value):
                    return value
        finally:
            await gen.aclose()
    try:
        return await asyncio.wait_for(scan(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"timeout ({timeout} s) waiting for {what}") from None
