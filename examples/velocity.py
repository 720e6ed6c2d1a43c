"""Velocity commands in the three references, each for a duration, then a cancelled one.

nectar-async sim &
python examples/velocity.py [URL]
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async
from nectar_async import MoveReference

DEFAULT_URL = "udpin://0.0.0.0:14540"


async def main(url: str = DEFAULT_URL) -> None:
    async with nectar_async.connect(url) as drone:
        await drone.takeoff(1.5)
        await drone.move_velocity(vx=0.5, reference=MoveReference.BODY, duration=2.0)  # forward
        await drone.move_velocity(vx=0.5, reference=MoveReference.WORLD, duration=2.0)  # east
        await drone.move_velocity(vy=0.5, reference=MoveReference.TAKEOFF, duration=2.0)
        # open-ended command, cancelled after 1.5 s: the drone holds where it is
        with anyio.move_on_after(1.5):
            await drone.move_velocity(vx=0.5)
            await anyio.sleep_forever()
        await drone.hold()
        p = drone.local_pose.get()
        print(f"holding at ({p.x:+.2f}, {p.y:+.2f}, {p.z:+.2f}) m")
        await drone.land()


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1] if len(sys.argv) > 1 else DEFAULT_URL)
