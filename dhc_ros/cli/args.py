"""Argument types and help text shared by the `dhc` subcommands (below the dispatcher, cli/main.py)."""

from __future__ import annotations

import argparse

__all__ = ['first_paragraph', 'positive_int']


def positive_int(text: str) -> int:
    """A whole number >= 1, as an argparse type (runs, jobs, robots)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
    if v < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {v}')
    return v


def first_paragraph(doc: str) -> str:
    """The first paragraph of a docstring, on one line (a subcommand's description)."""
    return ' '.join(doc.strip().split('\n\n')[0].split())
