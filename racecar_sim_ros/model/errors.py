"""The one error root of the package.

Every error a user can cause (a bad car file, a bad request, a bad log, a bad option) is a
:class:`RacecarError`, a ``ValueError``; each layer derives its own kinds from it
(``ParameterError``, ``SimulationError``, ``VoltageSeriesError``, ``McapFormatError``,
``LogImportError``, ``OptimizationError``, ``SensitivityError``, ...). The message names the
field, the value and what is allowed, so the command line and the nodes print it as one line:
``except RacecarError`` is the only catch they need.
"""


class RacecarError(ValueError):
    """Bad input to racecar_sim_ros: the message names the field, the value and what is allowed."""


class ParameterError(RacecarError):
    """A car parameter (or a YAML file describing one) is invalid (params, structure)."""
