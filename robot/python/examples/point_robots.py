"""Point robots in the plane, hosted as remote robots of a fleet whose task has 2-D observations
and actions (the navigation scenes', and scenes/own_robots.ron's Spaces task): each starts near (-1, 0) and should reach the unit disc
around (1, 0) without leaving the square [-2, 2]²; its own supervisor heads straight for the goal.

    python point_robots.py ENDPOINT FLEET KEYS_FILE FIRST COUNT [ROOT_CA CERTIFICATE PRIVATE_KEY]

KEYS_FILE is the file the fleet printed (`robots' keys: runs/<run>.keys`, for a scene with
`keys: Generated`); the three PEM files are for a fleet at a `tls/` endpoint.
"""

import math
import random
import sys

from fleet_robot import Body, Host, MoveOutcome


class PointRobot(Body):
    def __init__(self, seed: int):
        self.rng = random.Random(seed)
        self.reset()

    def reset(self):
        self.x, self.y = -1.0 + self.rng.gauss(0, 0.1), self.rng.gauss(0, 0.1)

    def observe(self):
        return [self.x, self.y]

    def constraint(self):
        return abs(self.x) > 2 or abs(self.y) > 2

    def supervise(self, action_dims):
        dx, dy = 1.0 - self.x, -self.y
        norm = max(math.hypot(dx, dy), 1e-9)
        return [dx / norm, dy / norm]

    def step(self, action):
        a = [max(-1.0, min(1.0, float(v))) for v in action]
        self.x += 0.1 * a[0] + self.rng.gauss(0, 0.01)
        self.y += 0.1 * a[1] + self.rng.gauss(0, 0.01)
        success = math.hypot(self.x - 1.0, self.y) < 0.25
        return MoveOutcome(success, int(success), float(success))


def main():
    endpoint, fleet, keys_file, first, count = sys.argv[1:6]
    tls = tuple(sys.argv[6:9]) if len(sys.argv) >= 9 else None
    keys = {}
    for line in open(keys_file):
        words = line.split("#")[0].split()
        if len(words) == 2:
            keys[int(words[0])] = words[1]
    host = Host(endpoint, fleet, join_timeout=120, tls=tls)
    for i in range(int(first), int(first) + int(count)):
        host.robot(i, keys[i])
    report = host.run(lambda robot, seed: PointRobot(seed))
    print(report, file=sys.stderr)
    # Every robot to the end, and the end heard: 0; anything else says so by the status too.
    sys.exit(0 if report.ended == "finished" and not report.refused else 1)


if __name__ == "__main__":
    main()
