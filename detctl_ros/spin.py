"""Executors for control-loop nodes, chosen by name: 'waitset' (default for policy_node), 'single', 'events',
'multi'.

Why 'waitset': rclpy's executors rebuild a wait set of every entity of the node on each wake (lifecycle and
parameter services, timers, QoS event handlers): on this machine that is ~100-150 us of CPU per message,
more than the actor's forward pass. The wait-set loop waits on the hot subscriptions alone, runs their
callbacks as soon as a message is there, and gives the executor a turn (services, timers, parameter
changes) whenever no message came for `idle_s`, and at least every `busy_s` while messages stream.
(sim_bridge_node.spin_lockstep runs the same loop on the bridge's command subscription.)
"""
import contextlib
import signal
import time

import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

EXECUTORS = ('waitset', 'single', 'events', 'multi')


def init_with_stop_flag(args=None):
    """rclpy.init without rclpy's signal handlers; SIGINT/SIGTERM append to the returned list instead.

    Why: rclpy's handler shuts the context down at once, before a node could publish its last zero-effort
    command or persist its state; nodes poll the list and clean up with the context still alive."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    return stop


def wall_timer(node, period, callback):
    """A timer on the steady clock whatever use_sim_time says. Why: with sim time a node's timers run on
    the bridge's /clock, which stands still while the bridge waits (paused, waiting for consumers, or dead):
    heartbeats, pacing, watchdogs and diagnostics would stop exactly when they are needed."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def make_executor(kind, context=None):
    if kind not in EXECUTORS:
        raise ValueError('executor must be one of %s, not %r' % (', '.join(EXECUTORS), kind))
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'multi':
        return MultiThreadedExecutor(num_threads=2, context=context)
    return SingleThreadedExecutor(context=context)


def spin(node, executor, kind, hot, stop, idle_s=0.02, busy_s=0.1):
    """Run until the context shuts down or `stop` (a list) is non-empty.

    hot: [(subscription, callback)] or [(subscription, callback, True)] served directly by the 'waitset'
    loop; with True the callback gets (msg, message_info) instead of msg. The subscriptions may belong to
    several nodes of one context (sim_policy composes the bridge and the policy this way). Ignored by the
    other kinds, whose executor serves every entity itself.
    """
    ctx = node.context
    if kind != 'waitset':
        while ctx.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
        return
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    hot = [(h[0], h[1], len(h) > 2 and bool(h[2])) for h in hot]
    wait_set = _rclpy.WaitSet(len(hot), 0, 0, 0, 0, 0, ctx.handle)
    timeout_ns = int(idle_s * 1e9)
    next_turn = 0.0
    while ctx.ok() and not stop:
        try:
            got = []
            with contextlib.ExitStack() as held:
                held.enter_context(ctx.handle)
                for sub, _, _ in hot:
                    held.enter_context(sub.handle)
                wait_set.clear_entities()
                for sub, _, _ in hot:
                    wait_set.add_subscription(sub.handle)
                wait_set.wait(timeout_ns)
                ready = wait_set.get_ready_entities('subscription')
                for sub, cb, with_info in hot:
                    if sub.handle.pointer in ready:
                        m = sub.handle.take_message(sub.msg_type, sub.raw)
                        if m is not None:
                            got.append((cb, m if with_info else m[:1]))
            for cb, args in got:
                cb(*args)
            now = time.monotonic()
            if not got:  # idle: let the executor run whatever is ready (timers, services, parameters)
                for _ in range(5):
                    executor.spin_once(timeout_sec=0)
                next_turn = now + busy_s
            elif now >= next_turn:  # streaming: one executor turn per busy_s keeps services answering
                executor.spin_once(timeout_sec=0)
                next_turn = now + busy_s
        except Exception:  # noqa: BLE001 - the context went down (a signal; rclpy's own SIGTERM handler shuts
            if ctx.ok():   # it down between two waits): a normal exit. Anything else is a real error.
                raise
            return
