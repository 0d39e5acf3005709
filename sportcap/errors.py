"""The errors sportcap raises on purpose: one root, a few kinds, one line each.

Every message names the file (or config key) and the problem, e.g.
`session.mcap: chunk at byte 1234 fails its CRC`. The command line prints a `SportcapError` as
`sportcap: <message>` and exits non-zero; anything else that escapes is a bug and keeps its
traceback. The kinds subclass ValueError (InputError, ConfigError) or OSError (OutputError) as
well, so callers that caught those before still do.
"""

from __future__ import annotations


class SportcapError(Exception):
    """Root of the errors sportcap raises about its inputs, configs and outputs."""


class InputError(SportcapError, ValueError):
    """A file sportcap reads (log, calibration, result, ground truth, checkpoint) that it cannot use."""


class ConfigError(InputError):
    """A configuration file or value that cannot be used; names the file and the dotted key."""


class OutputError(SportcapError, OSError):
    """An output that could not be written (disk full, permissions, an output path that is an input)."""
