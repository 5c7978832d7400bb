"""The one error type of a log that cannot be read."""

from wievle_ocp.models.validation import InputError


class LogError(InputError):
    """A log file that cannot be read as a vehicle's log; the message names the file and the
    problem (the ``wievle`` command shows it as one ``wievle: error:`` line)."""
