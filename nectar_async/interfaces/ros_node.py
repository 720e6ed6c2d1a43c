"""rclpy on asyncio: one node in its own context, spun by a daemon thread.

Used by both sides of a ROS 2 link: the client's MAVROS transport
(``nectar_async.transport.mavros``) and the simulator's MAVROS node
(``nectar_async.sim.mavros``), which is why it lives in ``interfaces``.

* subscriptions: the callback runs on the executor thread and hands the message to the
  event loop (:func:`nectar_async.interfaces.threads.post`); the handler runs on the loop;
* services offered (:meth:`RosNode.service`): the callback runs on the executor thread
  (it may wait for the loop with :func:`~nectar_async.interfaces.threads.run_on_loop`);
* service calls: ``call_async`` from the loop, its rclpy future bridged to an asyncio
  future (:func:`~nectar_async.interfaces.threads.loop_future`), bounded by a timeout
  (the pending request is dropped then);
* publishing straight from the loop (rclpy's publish is thread-safe).

A SingleThreadedExecutor is spun with a short timeout so ``close`` is prompt (rclpy's
experimental EventsExecutor is avoided: in a thread it spun at 100 % CPU and received
nothing). Each node has its own :class:`rclpy.context.Context` initialised with the
ROS domain id, so nodes in one process stay independent and rclpy's global context (and
its signal handlers) is never touched.

This module imports rclpy: import it only when a ROS node is about to start.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions

from .threads import loop_future, post

logger = logging.getLogger(__name__)

__all__ = ["LATCHED_QOS", "SENSOR_QOS", "RosNode"]

SENSOR_QOS: QoSProfile = qos_profile_sensor_data
"""MAVROS's ``rclcpp::SensorDataQoS()``: best effort, volatile, depth 5 (telemetry and
setpoint topics)."""

LATCHED_QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
"""MAVROS's ``QoS(10).transient_local()`` (state, extended_state, home, gp_origin): a late
subscriber gets the last message at once."""


class RosNode:
    """One rclpy node on its own context and executor thread, bridged to ``loop``."""

    SPIN_PERIOD = 0.05
    """Seconds one ``spin_once`` waits at most (bounds how long ``close`` takes)."""

    def __init__(self, name: str, domain_id: int, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)  # fmt: skip
        self._ctx = ctx
        try:
            self.node = rclpy.create_node(
                name, context=ctx, enable_rosout=False, start_parameter_services=False
            )
            self._executor = SingleThreadedExecutor(context=ctx)
            self._executor.add_node(self.node)
        except BaseException:
            ctx.try_shutdown()
            raise
        self._running = True
        self._thread = threading.Thread(target=self._spin, name=f"rclpy-{name}", daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        """True from construction until :meth:`close`."""
        return self._running

    def _spin(self) -> None:
        executor = self._executor
        while self._running:
            try:
                executor.spin_once(timeout_sec=self.SPIN_PERIOD)
            except Exception as exc:  # context shut down under us, or a callback failed
                if not self._running:
                    return
                logger.warning("rclpy executor: %r", exc)

    def _deliver(self, handler: Callable[[Any], None], msg: Any) -> None:
        if not self._running:
            return
        try:
            handler(msg)
        except Exception:
            logger.exception("ROS handler %s failed", getattr(handler, "__name__", handler))

    def subscribe(
        self, msg_type: Any, topic: str, qos: QoSProfile, handler: Callable[[Any], None]
    ) -> Any:
        """``handler(msg)`` on the loop for every message on ``topic`` (an exception it
        raises is logged; none is delivered after :meth:`close`)."""

        def cb(msg: Any) -> None:
            if self._running:
                post(self._loop, self._deliver, handler, msg)

        return self.node.create_subscription(msg_type, topic, cb, qos)

    def publisher(self, msg_type: Any, topic: str, qos: QoSProfile) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def service(self, srv_type: Any, name: str, callback: Callable[[Any, Any], Any]) -> Any:
        """Offer a service: ``callback(request, response) -> response`` runs on the
        executor thread."""
        return self.node.create_service(srv_type, name, callback)

    def client(self, srv_type: Any, name: str) -> Any:
        return self.node.create_client(srv_type, name)

    async def call(self, client: Any, request: Any, timeout: float) -> Any:
        """The response of one service call; ``TimeoutError`` when the service is not
        there or does not answer within ``timeout`` seconds."""
        loop = self._loop
        deadline = loop.time() + timeout
        while not client.service_is_ready():
            if loop.time() >= deadline:
                raise TimeoutError(f"service {client.srv_name} is not available")
            await asyncio.sleep(0.02)
        rfut = client.call_async(request)
        done = loop_future(loop, rfut)
        try:
            return await asyncio.wait_for(done, max(0.0, deadline - loop.time()))
        except TimeoutError:
            with contextlib.suppress(Exception):
                client.remove_pending_request(rfut)
            raise TimeoutError(f"service {client.srv_name} did not answer in time") from None
        except asyncio.CancelledError:
            with contextlib.suppress(Exception):
                client.remove_pending_request(rfut)
            raise

    def close(self) -> None:
        """Stop the executor thread, destroy the node, shut the context down (blocks up to
        a few seconds: from the loop, ``await asyncio.to_thread(node.close)``)."""
        if not self._running:
            return
        self._running = False
        self._thread.join(5.0)
        if self._thread.is_alive():
            logger.warning("rclpy executor thread did not stop within 5 s")
        with contextlib.suppress(Exception):
            self._executor.shutdown(timeout_sec=1.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        with contextlib.suppress(Exception):
            self._ctx.try_shutdown()
