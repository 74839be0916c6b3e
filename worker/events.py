"""Progress pushed over Redis pub/sub: workers publish, the API's event streams forward.

Each synthesis has one channel, ``motionsynth:events:<id>``. A message is small JSON,
``{"kind": "progress" | "status", "at": <epoch seconds>}``: it says *that* something
changed and when, not what. A stream answers it with one status read, so what a client sees
is always a whole, consistent snapshot, whichever messages it missed (pub/sub delivers only
to who listens at that moment: a late client reads the current state first).
"""

from __future__ import annotations

import json
import time
from typing import Any

from worker import constants as c

PROGRESS = "progress"
"""A start was recorded."""

STATUS = "status"
"""The synthesis' status changed."""


def channel(synthesis_id: str) -> str:
    """The pub/sub channel of one synthesis."""
    return f"{c.KEY_PREFIX}:events:{synthesis_id}"


def message(kind: str) -> str:
    """The JSON published for a change of ``kind``, stamped with the time of the change."""
    return json.dumps({"kind": kind, "at": time.time()})


def publish(pipe: Any, synthesis_id: str, kind: str) -> None:
    """Queue a PUBLISH on a pipeline, so the event leaves with the write it announces."""
    pipe.publish(channel(synthesis_id), message(kind))


def parse(data: bytes | str) -> dict[str, Any]:
    """Inverse of :func:`message` (an unreadable message still means "something changed")."""
    try:
        parsed = json.loads(data)
    except (TypeError, ValueError):
        return {"kind": PROGRESS, "at": None}
    return parsed if isinstance(parsed, dict) else {"kind": PROGRESS, "at": None}
