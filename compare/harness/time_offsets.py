"""Source time offsets (``sources.<name>.time_offset_s`` of the robot config), applied to a log.

A source whose clock or processing delays its stamps (a wheel-odometry twist
averaged over a trailing window, a GNSS receiver's latency, velocity commands
that lead the motion they cause) is corrected by adding its configured offset
to every stamp, and to its arrival times when the series carries them. The
harness does this in one place, when it prepares a log for a case, so every
estimator, the tick list and the scores see the same corrected stamps; the
log's metadata records what was applied so it is never applied twice.
"""

from __future__ import annotations

import logging
from dataclasses import replace

from compare.log import Log
from fusion.config import RobotConfig
from fusion.errors import LogError

logger = logging.getLogger(__name__)

#: metadata key of a log whose stamps were shifted: {source: offset [s]}
APPLIED_KEY = "time_offsets_s"


def configured_offsets(robot: RobotConfig) -> dict[str, float]:
    """{source: time_offset_s} for the robot's sources with a nonzero offset."""
    return {name: float(src.time_offset_s) for name, src in robot.sources.items() if src.time_offset_s != 0.0}


def apply_time_offsets(log: Log, robot: RobotConfig) -> Log:
    """The log with every configured source offset applied (the same log when there is none).

    LogError when the log was already shifted with different offsets (two
    configs applied to one log); applying the same offsets again is a no-op.
    """
    offsets = {n: dt for n, dt in configured_offsets(robot).items() if n in log.sources}
    applied = log.metadata.get(APPLIED_KEY)
    if applied is not None:
        if dict(applied) != offsets:
            raise LogError(f"log {log.name!r}: its stamps were already shifted by {dict(applied)}; "
                           f"cannot apply the robot config's time offsets {offsets} as well")
        return log
    if not offsets:
        return log
    logger.debug("log %s: source time offsets %s s", log.name, offsets)
    sources = {n: s.shift(offsets[n]) if n in offsets else s for n, s in log.sources.items()}
    return replace(log, sources=sources, metadata=dict(log.metadata) | {APPLIED_KEY: offsets})
