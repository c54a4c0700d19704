"""The robot side of a fleet, in Python: robots join a fleet over zenoh, execute what each step
decides for them, and report what happened (the same messages as the Rust crate `fleet-robot`).

    from fleet_robot import Body, Host, MoveOutcome

    class MyRobot(Body):
        def observe(self): ...
        def constraint(self): ...
        def step(self, action): ...; return MoveOutcome(success, successes, reward)
        def reset(self): ...

    Host("tcp/127.0.0.1:7447", "navigation").robot(0, "its key").run(lambda robot, seed: MyRobot())
"""

from .host import Body, Host, Refused, Report, respond, session
from .protocol import Command, DecodeError, MoveOutcome, Report, VERSION

__all__ = ["Body", "Host", "Refused", "Report", "respond", "session", "Command", "DecodeError", "MoveOutcome", "Report", "VERSION"]
