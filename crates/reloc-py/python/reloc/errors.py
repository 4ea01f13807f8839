"""The exceptions of reloc: every error the library raises is a :class:`RelocError`.

A wrong argument (shape, dtype, a value out of range) is a ``ValueError`` naming the argument;
an option the pipeline cannot work with is an :class:`InvalidOptionError`, which is both.
"""


class RelocError(Exception):
    """Base class of reloc's errors; the message names the file, line or argument."""


class DatasetError(RelocError):
    """A dataset, pose, image or depth file could not be read (missing, truncated, malformed)."""


class WeightsError(RelocError):
    """Network weights are missing or are not the file expected (``reloc weights fetch NAME``)."""


class InvalidOptionError(RelocError, ValueError):
    """An option, or a combination of options, that the pipeline cannot work with."""
