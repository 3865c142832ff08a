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


async def connect(url, timeout_s=15.0):
    """MAVSDK (the native API) as a ground station on `url`, and the first autopilot it
    sees: (sdk, system). Keep `sdk` alive as long as `system` is used; after `timeout_s`
    seconds without an autopilot an AssertionError naming the URL."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=timeout_s)
    if system is None:
        del sdk
        raise AssertionError(f"MAVSDK: no autopilot on {url} within {timeout_s} s")
    return sdk, system


async def connect_grpc(url, timeout_s=15.0):
    """MAVSDK's gRPC API (mavsdk-grpc, which starts its own mavsdk_server on a free port)
    connected to `url`: the System, once its server reports the vehicle connected."""
    import socket
    import mavsdk_grpc
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    drone = mavsdk_grpc.System(port=port)
    await drone.connect(system_address=url)
    await first(drone.core.connection_state, lambda s: s.is_connected, timeout_s,
                f"mavsdk_server connected to {url}")
    return drone
