"""The ``slung`` command line (console script ``slung.cli:main``).

- :mod:`._main`: the command group with ``run``, ``scenarios`` and ``export-config``, and the
  lazily loaded commands below;
- :mod:`._view`: ``video``, ``replay`` and ``export``;
- :mod:`._sweep`: ``sweep``;
- :mod:`._certify`: ``certify`` and ``tune``.

Bad input ends with a one-line ``error: <field>: <problem>`` on stderr and exit status 2.
"""

from ._main import DEFAULT_MAX_OUTPUT, MAX_OUTPUT_ENV, check_budget, main, output_bytes, output_columns, parse_size

__all__ = ["DEFAULT_MAX_OUTPUT", "MAX_OUTPUT_ENV", "check_budget", "main", "output_bytes", "output_columns",
           "parse_size"]
