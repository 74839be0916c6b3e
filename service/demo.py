"""``python -m service.demo FILE`` is ``motionsynth demo FILE``.

Its work is in :mod:`service.demo_client`, which the command line imports; this module
only imports the command line, so that the two never import each other.
"""

from __future__ import annotations

import sys

from service.cli import main as cli


def main(argv: list[str] | None = None) -> None:
    """Run ``motionsynth demo`` with ``argv`` (default: this process' arguments)."""
    cli(["demo", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    main()
