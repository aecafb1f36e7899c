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
import importlib.metadata
import signal
import time

import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

EXECUTORS = ('waitset', 'single', 'events', 'multi')
# The wait-set loop uses rclpy internals that are not public API (the C extension's WaitSet, a
# subscription's handle.take_message, the context handle): it runs only on rclpy major versions it was
# written and tested against, and where those pieces are there; elsewhere the nodes spin the executor.
WAITSET_RCLPY_MAJORS = (7,)   # ROS 2 Jazzy


def _rclpy_version():
    """rclpy's version as a tuple of ints, or None where no distribution metadata says it (a source build)."""
    for dist in ('ros-jazzy-rclpy', 'rclpy'):
        try:
            return tuple(int(p) for p in importlib.metadata.version(dist).split('.')[:3] if p.isdigit())
        except (importlib.metadata.PackageNotFoundError, ValueError):
            continue
    return None


def waitset_support(version=None):
    """(True, '') where the wait-set loop can run, else (False, why). `version` overrides rclpy's (tests)."""
    version = _rclpy_version() if version is None else version
    if version is not None and version[:1] and version[0] not in WAITSET_RCLPY_MAJORS:
        return False, 'rclpy %s is not a version the wait-set loop was tested with (major %s)' % (
            '.'.join(map(str, version)), ', '.join(map(str, WAITSET_RCLPY_MAJORS)))
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.subscription import Subscription
    except ImportError as e:
        return False, 'rclpy internals not importable: %s' % e
    missing = [name for owner, names in ((_rclpy, ('WaitSet',)), (Subscription, ('handle',)))
               for name in names if not hasattr(owner, name)]
    missing += ['WaitSet.' + name for name in ('clear_entities', 'add_subscription', 'wait', 'get_ready_entities')
                if hasattr(_rclpy, 'WaitSet') and not hasattr(_rclpy.WaitSet, name)]
    if missing:
        return False, 'rclpy lacks %s' % ', '.join(missing)
    return True, ''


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
    loop; with True the callback gets (msg, message_info) instead of msg; a fourth element, a function,
    takes the message instead of rclpy (returning (msg, info) or None). The subscriptions may belong to
    several nodes of one context (sim_policy composes the bridge and the policy this way). Ignored by the
    other kinds, whose executor serves every entity itself, and where waitset_support() says no (the
    subscriptions' own callbacks then get the messages from the executor).
    """
    ctx = node.context
    if kind == 'waitset':
        supported, why = waitset_support()
        if not supported:
            node.get_logger().warning('executor waitset: %s; spinning the executor instead' % why)
            kind = 'single'
    if kind != 'waitset':
        while ctx.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
        return
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    hot = [(h[0], h[1], len(h) > 2 and bool(h[2]), h[3] if len(h) > 3 else None) for h in hot]
    wait_set = _rclpy.WaitSet(len(hot), 0, 0, 0, 0, 0, ctx.handle)
    timeout_ns = int(idle_s * 1e9)
    next_turn = 0.0
    while ctx.ok() and not stop:
        try:
            got = []
            with contextlib.ExitStack() as held:
                held.enter_context(ctx.handle)
                for sub, *_ in hot:
                    held.enter_context(sub.handle)
                wait_set.clear_entities()
                for sub, *_ in hot:
                    wait_set.add_subscription(sub.handle)
                wait_set.wait(timeout_ns)
                ready = wait_set.get_ready_entities('subscription')
                for sub, cb, with_info, take in hot:
                    if sub.handle.pointer in ready:
                        m = take() if take else sub.handle.take_message(sub.msg_type, sub.raw)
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
