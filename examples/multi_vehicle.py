"""Three drones flown concurrently from one event loop, in one task group.

nectar-async sim --count 3 --spacing 5 &     # PX4 on udp 14540, 14541, 14542
python examples/multi_vehicle.py [URL_1 URL_2 URL_3]
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async

DEFAULT_URLS = [f"udpin://0.0.0.0:{14540 + i}" for i in range(3)]


async def fly(url: str, altitude: float) -> None:
    async with nectar_async.connect(url) as drone:
        await drone.takeoff(altitude)
        await drone.move_to(x=2.0)
        await drone.move_to(yaw=180.0)
        await drone.move_to(x=2.0)
        await drone.land()
        print(f"{url}: done")


async def main(urls: list[str] = DEFAULT_URLS) -> None:
    async with anyio.create_task_group() as tg:
        for i, url in enumerate(urls):
            tg.start_soon(fly, url, 1.5 + 0.5 * i)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1:] or DEFAULT_URLS)
