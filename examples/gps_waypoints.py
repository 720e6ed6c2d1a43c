"""Visit GPS waypoints around home, with the SDK PID and with POSITION_GLOBAL, then RTL.

nectar-async sim &
python examples/gps_waypoints.py [URL]
"""

from __future__ import annotations

import logging
import sys

import anyio

import nectar_async
from nectar_async import NavigationMethod
from nectar_async.geo.gps import GPSUtils

DEFAULT_URL = "udpin://0.0.0.0:14540"


async def main(url: str = DEFAULT_URL) -> None:
    async with nectar_async.connect(url) as drone:
        home = (await drone.home.wait_value(10.0)).point
        await drone.takeoff(3.0)
        legs = [
            ((8.0, 0.0), NavigationMethod.PID),  # east 8 m: raw-GPS PID
            ((8.0, 8.0), NavigationMethod.POSITION_GLOBAL),  # the FCU flies it (AMSL)
        ]
        for (east, north), method in legs:
            lat, lon = GPSUtils.destination(home.latitude, home.longitude, east, north)
            # returns when reached; MotionTimeoutError if not in time (the vehicle holds)
            await drone.move_to_gps(lat, lon, 4.0, method=method, precision=0.8)
            g = drone.gps.get()
            print(f"{method.name}: reached {g.latitude:.7f}, {g.longitude:.7f}, "
                  f"{drone.rel_alt.get():.1f} m above home")  # fmt: skip
        await drone.rtl()  # back to the takeoff point (PID_EKF) and land


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    anyio.run(main, sys.argv[1] if len(sys.argv) > 1 else DEFAULT_URL)
