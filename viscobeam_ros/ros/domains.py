"""ROS domain ids for processes that must not hear each other: reserved, on loopback only.

A domain is reserved by binding the loopback TCP port ``PORT_BASE + id`` (the port scheme of
``domain_coordinator``, so the two exclude each other) and checked to be free of Fast DDS
participants on this host.  Tests, CI and the demo use it; docs/simulator.md, "Domains".
"""

from __future__ import annotations

import random
import socket
from dataclasses import dataclass, field
from typing import Iterable

#: The reservation ports are ``PORT_BASE + id`` (domain_coordinator's scheme).
PORT_BASE = 32768
#: Ids handed out: Fast DDS derives its UDP ports from the id (7400 + 250 id + offsets), and
#: ids above ~100 reach the kernel's ephemeral port range.
DOMAIN_IDS = range(1, 101)
#: Fast DDS's unicast metatraffic port of participant ``k`` is ``7410 + 250 id + 2 k``.
FASTDDS_BASE, FASTDDS_DOMAIN_GAIN, FASTDDS_PARTICIPANT_GAIN = 7410, 250, 2
#: Participants probed per domain.
PROBED_PARTICIPANTS = 4
#: Loopback address every reservation and probe binds.
LOOPBACK = "127.0.0.1"


class NoFreeDomainError(RuntimeError):
    """Every candidate domain id is reserved or in use."""


@dataclass
class DomainReservation:
    """A reserved domain id; :meth:`release` (or leaving the ``with`` block) frees it.

    Attributes
    ----------
    domain : int
        The ROS domain id.
    """

    domain: int
    _socket: socket.socket | None = field(default=None, repr=False)

    def release(self) -> None:
        """Free the id (idempotent)."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> "DomainReservation":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def domain_in_use(domain: int) -> bool:
    """``True`` if a DDS participant on this host holds a unicast port of ``domain``."""
    for k in range(PROBED_PARTICIPANTS):
        port = FASTDDS_BASE + FASTDDS_DOMAIN_GAIN * domain + FASTDDS_PARTICIPANT_GAIN * k
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind((LOOPBACK, port))
            except OSError:
                return True
    return False


def reserve_domain(exclude: Iterable[int] = (), candidates: Iterable[int] = DOMAIN_IDS,
                   rng: random.Random | None = None) -> DomainReservation:
    """Reserve a domain id no other reservation holds and no participant uses.

    Parameters
    ----------
    exclude : iterable of int
        Ids not to hand out (e.g. the caller's own domain).
    candidates : iterable of int
        Ids to choose from (default :data:`DOMAIN_IDS`), tried in random order.
    rng : random.Random, optional
        Source of the order (default: a fresh generator).

    Raises
    ------
    NoFreeDomainError
        If every candidate is taken.
    """
    order = [d for d in candidates if d not in set(exclude)]
    (rng or random.Random()).shuffle(order)
    for domain in order:
        lock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            lock.bind((LOOPBACK, PORT_BASE + domain))
        except OSError:
            lock.close()
            continue
        if domain_in_use(domain):
            lock.close()
            continue
        return DomainReservation(domain, lock)
    raise NoFreeDomainError(f"no free ROS domain id among {len(order)} candidates on this "
                            f"host; name one explicitly")
