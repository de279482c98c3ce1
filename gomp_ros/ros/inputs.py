"""Input subscriptions whose QoS follows the topic's publishers, as ``ros2 bag record`` and
``foxglove_bridge`` subscribe.

A :class:`MatchedInput` takes the reliability and durability its topic's publishers offer
(``Node.get_publishers_info_by_topic``; :func:`health.match_offers`: reliable when all of them offer it,
best effort when they differ) and is made again when a publisher with another QoS appears -- unless the
user fixed a policy with the standard ``qos_overrides.<topic>.subscription.<policy>`` parameters (declared
for history, depth, reliability and durability), which it then keeps. Before any publisher is seen it is
best effort and volatile, which every publisher can serve. A new subscription is made before the old one
is destroyed (the old goes once the new one has delivered, or after ``RETIRE_AFTER``, its messages not taken
yet taken first), so that no frame is lost to the change; a message of an older subscription is dropped
once a newer one has delivered.

Runs on the executor's thread: :meth:`MatchedInput.refresh` from a timer.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.subscription import Subscription

from gomp_ros.ros.health import Offer, Requested, TopicStats, match_offers

RETIRE_AFTER = 2.0  # s an old subscription is kept at most once its successor exists
OVERRIDABLE = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY)
WARN_PERIOD = 2.0  # s between repeats of a warning


def policy_name(value: Any) -> str:
    """A QoS policy value as its lower-case ROS name (``reliable``, ``transient_local``, ...)."""
    return getattr(value, "name", str(value)).lower()


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # (the graph knows an endpoint before the name of its node)


def offers_of(infos: list[Any]) -> list[Offer]:
    """The offers of ``get_publishers_info_by_topic``'s entries."""
    out = []
    for info in infos:
        ns = info.node_namespace.rstrip("/")
        node = "a node not known yet" if info.node_name == UNKNOWN_NODE else f"{ns}/{info.node_name}"
        out.append(Offer(node, policy_name(info.qos_profile.reliability), policy_name(info.qos_profile.durability)))
    return out


class MatchedInput:
    """One input topic's subscription (raw bytes to ``callback``), matched to its publishers."""

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[bytes], None], qos: QoSProfile,
                 group: CallbackGroup, stats: TopicStats) -> None:
        self._node, self._type, self._callback, self._group, self.stats = node, msg_type, callback, group, stats
        self._generation = 0
        self._newest_heard = 0
        # the first one declares the override parameters and takes the user's values (rclpy applies them to qos)
        sub = node.create_subscription(msg_type, topic, self._deliverer(0), qos, raw=True,
                                       event_callbacks=self._events(0), callback_group=group,
                                       qos_overriding_options=QoSOverridingOptions(OVERRIDABLE))
        self.topic = sub.topic_name  # resolved: remapped, as the overrides and the graph name it
        self.qos = sub.qos_profile
        overrides = getattr(node, "_parameter_overrides", {})  # (what the params file and -p set; rclpy's own)
        self.fixed = tuple(p for p in ("reliability", "durability")
                           if f"qos_overrides.{self.topic}.subscription.{p}" in overrides)
        self._subs: list[tuple[int, Subscription, float]] = [(0, sub, time.monotonic())]  # newest last
        self._note_graph([])

    # --- what it asks for ---------------------------------------------------------------------------------
    def requested(self, offers: list[Offer]) -> Requested:
        """The reliability and durability to ask for with these publishers, and why."""
        rel, dur = match_offers(offers)
        if "reliability" in self.fixed:
            rel = policy_name(self.qos.reliability)
        if "durability" in self.fixed:
            dur = policy_name(self.qos.durability)
        if self.fixed:
            source = f"qos_overrides: {', '.join(self.fixed)}"
            if len(self.fixed) < 2:
                source += "; the rest matched to the publishers" if offers else "; no publisher yet"
        elif offers:
            source = "matched to the publishers"
        else:
            source = "no publisher yet: accepts any"
        return Requested(rel, dur, self.qos.depth, source)

    @property
    def current(self) -> tuple[str, str]:
        return policy_name(self.qos.reliability), policy_name(self.qos.durability)

    # --- keeping it matched (executor thread) -------------------------------------------------------------
    def refresh(self) -> None:
        """Look at the publishers; make the subscription again if they want another QoS; retire old ones."""
        offers = offers_of(self._node.get_publishers_info_by_topic(self.topic))
        want = self.requested(offers)
        if offers and (want.reliability, want.durability) != self.current:
            self._remake(want)
        self._retire()
        self._note_graph(offers)

    def _note_graph(self, offers: list[Offer]) -> None:
        req = self.requested(offers)
        rel, dur = self.current  # what the live subscription asks (a change waits for publishers)
        self.stats.set_graph(offers, Requested(rel, dur, req.depth, req.source))

    def _remake(self, want: Requested) -> None:
        qos = QoSProfile(history=self.qos.history, depth=self.qos.depth,
                         reliability=ReliabilityPolicy[want.reliability.upper()],
                         durability=DurabilityPolicy[want.durability.upper()])
        self._generation += 1
        g = self._generation
        sub = self._node.create_subscription(self._type, self.topic, self._deliverer(g), qos, raw=True,
                                             event_callbacks=self._events(g), callback_group=self._group)
        old = self.current
        self.qos = sub.qos_profile
        self._subs.append((g, sub, time.monotonic()))
        self._node.get_logger().info(f"{self.topic}: subscription {old[0]}, {old[1]} -> {want.reliability}, "
                                     f"{want.durability} ({want.source})")

    def _retire(self) -> None:
        """Destroy the older subscriptions once the newest has delivered (then the publishers send to it), or
        RETIRE_AFTER s after it was made (a topic that publishes rarely: an image recorded once); each old
        one's messages not taken yet are taken first. (Its publisher count says the reader has matched them, not
        that they have matched it: a message sent meanwhile reaches only the old one.)"""
        if len(self._subs) < 2:
            return
        g, _, since = self._subs[-1]
        if self._newest_heard < g and time.monotonic() - since <= RETIRE_AFTER:
            return
        for _, sub, _ in self._subs[:-1]:
            _drain(sub)
            self._node.destroy_subscription(sub)
        self._subs = self._subs[-1:]

    # --- messages and events ------------------------------------------------------------------------------
    def _deliverer(self, generation: int) -> Callable[[bytes], None]:
        def deliver(raw: bytes) -> None:
            if generation < self._newest_heard:
                return  # an old subscription's copy: its successor delivers this topic now
            self._newest_heard = generation
            self._callback(raw)
        return deliver

    def _events(self, generation: int) -> SubscriptionEventCallbacks:
        def lost(info: Any) -> None:
            self.stats.note_lost(info.total_count, generation)

        def refused(info: Any) -> None:
            policy = policy_name(info.last_policy_kind).removeprefix("rmw_qos_policy_")
            self.stats.note_incompatible(info.total_count, policy)
            if policy in self.fixed:  # (else the subscription is made again for it at the next look)
                self._node.get_logger().warn(
                    f"{self.topic}: a publisher offers a QoS the subscription ({', '.join(self.current)}, from "
                    f"qos_overrides) refuses ({policy}); see /diagnostics", throttle_duration_sec=WARN_PERIOD)

        return SubscriptionEventCallbacks(message_lost=lost, incompatible_qos=refused)


def _drain(sub: Subscription) -> None:
    """Hand the messages ``sub`` holds and the executor has not taken yet to its callback, as the executor
    would (rclpy's own ``take_message``), so that destroying it loses none."""
    try:
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                sub.callback(taken[0])
    except Exception:  # (destroyed meanwhile, or a middleware error: what is left is lost, as without this)
        pass
