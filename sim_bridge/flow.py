"""Flow control of the transitions stream: how far a lockstep bridge may run ahead of its consumers.

The transitions publisher is reliable keep-last `transitions_depth`: DDS repairs a lost sample only while it
is still in the writer's history, so a consumer more than `depth` behind (a starved trainer, a DDS repair
waiting on the next heartbeat) would lose transitions. Consumers therefore acknowledge what they took (on
`transitions_ack`: key = the consumer's identity, value = the bridge index it expects next, or -1 while it
has taken nothing yet), and a lockstep bridge holds the next step while any live consumer is `window` or
more behind. With window < depth (and a reader queue of at least `window` on each consumer) every sample that
leaves the history was already taken. A consumer that has taken nothing yet (-1) counts from the index the
bridge had published when it first heard it, for `timeout` seconds: time enough for its first transition,
without holding the bridge for ever if that never comes (its reader matched before our writer did).

A consumer that stops acknowledging for `timeout` seconds (it hangs, or was replaced) stops holding the
bridge, and when no acknowledging publisher is matched any more (it exited) the bridge forgets them all at
once; the bridge counts them and goes on. Pure logic, no ROS: the node feeds it messages and asks.
"""
from __future__ import annotations


class AckWindow:
    def __init__(self, window: int, timeout: float):
        if window < 0:
            raise ValueError('transitions_window must be >= 0 (0 = no flow control), not %d' % window)
        if timeout <= 0:
            raise ValueError('ack_timeout must be > 0 s, not %g' % timeout)
        self.window = int(window)
        self.timeout = float(timeout)
        # key -> (the index it holds the bridge from, monotonic time last heard, time it holds until): a consumer
        # that has taken nothing yet holds from the index it joined at, until `timeout` after it joined
        self.consumers = {}
        self.expired = []        # keys that timed out, for the node to log (it empties the list)

    def on_ack(self, key: str, value: str, now: float, published: int = 0) -> str | None:
        """Take one acknowledgement (`published`: the bridge's index now); an error string (and no change) if it
        is not one."""
        if not key:
            return 'empty key'
        try:
            nxt = int(value)
        except (TypeError, ValueError):
            return 'value %r is not an integer' % (value,)
        if nxt < -1:
            return 'value %d is negative' % nxt
        # the latest one counts (one consumer's acknowledgements arrive in order): after a bridge restart a
        # consumer may briefly repeat its count from the bridge's previous process, which only means "not behind"
        if nxt >= 0:
            self.consumers[key] = (nxt, now, float('inf'))
        else:
            prev = self.consumers.get(key)
            joined = prev is not None and prev[2] != float('inf')   # heard before, still having taken nothing
            start, until = (prev[0], prev[2]) if joined else (int(published), now + self.timeout)
            self.consumers[key] = (start, now, until)
        return None

    def forget(self):
        """Every consumer is gone (none is matched any more): stop waiting at once, not after `timeout`."""
        self.expired.extend(self.consumers)
        self.consumers.clear()

    def _prune(self, now: float):
        for key in [k for k, (_, t, _) in self.consumers.items() if now - t > self.timeout]:
            del self.consumers[key]
            self.expired.append(key)

    def live(self, now: float) -> int:
        """How many consumers acknowledged within `timeout`."""
        self._prune(now)
        return len(self.consumers)

    def behind(self, published: int, now: float) -> int:
        """Transitions the slowest live consumer has not taken yet (0 without consumers)."""
        self._prune(now)
        taken = [n for n, _, until in self.consumers.values() if now <= until]
        return max(0, published - min(taken)) if taken else 0

    def full(self, published: int, now: float) -> bool:
        """Must a lockstep bridge hold its next step? (asked on every command: cheap without consumers)"""
        return self.window > 0 and bool(self.consumers) and self.behind(published, now) >= self.window
