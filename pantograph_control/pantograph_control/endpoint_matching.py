"""Whether the publishers and subscriptions of a set of rclpy nodes have matched each other.

Every publisher with every QoS-compatible subscription of those nodes on its topic, and every
subscription with every compatible publisher (each side of a match learns of it on its own).
"""
from __future__ import annotations


def _matches(endpoint) -> int:
    """Return how many endpoints of the other side ``endpoint`` has matched.

    ``endpoint``: a publisher or a subscription.
    """
    if hasattr(endpoint, "get_subscription_count"):
        return endpoint.get_subscription_count()
    return endpoint.get_publisher_count()


def expected_matches(nodes) -> list:
    """Return (endpoint, n) for every publisher and subscription of ``nodes`` that should match.

    n > 0: how many compatible endpoints of the other side among ``nodes`` share its topic.
    """
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    subscriptions: dict[str, list] = {}
    publishers: dict[str, list] = {}
    for node in nodes:
        for sub in node.subscriptions:
            subscriptions.setdefault(sub.topic_name, []).append(sub.qos_profile)
        for pub in node.publishers:
            publishers.setdefault(pub.topic_name, []).append(pub.qos_profile)
    expected = []
    for node in nodes:
        for pub in node.publishers:
            n = sum(1 for qos in subscriptions.get(pub.topic_name, ())
                    if qos_check_compatible(pub.qos_profile, qos)[0] != QoSCompatibility.ERROR)
            if n:
                expected.append((pub, n))
    for node in nodes:
        for sub in node.subscriptions:
            n = sum(1 for qos in publishers.get(sub.topic_name, ())
                    if qos_check_compatible(qos, sub.qos_profile)[0] != QoSCompatibility.ERROR)
            if n:
                expected.append((sub, n))
    return expected


def unmatched_endpoints(expected) -> list[str]:
    """Return the endpoints of ``expected`` that have not yet matched all they should.

    ``expected`` from :func:`expected_matches`; each as ``"topic (k of n)"``.
    """
    return [f"{e.topic_name} ({_matches(e)} of {n})" for e, n in expected if _matches(e) < n]


__all__ = ["expected_matches", "unmatched_endpoints"]
