"""Message classes by type name (``pkg/msg/Type``), for the nodes that handle any type
(the recorder, the bag player)."""

from __future__ import annotations

import importlib


def message_class(msgtype: str, error: type[Exception] = ValueError):
    """The Python class of ``pkg/msg/Type`` from the installed message package.

    Raises
    ------
    Exception
        ``error`` (one line naming the type) if the package or the type is not installed.
    """
    package, _, name = msgtype.partition("/msg/") if "/msg/" in msgtype else (msgtype, "", "")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError, ValueError):
        raise error(f"message type {msgtype} is not installed (no Python module "
                    f"{package}.msg with {name or '?'})") from None
