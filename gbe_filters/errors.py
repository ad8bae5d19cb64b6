"""Every exception gbe-filters raises on purpose, in one module (like ``can.exceptions``).

One root, :class:`GbeError` (a :class:`ValueError`, so callers may catch
either).  Everything a user can cause -- a bad file, a bad value, a bus that
fails -- is a subclass with a one-line message that names the input, never a
command-line flag; the ``gbe`` command line turns any of them into that line on
stderr and exit code 2.

The tree::

    GbeError
    +-- InputError             numerical input: shape, NaN/inf, range, unknown name
    +-- ModelFileError         model file missing, malformed, unknown schema
    +-- VehicleError           a vehicle file (TOML) or preset that is missing, malformed or non-physical
    +-- FastsimError           FASTSim (optional plant) not installed, unknown vehicle, or a run that fails
    +-- EstimatorStateError    estimator / online-model state (checkpoint payload) malformed
    +-- EstimatorCheckError    an object that does not follow the estimator protocol
    +-- EstimatorError         an estimator (e.g. a plug-in's) that fails while it runs, or cannot be loaded
    +-- OutputError            an output file that cannot be written
    +-- FleetError             fleet statistics that cannot be formed
    +-- LogError               a telemetry log that cannot be opened or read at all
    +-- ProfileError           a signal profile (TOML) that is missing or invalid
    +-- DbcError               a DBC file that is missing or invalid
    +-- CanEncodeError         telemetry that cannot be encoded as CAN frames
    +-- BusError               a CAN bus that cannot be opened or stops working
    +-- CheckpointError        a checkpoint missing, corrupt, or from another run
    +-- SumoError              a SUMO co-simulation fault
    |   +-- SumoNetError       a SUMO network file that is missing or unreadable
    +-- RouterError            routing faults
    |   +-- NetworkError       a network that cannot be built
    |   |   +-- NoPassengerEdgesError
    |   +-- UnknownEdgeError
    |   +-- UnreachableError
    |   +-- PlaceError         a place (x/y, lon/lat) that cannot be snapped to an edge
    |   +-- BudgetInfeasibleError
    |   +-- NegativeCycleError
    +-- DemoError              the end-to-end demo could not run
    +-- FleetInputError        fleet replay inputs (log groups, vehicle names) invalid
    +-- CommandError           a bad combination of command-line options
"""

from __future__ import annotations

__all__ = [
    "GbeError",
    "InputError",
    "ModelFileError",
    "VehicleError",
    "FastsimError",
    "EstimatorStateError",
    "EstimatorCheckError",
    "EstimatorError",
    "OutputError",
    "FleetError",
    "LogError",
    "ProfileError",
    "DbcError",
    "CanEncodeError",
    "BusError",
    "CheckpointError",
    "SumoError",
    "SumoNetError",
    "RouterError",
    "NetworkError",
    "NoPassengerEdgesError",
    "UnknownEdgeError",
    "UnreachableError",
    "PlaceError",
    "BudgetInfeasibleError",
    "NegativeCycleError",
    "DemoError",
    "FleetInputError",
    "CommandError",
]


class GbeError(ValueError):
    """Base class for all user-facing errors of gbe-filters."""


class InputError(GbeError):
    """Invalid numerical input: bad shape, NaN/inf, speed <= 0, out of range, unknown name."""


class ModelFileError(GbeError):
    """A model file that is missing, malformed or of an unknown schema version."""


class VehicleError(GbeError):
    """A vehicle file or preset that is missing, malformed (unknown key, missing field) or non-physical."""


class FastsimError(GbeError):
    """FASTSim is not installed, does not know the vehicle or cycle, or a simulation fails."""


class EstimatorStateError(GbeError):
    """A state dict (checkpoint payload) that is malformed or of an unknown version."""


class EstimatorCheckError(GbeError):
    """An object that does not follow the estimator protocol (the message lists the failed checks)."""


class EstimatorError(GbeError):
    """An estimator that raised while it ran (``advance``, ``predict``, ``update``), or a plug-in that cannot load."""


class OutputError(GbeError):
    """An output file that cannot be written (directory missing, not writable, ...)."""


class FleetError(GbeError):
    """Fleet statistics that cannot be formed (too few vehicles, mismatched models)."""


class LogError(GbeError):
    """A log that cannot be opened or read at all (missing, unreadable, unknown format)."""


class ProfileError(GbeError):
    """A signal profile that is missing, malformed or names unknown fields."""


class DbcError(GbeError):
    """A DBC file that cannot be read, or a profile signal missing from it."""


class CanEncodeError(GbeError):
    """Telemetry that cannot be encoded as CAN frames, or a frame sink that fails."""


class BusError(GbeError):
    """A CAN bus that cannot be opened or stops working."""


class CheckpointError(GbeError):
    """A checkpoint that is missing, corrupt, truncated or from another run."""


class SumoError(GbeError):
    """A fault of the SUMO co-simulation (bad route, vehicle lost, libsumo error)."""


class SumoNetError(SumoError):
    """A SUMO network file that is missing, truncated or not a network."""


class RouterError(GbeError):
    """Base class of routing errors."""


class NetworkError(RouterError):
    """A network file or array set that cannot be turned into a routing graph."""


class NoPassengerEdgesError(NetworkError):
    """The network has no edge that the vehicle class may use."""


class UnknownEdgeError(RouterError):
    """An edge id that is not in the network (or not usable by the vehicle class)."""


class UnreachableError(RouterError):
    """No path from the origin to the destination."""


class PlaceError(RouterError):
    """A place (x/y or lon/lat) that cannot be snapped to an edge (too far, no projection ...)."""


class BudgetInfeasibleError(RouterError):
    """A time budget below the fastest possible travel time."""


class NegativeCycleError(RouterError):
    """Edge costs with a negative cycle (no shortest path exists)."""


class DemoError(GbeError):
    """The demo could not run (a fault of the simulation or the bus)."""


class FleetInputError(GbeError):
    """Fleet replay inputs (log files, vehicle grouping) that cannot be used."""


class CommandError(GbeError):
    """A user error detected by a CLI command (bad combination of options ...)."""
