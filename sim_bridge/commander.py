"""Which publisher on effort_controller/commands the bridge obeys: one at a time.

ros2_control gives a command interface to one controller at a time; a topic has no such rule, so a second
publisher (a forgotten `ros2 topic pub`, a second policy in the wrong namespace) would interleave its
efforts with the policy's. `CommanderGate` picks one commander and refuses the rest:

- `name` set (a node name, `policy_node`, or a full one, `/env0/policy_node`): the publisher of that node;
- otherwise the first publisher matched (in the order the graph showed them; several seen in one look:
  whichever commands first). Before the graph has shown any, the first to command.
When the commander leaves the graph the choice is made again among those left.

Publishers are told apart by their GID (the node reads it per message: detctl_ros.publisher_gid). With no
GID (`None`: the rclpy in use cannot say) every command is admitted, and `ambiguous` says when that matters.
Pure logic, no ROS: the node feeds it the graph and each command's GID.
"""
from __future__ import annotations


def names_node(name: str, node_fqn: str) -> bool:
    """Does a `commander` parameter value name this node (`/ns/node`)? A bare name matches any namespace."""
    if not name:
        return True
    if name.startswith('/'):
        return node_fqn == name
    return node_fqn.rsplit('/', 1)[-1] == name


class CommanderGate:
    def __init__(self, name: str = ''):
        self.name = name
        self.publishers = {}      # gid -> node fqn, matched publishers in the order first seen
        self.commander = None     # gid of the publisher whose commands are applied
        self.tied = set()         # several candidates appeared at once: the first to command wins
        self.refused = {}         # gid -> commands refused from it
        self.events = []          # lines for the node to log (it empties the list)
        self.provisional = {}     # gid -> graph looks left: admitted before discovery showed it
        self.unnamed_refusals = {}  # gid -> graph looks left: refused before discovery named it (logged then)

    def node_of(self, gid) -> str:
        return self.publishers.get(gid, '?')

    def update(self, publishers):
        """The graph now: [(gid bytes, node fqn)] of the publishers matched on the command topic."""
        now = dict(publishers)
        for gid in list(self.provisional):
            if gid in now:
                del self.provisional[gid]
                self.publishers[gid] = now[gid]
            else:
                self.provisional[gid] -= 1
                if self.provisional[gid] > 0:
                    now[gid] = self.publishers[gid]  # not on the graph yet: kept a while
                else:
                    del self.provisional[gid]
        for gid in [g for g in self.publishers if g not in now]:
            node = self.publishers.pop(gid)
            self.tied.discard(gid)
            if gid == self.commander:
                self.commander = None
                self.events.append('commander %s left' % node)
        new = [(g, n) for g, n in now.items() if g not in self.publishers]
        for gid in self.publishers:  # discovery may report a node's name later than its endpoints
            self.publishers[gid] = now.get(gid, self.publishers[gid])
        self.publishers.update(new)
        if self.commander is not None:
            for gid, node in new:
                self.events.append('another publisher on the command topic: %s (its commands are refused; '
                                   'the commander is %s)' % (node, self.node_of(self.commander)))
            self._name_refusals()
            return
        candidates = [g for g, n in self.publishers.items() if names_node(self.name, n)]
        if len(candidates) == 1 or (candidates and not self.tied and not new):
            self._choose(candidates[0])
        elif candidates:
            self.tied = set(candidates)
        self._name_refusals()

    def _name_refusals(self):
        """A publisher refused before the graph showed it is logged once the graph names it (or, if it never
        does, after PROVISIONAL_LOOKS looks, as '?'), so the log says who was refused."""
        for gid in list(self.unnamed_refusals):
            self.unnamed_refusals[gid] -= 1
            if gid in self.publishers or self.unnamed_refusals[gid] <= 0:
                del self.unnamed_refusals[gid]
                self._refusal_line(gid)

    def _choose(self, gid):
        self.commander = gid
        self.tied.clear()
        self.events.append('commander: %s%s' % (self.node_of(gid), ' (named by the commander parameter)'
                                                 if self.name else ' (the first publisher matched)'))

    def admit(self, gid) -> str:
        """'commander' (apply it), 'other' (refuse: another publisher) or 'unknown' (a GID the graph has not
        shown yet: look again, then ask `admit_unknown`)."""
        if gid is None or gid == self.commander:
            return 'commander'
        if gid in self.tied:
            self._choose(gid)
            return 'commander'
        if gid not in self.publishers:
            return 'unknown'
        self._refuse(gid)
        return 'other'

    PROVISIONAL_LOOKS = 25  # graph looks an admitted-but-undiscovered publisher is kept without showing up

    def admit_unknown(self, gid) -> bool:
        """A GID still not on the graph after a fresh look (discovery lags the first samples): the first to
        command becomes the commander when none is chosen and none is named; otherwise refused."""
        if self.commander is None and not self.name and not self.tied:
            self.publishers[gid] = '?'
            self.provisional[gid] = self.PROVISIONAL_LOOKS
            self._choose(gid)
            return True
        self._refuse(gid)
        return False

    def _refuse(self, gid):
        n = self.refused.get(gid, 0)
        self.refused[gid] = n + 1
        if n == 0:
            if gid in self.publishers:
                self._refusal_line(gid)
            else:
                self.unnamed_refusals[gid] = self.PROVISIONAL_LOOKS

    def _refusal_line(self, gid):
        self.events.append('refusing effort commands from %s: the commander is %s' % (
            self.node_of(gid), self.node_of(self.commander) if self.commander else 'not matched yet'))

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())

    def ambiguous(self, identifies: bool) -> bool:
        """Publishers cannot be told apart (no GIDs) and more than one is matched."""
        return not identifies and len(self.publishers) > 1
