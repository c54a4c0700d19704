"""One process's robots on the network: they join the fleet, answer its commands by the fleet's
rules, and leave when the run is over."""

import json
import queue
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

import zenoh

from . import protocol as p


class Body:
    """A robot as the fleet commands it: subclass it for your robot (or a ROS 2 node's view of it)."""

    def observe(self) -> List[float]:
        raise NotImplementedError

    def constraint(self) -> bool:
        raise NotImplementedError

    def supervise(self, action_dims: int) -> List[float]:
        """Teleoperation by the supervisor on the robot's side: the action it executes now."""
        return [0.0] * action_dims

    def step(self, action: List[float]) -> p.MoveOutcome:
        raise NotImplementedError

    def reset(self) -> None:
        raise NotImplementedError


def respond(body: Body, c: p.Command, action_dims: int) -> p.Report:
    """Carries out command `c` on `body` by the fleet's rules: a robot that moves and does not
    violate a constraint is reset when it succeeded or its horizon is over; a finished hard reset
    resets it whatever it did."""
    moved, executed = None, None
    if c.act == "move":
        moved = body.step(c.action)
    elif c.act == "supervise":
        executed = [float(x) for x in body.supervise(action_dims)]
        moved = body.step(executed)
    nxt = [float(x) for x in body.observe()]
    nc = bool(body.constraint())
    soft = moved is not None and not nc and (moved.success or c.horizon)
    start = None
    if soft or c.hard_reset:
        body.reset()
        start = ([float(x) for x in body.observe()], bool(body.constraint()))
    return p.Report(c.session, c.step, moved, executed, nxt, nc, start)


class Refused(RuntimeError):
    """The fleet let none of the host's robots in."""


class Report:
    """How a host's run ended: `ended` ("finished" or "fleet gone"), the robots that took part,
    and those refused with the fleet's reasons."""

    def __init__(self, ended: str, took_part: List[int], refused: Dict[int, str]):
        self.ended, self.took_part, self.refused = ended, took_part, refused

    def __str__(self) -> str:
        head = ("the run is over (the fleet said so)" if self.ended == "finished" else
                "the fleet is gone without saying the run was over (it stopped, or ended unheard)")
        text = f"{head}: {len(self.took_part)} robots took part"
        if self.refused:
            text += "; refused: " + ", ".join(f"robot {r} ({why})" for r, why in sorted(self.refused.items()))
        return text


def session(endpoint: str, tls: Optional[Tuple[str, str, str]] = None) -> "zenoh.Session":
    """A zenoh peer that connects to the fleet's endpoint and listens on nothing itself; at a
    `tls/` endpoint it shows `tls` = (root CA, certificate, private key), PEM files: its own
    certificate signed by the authority the fleet trusts, against which it checks the fleet's."""
    if endpoint.startswith("tls/") and tls is None:
        raise ValueError(f"{endpoint} is a TLS endpoint: the robots need a certificate the fleet's "
                         "authority signed, Host(..., tls=(root_ca, certificate, private_key))")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if tls is not None:
        root_ca, certificate, private_key = tls
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(root_ca)))
        conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(certificate)))
        conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(private_key)))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    return zenoh.open(conf)


class Host:
    """Robots of one process: `Host(endpoint, fleet).robot(i, key)…run(make_body)`."""

    def __init__(self, endpoint: str, fleet: str = "fleet", hello_every: float = 0.2,
                 join_timeout: Optional[float] = None, tls: Optional[Tuple[str, str, str]] = None):
        self.endpoint, self.fleet, self.tls = endpoint, fleet, tls
        self.hello_every, self.join_timeout = hello_every, join_timeout
        self.robots: Dict[int, str] = {}

    def robot(self, index: int, key: str) -> "Host":
        self.robots[index] = key
        return self

    def run(self, make_body: Callable[[int, int], Body]) -> Report:
        """Joins every robot, then answers the fleet's commands until the fleet says the run is
        over for all of them, or is gone (its liveliness token). `make_body(robot, seed)` makes a
        robot's body once it is welcomed. A robot the fleet refuses is said on stderr and left
        out, the others go on; `Refused` when it refuses them all. Returns how it ended."""
        z = session(self.endpoint, self.tls)
        inbox: "queue.Queue" = queue.Queue()
        alive = {"there": None}

        def liveliness(sample) -> None:
            alive["there"] = sample.kind == zenoh.SampleKind.PUT

        subs = [z.liveliness().declare_subscriber(p.alive_key(self.fleet), liveliness, history=True)]
        for i in self.robots:
            subs.append(z.declare_subscriber(p.down_key(self.fleet, i),
                                             lambda s, i=i: inbox.put((i, s.payload.to_bytes()))))
        pubs = {i: z.declare_publisher(p.up_key(self.fleet, i)) for i in self.robots}
        joined: Dict[int, tuple] = {}  # robot -> (session, body, action dims)
        finished = set()
        refused: Dict[int, str] = {}
        started, last_hello = time.monotonic(), None
        try:
            while len(finished) + len(refused) < len(self.robots):
                if joined and alive["there"] is False:
                    return Report("fleet gone", sorted(set(joined) | finished), refused)
                waiting = [i for i in self.robots if i not in joined and i not in finished and i not in refused]
                if waiting and (last_hello is None or time.monotonic() - last_hello >= self.hello_every):
                    if self.join_timeout is not None and time.monotonic() - started > self.join_timeout:
                        raise TimeoutError(f"no fleet at {self.endpoint} welcomed robot {waiting[0]}")
                    for i in waiting:
                        pubs[i].put(p.hello(self.robots[i]))
                    last_hello = time.monotonic()
                batch = []
                try:
                    batch.append(inbox.get(timeout=self.hello_every))
                    while True:
                        batch.append(inbox.get_nowait())
                except queue.Empty:
                    pass
                commands: Dict[int, p.Command] = {}
                for i, raw in batch:
                    try:
                        m = p.decode_down(raw)
                    except p.DecodeError as e:
                        print(f"robot {i}: a message from the fleet could not be read: {e}", file=sys.stderr)
                        continue
                    if isinstance(m, p.Welcome) and i in refused:
                        continue
                    if isinstance(m, p.Welcome):
                        body = make_body(i, m.seed)
                        joined[i] = (m.session, body, m.action_dims)
                        pubs[i].put(p.ready(m.session, body.observe(), body.constraint()))
                        commands.pop(i, None)
                    elif isinstance(m, p.Refused):
                        if i in refused:
                            continue
                        refused[i] = m.reason
                        commands.pop(i, None)
                        others = len(self.robots) - len(refused)
                        print(f"robot {i} refused by the fleet: {m.reason}; the host goes on with its "
                              f"{others} other robots", file=sys.stderr)
                    elif isinstance(m, p.Command):
                        # Of several commands only the newest: a robot that fell behind catches up.
                        if i not in commands or commands[i].step <= m.step:
                            commands[i] = m
                    elif isinstance(m, p.Error):
                        print(f"robot {i}: the fleet could not read a message: {m.reason}", file=sys.stderr)
                    elif isinstance(m, p.Finished):
                        finished.add(i)
                for i, c in commands.items():
                    if i in joined and joined[i][0] == c.session:
                        s, body, dims = joined[i]
                        pubs[i].put(p.report(respond(body, c, dims)))
            if len(refused) == len(self.robots):
                first = min(refused)
                raise Refused(f"robot {first} refused by the fleet: {refused[first]}; "
                              "no robot of this host was let in")
            return Report("finished", sorted(finished), refused)
        finally:
            for s in subs:
                s.undeclare()
            z.close()
