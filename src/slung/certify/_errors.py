"""The error raised for input that cannot be certified."""

from __future__ import annotations


class CertifyError(ValueError):
    """Input to :mod:`slung.certify` that cannot be used.

    The message is one line and names the offending field (``"c2"``, ``"m[3]"``,
    ``"alpha_range"``, ...).
    """
