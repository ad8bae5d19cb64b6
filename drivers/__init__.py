"""Telemetry drivers: CAN (candump logs, live python-can buses) and SUMO (libsumo).

Every driver turns its source into :class:`gbe_filters.drivers.telemetry.Telemetry` samples;
nothing downstream knows the source.
"""
