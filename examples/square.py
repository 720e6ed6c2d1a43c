"""Fly a 2 m square in the BODY frame, turning 90° left at each corner, then land.

nectar-async sim &
python examples/square.py [URL]
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async
from nectar_async import MoveReference

DEFAULT_URL = "udpin://0.0.0.0:14540"


async def main(url: str = DEFAULT_URL, side: float = 2.0) -> None:
    async with nectar_async.connect(url) as drone:
        await drone.takeoff(1.5)
        for corner in range(4):
            await drone.move_to(x=side)  # forward, from where we are (BODY chains)
            await drone.move_to(yaw=90.0)  # turn left in place
            p = drone.local_pose.get()
            print(f"corner {corner + 1}: ({p.x:+.2f}, {p.y:+.2f}) m")
        # back exactly over the takeoff point, 1.5 m above its ground
        await drone.move_to(x=0.0, y=0.0, z=1.5, reference=MoveReference.TAKEOFF)
        await drone.land()


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1] if len(sys.argv) > 1 else DEFAULT_URL)
