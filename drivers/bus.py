"""The one way the toolbox opens a python-can bus (``socketcan``, ``virtual``, ``udp_multicast``, vendor ...).

:func:`open_bus` wraps :class:`can.Bus` so that a bus that cannot be opened
is one :class:`~gbe_filters.errors.BusError` line, whatever python-can raised.
Every opening is logged (logger ``gbe_filters.drivers.bus``).
"""

from __future__ import annotations

import logging
from typing import Any

from gbe_filters.errors import BusError

logger = logging.getLogger(__name__)


def why(exc: BaseException) -> str:
    """First line of an exception's message (or its type), at most 200 characters."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text[:200]


def open_bus(interface: str, channel: str, **kwargs: Any):
    """``can.Bus(interface=..., channel=..., **kwargs)`` with one-line errors (:class:`~gbe_filters.errors.BusError`)."""
    import can

    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as exc:  # noqa: BLE001 - python-can backends raise anything (CanError, OSError, NameError ...)
        raise BusError(f"cannot open CAN bus {interface}:{channel} ({why(exc)})") from None
    logger.info("opened CAN bus %s:%s", interface, channel)
    return bus
