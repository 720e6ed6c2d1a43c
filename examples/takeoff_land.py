"""Take off to 1.5 m, hover, land.

nectar-async sim &            # PX4 personality on udp 14540
python examples/takeoff_land.py [URL]
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async

DEFAULT_URL = "udpin://0.0.0.0:14540"  # what `nectar-async sim` serves by default


async def main(url: str = DEFAULT_URL) -> None:
    async with nectar_async.connect(url) as drone:
        print(f"connected to a {drone.firmware.value} vehicle, mode {drone.mode}")
        await drone.takeoff(1.5)
        print(f"airborne: {drone.local_pose.get().z:.2f} m")
        await anyio.sleep(2.0)
        await drone.land()  # returns once landed; MotionTimeoutError if not in time
        print(f"landed, motors armed: {drone.is_armed}")


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1] if len(sys.argv) > 1 else DEFAULT_URL)
