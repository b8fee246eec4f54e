"""How every node of the loop creates its per-step publishers and subscriptions (rclpy side).

The QoS is the contract's: reliable, keep-last ``PER_STEP_HISTORY_DEPTH``. They carry no QoS-event
handlers: rclpy's executor walks every handler of a node (a Python waitable) each time it
waits, once or twice per step, and the default ones of a publisher and a subscription cost
the loop more than the step's own arithmetic. A QoS mismatch is still reported by the default
handlers of the other side (``ros2 topic echo``, a user's node) and by ``ros2 topic info -v``.
A node's per-step subscription is in ``ServedOutsideExecutors``: ``node_main.spin_per_step``
waits on it alone, and ``take_all`` takes what it holds.
"""
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from platform_sim import contract

PER_STEP_QOS = QoSProfile(depth=contract.PER_STEP_HISTORY_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE)
NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
NO_SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


class ServedOutsideExecutors(CallbackGroup):
    """The callback group of a per-step subscription that ``node_main.spin_per_step`` serves:
    executors leave its entities out of their wait sets."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_all(subscription: Subscription) -> list:
    """Every message ``subscription`` holds now, oldest first (raw: the CDR bytes); taken
    before any is handled, so a callback that raises leaves no handle in use.

    ``handle.take_message`` is what rclpy's executors call to take one; rclpy 7.1 has no
    public take."""
    taken_all = []
    with subscription.handle:
        while (taken := subscription.handle.take_message(subscription.msg_type,
                                                         subscription.raw)) is not None:
            taken_all.append(taken[0])
    return taken_all
