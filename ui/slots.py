"""Slot bodies that report their errors instead of raising them into Qt.

A Python exception escaping a slot aborts the application under shiboken 6, and a
traceback is no message for a researcher.  :func:`reported` wraps a slot's body: an
error the user can provoke (:class:`~gaitlab.errors.GaitlabError`) becomes its own
one-line message; anything else is logged with its traceback and shown as
``"<what>: <type>: <message>"``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from gaitlab.errors import GaitlabError

log = logging.getLogger("gaitlab_ui")


@contextmanager
def reported(show: Callable[[str], None], what: str) -> Iterator[None]:
    """Run the ``with`` body; show (never raise) what goes wrong, ``what`` first."""
    try:
        yield
    except GaitlabError as e:
        show(str(e))
    except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
        log.exception(what)
        show(f"{what}: {type(e).__name__}: {e}")
