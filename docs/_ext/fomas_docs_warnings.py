"""Warnings in the tutorials' output as fomas prints them: the class and the message.

Python's default format starts with the file and line that raised the warning, a path
of the machine that built the documentation; the tutorials show what a user reads.
"""

from __future__ import annotations

import warnings


def _format(message, category, filename, lineno, line=None) -> str:
    return f"{category.__name__}: {message}\n"


def reset(gallery_conf, fname) -> None:
    """sphinx-gallery's ``reset_modules`` hook: run before each tutorial."""
    warnings.formatwarning = _format
