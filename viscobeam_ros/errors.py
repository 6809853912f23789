"""The package's errors: one tree, one base class, a subclass per concern.

Every error the package raises on purpose -- bad input, a run that cannot go on -- is a
:class:`ViscobeamError`; each also subclasses the built-in it always was (``ValueError``,
``RuntimeError``, ...), so callers that catch those keep working.  The modules of each concern
re-export their classes (``model.parameters.ParameterError``, ``io.files.InputFileError``,
...).  Imports nothing: every layer may use it.  How each reaches a user (one line, exit 2 or
1, a refused ROS parameter): docs/testing.md, "Errors".
"""

from __future__ import annotations


class ViscobeamError(Exception):
    """Base of every error the package raises on purpose."""


# -- what a user gave: refused with one line naming it (exit 2, a refused parameter) ----------
class InvalidInputError(ViscobeamError, ValueError):
    """Input that is refused; the message names the option, key or file."""


class ParameterError(InvalidInputError):
    """A model or design parameter's key, type or value is not acceptable (names the key)."""


class SignalError(InvalidInputError):
    """An input signal's definition is not acceptable (``sim.signals.InputError``)."""


class InputFileError(InvalidInputError):
    """A file cannot be read as an input: missing, not a regular file, too large, not UTF-8
    text, unreadable; the message is one line naming the file (and what it is for)."""


class ConfigError(InputFileError):
    """A YAML config or params file that does not parse, or whose shape is refused (nesting,
    size, self-referring aliases), before any parameter in it is looked at."""


class RunLogError(InputFileError):
    """A run table (CSV) cannot be read or holds no usable data (names the file)."""


class BagError(InputFileError):
    """A rosbag2 bag cannot be read or played (names the bag; the hint says how to repair
    it where ``viscobeam bag-recover`` can)."""


class RecoveryError(BagError):
    """A path cannot be recovered as a bag (it is none, or the message says why)."""


class UnknownTypeError(BagError):
    """A message type has no definition in the ``rosbags`` type store used."""


class ModelFileError(InputFileError):
    """A state-space file cannot be read (names the file)."""


class SweepError(InvalidInputError):
    """A sweep that cannot be run as asked (its definition, a SPEC, its output)."""


class DefinitionError(SweepError):
    """A sweep that cannot be run as defined; the message names the option or key."""


class SpecError(SweepError):
    """A SPEC that is not one of the forms of ``sweep.spec.parse_spec``; names it."""


class OutputError(SweepError):
    """A sweep's output cannot be used (exists without ``--resume``, another sweep's file, not
    readable); one line naming the file."""


# -- a run that cannot go on ------------------------------------------------------------------
class IntegrationError(ViscobeamError, RuntimeError):
    """The state became non-finite; the step was not taken."""


class ExecutionError(ViscobeamError, RuntimeError):
    """A sweep's execution cannot start or went wrong (scheduler unreachable, version
    mismatch, a worker lost); one line."""


class DocumentError(ViscobeamError, RuntimeError):
    """A generated document cannot be written (its markers are missing)."""
