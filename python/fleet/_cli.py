"""The `fleet` command installed with the package: the same command line as the Rust binary."""

import os
import shutil
import sys

from . import _fleet


def program() -> str:
    """The path of this `fleet` command, which a sweep runs its cells with."""
    found = shutil.which("fleet")
    script = os.path.join(os.path.dirname(sys.executable), "fleet")
    if os.path.exists(script):
        return script
    if found:
        return found
    raise FileNotFoundError("the package's `fleet` command is not installed beside this Python")


def main() -> None:
    # This script itself runs a sweep's cells (`fleet sweep` from this command).
    sys.exit(_fleet.main(["fleet", *sys.argv[1:]], os.path.abspath(sys.argv[0])))
