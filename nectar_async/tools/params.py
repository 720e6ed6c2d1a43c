"""``nectar-async params URL``: read, list or set autopilot parameters.

::

    nectar-async params tcp://127.0.0.1:5760 --list                 # every parameter
    nectar-async params tcp://127.0.0.1:5760 --list --match 'WPNAV_*'
    nectar-async params tcp://127.0.0.1:5760 --get RTL_ALT --get WPNAV_SPEED
    nectar-async params tcp://127.0.0.1:5760 --set RTL_ALT=2000

Without an action it lists every parameter. ``--set`` runs first (each echo
is printed), then ``--get``, then ``--list``. The full download shows a
progress bar on a terminal (plain lines on a pipe) on stderr; values go to
stdout as ``NAME<TAB>VALUE`` lines, so the output pipes cleanly into other
tools. Exit status: 0 success, 1 a vehicle/parameter error, 2 bad arguments.

Each read and write uses the transport's own parameter timeout, the one
``drone.params.get`` / ``set`` use (``param_timeout`` 0.5 s per request,
``param_retries`` 5): an unknown name gets the same answer ("no such parameter")
as fast as from the API. ``--timeout`` bounds the heartbeat wait and the download.
"""

from __future__ import annotations

import argparse
import fnmatch
import math
import struct
import sys
from collections.abc import Sequence
from typing import TextIO

import anyio

from nectar_async.errors import (
    CapabilityNotSupportedError,
    NectarError,
    NotConnectedError,
    ParameterError,
)
from nectar_async.tools._connect import open_transport
from nectar_async.tools.progress import Progress
from nectar_async.transport.base import Feature, Params

__all__ = ["format_value", "main", "parse_assignment", "run"]

_F32 = struct.Struct("<f")

PARAM_ID_MAX = 16
"""MAVLink parameter names are at most 16 characters."""

PARAM_OPERATION_BOUND = 30.0
"""Outer bound (s) of one --get / --set; the transport's own timeout (2.5 s, plus up to
13 s riding out a lost link) ends it first."""


def parse_assignment(text: str) -> tuple[str, float]:
    """``"NAME=VALUE"`` -> ``(NAME, VALUE)``; ``ValueError`` naming what is wrong."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"expected NAME=VALUE, got {text!r}")
    return check_name(name), _finite_value(raw.strip(), name)


def check_name(name: str) -> str:
    """A valid MAVLink parameter name (1..16 printable ASCII characters, no spaces)."""
    if not name or len(name) > PARAM_ID_MAX:
        raise ValueError(
            f"parameter names have 1 to {PARAM_ID_MAX} characters, got {name!r} ({len(name)})"
        )
    if not name.isascii() or not name.isprintable() or " " in name or "=" in name:
        raise ValueError(f"parameter name {name!r} has invalid characters")
    return name


def _finite_value(raw: str, name: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"value of {name} must be a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"value of {name} must be finite, got {raw!r}")
    return value


def format_value(value: float) -> str:
    """A parameter value as a person reads it.

    Integers print without a decimal point; other values in the shortest form
    that is the same float32 (MAVLink carries every parameter as a float32, so
    0.05 arrives as 0.0500000007...; it prints as ``0.05``).
    """
    v = float(value)
    if not math.isfinite(v):
        return repr(v)
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    try:
        f32 = _F32.unpack(_F32.pack(v))[0]
    except OverflowError:
        return repr(v)
    if f32 != v:  # not a float32 value: show it exactly
        return repr(v)
    for digits in range(1, 10):
        text = f"{v:.{digits}g}"
        if _F32.unpack(_F32.pack(float(text)))[0] == f32:
            return text
    return repr(v)


def _why(exc: BaseException, timeout: float) -> str:
    text = str(exc)
    if isinstance(exc, TimeoutError) and not text:
        return f"no answer within {timeout:g} s"
    return text


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nectar-async params",
        description="Read, list or set autopilot parameters over MAVLink.",
    )
    p.add_argument(
        "url", help="connection string, e.g. tcp://127.0.0.1:5760 or udpin://0.0.0.0:14540"
    )
    p.add_argument("--get", action="append", default=[], metavar="NAME", help="read one parameter")
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE", help="set one parameter"
    )
    p.add_argument("--list", action="store_true", help="download and print every parameter")
    p.add_argument(
        "--match", default=None, metavar="GLOB", help="with --list: only names matching GLOB"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds for the heartbeat and for the --list download (default 30); each "
        "--get / --set uses the API's parameter timeout (5 requests of 0.5 s)",
    )
    return p


async def run(
    url: str,
    *,
    gets: Sequence[str] = (),
    sets: Sequence[tuple[str, float]] = (),
    list_all: bool = False,
    match: str | None = None,
    timeout: float = 30.0,
    out: TextIO | None = None,
    err: TextIO | None = None,
) -> int:
    """Do the work of ``nectar-async params`` (usable from Python)."""
    stdout = out if out is not None else sys.stdout
    stderr = err if err is not None else sys.stderr
    transport = open_transport(url)
    async with transport:
        try:
            await transport.wait_connected(timeout)
        except NotConnectedError:
            stderr.write(f"nectar-async params: no heartbeat from {url} within {timeout:g} s\n")
            return 1
        try:
            part = Params.of(transport, Feature.PARAMETERS)
        except CapabilityNotSupportedError as exc:  # PX4's uXRCE-DDS bridge: no parameters
            stderr.write(f"nectar-async params: {exc}\n")
            return 1
        status = 0
        bound = max(timeout, PARAM_OPERATION_BOUND)
        for name, value in sets:
            try:
                with anyio.fail_after(bound):  # a safety net
                    echoed = await part.set_param(name, value)  # the API's timeout
            except (ParameterError, NectarError, TimeoutError) as exc:
                stderr.write(f"nectar-async params: cannot set {name}: {_why(exc, bound)}\n")
                status = 1
                continue
            stdout.write(f"{name}\t{format_value(echoed)}\n")
        for name in gets:
            try:
                with anyio.fail_after(bound):  # a safety net
                    value = await part.get_param(name)  # the API's timeout
            except (ParameterError, NectarError, TimeoutError) as exc:
                stderr.write(f"nectar-async params: cannot read {name}: {_why(exc, bound)}\n")
                status = 1
                continue
            stdout.write(f"{name}\t{format_value(value)}\n")
        if list_all:
            progress = Progress("parameters", stream=stderr)
            try:
                with progress:
                    params = await part.get_all_params(timeout=timeout, progress=progress)
            except (ParameterError, NectarError, TimeoutError) as exc:
                stderr.write(f"nectar-async params: download failed: {exc}\n")
                return 1
            shown = 0
            for name in sorted(params):
                if match is None or fnmatch.fnmatchcase(name.upper(), match.upper()):
                    stdout.write(f"{name}\t{format_value(params[name])}\n")
                    shown += 1
            stderr.write(
                f"{shown} of {len(params)} parameters"
                + (f" matching {match!r}" if match is not None else "")
                + f" ({progress.elapsed:.1f} s)\n"
            )
        stdout.flush()
        return status


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``nectar-async params``."""
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        sets = [parse_assignment(item) for item in args.set]
        gets = [check_name(name) for name in args.get]
    except ValueError as exc:
        parser.error(str(exc))
    if not math.isfinite(args.timeout) or args.timeout <= 0:
        parser.error(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.match is not None and not args.list:
        parser.error("--match only applies to --list")
    list_all = bool(args.list or not (sets or gets))
    try:
        return anyio.run(
            lambda: run(
                args.url,
                gets=gets,
                sets=sets,
                list_all=list_all,
                match=args.match,
                timeout=args.timeout,
            )
        )
    except ValueError as exc:  # a malformed connection string
        sys.stderr.write(f"nectar-async params: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("\nnectar-async params: interrupted\n")
        return 130
