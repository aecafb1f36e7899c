"""Stop a training run cleanly on SIGTERM or SIGINT (`kill`, Ctrl-C, a container or service stop).

The first signal asks the training loop to stop at its next episode end, where a checkpoint resumes exactly,
and to write checkpoints/latest there: nothing trained so far is lost. A second signal stops at once (losing
only the steps since the last periodic checkpoint). A SIGINT that the parent set to be ignored (a `nohup ... &`
job) stays ignored."""
import contextlib
import signal
import sys
import threading

_received = []


def requested():
    """The number of the signal that asked this run to stop, or None."""
    return _received[0] if _received else None


def pause_due(pause_at, step):
    """At an episode end: whether the loop stops here resumably (`pause_at` reached, or a signal asked)."""
    return 0 < int(pause_at or 0) <= step or requested() is not None


def stopped_line(step, latest):
    """What a loop prints when it stops resumably."""
    return '[detctl] %s at step %d; continue with --resume %s' % (
        'stopped' if requested() else 'paused', step, latest)


def _handler(signum, frame):
    if _received:
        raise SystemExit(128 + signum)
    _received.append(signum)
    print('[detctl] %s: stopping at the next episode end with a resumable checkpoint (send it again to stop now)'
          % signal.Signals(signum).name, file=sys.stderr, flush=True)


@contextlib.contextmanager
def stop_at_episode_end_on_signals():
    """Install the handlers for the duration of a training loop (main thread only; elsewhere a no-op).
    Yields a list that holds, after the block, the signal that asked to stop (empty if none)."""
    del _received[:]
    got = []
    old = {}
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGTERM, signal.SIGINT):
            if signal.getsignal(s) is not signal.SIG_IGN:
                old[s] = signal.signal(s, _handler)
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        got.extend(_received)
        del _received[:]   # a later loop in this process starts unasked
