"""The simulator in a process of its own (use: docs/simulator.md, "Simulator process")."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Self

__all__ = ["SimProcess"]

_ENDPOINT = re.compile(r"(tcp:127\.0\.0\.1:\d+)|connect with udpout://(127\.0\.0\.1:\d+)")


class SimProcess:
    """``python -m nectar_async.sim`` with ephemeral ports; ``urls`` once started."""

    def __init__(
        self,
        firmware: str,
        count: int = 1,
        *,
        seed: int = 0,
        extra: Sequence[str] = (),
        start_timeout: float = 30.0,
    ) -> None:
        ports = ["--tcp-port", "0"] if firmware == "ardupilot" else [
            "--udp-local", "0", "--udp-remote", "0"]  # fmt: skip
        self.argv = [
            sys.executable, "-m", "nectar_async.sim", "--firmware", firmware,
            "--count", str(count), "--seed", str(seed), *ports, *extra,
        ]  # fmt: skip
        self.count = count
        self.start_timeout = start_timeout
        self.urls: list[str] = []
        self._proc: subprocess.Popen[str] | None = None

    def start(self) -> Self:
        proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self._proc = proc
        assert proc.stdout is not None
        deadline = time.monotonic() + self.start_timeout
        seen: list[str] = []
        while len(self.urls) < self.count and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line.rstrip())
            m = _ENDPOINT.search(line)
            if m:
                self.urls.append(m.group(1) or f"udpout:{m.group(2)}")
        if len(self.urls) < self.count:
            self.stop()
            raise RuntimeError(
                f"the simulator did not start ({len(self.urls)} of {self.count} endpoints): "
                + " | ".join(seen[-5:])
            )
        return self

    def stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
