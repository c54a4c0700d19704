"""The messages between a fleet and its robots, byte for byte as the Rust crate `fleet-robot`
writes them (its `protocol` module documents the layout): little-endian, `FL`, the version, the
kind, then the kind's fields."""

import math
import struct
from dataclasses import dataclass, field
from typing import List, Optional

VERSION = 1
MAX_MESSAGE = 1 << 20
_MAGIC = b"FL"


class DecodeError(ValueError):
    """A message that could not be read."""


def up_key(fleet: str, robot: int) -> str:
    return f"fleet/{fleet}/up/{robot}"


def down_key(fleet: str, robot: int) -> str:
    return f"fleet/{fleet}/down/{robot}"


def alive_key(fleet: str) -> str:
    """The fleet's liveliness token while it runs: it goes when the fleet does."""
    return f"fleet/{fleet}/alive"


@dataclass
class MoveOutcome:
    success: bool = False
    successes: int = 0
    reward: float = 0.0


@dataclass
class Report:
    session: int
    step: int
    moved: Optional[MoveOutcome]
    executed: Optional[List[float]]
    next: List[float]
    next_constraint: bool
    reset: Optional[tuple] = None  # (observation, constraint)


@dataclass
class Command:
    session: int
    step: int
    act: str  # "hold", "move" or "supervise"
    action: List[float] = field(default_factory=list)
    horizon: bool = False
    hard_reset: bool = False


@dataclass
class Welcome:
    session: int
    seed: int
    observation_dims: int
    action_dims: int


@dataclass
class Refused:
    reason: str


@dataclass
class Error:
    reason: str


@dataclass
class Finished:
    pass


def _values(v) -> bytes:
    v = [float(x) for x in v]
    return struct.pack(f"<I{len(v)}f", len(v), *v)


def _text(s: str) -> bytes:
    b = s.encode()[:65535]
    return struct.pack("<H", len(b)) + b


def _head(kind: int) -> bytes:
    return _MAGIC + bytes([VERSION, kind])


def hello(token: str) -> bytes:
    return _head(1) + _text(token)


def ready(session: int, observation, constraint: bool) -> bytes:
    return _head(2) + struct.pack("<Q", session) + _values(observation) + bytes([int(bool(constraint))])


def report(r: Report) -> bytes:
    m = r.moved or MoveOutcome()
    out = _head(3) + struct.pack("<QQ", r.session, r.step)
    out += bytes([int(r.moved is not None), int(bool(m.success))])
    out += struct.pack("<Id", int(m.successes), float(m.reward))
    out += bytes([int(r.executed is not None)]) + _values(r.executed or [])
    out += _values(r.next) + bytes([int(bool(r.next_constraint))])
    if r.reset is None:
        out += b"\x00"
    else:
        obs, c = r.reset
        out += b"\x01" + _values(obs) + bytes([int(bool(c))])
    return out


def bye(session: int) -> bytes:
    return _head(4) + struct.pack("<Q", session)


class _Reader:
    def __init__(self, b: bytes):
        self.b, self.i = b, 0

    def take(self, n: int, what: str) -> bytes:
        if self.i + n > len(self.b):
            raise DecodeError(f"the message ends inside its {what}")
        out = self.b[self.i:self.i + n]
        self.i += n
        return out

    def u8(self, what):
        return self.take(1, what)[0]

    def flag(self, what):
        v = self.u8(what)
        if v not in (0, 1):
            raise DecodeError(f"its {what} is neither 0 nor 1")
        return v == 1

    def u32(self, what):
        return struct.unpack("<I", self.take(4, what))[0]

    def u64(self, what):
        return struct.unpack("<Q", self.take(8, what))[0]

    def values(self, what):
        n = self.u32(what)
        v = list(struct.unpack(f"<{n}f", self.take(4 * n, what)))
        if not all(math.isfinite(x) for x in v):
            raise DecodeError(f"its {what} holds a value that is not finite")
        return v

    def text(self, what):
        n = struct.unpack("<H", self.take(2, what))[0]
        return self.take(n, what).decode()


def decode_down(b: bytes, limit: int = MAX_MESSAGE):
    """Reads a fleet's message: Welcome, Refused, Command, Error or Finished."""
    if len(b) > limit:
        raise DecodeError(f"a message of {len(b)} bytes is longer than the {limit} bytes allowed")
    if b[:2] != _MAGIC:
        raise DecodeError('not a fleet message (it does not start with "FL")')
    r = _Reader(b[2:])
    version = r.u8("version")
    if version != VERSION:
        raise DecodeError(f"protocol version {version}; this side speaks version {VERSION}")
    kind = r.u8("kind")
    if kind == 16:
        out = Welcome(r.u64("session"), r.u64("seed"), r.u32("observation dims"), r.u32("action dims"))
    elif kind == 17:
        out = Refused(r.text("reason"))
    elif kind == 18:
        session, step, act = r.u64("session"), r.u64("step"), r.u8("act")
        action = r.values("action")
        if act not in (0, 1, 2):
            raise DecodeError("its act is neither 0 nor 1")
        out = Command(session, step, ("hold", "move", "supervise")[act], action, r.flag("horizon"), r.flag("hard reset"))
    elif kind == 19:
        out = Error(r.text("reason"))
    elif kind == 20:
        out = Finished()
    else:
        raise DecodeError(f"unknown message kind {kind}")
    if r.i != len(r.b):
        raise DecodeError(f"{len(r.b) - r.i} bytes follow its last field")
    return out
