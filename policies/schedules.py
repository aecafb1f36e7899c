"""Schedules shared by training (exploration noise, epsilon) and serving (policy_node's explore mode)."""


def linear_schedule(start, end, duration, t):
    """start -> end linearly over `duration` steps, then end (duration <= 0: end throughout)."""
    if duration <= 0:
        return end
    return start + (end - start) * min(1.0, t / duration)
