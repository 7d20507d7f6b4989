"""Errors of the library. The CLI maps every HfreconError to one line on stderr and exit code 1."""


class HfreconError(Exception):
    """Base of every error hfrecon raises on purpose; its message says what is wrong, what to do."""


class ConfigError(HfreconError):
    """A pipeline file or a --set override is invalid."""


class InputError(HfreconError):
    """An input file cannot be used (not MCAP, truncated, foreign, missing topics or poses)."""


class AmbiguousSourceError(InputError):
    """Several topics could serve as a source; the message lists the candidates and the flag."""


class CheckpointError(HfreconError):
    """A weights file does not fit the model it is loaded into, or is unsafe to load."""


class OutputError(HfreconError):
    """An output cannot be written (existing folder, path outside the output folder, ...)."""
