"""Error classes of ehas. Every package raises these, never a bare Exception."""


class RigError(Exception):
    """Base class of every ehas error."""


class ConfigError(RigError, ValueError):
    """A rig description or a parameter is malformed, missing or out of range.

    The message always names the offending key with its dotted path.
    """


class SimulationError(RigError, RuntimeError):
    """The plant or a controller reached a state it cannot continue from (NaN, inf)."""
